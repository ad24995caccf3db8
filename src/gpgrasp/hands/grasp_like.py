"""Grasp-like hand configurations: the contact fingers' pads face each other (paper Sec. 6.3).

The paper samples its IK training data uniformly in the joint space and notes that most of those
configurations "are unlikely to be valid grasp configurations" and that guided sampling would
help. :class:`GraspLike` is such a guide, a test on the fingertips ``p_i`` and unit pad normals
``n_i`` of the contact fingers (palm frame, ``Hand.fk``), with ``c`` their centroid:

* **opposition**: every pad faces the centroid, the angle between ``n_i`` and ``c - p_i`` is at
  most ``max_pad_angle_deg`` (90 degrees: every pad has a component towards the others);
* **size**: every fingertip is within ``max_radius_m`` of the centroid (the L of eq. 18), so that
  the fingertips span an object of the size to be grasped, not the open hand;
* **room to hold**: no point of the hand's surface other than the contact pads lies within
  ``hold_fraction`` times the smallest fingertip-centroid distance of the centroid, so that a
  ball of that radius, a stand-in for the object, fits between the pads without a link of the
  hand passing through it (the test that needs the whole hand, :meth:`GraspLike.holds`).

Planned contacts on a convex object satisfy the same test with their inward normals (the
planner's contacts on the built-in objects do within about 60 degrees, where their normals agree
with the object's: ``benchmarks/bench_ik.py``).
"""

from __future__ import annotations

from dataclasses import dataclass
from weakref import WeakKeyDictionary

import numpy as np

from .._validation import check_positive

__all__ = ["GraspLike", "pad_opposition"]

_LOCAL: WeakKeyDictionary = WeakKeyDictionary()


def _local_surface(hand, spacing_m: float, fingers) -> tuple[tuple[str, ...], list[np.ndarray]]:
    """The hand's surface points in their bodies' frames, grouped by body, the pads of
    ``fingers`` left out: ``(body names, [points (n_k, 3)])`` (cached per hand)."""
    key = (float(spacing_m), tuple(fingers))
    cache = _LOCAL.setdefault(hand, {})
    if key not in cache:
        q0 = hand.zero_pose
        surf = hand.surface_points(q0, spacing_m)
        names, R, p = hand.body_frames(q0, surf.body_names)
        fidx = [hand.fingers.index(f) for f in fingers]
        keep = ~(surf.on_pad & np.isin(surf.finger, fidx))
        local = np.einsum("pji,pj->pi", R[0][surf.body], surf.points[0] - p[0][surf.body])
        cache[key] = (names, [local[keep & (surf.body == k)] for k in range(len(names))])
    return cache[key]


def pad_opposition(tips, normals) -> tuple[np.ndarray, np.ndarray]:
    """``(cos_min (B,), radius_max (B,))`` of fingertips and pad normals (B, k, 3), any frame.

    ``cos_min`` is the smallest cosine over the fingers of the angle between the pad normal and
    the direction from the fingertip to the fingertips' centroid; ``radius_max`` the largest
    distance (metres) of a fingertip from that centroid. A fingertip at the centroid has no
    direction there and counts as facing it (cosine 1).
    """
    P = np.asarray(tips, dtype=np.float64)
    N = np.asarray(normals, dtype=np.float64)
    if P.ndim == 2:
        P, N = P[None], N[None]
    if P.ndim != 3 or P.shape[2] != 3 or P.shape[1] < 2 or N.shape != P.shape:
        raise ValueError(
            f"tips and normals must be (B, k, 3) with k >= 2 and the same shape, got {np.shape(tips)} "
            f"and {np.shape(normals)}"
        )
    to_c = P.mean(axis=1, keepdims=True) - P
    r = np.linalg.norm(to_c, axis=2)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.einsum("bkd,bkd->bk", to_c, N) / r
    cos[r < 1e-12] = 1.0
    return cos.min(axis=1), r.max(axis=1)


@dataclass(frozen=True)
class GraspLike:
    """The grasp-like test (see the module docstring).

    ``fingers`` are the contact fingers it looks at (None: the hand's contact fingers);
    ``max_radius_m`` None leaves the size free.
    """

    max_pad_angle_deg: float = 90.0
    max_radius_m: float | None = 0.08
    fingers: tuple[str, ...] | None = None
    hold_fraction: float | None = 0.8
    spacing_m: float = 0.01

    def __post_init__(self):
        a = check_positive("max_pad_angle_deg", self.max_pad_angle_deg)
        if a > 180:
            raise ValueError(f"max_pad_angle_deg must be in (0, 180], got {a}")
        if self.max_radius_m is not None:
            check_positive("max_radius_m", self.max_radius_m)
        if self.hold_fraction is not None:
            hf = check_positive("hold_fraction", self.hold_fraction)
            if hf > 1:
                raise ValueError(f"hold_fraction must be in (0, 1], got {hf}")
        check_positive("spacing_m", self.spacing_m)
        if self.fingers is not None:
            object.__setattr__(self, "fingers", tuple(self.fingers))
            if len(self.fingers) < 2:
                raise ValueError(f"the grasp-like test needs at least 2 fingers, got {list(self.fingers)}")

    def accept(self, tips, normals) -> np.ndarray:
        """(B,) True where fingertips and pad normals (B, k, 3) of the test's fingers pass."""
        cos_min, r_max = pad_opposition(tips, normals)
        ok = cos_min >= np.cos(np.radians(self.max_pad_angle_deg)) - 1e-12
        if self.max_radius_m is not None:
            ok &= r_max <= self.max_radius_m
        return ok

    def holds(self, hand, joints, fingers=None, chunk: int = 2048) -> np.ndarray:
        """(B,) True where the hand at ``joints`` (B, dof) has room to hold (the module's third
        test; all True when ``hold_fraction`` is None). ``fingers`` default to the test's own,
        else the hand's contact fingers."""
        fingers = tuple(fingers or self.fingers or hand.contact_fingers)
        q = np.asarray(joints, dtype=np.float64)
        if q.ndim == 1:
            q = q[None]
        ok = np.ones(len(q), dtype=bool)
        if self.hold_fraction is None or len(q) == 0:
            return ok
        names, groups = _local_surface(hand, self.spacing_m, fingers)
        for a in range(0, len(q), chunk):
            qc = q[a : a + chunk]
            tips, _ = hand.fk(qc, fingers)
            c = tips.mean(axis=1)
            r_hold = self.hold_fraction * np.linalg.norm(tips - c[:, None], axis=2).min(axis=1)
            _, R, p = hand.body_frames(qc, names)
            c_local = np.einsum("bkji,bkj->bki", R, c[:, None, :] - p)  # the centroid in each body
            d2 = np.full(len(qc), np.inf)
            for k, L in enumerate(groups):
                if len(L) == 0:
                    continue
                ck = c_local[:, k]
                dk = (ck**2).sum(axis=1)[:, None] - 2.0 * ck @ L.T + (L**2).sum(axis=1)[None, :]
                d2 = np.minimum(d2, dk.min(axis=1))
            ok[a : a + chunk] = np.sqrt(np.maximum(d2, 0.0)) >= r_hold
        return ok

    def to_dict(self) -> dict:
        return {
            "max_pad_angle_deg": float(self.max_pad_angle_deg),
            "max_radius_m": None if self.max_radius_m is None else float(self.max_radius_m),
            "fingers": None if self.fingers is None else list(self.fingers),
            "hold_fraction": None if self.hold_fraction is None else float(self.hold_fraction),
            "spacing_m": float(self.spacing_m),
        }

    @classmethod
    def from_dict(cls, d: dict) -> GraspLike:
        try:
            return cls(
                max_pad_angle_deg=float(d["max_pad_angle_deg"]),
                max_radius_m=None if d.get("max_radius_m") is None else float(d["max_radius_m"]),
                fingers=None if d.get("fingers") is None else tuple(d["fingers"]),
                hold_fraction=None if d.get("hold_fraction") is None else float(d["hold_fraction"]),
                spacing_m=float(d.get("spacing_m", 0.01)),
            )
        except (KeyError, TypeError) as exc:
            raise ValueError(f"not a grasp-like criterion: {exc}") from None

"""The result of the hand-configuration stage (paper Sec. 4.2): a hand pose and joints for a grasp."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .._validation import as_transform
from .approach import Approach

__all__ = ["HandConfiguration"]


@dataclass(frozen=True)
class HandConfiguration:
    """A hand configuration that realizes a grasp's contacts.

    ``joints`` are the hand's actuated joints (radians, the order of ``Hand.joint_names``);
    ``hand2obj`` (4x4) maps the palm frame into the object frame, the frame of the grasp's
    ``contacts_m`` (metres); ``fingers[i]`` is the finger placed on contact i. ``likelihood`` is
    the mixture density of the query (eq. 19) and ``min_mahalanobis`` the smallest f_i of eq. (21)
    (feasible when below 2). ``error_before_m`` / ``error_after_m`` are the fingertip-to-contact
    distances (k,) from regression and eq. (24) alone, and after refinement; ``collision`` says
    whether the hand intersects the object as the planner knows it (the GP surface) or the
    table. ``pad_angle_deg`` (k,) is the angle between each pad normal and its contact's inward
    normal, ``depth_m`` the deepest penetration of the hand (other than the contact pads) into
    the object or the table (0 when clear; None where not tested). ``approach`` is the pre-grasp
    planned for it (:func:`~gpgrasp.ik.approach.plan_approach`; None where not planned).
    ``synthesis`` holds the hand-aware synthesis figures (:mod:`gpgrasp.synthesis`: pad distances
    to the GP surface, closure margin, solver status, seconds; None for stage-3 configurations).
    """

    hand: str
    joints: np.ndarray
    hand2obj: np.ndarray
    fingers: tuple[str, ...]
    likelihood: float
    min_mahalanobis: float
    error_before_m: np.ndarray
    error_after_m: np.ndarray
    collision: bool
    grasp_index: int = -1
    pad_angle_deg: np.ndarray | None = None
    depth_m: float | None = None
    approach: Approach | None = None
    synthesis: dict | None = None

    def to_dict(self) -> dict:
        d = asdict(self)
        for key, val in d.items():
            if isinstance(val, np.ndarray):
                d[key] = val.tolist()
        d["fingers"] = list(self.fingers)
        d["approach"] = None if self.approach is None else self.approach.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict) -> HandConfiguration:
        if not isinstance(d, dict):
            raise ValueError(
                f"not a hand configuration record: an object was expected, got {type(d).__name__}"
            )
        try:
            cfg = cls(
                hand=str(d["hand"]),
                joints=np.asarray(d["joints"], dtype=np.float64),
                hand2obj=as_transform("hand2obj", d["hand2obj"]),
                fingers=tuple(str(f) for f in d["fingers"]),
                likelihood=float(d["likelihood"]),
                min_mahalanobis=float(d["min_mahalanobis"]),
                error_before_m=np.asarray(d["error_before_m"], dtype=np.float64),
                error_after_m=np.asarray(d["error_after_m"], dtype=np.float64),
                collision=bool(d["collision"]),
                grasp_index=int(d.get("grasp_index", -1)),
                pad_angle_deg=_optional_array(d.get("pad_angle_deg")),
                depth_m=None if d.get("depth_m") is None else float(d["depth_m"]),
                approach=None if d.get("approach") is None else Approach.from_dict(d["approach"]),
                synthesis=None if d.get("synthesis") is None else dict(d["synthesis"]),
            )
        except (KeyError, TypeError, OverflowError) as exc:
            raise ValueError(f"not a hand configuration record: {exc}") from None
        if (
            cfg.joints.ndim != 1
            or len(cfg.error_after_m) != len(cfg.fingers)
            or (cfg.pad_angle_deg is not None and cfg.pad_angle_deg.shape != (len(cfg.fingers),))
            or (cfg.approach is not None and cfg.approach.open_joints.shape != cfg.joints.shape)
        ):
            raise ValueError("hand configuration record has inconsistent arrays")
        for name in ("joints", "likelihood", "min_mahalanobis", "error_before_m", "error_after_m"):
            if not np.isfinite(getattr(cfg, name)).all():
                raise ValueError(
                    f"hand configuration record: {name} must be finite, got {getattr(cfg, name)}"
                )
        return cfg


def _optional_array(v) -> np.ndarray | None:
    return None if v is None else np.asarray(v, dtype=np.float64)

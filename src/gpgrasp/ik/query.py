"""Online hand configuration query (paper Sec. 4.2): feasibility, joints and hand pose.

Given k contacts (positions in metres and unit outward normals, in the object frame) and an
:class:`~gpgrasp.ik.learning.IKModel`, every one of the k! assignments of contacts to the model's
fingers is queried at once:

1. the contacts, in the order of the fingers they are given to, make the virtual frame
   ``vf2obj`` (eqs. 15-17) and the key q = (L, N) (eq. 18);
2. q is feasible if it lies within two standard deviations of some component, f_i(q) < 2
   (eqs. 21-22);
3. the finger joints are the Gaussian mixture regression E[Theta | L, N] (eq. 23), clipped into
   the joint limits; joints of fingers not in contact stay at ``rest`` (default: the open hand);
4. the fingertips at those joints make the hand's virtual frame ``vf2hand`` and the hand pose is
   ``hand2obj = vf2obj inv(vf2hand)`` (eq. 24).

The sign of the normals does not matter to q (only dot products of pairs enter N), so the planner's
outward object normals and the hand's pad normals (which face the object) give the same key.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from .._validation import as_points, as_unit_vectors, check_positive
from .learning import FEASIBLE_F, IKModel
from .virtual_frame import encode_query, virtual_frame

__all__ = ["COINCIDE_TOL_M", "QueryResult", "check_contacts", "hand_pose", "pose_candidates", "query_hand"]

COINCIDE_TOL_M = 1e-4  # two contacts closer than this (metres) are the same point


@dataclass(frozen=True, eq=False)
class QueryResult:
    """The query of one assignment of contacts to fingers.

    ``assignment[j]`` is the contact given to the model's finger j; ``fingers[i]`` the finger
    placed on contact i. ``q`` is (L, N) (eq. 18), ``f_min`` the smallest f_i of eq. (21),
    ``log_density`` the log mixture density of q, ``feasible`` whether f_min is below the
    threshold (2, eqs. 21-22). ``joints``
    (dof,) is the hand's whole actuated vector (GMR for the contact fingers, eq. 23), ``hand2obj``
    the pose of eq. (24) and ``error_m`` (k,) the distance of each contact's fingertip to it.
    ``pad_angle_deg`` (k,) is the angle between each contact's pad normal at that pose and the
    contact's inward normal (0: the pad faces straight into the surface; above 90: it faces
    away, the hand is on the wrong side, which (L, N) cannot tell).
    """

    assignment: tuple[int, ...]
    fingers: tuple[str, ...]
    q: np.ndarray
    f_min: float
    log_density: float
    feasible: bool
    joints: np.ndarray
    hand2obj: np.ndarray
    error_m: np.ndarray
    pad_angle_deg: np.ndarray


def check_contacts(contacts_m, normals, k: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Validated contacts (k, 3) and unit normals (k, 3): finite, distinct, not collinear."""
    P = as_points("contacts_m", contacts_m)
    if k is not None and P.shape[0] != k:
        raise ValueError(f"the IK model takes {k} contacts (one per finger), got {P.shape[0]}")
    if P.shape[0] < 3:
        raise ValueError(f"the virtual frame needs at least 3 contacts (eqs. 15-17), got {P.shape[0]}")
    Nrm = as_unit_vectors("normals", normals, count=P.shape[0])
    D = np.linalg.norm(P[:, None] - P[None], axis=2)
    D[np.diag_indices(len(P))] = np.inf
    i, j = np.unravel_index(int(np.argmin(D)), D.shape)
    if D[i, j] < COINCIDE_TOL_M:
        raise ValueError(
            f"contacts {min(i, j)} and {max(i, j)} coincide ({D[i, j]:.3g} m apart, less than "
            f"{COINCIDE_TOL_M:g} m): each finger needs its own contact"
        )
    # every assignment uses some three contacts as p1, p2, p_k: all triples must span a plane
    for a, b, c in itertools.combinations(range(len(P)), 3):
        off_line = np.linalg.norm(np.cross(P[b] - P[a], P[c] - P[a])) / D[a, b]
        if off_line < COINCIDE_TOL_M:
            raise ValueError(
                f"contacts {a}, {b} and {c} are collinear ({off_line:.3g} m off a line): the virtual "
                "frame (eq. 17) is undefined"
            )
    return P, Nrm


def _assignments(k: int) -> np.ndarray:
    return np.array(list(itertools.permutations(range(k))), dtype=int)


def query_hand(
    model: IKModel,
    hand,
    contacts_m,
    normals,
    *,
    rest=None,
    assignments: str = "all",
    feasible_f: float = FEASIBLE_F,
) -> list[QueryResult]:
    """Query hand configurations for ``contacts_m`` (k, 3) and ``normals`` (k, 3), object frame.

    Parameters
    ----------
    model : IKModel
        The mixture of ``hand`` (checked against it).
    hand : Hand
        The hand (forward kinematics of the predicted joints).
    contacts_m, normals : array (k, 3)
        Contact points (metres) and unit normals (either sign), k = ``model.k``.
    rest : array (dof,), optional
        Joints for the fingers not in contact (default ``hand.zero_pose``).
    assignments : {"all", "identity"}
        All k! assignments of contacts to fingers (the paper's six for three), or only contact
        i to finger i.
    feasible_f : float
        Feasible when some f_i(q) is below this (the paper's 2: within two standard deviations
        of a component). In the 6-D query space of three contacts the paper's test passes about
        half of the hand's own configurations; in the 10-D space of four contacts far fewer, so
        a larger threshold may be wanted there.

    Returns
    -------
    list of QueryResult
        One per assignment, in ``itertools.permutations`` order (identity first).
    """
    model.check_hand(hand)
    P, Nrm = check_contacts(contacts_m, normals, model.k)
    check_positive("feasible_f", feasible_f, allow_inf=True)
    if assignments not in ("all", "identity"):
        raise ValueError(f"assignments must be 'all' or 'identity', got {assignments!r}")
    perms = _assignments(model.k) if assignments == "all" else np.arange(model.k)[None]
    base = hand.zero_pose if rest is None else hand.check_joints(rest, "rest")[0]
    out = _query_batch(model, hand, P[perms], Nrm[perms], base)
    results = []
    for r, perm in enumerate(perms):
        fingers = [""] * model.k
        for j, c in enumerate(perm):
            fingers[c] = model.fingers[j]
        err = np.empty(model.k)
        err[perm] = out["error"][r]
        ang = np.empty(model.k)
        ang[perm] = out["pad_angle_deg"][r]
        results.append(
            QueryResult(
                assignment=tuple(int(c) for c in perm),
                fingers=tuple(fingers),
                q=out["q"][r],
                f_min=float(out["f_min"][r]),
                log_density=float(out["log_density"][r]),
                feasible=bool(out["f_min"][r] < feasible_f),
                joints=out["joints"][r],
                hand2obj=out["hand2obj"][r],
                error_m=err,
                pad_angle_deg=ang,
            )
        )
    return results


def _query_batch(model: IKModel, hand, P: np.ndarray, Nrm: np.ndarray, rest: np.ndarray) -> dict:
    """Vectorized query of B contact sets already in finger order: P, Nrm (B, k, 3).

    ``error`` (B, k) is per finger (row order of P); poses whose fingertip frame is degenerate get
    NaN poses and infinite errors.
    """
    q = encode_query(P, Nrm)  # eq. (18)
    theta, f_min, logp = model.query(q)  # eqs. (21)-(23)
    lo, hi = model.joint_limits[:, 0], model.joint_limits[:, 1]
    joints = np.tile(rest, (P.shape[0], 1))
    joints[:, model.joint_index] = np.clip(theta, lo, hi)
    hand2obj, err, ang = pose_candidates(hand, model.fingers, joints, P, Nrm)
    return {
        "q": q,
        "f_min": f_min,
        "log_density": logp,
        "joints": joints,
        "hand2obj": hand2obj,
        "error": err,
        "pad_angle_deg": ang,
    }


def pose_candidates(hand, fingers, joints, contacts_m, normals) -> tuple[np.ndarray, ...]:
    """Eq. (24) for a batch: ``(hand2obj (B, 4, 4), error_m (B, k), pad_angle_deg (B, k))``.

    ``joints`` (B, dof); ``contacts_m`` and outward ``normals`` (B, k, 3) or (k, 3), in the order
    of ``fingers``. The error is each fingertip's distance to its contact at the pose, the angle
    that between its pad normal and the contact's inward normal. Degenerate fingertip frames
    give NaN poses, infinite errors and angles of 180.
    """
    B = len(joints)
    P = np.broadcast_to(np.asarray(contacts_m, dtype=np.float64), (B, len(fingers), 3))
    Nrm = np.broadcast_to(np.asarray(normals, dtype=np.float64), P.shape)
    tips, pads = hand.fk(joints, fingers)
    hand2obj = hand_pose(tips, P)  # eq. (24)
    R = hand2obj[:, :3, :3]
    tips_obj = np.einsum("bij,bkj->bki", R, tips) + hand2obj[:, None, :3, 3]
    err = np.linalg.norm(tips_obj - P, axis=2)
    cos = -np.einsum("bij,bkj,bki->bk", R, pads, Nrm)
    ang = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    bad = ~np.isfinite(err)
    err[bad], ang[bad] = np.inf, 180.0
    return hand2obj, err, ang


def hand_pose(tips_hand, contacts_obj) -> np.ndarray:
    """``hand2obj`` of eq. (24): ``vf2obj inv(vf2hand)`` from the virtual frames of the fingertips
    (palm frame) and of the contacts (object frame), (k, 3) or (B, k, 3) each, in finger order.

    Degenerate frames give NaN poses.
    """
    vf2hand = virtual_frame(tips_hand, check=False)
    vf2obj = virtual_frame(contacts_obj, check=False)
    return vf2obj @ _inv_rigid(vf2hand)


def _inv_rigid(T: np.ndarray) -> np.ndarray:
    """Inverse of rigid transforms (..., 4, 4)."""
    R = T[..., :3, :3]
    out = np.zeros_like(T)
    Rt = np.swapaxes(R, -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out

"""Pre-grasp and approach for a hand configuration, planned on the object as the robot knows it.

The paper executes a grasp by moving the open hand to the planned pose and closing the fingers
(Sec. 5, 6.5); it leaves open how the hand gets there. A configuration found by the inverse
kinematics of Sec. 4 places the palm anywhere around the object, often sideways to it, so
neither "back off along the palm axis" nor "open every finger" is safe in general: the backed-off
hand can sit inside the object, and opening one finger can swing another link into it.

:func:`plan_approach` chooses the pre-grasp from what the planner knows (the GP's signed
distance, the table plane), for one configuration:

* **open joints**: every contact fingertip moved ``open_m`` back along its contact normal by
  damped least squares on that finger's own joints (:func:`open_pose`; ``open_margin_rad``
  keeps the opened joints off their limits, 0 by default); smaller openings (``open_fractions``
  of it) are tried when the opened hand would enter the object at the planned pose;
* **approach direction**: among the reverse palm axis, the direction tilted off every contact
  (:func:`backoff_direction`), the contacts' mean normal and ``directions`` more spread over
  the sphere, the one whose straight sweep of the opened hand from ``backoff_m`` away to the
  planned pose stays farthest from the object and the table (at least ``margin_m`` where that
  is possible); ties go to the direction closest to the reverse palm axis. The table's
  clearance is the hand's exact lowest point (``Hand.lowest_points``) moved by the sweep.

The result (:class:`Approach`) is stored with the configuration (``HandConfiguration.approach``)
and used by the simulated execution (:mod:`gpgrasp.execution.trial`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .._validation import check_int, check_nonnegative, check_positive

__all__ = [
    "OPEN_MARGIN_RAD",
    "Approach",
    "ApproachOptions",
    "backoff_direction",
    "exclusive_joints",
    "open_pose",
    "plan_approach",
]

SWEEP_STEPS = 9  # poses checked along the approach, the planned pose included
#: How far the opened joints stay off their limits (:func:`open_pose`, ``ApproachOptions``): 0,
#: off. Measured on the synthesis tuning set (built-in objects' partial views, seeds 0, 1, 3 and
#: 4, Allegro, 3 grasps x 5 trials, 2026-12-25; ``bench_synthesis.py --seeds 12 --starts 64
#: --execute 5 --grasps 3 --hands allegro``): the hand route lifted 176 of 285 trials off, 185 at
#: 0.1 rad and 160 at 0.2 (the paper's route 89, 86 and 85 of 230). At 0.2 no trial ended
#: "joint limit" (16 off: the sphere's index opened onto its sideways limit, then closed by
#: flexing its proximal joint onto its upper limit and its two distal ones onto their lower
#: limits, 20 mm short), but the spray bottle lifted in 8 of 60 against 29, slipping; at 0.1
#: "joint limit" 21. A prototype opening along the closing law's own flow (the tips backed off
#: by J^+ steps, a finger stopping at its first limit, so that eq. 25 retraces it) lifted 123:
#: the fingers, opened less, pushed the object on the approach (24 trials against 5)
OPEN_MARGIN_RAD = 0.0
APPROACH_SPACING_M = 0.01  # spacing of the hand's surface points in the sweep test


@dataclass(frozen=True)
class ApproachOptions:
    """Settings of :func:`plan_approach` (see the module).

    Attributes
    ----------
    backoff_m, open_m : float
        How far back the pre-grasp is (0.10 m), and how far each fingertip is opened along its
        normal (0.05 m).
    open_fractions : tuple of float
        Fractions of ``open_m`` tried, largest first; the largest with a clear sweep is taken.
    open_margin_rad : float
        How far the opening keeps each joint off its limits (:data:`OPEN_MARGIN_RAD`).
    margin_m, tolerance_m : float
        A sweep is clear when the hand stays ``margin_m`` (5 mm) from the object and the table at
        the pre-grasp pose, no deeper than ``tolerance_m`` (1 mm) at the planned pose, and on a
        linear ramp between the two.
    directions : int
        Directions spread over the sphere tried besides the three preferred ones (40).
    spacing_m : float
        Spacing of the hand's surface points in the test (:data:`APPROACH_SPACING_M`).
    """

    backoff_m: float = 0.10
    open_m: float = 0.05
    open_fractions: tuple[float, ...] = (1.0, 0.6, 0.3, 0.0)
    open_margin_rad: float = OPEN_MARGIN_RAD
    margin_m: float = 0.005
    tolerance_m: float = 0.001
    directions: int = 40
    spacing_m: float = APPROACH_SPACING_M


@dataclass(frozen=True)
class Approach:
    """A pre-grasp for one configuration (object frame, metres).

    ``open_joints`` (dof,) are the joints the hand approaches with; ``direction`` (3,) the unit
    vector from the planned pose back to the pre-grasp pose, ``distance_m`` how far back it is;
    ``open_m`` how far each contact fingertip is opened along its normal; ``clearance_m`` the
    smallest distance of the hand from the object or table along the sweep (negative:
    penetration); ``clear`` whether the sweep met the margins (else it is the least bad there was).
    """

    open_joints: np.ndarray
    direction: np.ndarray
    distance_m: float
    open_m: float
    clearance_m: float
    clear: bool = True

    def to_dict(self) -> dict:
        return {
            "open_joints": self.open_joints.tolist(),
            "direction": self.direction.tolist(),
            "distance_m": self.distance_m,
            "open_m": self.open_m,
            "clearance_m": self.clearance_m,
            "clear": self.clear,
        }

    @classmethod
    def from_dict(cls, d: dict) -> Approach:
        try:
            a = cls(
                open_joints=np.asarray(d["open_joints"], dtype=np.float64),
                direction=np.asarray(d["direction"], dtype=np.float64),
                distance_m=float(d["distance_m"]),
                open_m=float(d["open_m"]),
                clearance_m=float(d["clearance_m"]),
                clear=bool(d.get("clear", True)),
            )
        except (KeyError, TypeError) as exc:
            raise ValueError(f"not an approach record: {exc}") from None
        if a.open_joints.ndim != 1 or a.direction.shape != (3,) or not np.all(np.isfinite(a.direction)):
            raise ValueError("approach record has inconsistent arrays")
        n = float(np.linalg.norm(a.direction))
        if abs(n - 1.0) > 1e-6:
            raise ValueError(f"approach direction must be a unit vector, has norm {n:.3g}")
        return a


def backoff_direction(approach, normals, min_clearance: float = 0.2) -> np.ndarray:
    """Unit direction (object frame) from the planned hand pose back to the pre-grasp pose.

    The reverse of the approach direction (the palm's z axis), tilted towards the contacts' mean
    outward normal until it leaves every contact by at least ``min_clearance`` (the cosine with its
    normal) where that is possible: straight back along the palm axis would otherwise sweep an
    opened fingertip across the object on the way in whenever the axis has a component into a
    contact (a grasp from above on one side of a cylinder).
    """
    a = np.asarray(approach, dtype=np.float64)
    a = a / np.linalg.norm(a)
    n = np.asarray(normals, dtype=np.float64)
    m = n.mean(axis=0)
    b = -a
    for lam in (0.0, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0):
        c = -a + lam * m
        if np.linalg.norm(c) < 1e-9:
            continue
        c = c / np.linalg.norm(c)
        if (n @ c).min() >= min_clearance or lam == 8.0:
            b = c if (n @ c).min() > (n @ b).min() else b
            break
    return b


def exclusive_joints(hand, fingers: Sequence[str]) -> list[np.ndarray]:
    """Per finger, the actuated joints that move that finger's tip and no other finger's.

    Joints shared by several fingers (the Barrett's spread) hold their planned value.
    """
    sets = {f: set(hand.finger_joint_indices(f).tolist()) for f in hand.fingers}
    out = []
    for f in fingers:
        others = set().union(*(sets[g] for g in hand.fingers if g != f)) if len(hand.fingers) > 1 else set()
        out.append(np.array(sorted(sets[f] - others), dtype=int))
    return out


def open_pose(
    hand,
    q: np.ndarray,
    fingers: Sequence[str],
    push_dirs: np.ndarray,
    open_m: float,
    margin_rad: float = 0.0,
):
    """Joints with every finger's tip backed off ``open_m`` against its push direction (hand frame).

    A negative ``open_m`` moves the tips forward instead. Damped least squares on each finger's
    own joints, starting from ``q``; limits respected, and kept ``margin_rad`` off (a joint
    already nearer its limit in ``q`` is not moved toward it): the closing's resolved-rate law
    (eq. 25) brings a tip back along its push direction through the least joint motion, which
    retraces the opening only where the opening met no limit (:data:`OPEN_MARGIN_RAD`).
    """
    q = np.asarray(q, dtype=np.float64).copy()
    margin_rad = check_nonnegative("margin_rad", margin_rad)
    if open_m == 0:
        return q
    lo = np.minimum(hand.joint_limits[:, 0] + margin_rad, q)
    hi = np.maximum(hand.joint_limits[:, 1] - margin_rad, q)
    tips0, _ = hand.fk(q, fingers)
    goal = tips0[0] - open_m * np.asarray(push_dirs)
    cols = exclusive_joints(hand, fingers)
    for _ in range(30):
        tips, _ = hand.fk(q, fingers)
        err = goal - tips[0]
        if np.abs(err).max() < 1e-4:
            break
        for i, f in enumerate(fingers):
            if len(cols[i]) == 0:
                continue
            J = hand.jacobian(q, f)[0][:, cols[i]]
            q[cols[i]] += J.T @ np.linalg.solve(J @ J.T + 0.02**2 * np.eye(3), err[i])
        q = np.clip(q, lo, hi)
    return q


def _sphere_directions(n: int) -> np.ndarray:
    """``n`` unit vectors spread evenly over the sphere (a Fibonacci lattice)."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = np.pi * (1.0 + 5**0.5) * i
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def plan_approach(
    hand,
    joints,
    hand2obj,
    fingers: Sequence[str],
    normals,
    signed_distance=None,
    table_z_obj: float | None = None,
    options: ApproachOptions = ApproachOptions(),
) -> Approach:
    """The pre-grasp of one configuration (see the module).

    Parameters
    ----------
    hand : Hand
    joints, hand2obj : array
        The planned configuration: actuated joints (dof,) and palm-to-object pose (4, 4).
    fingers : sequence of str
        The finger on each contact.
    normals : array (k, 3)
        The contacts' outward unit normals (object frame).
    signed_distance : callable, optional
        ``points (n, 3) -> (n,)`` metres, negative inside (e.g. a ``SignedDistanceGrid`` of the
        GP); without it only the table is avoided.
    table_z_obj : float, optional
        The table's height in the object frame.
    options : ApproachOptions
        Back-off, opening, margins, directions, spacing.
    """
    joints = hand.check_joints(joints, "joints")[0]
    T = np.asarray(hand2obj, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError("hand2obj must be a finite 4x4 transform")
    n = np.asarray(normals, dtype=np.float64)
    if n.shape != (len(fingers), 3):
        raise ValueError(f"normals must be ({len(fingers)}, 3), got {n.shape}")
    o = options
    backoff_m, open_m, margin_m, tolerance_m = o.backoff_m, o.open_m, o.margin_m, o.tolerance_m
    check_positive("backoff_m", backoff_m)
    check_nonnegative("open_m", open_m)
    check_nonnegative("open_margin_rad", o.open_margin_rad)
    check_nonnegative("margin_m", margin_m)
    check_nonnegative("tolerance_m", tolerance_m)
    directions = check_int("directions", o.directions, minimum=0)
    fr = [float(f) for f in o.open_fractions]
    if not fr or any(not (0.0 <= f <= 1.0) for f in fr):
        raise ValueError(f"open_fractions must be fractions in [0, 1], got {o.open_fractions}")
    if signed_distance is None and table_z_obj is None:
        raise ValueError("the approach needs a signed distance of the object, a table height or both")
    spacing_m = o.spacing_m

    R, p = T[:3, :3], T[:3, 3]
    palm_back = -R[:, 2]
    preferred = [palm_back, backoff_direction(R[:, 2], n), n.mean(axis=0)]
    first = np.array([d / np.linalg.norm(d) for d in preferred if np.linalg.norm(d) > 1e-9])
    spread = _sphere_directions(directions) if directions else np.zeros((0, 3))
    steps = np.linspace(0.0, backoff_m, SWEEP_STEPS)
    push_hand = -(n @ R)  # into the object, palm frame
    # the clearance asked for grows from -tolerance at the planned pose (where the palm may sit
    # close to the object) to margin_m at the pre-grasp pose
    need = margin_m * steps / backoff_m - tolerance_m

    def slack(pts: np.ndarray, low: float, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per direction, the smallest clearance beyond what is asked, and the smallest clearance;
        ``low`` the hand's exact lowest height at the planned pose (a translation moves it by
        the step's height, so the table needs no samples)."""
        P = pts[None, None] + steps[None, :, None, None] * dirs[:, None, None, :]  # (D, S, m, 3)
        c = np.full(P.shape[:2], np.inf)
        if signed_distance is not None:
            sd = np.asarray(signed_distance(P.reshape(-1, 3)), dtype=np.float64)
            c = sd.reshape(P.shape[:3]).min(axis=2)
        if table_z_obj is not None:
            c = np.minimum(c, low + steps[None, :] * dirs[:, None, 2] - table_z_obj)
        return (c - need).min(axis=1), c.min(axis=1)

    best = None
    for f in fr:
        q = open_pose(hand, joints, fingers, push_hand, f * open_m, o.open_margin_rad)
        pts = hand.surface_points(q, spacing_m).points[0] @ R.T + p  # at the planned pose
        low = float(hand.lowest_points(q, T)[0]) if table_z_obj is not None else 0.0
        for dirs in (first, spread):  # the preferred directions first, the spread only if needed
            if not len(dirs):
                continue
            sl, c = slack(pts, low, dirs)
            ok = sl >= 0
            if ok.any():  # clear sweeps: the one closest to the palm axis
                i = int(np.flatnonzero(ok)[np.argmax(dirs[ok] @ palm_back)])
                return Approach(q, dirs[i].copy(), float(backoff_m), f * open_m, float(c[i]))
            i = int(np.argmax(sl))  # else the least bad, over every opening
            if best is None or sl[i] > best[0]:
                best = (sl[i], Approach(q, dirs[i].copy(), float(backoff_m), f * open_m, float(c[i]), False))
    return best[1]

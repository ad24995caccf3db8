"""Finger-closing control under shape uncertainty (paper Sec. 5): pure math, no simulator.

Per contact finger, in the hand (palm) frame, the uncertainty-aware controller of eq. (25)

    dtheta = J^+ [ (1 - lam) K_P (x_d - x_c) + lam C_F (f_d - f_c) ] dt

mixes a position term and a force term by ``lam`` of eq. (26), the Gaussian of the position error
weighted by the inverse of the contact's positional covariance ``Sigma_cov``. The gains come from
the variances: ``K_P = alpha_p |Sigma_cov|^-1`` (eq. 27) and ``C_F = alpha_f |diag Sigma_fd|^-1``
(eq. 28). The bracket is a fingertip velocity (m/s); ``dt`` is the control period, and the joint
increment ``dtheta`` is added to the finger's position-servo targets.

Readings of the paper made here (each is a parameter in :class:`ControllerParams`):

* ``Sigma_cov`` (eq. 27). ``f_cov(p_i) f_w(p_i)`` is read as the covariance of the contact along its
  normal, ``s_i n n^T``, rotated into the hand frame, ``R (s_i n n^T) R^T``; its diagonal is
  ``s_i (R n)_k^2``. ``s_i`` is f_cov in metres squared: f_cov is the variance of the GP's signed
  distance in the normalized frame, where the distance falls from 0 on the surface to -1 at the
  centre, so ``s_i = f_cov * scale_m^2`` with ``scale_m`` the GP's normalization radius. A floor
  ``position_sigma_m^2`` on every axis keeps the inverse finite where the normal has no component
  and stands for what the shape variance leaves out: the object-pose accuracy of the vision system
  and the fingertip's own position error (both a few millimetres).
* ``Sigma_fd`` (eq. 28). The desired normal force of contact i has variance ``var_i`` (from the
  stated uncertainty of mass and friction, :func:`force_distribution`); along the push direction
  ``u`` in the hand frame its covariance is ``var_i u u^T``. The force sensor's own variance
  ``force_sigma_n^2`` is added on every axis (the error ``f_d - f_c`` contains it), which keeps the
  inverse finite.
* ``f_d - f_c``. Only the normal force is controlled (Sec. 6.5): both are taken along the planned
  push direction ``u = -R n`` (into the object), ``f_d - f_c = (|f_d| - f_touch) u``.
* *Which diagonal* (``ControllerParams.gain_axes``). Read literally, eqs. (27) and (28) take the
  diagonals of Sigma_cov and Sigma_fd in the hand frame (``"hand"``). Both covariances are
  ``a u u^T + b I`` about the contact's push direction u, so their hand-frame diagonals depend on
  how the contact happens to sit in the hand, and the force term ``C_F (f_d - f_c)`` of a force
  error along u does not point along u: where u is mostly along one hand axis, the diagonal is
  small on that axis (it carries f_d's variance) and large on the others, so the force term
  pushes the finger sideways more than into the surface (measured on an Allegro box trial: 0.14
  against 0.03 m/s per unit lam). ``"contact"`` takes the diagonals in each contact's own axes
  (u and two tangents, :func:`contact_axes`), where both covariances are diagonal: the gains are
  then ``alpha_p Sigma_cov^-1`` and ``alpha_f Sigma_fd^-1``, independent of the hand frame, and
  the force term acts along u with the gain ``alpha_f / (var_i + sigma_sensor^2)``
  (``"contact"``, the default since 2026-12-21, see :class:`ControllerParams`). All the
  diagonals (``sigma_cov``, ``sigma_fd``, ``K_P``, ``C_F``) are stored in the axes
  ``FingerTargets.axes`` they were taken in (the identity for ``"hand"``).

The position baseline (Sec. 6.5) drives every fingertip to ``x_d`` with one isotropic gain and
stops a finger for good once its contact force reaches ``stop_force_n`` (0.5 N in the paper) or it
is within ``reach_tol_m`` of ``x_d``. The paper's baseline is a PI controller, hand-tuned
(footnote 8): :func:`pi_velocity` adds ``k_i`` times the integral of the position error
(:func:`integrate_error`, clamped against wind-up) to the P term; ``k_i = 0`` (the default) is the
P controller of earlier releases. The grip regulator that holds the object while it is lifted and
shaken (shared by both controllers, standing in for the object-level impedance controller of the
paper's [6]) is the force term alone, squeezing only: ``grip_gain max(f_d - f_c, 0)`` along the
push direction for fingers in contact.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import numpy as np
from scipy.optimize import linprog, lsq_linear

from .._validation import as_points, as_unit_vectors, check_nonnegative, check_positive
from ..planning.wrenches import friction_cone_edges

__all__ = [
    "ControllerParams",
    "FingerTargets",
    "ForceDistribution",
    "ForceMargins",
    "PositionController",
    "UncertaintyController",
    "balanced_squeeze",
    "blend",
    "contact_axes",
    "damped_pinv",
    "finger_targets",
    "force_covariance",
    "force_distribution",
    "force_gain",
    "force_term_scale",
    "grip_velocity",
    "guarded_velocity",
    "integrate_error",
    "past_contact",
    "pi_velocity",
    "position_covariance",
    "position_gain",
    "posture_velocity",
    "search_distance",
    "tip_stiffness",
    "uncertainty_velocity",
]

GRAVITY_M_S2 = 9.81
GAIN_AXES = ("hand", "contact")


@dataclass(frozen=True)
class ControllerParams:
    """The controllers' constants (SI units; gains act on fingertip velocities).

    ``alpha_p`` (m^2/s) scales K_P of eq. (27): an axis with positional variance ``s`` (m^2) gets the
    gain ``alpha_p / s`` (1/s). ``alpha_f`` (N m/s) scales C_F of eq. (28): an axis with force
    variance ``v`` (N^2) gets ``alpha_f / v`` (m/(N s)). How they were chosen: ``alpha_p`` gives
    6 /s on an axis without shape uncertainty (``alpha_p / position_sigma_m^2``), a 3 cm gap closed
    in about half a second; ``alpha_f`` makes the force term's speed ``C_F (f_d - f_c)`` 5 mm/s
    per newton short on an axis whose desired force has a variance of 6 N^2 (a 10 N grip with the
    default mass and friction uncertainties) and the ``max_tip_speed`` cap where f_d is small and
    certain. A fifth of it (0.1 m/s for a certain 1 N) left fingers on uncertain contacts, whose
    f_d is large and uncertain, creeping in at 1-3 mm/s until the closing timed out; measured on
    the Allegro grasps of ``gpgrasp reproduce --quick`` (4 trials each): 27 % stable at 6e-3,
    44 % at 3e-2 and at 0.1. That choice looked at the grasps the reproduction then reports, so
    these defaults are not a fair comparison: ``gpgrasp tune-controllers`` tunes both controllers
    by one procedure and budget on a tuning set, and ``gpgrasp reproduce --gains`` reports with
    the tuned values on other objects. ``position_sigma_m`` and ``force_sigma_n``
    are the floors described in the module docstring; ``force_sigma_n`` is also the standard
    deviation of the simulated sensor noise (the paper's BioTac calibration: about 0.1 N normal).
    ``k_iso`` (1/s) is the position baseline's isotropic (proportional) gain; by default the gain
    the uncertainty-aware controller uses on an axis with no shape uncertainty,
    ``alpha_p / position_sigma_m^2``. ``k_i`` (1/s^2) is its integral gain (footnote 8: the
    paper's baseline is PI). With the P term alone a fingertip driven at ``v = k_iso e`` closes
    the gap exponentially but falls behind wherever the servo lags or joint friction holds it;
    the integral adds ``k_i`` times the accumulated error, so a lag that persists is made up.
    On a fingertip that follows its command, ``e'' + k_iso e' + k_i e = 0``: ``k_i = k_iso^2 / 4``
    (9 /s^2 at 6 /s) is critically damped, larger values overshoot (for a finger meeting a
    surface: press on past it until the stop force). The default 0 keeps the P baseline of
    earlier releases and their results; ``gpgrasp tune-controllers`` tunes it with the other
    gains. ``stop_force_n`` and ``reach_tol_m`` stop the baseline's fingers (Sec. 6.5: 0.5 N).
    ``max_tip_speed`` (m/s) caps every commanded fingertip velocity,
    ``max_joint_speed`` (rad/s) every joint's; ``damping`` (m) is the damped pseudo-inverse's.
    ``grip_gain`` (m/(N s)) is the grip regulator's (lift, hold, disturbances), one scalar: a
    grip must reach its f_d within a fraction of a second whatever the force's variance, which
    eq. (28)'s C_F, meant for the closing, does not give where f_d is uncertain (1 N short
    presses on at 2 cm/s).

    The guarded closing (:func:`search_distance`, :func:`guarded_velocity`): a finger that has come
    within ``reach_tol_m`` of its planned contact along its push direction without touching goes
    on along that direction, at ``search_speed`` (m/s) or faster, for at most ``search_sigmas`` standard
    deviations of eq. (27)'s Sigma_cov along the push direction, at least ``search_floor_m``.
    Three sigmas hold 99.7 % of where the GP puts the surface along the normal; the floor of 1 cm
    stands for what Sigma_cov leaves out besides its own floor (the object's pose error, +-5 mm
    in the trials, and the fingertip's). 2 cm/s covers a 1.5 cm search (3 x the 5 mm floor of
    ``position_sigma_m``) in 0.75 s and moves 0.2 mm per control period, so the first touch
    does not knock the object away.

    ``approach_speed`` (m/s; None: off) is the guarded closing's floor before the contact: a
    finger that has not touched and is still short of its planned contact (by more than
    ``reach_tol_m`` along its push direction) moves along the push direction at least that fast
    (the law's own component kept where faster; a baseline finger the law stopped stays
    stopped). Eq. (25) closes an uncertain contact slowly: where the GP's variance is large,
    K_P of eq. (27) is small and C_F of eq. (28) too (an uncertain f_d), and a finger 5 cm out
    crept in at 1-2 cm/s falling to a few mm/s, still 14 mm short of its point when the closing
    timed out at 3 s (the Barrett's cylinder, touch benchmark's seed 1: "finger stopped short",
    two fingers lifting and dropping the object). The robot's pads tell it that the finger
    touches nothing yet, so the floor is safe for the same reason as the search's speed.
    2 cm/s by default since the seventeenth session (2026-12-25), the search's speed, not tuned: on
    the touch benchmark's tuning seed 1 (``bench_touch.py --json --seed 1 --explore 0``, every
    built-in and shared object, both hands, S_thresh 0.10, 10 trials per row) single shots lifted
    86 of 170 against 74 off (the Barrett's cylinder 6 against 0, its box 10 against 3), after
    re-grasps 108 against 99; on the synthesis tuning set (``bench_synthesis.py --seeds 12
    --starts 64 --execute 5 --grasps 3 --workers 1 --seed 0|1 --objects cylinder jug
    spray_bottle sphere box``, S_thresh 0.03) the hand route lifted 144 of 220 trials against
    138, the paper's route 93 of 180 against 95.

    ``bounded_step`` (off by default): where the free solution of eq. (25) drives a joint past a
    limit it sits on, the step is the least motion within the limits
    (:func:`bounded_joint_velocity`) instead of a second solve without the joints driven in,
    which stalls a finger whose way on needs a joint to give back (the Allegro's middle finger
    on the synthesis tuning set's box, seed 1: proximal joint on its upper limit, both distal
    joints on their lower ones, 9 mm short of its contact). Off: on the synthesis tuning set
    (the command above) 144 of 220 hand-route trials against 142 off, the paper's route 93
    against 94; on the touch benchmark's seed 1 87 single shots and 110 after re-grasps
    against 86 and 105; on the synthesis evaluation (seed 2) and the touch evaluation (seed 0)
    the same totals as off (Allegro 118 of 250, Barrett 75 of 100; 45 and 78 of 170); but the
    re-grasp after a deliberate miss (``tests/experiments/test_regrasp.py``) lifted in 1 of 3
    seeds against 2 of 3 (seed 1's last round, its index on its limits).

    ``press_m`` (m) puts each finger's desired position ``x_d`` that far past its planned contact
    along the push direction, inside the surface, for both controllers. Planned on the surface,
    ``x_d`` is where the position term stops: a finger whose surface lies a millimetre beyond the
    plan stops short of it, where the weak force term along the push direction (eq. 28's C_F is
    smallest on the axis that carries f_d's variance) balances the position term pulling back.
    Off (0) by default: on the tuning set (built-in objects, seeds 0 and 1, Allegro at kp 24,
    3 grasps x 5 trials) 2 mm lifted 58 of 150 trials on the hand route against 59, and 44 of
    110 on the paper's route against 39; 4 mm 52 and 49.

    ``force_loop_gain`` (None: off) bounds every force term (eq. 25's, the grip regulator's) by
    the finger's own stiffness. A finger pressing on a surface through position servos of
    stiffness ``kp`` per joint raises its force by ``k_u = 1 / (u^T J kp^-1 J^T u)`` newtons per
    metre its servo targets move along the push direction ``u``
    (:func:`tip_stiffness`); a force term of gain ``c`` (m/(N s)) run every ``dt`` then closes
    ``c k_u dt`` of a force error per period: above 1 it overshoots, above 2 it diverges. The
    force term's gain along ``u`` is scaled down to at most ``force_loop_gain / (k_u dt)``
    (:func:`force_term_scale`). Eq. (28)'s C_F knows the force's variance, not the finger: on
    the Allegro at kp = 24 N m/rad, ``k_u`` is 2,000-3,000 N/m and C_F 0.2-3 m/(N s) on a
    low-variance contact, 5-70 times over the bound, and a finger that touched rang between 0
    and 8 N. 0.5 closes half the error per period. Off by default: on the tuning set (built-in
    objects, seeds 0 and 1, Allegro at kp 24, 3 grasps x 5 trials) 0.5 lifted 56 of 150 trials on
    the hand route against 59 off, 29 of 110 against 39 on the paper's; with x_d moved to where
    each finger touched, 4 and 6 against 10 and 7 on seed 0's cylinder and jug. The ringing it
    removes costs less than the slower squeeze it brings.

    ``gain_axes`` (``"hand"`` or ``"contact"``): the axes in which eqs. (26)-(28) take their
    diagonals (module docstring). ``"hand"`` is the paper's hand frame; ``"contact"`` each
    contact's own axes (push direction and two tangents), where the force term pushes along the
    contact normal and the gains do not depend on how the contact sits in the hand.
    ``"contact"`` by default since 2026-12-21. At the synthesized grasps' configurations the
    hand-frame force term points 66-78 degrees away from the push direction (a coffee-can trial:
    the index went 9 mm sideways, 3 mm past x_d, and touched nothing). On the tuning set
    (built-in objects, seeds 0 and 1, Allegro at kp 24, 3 grasps x 5 trials, contacts 3.5 cm
    apart) ``"contact"`` lifted 70 of 150 trials on the hand route against 58: "finger missed"
    15 against 64, dropped 45 against 9 (with the balanced fallback forces 54). With contacts
    4.5 cm apart: 75 against 70. Measured earlier, before the exact table and the wider contacts:
    52 against 59 on the hand route, 39 against 39 of 110 on the paper's.

    ``posture_gain`` (1/s; None: off) adds a null-space term to each redundant finger's closing
    (:func:`posture_velocity`, more joints than the tip's three coordinates: the Allegro's
    fingers, not the Barrett's) until it touches: its joints pulled toward the planned ones at
    that rate, its tip's velocity unchanged. Eq. (25) fixes the tip; the least-motion J^+ picks
    the joints, and on a redundant finger that is not the configuration the plan checked for
    collisions: on the jug's tuning view the Allegro's middle finger, opened mostly by its distal
    joint, closed with its two distal joints held on their lower limits (the solution drove them
    further in, :meth:`_Closing.step`) and its medial link on the rim, 28 mm short ("finger
    stopped short"); at 2 /s it ends 4 mm from its planned point. Off by default: on the tuning
    set (built-in objects, seeds 0 and 1, Allegro, 3 grasps x 5 trials: ``bench_synthesis.py
    --seeds 12 --starts 64 --execute 5 --grasps 3 --hands allegro --seed 0|1 --objects cylinder
    jug spray_bottle sphere box --trial-set controller.posture_gain=2``) "stopped short" fell from
    14 to 4, but drops and slips rose from 10 to 35, and the hand route lifted 68 of 130 trials
    against 91, the paper's route 49 of 110 against 59 (acting after the touch as well: 69 and
    48). The grasps the plan makes hold less often than what the least-motion closing makes of
    them: the spray bottle's first grasp on seed 0, closed as planned, slipped in 5 of 5 trials
    (eq. 28 asks 70 N of the thumb there, over its 7.8 N), where the index, stopped short, left
    a thumb-middle pinch that held 5 of 5.
    """

    alpha_p: float = 1.5e-4
    alpha_f: float = 3.0e-2
    position_sigma_m: float = 0.005
    force_sigma_n: float = 0.1
    k_iso: float | None = None
    k_i: float = 0.0
    stop_force_n: float = 0.5
    reach_tol_m: float = 0.002
    max_tip_speed: float = 0.1
    max_joint_speed: float = 1.5
    damping: float = 0.01
    grip_gain: float = 0.02
    search_sigmas: float = 3.0
    search_floor_m: float = 0.01
    search_speed: float = 0.02
    approach_speed: float | None = 0.02
    bounded_step: bool = False
    press_m: float = 0.0
    force_loop_gain: float | None = None
    gain_axes: str = "contact"
    posture_gain: float | None = None

    def __post_init__(self):
        for name in (
            "alpha_p",
            "alpha_f",
            "position_sigma_m",
            "stop_force_n",
            "reach_tol_m",
            "grip_gain",
            "search_speed",
        ):
            check_positive(name, getattr(self, name))
        for name in ("max_tip_speed", "max_joint_speed", "damping"):
            check_positive(name, getattr(self, name))
        check_nonnegative("force_sigma_n", self.force_sigma_n)
        check_nonnegative("k_i", self.k_i)
        check_nonnegative("search_sigmas", self.search_sigmas)
        check_nonnegative("search_floor_m", self.search_floor_m)
        check_nonnegative("press_m", self.press_m)
        if self.force_loop_gain is not None:
            check_positive("force_loop_gain", self.force_loop_gain)
        if self.gain_axes not in GAIN_AXES:
            raise ValueError(f"gain_axes must be one of {GAIN_AXES}, got {self.gain_axes!r}")
        if self.k_iso is not None:
            check_positive("k_iso", self.k_iso)
        if self.posture_gain is not None:
            check_positive("posture_gain", self.posture_gain)
        if self.approach_speed is not None:
            check_positive("approach_speed", self.approach_speed)
        if not isinstance(self.bounded_step, bool):
            raise ValueError(f"bounded_step must be True or False, got {self.bounded_step!r}")

    @property
    def isotropic_gain(self) -> float:
        """The position baseline's gain (1/s)."""
        return self.k_iso if self.k_iso is not None else self.alpha_p / self.position_sigma_m**2

    def to_dict(self) -> dict:
        d = asdict(self)
        d["isotropic_gain"] = self.isotropic_gain
        return d

    @classmethod
    def from_dict(cls, d: dict | None) -> ControllerParams:
        d = dict(d or {})
        d.pop("isotropic_gain", None)
        try:
            return cls(**d)
        except TypeError as exc:
            raise ValueError(f"unknown controller parameter: {exc}") from None


# ----------------------------------------------------------------------------- eqs. (26)-(28)
def contact_axes(push_dirs) -> np.ndarray:
    """(k, 3, 3) orthonormal axes per contact, rows ``u, t1, t2``: the unit push direction ``u``
    and two tangents (``t1`` the hand axis least aligned with u, made orthogonal to it), a
    right-handed frame. Rotating a vector by it gives its components along u and the tangents."""
    u = as_unit_vectors("push_dirs", push_dirs)
    pick = np.eye(3)[np.argmin(np.abs(u), axis=1)]
    t1 = pick - np.sum(pick * u, axis=1, keepdims=True) * u
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(u, t1)
    return np.stack([u, t1, t2], axis=1)


def _in_axes(v, axes) -> np.ndarray:
    """Vectors (k, 3) expressed in per-row ``axes`` (k, 3, 3), or unchanged where ``axes`` is None."""
    v = np.atleast_2d(np.asarray(v, dtype=np.float64))
    return v if axes is None else np.einsum("kij,kj->ki", np.asarray(axes, dtype=np.float64), v)


def _from_axes(v, axes) -> np.ndarray:
    """The inverse of :func:`_in_axes`: components along ``axes`` back to the hand frame."""
    v = np.atleast_2d(np.asarray(v, dtype=np.float64))
    return v if axes is None else np.einsum("kji,kj->ki", np.asarray(axes, dtype=np.float64), v)


def position_covariance(
    variance, normals, obj2hand_R, scale_m: float, sigma_floor_m: float, axes=None
) -> np.ndarray:
    """Diagonal of ``Sigma_cov`` (k, 3) in m^2, hand frame (eq. 27; see the module docstring), or
    in the per-contact ``axes`` (k, 3, 3) given (:func:`contact_axes`).

    Parameters
    ----------
    variance : array (k,)
        f_cov at the contacts (the GP's normalized units).
    normals : array (k, 3)
        Unit outward normals f_w / |f_w| in the object frame.
    obj2hand_R : array (3, 3)
        Rotation from the object frame into the hand frame.
    scale_m, sigma_floor_m : float
        The GP's normalization radius (metres per normalized unit) and the floor on every axis.
    """
    var = np.asarray(variance, dtype=np.float64).reshape(-1)
    n = as_unit_vectors("normals", normals, count=len(var))
    if (var < 0).any() or not np.isfinite(var).all():
        raise ValueError(f"variance must be finite and >= 0, got {var.tolist()}")
    check_positive("scale_m", scale_m)
    check_nonnegative("sigma_floor_m", sigma_floor_m)
    n_hand = _in_axes(n @ np.asarray(obj2hand_R, dtype=np.float64).T, axes)
    s_m2 = var * scale_m**2
    return np.abs(s_m2[:, None] * n_hand**2) + sigma_floor_m**2  # |diag(R s n n^T R^T)|


def position_gain(sigma_cov, alpha_p: float) -> np.ndarray:
    """K_P = alpha_p |Sigma_cov|^-1, eq. (27): diagonal (k, 3) from the diagonal of Sigma_cov."""
    s = np.asarray(sigma_cov, dtype=np.float64)
    if not (s > 0).all():
        raise ValueError("Sigma_cov must be positive on every axis (give a floor)")
    return check_positive("alpha_p", alpha_p) / np.abs(s)


def force_covariance(force_variance, push_dirs_hand, sigma_sensor_n: float, axes=None) -> np.ndarray:
    """Diagonal of ``Sigma_fd`` (k, 3) in N^2, hand frame: ``var_i u_k^2 + sigma_sensor^2``; in
    the per-contact ``axes`` (k, 3, 3) given, u's components along them."""
    var = np.asarray(force_variance, dtype=np.float64).reshape(-1)
    u = _in_axes(as_unit_vectors("push_dirs_hand", push_dirs_hand, count=len(var)), axes)
    check_nonnegative("sigma_sensor_n", sigma_sensor_n)
    return var[:, None] * u**2 + sigma_sensor_n**2


def force_gain(sigma_fd, alpha_f: float) -> np.ndarray:
    """C_F = alpha_f |diag(Sigma_fd)|^-1, eq. (28): diagonal (k, 3)."""
    s = np.asarray(sigma_fd, dtype=np.float64)
    if not (s > 0).all():
        raise ValueError("Sigma_fd must be positive on every axis (give the sensor's variance)")
    return check_positive("alpha_f", alpha_f) / np.abs(s)


def blend(x_d, x_c, sigma_cov, axes=None) -> np.ndarray:
    """lam of eq. (26) for each finger (k,): exp(-1/2 e^T Sigma_cov^-1 e), e = x_d - x_c.

    ``sigma_cov`` is the diagonal (k, 3) of Sigma_cov, in the hand frame or in the per-contact
    ``axes`` (k, 3, 3) given. lam is 1 at x_c = x_d and falls with the uncertainty-weighted
    distance.
    """
    e = _in_axes(np.asarray(x_d, dtype=np.float64) - np.asarray(x_c, dtype=np.float64), axes)
    s = np.atleast_2d(np.asarray(sigma_cov, dtype=np.float64))
    return np.exp(-0.5 * np.sum(e * e / s, axis=1))


def uncertainty_velocity(
    x_d, x_c, f_d, f_c, push_dirs, K_P, C_F, sigma_cov, force_scale=None, axes=None
) -> tuple[np.ndarray, np.ndarray]:
    """The bracket of eq. (25) for k fingers: fingertip velocities (k, 3) and lam (k,).

    ``x_d``, ``x_c`` (k, 3) metres; ``f_d`` desired and ``f_c`` measured normal forces (k,) in
    newtons along the unit push directions ``push_dirs`` (k, 3); ``K_P``, ``C_F``, ``sigma_cov`` the
    diagonals (k, 3) of eqs. (27), (28) and (26). All in the hand frame, the diagonals in the
    per-contact ``axes`` (k, 3, 3) where given (``ControllerParams.gain_axes``); the velocities
    are returned in the hand frame. ``force_scale`` (k,), optional, multiplies each finger's
    force term (:func:`force_term_scale`).
    """
    x_d = np.atleast_2d(np.asarray(x_d, dtype=np.float64))
    x_c = np.atleast_2d(np.asarray(x_c, dtype=np.float64))
    lam = blend(x_d, x_c, sigma_cov, axes)
    df = (np.asarray(f_d, dtype=np.float64) - np.asarray(f_c, dtype=np.float64)).reshape(-1, 1)
    force = C_F * (df * _in_axes(push_dirs, axes))
    if force_scale is not None:
        force = np.asarray(force_scale, dtype=np.float64).reshape(-1, 1) * force
    v = (1.0 - lam)[:, None] * K_P * _in_axes(x_d - x_c, axes) + lam[:, None] * force  # eq. (25)
    return _from_axes(v, axes), lam


def grip_velocity(f_d, f_c, push_dirs, gain, in_contact) -> np.ndarray:
    """The grip regulator (k, 3) m/s: the force term, squeezing only, for fingers ``in_contact``.

    A finger below its f_d presses on at ``gain (f_d - f_c)`` along its push direction (``gain``
    in m/(N s), a scalar or per axis); one above it holds (a grip that
    relaxes while the object is lifted can lose it), and fingers out of contact hold.
    """
    df = np.maximum(np.asarray(f_d, dtype=np.float64) - np.asarray(f_c, dtype=np.float64), 0.0).reshape(-1, 1)
    v = gain * (df * push_dirs)
    return np.where(np.asarray(in_contact, dtype=bool)[:, None], v, 0.0)


def tip_stiffness(J, push_dirs, servo_kp) -> np.ndarray:
    """(k,) N/m: how fast each fingertip's force along its push direction rises per metre its
    servo targets move along it, ``1 / (u^T J diag(kp)^-1 J^T u)`` for the Jacobians ``J``
    (k, 3, n) of the finger's joints, unit push directions ``u`` (k, 3) and the joints' servo
    stiffness ``servo_kp`` (n,) N m/rad (inf: a rigid joint). A finger whose joints cannot move
    along u is infinitely stiff there."""
    J = np.asarray(J, dtype=np.float64)
    u = np.atleast_2d(np.asarray(push_dirs, dtype=np.float64))
    kp = np.asarray(servo_kp, dtype=np.float64)
    if (kp <= 0).any() or np.isnan(kp).any():
        raise ValueError("servo_kp must be > 0 (inf for a rigid joint)")
    Ju = np.einsum("kij,ki->kj", J, u)  # (k, n): u^T J
    compliance = np.sum(Ju * Ju / kp, axis=1)  # u^T J kp^-1 J^T u (m/N)
    with np.errstate(divide="ignore"):
        return np.where(compliance > 0, 1.0 / np.maximum(compliance, 1e-300), np.inf)


def force_term_scale(gain_along_u, stiffness, dt: float, loop_gain: float) -> np.ndarray:
    """(k,) factors in (0, 1] for the force terms whose gains along the push directions are
    ``gain_along_u`` (k,) m/(N s): ``min(1, loop_gain / (gain k_u dt))`` with ``stiffness`` k_u
    (k,) N/m (:func:`tip_stiffness`), so that no force term closes more than ``loop_gain`` of its
    error per control period ``dt``."""
    c = np.asarray(gain_along_u, dtype=np.float64)
    k_u = np.asarray(stiffness, dtype=np.float64)
    check_positive("dt", dt)
    check_positive("loop_gain", loop_gain)
    per_period = c * k_u * dt
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.where(per_period > loop_gain, loop_gain / per_period, 1.0)
    return np.nan_to_num(scale, nan=1.0)


def search_distance(sigma_cov, push_dirs, n_sigma: float, floor_m: float, axes=None) -> np.ndarray:
    """How far past its planned contact a finger searches along its push direction (k,) metres:
    ``n_sigma`` standard deviations of eq. (27)'s Sigma_cov along the push direction u,
    ``sqrt(u^T Sigma_cov u)`` (``sigma_cov`` its diagonal (k, 3), in the per-contact ``axes``
    where given), at least ``floor_m``."""
    s = np.atleast_2d(np.asarray(sigma_cov, dtype=np.float64))
    u = _in_axes(push_dirs, axes)
    check_nonnegative("n_sigma", n_sigma)
    check_nonnegative("floor_m", floor_m)
    return np.maximum(n_sigma * np.sqrt(np.sum(s * u * u, axis=1)), floor_m)


def past_contact(x_d, x_c, push_dirs) -> np.ndarray:
    """(k,) metres the fingertips ``x_c`` lie past their planned contacts ``x_d`` along the unit push
    directions (negative: short of them)."""
    d = np.atleast_2d(np.asarray(x_c, dtype=np.float64)) - np.atleast_2d(np.asarray(x_d, dtype=np.float64))
    return np.sum(d * np.atleast_2d(push_dirs), axis=1)


def guarded_velocity(v, push_dirs, searching, speed: float) -> np.ndarray:
    """The guarded closing's fingertip velocities (k, 3): the controller's ``v``, with at least
    ``speed`` along the push direction for the fingers ``searching`` for their contact (the law's
    own component along it where faster, its other components kept)."""
    u = np.asarray(push_dirs, dtype=np.float64)
    along = np.sum(v * u, axis=1, keepdims=True)
    boosted = v + np.maximum(speed - along, 0.0) * u
    return np.where(np.asarray(searching, dtype=bool)[:, None], boosted, v)


def pi_velocity(e, integral, k_p: float, k_i: float) -> np.ndarray:
    """The PI baseline's fingertip velocities (k, 3) m/s (Sec. 6.5, footnote 8):
    ``k_p e + k_i integral``, with ``e = x_d - x_c`` (k, 3) metres, ``integral`` its time integral
    (k, 3) m s, ``k_p`` (1/s) and ``k_i`` (1/s^2) isotropic."""
    check_nonnegative("k_p", k_p)
    check_nonnegative("k_i", k_i)
    return k_p * np.asarray(e, dtype=np.float64) + k_i * np.asarray(integral, dtype=np.float64)


def integrate_error(integral, e, dt: float, k_i: float, v_max: float, active) -> np.ndarray:
    """The integral of the position error advanced one control period (k, 3) m s.

    The fingers ``active`` (k,) bool add ``e dt``, the others keep theirs; each finger's integral
    is then clamped to norm ``v_max / k_i`` (anti-wind-up: the integral term alone never asks for
    more than ``v_max``, the tip-speed cap, which no command exceeds anyway). With ``k_i = 0`` the
    integral is not needed and stays zero.
    """
    integral = np.asarray(integral, dtype=np.float64)
    if k_i <= 0:
        return np.zeros_like(integral)
    check_positive("dt", dt)
    act = np.asarray(active, dtype=bool)[:, None]
    out = integral + np.where(act, np.asarray(e, dtype=np.float64) * dt, 0.0)
    return _clip_norm(out, check_positive("v_max", v_max) / k_i)


def damped_pinv(J: np.ndarray, damping: float) -> np.ndarray:
    """J^+ = J^T (J J^T + damping^2 I)^-1 for J (..., 3, n): (..., n, 3)."""
    J = np.asarray(J, dtype=np.float64)
    JJt = J @ np.swapaxes(J, -1, -2)
    eye = np.eye(J.shape[-2])
    return np.swapaxes(J, -1, -2) @ np.linalg.inv(JJt + damping**2 * eye)


def bounded_joint_velocity(J, v, damping: float, at_lower, at_upper) -> np.ndarray:
    """Eq. (25)'s joint velocity for one finger (n,) that never drives a joint past a limit it
    sits on: ``argmin |J w - v|^2 + damping^2 |w|^2`` subject to ``w_j >= 0`` for the joints
    ``at_lower`` (n,) bool and ``w_j <= 0`` for those ``at_upper``, the damped least-motion
    solution ``J^+ v`` (:func:`damped_pinv`) wherever it keeps to them. Exact: the objective is
    convex, so its minimum lies on a face where some of the m constrained joints are held at 0
    and the rest are free, and it is the best feasible one of the 2^m faces' unconstrained
    minima (m <= 4 on the built-in hands: at most 16 3x3 solves).

    Dropping the joints the free solution drives into their limits and solving once more (one
    step of this) stalls a finger whose way on needs one of its joints to give back: the
    Allegro's middle finger with its proximal joint on its upper limit and its two distal joints
    on their lower ones, 9 mm short of its planned contact, where flexing the distal joints
    while the proximal one gives way still reaches it."""
    J = np.asarray(J, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    lo, hi = np.asarray(at_lower, dtype=bool), np.asarray(at_upper, dtype=bool)
    cons = np.flatnonzero(lo | hi)
    sign = np.where(lo, 1.0, -1.0)  # sign * w >= 0 on the constrained joints
    n = J.shape[1]
    held = ((np.arange(2 ** len(cons))[:, None] >> np.arange(len(cons))) & 1).astype(bool)
    free = np.ones((len(held), n), dtype=bool)
    free[:, cons] = ~held  # (faces, n): the joints each face leaves free
    Jf = J[None] * free[:, None, :]  # held joints' columns zeroed: their w is 0
    A = Jf @ np.swapaxes(Jf, 1, 2) + damping**2 * np.eye(J.shape[0])
    rhs = np.broadcast_to(v, (len(held), len(v)))[..., None]
    w = (np.swapaxes(Jf, 1, 2) @ np.linalg.solve(A, rhs))[..., 0]  # each face's damped J^+ v
    feasible = np.all(sign[cons] * w[:, cons] >= -1e-12, axis=1)
    cost = np.sum((w @ J.T - v) ** 2, axis=1) + damping**2 * np.sum(w**2, axis=1)
    return w[int(np.argmin(np.where(feasible, cost, np.inf)))]


def posture_velocity(J, q, q_star, gain: float, damping: float) -> np.ndarray:
    """The closing's null-space term for one finger (n,): ``(I - J^+ J) gain (q* - q)``, the pull
    of its joints ``q`` toward the planned ``q*`` projected onto the null space of its tip
    Jacobian ``J`` (3, n; ``J^+`` the damped pseudo-inverse), so that the tip's velocity is not
    changed (up to the damping) while the joints the tip's position leaves free move toward the
    configuration the planner checked (see ``ControllerParams.posture_gain``)."""
    J = np.asarray(J, dtype=np.float64)
    N = np.eye(J.shape[1]) - damped_pinv(J, damping) @ J
    return N @ (gain * (np.asarray(q_star, dtype=np.float64) - np.asarray(q, dtype=np.float64)))


def _clip_norm(v: np.ndarray, vmax: float) -> np.ndarray:
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    return v * np.minimum(1.0, vmax / np.maximum(norm, 1e-12))


# ----------------------------------------------------------------------------- desired forces
@dataclass(frozen=True)
class ForceDistribution:
    """Desired normal forces ``f_d`` (k,) in N and their variances ``variance`` (k,) in N^2.

    The smallest largest normal force, inside the linearized friction cones (coefficient ``mu``),
    for which the contacts hold ``safety`` times the object's weight; ``variance`` propagates the
    stated relative uncertainties of mass and friction (central differences of the optimum).
    """

    f_d: np.ndarray
    variance: np.ndarray
    mass_kg: float
    mu: float
    safety: float
    mass_rel_sigma: float
    mu_rel_sigma: float

    def to_dict(self) -> dict:
        return {
            "f_d_n": self.f_d.tolist(),
            "variance_n2": self.variance.tolist(),
            "mass_kg": self.mass_kg,
            "mu": self.mu,
            "safety": self.safety,
            "mass_rel_sigma": self.mass_rel_sigma,
            "mu_rel_sigma": self.mu_rel_sigma,
        }


def balanced_squeeze(normals, total_n: float, f_min_n: float) -> np.ndarray:
    """(k,) normal forces along the inward unit normals ``-normals`` (k, 3) that sum to ``total_n``
    newtons, each at least ``f_min_n``, with the smallest net force ``|sum_i f_i n_i|``: a
    bounded least-squares problem, the sum held by a heavily weighted row. Contacts whose normals
    can cancel (any grasp in frictionless closure in the plane of its normals) get a net force of
    zero; the others the least one."""
    n = as_unit_vectors("normals", normals)
    k = len(n)
    if total_n < k * f_min_n:
        raise ValueError(f"total force {total_n} N is below {k} x f_min_n = {k * f_min_n} N")
    w = 100.0
    A = np.vstack([n.T, w * np.ones((1, k))])
    b = np.concatenate([np.zeros(3), [w * total_n]])
    sol = lsq_linear(A, b, bounds=(f_min_n, np.inf), method="bvls")
    return sol.x * (total_n / sol.x.sum())


def _min_max_normal_forces(P, N, com, g_dir, weight_n, mu, m, f_min):
    """LP: min t + eps sum N_i s.t. contact forces balance ``weight_n`` along ``g_dir``, N_i <= t."""
    k = len(P)
    E = friction_cone_edges(N, mu, m)  # (k, m, 3), unit normal component along -n
    r = P - com
    F = E.reshape(-1, 3).T  # (3, k m)
    T = np.cross(np.repeat(r, m, axis=0), E.reshape(-1, 3)).T  # (3, k m)
    n_var = k * m + 1
    A_eq = np.zeros((6, n_var))
    A_eq[:3, :-1] = F
    A_eq[3:, :-1] = T
    b_eq = np.concatenate([-weight_n * g_dir, np.zeros(3)])  # sum f = -W g_dir (holds the weight)
    # torques are in N m; scale them by the object's size so that both rows weigh alike
    L = max(float(np.linalg.norm(r, axis=1).max()), 1e-3)
    A_eq[3:] /= L
    A_ub = np.zeros((2 * k, n_var))
    for i in range(k):
        A_ub[i, i * m : (i + 1) * m] = 1.0  # N_i - t <= 0
        A_ub[i, -1] = -1.0
        A_ub[k + i, i * m : (i + 1) * m] = -1.0  # -N_i <= -f_min
    b_ub = np.concatenate([np.zeros(k), -f_min * np.ones(k)])
    c = np.zeros(n_var)
    c[-1] = 1.0
    c[:-1] = 1e-3
    res = linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=b_eq, bounds=(0, None), method="highs")
    if res.status != 0:
        return None
    a = res.x[:-1].reshape(k, m)
    return a.sum(axis=1)


@dataclass(frozen=True)
class ForceMargins:
    """How much the desired forces of eq. (28) hold beyond the bare weight: ``safety`` times the
    weight (1.5: a grasp that just holds the weight drops at the first jolt), at least ``f_min_n``
    on every contact (0.3 N: keeps each finger pressing, above the touch sensors' noise), with
    friction cones of ``cone_edges`` edges (8, as the planner's)."""

    safety: float = 1.5
    f_min_n: float = 0.3
    cone_edges: int = 8


def force_distribution(
    contacts_m,
    normals,
    *,
    mass_kg: float,
    mu: float,
    com_m,
    gravity_dir=(0.0, 0.0, -1.0),
    mass_rel_sigma: float = 0.1,
    mu_rel_sigma: float = 0.2,
    margins: ForceMargins | None = None,
) -> ForceDistribution:
    """Desired contact normal forces that hold the object, and their variances.

    Parameters
    ----------
    contacts_m, normals : arrays (k, 3)
        Contacts (metres) and unit outward normals, in the object frame.
    mass_kg, mu : float
        The object's mass and the friction coefficient assumed (the planner's).
    com_m : array (3,)
        The centre of mass assumed, object frame.
    gravity_dir : array (3,)
        Direction of gravity in the object frame.
    mass_rel_sigma, mu_rel_sigma : float
        Stated relative standard deviations of mass and friction.
    margins : ForceMargins, optional
        The safety factor, the least force of every contact and the cones' edges.
    """
    P = as_points("contacts_m", contacts_m)
    N = as_unit_vectors("normals", normals, count=len(P))
    mass_kg = check_positive("mass_kg", mass_kg)
    mu = check_positive("mu", mu)
    margins = margins or ForceMargins()
    safety = check_positive("safety", margins.safety)
    f_min_n = check_nonnegative("f_min_n", margins.f_min_n)
    cone_edges = margins.cone_edges
    mass_rel_sigma = check_nonnegative("mass_rel_sigma", mass_rel_sigma)
    mu_rel_sigma = check_nonnegative("mu_rel_sigma", mu_rel_sigma)
    com = np.asarray(com_m, dtype=np.float64).reshape(3)
    g = as_unit_vectors("gravity_dir", gravity_dir)[0]

    def solve(mass, friction):
        return _min_max_normal_forces(
            P, N, com, g, safety * mass * GRAVITY_M_S2, friction, cone_edges, f_min_n
        )

    f_d = solve(mass_kg, mu)
    if f_d is None:
        raise ValueError(
            f"the {len(P)} contacts cannot hold the object's weight within friction cones of mu = {mu:g}: "
            "the grasp is not in frictional form closure there"
        )
    var = np.zeros(len(P))
    for value, rel, which in ((mass_kg, mass_rel_sigma, "mass"), (mu, mu_rel_sigma, "mu")):
        if rel == 0:
            continue
        lo, hi = value * (1 - rel), value * (1 + rel)
        args_lo = (lo, mu) if which == "mass" else (mass_kg, lo)
        args_hi = (hi, mu) if which == "mass" else (mass_kg, hi)
        f_lo, f_hi = solve(*args_lo), solve(*args_hi)
        if f_lo is not None and f_hi is not None:
            d = 0.5 * (f_hi - f_lo)
        elif f_hi is not None:  # one-sided where the lower value loses closure
            d = f_hi - f_d
        elif f_lo is not None:
            d = f_d - f_lo
        else:
            d = np.zeros(len(P))
        var += d**2
    return ForceDistribution(
        f_d=f_d,
        variance=var,
        mass_kg=mass_kg,
        mu=mu,
        safety=safety,
        mass_rel_sigma=mass_rel_sigma,
        mu_rel_sigma=mu_rel_sigma,
    )


# ----------------------------------------------------------------------------- per-grasp targets
@dataclass(frozen=True)
class FingerTargets:
    """What the closing controllers need for one grasp, per contact finger, in the hand frame.

    ``x_d`` (k, 3) planned contacts (m); ``push`` (k, 3) unit push directions ``-R n``; ``f_d`` (k,)
    desired normal forces (N); ``sigma_cov`` (k, 3) the diagonal of Sigma_cov (m^2); ``sigma_fd``
    (k, 3) the diagonal of Sigma_fd (N^2); ``K_P`` (1/s) and ``C_F`` (m/(N s)) the diagonal gains of
    eqs. (27) and (28). The diagonals are taken in ``axes`` (k, 3, 3), rows the axes in the hand
    frame: None for the hand frame itself, else each contact's (:func:`contact_axes`).
    """

    x_d: np.ndarray
    push: np.ndarray
    f_d: np.ndarray
    sigma_cov: np.ndarray
    sigma_fd: np.ndarray
    K_P: np.ndarray
    C_F: np.ndarray
    axes: np.ndarray | None = None

    def to_dict(self) -> dict:
        return {k: None if v is None else v.tolist() for k, v in self.__dict__.items()}

    def gain_along_push(self) -> np.ndarray:
        """(k,) m/(N s): the force gain along each push direction, ``u^T C_F u``."""
        return np.sum(self.C_F * _in_axes(self.push, self.axes) ** 2, axis=1)


def finger_targets(
    contacts_m,
    normals,
    variance,
    hand2obj,
    scale_m: float,
    forces: ForceDistribution,
    params: ControllerParams,
) -> FingerTargets:
    """x_d, f_d, the covariances and the gains of eqs. (26)-(28) for one grasp and hand pose; x_d
    lies ``params.press_m`` past the planned contacts along their push directions."""
    P = as_points("contacts_m", contacts_m)
    N = as_unit_vectors("normals", normals, count=len(P))
    T = np.asarray(hand2obj, dtype=np.float64)
    R_oh = T[:3, :3].T  # object -> hand
    push = -(N @ R_oh.T)
    x_d = (P - T[:3, 3]) @ R_oh.T + params.press_m * push
    axes = contact_axes(push) if params.gain_axes == "contact" else None
    s_cov = position_covariance(variance, N, R_oh, scale_m, params.position_sigma_m, axes)
    s_fd = force_covariance(forces.variance, push, params.force_sigma_n, axes)
    return FingerTargets(
        x_d=x_d,
        push=push,
        f_d=np.asarray(forces.f_d, dtype=np.float64).copy(),
        sigma_cov=s_cov,
        sigma_fd=s_fd,
        K_P=position_gain(s_cov, params.alpha_p),
        C_F=force_gain(s_fd, params.alpha_f),
        axes=axes,
    )


# ----------------------------------------------------------------------------- controllers
class _Closing:
    """Shared plumbing: tip velocities (k, 3) -> joint increments through J^+ (per finger)."""

    name = "?"

    def __init__(self, targets: FingerTargets, params: ControllerParams, finger_joints):
        self.targets = targets
        self.params = params
        # joints each finger may move (indices into the actuated vector), fingers' own joints only
        self.finger_joints = [np.asarray(j, dtype=int) for j in finger_joints]
        if len(self.finger_joints) != len(targets.x_d):
            raise ValueError(f"{len(self.finger_joints)} joint sets for {len(targets.x_d)} contacts")
        self.servo_kp: np.ndarray | None = None  # (dof,) N m/rad, for force_loop_gain (set by the trial)
        self.q_posture: np.ndarray | None = None  # (dof,) the planned joints, for posture_gain (the trial)
        widths = {len(c) for c in self.finger_joints}
        self._same_width = len(widths) == 1 and 0 not in widths
        if self._same_width:
            self._cols = np.stack(self.finger_joints)
            self._damp_eye = params.damping**2 * np.eye(3)

    def joint_step(
        self,
        v: np.ndarray,
        J: np.ndarray,
        dof: int,
        dt: float,
        blocked=None,
        q=None,
        moving=None,
        limits=None,
    ) -> np.ndarray:
        """dtheta = J^+ v dt of eq. (25), each finger through its own joints: (dof,). The joints
        ``blocked`` (dof,) bool, at a limit the first solution drives them into, are left out of
        J and the rest solve for v again (a joint that cannot move gives no velocity); with
        ``limits`` ``(at_lower, at_upper)`` (dof,) bool each (``ControllerParams.bounded_step``)
        a finger with a blocked joint takes :func:`bounded_joint_velocity` instead, the least
        motion that keeps to its limits. With the commanded joints ``q`` (dof,), ``q_posture``
        set and ``ControllerParams.posture_gain``, the fingers ``moving`` (k,) bool (default
        all) add :func:`posture_velocity`, never on a blocked joint."""
        p = self.params
        v = _clip_norm(v, p.max_tip_speed)
        if blocked is not None and np.any(blocked) and limits is None:
            J = np.where(np.asarray(blocked, dtype=bool)[None, None, :], 0.0, J)
        dq = np.zeros(dof)
        if self._same_width:  # one batched solve: J^+ v = J^T (J J^T + d^2 I)^-1 v
            Js = np.take_along_axis(J, self._cols[:, None, :], axis=2)  # (k, 3, n)
            A = Js @ np.swapaxes(Js, 1, 2) + self._damp_eye
            y = np.linalg.solve(A, v[:, :, None])
            np.add.at(dq, self._cols, (np.swapaxes(Js, 1, 2) @ y)[..., 0] * dt)
        else:
            for i, cols in enumerate(self.finger_joints):
                if len(cols) == 0:
                    continue
                dq[cols] += damped_pinv(J[i][:, cols], p.damping) @ v[i] * dt
        if limits is not None and blocked is not None:
            lo, hi = (np.asarray(m, dtype=bool) for m in limits)
            for i, cols in enumerate(self.finger_joints):
                if len(cols) and np.asarray(blocked, dtype=bool)[cols].any():
                    w = bounded_joint_velocity(J[i][:, cols], v[i], p.damping, lo[cols], hi[cols])
                    dq[cols] = w * dt
        if q is not None and self.q_posture is not None and p.posture_gain is not None:
            for i, cols in enumerate(self.finger_joints):
                if len(cols) > 3 and (moving is None or moving[i]):  # a null space to move in
                    dq[cols] += (
                        posture_velocity(
                            J[i][:, cols], q[cols], self.q_posture[cols], p.posture_gain, p.damping
                        )
                        * dt
                    )
            if blocked is not None:
                dq = np.where(np.asarray(blocked, dtype=bool), 0.0, dq)
        return np.clip(dq, -p.max_joint_speed * dt, p.max_joint_speed * dt)

    def force_scale(self, J, gain_along_u, dt: float, touching) -> np.ndarray | None:
        """(k,) factors bounding the force terms of gain ``gain_along_u`` (k,) m/(N s) along the
        push directions by the fingers' stiffness (``ControllerParams.force_loop_gain``), for the
        fingers ``touching`` (k,) bool (in free space the force term is an approach speed, with
        no loop through a surface: 1); None where off or the servos' stiffness is not known."""
        if self.params.force_loop_gain is None or self.servo_kp is None or touching is None:
            return None
        k_u = tip_stiffness(J, self.targets.push, self.servo_kp)
        scale = force_term_scale(gain_along_u, k_u, dt, self.params.force_loop_gain)
        return np.where(np.asarray(touching, dtype=bool), scale, 1.0)

    def step(
        self,
        x_c,
        f_c,
        J,
        dof: int,
        dt: float,
        guard=None,
        at_limits=None,
        hold=None,
        touching=None,
        q=None,
    ) -> tuple[np.ndarray, dict]:
        """One control period: joint increments (dof,) and what the law used (``info``). ``guard``:
        the guarded closing's ``(searching, approaching)``, (k,) bool each (either may be None): the
        fingers searching move along their push directions at least at ``search_speed``, those
        approaching (not touching, short of their planned contacts) at least at ``approach_speed``
        where it is set (not a baseline finger its law stopped); the fingers ``hold`` (k,) bool (a
        search that ended) stay where they are. ``at_limits``: ``(at_lower, at_upper)``, (dof,) bool
        each, the joints at their limits; those the free solution drives further in
        (``info["blocked_joints"]``) are left out and the rest solve again, or with
        ``ControllerParams.bounded_step`` the least motion within the limits (:meth:`joint_step`).
        ``touching`` (k,) bool: the fingers in contact, whose force terms are bounded by their
        stiffness (:meth:`force_scale`). ``q`` (dof,): the commanded joints, for the posture term
        (:meth:`joint_step`; not for the fingers ``hold`` or ``touching``)."""
        v, info = self.velocity(x_c, f_c, dt, J=J, touching=touching)
        searching, approaching = guard if guard is not None else (None, None)
        if approaching is not None and self.params.approach_speed is not None:
            approaching = np.asarray(approaching, dtype=bool) & ~self.law_stopped(len(v))
            if approaching.any():
                v = guarded_velocity(v, self.targets.push, approaching, self.params.approach_speed)
        if searching is not None and np.any(searching):
            v = guarded_velocity(v, self.targets.push, searching, self.params.search_speed)
        moving = np.ones(len(v), dtype=bool)
        if hold is not None and np.any(hold):
            v = np.where(np.asarray(hold, dtype=bool)[:, None], 0.0, v)
            moving &= ~np.asarray(hold, dtype=bool)
        if touching is not None:
            moving &= ~np.asarray(touching, dtype=bool)
        dq = self.joint_step(v, J, dof, dt, q=q, moving=moving)
        if at_limits is not None:
            at_lower, at_upper = (np.asarray(m, dtype=bool) for m in at_limits)
            blocked = (at_lower & (dq < 0)) | (at_upper & (dq > 0))
            if blocked.any():
                limits = (at_lower, at_upper) if self.params.bounded_step else None
                dq = self.joint_step(v, J, dof, dt, blocked, q=q, moving=moving, limits=limits)
                info["blocked_joints"] = blocked
        return dq, info

    def law_stopped(self, k: int) -> np.ndarray:
        """(k,) bool: the fingers the law itself has stopped for good (none; the baseline's
        stop)."""
        return np.zeros(k, dtype=bool)

    def retarget(self, i: int, x_d_i) -> None:
        """Move finger ``i``'s desired position to ``x_d_i`` (hand frame): where a search touched."""
        x_d = self.targets.x_d.copy()
        x_d[i] = x_d_i
        self.targets = replace(self.targets, x_d=x_d)

    def grip_step(self, f_c, in_contact, J, dof, dt, f_d=None) -> np.ndarray:
        """The shared grip regulator (lift, hold, disturbances), toward the targets' f_d or the
        desired forces ``f_d`` (k,) given."""
        t = self.targets
        gain = self.params.grip_gain
        scale = self.force_scale(J, np.full(len(t.f_d), gain), dt, in_contact)
        if scale is not None:
            gain = gain * scale[:, None]
        v = grip_velocity(t.f_d if f_d is None else f_d, f_c, t.push, gain, in_contact)
        return self.joint_step(v, J, dof, dt)


class UncertaintyController(_Closing):
    """Eqs. (25)-(28)."""

    name = "uncertainty"

    def velocity(self, x_c, f_c, dt: float | None = None, J=None, touching=None) -> tuple[np.ndarray, dict]:
        """The bracket of eq. (25), the force terms of the fingers ``touching`` bounded by their
        stiffness where ``J`` and ``dt`` are given (:meth:`force_scale`; the law has no state)."""
        t = self.targets
        scale = None
        if J is not None and dt is not None and self.params.force_loop_gain is not None:
            scale = self.force_scale(J, t.gain_along_push(), dt, touching)
        v, lam = uncertainty_velocity(
            t.x_d, x_c, t.f_d, f_c, t.push, t.K_P, t.C_F, t.sigma_cov, scale, t.axes
        )
        info = {"lam": lam}
        if scale is not None:
            info["force_scale"] = scale
        return v, info

    def done(self, touching, stable) -> np.ndarray:
        """(k,) fingers whose closing is over: in contact with a stable force."""
        return np.asarray(touching) & np.asarray(stable)


class PositionController(_Closing):
    """The baseline, PI (footnote 8): ``v = k_iso e + k_i int e dt``, ``e = x_d - x_c``, until the
    force reaches ``stop_force_n`` or x_c reaches x_d (``k_i = 0``: P control)."""

    name = "position"

    def __init__(self, targets: FingerTargets, params: ControllerParams, finger_joints):
        super().__init__(targets, params, finger_joints)
        self.stopped = np.zeros(len(targets.x_d), dtype=bool)
        self.integral = np.zeros_like(targets.x_d)

    def velocity(self, x_c, f_c, dt: float | None = None, J=None, touching=None) -> tuple[np.ndarray, dict]:
        """One period of the law; ``dt`` (s) advances the integral (None: it is left as it is);
        ``J`` and ``touching`` unused (the law has no force term)."""
        p, t = self.params, self.targets
        e = t.x_d - np.atleast_2d(x_c)
        reached = np.linalg.norm(e, axis=1) <= p.reach_tol_m
        self.stopped |= (np.asarray(f_c) >= p.stop_force_n) | reached
        if dt is not None:
            self.integral = integrate_error(self.integral, e, dt, p.k_i, p.max_tip_speed, ~self.stopped)
        v = pi_velocity(e, self.integral, p.isotropic_gain, p.k_i)
        v = np.where(self.stopped[:, None], 0.0, v)
        return v, {"stopped": self.stopped.copy()}

    def law_stopped(self, k: int) -> np.ndarray:
        """(k,) bool: the fingers stopped at the stop force or at their planned points."""
        return self.stopped.copy()

    def done(self, touching, stable) -> np.ndarray:
        """(k,) fingers whose closing is over: stopped, and with a stable force if in contact."""
        return self.stopped & (~np.asarray(touching) | np.asarray(stable))


CONTROLLERS = {"uncertainty": UncertaintyController, "position": PositionController}

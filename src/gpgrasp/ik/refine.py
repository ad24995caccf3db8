"""Local refinement of a queried hand configuration (paper Sec. 6.3).

The regression of eq. (23) and the pose of eq. (24) leave the fingertips some millimetres off
the contacts. The paper refines them with COBYLA over the hand pose and the finger joints,
minimizing the summed fingertip-to-contact distance, within the joint limits.

Variables (both methods): a translation t (3) and a rotation vector w (3) that move the hand
about the contacts' centroid c, ``hand2obj = Trans(c + t) Rot(w) Trans(-c) hand2obj_0``, and the
joints ``joint_index`` (bounded by their limits). Translations are scaled by
:data:`POSITION_SCALE_M` so that a unit step of every variable moves a fingertip by a comparable
amount (a few centimetres).

``method="cobyla"`` is the paper's: scipy's COBYLA on sum_i |tip_i - contact_i|, joint limits as
bounds. It is derivative-free; scipy >= 1.16 runs it in pure Python (PRIMA), about 1-3 ms of
overhead per function evaluation, so one refinement takes on the order of a second.

``method="lm"`` (the default) is Levenberg-Marquardt with analytic Jacobians (box-projected joint
steps) on the residuals of :class:`RefinementProblem`: the fingertip offsets (the paper's
objective, squared) and, where given, what the paper leaves to a collision check afterwards:

* **pad alignment** with the contacts' outward normals (``normals``), weighted by
  :data:`ALIGN_WEIGHT_M` so that 10 degrees weigh like 1.5 mm of fingertip error;
* **clearance** of the hand's surface points (``Hand.surface_points``, :data:`SPACING_M` apart)
  from the object as the planner knows it (``signed_distance``, e.g. the GP's on a grid),
  :data:`CLEARANCE_M` at least, the contact pads allowed to sink :data:`PAD_DEPTH_M`;
* the same clearance above a **table** plane (``table_z_obj``, object frame);
* **self-contact**: the hand's links kept ``self_margin_m`` apart.

The clearance terms are one-sided (zero where the hand is clear), weighted by
:data:`CLEARANCE_WEIGHT`: a millimetre inside weighs a millimetre of fingertip error. Without
``normals``, ``signed_distance``, ``table_z_obj`` and ``self_margin_m`` it is the paper's
objective squared, and reachable contacts are met to a micrometre in a few milliseconds.
Either way the result is kept only if it lowers the cost the method minimizes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._geometry import rotation_matrix, skew
from .._validation import as_transform, as_unit_vectors, check_int, check_nonnegative, check_positive
from ..hands.mj_kinematics import HandKinematics

__all__ = [
    "ALIGN_WEIGHT_M",
    "CLEARANCE_M",
    "CLEARANCE_WEIGHT",
    "PAD_DEPTH_M",
    "POSITION_SCALE_M",
    "SPACING_M",
    "RefineOptions",
    "RefineResult",
    "RefinementProblem",
    "refine_configuration",
    "residual_jacobian",
    "rotation_matrix",
]

POSITION_SCALE_M = 0.05  # metres of hand translation per unit of the optimizer's variable
ALIGN_WEIGHT_M = 0.0086  # metres per unit of |pad + n|: 10 degrees of misalignment weigh 1.5 mm
CLEARANCE_WEIGHT = 1.0  # a millimetre inside the object weighs a millimetre of fingertip error
CLEARANCE_M = 0.003  # the gap the refinement keeps between its (coarse) hand points and the object or table
PAD_DEPTH_M = 0.01  # how deep the contact fingers' pads may sink before the clearance counts
SPACING_M = 0.01  # spacing of the hand's surface points the clearance uses (metres)
_METHODS = ("cobyla", "lm")
STALL_ITERATIONS = 10  # Levenberg-Marquardt stops when this many iterations ...
STALL_DECREASE = 0.01  # ... lowered the cost by less than this fraction


@dataclass(frozen=True)
class RefineOptions:
    """Settings of :func:`refine_configuration` (and of the refinement in
    :func:`~gpgrasp.ik.configure_grasps`).

    Attributes
    ----------
    method : {"lm", "cobyla"}
        Levenberg-Marquardt on every residual of :class:`RefinementProblem` (the default), or the
        paper's COBYLA on the summed fingertip distance.
    rhobeg, tol : float
        COBYLA's initial and final trust-region radius (0.1, 1e-4; in the scaled variables:
        radians, and units of :data:`POSITION_SCALE_M`); for ``lm``, ``tol`` is the step size
        (same units) below which it stops.
    maxiter : int, optional
        Most function evaluations (COBYLA, default 300 (6 + h)) or iterations (LM, default 100).
    align_weight_m, clearance_weight, clearance_m, pad_depth_m : float
        The weights and margins of :class:`RefinementProblem` (:data:`ALIGN_WEIGHT_M`,
        :data:`CLEARANCE_WEIGHT`, :data:`CLEARANCE_M`, :data:`PAD_DEPTH_M`).
    spacing_m : float
        Spacing of the hand's surface points the clearance uses (:data:`SPACING_M`).
    self_margin_m : float, optional
        Keep the hand's links this far apart (the self-contact residual; ``lm`` only; None: no
        such residual).
    """

    method: str = "lm"
    rhobeg: float = 0.1
    tol: float = 1e-4
    maxiter: int | None = None
    align_weight_m: float = ALIGN_WEIGHT_M
    clearance_weight: float = CLEARANCE_WEIGHT
    clearance_m: float = CLEARANCE_M
    pad_depth_m: float = PAD_DEPTH_M
    spacing_m: float = SPACING_M
    self_margin_m: float | None = None

    def __post_init__(self):
        if self.method not in _METHODS:
            raise ValueError(f"method must be one of {list(_METHODS)}, got {self.method!r}")


@dataclass(frozen=True, eq=False)
class RefineResult:
    """A refined configuration: ``joints`` (dof,), ``hand2obj`` (4, 4), per-contact distances
    ``error_before_m`` / ``error_after_m`` (k,), the function evaluations (or iterations)
    used, and whether the optimizer's result was kept (False: it was no better than the start)."""

    joints: np.ndarray
    hand2obj: np.ndarray
    error_before_m: np.ndarray
    error_after_m: np.ndarray
    evaluations: int
    improved: bool
    method: str


def _pose(hand2obj0: np.ndarray, c: np.ndarray, t: np.ndarray, w: np.ndarray) -> np.ndarray:
    R = rotation_matrix(w)
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = c + t - R @ c
    return T @ hand2obj0


def refine_configuration(
    hand,
    joints,
    hand2obj,
    contacts_m,
    fingers,
    *,
    normals=None,
    signed_distance=None,
    table_z_obj: float | None = None,
    joint_index=None,
    options: RefineOptions = RefineOptions(),
) -> RefineResult:
    """Refine ``joints`` and ``hand2obj`` so that the fingertips reach ``contacts_m``.

    Parameters
    ----------
    hand : Hand or HandKinematics
        The hand, or its prepared kinematics (:class:`~gpgrasp.hands.mj_kinematics.HandKinematics`
        for ``fingers``; saves their setup when refining many; rebuilt when its fingers, or for
        ``lm`` its spacing, differ).
    joints : array (dof,)
        Start joints (within the limits).
    hand2obj : array (4, 4)
        Start pose of the palm frame in the object frame.
    contacts_m : array (k, 3)
        Contacts in the object frame (metres).
    fingers : sequence of str
        ``fingers[i]`` is the finger placed on contact i.
    normals : array (k, 3), optional
        The contacts' unit outward normals: adds the pad alignment residual (``lm`` only).
    signed_distance : callable, optional
        ``(points (n, 3), grad=False) -> s (n,)`` or ``(s, grad (n, 3))``, metres, negative inside
        (a :class:`~gpgrasp.ik.collision.SignedDistanceGrid`): adds the clearance residual of
        the hand's surface points (``lm`` only).
    table_z_obj : float, optional
        Height of the table plane in the object frame: adds the table residual (``lm`` only).
    joint_index : array of int, optional
        The joints that may move (default: those of ``fingers``); the others stay.
    options : RefineOptions
        The method, its tolerances and the weights and margins (see :class:`RefineOptions`).

    The result is kept only if it lowers the cost the method minimizes (``lm``: every residual
    it was given; ``cobyla``: the summed fingertip distance).
    """
    kin = hand if isinstance(hand, HandKinematics) else None
    hand = kin.hand if kin is not None else hand
    fingers = tuple(fingers)
    q0, T0, P, N, table_z_obj, idx = _checked(
        hand, joints, hand2obj, contacts_m, fingers, normals, signed_distance, table_z_obj, joint_index
    )
    check_positive("rhobeg", options.rhobeg)
    check_positive("tol", options.tol)
    if options.method == "cobyla":
        if kin is None or kin.fingers != fingers:
            kin = HandKinematics(hand, fingers)
        return _refine_cobyla(kin, q0, T0, P, idx, options)
    if kin is None or kin.fingers != fingers or kin.spacing_m != options.spacing_m:
        kin = HandKinematics(hand, fingers, options.spacing_m)
    problem = RefinementProblem(
        kin, P, idx, normals=N, signed_distance=signed_distance, table_z_obj=table_z_obj, options=options
    )

    def errors(q, T):
        tips = kin.state(q, surface=False).tips
        return np.linalg.norm(tips @ T[:3, :3].T + T[:3, 3] - P, axis=1)

    err0 = errors(q0, T0)
    cost0 = problem.cost(q0, T0)
    lo, hi = hand.joint_limits[idx, 0], hand.joint_limits[idx, 1]
    q1, T1, n_eval = _lm(problem, q0, T0, lo, hi, options.tol, options.maxiter)
    improved = bool(problem.cost(q1, T1) < cost0)
    if not improved:
        q1, T1 = q0, T0
    return RefineResult(q1, T1, err0, errors(q1, T1), int(n_eval), improved, options.method)


def _checked(hand, joints, hand2obj, contacts_m, fingers, normals, signed_distance, table_z_obj, joint_index):
    """The checked inputs of :func:`refine_configuration`: ``(q0, T0, P, N, table_z_obj, idx)``."""
    q0 = hand.check_joints(joints, "joints")[0]
    T0 = as_transform("hand2obj", hand2obj)
    P = np.asarray(contacts_m, dtype=np.float64)
    if P.shape != (len(fingers), 3) or not np.isfinite(P).all():
        raise ValueError(
            f"contacts_m must be finite ({len(fingers)}, 3) for fingers {list(fingers)}, got {P.shape}"
        )
    N = None
    if normals is not None:
        N = as_unit_vectors("normals", normals, count=len(fingers))
    if signed_distance is not None and not callable(signed_distance):
        raise ValueError(f"signed_distance must be callable, got {type(signed_distance).__name__}")
    if table_z_obj is not None:
        table_z_obj = float(table_z_obj)
        if not np.isfinite(table_z_obj):
            raise ValueError(f"table_z_obj must be finite, got {table_z_obj}")
    if joint_index is None:
        joint_index = sorted({int(i) for f in fingers for i in hand.finger_joint_indices(f)})
    return q0, T0, P, N, table_z_obj, np.asarray(joint_index, dtype=int)


def _refine_cobyla(kin, q0, T0, P, idx, options: RefineOptions) -> RefineResult:
    """The paper's refinement: COBYLA on the summed fingertip distance, kept if it is lower."""
    hand = kin.hand
    lo, hi = hand.joint_limits[idx, 0], hand.joint_limits[idx, 1]
    c = P.mean(axis=0)

    def errors(q, T):
        tips = kin.tips(q)
        return np.linalg.norm(tips @ T[:3, :3].T + T[:3, 3] - P, axis=1)

    err0 = errors(q0, T0)
    q1, T1, n_eval = _cobyla(kin, q0, T0, P, c, idx, lo, hi, options.rhobeg, options.tol, options.maxiter)
    err1 = errors(q1, T1)
    improved = bool(err1.sum() < err0.sum())
    if not improved:
        q1, T1, err1 = q0, T0, err0
    return RefineResult(q1, T1, err0, err1, int(n_eval), improved, options.method)


def _cobyla(kin, q0, T0, P, c, idx, lo, hi, rhobeg, tol, maxiter):
    from scipy.optimize import minimize

    h = len(idx)
    maxiter = 300 * (6 + h) if maxiter is None else check_int("maxiter", maxiter, minimum=1)
    q = q0.copy()
    R0, p0 = T0[:3, :3], T0[:3, 3]

    def cost(x):
        q[idx] = np.clip(x[6:], lo, hi)
        tips = kin.tips(q) @ R0.T + p0  # palm -> object at the start pose
        R = rotation_matrix(x[3:6])
        moved = (tips - c) @ R.T + c + POSITION_SCALE_M * x[:3]
        return float(np.linalg.norm(moved - P, axis=1).sum())

    x0 = np.concatenate([np.zeros(6), q0[idx]])
    bounds = [(-np.inf, np.inf)] * 6 + list(zip(lo, hi, strict=True))
    res = minimize(
        cost,
        x0,
        method="COBYLA",
        bounds=bounds,
        options={"rhobeg": rhobeg, "tol": tol, "maxiter": maxiter},
    )
    x = res.x
    q1 = q0.copy()
    q1[idx] = np.clip(x[6:], lo, hi)
    return q1, _pose(T0, c, POSITION_SCALE_M * x[:3], x[3:6]), int(res.nfev)


def residual_jacobian(hand, kin, q, T, P, c, idx, fingers) -> tuple[np.ndarray, np.ndarray]:
    """Fingertip residuals r (3k,) = tips in the object frame - contacts, and their Jacobian
    (3k, 6 + h) with respect to the refinement's local step at zero: a translation in units of
    :data:`POSITION_SCALE_M`, a rotation vector about ``c`` and the joints ``idx``."""
    k, h = len(fingers), len(idx)
    R = T[:3, :3]
    tips = kin.tips(q)
    x = tips @ R.T + T[:3, 3]
    v = x - c  # tips relative to the centroid, object frame
    J = np.zeros((k, 3, 6 + h))
    J[:, :, 0:3] = np.eye(3) * POSITION_SCALE_M
    # d(Rot(w) v)/dw at w = 0 is -[v]x
    J[:, 0, 4], J[:, 0, 5] = v[:, 2], -v[:, 1]
    J[:, 1, 3], J[:, 1, 5] = -v[:, 2], v[:, 0]
    J[:, 2, 3], J[:, 2, 4] = v[:, 1], -v[:, 0]
    for i, f in enumerate(fingers):
        J[i, :, 6:] = R @ hand.jacobian(q, f)[0][:, idx]
    return (x - P).reshape(-1), J.reshape(3 * k, 6 + h)


def _step(T, q, c, idx, lo, hi, dx):
    q_new = q.copy()
    q_new[idx] = np.clip(q[idx] + dx[6:], lo, hi)
    return q_new, _pose(T, c, POSITION_SCALE_M * dx[:3], dx[3:6])


class RefinementProblem:
    """The least-squares refinement of one configuration (the ``lm`` method; see the module).

    Residuals, all in metres (or metres' worth):

    * fingertips: ``tip_i - contact_i`` (3k);
    * alignment (with ``normals``): ``align_weight_m * (pad_i + n_i)`` (3k), ``pad_i`` the pad
      normal in the object frame and ``n_i`` the contact's outward normal: zero when the pad faces
      straight into the surface; its length is 2 sin(angle / 2), so 10 degrees weighs
      ``0.175 align_weight_m`` (1.5 mm with the default);
    * clearance (with ``signed_distance``): ``clearance_weight * (clearance_m - s(x))`` for every
      hand surface point ``x`` closer than ``clearance_m`` to the object (signed distance s),
      except the contact fingers' pads, which may sink ``pad_depth_m`` before they count;
    * table (with ``table_z_obj``): ``clearance_weight * (clearance_m - (z - table_z_obj))`` for
      every surface point closer than ``clearance_m`` to the table plane;
    * self-contact (with ``self_margin_m``): ``clearance_weight * (self_margin_m - dist)`` for
      every pair of the hand's links closer than ``self_margin_m`` (MuJoCo's contacts, the pairs
      ``Hand.self_collision`` tests).

    The variables are the local step ``dx`` of :func:`residual_jacobian`: a translation in units
    of :data:`POSITION_SCALE_M`, a rotation vector about the contacts' centroid and the joints
    ``joint_index``.
    """

    def __init__(
        self,
        kinematics,
        contacts_m,
        joint_index,
        *,
        normals=None,
        signed_distance=None,
        table_z_obj=None,
        options: RefineOptions = RefineOptions(),
    ):
        self.kin = kinematics
        self.P = np.asarray(contacts_m, dtype=np.float64)
        self.c = self.P.mean(axis=0)
        self.idx = np.asarray(joint_index, dtype=int)
        self.N = None if normals is None else np.asarray(normals, dtype=np.float64)
        self.sd = signed_distance
        self.table_z = table_z_obj
        self.w_a = check_nonnegative("align_weight_m", options.align_weight_m)
        self.w_c = check_nonnegative("clearance_weight", options.clearance_weight)
        self.clear_m = check_nonnegative("clearance_m", options.clearance_m)
        self.pad_m = check_nonnegative("pad_depth_m", options.pad_depth_m)
        m = options.self_margin_m
        self.self_m = None if m is None else check_nonnegative("self_margin_m", m)
        self.surface = signed_distance is not None or table_z_obj is not None
        hand = kinematics.hand
        fidx = [hand.fingers.index(f) for f in kinematics.fingers]
        pad = kinematics.point_on_pad & np.isin(kinematics.point_finger, fidx)
        # the clearance each surface point must keep from the object (pads: minus their sink)
        self._target_obj = np.where(pad, -self.pad_m, self.clear_m)

    # -- the pieces ------------------------------------------------------------------------
    def _parts(self, q, T, jac: bool):
        st = self.kin.state(q, surface=self.surface)
        R, t = T[:3, :3], T[:3, 3]
        k, h = len(self.P), len(self.idx)
        tips = st.tips @ R.T + t
        rs, Js = [(tips - self.P).reshape(-1)], []
        if jac:
            J = np.zeros((k, 3, 6 + h))
            J[:, :, 0:3] = np.eye(3) * POSITION_SCALE_M
            J[:, :, 3:6] = skew(-(tips - self.c))
            J[:, :, 6:] = np.einsum("ij,kjn->kin", R, st.J_tips[:, :, self.idx])
            Js.append(J.reshape(3 * k, 6 + h))
        if self.N is not None and self.w_a > 0:
            pads = st.normals @ R.T
            rs.append(self.w_a * (pads + self.N).reshape(-1))
            if jac:
                J = np.zeros((k, 3, 6 + h))
                J[:, :, 3:6] = skew(-pads)
                J[:, :, 6:] = np.einsum("ij,kjn->kin", R, st.J_normals[:, :, self.idx])
                Js.append(self.w_a * J.reshape(3 * k, 6 + h))
        if self.surface and self.w_c > 0:
            y = st.points @ R.T + t
            rows, grads = [], []
            if self.sd is not None:
                if jac:
                    s, g = self.sd(y, grad=True)
                else:
                    s, g = self.sd(y), None
                gap = self._target_obj - s
                act = np.flatnonzero(gap > 0)
                rs.append(self.w_c * gap[act])
                rows.append(act)
                if jac:
                    grads.append(g[act])
            if self.table_z is not None:
                gap = self.clear_m - (y[:, 2] - self.table_z)
                act = np.flatnonzero(gap > 0)
                rs.append(self.w_c * gap[act])
                rows.append(act)
                if jac:
                    grads.append(np.tile([0.0, 0.0, 1.0], (len(act), 1)))
            if jac:
                act = np.concatenate(rows)
                if len(act):
                    g = np.vstack(grads)
                    uniq, inv = np.unique(act, return_inverse=True)
                    Jq = np.einsum("ij,kjn->kin", R, st.point_jacobian(uniq)[:, :, self.idx])[inv]
                    Jy = np.zeros((len(act), 3, 6 + h))
                    Jy[:, :, 0:3] = np.eye(3) * POSITION_SCALE_M
                    Jy[:, :, 3:6] = skew(-(y[act] - self.c))
                    Jy[:, :, 6:] = Jq
                    Js.append(-self.w_c * np.einsum("pi,pin->pn", g, Jy))
                else:
                    Js.append(np.zeros((0, 6 + h)))
        if self.self_m is not None and self.w_c > 0:
            dist, Jd = self.kin.self_contacts(q, self.self_m)
            rs.append(self.w_c * (self.self_m - dist))
            if jac:
                J = np.zeros((len(dist), 6 + h))
                J[:, 6:] = -self.w_c * Jd[:, self.idx]
                Js.append(J)
        r = np.concatenate(rs)
        return (r, np.vstack(Js)) if jac else r

    def residual(self, q, T) -> np.ndarray:
        """The residual vector at joints ``q`` (dof,) and pose ``T`` (4, 4)."""
        return self._parts(q, T, jac=False)

    def residual_jacobian(self, q, T) -> tuple[np.ndarray, np.ndarray]:
        """The residuals and their Jacobian (n, 6 + h) with respect to the local step at zero.

        Where a hinge (clearance) residual is active the Jacobian is that of the active piece;
        the set of active points is that of ``(q, T)``.
        """
        return self._parts(q, T, jac=True)

    def cost(self, q, T) -> float:
        r = self.residual(q, T)
        return float(r @ r)

    def terms(self, q, T) -> dict:
        """The summed squares of each kind of residual (m^2), for reports and tests."""
        st = self.kin.state(q, surface=self.surface)
        R, t = T[:3, :3], T[:3, 3]
        out = {"tips": float(np.sum((st.tips @ R.T + t - self.P) ** 2))}
        if self.N is not None:
            out["alignment"] = float(np.sum((self.w_a * (st.normals @ R.T + self.N)) ** 2))
        if self.surface:
            y = st.points @ R.T + t
            if self.sd is not None:
                out["object"] = float(np.sum((self.w_c * np.maximum(self._target_obj - self.sd(y), 0)) ** 2))
            if self.table_z is not None:
                gap = np.maximum(self.clear_m - (y[:, 2] - self.table_z), 0)
                out["table"] = float(np.sum((self.w_c * gap) ** 2))
        if self.self_m is not None:
            dist, _ = self.kin.self_contacts(q, self.self_m)
            out["self"] = float(np.sum((self.w_c * (self.self_m - dist)) ** 2))
        return out


def _lm(problem: RefinementProblem, q0, T0, lo, hi, tol, maxiter):
    """Levenberg-Marquardt on the problem's residuals, re-linearized at every accepted step.

    Joints at a bound whose gradient points outward are held there for the step (a projected
    step); the others move freely and are clipped into their limits.
    """
    maxiter = 100 if maxiter is None else check_int("maxiter", maxiter, minimum=1)
    idx, c = problem.idx, problem.c
    h = len(idx)
    q, T = q0.copy(), T0.copy()
    r, J = problem.residual_jacobian(q, T)
    cost = float(r @ r)
    lam = 1e-3
    it = 0
    checkpoint = cost
    for it in range(1, maxiter + 1):
        g = J.T @ r
        H = J.T @ J
        x_q = q[idx]
        blocked = np.zeros(6 + h, dtype=bool)
        blocked[6:] = ((x_q <= lo + 1e-12) & (g[6:] > 0)) | ((x_q >= hi - 1e-12) & (g[6:] < 0))
        accepted = False
        for _ in range(12):
            A = H + lam * np.diag(np.diag(H) + 1e-9)
            A[blocked, :] = 0.0
            A[:, blocked] = 0.0
            A[blocked, blocked] = 1.0
            rhs = np.where(blocked, 0.0, -g)
            dx = np.linalg.solve(A, rhs)
            q_new, T_new = _step(T, q, c, idx, lo, hi, dx)
            cost_new = problem.cost(q_new, T_new)
            if cost_new < cost:
                q, T, cost = q_new, T_new, cost_new
                lam = max(lam / 3.0, 1e-9)
                accepted = True
                break
            lam *= 10.0
        if not accepted or float(np.abs(dx).max()) < tol or np.sqrt(cost) < 1e-7:
            break
        if it % STALL_ITERATIONS == 0:  # stalled: under 1 % less cost over the last stretch
            if cost > (1.0 - STALL_DECREASE) * checkpoint:
                break
            checkpoint = cost
        r, J = problem.residual_jacobian(q, T)
    return q, T, it

"""Multi-start contact planning (paper Sec. 3.2 and 6.2): many IPOPT solves, checked, deduplicated.

Each start is an initial guess for the k contacts, either the paper's (each contact uniform in a ball
of radius 0.1 about the object origin, normalized frame) or points drawn from the GP surface. Every
solve is re-checked on the model: the constraints re-evaluated, frictional form closure decided by
a linear program, the Ferrari-Canny epsilon and the paper's quality Q computed. A start's grasp is
kept when IPOPT converged, every constraint holds within tolerance and the grasp is in form closure;
kept grasps that coincide (same contacts up to finger order) are kept once.

Trusted normals (with ``normal_thresh_deg``, the default): a kept grasp is also in closure with
friction cones narrowed by an angular margin (:func:`~gpgrasp.planning.wrenches.narrowed_mu`,
``NORMAL_MARGIN_DEG``), so in closure for any true normals that close to the GP's; its contacts lie
where the GP surface bends no tighter than ``MIN_RADIUS_M`` and faces within ``FACING_MAX_DEG``
of the observed normal nearest to them; and the normal's angular std and |f_w| are bounded.

Solvers. ``solver="batched"`` (the default) advances every start of a worker's share together with
the batched interior-point method of :mod:`gpgrasp.planning.batched`, then lets IPOPT finish each
start warm-started from there (it accepts a converged start at once) and, for the few starts the
batched method did not converge, solves them with IPOPT from scratch; the reported grasps are
IPOPT's either way. ``solver="ipopt"`` solves every start with IPOPT from scratch (the reference).
A start's ``seconds`` is its share of the batched solve plus its own IPOPT time.

Starts are independent and spread over worker processes; they are drawn up front from the seed,
and a start's result does not depend on the batch it is solved in, so a given seed gives the
same grasps whatever the number of workers.
"""

from __future__ import annotations

import functools
import itertools
import math
import time
from dataclasses import asdict, dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from .._pool import Progress, imap, worker_count
from .._validation import check_choice, check_int, check_nonnegative, check_positive
from ..shape.gpis import GPIS
from .batched import STATUS, solve_batched
from .nlp import GraspNLP
from .problem import IpoptSolver
from .wrenches import epsilon_quality, form_closure, narrowed_mu, primitive_wrenches, rotate_min

__all__ = [
    "FACING_MAX_DEG",
    "MIN_RADIUS_M",
    "NORMAL_MARGIN_DEG",
    "NORMAL_THRESH_DEG",
    "W_MIN",
    "GraspCandidate",
    "PlanResult",
    "PlannerSettings",
    "StartRecord",
    "check_normal_margin_deg",
    "check_normal_thresh_deg",
    "curvature_radius_m",
    "facing_deg",
    "initial_contacts",
    "plan_grasps",
]

KEEP_VIOLATION = 1e-4  # largest constraint violation (normalized units) of a kept grasp
#: The trusted-normal planner's cap on the normal's angular standard deviation at a contact,
#: degrees (:meth:`PlannerSettings.trusted`). 40 deg kept no grasp on the sphere and 3 on the box
#: (azimuth 30); with the margin and the checks below a loose cap does the work
#: (``benchmarks/bench_normals.py --choose``). Not the default: its grasps are in closure on the
#: true meshes far more often, but over six quick runs (cylinder and jug, seeds 0-2) none of their
#: 54 uncertainty-aware trials lifted the object, against 20 of 54 for the paper's planner.
NORMAL_THRESH_DEG = 75.0
#: Default least |f_w| at a contact (normalized frame, where |f_w| is about 1 on the known surface).
W_MIN = 0.3
#: Default angular margin of the closure test, degrees: grasps must be in closure with friction
#: cones narrowed by it (:func:`~gpgrasp.planning.wrenches.narrowed_mu`), so they stay in closure
#: for true normals that far from the GP's; chosen on the built-in objects' partial views at
#: azimuth 30 deg (``benchmarks/bench_normals.py --choose``). Applies with the normal cap; the
#: paper's planner (``normal_thresh_deg=None``) has margin 0.
NORMAL_MARGIN_DEG = 10.0
#: Default least radius of curvature of the GP surface at a contact, metres: where the surface bends
#: tighter (an edge or crease the GP has rounded) its normal turns by more than the margin over a
#: few millimetres of position error. Chosen with the margin; applies with the normal cap.
MIN_RADIUS_M = 0.008
#: Default largest angle between a contact's GP normal and the normal observed at the nearest
#: training point, degrees: the GP surface must face like the data it comes from (not a membrane
#: spanning a gap, such as a handle's hole, turned against the points around it).
FACING_MAX_DEG = 90.0
PARALLEL_MIN_STARTS = 64  # fewer starts are solved in this process


@dataclass(frozen=True, eq=False)
class GraspCandidate:
    """A planned grasp: k contacts on the GP surface with their normals and qualities.

    ``contacts_m`` are in metres in the input's own frame (that of the mesh or cloud the model was
    fitted to); ``normals`` are unit outward surface normals (the same in both frames);
    ``contacts_n`` are in the GP's normalized frame; ``variances`` are f_cov at the contacts.
    ``Q_cm`` is the paper's objective (eq. 14) in cm, ``epsilon`` the Ferrari-Canny quality of the
    primitive wrenches (torques about the object origin over the object radius). ``normal_std``
    (k,) is the angular standard deviation of each contact's normal (radians,
    :func:`gpgrasp.shape.gpis.normal_std`) and ``w_norm`` (k,) |f_w| there (normalized frame);
    both are None in records written before they existed. ``cone_margin`` (k,) is the angular
    margin (radians) of each contact's narrowed cone in the closure test and ``mu_eff`` (k,) its
    coefficient (:func:`~gpgrasp.planning.wrenches.narrowed_mu`): the grasp is in closure for
    true normals within ``cone_margin`` of ``normals``; None in older records (margin 0).
    ``gp_scale_m`` and ``gp_centre_m`` (3,) are the GP's normalization, ``contacts_m = gp_centre_m
    + gp_scale_m * contacts_n`` (:meth:`normalization`); records written before they existed get
    them recovered from the two contact sets on reading.
    """

    contacts_m: np.ndarray
    normals: np.ndarray
    contacts_n: np.ndarray
    variances: np.ndarray
    Q_cm: float
    epsilon: float
    phi: np.ndarray
    s_thresh: float
    mu: float
    start: int
    iterations: int
    seconds: float
    status: str
    violation: float
    normal_std: np.ndarray | None = None
    w_norm: np.ndarray | None = None
    cone_margin: np.ndarray | None = None
    mu_eff: np.ndarray | None = None
    gp_scale_m: float | None = None
    gp_centre_m: np.ndarray | None = None

    @property
    def k(self) -> int:
        return len(self.contacts_m)

    def normalization(self) -> tuple[float, np.ndarray]:
        """The GP's normalization of this grasp: metres per normalized unit, and the centre (metres)."""
        if self.gp_scale_m is None or self.gp_centre_m is None:
            raise ValueError("the grasp does not record its GP's normalization (gp_scale_m, gp_centre_m)")
        return float(self.gp_scale_m), np.asarray(self.gp_centre_m, dtype=np.float64)

    def to_dict(self) -> dict:
        d = asdict(self)
        for key, val in d.items():
            if isinstance(val, np.ndarray):
                d[key] = val.tolist()
        return d

    @classmethod
    def from_dict(cls, d: dict) -> GraspCandidate:
        """A grasp from its :meth:`to_dict` record; a ``ValueError`` saying what is wrong with it."""
        if not isinstance(d, dict):
            raise ValueError(f"not a grasp record: a JSON object was expected, got {type(d).__name__}")
        try:
            arrays = {
                k: np.asarray(d[k], dtype=np.float64)
                for k in ("contacts_m", "normals", "contacts_n", "variances", "phi")
            }
            rest = {
                "Q_cm": float(d["Q_cm"]),
                "epsilon": float(d["epsilon"]),
                "s_thresh": float(d["s_thresh"]),
                "mu": float(d["mu"]),
                "start": int(d["start"]),
                "iterations": int(d["iterations"]),
                "seconds": float(d["seconds"]),
                "status": str(d["status"]),
                "violation": float(d["violation"]),
            }
            for key in _OPTIONAL_ARRAYS:
                if d.get(key) is not None:
                    arrays[key] = np.asarray(d[key], dtype=np.float64)
            if d.get("gp_scale_m") is not None:
                rest["gp_scale_m"] = float(d["gp_scale_m"])
                arrays["gp_centre_m"] = np.asarray(d["gp_centre_m"], dtype=np.float64).reshape(3)
        except KeyError as exc:
            raise ValueError(f"not a grasp record: no {exc}") from None
        except (TypeError, ValueError, OverflowError) as exc:
            raise ValueError(f"not a grasp record: {exc}") from None
        k = len(arrays["contacts_m"]) if arrays["contacts_m"].ndim == 2 else 0
        for name, shape in (
            ("contacts_m", (k, 3)),
            ("normals", (k, 3)),
            ("contacts_n", (k, 3)),
            ("variances", (k,)),
            *((key, (k,)) for key in _OPTIONAL_ARRAYS if key in arrays),
        ):
            if k < 1 or arrays[name].shape != shape:
                raise ValueError(
                    f"grasp record has inconsistent contact arrays: {name} is {arrays[name].shape}, "
                    f"expected (k, 3) contacts and {shape}"
                )
        phi = arrays["phi"]
        if not (phi.ndim in (1, 2) and phi.size and phi.size % k == 0 and (phi.ndim == 1 or len(phi) == k)):
            # (k, m) friction-cone weights, or the same flat
            raise ValueError(f"grasp record: phi must be ({k}, m) cone weights, got shape {phi.shape}")
        for name, value in (*arrays.items(), *((n, v) for n, v in rest.items() if n != "status")):
            if not np.isfinite(value).all():
                raise ValueError(f"grasp record: {name} must be finite, got {np.asarray(value).tolist()}")
        if "gp_scale_m" not in rest:  # a record from before the normalization was stored
            rest["gp_scale_m"], arrays["gp_centre_m"] = _recovered_normalization(
                arrays["contacts_m"], arrays["contacts_n"]
            )
        if not rest["gp_scale_m"] > 0:
            raise ValueError(f"grasp record: gp_scale_m must be > 0, got {rest['gp_scale_m']}")
        return cls(**arrays, **rest)


def _recovered_normalization(cm: np.ndarray, cn: np.ndarray) -> tuple[float, np.ndarray]:
    """The GP's normalization (metres per unit, centre) of a record that does not store it,
    recovered from its contacts in metres ``cm`` and normalized ``cn``."""
    dm = np.linalg.norm(cm[:, None] - cm[None], axis=2)
    dn = np.linalg.norm(cn[:, None] - cn[None], axis=2)
    mask = dn > 1e-9
    if not mask.any():
        raise ValueError("grasp record has coincident contacts and no gp_scale_m: its GP scale is unknown")
    scale = float(np.median(dm[mask] / dn[mask]))
    return scale, (cm - scale * cn).mean(axis=0)


_OPTIONAL_ARRAYS = ("normal_std", "w_norm", "cone_margin", "mu_eff")  # (k,), absent in older files


@dataclass(frozen=True)
class StartRecord:
    """What became of one start: solver outcome and the checks on the model."""

    start: int
    converged: bool
    status: str
    iterations: int
    seconds: float
    Q_cm: float
    epsilon: float
    max_variance: float
    violation: float
    closure: bool
    kept: bool
    duplicate_of: int | None = None
    max_normal_std_deg: float | None = None
    min_w_norm: float | None = None
    robust_closure: bool | None = None
    min_radius_m: float | None = None
    max_facing_deg: float | None = None


@dataclass(frozen=True, eq=False)
class PlanResult:
    """All grasps kept, every start's record, and the run's settings and summary.

    A value: extend it with :func:`dataclasses.replace` (e.g. ``replace(res, meta={...})``);
    :mod:`gpgrasp.formats.grasps` writes and reads it as GRASPS.json."""

    grasps: list[GraspCandidate]
    starts: list[StartRecord]
    settings: dict
    seconds: float
    reason: str | None = None
    meta: dict = field(default_factory=dict)

    def summary(self) -> dict:
        secs = np.array([r.seconds for r in self.starts]) if self.starts else np.zeros(0)
        q = np.array([g.Q_cm for g in self.grasps])
        return {
            "starts": len(self.starts),
            "converged": int(sum(r.converged for r in self.starts)),
            "kept_before_dedup": int(sum(r.kept for r in self.starts)),
            "grasps": len(self.grasps),
            "seconds_per_trial_median": float(np.median(secs)) if len(secs) else 0.0,
            "seconds_per_trial_mean": float(secs.mean()) if len(secs) else 0.0,
            "seconds_per_trial_std": float(secs.std()) if len(secs) else 0.0,
            "Q_cm_mean": float(q.mean()) if len(q) else None,
            "Q_cm_std": float(q.std()) if len(q) else None,
            "max_variance": float(max((g.variances.max() for g in self.grasps), default=0.0)),
            "max_normal_std_deg": float(
                np.degrees(
                    max((g.normal_std.max() for g in self.grasps if g.normal_std is not None), default=0.0)
                )
            ),
            "wall_seconds": round(self.seconds, 3),
            "reason": self.reason,
        }


def check_normal_margin_deg(value, mu: float = 0.8, m: int = 8) -> float:
    """The closure test's angular margin in degrees: finite, in [0, atan(mu cos(pi/m))), else a
    ValueError naming it."""
    narrowed_mu(mu, math.radians(check_nonnegative("normal_margin_deg", value)), m, name="normal_margin_deg")
    return float(value)


def check_normal_thresh_deg(value) -> float:
    """The normal-uncertainty cap in degrees: finite, in (0, 90), else a ValueError naming it."""
    v = check_positive("normal_thresh_deg", value)
    if not v < 90.0:
        raise ValueError(f"normal_thresh_deg must be below 90 degrees, got {value!r}")
    return v


# ---------------------------------------------------------------------------- trusted contacts
def curvature_radius_m(gp: GPIS, points_n: np.ndarray) -> np.ndarray:
    """Radius of curvature (metres) of the GP surface's level set through each of ``points_n``
    (n, 3, normalized frame): one over the largest absolute principal curvature, the eigenvalues
    of the Hessian of f_d projected on the tangent plane, over |f_w|."""
    pm = gp.predict_mean_derivatives(points_n, normalized=True)
    s = np.maximum(np.linalg.norm(pm.w, axis=1), 1e-12)
    n = pm.w / s[:, None]
    T = np.eye(3)[None] - n[:, :, None] * n[:, None, :]
    kappa = np.abs(np.linalg.eigvalsh(T @ pm.hess_d @ T / s[:, None, None])).max(axis=1)
    return gp.scale_ / np.maximum(kappa, 1e-12)


def facing_deg(
    gp: GPIS, points_n: np.ndarray, normals: np.ndarray, tree: cKDTree | None = None
) -> np.ndarray:
    """Angle (degrees) between each unit normal (n, 3) at ``points_n`` (normalized frame) and the
    observed normal of the nearest training surface point (``tree``: a KD-tree of those points)."""
    if tree is None:
        tree = cKDTree(gp.X_[: gp.n_surface_])
    _, idx = tree.query(points_n)
    cos = np.einsum("ij,ij->i", gp.normals_[idx], normals)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


# ---------------------------------------------------------------------------- starts
def initial_contacts(
    gp: GPIS,
    n_starts: int,
    k: int,
    rng: np.random.Generator,
    init: str = "paper",
    s_thresh: float | None = None,
) -> np.ndarray:
    """Initial contacts (n_starts, k, 3) in the normalized frame.

    ``paper``: each contact uniform in the ball of radius 0.1 about the origin (Sec. 6.2).
    ``surface``: k distinct vertices of the GP surface mesh, preferring those with f_cov below
    ``s_thresh``.
    """
    check_choice("init", init, ("paper", "surface"))
    if init == "paper":
        v = rng.normal(size=(n_starts, k, 3))
        v /= np.linalg.norm(v, axis=2, keepdims=True)
        return v * 0.1 * rng.random((n_starts, k, 1)) ** (1.0 / 3.0)
    from ..shape.meshing import surface_mesh

    surf = surface_mesh(gp, resolution=40, with_normal_std=False)
    V = gp.to_normalized(surf.vertices)
    if s_thresh is not None:
        low = V[surf.vertex_attributes["variance"] < s_thresh]
        if len(low) >= k:
            V = low
    idx = np.stack([rng.choice(len(V), size=k, replace=False) for _ in range(n_starts)])
    return V[idx]


# ---------------------------------------------------------------------------- workers
_WORKER: dict = {}


def _gp_state(gp: GPIS) -> dict:
    """The arrays and parameters that rebuild ``gp`` in another process (no pickling of objects)."""
    return {
        "params": {
            "sigma": gp.sigma,
            "psi_factor": gp.psi_factor,
            "n_outer": gp.n_outer,
            "outer_radius": gp.outer_radius,
            "jitter": gp.jitter,
            "max_jitter": gp.max_jitter,
        },
        "X_": gp.X_,
        "y_": gp.y_,
        "n_surface_": gp.n_surface_,
        "psi_": gp.psi_,
        "L_": gp.L_,
        "alpha_": gp.alpha_,
        "center_": gp.center_,
        "scale_": gp.scale_,
        "normals_": gp.normals_,
        "jitter_": gp.jitter_,
        # the factor's row order and the rows' noise after GPIS.update (None / absent when fitted)
        **{k: getattr(gp, k) for k in ("perm_", "noise_var_", "updates_") if hasattr(gp, k)},
    }


def _gp_from_state(state: dict) -> GPIS:
    gp = GPIS(**state["params"])
    for key, val in state.items():
        if key != "params":
            setattr(gp, key, val)
    return gp


class _StartSolver:
    """Builds the NLP and IPOPT once, then solves and checks starts."""

    def __init__(self, gp: GPIS, settings: dict):
        self.gp = gp
        self.s = settings
        self.margin = math.radians(settings.get("normal_margin_deg") or 0.0)
        self.nlp = GraspNLP(
            gp,
            k=settings["contacts"],
            m=settings["cone_edges"],
            mu=settings["mu"],
            phi_min=settings["phi_min"],
            d_min_m=settings["d_min_m"],
            normal_thresh=None
            if settings.get("normal_thresh_deg") is None or settings.get("normal_mode") != "constraint"
            else math.radians(settings["normal_thresh_deg"]),
            w_min=settings.get("w_min", 0.0) if settings.get("normal_mode") == "constraint" else 0.0,
            margin=self.margin if settings.get("margin_mode") == "constraint" else 0.0,
        )
        self.ipopt = IpoptSolver(self.nlp, settings.get("ipopt_options"))
        self._warm = None
        self._data = cKDTree(gp.X_[: gp.n_surface_])  # the training surface points, normalized

    @property
    def warm(self) -> IpoptSolver:
        if self._warm is None:
            self._warm = IpoptSolver(self.nlp, self.s.get("ipopt_options"), warm=True)
        return self._warm

    def run(self, index: int, p0: np.ndarray) -> tuple[StartRecord, GraspCandidate | None]:
        """IPOPT from scratch on one start."""
        nlp, s_thresh = self.nlp, self.s["s_thresh"]
        par = nlp.parameters(p0[None], s_thresh)[0]
        x0 = nlp.initial_x(p0[None])[0]
        res = self.ipopt.solve(x0, par)
        return self.check(index, res.x, par, res.success, f"ipopt: {res.status}", res.iterations, res.seconds)

    def run_batch(self, indices, P0: np.ndarray) -> list:
        """The batched interior point on all of ``P0`` (B, k, 3), then IPOPT per start: warm from
        a converged start, from scratch otherwise."""
        nlp, s_thresh = self.nlp, self.s["s_thresh"]
        X0, PAR = nlp.initial_x(P0), nlp.parameters(P0, s_thresh)
        br = solve_batched(nlp, X0, PAR)
        share = br.seconds / len(P0)
        out = []
        for b, index in enumerate(indices):
            if br.converged[b]:
                res = self.warm.solve(br.x[b], PAR[b], br.lam_g[b], br.lam_x[b])
                how = "batched+ipopt"
                iters = int(br.iterations[b]) + res.iterations
            else:
                res = self.ipopt.solve(X0[b], PAR[b])
                how = f"batched {STATUS[int(br.status[b])]}, ipopt from scratch"
                iters = res.iterations
            out.append(
                self.check(
                    index, res.x, PAR[b], res.success, f"{how}: {res.status}", iters, share + res.seconds
                )
            )
        return out

    def check(self, index, x, par, converged, status, iterations, seconds):
        """Re-evaluate the solution on the model and decide whether to keep it."""
        nlp, gp, k, m = self.nlp, self.gp, self.nlp.k, self.nlp.m
        out, _ = nlp.evaluate(x[None], par[None], jac=False)
        g = out[0, 1:]
        viol_eq = np.abs(g[nlp.eq]).max(initial=0.0)
        viol_in = np.maximum(g[~nlp.eq], 0.0).max(initial=0.0)
        violation = float(max(viol_eq, viol_in))
        P = x[: 3 * k].reshape(k, 3)
        phi = x[3 * k :].reshape(k, m)
        pred = gp.predict(P, normalized=True, w_cov=True)
        normals = pred.w / np.linalg.norm(pred.w, axis=1, keepdims=True)
        normal_std = pred.normal_std
        a = par[: 3 * k].reshape(k, 3)
        e1 = par[3 * k : 6 * k].reshape(k, 3)
        e2 = par[6 * k : 9 * k].reshape(k, 3)
        tangents = (rotate_min(a, normals, e1), rotate_min(a, normals, e2))
        ok = np.isfinite(normals).all() and np.isfinite(P).all()
        W = primitive_wrenches(P, normals, nlp.mu, m, tangents=tangents) if ok else np.zeros((k * m, 6))
        closure = form_closure(W).closure if ok else False
        eps = epsilon_quality(W) if closure else 0.0
        # robust closure (see wrenches.narrowed_mu): the same contacts with cones narrowed by the margin
        margin = np.full(k, self.margin)
        mu_eff = narrowed_mu(nlp.mu, margin, m)
        robust = closure
        if closure and self.margin > 0:
            robust = form_closure(primitive_wrenches(P, normals, mu_eff, m, tangents=tangents)).closure
        q_cm = float(np.linalg.norm(P.mean(0)) * gp.scale_ * 100.0)
        cap = self.s.get("normal_thresh_deg")
        radius = curvature_radius_m(gp, P) if ok else np.zeros(k)
        facing = facing_deg(gp, P, normals, self._data) if ok else np.full(k, 180.0)
        trusted = bool(
            (cap is None or np.degrees(normal_std.max()) <= cap + 1e-6)
            and pred.w_norm.min() >= self.s.get("w_min", 0.0) - 1e-9
            and radius.min() >= self.s.get("min_radius_m", 0.0)
            and facing.max() <= self.s.get("facing_max_deg", 180.0)
        )
        kept = bool(converged and violation <= KEEP_VIOLATION and closure and robust and trusted)
        rec = StartRecord(
            start=int(index),
            converged=bool(converged),
            status=status,
            iterations=int(iterations),
            seconds=float(seconds),
            Q_cm=q_cm,
            epsilon=float(eps),
            max_variance=float(pred.cov.max()),
            violation=violation,
            closure=bool(closure),
            kept=kept,
            max_normal_std_deg=float(np.degrees(normal_std.max())),
            min_w_norm=float(pred.w_norm.min()),
            robust_closure=bool(robust) if self.margin > 0 else None,
            min_radius_m=float(radius.min()),
            max_facing_deg=float(facing.max()),
        )
        if not kept:
            return rec, None
        cand = GraspCandidate(
            contacts_m=gp.to_metric(P),
            normals=normals,
            contacts_n=P.copy(),
            variances=pred.cov.copy(),
            Q_cm=q_cm,
            epsilon=float(eps),
            phi=phi.copy(),
            s_thresh=float(self.s["s_thresh"]),
            mu=float(nlp.mu),
            start=int(index),
            iterations=int(iterations),
            seconds=float(seconds),
            status=status,
            violation=violation,
            normal_std=normal_std.copy(),
            w_norm=pred.w_norm,
            cone_margin=margin,
            mu_eff=mu_eff,
            gp_scale_m=float(gp.scale_),
            gp_centre_m=np.asarray(gp.center_, dtype=np.float64).copy(),
        )
        return rec, cand


def _worker_init(state: dict, settings: dict) -> None:
    _WORKER["solver"] = _StartSolver(_gp_from_state(state), settings)


def _run_batch(solver: _StartSolver, batch) -> list:
    if solver.s["solver"] == "batched":
        return solver.run_batch([i for i, _ in batch], np.stack([p0 for _, p0 in batch]))
    return [solver.run(i, p0) for i, p0 in batch]


def _worker_run(batch):
    return _run_batch(_WORKER["solver"], batch)


# ---------------------------------------------------------------------------- planning
def _same_grasp(a: np.ndarray, b: np.ndarray, tol: float) -> bool:
    """Whether contact sets a and b (k, 3) coincide up to finger order within ``tol``."""
    for perm in itertools.permutations(range(len(a))):
        if np.abs(a - b[list(perm)]).max() <= tol:
            return True
    return False


@dataclass(frozen=True)
class PlannerSettings:
    """Everything the contact planner depends on besides the model (see the module docstring).

    Parameters
    ----------
    starts : int
        Number of initial guesses (the paper: 1,000).
    s_thresh : float
        Bound on the shape variance at every contact (eq. 12).
    mu : float
        Friction coefficient of the linearized cones.
    contacts, cone_edges : int
        Number of contacts k (>= 2) and cone edges m.
    init : {"paper", "surface"}
        How initial guesses are drawn.
    seed : int
        Seed of the initial guesses.
    d_min_m : float
        Least distance between two contacts (metres).
    phi_min : float, optional
        Lower bound of the cone coefficients (default 0.1 / (k m)).
    dedup_tol_m : float
        Two kept grasps whose contacts agree within this (metres), up to order, count once.
    solver : {"batched", "ipopt"}
        The batched interior point finished by IPOPT (default), or IPOPT alone from every start.
    ipopt_options : dict, optional
        Extra IPOPT options.
    normal_thresh_deg : float or None
        Cap on the angular standard deviation of every contact's normal, degrees (in (0, 90)).
        None is the paper's planner: no cap, and the margin and the curvature and facing checks
        default to off.
    w_min : float
        Least |f_w| at a contact (normalized frame; 0 lifts it): no contact on a spurious zero level
        of f_d, where the normal is arbitrary.
    normal_mode : {"filter", "constraint"}
        ``filter`` (default) solves without the two normal rows and keeps only grasps that satisfy
        them; ``constraint`` puts them in the NLP of both solvers (the batched interior point and
        IPOPT) and re-checks them. ``constraint`` finds grasps where ``filter`` finds none but
        costs about 30 times the planning time (cylinder, 100 starts, a 30 deg cap).
    normal_margin_deg : float, optional
        Angular margin of the closure test, degrees, in [0, atan(mu cos(pi/m))): a grasp is kept
        only if it is in form closure with every friction cone narrowed to ``mu_eff =
        narrowed_mu(mu, margin, m)`` (:mod:`gpgrasp.planning.wrenches`), hence in closure for any
        true normals within the margin of the GP's. Default: :data:`NORMAL_MARGIN_DEG` with the
        normal cap, 0 (the paper's cones) when ``normal_thresh_deg`` is None.
    margin_mode : {"constraint", "filter"}
        ``constraint`` (default) builds eq. (13)'s cone edges with ``mu_eff`` in the NLP of both
        solvers (no extra cost per iteration); ``filter`` solves with ``mu`` and re-checks the
        closure with ``mu_eff``.
    min_radius_m : float, optional
        Least radius of curvature of the GP surface at every contact, metres (0 lifts it).
        Default: :data:`MIN_RADIUS_M` with the normal cap, 0 without.
    facing_max_deg : float, optional
        Largest angle between a contact's normal and the observed normal at the nearest training
        point, degrees, in (0, 180] (180 lifts it). Default: :data:`FACING_MAX_DEG` with the
        normal cap, 180 without.
    """

    starts: int = 1000
    s_thresh: float = 0.03
    mu: float = 0.8
    contacts: int = 3
    cone_edges: int = 8
    init: str = "paper"
    seed: int = 0
    d_min_m: float = 0.02
    phi_min: float | None = None
    dedup_tol_m: float = 1e-3
    solver: str = "batched"
    ipopt_options: dict | None = None
    normal_thresh_deg: float | None = None
    w_min: float = W_MIN
    normal_mode: str = "filter"
    normal_margin_deg: float | None = None
    margin_mode: str = "constraint"
    min_radius_m: float | None = None
    facing_max_deg: float | None = None

    @classmethod
    def paper(cls, **changes) -> PlannerSettings:
        """The paper's planner (the default): no cap on the normals, the paper's cones, no
        curvature or facing check (``changes`` set other fields)."""
        return cls(**{"normal_thresh_deg": None, **changes})

    @classmethod
    def trusted(cls, **changes) -> PlannerSettings:
        """The trusted-normal planner: the cap :data:`NORMAL_THRESH_DEG` with its margin and its
        curvature and facing checks (``changes`` set other fields)."""
        return cls(**{"normal_thresh_deg": NORMAL_THRESH_DEG, **changes})

    def resolved(self) -> dict:
        """Every field checked (a ValueError naming it) and the defaults that depend on the cap
        settled: the settings record the planner runs with and GRASPS.json keeps."""
        starts = check_int("starts", self.starts, minimum=1)
        check_positive("s_thresh", self.s_thresh)
        check_positive("mu", self.mu)
        contacts = check_int("contacts", self.contacts, minimum=2)
        cone_edges = check_int("cone_edges", self.cone_edges, minimum=3)
        check_positive("d_min_m", self.d_min_m)
        check_positive("dedup_tol_m", self.dedup_tol_m)
        check_choice("solver", self.solver, ("batched", "ipopt"))
        cap = self.normal_thresh_deg
        if cap is not None:
            check_normal_thresh_deg(cap)
        check_nonnegative("w_min", self.w_min)
        check_choice("normal_mode", self.normal_mode, ("filter", "constraint"))
        margin = self.normal_margin_deg
        if margin is None:
            margin = 0.0 if cap is None else NORMAL_MARGIN_DEG
        margin = check_normal_margin_deg(margin, self.mu, cone_edges)
        check_choice("margin_mode", self.margin_mode, ("constraint", "filter"))
        robust = cap is not None  # the defaults of the trusted-normal checks apply
        min_radius_m = self.min_radius_m
        if min_radius_m is None:
            min_radius_m = MIN_RADIUS_M if robust else 0.0
        check_nonnegative("min_radius_m", min_radius_m)
        facing = self.facing_max_deg
        if facing is None:
            facing = FACING_MAX_DEG if robust else 180.0
        check_positive("facing_max_deg", facing)
        if not facing <= 180.0:
            raise ValueError(f"facing_max_deg must be at most 180 degrees, got {facing!r}")
        return {
            "solver": self.solver,
            "starts": starts,
            "s_thresh": float(self.s_thresh),
            "mu": float(self.mu),
            "contacts": contacts,
            "cone_edges": cone_edges,
            "init": self.init,
            "seed": int(self.seed),
            "d_min_m": float(self.d_min_m),
            "phi_min": self.phi_min,
            "dedup_tol_m": float(self.dedup_tol_m),
            "ipopt_options": self.ipopt_options or {},
            "normal_thresh_deg": None if cap is None else float(cap),
            "w_min": float(self.w_min),
            "normal_mode": self.normal_mode,
            "normal_margin_deg": margin,
            "mu_eff": narrowed_mu(self.mu, math.radians(margin), cone_edges),
            "margin_mode": self.margin_mode,
            "min_radius_m": float(min_radius_m),
            "facing_max_deg": float(facing),
        }


def plan_grasps(
    gp: GPIS,
    settings: PlannerSettings | None = None,
    *,
    workers: int | None = None,
    progress: bool = False,
) -> PlanResult:
    """Plan grasps on ``gp`` from ``settings.starts`` initial guesses (see the module docstring
    and :class:`PlannerSettings`) over ``workers`` processes (default: the machine's cores; 1
    solves in this process), with a progress bar over the starts when ``progress``."""
    gp.check_fitted()
    settings = (settings or PlannerSettings()).resolved()
    starts, s_thresh, contacts = settings["starts"], settings["s_thresh"], settings["contacts"]
    solver, init, seed = settings["solver"], settings["init"], settings["seed"]
    dedup_tol_m, normal_thresh_deg = settings["dedup_tol_m"], settings["normal_thresh_deg"]
    t0 = time.perf_counter()
    # the best any contact can do: the smallest variance on the surface (at the training points)
    min_var = float(gp.predict(gp.surface_points_m).cov.min())
    if s_thresh < min_var:
        reason = (
            f"S_thresh {s_thresh:g} is below the model's smallest surface variance {min_var:.3g}: "
            "no point of the surface is certain enough"
        )
        return PlanResult(
            grasps=[], starts=[], settings=settings, seconds=time.perf_counter() - t0, reason=reason
        )
    rng = np.random.default_rng(seed)
    P0 = initial_contacts(gp, starts, contacts, rng, init, s_thresh)
    jobs = list(enumerate(P0))
    n_workers = worker_count(workers, starts)
    # shares of the starts: the batched solver gains from large batches; IPOPT alone from small ones
    # (a live progress bar, even load)
    if solver == "batched":
        size = max(1, min(500, math.ceil(starts / n_workers)))
    else:
        size = max(1, math.ceil(starts / (n_workers * 8)))
    batches = [jobs[i : i + size] for i in range(0, starts, size)]
    here = functools.cache(lambda: _StartSolver(gp, settings))  # built only if used in this process
    results: list = []
    for _, part in imap(
        _worker_run,
        batches,
        workers=1 if starts < PARALLEL_MIN_STARTS else n_workers,
        initializer=_worker_init,
        initargs=(_gp_state(gp), settings),
        local=lambda batch: _run_batch(here(), batch),
        progress=progress and Progress(desc="planning", unit="start", total=starts, weight=len),
    ):
        results.extend(part)
    records: list[StartRecord] = []
    grasps: list[GraspCandidate] = []
    tol_n = dedup_tol_m / gp.scale_
    for rec, cand in sorted(results, key=lambda rc: rc[0].start):
        if cand is not None:
            dup = next((g.start for g in grasps if _same_grasp(cand.contacts_n, g.contacts_n, tol_n)), None)
            if dup is None:
                grasps.append(cand)
            else:
                rec = StartRecord(**{**asdict(rec), "duplicate_of": dup})
        records.append(rec)
    reason = None
    if not grasps:
        n_conv = sum(r.converged for r in records)
        reason = (
            f"none of {starts} starts gave a grasp: {n_conv} converged, "
            f"{sum(r.converged and r.closure for r in records)} of those in form closure"
        )
        if normal_thresh_deg is not None:
            n_cl = [r for r in records if r.converged and r.closure]
            best = min((r.max_normal_std_deg for r in n_cl), default=None)
            reason += f"; normal cap {normal_thresh_deg:g} deg" + (
                f" (the surest of those: {best:.1f} deg)" if best is not None else ""
            )
    return PlanResult(
        grasps=grasps, starts=records, settings=settings, seconds=time.perf_counter() - t0, reason=reason
    )

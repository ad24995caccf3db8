"""Gaussian-process implicit surface (paper Sec. 3.1, eqs. 1-9).

The GP maps a point ``x`` to ``y = (d, w)``: the signed distance ``d`` to the surface and its
gradient ``w``, the outward normal. It is trained, as in the paper, on

* the surface points (``d = 0``) with their normals,
* the origin of the normalized frame as an interior point (``d = -1``, value only),
* points on a sphere of radius 1.2 (``d = +1``, value only: there is no normal out there),

after the cloud is normalized into the unit ball (hence into [-1, 1]^3): ``x_n = (x - center) /
scale``. ``center`` is the cloud's centroid (the paper's object-frame origin, footnote 1) and
``scale`` its largest distance from it. The GP's outputs ``f_d``, ``f_w = grad f_d`` and ``f_cov``
are functions on that normalized frame; queries may be given in either frame.

The kernel parameter is ``psi = psi_factor * (largest pairwise distance of the training inputs)``.
The paper uses ``psi_factor = 1``; in 3-D the thin-plate covariance with derivative observations
is then indefinite and its Cholesky factorization fails, so the default is 1.5 (positive definite
on every cloud tested, see ``tests/shape/test_kernels.py``). ``psi_factor=1`` stays reachable,
with an explicit ``jitter``.

>>> from gpgrasp.objects import load_object
>>> from gpgrasp.sensing import sample_surface
>>> import numpy as np
>>> cloud = sample_surface(load_object("sphere").mesh, 200, np.random.default_rng(0))
>>> gp = GPIS().fit(cloud.points, cloud.normals)
>>> pred = gp.predict(cloud.points[:5])
>>> bool(np.all(np.abs(pred.d) < 1e-2))
True
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass, replace

import numpy as np
from scipy.linalg import cho_solve, cholesky, solve_triangular
from scipy.linalg.blas import dtrmm as _dtrmm
from scipy.linalg.lapack import dtrtri as _dtrtri
from scipy.linalg.lapack import dtrtrs as _dtrtrs

from .._io import load_versioned_npz, save_versioned_npz
from .._validation import (
    as_points,
    as_unit_vectors,
    check_int,
    check_nonnegative,
    check_positive,
)
from .kernels import cross_covariance, largest_pairwise_distance, train_covariance

__all__ = [
    "GPIS",
    "PSI_FACTOR_DEFAULT",
    "SCHEMA",
    "SCHEMA_UPDATED",
    "GPPrediction",
    "TouchNoise",
    "fibonacci_sphere",
    "normal_std",
]

SCHEMA = 1
SCHEMA_UPDATED = 2  # a model changed by GPIS.update: its factor's row order and per-row noise stored too
_UNIT_TOL = 1e-6  # how far from length 1 a measured normal given to GPIS.update may be
PSI_FACTOR_DEFAULT = 1.5
_CHUNK = 512
_COV_CHUNK = 1024  # points per chunk of a batched prediction (best of 256..4096 with f_cov, N ~ 300)
_POOL: dict = {}


def _threads() -> int:
    """Threads for large batched predictions: ``GPGRASP_THREADS``, else the cores (at most 8)."""
    env = os.environ.get("GPGRASP_THREADS")
    if env:
        return max(1, int(env))
    return max(1, min(os.cpu_count() or 1, 8))


def _pool(n: int):
    """The prediction threads of this process: a process forked from one that had them inherits
    the pool but not its threads (a map on it would wait for ever), so it makes its own."""
    from concurrent.futures import ThreadPoolExecutor

    if _POOL.get("n") != n or _POOL.get("pid") != os.getpid():
        _POOL["pool"] = ThreadPoolExecutor(n, thread_name_prefix="gpis")
        _POOL["n"], _POOL["pid"] = n, os.getpid()
    return _POOL["pool"]


def _one_blas_thread():
    """A context in which BLAS runs one thread. The batched predictions run in it, so that their
    results do not depend on the BLAS threads of the process (a product with ``L^-1`` differs by
    about 1e-13 between one and two OpenBLAS threads at 300 rows, enough to move an IPOPT solution
    by 1e-8: the planner's results would depend on its workers). One controller, made on first
    use (a fresh ``threadpool_limits`` scans the loaded libraries, ~0.4 ms; this costs ~10 us)."""
    ctl = _POOL.get("blas")
    if ctl is None:
        from threadpoolctl import ThreadpoolController

        ctl = _POOL["blas"] = ThreadpoolController()
    return ctl.limit(limits=1, user_api="blas")


def fibonacci_sphere(n: int, radius: float = 1.0) -> np.ndarray:
    """``n`` evenly spread points on a sphere (a Fibonacci lattice), deterministic."""
    i = np.arange(n, dtype=np.float64) + 0.5
    polar = np.arccos(1.0 - 2.0 * i / n)
    azim = np.pi * (1.0 + 5.0**0.5) * i
    return radius * np.column_stack(
        [np.cos(azim) * np.sin(polar), np.sin(azim) * np.sin(polar), np.cos(polar)]
    )


@dataclass(frozen=True)
class GPPrediction:
    """GP outputs at ``m`` query points, all on the normalized frame.

    ``d`` is f_d (m,), ``w`` is f_w = grad f_d (m, 3), ``cov`` is f_cov = [cov(y*)]_11 (m,).
    ``grad_cov`` (m, 3) and ``hess_d`` (m, 3, 3, the Jacobian of f_w) are derivatives with
    respect to the normalized coordinates, present when asked for. ``w_cov`` (m, 3, 3) is the
    posterior covariance of grad f_d (the lower-right block of cov(y*), eqs. 5 and 8) and
    ``grad_w_cov`` (m, 3, 3, 3) its derivative, ``[i, c, b, a] = d w_cov[i, c, b] / dx_a``.

    Frames: f_d is in normalized units, so in metres (input frame) grad f_d is ``w / scale_`` and
    its covariance ``w_cov / scale_**2``; the normal's angular spread :attr:`normal_std` is the
    same in both frames.
    """

    d: np.ndarray
    w: np.ndarray
    cov: np.ndarray | None = None
    grad_cov: np.ndarray | None = None
    hess_d: np.ndarray | None = None
    w_cov: np.ndarray | None = None
    grad_w_cov: np.ndarray | None = None

    @property
    def w_norm(self) -> np.ndarray:
        """|grad f_d| (m,), normalized frame (a slope: about 1 on a surface the GP knows)."""
        return np.linalg.norm(self.w, axis=1)

    @property
    def normal_std(self) -> np.ndarray:
        """Angular standard deviation of the normal (m,), radians: see :func:`normal_std`."""
        if self.w_cov is None:
            raise ValueError("normal_std needs w_cov: predict with w_cov=True")
        return normal_std(self.w, self.w_cov)


def tangential_variance(w: np.ndarray, w_cov: np.ndarray) -> np.ndarray:
    """``tr(P Sigma P) / 2`` (m,) with ``P = I - n n^T``, ``n = w / |w|``: the variance of grad f_d
    across the mean normal, per tangent direction (the mean of the two tangential eigenvalues)."""
    wn2 = np.maximum((w * w).sum(1), 1e-300)
    tr = np.trace(w_cov, axis1=1, axis2=2)
    return 0.5 * (tr - np.einsum("mi,mij,mj->m", w, w_cov, w) / wn2)


def normal_std(w: np.ndarray, w_cov: np.ndarray) -> np.ndarray:
    """Angular standard deviation (radians) of the normal ``n = w / |w|`` for mean gradients ``w``
    (m, 3) with covariances ``w_cov`` (m, 3, 3), to first order:

        sigma_theta = sqrt(tr(P Sigma P) / 2) / |w|,    P = I - n n^T.

    A tangential perturbation ``e`` of ``w`` turns the normal by ``|e| / |w|``; ``tr(P Sigma P) / 2``
    is its variance along one tangent direction (the RMS of the two tangential eigenvalues, not
    the largest), so an isotropic ``Sigma = s^2 I`` gives ``s / |w|``. Infinite where ``w = 0``.
    """
    w = np.asarray(w, dtype=np.float64)
    tv = np.maximum(tangential_variance(w, np.asarray(w_cov, dtype=np.float64)), 0.0)
    wn = np.linalg.norm(w, axis=1)
    with np.errstate(divide="ignore"):
        return np.where(wn > 0.0, np.sqrt(tv) / np.where(wn > 0.0, wn, 1.0), np.inf)


@dataclass(frozen=True)
class TouchNoise:
    """Noise of the observations :meth:`GPIS.update` adds, and the target of free-space points.

    Standard deviations in the GP's output units, as ``GPIS.sigma`` (f_d is in normalized units,
    so a touch's position error of ``e`` metres along the normal is about ``e / scale_``).

    surface : float
        f_d = 0 at a touched point (default 0.01, the fit's sigma).
    normal : float
        Each component of grad f_d = the measured unit normal (default 0.05: a normal from touch is
        less sure than one from a dense cloud).
    outside : float
        f_d = ``outside_value`` at a free-space point (default 0.5: the point is known to be
        outside, not how far; a loose value observation pulls f_d up without forcing a slope).
    outside_value : float
        The target of free-space points (> 0; default 1.0, the value of the outer sphere's points,
        :meth:`GPIS.fixed_points`).
    """

    surface: float = 0.01
    normal: float = 0.05
    outside: float = 0.5
    outside_value: float = 1.0

    def __post_init__(self):
        for name in ("surface", "normal", "outside", "outside_value"):
            check_positive(f"TouchNoise.{name}", getattr(self, name))

    def to_dict(self) -> dict:
        return {k: float(getattr(self, k)) for k in ("surface", "normal", "outside", "outside_value")}


class _InverseFactor:
    """Products with ``L^-1``, the inverse of the lower Cholesky factor ``L`` (N, N), against many
    right-hand sides at once: a triangular matrix product (dtrmm) instead of a triangular solve.

    ``L^-1`` is formed once per factor (LAPACK dtrtri, ``N^3 / 3`` flops: about a millisecond at
    N ~ 300). OpenBLAS's dtrmm runs at about its dgemm rate: 600,000 right-hand sides per second
    on one core at N = 305, against 375,000 for the blocked dtrsm (dgemm panels, small dtrsm
    diagonal blocks) it replaced, measured on 1,024-row panels (the chunks of :meth:`GPIS.predict`;
    the whole prediction before and after: ``benchmarks/bench_shape.py``). The variances it gives
    differ from Cholesky solves' by about ``1e-14 psi^3`` (``tests/shape/test_gpis.py``).

    Right-hand sides are the rows of a Fortran-ordered ``V`` (r, N), overwritten.
    """

    def __init__(self, L: np.ndarray):
        Linv, info = _dtrtri(L, lower=1)
        if info != 0:
            raise ValueError(f"the GPIS factor L_ is singular (dtrtri info {info}): not a valid model")
        self.Linv = np.asfortranarray(np.tril(Linv))

    def forward(self, V: np.ndarray) -> np.ndarray:
        """``V L^-T`` (each row v of V becomes ``L^-1 v``)."""
        return _dtrmm(1.0, self.Linv, V, side=1, lower=1, trans_a=1, overwrite_b=1)

    def backward(self, V: np.ndarray) -> np.ndarray:
        """``V L^-1`` (each row v of V becomes ``L^-T v``)."""
        return _dtrmm(1.0, self.Linv, V, side=1, lower=1, overwrite_b=1)


class GPIS:
    """Gaussian-process implicit surface with the thin-plate kernel.

    Parameters
    ----------
    sigma : float
        Output noise standard deviation of eqs. (7)-(8) (added as ``sigma**2 I``). The paper's
        ``S_thresh = 0.03`` is three times its default 0.01.
    psi_factor : float
        ``psi`` of eq. (6) is this times the largest pairwise distance of the training inputs.
    n_outer, outer_radius : int, float
        The exterior points (``d = +1``): ``n_outer`` evenly spread points on a sphere of this
        radius in the normalized frame.
    jitter : float
        Extra diagonal added to ``K + sigma^2 I`` before factorization (default none).
    max_jitter : float
        If the factorization fails, the jitter is raised tenfold (with a warning) up to this value;
        the default 0 means a failure is an error. The jitter used is stored in ``jitter_``.
    """

    def __init__(
        self,
        sigma: float = 0.01,
        psi_factor: float = PSI_FACTOR_DEFAULT,
        n_outer: int = 20,
        outer_radius: float = 1.2,
        jitter: float = 0.0,
        max_jitter: float = 0.0,
    ):
        self.sigma = sigma
        self.psi_factor = psi_factor
        self.n_outer = n_outer
        self.outer_radius = outer_radius
        self.jitter = jitter
        self.max_jitter = max_jitter

    # ------------------------------------------------------------------ fitting
    def check_params(self) -> None:
        """Raise a ValueError naming the first hyperparameter out of its range."""
        check_positive("sigma", self.sigma)
        check_positive("psi_factor", self.psi_factor)
        check_int("n_outer", self.n_outer, minimum=0)
        if check_positive("outer_radius", self.outer_radius) <= 1.0:
            raise ValueError(f"outer_radius must be > 1 (outside the unit ball), got {self.outer_radius}")
        check_nonnegative("jitter", self.jitter)
        check_nonnegative("max_jitter", self.max_jitter)

    @staticmethod
    def normalization(points: np.ndarray) -> tuple[np.ndarray, float]:
        """``(center, scale)`` that map ``points`` into the unit ball: centroid and largest radius."""
        center = points.mean(axis=0)
        scale = float(np.linalg.norm(points - center, axis=1).max())
        return center, scale

    def fixed_points(self) -> tuple[np.ndarray, np.ndarray]:
        """The value-only training inputs and targets: origin (-1) and the outer sphere (+1)."""
        X = np.vstack([np.zeros((1, 3)), fibonacci_sphere(int(self.n_outer), float(self.outer_radius))])
        y = np.concatenate([[-1.0], np.ones(int(self.n_outer))])
        return X, y

    def fit(self, points, normals, *, center=None, scale=None) -> GPIS:
        """Fit to surface ``points`` (n, 3) in metres and their outward ``normals`` (n, 3).

        ``center`` and ``scale`` fix the normalization (default: from ``points``), so that a
        filtered subset can be fitted in the frame of the whole cloud.
        """
        self.check_params()
        P = as_points("points", points, min_count=3)
        Nrm = as_unit_vectors("normals", normals)
        if len(Nrm) != len(P):
            raise ValueError(f"points and normals differ in length: {len(P)} and {len(Nrm)}")
        if center is None or scale is None:
            center, scale = self.normalization(P)
        center = np.asarray(center, dtype=np.float64).reshape(3)
        scale = float(scale)
        if not scale > 1e-9:
            raise ValueError("all points are identical: the cloud has no extent")
        Pn = (P - center) / scale
        if np.linalg.matrix_rank(Pn - Pn.mean(0), tol=1e-9) < 2:
            raise ValueError("points are collinear: a surface needs points spread in two directions")
        self._fit_normalized(Pn, Nrm, center, scale)
        return self

    def fit_informative(
        self,
        points,
        normals,
        *,
        tol_distance: float = 0.02,
        tol_normal_deg: float = 45.0,
        max_points: int = 300,
    ):
        """Run the informative-point filter (Sec. 6.1) on a raw cloud, then fit to what it kept.

        The normalization is that of the whole raw cloud. Returns the
        :class:`~gpgrasp.shape.selection.FilterResult` (its ``indices`` index ``points``). When
        the filter keeps fewer than the 3 points a fit needs, the first raw points not kept are
        added, with a warning, and counted in its ``padded``.
        """
        from .selection import select_informative

        self.check_params()
        P = as_points("points", points, min_count=3)
        Nrm = as_unit_vectors("normals", normals)
        if len(Nrm) != len(P):
            raise ValueError(f"points and normals differ in length: {len(P)} and {len(Nrm)}")
        center, scale = self.normalization(P)
        if not scale > 1e-9:
            raise ValueError("all points are identical: the cloud has no extent")
        Xf, yf = self.fixed_points()
        result = select_informative(
            (P - center) / scale,
            Nrm,
            Xf,
            yf,
            sigma=float(self.sigma),
            psi_factor=float(self.psi_factor),
            tol_distance=tol_distance,
            tol_normal_deg=tol_normal_deg,
            max_points=max_points,
        )
        if len(result.indices) < 3:  # a fit needs 3 points: pad with the first raw points not kept
            extra = np.setdiff1d(np.arange(len(P)), result.indices)[: 3 - len(result.indices)]
            warnings.warn(
                f"the informative-point filter kept {len(result.indices)} point(s); padded to 3 with "
                f"raw points {extra.tolist()} (recorded as the filter's padded count)",
                stacklevel=2,
            )
            result = replace(
                result, indices=np.concatenate([result.indices, extra]).astype(np.int64), padded=len(extra)
            )
        self.fit(P[result.indices], Nrm[result.indices], center=center, scale=scale)
        return result

    def _fit_normalized(self, Pn, Nrm, center, scale) -> None:
        Xf, yf = self.fixed_points()
        ns = len(Pn)
        X = np.vstack([Pn, Xf])
        y = np.concatenate([np.zeros(ns), yf, Nrm.reshape(-1)])
        psi = float(self.psi_factor) * largest_pairwise_distance(X)
        K = train_covariance(X, ns, psi)
        K[np.diag_indices_from(K)] += float(self.sigma) ** 2
        L, jit = _cholesky_with_jitter(K, float(self.jitter), float(self.max_jitter))
        self.center_ = center
        self.scale_ = scale
        self.X_ = X
        self.y_ = y
        self.n_surface_ = ns
        self.psi_ = psi
        self.L_ = np.asfortranarray(L)
        self.alpha_ = cho_solve((L, True), y, check_finite=False)
        self.jitter_ = jit
        self.normals_ = Nrm.copy()
        self.perm_ = None  # the factor's rows are the layout's (see update)
        self.noise_var_ = None  # sigma^2 on every row
        self.updates_ = []

    def check_fitted(self) -> None:
        """Raise a ValueError unless the model is fitted (or loaded)."""
        if not hasattr(self, "L_"):
            raise ValueError("this GPIS is not fitted yet: call fit() or GPIS.load() first")

    # ------------------------------------------------------------ touch update
    def update(self, points=None, normals=None, *, outside=None, noise=None, normalized=False) -> GPIS:
        """Add observations from touch to the training set, by a block update of the factor.

        Parameters
        ----------
        points : array (k, 3), optional
            Touched surface points (metres, input frame; normalized with ``normalized``): f_d = 0.
        normals : array (k, 3), optional
            Their measured outward unit normals (grad f_d = normal, as the fit's normals). Without
            them the touched points are value observations only.
        outside : array (j, 3), optional
            Free-space points, e.g. along a finger's path that met nothing: value observations
            f_d = ``noise.outside_value`` (> 0, the outer sphere's convention).
        noise : TouchNoise, optional
            Standard deviations of the new observations (default ``TouchNoise()``).

        The model's normalization (``center_``, ``scale_``) and kernel parameter ``psi_`` stay
        fixed, so f_d and f_cov keep their scale: variances before and after compare directly.
        The model's ``jitter_`` is added to the new rows too, so the updated model is the GP of
        ``K(X_) + diag(noise_var_) + jitter_ I`` on the union, as a refit would give.

        Row order. :meth:`predict` builds cross covariances in the layout of
        :mod:`gpgrasp.shape.kernels`: values of every input ``X_``, then gradients of the first
        ``n_surface_`` inputs. So a touched point with a normal enters ``X_`` at ``n_surface_``
        (its value row in the middle of the value block, before the fixed points) and its
        gradient rows at the end; value-only points enter at the end of ``X_`` (before the
        gradient block). The factor instead keeps its rows in the order the observations came,
        each update's rows appended below the old ones:

            L_new = [[L, 0], [B^T, C]],  B = L^-1 K_old,new,  C = chol(K_new,new + noise - B^T B)

        (no refit; the old factor is reused as it is). ``perm_`` records the order: factor row
        ``i`` is layout row ``perm_[i]``, i.e. ``L_ L_^T = K[perm_][:, perm_]``. Predictions gather
        their right-hand sides into that order before the triangular solves (norms of ``L^-1 k``
        do not depend on it) and scatter ``K^-1 k`` back; ``y_``, ``alpha_``, ``X_`` and
        ``noise_var_`` stay in the layout. A fitted model has ``perm_ = None``.

        Returns self. Each call is recorded in ``updates_`` (counts of each kind, the noise) and
        saved with the model.
        """
        self.check_fitted()
        if noise is None:
            noise = TouchNoise()
        if not isinstance(noise, TouchNoise):
            raise ValueError(f"noise must be a TouchNoise, got {type(noise).__name__}")
        P, Nrm, Po = self._touch_inputs(points, normals, outside, normalized)
        with_normal = Nrm is not None
        Pa = P if with_normal else np.zeros((0, 3))
        Pv = np.vstack([np.zeros((0, 3)) if with_normal else P, Po])
        kb = 0 if with_normal else len(P)
        yv = np.concatenate([np.zeros(kb), np.full(len(Po), float(noise.outside_value))])
        var_v = np.concatenate([np.full(kb, noise.surface**2), np.full(len(Po), noise.outside**2)])
        from threadpoolctl import threadpool_limits

        # the solves are small (N x 4k): one BLAS thread is as fast, and spares a busy machine
        # the threads' contention (a median of 100+ ms instead of 2-6 ms measured on 2 loaded cores)
        with threadpool_limits(1, user_api="blas"):
            self._append_observations(
                Pa, np.zeros((0, 3)) if Nrm is None else Nrm, Pv, yv, var_v, noise.surface**2, noise.normal**2
            )
        self.updates_ = [
            *getattr(self, "updates_", []),
            {"with_normal": len(Pa), "value_only": kb, "outside": len(Po), "noise": noise.to_dict()},
        ]
        return self

    def translate(self, offset_m) -> GPIS:
        """Move the whole model by ``offset_m`` (3,) metres in its input frame, in place: afterwards
        ``f_d(x)``, its gradient and every variance equal the old model's at ``x - offset_m``
        (the normalization's centre moves; the training set, the factor and ``psi_`` stay, in the
        normalized frame). E.g. the object found elsewhere than the nominal pose by touch
        (:func:`~gpgrasp.shape.registration.locate`). Returns self."""
        self.check_fitted()
        try:
            t = np.asarray(offset_m, dtype=np.float64)
        except (TypeError, ValueError):
            t = np.zeros(0)
        if t.shape != (3,) or not np.isfinite(t).all():
            raise ValueError(f"offset_m must be 3 finite numbers (metres), got {offset_m!r}")
        self.center_ = np.asarray(self.center_, dtype=np.float64) + t
        return self

    def _touch_inputs(self, points, normals, outside, normalized):
        """Checked ``(points_n, normals or None, outside_n)`` of :meth:`update`, in the normalized frame."""
        P = np.zeros((0, 3)) if points is None else as_points("points", points, min_count=0)
        Po = np.zeros((0, 3)) if outside is None else as_points("outside", outside, min_count=0)
        Nrm = None
        if normals is not None:
            Nrm = as_points("normals", normals, min_count=0)
            if len(Nrm) != len(P):
                raise ValueError(f"points and normals differ in length: {len(P)} and {len(Nrm)}")
            length = np.linalg.norm(Nrm, axis=1)
            off = np.abs(length - 1.0) > _UNIT_TOL
            if off.any():
                i = int(np.flatnonzero(off)[0])
                raise ValueError(f"normals must be unit vectors, row {i} has length {length[i]:.6g}")
        if len(P) + len(Po) == 0:
            raise ValueError("update needs at least one point (points or outside), got none")
        if not normalized:
            P, Po = (P - self.center_) / self.scale_, (Po - self.center_) / self.scale_
        radius = self.valid_radius_n
        for name, Q in (("points", P), ("outside", Po)):
            r = np.linalg.norm(Q, axis=1)
            if len(r) and r.max() > radius:
                i = int(np.argmax(r))
                raise ValueError(
                    f"{name}[{i}] lies {r[i]:.4g} from the centre (normalized frame), outside the "
                    f"valid radius {radius:.4g} of this model (where the kernel is a covariance)"
                )
        new = np.vstack([P, Po])
        if len(new) > 1:
            far = largest_pairwise_distance(new)
            if far > self.psi_:
                raise ValueError(
                    f"the new points span {far:.4g} (normalized frame), more than psi = "
                    f"{self.psi_:.4g}: the kernel is no covariance at that distance"
                )
        return P, Nrm, Po

    def _append_observations(self, Pa, Na, Pv, yv, var_v, var_a, var_w) -> None:
        """Block Cholesky update (the layout and row order of :meth:`update`).

        ``Pa`` (ka, 3) normalized points with unit normals ``Na`` (value noise ``var_a``, gradient
        noise ``var_w``); ``Pv`` (kv, 3) value-only points with targets ``yv`` and noise ``var_v``.
        """
        X, ns, psi, L = self.X_, self.n_surface_, self.psi_, self.L_
        n, N = len(X), len(self.y_)
        ka, kv = len(Pa), len(Pv)
        k = ka + kv
        Xn = np.vstack([Pa, Pv])  # new inputs, the first ka with normals
        # the new observations in their factor order: values of Xn, then gradients of Pa (kernels.py)
        K_nn = train_covariance(Xn, ka, psi)  # eqs. (2)-(6)
        var_n = np.concatenate([np.full(ka, var_a), var_v, np.full(3 * ka, var_w)])
        K_nn[np.diag_indices_from(K_nn)] += var_n + float(self.jitter_)
        cc = cross_covariance(Xn, X, ns, psi)  # (k, 4, N): cov of the new outputs with the old layout
        K_on = np.empty((N, k + 3 * ka))
        K_on[:, :k] = cc[:, 0, :].T
        K_on[:, k:] = cc[:ka, 1:, :].reshape(3 * ka, N).T
        perm = self._perm()
        B = solve_triangular(L, K_on if perm is None else K_on[perm], lower=True, check_finite=False)
        S = K_nn - B.T @ B  # the Schur complement of the old rows
        try:
            C = cholesky(S, lower=True, check_finite=False)
        except np.linalg.LinAlgError:
            raise ValueError(
                "the new observations' covariance given the model (K_new,new + noise - B^T B) is not "
                "positive definite: they repeat what the model knows to round-off; raise their noise"
            ) from None
        M = N + len(var_n)
        L_new = np.zeros((M, M), order="F")
        L_new[:N, :N] = L
        L_new[N:, :N] = B.T
        L_new[N:, N:] = C
        # where the old and the new rows go in the new layout
        n_new = n + k
        old2new = np.concatenate([np.arange(ns), np.arange(ns, n) + ka, n_new + np.arange(3 * ns)])
        new_rows = np.concatenate(
            [ns + np.arange(ka), n + ka + np.arange(kv), n_new + 3 * ns + np.arange(3 * ka)]
        )
        perm_new = np.concatenate([old2new if perm is None else old2new[perm], new_rows])
        y = np.empty(M)
        y[old2new] = self.y_
        y[new_rows] = np.concatenate([np.zeros(ka), yv, Na.reshape(-1)])
        noise_var = np.empty(M)
        noise_var[old2new] = self._noise_var()
        noise_var[new_rows] = var_n
        alpha = np.empty(M)
        alpha[perm_new] = cho_solve((L_new, True), y[perm_new], check_finite=False)
        self.X_ = np.vstack([X[:ns], Pa, X[ns:], Pv])
        self.n_surface_ = ns + ka
        self.normals_ = np.vstack([self.normals_, Na])
        self.y_ = y
        self.noise_var_ = noise_var
        self.L_ = L_new
        self.perm_ = perm_new
        self.alpha_ = alpha
        for key in ("_factor_key", "_small_key", "_order_key"):  # ids of freed arrays may come back
            self.__dict__.pop(key, None)

    def _noise_var(self) -> np.ndarray:
        """The noise variance added to each training row, in the layout (without ``jitter_``)."""
        nv = getattr(self, "noise_var_", None)
        return np.full(len(self.y_), float(self.sigma) ** 2) if nv is None else nv

    def _perm(self):
        """``perm_`` (factor row i is layout row perm_[i]) or None where they agree."""
        return getattr(self, "perm_", None)

    def _order(self):
        """``(perm, inverse)`` of the factor's rows, or ``(None, None)``; checked once per factor.

        The check, ``L (L^T alpha[perm]) = y[perm]`` to round-off, catches a factor copied
        without its ``perm_`` (its variances would be silently wrong).
        """
        key = (id(self.L_), id(self.alpha_))
        if getattr(self, "_order_key", None) != key:
            perm = self._perm()
            a = self.alpha_ if perm is None else self.alpha_[perm]
            y = self.y_ if perm is None else self.y_[perm]
            t = self.L_.T @ a
            r = self.L_ @ t - y
            # backward error of a Cholesky solve: |E| <~ N eps |L| |L^T|, so |r| <~ N eps tr(K) |a|
            bound = 1e-8 * (np.linalg.norm(y) + float((self.L_**2).sum()) * np.linalg.norm(a))
            if not np.linalg.norm(r) <= bound:
                raise ValueError(
                    "the GPIS factor L_ does not solve K alpha_ = y_ in the row order perm_ "
                    f"(residual {np.linalg.norm(r):.3g}): a model copied without its perm_?"
                )
            self._inv = None if perm is None else np.argsort(perm)
            self._order_key = key
        perm = self._perm()
        return perm, self._inv

    # -------------------------------------------------------------- frames
    def to_normalized(self, x_m) -> np.ndarray:
        """Metres in the input frame to the GP's normalized frame."""
        self.check_fitted()
        return (np.asarray(x_m, dtype=np.float64) - self.center_) / self.scale_

    def to_metric(self, x_n) -> np.ndarray:
        """The GP's normalized frame to metres in the input frame."""
        self.check_fitted()
        return np.asarray(x_n, dtype=np.float64) * self.scale_ + self.center_

    @property
    def n_train(self) -> int:
        """Number of surface training points."""
        self.check_fitted()
        return int(self.n_surface_)

    @property
    def valid_radius_n(self) -> float:
        """Radius (normalized frame) inside which predictions are valid.

        The thin-plate kernel is a covariance only for distances up to psi; a query farther than
        psi from some training input gets meaningless (even negative) variances.
        """
        self.check_fitted()
        return float(self.psi_ - np.linalg.norm(self.X_, axis=1).max())

    @property
    def surface_points_m(self) -> np.ndarray:
        """The surface training points in metres (input frame)."""
        return self.to_metric(self.X_[: self.n_surface_])

    # ------------------------------------------------------------ prediction
    def predict(
        self,
        x,
        *,
        normalized: bool = False,
        cov: bool = True,
        grad: bool = False,
        hess: bool = False,
        w_cov: bool = False,
    ) -> GPPrediction:
        """f_d, f_w and f_cov (eqs. 7-8) at query points ``x`` (m, 3).

        Parameters
        ----------
        x : array (m, 3)
            Query points in metres (input frame), or in the normalized frame if ``normalized``.
        cov : bool
            Also compute f_cov (the costly part: a triangular solve per point).
        grad : bool
            Also return ``grad_cov``, the gradient of f_cov (implies ``cov``).
        hess : bool
            Also return ``hess_d``, the Hessian of f_d (the Jacobian of f_w); this computes
            everything (f_cov and its gradient too) in one pass.
        w_cov : bool
            Also return ``w_cov`` (m, 3, 3), the posterior covariance of grad f_d (implies
            ``cov``; three more right-hand sides per point), from which
            :attr:`GPPrediction.normal_std` follows. With ``hess`` its derivative ``grad_w_cov``
            comes too.
        """
        self.check_fitted()
        Xq = as_points("x", x, min_count=0)
        if not normalized:
            Xq = (Xq - self.center_) / self.scale_
        m = len(Xq)
        fields = ("d", "w", "cov", "grad_cov", "hess_d", "w_cov", "grad_w_cov")
        if hess and m > 0:  # the optimizer's path: everything at once
            parts = [self._predict_derivatives(Xq[i : i + _CHUNK], w_cov=w_cov) for i in range(0, m, _CHUNK)]
            if len(parts) == 1:
                return parts[0]
            return GPPrediction(
                **{
                    f: None
                    if getattr(parts[0], f) is None
                    else np.concatenate([getattr(q, f) for q in parts])
                    for f in fields
                }
            )
        want_cov = cov or grad or w_cov
        out = {"d": np.empty(m), "w": np.empty((m, 3))}
        if want_cov:
            out["cov"] = np.empty(m)
        if grad:
            out["grad_cov"] = np.empty((m, 3))
        if w_cov:
            out["w_cov"] = np.empty((m, 3, 3))
        chunk = _COV_CHUNK if want_cov else _CHUNK
        slices = [slice(s, min(s + chunk, m)) for s in range(0, m, chunk)]

        def run(sl):
            for key, val in self._predict_chunk(Xq[sl], want_cov, grad, w_cov).items():
                out[key][sl] = val

        threads = _threads()
        with _one_blas_thread():  # parallel over chunks in predict's own threads, if any
            if threads > 1 and len(slices) >= 2:
                list(_pool(threads).map(run, slices))
            else:
                for sl in slices:
                    run(sl)
        return GPPrediction(**out)

    def _factor(self) -> _InverseFactor:
        """``L_^-1`` for the batched predictions, formed once per factor (after a fit, a load or an
        :meth:`update`, each of which gives a new ``L_``), never saved."""
        key = id(self.L_)
        if getattr(self, "_factor_key", None) != key:
            self._inverse = _InverseFactor(self.L_)
            self._factor_key = key
        return self._inverse

    def _predict_chunk(self, x, want_cov, want_grad, want_wcov=False) -> dict:
        """Predictions for one chunk, without forming the (m, 4, N) cross covariance.

        Every per-pair array is training-major, ``(n, m)``, so that the right-hand sides of the
        solve are written contiguously, in place, into one C-ordered buffer ``buf`` (N, r, m)
        whose reshaped transpose (r m, N) is the Fortran-ordered matrix :class:`_InverseFactor`
        multiplies; group 0 holds cov(d*, y), groups 1-3 (with ``want_wcov``) cov(w*_c, y).
        """
        X, ns, psi = self.X_, self.n_surface_, self.psi_
        n = len(X)
        N = n + 3 * ns
        m = len(x)
        groups = 4 if want_wcov else 1
        buf = np.empty((N, groups, m)) if want_cov else None
        xT = np.ascontiguousarray(x.T)  # (3, m)
        kv = buf[:n, 0, :] if want_cov else np.empty((n, m))  # cov(d*, d_j) (eq. 3), written in place
        c6, q, d, w = self._mean_chunk(xT, kv)
        out = {"d": d, "w": w}
        if not want_cov:
            return out
        c6s = c6[:ns]
        D = X[:ns, :, None] - xT[None, :, :]  # -r_j = X_j - x, (ns, 3, m)
        # cov(d*, w_jc) = -g_c(r_j) = c6_j (X_jc - x_c) (eq. 4)
        np.multiply(D, c6s[:, None, :], out=buf[n:, 0, :].reshape(ns, 3, m))
        if want_wcov:
            # cov(w*_c, d_j) = g_c(r_j) (eq. 4); cov(w*_c, w_jb) = -H_cb(r_j) (eq. 5)
            np.multiply(xT[None, :, :] - X[:, :, None], c6[:, None, :], out=buf[:n, 1:, :])
            Gw = buf[n:, 1:, :].reshape(ns, 3, 3, m)  # [j, b, c, i]
            np.multiply(D[:, :, None, :], D[:, None, :, :], out=Gw)
            Gw *= -q[:, None, None, :]
            Gw[:, [0, 1, 2], [0, 1, 2], :] -= c6s[:, None, :]
        perm, inv = self._order()
        if perm is not None:  # into the factor's row order (update); the norms below do not see it
            buf = buf[perm]
        V = self._factor().forward(buf.reshape(N, groups * m).T)  # rows become L^-1 k*
        Vt = V.T.reshape(N, groups, m)
        v0 = Vt[:, 0, :]
        out["cov"] = psi**3 - np.einsum("ji,ji->i", v0, v0)  # eq. (8)
        if want_wcov:
            out["w_cov"] = 6.0 * psi * np.eye(3) - _column_grams(Vt[:, 1:, :])  # eqs. (5), (8)
        if want_grad:
            Y = self._factor().backward(np.asfortranarray(V[:m])).T  # (N, m): columns K^-1 k*
            if inv is not None:
                Y = Y[inv]  # back into the layout
            out["grad_cov"] = -2.0 * self._grad_quad(xT, D, c6, q, Y).T
        return out

    def _mean_chunk(self, xT, kv):
        """f_d and f_w (eq. 7 with eqs. 3-4) at the columns of ``xT`` (3, m), writing cov(d*, d_j)
        into ``kv`` (n, m). Returns ``c6 = 6 (rho_j - psi)`` (n, m), ``q = 6 / rho_j`` (ns, m),
        f_d (m,) and f_w (m, 3).

        The sums over training points are products with constant matrices (``r_j = x - X_j``
        expanded): ``sum_j a_dj g(r_j) - sum_j H(r_j) a_j`` (``H = c6 I + q r r^T``) becomes
        ``x (a_d . c6 - sum_j e_j) - (X^T diag(a_d) + [A^T, 0]) c6 + X_s^T e``, ``e_j = q_j r_j . a_j``.
        """
        X, ns, psi = self.X_, self.n_surface_, self.psi_
        c = self._small_cache()
        # squared distances by the product trick, clipped at 0 against round-off
        sq = X @ xT
        sq *= -2.0
        sq += c["X2"][:, None]
        sq += (xT * xT).sum(0)[None, :]
        np.maximum(sq, 0.0, out=sq)
        rho = np.sqrt(sq)
        np.multiply(rho, 2.0, out=kv)  # k(r_j) = (2 rho - 3 psi) rho^2 + psi^3 (eq. 6)
        kv -= 3.0 * psi
        kv *= sq
        kv += psi**3
        # q = 6 / rho, rho clamped at 1e-12: the terms q enters, q r r^T and q (r . a) r, are then
        # below 6e-12 (|a|) where rho < 1e-12, as with q = 0 there (their limit at r = 0)
        q = np.maximum(rho[:ns], 1e-12, out=sq[:ns])
        np.divide(6.0, q, out=q)
        c6 = rho
        c6 -= psi
        c6 *= 6.0  # g(r) = c6 r
        s = c["A"] @ xT
        s -= c["XA"][:, None]  # r_j . a_j, (ns, m)
        # the products below have the query points as their rows, as (m, n) @ (n, k): OpenBLAS then
        # gives each point the same bits in a batch of 3 or more points whatever its size (not so
        # with (k, n) @ (n, m)); the planner relies on it (its batches' sizes follow its workers)
        d = kv.T @ self.alpha_[: len(X)] - np.einsum("jm,jm->m", c6[:ns], s)
        s *= q  # e_j
        t = c6.T @ c["M4"]  # (m, 4): a_d . c6, then c6^T (diag(a_d) X + [A; 0])
        w = xT.T * (t[:, 0] - s.sum(0))[:, None]
        w -= t[:, 1:]
        w += s.T @ X[:ns]
        return c6, q, d, w

    def _grad_quad(self, xT, D, c6, q, Y):
        """``sum_j dk*_j/dx beta_j`` (3, m) for ``beta = K^-1 k*`` (the columns of ``Y``, (N, m) in
        the layout): half the gradient of ``k*^T K^-1 k*``, so grad f_cov is ``-2`` times it."""
        X, ns = self.X_, self.n_surface_
        n, m = len(X), xT.shape[1]
        Cb = c6 * Y[:n]
        gw = xT * Cb.sum(0)[None, :]
        gw -= X.T @ Cb  # sum_j g(r_j) beta_dj
        B = Y[n:].reshape(ns, 3, m)
        # sum_j dcov(d*, w_j)/dx . B_j = -sum_j H(r_j) B_j = -(c6_j B_j + q_j (r_j . B_j) r_j)
        DB = np.einsum("jcm,jcm->jm", D, B)
        DB *= q
        gw -= np.einsum("jm,jcm->cm", c6[:ns], B)
        gw -= np.einsum("jm,jcm->cm", DB, D)
        return gw

    def _small_cache(self):
        """Constant products of the training data used by :meth:`_predict_derivatives` and
        :meth:`_mean_chunk`."""
        key = id(self.alpha_)
        if getattr(self, "_small_key", None) != key:
            X, ns = self.X_, self.n_surface_
            n = len(X)
            a_d = self.alpha_[:n]
            A = self.alpha_[n:].reshape(ns, 3)
            Xs = X[:ns]
            M4 = np.zeros((n, 4))  # [a_d, diag(a_d) X + [A; 0]]
            M4[:, 0] = a_d
            M4[:, 1:] = X * a_d[:, None]
            M4[:ns, 1:] += A
            self._small = {
                "X2": (X * X).sum(1),
                "XX": np.einsum("ja,jb->jab", X, X).reshape(n, 9),
                "AX": np.einsum("ja,jb->jab", A, Xs).reshape(ns, 9),
                "XA": (Xs * A).sum(1),
                "A": A,
                "M4": M4,
            }
            self._small_key = key
        return self._small

    def predict_mean_derivatives(self, x, *, normalized: bool = False) -> GPPrediction:
        """f_d, f_w and the Hessian of f_d at ``x`` (m, 3), without f_cov.

        The mean needs no triangular solve, so this costs a fraction of ``predict(x, hess=True)``;
        the batched planner differences it for the curvature of the wrench constraints.
        """
        self.check_fitted()
        Xq = as_points("x", x, min_count=1)
        if not normalized:
            Xq = (Xq - self.center_) / self.scale_
        parts = [self._predict_derivatives(Xq[i : i + _CHUNK], cov=False) for i in range(0, len(Xq), _CHUNK)]
        if len(parts) == 1:
            return parts[0]
        return GPPrediction(
            d=np.concatenate([q.d for q in parts]),
            w=np.concatenate([q.w for q in parts]),
            hess_d=np.concatenate([q.hess_d for q in parts]),
        )

    def _predict_derivatives(self, x: np.ndarray, cov: bool = True, w_cov: bool = False) -> GPPrediction:
        """Everything the optimizer needs (values, f_cov, its gradient, the Hessian of f_d) at once.

        The formulas of :meth:`_predict_chunk`, with every sum over training points written as a
        product with constant matrices (``r_j = x - X_j`` expanded): few NumPy calls, which matters
        for the handful of points of a single start. ``cov=False`` stops after the mean's
        derivatives; ``w_cov`` adds the covariance of grad f_d and its derivative
        (:meth:`_w_cov_derivatives`).
        """
        X, ns, psi = self.X_, self.n_surface_, self.psi_
        c = self._small_cache()
        A = c["A"]
        n = len(X)
        Xs = X[:ns]
        a_d = self.alpha_[:n]
        m = len(x)
        x2 = (x * x).sum(1)
        sq = np.maximum(x2[:, None] + c["X2"][None, :] - 2.0 * (x @ X.T), 0.0)
        rho = np.sqrt(sq)
        ok = rho > 1e-12
        q = np.divide(6.0, rho, out=np.zeros_like(rho), where=ok)  # 6 / rho
        c6 = 6.0 * (rho - psi)
        c6s, qs = c6[:, :ns], q[:, :ns]
        s_a = x @ A.T - c["XA"]  # r_j . a_j
        # f_d and f_w (eq. 7 with eqs. 3-4): sums of c_j r_j = x sum(c) - c @ X
        kv = (2.0 * rho - 3.0 * psi) * sq + psi**3
        d = kv @ a_d - (c6s * s_a).sum(1)
        cw = c6 * a_d
        e = qs * s_a
        w = x * (cw.sum(1) - e.sum(1))[:, None] - cw @ X + e @ Xs - c6s @ A
        # Hessian of f_d: sum_j a_dj H(r_j) - sum_j T(r_j) . a_j, with
        # sum_j W_j r_j r_j^T = sum(W) x x^T - x (W X)^T - (W X) x^T + W @ (X_j X_j^T)
        W = q * a_d
        W[:, :ns] += e * np.divide(1.0, sq[:, :ns], out=np.zeros_like(qs), where=ok[:, :ns])
        WX = W @ X
        H = (W @ c["XX"]).reshape(m, 3, 3) + W.sum(1)[:, None, None] * (x[:, :, None] * x[:, None, :])
        H -= x[:, :, None] * WX[:, None, :] + WX[:, :, None] * x[:, None, :]
        cross = (qs @ A)[:, :, None] * x[:, None, :] - (qs @ c["AX"]).reshape(m, 3, 3)  # sum q a r^T
        H -= cross + cross.transpose(0, 2, 1)
        H += (c6 @ a_d - e.sum(1))[:, None, None] * np.eye(3)
        if not cov:
            return GPPrediction(d=d, w=w, hess_d=H)
        # f_cov (eq. 8) and its gradient
        D = Xs[None, :, :] - x[:, None, :]  # -r_j, (m, ns, 3)
        kstar = np.empty((n + 3 * ns, m), order="F")
        kstar[:n] = kv.T
        kstar[n:] = (c6s[:, :, None] * D).reshape(m, 3 * ns).T
        perm, inv = self._order()
        if perm is not None:
            kstar = np.asfortranarray(kstar[perm])
        v, _ = _dtrtrs(self.L_, kstar, lower=1)  # L v = k* (L is Fortran-ordered: no copy)
        beta, _ = _dtrtrs(self.L_, v, lower=1, trans=1)  # L^T beta = v
        if inv is not None:
            beta = beta[inv]
        cov = psi**3 - (v * v).sum(0)
        cb = c6 * beta[:n].T
        B = beta[n:].T.reshape(m, ns, 3)
        f = qs * (D * B).sum(2)  # -q_j (r_j . B_j)
        gw = x * (cb.sum(1) + f.sum(1))[:, None] - cb @ X - f @ Xs - (c6s[:, :, None] * B).sum(1)
        if not w_cov:
            return GPPrediction(d=d, w=w, cov=cov, grad_cov=-2.0 * gw, hess_d=H)
        S, dS = self._w_cov_derivatives(x, -D, rho, c6, q)
        return GPPrediction(d=d, w=w, cov=cov, grad_cov=-2.0 * gw, hess_d=H, w_cov=S, grad_w_cov=dS)

    def _w_cov_derivatives(self, x, r_s, rho, c6, q):
        """Sigma = cov(grad f_d) (m, 3, 3) and dSigma/dx (m, 3, 3, 3) at ``x`` (m, 3).

        ``Kw = cov(y, w*)`` (N, 3) has value rows ``g_c(r_j)`` (eq. 4) and gradient rows
        ``-H_cb(r_j)`` (eq. 5); ``Sigma = 6 psi I - Kw^T K^-1 Kw`` (eq. 8, the prior being
        ``-H(0) = 6 psi I``). With ``Bw = K^-1 Kw`` and ``dKw_c / dx_a`` from ``H`` (value rows) and
        ``-T`` (gradient rows), ``dSigma_cb / dx_a = -(M_cba + M_bca)``, ``M_cba = dKw_c/dx_a . Bw_b``.
        ``r_s`` (m, ns, 3) are ``x - X_j`` of the surface points; ``rho``, ``c6 = 6 (rho - psi)``
        and ``q = 6 / rho`` (m, n) as in :meth:`_predict_derivatives`.
        """
        X, ns, psi = self.X_, self.n_surface_, self.psi_
        n, m = len(X), len(x)
        N = n + 3 * ns
        r = x[:, None, :] - X[None, :, :]  # (m, n, 3)
        qs = q[:, :ns]
        Kw = np.empty((N, m, 3), order="F")
        Kw[:n] = (c6[:, :, None] * r).transpose(1, 0, 2)  # g_c(r_j)
        Hs = qs[:, :, None, None] * r_s[:, :, :, None] * r_s[:, :, None, :]
        Hs += c6[:, :ns, None, None] * np.eye(3)  # H(r_j), (m, ns, 3, 3) [c, b]
        Kw[n:] = -Hs.transpose(1, 3, 0, 2).reshape(3 * ns, m, 3)  # rows 3j + b, column c
        flat = Kw.reshape(N, 3 * m, order="F")
        perm, inv = self._order()
        if perm is not None:
            flat = np.asfortranarray(flat[perm])
        v, _ = _dtrtrs(self.L_, flat, lower=1)
        Bw, _ = _dtrtrs(self.L_, v, lower=1, trans=1)
        if inv is not None:
            Bw = np.asfortranarray(Bw[inv])
        v = v.reshape(N, m, 3, order="F")
        Bw = Bw.reshape(N, m, 3, order="F")
        S = 6.0 * psi * np.eye(3) - np.einsum("jmc,jmb->mcb", v, v)
        bd = Bw[:n].transpose(1, 0, 2)  # (m, n, 3) [j, b]
        bw = Bw[n:].reshape(ns, 3, m, 3).transpose(2, 0, 1, 3)  # (m, ns, 3, 3) [j, e, b]
        # value rows: sum_j H_ca(r_j) bd_jb = delta_ca (c6 . bd_b) + sum_j q_j r_jc r_ja bd_jb
        qr = q[:, :, None] * r
        M = np.einsum("mjc,mja,mjb->mcba", qr, r, bd)
        M += np.einsum("mj,mjb->mb", c6, bd)[:, None, :, None] * np.eye(3)[None, :, None, :]
        # gradient rows: -sum_j sum_e T_cea(r_j) bw_jeb, with T of kernels.thin_plate_third:
        # sum_e T_cea b_e = q [b_c r_a + delta_ca (r . b) + r_c b_a] - (q / rho^2) r_c r_a (r . b)
        s_b = np.einsum("mje,mjeb->mjb", r_s, bw)  # r_j . bw_j[:, b]
        qrs = qr[:, :ns]
        T = np.einsum("mjcb,mja->mcba", bw * qs[:, :, None, None], r_s)
        T += np.einsum("mjc,mjab->mcba", qrs, bw)
        T += np.einsum("mj,mjb->mb", qs, s_b)[:, None, :, None] * np.eye(3)[None, :, None, :]
        inv2 = np.divide(1.0, rho[:, :ns] ** 2, out=np.zeros_like(qs), where=rho[:, :ns] > 1e-12)
        T -= np.einsum("mjc,mja,mjb->mcba", qrs * inv2[:, :, None], r_s, s_b)
        M -= T
        dS = -(M + M.transpose(0, 2, 1, 3))
        return S, dS

    def surface_distance_m(self, x_m) -> np.ndarray:
        """First-order distance to the GP surface, |f_d| / ||f_w||, in metres."""
        p = self.predict(x_m, cov=False)
        return np.abs(p.d) / np.maximum(np.linalg.norm(p.w, axis=1), 1e-12) * self.scale_

    def normal_spread(self, x_m, radius_m: float, samples: int = 8) -> np.ndarray:
        """How far the GP's normal turns near each point (m,), radians: the largest angle between
        the mean normal ``f_w / |f_w|`` at ``x_m`` (m, 3, metres) and at ``samples`` points on the
        circle of ``radius_m`` about it in the plane normal to it.

        A finger meant for ``x_m`` lands within the object-pose error of it; the normal it meets
        there is turned by up to this angle. On a sphere of radius R it is ``atan(r / R)``; near a
        box's edge, where the GP rounds the edge off, it approaches the edge's 90 degrees. Unlike
        :attr:`GPPrediction.normal_std` (the posterior's uncertainty of the normal at the point
        itself), it measures the mean's own curvature over the disc.
        """
        r = check_positive("radius_m", radius_m)
        k = check_int("samples", samples, minimum=3)
        X = as_points("x_m", x_m, min_count=0)
        if len(X) == 0:
            return np.zeros(0)
        w = self.predict(X, cov=False).w
        n = w / np.maximum(np.linalg.norm(w, axis=1, keepdims=True), 1e-12)
        pick = np.eye(3)[np.argmin(np.abs(n), axis=1)]
        a = np.cross(n, pick)
        a /= np.linalg.norm(a, axis=1, keepdims=True)
        b = np.cross(n, a)
        th = 2.0 * np.pi * np.arange(k) / k
        c, s = np.cos(th)[None, :, None], np.sin(th)[None, :, None]
        ring = X[:, None] + r * (c * a[:, None] + s * b[:, None])  # (m, k, 3)
        wr = self.predict(ring.reshape(-1, 3), cov=False).w.reshape(len(X), k, 3)
        nr = wr / np.maximum(np.linalg.norm(wr, axis=2, keepdims=True), 1e-12)
        cos = np.clip(np.einsum("mkj,mj->mk", nr, n), -1.0, 1.0)
        return np.arccos(cos.min(axis=1))

    # ------------------------------------------------------------- save / load
    def save(self, path: str | os.PathLike, meta: dict | None = None) -> None:
        """Write the model as a versioned ``.npz`` (atomically).

        A fitted model is schema :data:`SCHEMA`; one changed by :meth:`update` is schema
        :data:`SCHEMA_UPDATED`, with the factor's row order ``perm`` and each row's ``noise_var``
        too, and its updates listed in the parameters (an older reader refuses it rather than
        misreading the factor).
        """
        self.check_fitted()
        self._order()  # a factor that does not match its row order is not written
        arrays = {
            "X_n": self.X_,
            "y": self.y_,
            "n_surface": np.array(self.n_surface_),
            "psi": np.array(self.psi_),
            "L": self.L_,
            "alpha": self.alpha_,
            "center": self.center_,
            "scale": np.array(self.scale_),
            "normals": self.normals_,
        }
        params = {
            "sigma": float(self.sigma),
            "psi_factor": float(self.psi_factor),
            "n_outer": int(self.n_outer),
            "outer_radius": float(self.outer_radius),
            "jitter": float(self.jitter),
            "max_jitter": float(self.max_jitter),
            "jitter_used": float(self.jitter_),
        }
        schema = SCHEMA
        if self._perm() is not None:
            schema = SCHEMA_UPDATED
            arrays["perm"] = self.perm_
            arrays["noise_var"] = self._noise_var()
            params["updates"] = list(getattr(self, "updates_", []))
        save_versioned_npz(path, "gpis", schema, arrays, {"params": params, **(meta or {})})

    @classmethod
    def load(cls, path: str | os.PathLike) -> GPIS:
        """Read a model written by :meth:`save`; the schema and every shape are checked."""
        arrays, meta = load_versioned_npz(path, "gpis", (SCHEMA, SCHEMA_UPDATED))
        schema = meta.pop("__schema__")
        need = ("X_n", "y", "n_surface", "psi", "L", "alpha", "center", "scale", "normals")
        if schema == SCHEMA_UPDATED:
            need += ("perm", "noise_var")
        missing = [k for k in need if k not in arrays]
        params = meta.get("params")
        if missing or not isinstance(params, dict):
            raise ValueError(f"{path} is missing {missing or ['params']}: not a complete GPIS model")
        names = ("sigma", "psi_factor", "n_outer", "outer_radius", "jitter", "max_jitter", "jitter_used")
        lacking = [k for k in names if k not in params]
        if lacking:
            raise ValueError(f"{path} is missing the parameters {lacking}: not a complete GPIS model")
        gp = cls(**{k: params[k] for k in names[:-1]})
        try:
            gp.check_params()
            jitter_used = check_nonnegative("jitter_used", params["jitter_used"])
        except ValueError as exc:
            raise ValueError(f"{path} has a bad parameter: {exc}") from None
        updates = params.get("updates", []) if schema == SCHEMA_UPDATED else []
        n_value_only = _count_value_only(updates)
        if n_value_only is None:
            raise ValueError(f"{path} has a bad list of updates: not a valid GPIS model")
        a = {k: arrays[k] for k in need}
        for k, v in a.items():
            if v.dtype.kind not in "iuf":
                raise ValueError(f"{path}: array {k} holds {v.dtype}, not numbers: not a valid GPIS model")
            if not np.isfinite(v).all():
                raise ValueError(f"{path}: array {k} has non-finite values: not a valid GPIS model")
        X = a["X_n"]
        ns = (
            int(a["n_surface"])
            if a["n_surface"].shape == () and a["n_surface"] == int(a["n_surface"])
            else -1
        )
        N = len(X) + 3 * ns if X.ndim == 2 else -1
        shapes_ok = (
            X.ndim == 2
            and X.shape[1] == 3
            and 0 < ns <= len(X)
            and a["y"].shape == (N,)
            and a["L"].shape == (N, N)
            and a["alpha"].shape == (N,)
            and a["center"].shape == (3,)
            and a["normals"].shape == (ns, 3)
            and a["psi"].shape == ()
            and a["scale"].shape == ()
            and len(X) == ns + 1 + int(gp.n_outer) + n_value_only
        )
        if shapes_ok and schema == SCHEMA_UPDATED:
            perm = a["perm"]
            shapes_ok = (
                perm.shape == (N,)
                and perm.dtype.kind in "iu"
                and np.array_equal(np.sort(perm), np.arange(N))
                and a["noise_var"].shape == (N,)
                and bool((a["noise_var"] > 0).all())
            )
        if not shapes_ok:
            raise ValueError(f"{path} has inconsistent array shapes: not a valid GPIS model")
        if not (a["scale"] > 1e-9 and a["psi"] > 0 and (np.diag(a["L"]) > 0).all()):
            raise ValueError(
                f"{path} has a non-positive scale, psi or Cholesky diagonal: not a valid GPIS model"
            )
        gp.X_ = X
        gp.y_ = arrays["y"]
        gp.n_surface_ = ns
        gp.psi_ = float(arrays["psi"])
        gp.L_ = np.asfortranarray(arrays["L"])
        gp.alpha_ = arrays["alpha"]
        gp.center_ = arrays["center"]
        gp.scale_ = float(arrays["scale"])
        gp.normals_ = arrays["normals"]
        gp.jitter_ = jitter_used
        gp.perm_ = np.asarray(a["perm"], dtype=np.int64) if schema == SCHEMA_UPDATED else None
        gp.noise_var_ = a["noise_var"] if schema == SCHEMA_UPDATED else None
        gp.updates_ = updates
        gp.meta_ = {k: v for k, v in meta.items() if k != "params"}
        try:
            gp._order()
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}: not a valid GPIS model") from None
        return gp


def _column_grams(V: np.ndarray) -> np.ndarray:
    """``S[i] = V[:, :, i]^T V[:, :, i]`` (m, 3, 3) for ``V`` (N, 3, m): the six distinct entries
    as column dot products (half the time of the one ``einsum`` that forms all nine)."""
    S = np.empty((V.shape[2], 3, 3))
    for c in range(3):
        for b in range(c, 3):
            S[:, c, b] = np.einsum("ji,ji->i", V[:, c], V[:, b])
            S[:, b, c] = S[:, c, b]
    return S


def _count_value_only(updates) -> int | None:
    """Value-only inputs the recorded ``updates`` added to ``X_``, or None if the list is malformed."""
    if not isinstance(updates, list):
        return None
    total = 0
    for u in updates:
        counts = [u.get(k) for k in ("with_normal", "value_only", "outside")] if isinstance(u, dict) else []
        if len(counts) != 3 or not all(isinstance(c, int) and c >= 0 for c in counts):
            return None
        total += counts[1] + counts[2]
    return total


def _cholesky_with_jitter(K: np.ndarray, jitter: float, max_jitter: float) -> tuple[np.ndarray, float]:
    """Lower Cholesky factor of ``K + jitter I``; raise the jitter only up to ``max_jitter``."""
    jit = jitter
    while True:
        try:
            Kj = K if jit == 0.0 else K + jit * np.eye(len(K))
            return cholesky(Kj, lower=True, check_finite=False), jit
        except np.linalg.LinAlgError:
            nxt = max(jit * 10.0, 1e-10)
            if nxt > max_jitter:
                raise ValueError(
                    "the GP covariance K + sigma^2 I is not positive definite "
                    f"(jitter {jit:g}); raise psi_factor (>= 1.2) or sigma, or allow "
                    "max_jitter > 0"
                ) from None
            warnings.warn(
                f"GPIS: Cholesky failed with jitter {jit:g}; retrying with {nxt:g}",
                RuntimeWarning,
                stacklevel=3,
            )
            jit = nxt

"""The informative-point filter (paper Sec. 6.1, after its ref. [21]).

From a raw cloud of about 1,000 points, grow the training set greedily: start from the value-only
points (the interior origin and the outer sphere), and add, one at a time, the raw point that the
current GP predicts worst, until every remaining point is predicted within tolerance. A point is
predicted well when its first-order distance to the GP surface, ``|f_d| / ||f_w||``, is at most
``tol_distance`` and the angle between ``f_w`` and its normal at most ``tol_normal_deg``.

Each step appends four observations (``d`` and the three normal components) to the factor by a
block Cholesky update, and the raw points' cross covariances grow by four columns, so no step
refits: a step costs O(N^2 + M N) for N observations and M raw points.

On a noisy cloud the tolerances must not be tighter than the noise, or every noisy point looks
mispredicted and the filter keeps points up to its cap: :meth:`Tolerances.for_noise` widens
them to ``n_sigma`` times the measured noise (never below the clean-cloud defaults).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import cho_solve, cholesky, solve_triangular

from .._validation import as_points, as_unit_vectors, check_int, check_nonnegative, check_positive
from .kernels import cross_covariance, largest_pairwise_distance, train_covariance

__all__ = [
    "NOISE_SIGMAS",
    "SKIP_REASON",
    "TOL_DISTANCE",
    "TOL_NORMAL_DEG",
    "FilterResult",
    "Tolerances",
    "select_informative",
]

#: The filter's tolerances on a clean cloud: 2 % of the object's radius (normalized units), 45 degrees.
TOL_DISTANCE = 0.02
TOL_NORMAL_DEG = 45.0
#: A point within this many noise standard deviations of the GP surface is predicted well.
NOISE_SIGMAS = 3.0


#: Why the filter skips a point: its four observations add nothing the factor can hold.
SKIP_REASON = "numerically redundant with the points kept (the block Cholesky update failed)"


@dataclass(frozen=True)
class FilterResult:
    """Indices of the kept raw points (in the order they were added) and how the filter ended.

    ``skipped`` are the raw points the filter picked but could not add (:data:`SKIP_REASON`,
    ``skip_reason``; None when none was skipped); they are neither kept nor judged in
    ``max_distance`` / ``max_angle_deg``. ``padded`` counts the points added afterwards to reach
    the 3 a fit needs (:meth:`GPIS.fit_informative <gpgrasp.shape.gpis.GPIS.fit_informative>`).
    """

    indices: np.ndarray
    max_distance: float
    max_angle_deg: float
    converged: bool
    iterations: int
    skipped: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    skip_reason: str | None = None
    padded: int = 0

    def summary(self) -> dict:
        """What a model records of its filter (``filter_*`` keys of the model summary): the
        points skipped, why (only when some were), and the points padded."""
        out = {"filter_skipped": len(self.skipped), "filter_padded": int(self.padded)}
        if self.skip_reason is not None:
            out["filter_skip_reason"] = self.skip_reason
        return out


@dataclass(frozen=True)
class Tolerances:
    """The filter's tolerances: distance in normalized units, normal angle in degrees."""

    tol_distance: float = TOL_DISTANCE
    tol_normal_deg: float = TOL_NORMAL_DEG

    def __post_init__(self):
        check_positive("tol_distance", self.tol_distance)
        if not 0 < check_positive("tol_normal_deg", self.tol_normal_deg) <= 180:
            raise ValueError(f"tol_normal_deg must be in (0, 180], got {self.tol_normal_deg}")

    def for_noise(self, noise_n: float, normal_error_deg: float = 0.0, n_sigma: float = NOISE_SIGMAS):
        """These tolerances widened to ``n_sigma`` x the noise: ``noise_n`` (normalized units)
        for the distance, ``normal_error_deg`` (the normals' expected error) for the angle."""
        noise_n = check_nonnegative("noise_n", noise_n)
        normal_error_deg = check_nonnegative("normal_error_deg", normal_error_deg)
        n_sigma = check_positive("n_sigma", n_sigma)
        return Tolerances(
            tol_distance=max(self.tol_distance, n_sigma * noise_n),
            tol_normal_deg=min(max(self.tol_normal_deg, n_sigma * normal_error_deg), 90.0),
        )

    def to_dict(self) -> dict:
        return {"tol_distance": round(self.tol_distance, 6), "tol_normal_deg": round(self.tol_normal_deg, 3)}


def _grown(a: np.ndarray, shape: tuple) -> np.ndarray:
    """A zero array of ``shape`` with ``a`` copied into its leading corner."""
    out = np.zeros(shape)
    out[tuple(slice(0, n) for n in a.shape)] = a
    return out


def select_informative(
    points_n,
    normals,
    fixed_X: np.ndarray,
    fixed_y: np.ndarray,
    *,
    sigma: float,
    psi_factor: float,
    tol_distance: float = TOL_DISTANCE,
    tol_normal_deg: float = TOL_NORMAL_DEG,
    max_points: int = 300,
) -> FilterResult:
    """Greedy selection of informative surface points, in the GP's normalized frame.

    Parameters
    ----------
    points_n, normals : arrays (M, 3)
        Raw surface points (normalized frame) and their unit outward normals.
    fixed_X, fixed_y : arrays (F, 3), (F,)
        The value-only training points and their targets, always in the set.
    sigma, psi_factor : float
        The GP's noise and kernel factor (``psi`` is taken over all raw and fixed points, so
        it equals the final model's psi whenever the fixed outer sphere sets it).
    tol_distance : float
        Distance tolerance in normalized units (a fraction of the object's radius).
    tol_normal_deg : float
        Normal tolerance in degrees.
    max_points : int
        Stop after this many points even if some are still predicted badly.
    """
    P = as_points("points", points_n, min_count=1)
    Nrm = as_unit_vectors("normals", normals, count=len(P))
    check_positive("tol_distance", tol_distance)
    check_positive("tol_normal_deg", tol_normal_deg)
    max_points = min(check_int("max_points", max_points, minimum=1), len(P))
    cos_tol = np.cos(np.radians(tol_normal_deg))
    psi = float(psi_factor) * largest_pairwise_distance(np.vstack([P, fixed_X]))
    factor = _GreedyFactor(P, Nrm, fixed_X, fixed_y, psi, float(sigma) ** 2, max_points)
    chosen: list[int] = []
    skipped: list[int] = []
    available = np.ones(len(P), dtype=bool)
    converged = False
    dist, cos = factor.errors()
    while True:
        score = np.maximum(dist / tol_distance, (1.0 - cos) / (1.0 - cos_tol))
        score[~available] = -np.inf
        worst = int(np.argmax(score))
        if score[worst] <= 1.0:
            converged = True
            break
        if len(chosen) >= max_points:
            break
        available[worst] = False
        if not factor.add(worst, chosen):
            skipped.append(worst)  # numerically redundant with the set: skipped, and reported
            continue
        chosen.append(worst)
        dist, cos = factor.errors()

    rest = available.copy()
    rest[chosen] = False
    max_d = float(dist[rest].max()) if rest.any() else 0.0
    max_a = float(np.degrees(np.arccos(np.clip(cos[rest].min(), -1, 1)))) if rest.any() else 0.0
    return FilterResult(
        indices=np.array(chosen, dtype=np.int64),
        max_distance=max_d,
        max_angle_deg=max_a,
        converged=converged,
        iterations=len(chosen),
        skipped=np.array(skipped, dtype=np.int64),
        skip_reason=SKIP_REASON if skipped else None,
    )


class _GreedyFactor:
    """The growing training set of the greedy filter: the Cholesky factor ``L`` of its
    covariance (the fixed points, then (d, w) per chosen point), its targets ``y`` and the cross
    covariance ``Kc`` of every raw point's (d, w) with it, grown by doubling (touching memory is
    what costs here) and extended by a block Cholesky update of 4 rows per point."""

    def __init__(self, P, Nrm, fixed_X, fixed_y, psi: float, s2: float, max_points: int):
        self.P, self.Nrm, self.fixed_X, self.psi, self.s2 = P, Nrm, fixed_X, psi, s2
        M, F = len(P), len(fixed_X)
        self.F, self.Nmax = F, F + 4 * max_points
        self.cap = min(self.Nmax, F + 4 * 64)
        self.L = np.zeros((self.cap, self.cap))
        self.y = np.zeros(self.cap)
        self.Kc = np.zeros((M, 4, self.cap))  # (M, 4, cap)
        K0 = train_covariance(fixed_X, 0, psi) + s2 * np.eye(F)
        self.L[:F, :F] = cholesky(K0, lower=True)
        self.y[:F] = fixed_y
        self.Kc[:, :, :F] = cross_covariance(P, fixed_X, 0, psi)
        self.N = F

    def errors(self) -> tuple[np.ndarray, np.ndarray]:
        """Every raw point's distance to the predicted surface and cosine to its normal."""
        N = self.N
        alpha = cho_solve((self.L[:N, :N], True), self.y[:N], check_finite=False)
        pred = self.Kc[:, :, :N] @ alpha  # (M, 4)
        wn = np.linalg.norm(pred[:, 1:], axis=1)
        dist = np.abs(pred[:, 0]) / np.maximum(wn, 1e-12)
        cos = np.einsum("ij,ij->i", pred[:, 1:], self.Nrm) / np.maximum(wn, 1e-12)
        return dist, cos

    def add(self, k: int, chosen: list[int]) -> bool:
        """Add raw point ``k`` (value 0, gradient its normal); False where its Schur complement
        is not positive definite (the point is redundant with the set), the factor unchanged."""
        P, F, N, psi = self.P, self.F, self.N, self.psi
        xk = P[k : k + 1]
        if N + 4 > self.cap:
            self.cap = min(self.Nmax, 2 * self.cap)
            self.L = _grown(self.L, (self.cap, self.cap))
            self.y = _grown(self.y, (self.cap,))
            self.Kc = _grown(self.Kc, (len(P), 4, self.cap))
        K_on = np.empty((N, 4))
        K_on[:F] = cross_covariance(xk, self.fixed_X, 0, psi)[0].T
        if chosen:
            n_c = len(chosen)
            blk = cross_covariance(xk, P[chosen], n_c, psi)[0]  # (4, n_c + 3 n_c)
            inter = np.concatenate([blk[:, :n_c, None], blk[:, n_c:].reshape(4, n_c, 3)], axis=2)
            K_on[F:] = inter.reshape(4, 4 * n_c).T  # observations in the order (d, w) per point
        K_nn = train_covariance(xk, 1, psi) + self.s2 * np.eye(4)
        B = solve_triangular(self.L[:N, :N], K_on, lower=True, check_finite=False)
        try:
            C = cholesky(K_nn - B.T @ B, lower=True)
        except np.linalg.LinAlgError:
            return False
        self.L[N : N + 4, :N] = B.T
        self.L[N : N + 4, N : N + 4] = C
        self.y[N] = 0.0
        self.y[N + 1 : N + 4] = self.Nrm[k]
        self.Kc[:, :, N : N + 4] = cross_covariance(P, xk, 1, psi)
        self.N = N + 4
        return True

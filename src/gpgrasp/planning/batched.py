"""A primal-dual interior-point solver that runs many starts of the planning NLP at once.

IPOPT (:mod:`gpgrasp.planning.problem`) solves one start at a time, and on a problem this small its
fixed cost per iteration (and CasADi's per-call overhead) dominates. This solver advances a whole
batch of starts together: one vectorized evaluation of the GP and the wrenches per iteration for
every start, one batched dense solve of their KKT systems. Each start keeps its own iterate,
barrier parameter, filter, line search and Hessian approximation; nothing is shared, and a start's
path does not depend on the other starts of its batch (see ``_PAD`` for the floating-point side).

The method is IPOPT's (Wachter and Biegler 2006, "On the implementation of an interior-point filter
line-search algorithm for large-scale nonlinear programming", Math. Program. 106; W&B below),
written for small dense problems:

* inequalities ``g_I(x) <= 0`` get slacks ``s >= 0`` (``g_I + s = 0``); bounds stay on ``x``;
  each step solves the primal-dual equations of the barrier problem with the bound multipliers
  eliminated and the slack condensed (W&B Sec. 2.1), one dense LU per start;
* the Lagrangian's Hessian is IPOPT's limited-memory BFGS (compact form, Nocedal and Wright 2006,
  Sec. 7.2), positive definite, so the KKT matrix always has the right inertia; or, with
  ``hessian="exact"``, :meth:`GraspNLP.lagrangian_hessian` with the inertia corrected from the
  smallest eigenvalue of the reduced Hessian (what W&B Algorithm IC finds by trial factorizations);
* the barrier parameter follows IPOPT's adaptive rule (Nocedal, Wachter and Waltz 2009,
  "Adaptive barrier update strategies for nonlinear interior methods", SIAM J. Optim. 19): the
  quality-function oracle picks mu at every step while the optimality error keeps falling, with a
  fall-back to the monotone Fiacco-McCormick rule (W&B Sec. 2.1), which ``mu_strategy="monotone"``
  uses throughout;
* fraction-to-the-boundary step limits, the filter line search of W&B Sec. 2.3 with
  its switching condition and Armijo test, second-order corrections (Sec. 2.4) against the Maratos
  effect, least-squares initial multipliers and the ``kappa_Sigma`` safeguard on the bound
  multipliers;
* a restoration phase when the step gets too small. It is simpler than IPOPT's: projected
  Levenberg-Marquardt steps on the squared violation ``||c(x)||^2 + ||max(g_I(x), 0)||^2``
  (Nocedal and Wright 2006, Sec. 10.3 and 16.7) until the point is acceptable to the filter; a
  start whose restoration stalls is reported infeasible.

Departures from IPOPT, each measured on the planning NLP (a manifold of solutions, multipliers
tending to zero, starts deep inside the object): the monotone mode accepts a barrier problem as
solved at ``_KAPPA_EPS = 100`` times mu (IPOPT: 10); the adaptive mu stays below ``mu_init``;
restoration is also entered after a run of very short steps or when the multipliers blow up, and a
start that needs it more than ``_RESTO_ENTRIES`` times is given up.

A start has converged when IPOPT's own test holds (scaled error, constraint violation, dual and
complementarity errors, the tolerances of :data:`~gpgrasp.planning.problem.IPOPT_DEFAULTS`), so
that IPOPT warm-started from the result (:class:`~gpgrasp.planning.problem.IpoptSolver` with
``warm=True``, given ``lam_g`` and ``lam_x``, which are in CasADi's sign convention) accepts it at
once or within a few iterations.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass

import numpy as np

from .._validation import check_choice, check_int, check_positive
from .nlp import GraspNLP

__all__ = ["STATUS", "BatchOptions", "BatchResult", "solve_batched"]

#: Codes of :attr:`BatchResult.status`.
STATUS = ("running", "converged", "infeasible", "max_iter", "failed")
_RUNNING, _CONVERGED, _INFEASIBLE, _MAX_ITER, _FAILED = range(5)

# IPOPT's constants (W&B Sec. 2 and 3, the IPOPT options of the same names)
_S_MAX = 100.0  # scaling of the optimality error E_mu
_KAPPA_EPS = 100.0  # barrier problem tolerance (IPOPT: 10, see the module docstring)
_KAPPA_MU, _THETA_MU = 0.2, 1.5  # Fiacco-McCormick update
_TAU_MIN = 0.99  # fraction to the boundary
_KAPPA_SIGMA = 1e10  # bound multiplier safeguard
_GAMMA_THETA, _GAMMA_PHI = 1e-5, 1e-8  # filter margins
_DELTA, _S_THETA, _S_PHI = 1.0, 1.1, 2.3  # switching condition
_ETA_PHI = 1e-4  # Armijo condition
_GAMMA_ALPHA = 0.05  # the least step before restoration
_KAPPA_SOC, _P_MAX = 0.99, 4  # second-order corrections
_MULT_INIT_MAX = 1e3  # least-squares multipliers larger than this are discarded
_DELTA_W0, _DELTA_W_MIN, _KAPPA_W_MINUS, _KAPPA_W_PLUS = 1e-4, 1e-20, 1.0 / 3.0, 8.0  # inertia
_LBFGS_MEMORY = 6
# adaptive barrier update: progress is required against the last _N_REFS optimality errors
# (adaptive_mu_kkterror_red_iters / _fact); monotone mode starts at 0.8 times the average
# complementarity; mu stays below mu_init (IPOPT: 1e3 times the initial complementarity)
_N_REFS, _REF_RED, _MONO_INIT = 4, 0.9999, 0.8
_LOG_SIGMA, _GOLDEN_STEPS = (-6, 2), 5  # range of log10 sigma of the quality function, refinement
# not IPOPT's
_FILTER_SIZE = 40  # entries per start; a full filter replaces its loosest entry
_Y_RESTO = 1e5  # constraint multipliers above this send the start to restoration, ...
_ALPHA_SHORT, _N_SHORT = 1e-2, 5  # ... and so do _N_SHORT steps shorter than _ALPHA_SHORT in a row
# restoration
_KAPPA_RESTO = 0.9  # leave once theta fell below this fraction of its value at entry ...
_RESTO_WINDOW, _RESTO_MAX = 8, 40  # ... give up when the violation fell by < 10% over a window
_RESTO_ENTRIES = 10  # a start sent to restoration more often than this is given up
_MU_R = 1e-8  # barrier weight of the restoration objective, relative to min(mu, theta_0^2)
_MACH = np.finfo(float).eps
# Evaluations are padded to a multiple of this many rows. BLAS kernels work on tiles of rows and
# round the rows of a partial tile differently; with whole tiles the values computed for a start do
# not depend on which other starts share its batch, bit for bit, and neither does its path.
_PAD = 16


@dataclass(frozen=True)
class BatchResult:
    """Final iterates of a batch and, per start, how the solve ended.

    ``lam_g`` (B, ng) and ``lam_x = z_u - z_l`` (B, nx) are in CasADi's convention, ready to warm
    start :class:`~gpgrasp.planning.problem.IpoptSolver`. ``status`` indexes :data:`STATUS`;
    ``error`` is the scaled optimality error (IPOPT's E_0), ``constr_viol`` the largest violation
    of the NLP's constraints, ``mu`` the final barrier parameter, ``evaluations`` the NLP
    evaluations of each start (line-search trials and Jacobians), ``restorations`` how often it
    entered the restoration phase.
    """

    x: np.ndarray
    lam_g: np.ndarray
    lam_x: np.ndarray
    converged: np.ndarray
    status: np.ndarray
    iterations: np.ndarray
    error: np.ndarray
    constr_viol: np.ndarray
    mu: np.ndarray
    evaluations: np.ndarray
    restorations: np.ndarray
    seconds: float

    def to_dict(self) -> dict:
        """Summary figures (counts, iterations, seconds) for JSON."""
        return {
            "starts": len(self.x),
            "converged": int(self.converged.sum()),
            "status": {name: int((self.status == c).sum()) for c, name in enumerate(STATUS)},
            "iterations_median": float(np.median(self.iterations)) if len(self.x) else 0.0,
            "iterations_max": int(self.iterations.max(initial=0)),
            "seconds": float(self.seconds),
        }


def _frac(v: np.ndarray, dv: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Largest step in (0, 1] keeping ``v + a dv >= (1 - tau) v`` (along the last axis), for
    positive ``v``: the fraction-to-the-boundary rule."""
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(dv < 0.0, -tau[..., None] * v / dv, np.inf)
    return np.minimum(1.0, r.min(axis=-1, initial=np.inf))


def _step_length(dl, du, s, dx, ds, tau):
    """Fraction-to-the-boundary primal step: bounds ``l <= x <= u`` (gaps ``dl``, ``du``), ``s >= 0``."""
    return np.minimum(np.minimum(_frac(dl, dx, tau), _frac(du, -dx, tau)), _frac(s, ds, tau))


def _mv(A: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum("bij,bj->bi", A, v)


def _mtv(A: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum("bji,bj->bi", A, v)


class _Batch:
    """The state of every start (rows of the arrays) and the steps that advance a subset of them.

    Methods take ``a``, an index array of starts, and touch only those rows.
    """

    def __init__(self, nlp: GraspNLP, PAR, opts: dict):
        self.nlp = nlp
        self.PAR = PAR
        self.tol, self.constr_tol = opts["tol"], opts["constr_tol"]
        self.dual_tol, self.compl_tol = opts["dual_tol"], opts["compl_tol"]
        self.fd_step = opts["fd_step"]
        self.hessian = opts["hessian"]
        self.adaptive = opts["mu_strategy"] == "adaptive"
        self.eq, self.iq = nlp.eq, ~nlp.eq
        self.lb, self.ub = nlp.lbx, nlp.ubx
        self.n = nlp.nx
        self.mE, self.mI = int(self.eq.sum()), int(self.iq.sum())
        self.mu_min = self.tol / (_KAPPA_EPS + 1.0)  # W&B's lower limit of the monotone mu
        self.mu_min_free = 1e-2 * self.mu_min

    # ------------------------------------------------------------- evaluation
    def evaluate(self, a, X, jac: bool):
        """``out`` at rows ``X`` of starts ``a``; with ``jac`` the tuple ``(out, J, D)``, ``D`` the
        curvature data of the exact Hessian (None for L-BFGS)."""
        self.n_eval[a] += 1
        R = len(X)
        pad = (-R) % _PAD
        PAR = self.PAR[a]
        if pad:
            X = np.concatenate([X, np.repeat(X[:1], pad, axis=0)])
            PAR = np.concatenate([PAR, np.repeat(PAR[:1], pad, axis=0)])
        if not jac:
            return self.nlp.evaluate(X, PAR, jac=False)[0][:R]
        if self.hessian == "exact":
            out, J, D = self.nlp.evaluate_curvature(X, PAR, self.fd_step)
            return out[:R], J[:R], D[:R]
        out, J = self.nlp.evaluate(X, PAR)
        return out[:R], J[:R], None

    def store(self, a, out, J, D):
        self.out[a], self.J[a] = out, J
        if D is not None:
            self.D[a] = D

    # --------------------------------------------------------------- measures
    def split(self, g):
        return g[:, self.eq], g[:, self.iq]

    def theta(self, g, s):
        """Constraint violation of the barrier problem, ``||c||_1 + ||g_I + s||_1``."""
        c, d = self.split(g)
        return np.abs(c).sum(1) + np.abs(d + s).sum(1)

    def barrier(self, f, x, s, mu):
        """The barrier objective phi_mu; inf outside the interior."""
        with np.errstate(divide="ignore", invalid="ignore"):
            logs = np.log(x - self.lb).sum(1) + np.log(self.ub - x).sum(1) + np.log(s).sum(1)
        val = f - mu * logs
        return np.where(np.isfinite(val), val, np.inf)

    def errors(self, a, mu):
        """Scaled optimality error E_mu (W&B Sec. 2.1), the NLP's constraint violation, and the
        unscaled dual and complementarity errors (IPOPT's termination test) of starts ``a``."""
        x, s, lam = self.x[a], self.s[a], self.lam[a]
        zl, zu, zs = self.zl[a], self.zu[a], self.zs[a]
        J = self.J[a]
        c, d = self.split(self.out[a, 1:])
        rx = J[:, 0] + _mtv(J[:, 1:], lam) - zl + zu
        rs = lam[:, self.iq] - zs
        dual = np.maximum(np.abs(rx).max(1), np.abs(rs).max(1, initial=0.0))
        viol_bar = np.maximum(np.abs(c).max(1, initial=0.0), np.abs(d + s).max(1, initial=0.0))
        viol = np.maximum(np.abs(c).max(1, initial=0.0), np.maximum(d, 0.0).max(1, initial=0.0))
        m = mu[:, None]
        comp = np.concatenate([(x - self.lb) * zl - m, (self.ub - x) * zu - m, s * zs - m], axis=1)
        comp = np.abs(comp).max(1)
        zsum = zl.sum(1) + zu.sum(1) + zs.sum(1)
        nz = 2 * self.n + self.mI
        sd = np.maximum(_S_MAX, (np.abs(lam).sum(1) + zsum) / (self.mE + self.mI + nz)) / _S_MAX
        sc = np.maximum(_S_MAX, zsum / nz) / _S_MAX
        E = np.maximum(np.maximum(dual / sd, viol_bar), comp / sc)
        return E, viol, dual, comp

    def complementarity(self, a):
        """Average complementarity product of every start in ``a``."""
        x = self.x[a]
        total = ((x - self.lb) * self.zl[a]).sum(1) + ((self.ub - x) * self.zu[a]).sum(1)
        total += (self.s[a] * self.zs[a]).sum(1)
        return total / (2 * self.n + self.mI)

    # ------------------------------------------------------------ multipliers
    def least_squares_multipliers(self, a):
        """Constraint multipliers minimizing the dual residual for the current bound multipliers
        (IPOPT's initialization, W&B Sec. 3.6); discarded (zero) when too large."""
        n, mI, ng = self.n, self.mI, self.nlp.ng
        Jr = np.zeros((len(a), ng, n + mI))
        Jr[:, :, :n] = self.J[a, 1:]
        Jr[:, np.flatnonzero(self.iq), n + np.arange(mI)] = 1.0
        grad = np.concatenate([self.J[a, 0] - self.zl[a] + self.zu[a], -self.zs[a]], axis=1)
        A = Jr @ Jr.transpose(0, 2, 1)
        A[:, np.arange(ng), np.arange(ng)] += 1e-12
        y = -np.linalg.solve(A, _mv(Jr, grad)[:, :, None])[:, :, 0]
        big = ~np.isfinite(y).all(1) | (np.abs(y).max(1) > _MULT_INIT_MAX)
        y[big] = 0.0
        self.lam[a] = y

    def set_bound_multipliers(self, a, zl, zu, zs):
        """Store bound multipliers, kept within a factor kappa_Sigma of mu / slack (W&B Sec. 2.2)."""
        mu = self.mu[a][:, None]
        dl, du, s = self.x[a] - self.lb, self.ub - self.x[a], self.s[a]
        self.zl[a] = np.clip(zl, mu / (_KAPPA_SIGMA * dl), _KAPPA_SIGMA * mu / dl)
        self.zu[a] = np.clip(zu, mu / (_KAPPA_SIGMA * du), _KAPPA_SIGMA * mu / du)
        self.zs[a] = np.clip(zs, mu / (_KAPPA_SIGMA * s), _KAPPA_SIGMA * mu / s)

    # ------------------------------------------------------------------ filter
    def in_filter(self, a, th, ph):
        """Whether (theta, phi) is dominated by an entry of the start's filter."""
        return np.any((th[:, None] >= self.FT[a]) & (ph[:, None] >= self.FP[a]), axis=1)

    def augment_filter(self, a, th, ph):
        """Add the margined pair, dropping the entries it dominates."""
        if len(a) == 0:
            return
        et, ep = (1.0 - _GAMMA_THETA) * th, ph - _GAMMA_PHI * th
        FT, FP = self.FT[a], self.FP[a]
        dom = (et[:, None] <= FT) & (ep[:, None] <= FP)
        FT[dom] = np.inf
        FP[dom] = np.inf
        free = np.isinf(FT)
        slot = np.where(free.any(1), free.argmax(1), FT.argmax(1))
        rows = np.arange(len(a))
        FT[rows, slot] = et
        FP[rows, slot] = ep
        self.FT[a], self.FP[a] = FT, FP

    def reset_filter(self, a):
        self.FT[a] = np.inf
        self.FP[a] = np.inf

    # ---------------------------------------------------------------- Hessian
    def lbfgs_store(self, a, x_old, J_old):
        """Keep the newest pair (s, y) of the Lagrangian's gradient, with the new multipliers,
        when ``s'y`` is safely positive (IPOPT skips the others)."""
        lam = self.lam[a]
        sk = self.x[a] - x_old
        yk = self.J[a, 0] - J_old[:, 0] + _mtv(self.J[a, 1:] - J_old[:, 1:], lam)
        sy = (sk * yk).sum(1)
        ok = sy > np.sqrt(_MACH) * np.linalg.norm(sk, axis=1) * np.linalg.norm(yk, axis=1)
        b = a[ok]
        self.S[b] = np.roll(self.S[b], -1, axis=1)
        self.Y[b] = np.roll(self.Y[b], -1, axis=1)
        self.S[b, -1] = sk[ok]
        self.Y[b, -1] = yk[ok]
        self.n_pairs[b] = np.minimum(self.n_pairs[b] + 1, _LBFGS_MEMORY)

    def lbfgs_matrix(self, a):
        """The dense L-BFGS matrix of every start (Nocedal and Wright eq. 7.24), from
        ``sigma I``, ``sigma = s'y / s's`` of the newest pair (IPOPT's ``scalar1``)."""
        S, Y = self.S[a], self.Y[a]  # (R, m, n), newest last; unused slots are zero
        R, m = S.shape[:2]
        used = np.arange(m)[None, :] >= (m - self.n_pairs[a])[:, None]
        sy = (S * Y).sum(2)
        ss_last = (S[:, -1] * S[:, -1]).sum(1)
        sig = np.where(self.n_pairs[a] > 0, sy[:, -1] / np.maximum(ss_last, 1e-300), 1.0)
        sig = np.clip(sig, 1e-8, 1e8)
        Lm = np.tril(S @ Y.transpose(0, 2, 1), -1)
        Mid = np.zeros((R, 2 * m, 2 * m))
        Mid[:, :m, :m] = sig[:, None, None] * (S @ S.transpose(0, 2, 1))
        Mid[:, :m, m:] = Lm
        Mid[:, m:, :m] = Lm.transpose(0, 2, 1)
        Mid[:, m + np.arange(m), m + np.arange(m)] = -sy
        unused = np.concatenate([~used, ~used], axis=1)  # their rows of U are zero: any pivot
        Mid[:, np.arange(2 * m), np.arange(2 * m)] += unused
        U = np.concatenate([sig[:, None, None] * S, Y], axis=1)  # (R, 2m, n)
        return sig[:, None, None] * np.eye(self.n) - U.transpose(0, 2, 1) @ np.linalg.solve(Mid, U)

    def reset_hessian(self, a):
        self.S[a] = 0.0
        self.Y[a] = 0.0
        self.n_pairs[a] = 0
        self.delta_w[a] = 0.0

    def inertia_correction(self, a, W, JE, JI, Sx, Ss):
        """``delta_w`` making the reduced Hessian of the condensed system positive definite (then
        the KKT matrix has the inertia W&B Sec. 3.1 asks for): the value W&B Algorithm IC would
        settle on, the first of ``delta_0 kappa_w+^j`` above minus the smallest eigenvalue."""
        n, mE = self.n, self.mE
        Hc = W + JI.transpose(0, 2, 1) @ (Ss[:, :, None] * JI)
        Hc[:, np.arange(n), np.arange(n)] += Sx
        Z = np.linalg.qr(JE.transpose(0, 2, 1), mode="complete")[0][:, :, mE:]
        red = Z.transpose(0, 2, 1) @ Hc @ Z
        lmin = np.linalg.eigvalsh(0.5 * (red + red.transpose(0, 2, 1)))[:, 0]
        need = lmin <= 1e-10
        last = self.delta_w[a]
        d0 = np.where(last == 0.0, _DELTA_W0, np.maximum(_DELTA_W_MIN, _KAPPA_W_MINUS * last))
        target = np.maximum(1e-10 - lmin, 1e-300)
        j = np.ceil(np.maximum(np.log(target / d0) / np.log(_KAPPA_W_PLUS), 0.0))
        dw = np.where(need, d0 * _KAPPA_W_PLUS**j, 0.0)
        self.delta_w[a] = np.where(need, dw, last)
        return dw

    # ------------------------------------------------------------ the KKT system
    def newton_system(self, a):
        """The primal-dual matrix of starts ``a`` (W&B Sec. 2.1, with the slack and its multiplier
        eliminated, rows ``[x, lam_E, lam_I]``) and its right-hand side, affine in mu."""
        n, mE, mI = self.n, self.mE, self.mI
        x, s, lam, mu = self.x[a], self.s[a], self.lam[a], self.mu[a]
        J = self.J[a]
        gf, Jg = J[:, 0], J[:, 1:]
        JE, JI = Jg[:, self.eq], Jg[:, self.iq]
        c, d = self.split(self.out[a, 1:])
        dl, du = x - self.lb, self.ub - x
        Sx = self.zl[a] / dl + self.zu[a] / du
        Ss = self.zs[a] / s
        if self.hessian == "exact":
            W = self.nlp.lagrangian_hessian(self.D[a], lam)
            dw = self.inertia_correction(a, W, JE, JI, Sx, Ss)
        else:  # positive definite: the inertia is right as it is
            W = self.lbfgs_matrix(a)
            dw = np.zeros(len(a))
        dc = 1e-8 * mu**0.25  # W&B's delta_c, against a rank-deficient equality Jacobian
        N = n + mE + mI
        M = np.zeros((len(a), N, N))
        M[:, :n, :n] = W
        M[:, np.arange(n), np.arange(n)] += Sx + dw[:, None]
        M[:, :n, n : n + mE] = JE.transpose(0, 2, 1)
        M[:, :n, n + mE :] = JI.transpose(0, 2, 1)
        M[:, n : n + mE, :n] = JE
        M[:, n + mE :, :n] = JI
        M[:, n + np.arange(mE), n + np.arange(mE)] = -dc[:, None]
        M[:, n + mE + np.arange(mI), n + mE + np.arange(mI)] = -1.0 / Ss
        # rhs = rhs0 + mu rhs1; the slack's part in the inequality rows is (mu / s - lam_I) / Sigma_s
        rhs0 = np.concatenate([-(gf + _mtv(Jg, lam)), -c, -(d + s) + lam[:, self.iq] / Ss], axis=1)
        rhs1 = np.concatenate([1.0 / dl - 1.0 / du, np.zeros_like(c), -1.0 / (s * Ss)], axis=1)
        return M, rhs0, rhs1, c, d, Ss

    def direction(self, a, sol, Ss, mu):
        """Steps of x, s and the constraint multipliers from a solution of the condensed system."""
        n, mE = self.n, self.mE
        s, lam = self.s[a], self.lam[a]
        dlam = np.empty_like(lam)
        dlam[:, self.eq] = sol[:, n : n + mE]
        dlam[:, self.iq] = sol[:, n + mE :]
        ds = (mu[:, None] / s - lam[:, self.iq] - dlam[:, self.iq]) / Ss
        return sol[:, :n], ds, dlam

    # -------------------------------------------------------- barrier parameter
    def fiacco_mccormick(self, a):
        """The monotone decrease of mu; a new barrier problem gets an empty filter."""
        self.mu[a] = np.maximum(self.mu_min, np.minimum(_KAPPA_MU * self.mu[a], self.mu[a] ** _THETA_MU))
        self.reset_filter(a)

    def monotone_update(self, a):
        """Decrease mu while the barrier problem is solved to ``_KAPPA_EPS mu``."""
        for _ in range(8):
            E = self.errors(a, self.mu[a])[0]
            dec = (E <= _KAPPA_EPS * self.mu[a]) & (self.mu[a] > self.mu_min)
            if not dec.any():
                return
            self.fiacco_mccormick(a[dec])

    def adaptive_update(self, a, E0):
        """IPOPT's adaptive mode switching for starts ``a`` with optimality errors ``E0``.

        In free mode mu is chosen with every step (:meth:`quality_mu`) as long as the error stays
        below ``_REF_RED`` times the largest of its last ``_N_REFS`` values; otherwise the start
        turns monotone, from 0.8 times its average complementarity, until its barrier problem is
        solved and the error has fallen again.
        """
        nref = self.n_refs[a]
        progress = (nref < _N_REFS) | (E0 <= _REF_RED * self.refs[a].max(1))
        free = self.free[a]
        mono = ~free
        solved = np.zeros(len(a), dtype=bool)
        if mono.any():
            m = a[mono]
            solved[mono] = self.errors(m, self.mu[m])[0] <= _KAPPA_EPS * self.mu[m]
        go_free = progress & (free | solved)
        b = a[go_free]
        self.free[b] = True
        self.refs[b, self.n_refs[b] % _N_REFS] = E0[go_free]
        self.n_refs[b] += 1
        self.reset_filter(b)  # mu changes with every free step
        drop = free & ~progress
        d = a[drop]
        self.free[d] = False
        self.n_refs[d] = 0
        self.mu[d] = np.clip(_MONO_INIT * self.complementarity(d), self.mu_min, self.mu_max[d])
        self.reset_filter(d)
        self.fiacco_mccormick(a[solved & ~progress])

    def quality_mu(self, a, sol0, sol1, Ss):
        """The barrier parameter minimizing IPOPT's quality function (Nocedal, Wachter and Waltz
        2009, Sec. 4): the squared KKT error predicted after the step ``d(mu) = d_0 + mu d_1``,
        each part scaled by its length, with the fraction-to-the-boundary step lengths. ``mu =
        sigma * (average complementarity)``; ``sigma`` on a grid of decades, then golden-section
        search in ``log sigma`` about the best (IPOPT: golden section between the bounds)."""
        n, mE = self.n, self.mE
        x, s, lam = self.x[a], self.s[a], self.lam[a]
        zl, zu, zs = self.zl[a][:, None], self.zu[a][:, None], self.zs[a][:, None]
        dl, du, s3 = (x - self.lb)[:, None], (self.ub - x)[:, None], s[:, None]
        J = self.J[a]
        c, d = self.split(self.out[a, 1:])
        rx = J[:, 0] + _mtv(J[:, 1:], lam) - zl[:, 0] + zu[:, 0]
        qd = (np.concatenate([rx, lam[:, self.iq] - zs[:, 0]], axis=1) ** 2).mean(1)[:, None]
        qp = (np.concatenate([c, d + s], axis=1) ** 2).mean(1)[:, None]
        avg = self.complementarity(a)[:, None]
        mu_max = self.mu_max[a][:, None]

        def mu_of(log_sigma):
            return np.clip(10.0**log_sigma * avg, self.mu_min_free, mu_max)

        def quality(log_sigma):  # (R, G) -> (R, G)
            mus = mu_of(log_sigma)
            m3 = mus[:, :, None]
            dx = sol0[:, None, :n] + m3 * sol1[:, None, :n]  # (R, G, n)
            dlI = sol0[:, None, n + mE :] + m3 * sol1[:, None, n + mE :]
            ds = (m3 / s3 - lam[:, None, self.iq] - dlI) / Ss[:, None]
            dzl = m3 / dl - zl - zl / dl * dx
            dzu = m3 / du - zu + zu / du * dx
            dzs = m3 / s3 - zs - zs / s3 * ds
            tau = np.maximum(_TAU_MIN, 1.0 - mus)
            ap = _step_length(dl, du, s3, dx, ds, tau)
            ad = np.minimum(np.minimum(_frac(zl, dzl, tau), _frac(zu, dzu, tau)), _frac(zs, dzs, tau))
            A, D = ap[:, :, None], ad[:, :, None]
            qc = (((dl + A * dx) * (zl + D * dzl)) ** 2).sum(2)
            qc += (((du - A * dx) * (zu + D * dzu)) ** 2).sum(2)
            qc += (((s3 + A * ds) * (zs + D * dzs)) ** 2).sum(2)
            return (1.0 - ad) ** 2 * qd + (1.0 - ap) ** 2 * qp + qc / (2 * n + self.mI)

        R = len(a)
        rows = np.arange(R)
        grid = np.arange(_LOG_SIGMA[0], _LOG_SIGMA[1] + 0.5)
        qg = quality(np.broadcast_to(grid, (R, len(grid))))
        b = qg.argmin(1)
        best, qbest = grid[b], qg[rows, b]
        lo, hi = grid[np.maximum(b - 1, 0)], grid[np.minimum(b + 1, len(grid) - 1)]
        g = 0.5 * (np.sqrt(5.0) - 1.0)
        u, v = hi - g * (hi - lo), lo + g * (hi - lo)
        qu, qv = quality(np.stack([u, v], axis=1)).T
        for _ in range(_GOLDEN_STEPS):
            left = qu < qv  # the minimum is in [lo, v]: drop (v, hi]
            hi, lo = np.where(left, v, hi), np.where(left, lo, u)
            new = np.where(left, hi - g * (hi - lo), lo + g * (hi - lo))
            qn = quality(new[:, None])[:, 0]
            u, v, qu, qv = (
                np.where(left, new, v),
                np.where(left, u, new),
                np.where(left, qn, qv),
                np.where(left, qu, qn),
            )
        for cand, qc_ in ((u, qu), (v, qv)):
            better = qc_ < qbest
            best, qbest = np.where(better, cand, best), np.where(better, qc_, qbest)
        return mu_of(best[:, None])[:, 0]

    # ------------------------------------------------------- a regular iteration
    def regular_iteration(self, a):
        """One filter line-search iteration (W&B Algorithm A, steps A-3 to A-9) for starts ``a``.

        Returns the starts that moved and their new points; starts whose line search failed are
        switched to restoration and stay where they are.
        """
        n, mE = self.n, self.mE
        x, s = self.x[a], self.s[a]
        M, rhs0, rhs1, c, d, Ss = self.newton_system(a)
        sol2 = np.linalg.solve(M, np.stack([rhs0, rhs1], axis=2))
        sol0, sol1 = sol2[:, :, 0], sol2[:, :, 1]
        if self.adaptive:
            fr = np.flatnonzero(self.free[a])
            if len(fr):
                self.mu[a[fr]] = self.quality_mu(a[fr], sol0[fr], sol1[fr], Ss[fr])
        mu = self.mu[a]
        tau = np.maximum(_TAU_MIN, 1.0 - mu)
        rhs = rhs0 + mu[:, None] * rhs1
        dx, ds, dlam = self.direction(a, sol0 + mu[:, None] * sol1, Ss, mu)
        dl, du = x - self.lb, self.ub - x
        amax = _step_length(dl, du, s, dx, ds, tau)
        th = self.theta(self.out[a, 1:], s)
        ph = self.barrier(self.out[a, 0], x, s, mu)
        m_ = mu[:, None]
        gd = (self.J[a, 0] * dx).sum(1) - (m_ * dx / dl).sum(1) + (m_ * dx / du).sum(1) - (m_ * ds / s).sum(1)
        thmin, thmax = self.theta_min[a], self.theta_max[a]
        ftype_cand = (gd < 0.0) & (th <= thmin)
        neg = np.maximum(-gd, 1e-300)
        amin = np.where(gd < 0.0, np.minimum(_GAMMA_THETA, _GAMMA_PHI * th / neg), _GAMMA_THETA)
        with np.errstate(divide="ignore", over="ignore"):
            amin = np.where(ftype_cand, np.minimum(amin, _DELTA * th**_S_THETA / neg**_S_PHI), amin)
        amin *= _GAMMA_ALPHA
        # per-start line search state: step length along the trial direction (SOC replaces it)
        R = len(a)
        alpha = amax.copy()
        tdx, tds, tdlam = dx.copy(), ds.copy(), dlam.copy()
        soc = np.zeros(R, dtype=int)
        soc_c, soc_d, soc_theta = c.copy(), d + s, th.copy()
        first = np.ones(R, dtype=bool)
        acc = np.zeros(R, dtype=bool)
        fail = np.zeros(R, dtype=bool)
        ftype_acc = np.zeros(R, dtype=bool)
        new_out = np.empty((R, self.out.shape[1]))
        tiny = (np.abs(dx) / (1.0 + np.abs(x))).max(1) < 10.0 * _MACH
        first_ok = np.zeros(R, dtype=bool)
        for rnd in itertools.count():
            p = np.flatnonzero(~acc & ~fail)
            if len(p) == 0:
                break
            xt = x[p] + alpha[p, None] * tdx[p]
            st = s[p] + alpha[p, None] * tds[p]
            if rnd == 0:  # most first trials are taken: evaluate them with their Jacobian
                ot, Jt, Dt = self.evaluate(a[p], xt, True)
            else:
                ot = self.evaluate(a[p], xt, False)
            tht = self.theta(ot[:, 1:], st)
            pht = self.barrier(ot[:, 0], xt, st, mu[p])
            tht = np.where(np.isfinite(tht) & np.isfinite(pht), tht, np.inf)
            a_sw = np.where(soc[p] > 0, amax[p], alpha[p])  # SOC trials are judged with alpha_0
            ftype = ftype_cand[p] & (a_sw * neg[p] ** _S_PHI > _DELTA * th[p] ** _S_THETA)  # switching
            armijo = pht <= ph[p] + _ETA_PHI * a_sw * gd[p] + 10.0 * _MACH * np.abs(ph[p])
            suff = (tht <= (1.0 - _GAMMA_THETA) * th[p]) | (pht <= ph[p] - _GAMMA_PHI * th[p])
            ok = np.where(ftype, armijo, suff) & (tht <= thmax[p]) & ~self.in_filter(a[p], tht, pht)
            ok |= tiny[p] & first[p] & np.isfinite(tht)
            acc[p[ok]] = True
            new_out[p[ok]] = ot[ok]
            ftype_acc[p[ok]] = ftype[ok]
            if rnd == 0:
                first_ok[p[ok]] = True
                first_J, first_D = Jt[ok], (Dt[ok] if Dt is not None else None)
            rej = ~ok
            # second-order corrections (W&B ): the full step was rejected without
            # reducing theta, or a correction reduced it enough to try another
            start_soc = rej & first[p] & (tht >= th[p])
            in_soc = rej & (soc[p] > 0)
            more = in_soc & (soc[p] < _P_MAX) & (tht <= _KAPPA_SOC * soc_theta[p])
            stop_soc = in_soc & ~more
            back = rej & ~start_soc & (soc[p] == 0)
            first[p] = False
            soc_theta[p[more]] = tht[more]
            qq = start_soc | more
            q = p[qq]
            if len(q):
                ct, dtq = self.split(ot[qq, 1:])
                soc_c[q] = alpha[q, None] * soc_c[q] + ct  # W&B's c_soc and its repetitions
                soc_d[q] = alpha[q, None] * soc_d[q] + dtq + st[qq]
                soc[q] += 1
                r_soc = rhs[q].copy()
                r_soc[:, n : n + mE] = -soc_c[q]
                r_soc[:, n + mE :] += d[q] + s[q] - soc_d[q]
                sol_q = np.linalg.solve(M[q], r_soc[:, :, None])[:, :, 0]
                ddx, dds, ddl = self.direction(a[q], sol_q, Ss[q], mu[q])
                alpha[q] = _step_length(dl[q], du[q], s[q], ddx, dds, tau[q])
                tdx[q], tds[q], tdlam[q] = ddx, dds, ddl
            w = p[stop_soc]
            if len(w):  # back to the original direction, halving from alpha_0
                soc[w] = 0
                tdx[w], tds[w], tdlam[w] = dx[w], ds[w], dlam[w]
                alpha[w] = 0.5 * amax[w]
                fail[w] = alpha[w] < amin[w]
            b = p[back]
            if len(b):
                alpha[b] *= 0.5
                fail[b] = alpha[b] < amin[b]
        # accepted: augment the filter unless it was an f-type step (W&B A-7), take the step
        ia = np.flatnonzero(acc)
        aug = ia[~ftype_acc[ia]]
        self.augment_filter(a[aug], th[aug], ph[aug])
        moved = a[ia]
        al = alpha[ia][:, None]
        xn = x[ia] + al * tdx[ia]
        sn = np.maximum(s[ia] + al * tds[ia], 1e-300)
        self.lam[moved] += al * tdlam[ia]
        # bound multipliers: their Newton step for the accepted primal step, own step length
        m_ = mu[ia][:, None]
        dlo, duo, so = dl[ia], du[ia], s[ia]
        zl, zu, zs = self.zl[moved], self.zu[moved], self.zs[moved]
        dzl = m_ / dlo - zl - zl / dlo * tdx[ia]
        dzu = m_ / duo - zu + zu / duo * tdx[ia]
        dzs = m_ / so - zs - zs / so * tds[ia]
        ta = tau[ia]
        az = np.minimum(np.minimum(_frac(zl, dzl, ta), _frac(zu, dzu, ta)), _frac(zs, dzs, ta))[:, None]
        self.x[moved], self.s[moved], self.out[moved] = xn, sn, new_out[ia]
        self.store(a[first_ok], new_out[first_ok], first_J, first_D)
        self.set_bound_multipliers(moved, zl + az * dzl, zu + az * dzu, zs + az * dzs)
        self.last_alpha[a] = np.where(acc, alpha, 0.0)
        # a run of short steps far from feasibility is a stall: restore as if the search had failed
        short = acc & (alpha < _ALPHA_SHORT) & (th > thmin)
        self.n_short[a] = np.where(short, self.n_short[a] + 1, 0)
        fail |= self.n_short[a] >= _N_SHORT
        # failed line searches: restoration (W&B A-9); the current point enters the filter
        jf = np.flatnonzero(fail)
        self.enter_restoration(a[jf], th[jf], ph[jf])
        return moved, xn, first_ok[ia]

    # -------------------------------------------------------------- restoration
    def enter_restoration(self, a, th, ph):
        if len(a) == 0:
            return
        self.augment_filter(a, th, ph)
        self.n_resto[a] += 1
        self.status[a[self.n_resto[a] > _RESTO_ENTRIES]] = _INFEASIBLE
        self.resto[a] = True
        self.n_short[a] = 0
        self.resto_theta0[a] = th
        c, d = self.split(self.out[a, 1:])
        self.resto_ref[a] = (c * c).sum(1) + (np.maximum(d, 0.0) ** 2).sum(1)
        self.resto_count[a] = 0
        self.lm[a] = 1e-4

    def restoration_iteration(self, r):
        """One Levenberg-Marquardt step on ``0.5 (||c||^2 + ||max(g_I, 0)||^2) - mu_R sum log(bound
        gaps)`` in ``x`` for the starts ``r``, the slacks then set to ``max(-g_I, s_floor)``.

        Leaving the slacks out keeps a slack at its bound from blocking the step where an
        inequality is violated. Starts that reach a point acceptable to their filter, with theta
        reduced by ``_KAPPA_RESTO``, go back to regular iterations; those that stall are declared
        infeasible (a local minimizer of the violation, where W&B's restoration also stops).
        """
        n = self.n
        x = self.x[r]
        J = self.J[r, 1:]
        c, d = self.split(self.out[r, 1:])
        act = d > 0.0
        res = np.concatenate([c, np.where(act, d, 0.0)], axis=1)
        Jr = np.concatenate([J[:, self.eq], J[:, self.iq] * act[:, :, None]], axis=1)
        th0 = self.resto_theta0[r]
        muR = (_MU_R * np.minimum(self.mu[r], th0**2))[:, None]
        s_floor = (1e-6 * th0)[:, None]
        dl, du = x - self.lb, self.ub - x

        def merit(xx, oo, m):
            cc, dd = self.split(oo[:, 1:])
            with np.errstate(invalid="ignore", divide="ignore"):
                bar = np.log(xx - self.lb).sum(1) + np.log(self.ub - xx).sum(1)
            val = 0.5 * ((cc * cc).sum(1) + (np.maximum(dd, 0.0) ** 2).sum(1)) - muR[m, 0] * bar
            return np.where(np.isfinite(val), val, np.inf)

        grad = _mtv(Jr, res) - muR / dl + muR / du
        A = Jr.transpose(0, 2, 1) @ Jr
        lm = self.lm[r] * np.maximum(1.0, np.abs(A).max((1, 2)))
        A[:, np.arange(n), np.arange(n)] += lm[:, None] + muR / dl**2 + muR / du**2
        dx = -np.linalg.solve(A, grad[:, :, None])[:, :, 0]
        R = len(r)
        alpha = np.ones(R)  # projected steps: variables at their bounds stay there, the others move
        gap = 1e-8 * (self.ub - self.lb)
        psi0 = merit(x, self.out[r], slice(None))
        acc = np.zeros(R, dtype=bool)
        fail = np.zeros(R, dtype=bool)
        new_out = np.empty((R, self.out.shape[1]))
        while True:
            p = np.flatnonzero(~acc & ~fail)
            if len(p) == 0:
                break
            xt = np.clip(x[p] + alpha[p, None] * dx[p], self.lb + gap, self.ub - gap)
            ot = self.evaluate(r[p], xt, False)
            ok = merit(xt, ot, p) <= psi0[p] - 1e-4 * ((grad[p] * (x[p] - xt)).sum(1)).clip(0.0)
            acc[p[ok]] = True
            new_out[p[ok]] = ot[ok]
            alpha[p[~ok]] *= 0.5
            fail[p[~ok]] = alpha[p[~ok]] < 1e-8
        ia = np.flatnonzero(acc)
        moved = r[ia]
        xn = np.clip(x[ia] + alpha[ia, None] * dx[ia], self.lb + gap, self.ub - gap)
        self.x[moved], self.out[moved] = xn, new_out[ia]
        self.s[moved] = np.maximum(-self.split(new_out[ia, 1:])[1], s_floor[ia])
        self.lm[moved] = np.maximum(self.lm[moved] / 3.0, 1e-10)
        self.lm[r[fail]] *= 100.0
        self.resto_count[r] += 1
        th = self.theta(self.out[r, 1:], self.s[r])
        cc, dd = self.split(self.out[r, 1:])
        sq = (cc * cc).sum(1) + (np.maximum(dd, 0.0) ** 2).sum(1)  # what the steps reduce
        check = self.resto_count[r] % _RESTO_WINDOW == 0
        stalled = check & (sq > 0.81 * self.resto_ref[r])
        self.resto_ref[r[check]] = sq[check]
        give_up = stalled | (self.resto_count[r] >= _RESTO_MAX) | (fail & (self.lm[r] > 1e6))
        self.status[r[give_up]] = _INFEASIBLE
        ph = self.barrier(self.out[r, 0], self.x[r], self.s[r], self.mu[r])
        back = ~give_up & (th <= _KAPPA_RESTO * th0) & ~self.in_filter(r, th, ph)
        self.leaving[r[back & (th <= self.theta_max[r])]] = True
        return moved, xn

    def leave_restoration(self, a):
        """Fresh multipliers and Hessian at the point restoration reached (its Jacobian known)."""
        self.resto[a] = False
        self.leaving[a] = False
        mu = self.mu[a][:, None]
        self.zl[a] = mu / (self.x[a] - self.lb)
        self.zu[a] = mu / (self.ub - self.x[a])
        self.zs[a] = mu / self.s[a]
        self.least_squares_multipliers(a)
        self.reset_hessian(a)

    # --------------------------------------------------------------------- run
    def run(self, X0, max_iter, mu_init, callback):
        nlp, lb, ub, n = self.nlp, self.lb, self.ub, self.n
        B = len(X0)
        everyone = np.arange(B)
        self.n_eval = np.zeros(B, dtype=int)
        # the starting point, pushed strictly inside its bounds (IPOPT's bound_push, bound_frac)
        pl = np.minimum(1e-2 * np.maximum(1.0, np.abs(lb)), 1e-2 * (ub - lb))
        pu = np.minimum(1e-2 * np.maximum(1.0, np.abs(ub)), 1e-2 * (ub - lb))
        self.x = np.clip(X0, lb + pl, ub - pu)
        self.out = np.empty((B, 1 + nlp.ng))
        self.J = np.empty((B, 1 + nlp.ng, n))
        self.D = np.empty((B, 3, 1 + nlp.ng, n)) if self.hessian == "exact" else None
        self.store(everyone, *self.evaluate(everyone, self.x, True))
        self.s = np.maximum(-self.split(self.out[:, 1:])[1], 1e-2)
        self.mu = np.full(B, float(mu_init))
        self.zl, self.zu, self.zs = np.ones((B, n)), np.ones((B, n)), np.ones((B, self.mI))
        self.lam = np.zeros((B, nlp.ng))
        self.least_squares_multipliers(everyone)
        th0 = self.theta(self.out[:, 1:], self.s)
        self.theta_max = 1e4 * np.maximum(1.0, th0)
        self.theta_min = 1e-4 * np.maximum(1.0, th0)
        self.FT = np.full((B, _FILTER_SIZE), np.inf)
        self.FP = np.full((B, _FILTER_SIZE), np.inf)
        self.S = np.zeros((B, _LBFGS_MEMORY, n))
        self.Y = np.zeros((B, _LBFGS_MEMORY, n))
        self.n_pairs = np.zeros(B, dtype=int)
        self.delta_w = np.zeros(B)
        self.free = np.ones(B, dtype=bool)
        self.refs = np.zeros((B, _N_REFS))
        self.n_refs = np.zeros(B, dtype=int)
        self.mu_max = np.full(B, float(mu_init))
        self.status = np.zeros(B, dtype=int)
        self.iters = np.zeros(B, dtype=int)
        self.err = np.full(B, np.inf)
        self.viol = np.full(B, np.inf)
        self.last_alpha = np.zeros(B)
        self.n_short = np.zeros(B, dtype=int)
        self.resto = np.zeros(B, dtype=bool)
        self.leaving = np.zeros(B, dtype=bool)
        self.resto_theta0 = np.zeros(B)
        self.resto_ref = np.zeros(B)
        self.resto_count = np.zeros(B, dtype=int)
        self.n_resto = np.zeros(B, dtype=int)
        self.lm = np.zeros(B)
        for _ in range(max_iter + 1):
            a = np.flatnonzero(self.status == _RUNNING)
            lv = a[self.leaving[a]]
            if len(lv):
                self.leave_restoration(lv)
            # termination test (W&B A-2) at the current point
            E, viol, dual, comp = self.errors(a, np.zeros(len(a)))
            self.err[a], self.viol[a] = E, viol
            ok = (E <= self.tol) & (viol <= self.constr_tol) & (dual <= self.dual_tol)
            done = ok & (comp <= self.compl_tol) & ~self.resto[a]
            bad = ~done & (~np.isfinite(E) | ~np.isfinite(self.x[a]).all(1))
            late = ~done & ~bad & (self.iters[a] >= max_iter)
            self.status[a[done]] = _CONVERGED
            self.status[a[bad]] = _FAILED
            self.status[a[late]] = _MAX_ITER
            keep = ~(done | bad | late)
            a, E = a[keep], E[keep]
            if len(a) == 0:
                break
            # huge multipliers: the linearized constraints are nearly inconsistent, restore
            # feasibility instead (after IPOPT's expect_infeasible_problem heuristic)
            big = ~self.resto[a] & (np.abs(self.lam[a]).max(1) > _Y_RESTO) & (self.viol[a] > self.constr_tol)
            b = a[big]
            th_b = self.theta(self.out[b, 1:], self.s[b])
            self.enter_restoration(b, th_b, self.barrier(self.out[b, 0], self.x[b], self.s[b], self.mu[b]))
            regular = ~self.resto[a]
            reg, rs = a[regular], a[~regular]
            if self.adaptive:
                self.adaptive_update(reg, E[regular])
            else:
                self.monotone_update(reg)
            x_old, J_old = self.x[a].copy(), self.J[a].copy()
            moved, xn, known = self.regular_iteration(reg) if len(reg) else (reg, self.x[reg], reg > 0)
            if len(rs):
                m, xm = self.restoration_iteration(rs)
                moved, xn = np.concatenate([moved, m]), np.concatenate([xn, xm])
                known = np.concatenate([known, np.zeros(len(m), dtype=bool)])
            ev = ~known  # the moved starts whose Jacobian at the new point is still to come
            if ev.any():
                self.store(moved[ev], *self.evaluate(moved[ev], xn[ev], True))
            if len(moved):
                if self.hessian == "lbfgs":
                    pos = np.searchsorted(a, moved)
                    self.lbfgs_store(moved, x_old[pos], J_old[pos])
            self.iters[a] += 1
            if callback is not None:
                callback(
                    {
                        "active": a,
                        "mu": self.mu[a],
                        "error": self.err[a],
                        "alpha": self.last_alpha[a],
                        "restoration": self.resto[a],
                        "free": self.free[a],
                    }
                )
        return BatchResult(
            x=self.x,
            lam_g=self.lam,
            lam_x=self.zu - self.zl,
            converged=self.status == _CONVERGED,
            status=self.status,
            iterations=self.iters,
            error=self.err,
            constr_viol=self.viol,
            mu=self.mu,
            evaluations=self.n_eval,
            restorations=self.n_resto,
            seconds=0.0,
        )


@dataclass(frozen=True)
class BatchOptions:
    """The batched interior point's settings.

    ``tol``, ``constr_tol``, ``dual_tol``, ``compl_tol``: a start has converged when its scaled
    optimality error (IPOPT's E_0) is below ``tol``, its constraint violation below
    ``constr_tol`` and its unscaled dual and complementarity errors below the other two: IPOPT's
    test with the tolerances of :data:`~gpgrasp.planning.problem.IPOPT_DEFAULTS`. ``max_iter``:
    the iteration limit per start. ``mu_init``: the initial barrier parameter, and the largest the
    adaptive rule may choose. ``hessian``: ``"lbfgs"`` (limited-memory BFGS) or ``"exact"``
    (:meth:`GraspNLP.lagrangian_hessian` with inertia correction; on the planning NLP about as many
    iterations and failures, dearer steps). ``mu_strategy``: IPOPT's ``"adaptive"`` barrier update,
    or ``"monotone"`` (Fiacco-McCormick throughout). ``fd_step``: the step of the Jacobian
    differences behind the exact Hessian (normalized units).
    """

    tol: float = 1e-4
    constr_tol: float = 1e-5
    dual_tol: float = 1e-3
    compl_tol: float = 1e-4
    max_iter: int = 100
    mu_init: float = 0.1
    hessian: str = "lbfgs"
    mu_strategy: str = "adaptive"
    fd_step: float = 1e-7


def solve_batched(
    nlp: GraspNLP,
    X0: np.ndarray,
    PAR: np.ndarray,
    options: BatchOptions | None = None,
    *,
    callback=None,
) -> BatchResult:
    """Solve the NLP from every row of ``X0`` (B, nx) with parameters ``PAR`` (B, npar).

    Parameters
    ----------
    nlp : GraspNLP
        The problem (evaluated in batch).
    X0, PAR : arrays
        Starting points and per-start parameters (:meth:`GraspNLP.initial_x`,
        :meth:`GraspNLP.parameters`).
    options : BatchOptions, optional
        Tolerances, iteration limit, barrier and Hessian settings.
    callback : callable, optional
        Called after every iteration with a dict of the running starts' indices and figures.

    Returns
    -------
    BatchResult
        Per start, the final iterate and multipliers, whether it converged and why it stopped.
    """
    o = options or BatchOptions()
    if not isinstance(nlp, GraspNLP):
        raise ValueError(f"nlp must be a GraspNLP, got {type(nlp).__name__}")
    X0 = np.asarray(X0, dtype=np.float64)
    PAR = np.asarray(PAR, dtype=np.float64)
    if X0.ndim != 2 or X0.shape[1] != nlp.nx:
        raise ValueError(f"X0 must be (B, {nlp.nx}), got {X0.shape}")
    if PAR.shape != (len(X0), nlp.npar):
        raise ValueError(f"PAR must be ({len(X0)}, {nlp.npar}), got {PAR.shape}")
    if not (np.isfinite(X0).all() and np.isfinite(PAR).all()):
        raise ValueError("X0 and PAR must be finite")
    iq = ~nlp.eq
    if not (np.all(np.isinf(nlp.lbg[iq])) and np.all(nlp.ubg == 0) and np.all(nlp.lbg[nlp.eq] == 0)):
        raise ValueError("solve_batched expects equalities g = 0 and inequalities g <= 0")
    opts = {
        "tol": check_positive("tol", o.tol),
        "constr_tol": check_positive("constr_tol", o.constr_tol),
        "dual_tol": check_positive("dual_tol", o.dual_tol),
        "compl_tol": check_positive("compl_tol", o.compl_tol),
        "fd_step": check_positive("fd_step", o.fd_step),
        "hessian": check_choice("hessian", o.hessian, ("lbfgs", "exact")),
        "mu_strategy": check_choice("mu_strategy", o.mu_strategy, ("adaptive", "monotone")),
    }
    max_iter = check_int("max_iter", o.max_iter, minimum=0)
    mu_init = check_positive("mu_init", o.mu_init)
    t0 = time.perf_counter()
    res = _Batch(nlp, PAR, opts).run(X0, max_iter, mu_init, callback)
    return BatchResult(**{**res.__dict__, "seconds": time.perf_counter() - t0})

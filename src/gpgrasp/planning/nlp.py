"""The contact-planning NLP of Sec. 3.2 (eqs. 10-14) as NumPy functions, batched over starts.

All quantities live in the GP's normalized frame (object radius 1, origin at the cloud centroid).
For a start, the variables are ``x = [p_1 .. p_k, phi_1 .. phi_k]`` (the contacts, then the m cone
coefficients of each contact) and the problem is

    minimize    || (1/k) sum_i p_i ||^2                                  eq. (14), squared: smooth
    subject to  f_d(p_i) = 0                                             eq. (10)
                n_i = f_w(p_i) / ||f_w(p_i)||                            eq. (11), substituted
                f_cov(p_i) <= S_thresh                                   eq. (12)
                sum_ij phi_ij w_ij(p_i, n_i) = 0,  sum_ij phi_ij = 1,
                phi_ij >= phi_min > 0                                    eq. (13)
                  (cone edges of coefficient mu_eff = narrowed_mu(mu, margin, m): robust to
                   ``margin`` of normal error; mu_eff = mu with margin 0, the paper's)
                ||p_i - p_j||^2 >= d_min^2                               (distinct fingertips)
                -b <= p_i <= b  (b = the outer training sphere: the kernel's valid region)
                tv(p_i) <= theta_max^2 |f_w(p_i)|^2       (trusted normals, with ``normal_thresh``)
                |f_w(p_i)|^2 >= w_min^2                   (a true zero level, with ``w_min``)

``tv = tr(P Sigma_w P) / 2`` is the tangential variance of grad f_d (``Sigma_w`` its posterior
covariance, :func:`gpgrasp.shape.gpis.normal_std`), so the first extra row is ``sigma_theta <=
theta_max`` without a division or a square root; the second refuses spurious zero levels of f_d
far from the data, where the normal is arbitrary (on the surface the GP knows, |f_w| is about 1).

The constraint vector is ``g = [f_d (k), f_cov - S (k), wrench (6), sum phi - 1, d_min^2 -
||p_i - p_j||^2 (k(k-1)/2), tv - theta_max^2 s^2 (k, if normal_thresh), w_min^2 - |f_w|^2 (k, if
w_min > 0)]`` with equalities first in each group as ``lbg``/``ubg`` say. Both solvers see the
extra rows through :meth:`GraspNLP.evaluate`.

The cone of contact i has the tangent basis ``rotate_min(a_i, n_i, e1_i)``, ``rotate_min(a_i, n_i,
e2_i)``: a fixed basis ``(e1, e2) ⟂ a_i`` carried along by the smallest rotation from a reference
direction ``a_i`` to the normal. ``a_i`` is the normal at the start's initial point, so the basis is
smooth along the solve (singular only at ``n_i = -a_i``). The per-start parameters are ``par =
[a (3k), e1 (3k), e2 (3k), S_thresh, d_min^2]``.

:meth:`GraspNLP.evaluate` returns the objective, the constraints and their exact Jacobian: the GP
part from :meth:`GPIS.predict` (f_w, the Hessian of f_d and the gradient of f_cov), the wrench part
written out below. IPOPT (:mod:`gpgrasp.planning.problem`) and the batched interior-point solver
(:mod:`gpgrasp.planning.batched`) both call it.
"""

from __future__ import annotations

import numpy as np

from .._geometry import skew
from .._validation import check_int, check_nonnegative, check_positive
from ..shape.gpis import GPIS, GPPrediction
from .wrenches import narrowed_mu, reference_frame

__all__ = ["NORMAL_EPS", "GraspNLP"]

NORMAL_EPS = 1e-3  # n = f_w / sqrt(|f_w|^2 + eps^2): defined even where f_w vanishes (deep inside)

_EPS3 = np.zeros((3, 3, 3))
_EPS3[0, 1, 2] = _EPS3[1, 2, 0] = _EPS3[2, 0, 1] = 1.0
_EPS3[0, 2, 1] = _EPS3[2, 1, 0] = _EPS3[1, 0, 2] = -1.0


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (..., 3) arrays (np.cross is slow on small arrays)."""
    return np.einsum("ijk,...j,...k->...i", _EPS3, a, b)


def rotate_min_jac(a, ax, n, v, jac: bool = True):
    """``t = rotate_min(a, n, v)`` and ``dt/dn`` (K, 3, 3) for unit rows a, n and fixed rows v.

    ``t = v + u x v + u x (u x v) / (1 + c)`` with ``u = a x n``, ``c = a . n``; ``ax = [a]x``.
    """
    u = np.einsum("nij,nj->ni", ax, n)
    c1 = 1.0 + (a * n).sum(1)
    uv = cross(u, v)
    uuv = cross(u, uv)
    t = v + uv + uuv / c1[:, None]
    if not jac:
        return t, None
    udotv = (u * v).sum(1)
    outer = (
        udotv[:, None, None] * np.eye(3) + u[:, :, None] * v[:, None, :] - 2.0 * v[:, :, None] * u[:, None, :]
    )
    dt = (outer / c1[:, None, None] - skew(v)) @ ax - uuv[:, :, None] * a[:, None, :] / (c1**2)[:, None, None]
    return t, dt


class GraspNLP:
    """The NLP of eqs. (10)-(14) for one GPIS model, evaluated in NumPy for a batch of starts.

    Parameters
    ----------
    gp : GPIS
        The fitted shape model.
    k, m : int
        Number of contacts (>= 2) and of friction cone edges per contact (>= 3).
    mu : float
        Friction coefficient.
    phi_min : float, optional
        Lower bound of every cone coefficient (default ``0.1 / (k m)``, a tenth of the uniform
        value): the margin of form closure.
    d_min_m : float
        Least distance between two contacts, metres.
    normal_thresh : float, optional
        Cap on the normal's angular standard deviation at every contact, radians (default none).
    w_min : float
        Least |f_w| at a contact (normalized frame; 0 disables the row).
    margin : float
        Angular margin of the closure constraint, radians (:func:`~gpgrasp.planning.wrenches.
        narrowed_mu`): eq. (13)'s cone edges get coefficient ``mu_eff``, so a solution stays in
        closure for true normals within ``margin`` of the GP's. 0 (default) is the paper's.
    """

    def __init__(
        self,
        gp: GPIS,
        k: int = 3,
        m: int = 8,
        mu: float = 0.8,
        phi_min: float | None = None,
        d_min_m: float = 0.02,
        normal_thresh: float | None = None,
        w_min: float = 0.0,
        margin: float = 0.0,
    ):
        gp.check_fitted()
        self.gp = gp
        self.k = check_int("contacts", k, minimum=2)
        self.m = check_int("cone edges", m, minimum=3)
        self.mu = check_positive("mu", mu)
        self.margin = float(margin)
        self.mu_eff = narrowed_mu(self.mu, self.margin, self.m, name="margin")  # eq. (13)'s cones
        self.phi_min = (0.1 / (self.k * self.m)) if phi_min is None else check_positive("phi_min", phi_min)
        if self.phi_min * self.k * self.m >= 1.0:
            raise ValueError(f"phi_min must be below 1/(k m) = {1 / (self.k * self.m):.4g}, got {phi_min}")
        self.d_min_m = check_positive("d_min_m", d_min_m)
        self.d_min_n = self.d_min_m / gp.scale_
        self.bound_n = float(gp.outer_radius)
        theta = 2.0 * np.pi * np.arange(self.m) / self.m
        self.cos, self.sin = np.cos(theta), np.sin(theta)
        self.basis = np.stack([np.ones(self.m), self.cos, self.sin], axis=1)  # (m, 3)
        self.normal_thresh = None if normal_thresh is None else check_positive("normal_thresh", normal_thresh)
        self.w_min = check_nonnegative("w_min", w_min)
        k = self.k
        self.pairs = np.array([(i, j) for i in range(k) for j in range(i + 1, k)], dtype=int).reshape(-1, 2)
        self.nx = 3 * k + self.m * k
        n_pairs = len(self.pairs)
        self.row_normal = 2 * k + 7 + n_pairs if self.normal_thresh is not None else None
        self.row_wmin = 2 * k + 7 + n_pairs + k * (self.row_normal is not None) if self.w_min > 0 else None
        n_extra = k * ((self.row_normal is not None) + (self.row_wmin is not None))
        self.ng = 2 * k + 7 + n_pairs + n_extra
        self.npar = 9 * k + 2
        self.lbg = np.concatenate(
            [np.zeros(k), -np.inf * np.ones(k), np.zeros(7), -np.inf * np.ones(n_pairs + n_extra)]
        )
        self.ubg = np.zeros(self.ng)
        self.eq = np.isfinite(self.lbg)
        b = self.bound_n
        self.lbx = np.concatenate([-b * np.ones(3 * k), self.phi_min * np.ones(self.m * k)])
        self.ubx = np.concatenate([b * np.ones(3 * k), np.ones(self.m * k)])
        self._cols = 3 * np.arange(k)[:, None] + np.arange(3)[None, :]  # (k, 3) columns of p_i

    # ------------------------------------------------------------------ starts
    def references(self, P0: np.ndarray) -> np.ndarray:
        """Unit reference directions a_i (B, k, 3) for initial contacts P0 (B, k, 3): the initial
        normals, or the radial direction where the normal field vanishes."""
        flat = P0.reshape(-1, 3)
        w = self.gp.predict(flat, normalized=True, cov=False).w
        norm = np.linalg.norm(w, axis=1, keepdims=True)
        rn = np.linalg.norm(flat, axis=1, keepdims=True)
        radial = np.where(rn > 1e-9, flat / np.maximum(rn, 1e-12), [0.0, 0.0, 1.0])
        a = np.where(norm > 1e-6, w / np.maximum(norm, 1e-12), radial)
        return (a / np.linalg.norm(a, axis=1, keepdims=True)).reshape(P0.shape)

    def parameters(self, P0: np.ndarray, s_thresh: float) -> np.ndarray:
        """Per-start parameter rows (B, npar) for initial contacts P0 (B, k, 3)."""
        B = len(P0)
        a = self.references(P0).reshape(-1, 3)
        e1, e2 = reference_frame(a)
        tail = np.tile([float(s_thresh), self.d_min_n**2], (B, 1))
        return np.hstack([a.reshape(B, -1), e1.reshape(B, -1), e2.reshape(B, -1), tail])

    def initial_x(self, P0: np.ndarray) -> np.ndarray:
        """Starting vectors (B, nx): the contacts, and uniform cone coefficients."""
        B = len(P0)
        phi = np.full((B, self.m * self.k), 1.0 / (self.m * self.k))
        return np.hstack([P0.reshape(B, -1), phi])

    # -------------------------------------------------------------- evaluation
    def evaluate(self, X: np.ndarray, PAR: np.ndarray, jac: bool = True):
        """Objective and constraints ``out = [f, g]`` (B, 1 + ng) and, with ``jac``, their
        Jacobian (B, 1 + ng, nx) at the rows of ``X`` (B, nx) with parameters ``PAR``."""
        P = X[:, : 3 * self.k].reshape(-1, 3)
        w_cov = self.row_normal is not None
        return self._assemble(
            X, PAR, self.gp.predict(P, normalized=True, grad=jac, hess=jac, w_cov=w_cov), jac
        )

    def _assemble(self, X, PAR, pr, jac):
        """:meth:`evaluate` from the GP prediction ``pr`` at the contacts."""
        k, m, mu = self.k, self.m, self.mu_eff
        B = len(X)
        K = B * k
        P = X[:, : 3 * k].reshape(K, 3)
        phi = X[:, 3 * k :].reshape(K, m)
        A = PAR[:, 0 : 3 * k].reshape(K, 3)
        E1 = PAR[:, 3 * k : 6 * k].reshape(K, 3)
        E2 = PAR[:, 6 * k : 9 * k].reshape(K, 3)
        s_thresh, dmin2 = PAR[:, 9 * k], PAR[:, 9 * k + 1]
        w = pr.w
        s = np.sqrt((w * w).sum(1) + NORMAL_EPS**2)
        n = w / s[:, None]  # eq. (11)
        ax = skew(A)
        t1, T1 = rotate_min_jac(A, ax, n, E1, jac)
        t2, T2 = rotate_min_jac(A, ax, n, E2, jac)
        Phi, Cc, Ss = (phi @ self.basis).T
        F = -Phi[:, None] * n + mu * (Cc[:, None] * t1 + Ss[:, None] * t2)  # sum_j phi_ij f_ij
        tau = cross(P, F)
        Pb = P.reshape(B, k, 3)
        centre = Pb.mean(1)
        out = np.empty((B, 1 + self.ng))
        out[:, 0] = (centre * centre).sum(1)  # eq. (14), squared
        out[:, 1 : 1 + k] = pr.d.reshape(B, k)  # eq. (10)
        out[:, 1 + k : 1 + 2 * k] = pr.cov.reshape(B, k) - s_thresh[:, None]  # eq. (12)
        r = 1 + 2 * k
        out[:, r : r + 3] = F.reshape(B, k, 3).sum(1)  # eq. (13)
        out[:, r + 3 : r + 6] = tau.reshape(B, k, 3).sum(1)
        out[:, r + 6] = phi.reshape(B, -1).sum(1) - 1.0
        i, j = self.pairs.T
        diff = Pb[:, i] - Pb[:, j]  # (B, pairs, 3)
        n_pairs = len(self.pairs)
        out[:, r + 7 : r + 7 + n_pairs] = dmin2[:, None] - (diff * diff).sum(2)
        if self.row_normal is not None:  # sigma_theta <= theta_max, squared and times s^2
            S = pr.w_cov
            tv = 0.5 * (np.trace(S, axis1=1, axis2=2) - np.einsum("ki,kij,kj->k", n, S, n))
            out[:, 1 + self.row_normal : 1 + self.row_normal + k] = (
                tv - self.normal_thresh**2 * s * s
            ).reshape(B, k)
        if self.row_wmin is not None:
            out[:, 1 + self.row_wmin : 1 + self.row_wmin + k] = (self.w_min**2 - (w * w).sum(1)).reshape(B, k)
        if not jac:
            return out, None
        # Jacobian
        Jn = np.eye(3) / s[:, None, None] - w[:, :, None] * w[:, None, :] / (s**3)[:, None, None]
        dn_dp = Jn @ pr.hess_d
        dF_dn = -Phi[:, None, None] * np.eye(3) + mu * (Cc[:, None, None] * T1 + Ss[:, None, None] * T2)
        dF_dp = dF_dn @ dn_dp
        dtau_dp = skew(P) @ dF_dp - skew(F)
        edges = -n[:, None, :] + mu * (
            self.cos[None, :, None] * t1[:, None, :] + self.sin[None, :, None] * t2[:, None, :]
        )
        edge_tau = cross(P[:, None, :], edges)  # (K, m, 3)
        J = np.zeros((B, 1 + self.ng, self.nx))
        J[:, 0, : 3 * k] = np.tile(2.0 * centre / k, (1, k))
        rows = 1 + np.arange(k)
        J[:, rows[:, None], self._cols] = w.reshape(B, k, 3)
        J[:, (rows + k)[:, None], self._cols] = pr.grad_cov.reshape(B, k, 3)
        J[:, r : r + 3, : 3 * k] = dF_dp.reshape(B, k, 3, 3).transpose(0, 2, 1, 3).reshape(B, 3, 3 * k)
        J[:, r + 3 : r + 6, : 3 * k] = dtau_dp.reshape(B, k, 3, 3).transpose(0, 2, 1, 3).reshape(B, 3, 3 * k)
        J[:, r : r + 3, 3 * k :] = edges.reshape(B, k * m, 3).transpose(0, 2, 1)
        J[:, r + 3 : r + 6, 3 * k :] = edge_tau.reshape(B, k * m, 3).transpose(0, 2, 1)
        J[:, r + 6, 3 * k :] = 1.0
        prow = r + 7 + np.arange(len(self.pairs))
        J[:, prow[:, None], self._cols[i]] = -2.0 * diff
        J[:, prow[:, None], self._cols[j]] = 2.0 * diff
        Hw = np.einsum("kab,kb->ka", pr.hess_d, w)  # d(|f_w|^2 / 2)/dp
        if self.row_normal is not None:
            dS = pr.grad_w_cov  # (K, 3, 3, 3): [c, b, a] = dSigma_cb / dp_a
            dtv = 0.5 * (np.einsum("kcca->ka", dS) - np.einsum("kc,kcba,kb->ka", n, dS, n))
            dtv -= np.einsum("kc,kcb,kba->ka", n, S, dn_dp)
            rows = 1 + self.row_normal + np.arange(k)
            J[:, rows[:, None], self._cols] = (dtv - 2.0 * self.normal_thresh**2 * Hw).reshape(B, k, 3)
        if self.row_wmin is not None:
            rows = 1 + self.row_wmin + np.arange(k)
            J[:, rows[:, None], self._cols] = (-2.0 * Hw).reshape(B, k, 3)
        return out, J

    # ---------------------------------------------------------------- curvature
    def evaluate_curvature(self, X: np.ndarray, PAR: np.ndarray, step: float = 1e-7):
        """``out`` and ``J`` as :meth:`evaluate`, plus the data for :meth:`lagrangian_hessian`.

        The third array ``D`` (B, 3, 1 + ng, nx) holds forward differences of the Jacobian along
        each coordinate axis, every contact moved at once by ``step``. That is enough because every
        GP-dependent row (f_d, f_cov, the wrench) depends on one contact's ``(p_i, phi_i)`` only:
        three extra evaluations give all of their second derivatives, where plain differences would
        take ``nx``. The shifted points use the GP mean only (no triangular solves), so the rows of
        f_cov in ``D`` are not differences and :meth:`lagrangian_hessian` leaves them out.
        """
        B = len(X)
        out, J = self.evaluate(X, PAR)
        shifted = []
        for j in range(3):
            Xj = X.copy()
            Xj[:, self._cols[:, j]] += step
            shifted.append(Xj)
        Xs = np.vstack(shifted)
        pr = self.gp.predict_mean_derivatives(Xs[:, : 3 * self.k].reshape(-1, 3), normalized=True)
        zero = np.zeros(len(pr.d))
        z33 = np.zeros((len(pr.d), 3, 3))
        pr = GPPrediction(
            pr.d, pr.w, zero, np.zeros_like(pr.w), pr.hess_d, z33, np.zeros((len(pr.d), 3, 3, 3))
        )
        _, Js = self._assemble(Xs, np.tile(PAR, (3, 1)), pr, True)
        D = (Js.reshape(3, B, 1 + self.ng, self.nx) - J[None]) / step
        return out, J, D.transpose(1, 0, 2, 3)

    def lagrangian_hessian(self, D: np.ndarray, lam_g: np.ndarray) -> np.ndarray:
        """Hessian (B, nx, nx) of ``f + lam_g . g`` from the differences ``D`` of
        :meth:`evaluate_curvature` and multipliers ``lam_g`` (B, ng).

        The rows of f_d (eq. 10) and of the wrench (eq. 13) contribute one block per contact
        (``p_i``-``p_i``, ``p_i``-``phi_i``; they are linear in ``phi``); the objective (eq. 14,
        squared) and the distance rows are quadratic in the contacts and are added exactly. The
        curvature of f_cov (eq. 12) is left out: it would take three triangular solves per contact,
        and it only weighs where the variance bound is active with a sizeable multiplier (there
        the Newton steps converge linearly rather than quadratically). So is that of the rows of
        the normal cap and of ``w_min`` (their rows in ``D`` are not differences).
        """
        k, m = self.k, self.m
        B = len(D)
        rows = np.r_[np.arange(k), 2 * k + np.arange(6)]  # f_d and the wrench: separable by contact
        G = np.einsum("bjrv,br->bjv", D[:, :, 1 + rows], lam_g[:, rows])  # (B, 3, nx)
        P = self._cols  # (k, 3) columns of p_i
        Q = 3 * k + m * np.arange(k)[:, None] + np.arange(m)[None, :]  # (k, m) columns of phi_i
        H = np.zeros((B, self.nx, self.nx))
        Hpp = G[:, :, P].transpose(0, 2, 3, 1)  # [b, i, a, j] = d(dL/dp_ia)/dp_ij
        H[:, P[:, :, None], P[:, None, :]] = 0.5 * (Hpp + Hpp.transpose(0, 1, 3, 2))
        Hqp = G[:, :, Q].transpose(0, 2, 3, 1)  # [b, i, l, j] = d(dL/dphi_il)/dp_ij
        H[:, Q[:, :, None], P[:, None, :]] = Hqp
        H[:, P[:, :, None], Q[:, None, :]] = Hqp.transpose(0, 1, 3, 2)
        # exact quadratic terms, as a (k, k) pattern times the 3x3 identity
        C = np.full((B, k, k), 2.0 / k**2)  # eq. (14), squared
        i, j = self.pairs.T
        lp = lam_g[:, 2 * k + 7 : 2 * k + 7 + len(self.pairs)]  # rows d_min^2 - ||p_i - p_j||^2
        np.add.at(C, (slice(None), i, i), -2.0 * lp)
        np.add.at(C, (slice(None), j, j), -2.0 * lp)
        np.add.at(C, (slice(None), i, j), 2.0 * lp)
        np.add.at(C, (slice(None), j, i), 2.0 * lp)
        H[:, : 3 * k, : 3 * k] += (C[:, :, None, :, None] * np.eye(3)[None, None, :, None, :]).reshape(
            B, 3 * k, 3 * k
        )
        return H

    def normals(self, X: np.ndarray) -> np.ndarray:
        """Unit outward normals f_w / ||f_w|| (B, k, 3) at the contacts of ``X``."""
        P = X[:, : 3 * self.k].reshape(-1, 3)
        w = self.gp.predict(P, normalized=True, cov=False).w
        return (w / np.linalg.norm(w, axis=1, keepdims=True)).reshape(len(X), self.k, 3)

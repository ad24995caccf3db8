"""The batched GP prediction as it was before the inverse-factor path (commit 77ffd3e), kept to
time the new one against in the same run: a blocked triangular solve with ``L`` (dgemm panels and
small dtrsm diagonal blocks) and the per-pair arrays query-major, (m, n).

Only the f_d + f_w + f_cov path is kept (the benchmark's query). :func:`use_before` makes a
fitted :class:`~gpgrasp.shape.gpis.GPIS` instance predict with it, through the same chunking and
threads of :meth:`GPIS.predict`.
"""

from __future__ import annotations

import types

import numpy as np
from scipy.linalg.blas import dgemm as _dgemm
from scipy.linalg.blas import dtrsm as _dtrsm

_BLOCK = 48  # columns of L per block of the blocked triangular solve (best of 16..128 on N ~ 300)


class BlockedFactor:
    """Triangular solves with the lower Cholesky factor ``L`` (N, N) against many right-hand sides
    at once, as a blocked right-side dtrsm. Right-hand sides are the rows of a Fortran-ordered
    ``V`` (r, N), solved in place."""

    def __init__(self, L: np.ndarray, block: int = _BLOCK):
        N = len(L)
        self.cuts = [(j0, min(j0 + block, N)) for j0 in range(0, N, block)]
        self.diag = [np.asfortranarray(L[j0:j1, j0:j1]) for j0, j1 in self.cuts]
        self.left = [np.asfortranarray(L[j0:j1, :j0]) for j0, j1 in self.cuts]  # L[J, :J]

    def forward(self, V: np.ndarray) -> np.ndarray:
        """``V <- V L^-T`` (each row v of V becomes ``L^-1 v``)."""
        for (j0, j1), Ljj, Lj in zip(self.cuts, self.diag, self.left, strict=True):
            Vj = V[:, j0:j1]
            if j0:
                _dgemm(-1.0, V[:, :j0], Lj, 1.0, Vj, trans_b=1, overwrite_c=1)
            _dtrsm(1.0, Ljj, Vj, side=1, lower=1, trans_a=1, overwrite_b=1)
        return V


def _predict_chunk_before(self, x, want_cov, want_grad, want_wcov=False) -> dict:
    """f_d, f_w and f_cov for one chunk, as before (no ``grad_cov`` or ``w_cov``)."""
    if want_grad or want_wcov:
        raise ValueError("the kept implementation predicts f_d, f_w and f_cov only")
    X, ns, psi = self.X_, self.n_surface_, self.psi_
    n = len(X)
    N = n + 3 * ns
    Xs = X[:ns]
    a_d = self.alpha_[:n]
    A = self.alpha_[n:].reshape(ns, 3)
    m = len(x)
    buf = np.empty((N, 1, m)) if want_cov else None
    sq = x @ X.T
    sq *= -2.0
    sq += (x * x).sum(1)[:, None]
    sq += (X * X).sum(1)[None, :]
    np.maximum(sq, 0.0, out=sq)
    rho = np.sqrt(sq)
    c6 = rho - psi
    c6 *= 6.0
    kv = buf[:n, 0, :].T if want_cov else np.empty((m, n))
    np.multiply(rho, 2.0, out=kv)
    kv -= 3.0 * psi
    kv *= sq
    kv += psi**3
    d = kv @ a_d
    Cd = c6 * a_d
    w = x * Cd.sum(1)[:, None] - Cd @ X
    c6s, rhos = c6[:, :ns], rho[:, :ns]
    ra = x @ A.T
    ra -= (Xs * A).sum(1)[None, :]
    d -= np.einsum("ij,ij->i", c6s, ra)
    inv_rho = np.divide(6.0, rhos, out=np.zeros_like(rhos), where=rhos > 1e-12)
    e = ra * inv_rho
    w -= c6s @ A + x * e.sum(1)[:, None] - e @ Xs
    out = {"d": d, "w": w}
    if not want_cov:
        return out
    G = buf[n:, 0, :].reshape(ns, 3, m)
    np.subtract(Xs[:, :, None], x.T[None, :, :], out=G)
    G *= c6s.T[:, None, :]
    perm, _ = self._order()
    if perm is not None:
        buf = buf[perm]
    V = buf.reshape(N, m).T
    self._before_factor.forward(V)
    v0 = buf[:, 0, :]
    out["cov"] = psi**3 - np.einsum("ji,ji->i", v0, v0)
    return out


def use_before(gp):
    """Make ``gp`` (fitted) predict with the kept implementation; returns ``gp``."""
    gp._before_factor = BlockedFactor(gp.L_)
    gp._predict_chunk = types.MethodType(_predict_chunk_before, gp)
    return gp

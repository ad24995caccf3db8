"""The GP's terms of the synthesis NLP, values with their exact derivatives, in NumPy.

Every term is a function of points of the GP's normalized frame whose value at point i depends
on point i alone, so its Jacobian is block diagonal and is returned as blocks ``(P, o, 3)``:

* :func:`pad_terms`: at the contact pads, ``[f_d, f_w (3), f_cov]`` (eqs. 7-8) and the blocks
  ``[f_w; Hessian of f_d; grad f_cov]``, from :meth:`GPIS.predict` (``hess=True``), the same
  evaluation the contact planner's NLP (:mod:`gpgrasp.planning.nlp`) uses;
* :func:`clearance_terms`: f_d itself at points of the hand's links and its gradient f_w (the GP
  mean is smooth, C2 with the thin-plate kernel; near the surface f_d is the signed distance in
  normalized units, as the GP is trained on unit normals);
* :func:`normal_uncertainty_terms`: the normal's angular variance (the square of
  ``GPPrediction.normal_std``) and its gradient, from the posterior covariance of grad f_d.

:class:`~gpgrasp.synthesis.problem.HandGraspNLP` chains these blocks with the CasADi Jacobians of
the hand's kinematics.
"""

from __future__ import annotations

import numpy as np

__all__ = ["clearance_terms", "normal_uncertainty_terms", "pad_terms"]


def pad_terms(gp, X_n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``[f_d, f_w, f_cov]`` (P, 5) at ``X_n`` (P, 3) and their Jacobian blocks (P, 5, 3)."""
    pr = gp.predict(X_n, normalized=True, hess=True)
    vals = np.column_stack([pr.d, pr.w, pr.cov])
    jac = np.concatenate([pr.w[:, None, :], pr.hess_d, pr.grad_cov[:, None, :]], axis=1)
    return vals, jac


def clearance_terms(gp, X_n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """f_d (P,) at ``X_n`` (P, 3) and its gradient f_w (P, 3)."""
    pr = gp.predict(X_n, normalized=True, cov=False)
    return pr.d, pr.w


def normal_uncertainty_terms(gp, X_n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The normal's angular variance ``nu = tr(P Sigma P) / (2 |w|^2)`` (P,) at ``X_n`` (rad^2,
    the square of :attr:`GPPrediction.normal_std`) and its gradient (P, 3).

    ``Sigma`` is the posterior covariance of grad f_d (``GPIS.predict(..., w_cov=True)``), ``w``
    its mean, ``P = I - n n^T``: with ``a = tr Sigma``, ``b = w^T Sigma w``, ``c = |w|^2``,
    ``nu = (a - b / c) / (2 c)``; the derivatives come from ``grad_w_cov`` and ``hess_d``.
    """
    pr = gp.predict(X_n, normalized=True, hess=True, w_cov=True)
    w, S, dS, H = pr.w, pr.w_cov, pr.grad_w_cov, pr.hess_d  # dS[i, c, b, a] = dS_cb / dx_a
    a = np.trace(S, axis1=1, axis2=2)
    Sw = np.einsum("icb,ib->ic", S, w)
    b = np.einsum("ic,ic->i", w, Sw)
    c = np.maximum(np.einsum("ic,ic->i", w, w), 1e-300)
    da = np.einsum("icca->ia", dS)
    # db/dx_a = w^T dS_a w + 2 (S w)^T dw/dx_a, dw/dx_a = H[:, :, a]
    db = np.einsum("ic,icba,ib->ia", w, dS, w) + 2.0 * np.einsum("ic,ica->ia", Sw, H)
    dc = 2.0 * np.einsum("ic,ica->ia", w, H)
    t = a - b / c
    dt = da - db / c[:, None] + (b / c**2)[:, None] * dc
    nu = 0.5 * t / c
    dnu = 0.5 * (dt / c[:, None] - (t / c**2)[:, None] * dc)
    return nu, dnu

"""The GP's terms of the synthesis NLP, values with their exact derivatives, in NumPy.

Every term is a function of points of the GP's normalized frame whose value at point i depends
on point i alone, so its Jacobian is block diagonal and is returned as blocks ``(P, o, 3)``:

* :func:`pad_terms`: at the contact pads, ``[f_d, f_w (3), f_cov]`` (eqs. 7-8) and the blocks
  ``[f_w; Hessian of f_d; grad f_cov]``, from :meth:`GPIS.predict` (``hess=True``), the same
  evaluation the contact planner's NLP (:mod:`gpgrasp.planning.nlp`) uses;
* :func:`clearance_terms`: f_d itself at points of the hand's links and its gradient f_w (the GP
  mean is smooth, C2 with the thin-plate kernel; near the surface f_d is the signed distance in
  normalized units, as the GP is trained on unit normals);
* :func:`normal_uncertainty_terms`: the hook for the normal's angular uncertainty (branch
  ``normals``): None, a no-op, until the GPIS provides ``predict_normal_uncertainty``.

:class:`~gpgrasp.synthesis.problem.HandGraspNLP` chains these blocks with the CasADi Jacobians of
the hand's kinematics.
"""

from __future__ import annotations

import numpy as np

__all__ = ["clearance_terms", "has_normal_uncertainty", "normal_uncertainty_terms", "pad_terms"]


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


def has_normal_uncertainty(gp) -> bool:
    """True once the GPIS offers the normal's angular uncertainty (branch ``normals``)."""
    return callable(getattr(gp, "predict_normal_uncertainty", None))


def normal_uncertainty_terms(gp, X_n: np.ndarray):
    """The normal's angular standard deviation (P,) at ``X_n`` and its gradient (P, 3), or None.

    The hook for branch ``normals``: once the GPIS offers ``predict_normal_uncertainty(x,
    normalized=True, grad=True) -> (values (P,), gradients (P, 3))`` (from the posterior covariance
    of grad f_d), the synthesis bounds it by ``SynthesisOptions.max_normal_std_deg``; until then
    this is None and nothing changes.
    """
    if not has_normal_uncertainty(gp):
        return None
    v, g = gp.predict_normal_uncertainty(X_n, normalized=True, grad=True)
    return np.asarray(v, dtype=np.float64).reshape(-1), np.asarray(g, dtype=np.float64).reshape(-1, 3)

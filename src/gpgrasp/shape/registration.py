"""Where the object is, from touch: the offset of the GP's surface that the touched points say.

The robot plans on a GP fitted in its object frame, at the nominal pose. A touch that lands off
the model's surface says one of two things: the shape is wrong there, or the whole object stands
elsewhere than the robot thinks (its pose error, or a model built from a view that was itself
off). :meth:`GPIS.update <gpgrasp.shape.gpis.GPIS.update>` alone reads every touch as shape, and
a rigid offset of 1-2 cm then bends the updated surface around the touches (the re-planned grasp
lands on a fold). :func:`locate` reads the touches as an offset first: the translation ``t`` of the
whole model (``f'(x) = f_d(x - t)``, :meth:`GPIS.translate <gpgrasp.shape.gpis.GPIS.translate>`)
that best puts the touched points on its surface, under a Gaussian prior on ``t``:

    min_t  sum_i r_i(t)^2 / s_i^2 + |t|^2 / sigma_p^2,
    r_i(t) = f_d(p_i - t) / |grad f_d(p_i - t)|                  (metres, a first-order distance)
    s_i^2  = sigma_touch^2 + f_cov(p_i) / |grad f_d(p_i)|^2       (the touch's noise and the model's)

``sigma_p`` is the robot's prior on where the object stands; ``s_i`` weighs each touch by how well
the model knows its surface there: a touch where the GP is unsure is explained by the shape (the
update that follows takes it), one where the GP is sure moves the pose. Gauss-Newton with
``dr_i/dt = -n_i`` (the unit GP normal at ``p_i - t``; the derivative of the normalization is
left out), so each step solves ``(sum n_i n_i^T / s_i^2 + I / sigma_p^2) dt = ...`` and the offset
along a direction no touch's normal sees stays at its prior mean, 0. The posterior covariance is
that matrix's inverse. Free-space observations are not used here (they bound the surface from
one side only); the update takes them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validation import as_points, check_int, check_positive

__all__ = ["TouchOffset", "locate"]


@dataclass(frozen=True)
class TouchOffset:
    """What :func:`locate` found: ``offset_m`` (3,) the MAP translation of the model, ``cov_m2``
    (3, 3) its posterior covariance, the touches' RMS distance to the model's surface before and
    after the offset (``rms_before_m``, ``rms_after_m``), and the Gauss-Newton ``iterations``."""

    offset_m: np.ndarray
    cov_m2: np.ndarray
    rms_before_m: float
    rms_after_m: float
    iterations: int

    def to_dict(self) -> dict:
        return {
            "offset_m": [float(v) for v in self.offset_m],
            "std_m": [float(v) for v in np.sqrt(np.diag(self.cov_m2))],
            "rms_before_m": self.rms_before_m,
            "rms_after_m": self.rms_after_m,
            "iterations": self.iterations,
        }


def _distances(gp, P, cov: bool = False):
    """First-order signed distances (m,) in metres of ``P`` (metres) to the GP's surface, the unit
    GP normals (m, 3) there and (with ``cov``; else None) the model's own distance variance (m,)
    m^2 there."""
    pr = gp.predict(P, cov=cov)
    g = np.maximum(np.linalg.norm(pr.w, axis=1), 1e-9)
    r = pr.d / g * gp.scale_
    model_var = np.maximum(pr.cov, 0.0) / g**2 * gp.scale_**2 if cov else None
    return r, pr.w / g[:, None], model_var


def locate(gp, points_m, *, prior_sigma_m: float, touch_sigma_m: float = 0.001, iterations: int = 10,
           tol_m: float = 1e-5) -> TouchOffset:  # fmt: skip
    """The translation of ``gp``'s surface that puts the touched ``points_m`` (k, 3), metres in its
    input frame, on it (see the module): a MAP estimate under the prior ``N(0, prior_sigma_m^2
    I)``, each touch with its noise ``touch_sigma_m`` and the model's variance at it."""
    gp.check_fitted()
    P = as_points("points_m", points_m, min_count=1)
    prior = check_positive("prior_sigma_m", prior_sigma_m)
    touch = check_positive("touch_sigma_m", touch_sigma_m)
    iterations = check_int("iterations", iterations, minimum=1)
    tol = check_positive("tol_m", tol_m)
    r0, _, model_var = _distances(gp, P, cov=True)
    w = 1.0 / (touch**2 + model_var)  # the weights stay those of the unshifted model's variance
    t = np.zeros(3)
    H = np.eye(3) / prior**2
    done = 0
    while done < iterations:
        r, n, _ = _distances(gp, P - t)
        H = (n * w[:, None]).T @ n + np.eye(3) / prior**2
        step = np.linalg.solve(H, (n * (w * r)[:, None]).sum(axis=0) - t / prior**2)
        t, done = t + step, done + 1
        if np.linalg.norm(step) < tol:
            break
    r1 = _distances(gp, P - t)[0]
    return TouchOffset(
        offset_m=t,
        cov_m2=np.linalg.inv(H),
        rms_before_m=float(np.sqrt(np.mean(r0**2))),
        rms_after_m=float(np.sqrt(np.mean(r1**2))),
        iterations=done,
    )

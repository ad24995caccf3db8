"""Grasp mechanics: linearized friction cones, primitive contact wrenches, form closure, quality.

Conventions (used by the planner too):

* ``normals`` are the object's *outward* unit surface normals at the contacts; a fingertip pushes
  along ``-n``. The j-th edge of contact i's linearized cone (m edges, friction coefficient mu) is
  ``f_ij = -n_i + mu (cos(theta_j) t1_i + sin(theta_j) t2_i)``, ``theta_j = 2 pi j / m``, with
  ``(t1_i, t2_i)`` an orthonormal basis of the tangent plane.
* The primitive wrench of eq. (13) is ``w_ij = [f_ij, (p_i - c) x f_ij / rho]``: torque about the
  object origin ``c`` divided by a characteristic length ``rho``. gpgrasp takes ``rho`` to be the
  radius of the object's cloud (its largest distance from the centroid, the GP's normalization
  scale), so in the GP's normalized frame the torque is simply ``p x f``.
* Frictional form closure (eq. 13): the origin lies strictly inside the convex hull of all ``w_ij``.
* Robust closure under normal error: the m-edge cone of coefficient ``mu_eff =``
  :func:`narrowed_mu` ``(mu, delta, m)`` about a normal ``n'`` lies inside the m-edge cone of
  coefficient mu about every normal within ``delta`` of ``n'`` (whatever either cone's tangent
  basis), so form closure with the narrowed cones about the model's normals implies form closure
  with the true cones for any true normals within ``delta_i`` of them, at the same contact points.
* The Ferrari-Canny epsilon (Q1): the radius of the largest ball about the origin inside that hull.
* The paper's objective, eq. (14), reported as the quality ``Q = || (1/k) sum_i p_i ||`` (in cm in
  Table 4): the distance of the contacts' centre from the object origin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, QhullError

from .._validation import as_points, as_unit_vectors, check_finite_array, check_int, check_positive

__all__ = [
    "ClosureTest",
    "contact_centre_distance",
    "epsilon_quality",
    "form_closure",
    "friction_cone_edges",
    "max_margin",
    "narrowed_mu",
    "primitive_wrenches",
    "tangent_basis",
]


def tangent_basis(normals: np.ndarray, reference: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Orthonormal tangent vectors ``(t1, t2)`` (each (k, 3)) for unit ``normals`` (k, 3).

    With ``reference`` (k, 3 unit vectors) the basis is the image of a fixed basis
    ``(e1, e2) ⟂ reference`` under the smallest rotation that takes ``reference`` to the normal; it
    is smooth in the normal everywhere but at ``-reference``. That is the basis the planner uses.
    Without it, the reference is the coordinate axis least aligned with each normal.
    """
    n = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    if reference is None:
        reference = np.eye(3)[np.argmin(np.abs(n), axis=1)]
        reference = reference - np.einsum("ij,ij->i", reference, n)[:, None] * n
        reference /= np.linalg.norm(reference, axis=1, keepdims=True)
        t1 = reference
        t2 = np.cross(n, t1)
        return t1, t2
    a = np.asarray(reference, dtype=np.float64).reshape(-1, 3)
    e1, e2 = reference_frame(a)
    return rotate_min(a, n, e1), rotate_min(a, n, e2)


def reference_frame(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A fixed orthonormal pair ``(e1, e2)`` perpendicular to each unit row of ``a``."""
    pick = np.eye(3)[np.argmin(np.abs(a), axis=1)]
    e1 = pick - np.einsum("ij,ij->i", pick, a)[:, None] * a
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    return e1, np.cross(a, e1)


def rotate_min(a: np.ndarray, n: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Apply to ``v`` the smallest rotation taking unit ``a`` to unit ``n`` (row-wise).

    ``R = I + [u]x + [u]x^2 / (1 + c)`` with ``u = a x n`` and ``c = a . n`` (Rodrigues).
    """
    u = np.cross(a, n)
    c = np.einsum("ij,ij->i", a, n)[:, None]
    uv = np.cross(u, v)
    return v + uv + np.cross(u, uv) / (1.0 + c)


def max_margin(mu: float = 0.8, m: int = 8) -> float:
    """The largest angular margin (radians, exclusive) that :func:`narrowed_mu` accepts:
    ``atan(mu cos(pi / m))``, the half-angle of the circular cone inscribed in the m-edge cone."""
    check_positive("mu", mu)
    m = check_int("m", m, minimum=3)
    return math.atan(mu * math.cos(math.pi / m))


def narrowed_mu(mu: float, margin, m: int = 8, *, name: str = "margin"):
    """The friction coefficient of the narrowed cone that is robust to ``margin`` of normal error.

    The m-edge cone of coefficient ``mu_eff`` about a unit normal ``n'`` lies inside the m-edge cone
    of coefficient ``mu`` about any unit normal ``n`` with ``angle(n, n') <= margin``, for any
    tangent bases of the two: its rays lie within ``atan(mu_eff)`` of ``n'``, so within
    ``atan(mu_eff) + margin`` of ``n``, and the m-edge cone about ``n`` contains the circular cone
    of half-angle ``atan(mu cos(pi / m))`` (its cross-section's inscribed circle). Hence

        mu_eff = tan(atan(mu cos(pi / m)) - margin)   for margin > 0,   mu  for margin = 0

    (margin 0 trusts the model's normals and tangent bases as they are: the paper's cones).

    Parameters
    ----------
    mu : float
        The true friction coefficient.
    margin : float or array
        Angular margin(s), radians, each in ``[0, max_margin(mu, m))``.
    m : int
        Edges of the linearized cones.
    name : str
        The name a ``ValueError`` gives a bad margin (a flag's, say).
    """
    limit = max_margin(mu, m)
    d = np.asarray(margin, dtype=np.float64)
    check_finite_array(name, d)
    if (d < 0).any() or (d >= limit).any():
        bad = d.ravel()[np.argmax(((d < 0) | (d >= limit)).ravel())]
        raise ValueError(
            f"{name} must be in [0, {math.degrees(limit):.4g}) degrees (atan(mu cos(pi/m)) for mu {mu:g}, "
            f"m {m}), got {math.degrees(bad):.6g} degrees"
        )
    out = np.where(d > 0, np.tan(limit - d), float(mu))
    return float(out) if out.ndim == 0 else out


def friction_cone_edges(
    normals,
    mu=0.8,
    m: int = 8,
    tangents: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Edges ``f_ij`` (k, m, 3) of the linearized friction cones at unit outward ``normals``;
    ``mu`` is one coefficient or one per contact (k,)."""
    n = as_unit_vectors("normals", normals)
    mu = _cone_mu(mu, len(n))
    m = check_int("m", m, minimum=3)
    t1, t2 = tangents if tangents is not None else tangent_basis(n)
    theta = 2.0 * np.pi * np.arange(m) / m
    return -n[:, None, :] + mu[:, None, None] * (
        np.cos(theta)[None, :, None] * t1[:, None, :] + np.sin(theta)[None, :, None] * t2[:, None, :]
    )


def _cone_mu(mu, k: int) -> np.ndarray:
    """``mu`` as one positive coefficient per contact (k,)."""
    a = np.asarray(mu, dtype=np.float64)
    if a.ndim == 0:
        return np.full(k, check_positive("mu", float(a)))
    if a.shape != (k,):
        raise ValueError(f"mu must be a number or one per contact ({k},), got shape {a.shape}")
    for v in a:
        check_positive("mu", v)
    return a


def primitive_wrenches(
    points,
    normals,
    mu=0.8,
    m: int = 8,
    *,
    origin=(0.0, 0.0, 0.0),
    length: float = 1.0,
    tangents: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Primitive contact wrenches ``w_ij`` of eq. (13), shape (k * m, 6).

    Parameters
    ----------
    points, normals : arrays (k, 3)
        Contact points and unit outward normals.
    mu, m : float or array (k,), int
        Friction coefficient (one, or one per contact) and number of cone edges.
    origin, length : array (3,), float
        Torques are taken about ``origin`` and divided by ``length`` (the characteristic length).
    tangents : pair of (k, 3) arrays, optional
        The tangent basis of each cone (see :func:`tangent_basis`).
    """
    P = as_points("points", points)
    check_positive("length", length)
    F = friction_cone_edges(normals, mu, m, tangents)
    if len(F) != len(P):
        raise ValueError(f"points and normals differ in length: {len(P)} and {len(F)}")
    r = (P - np.asarray(origin, dtype=np.float64)) / float(length)
    tau = np.cross(r[:, None, :], F)
    return np.concatenate([F, tau], axis=2).reshape(-1, 6)


@dataclass(frozen=True)
class ClosureTest:
    """The form-closure LP's verdict: ``margin`` is the largest t with every phi >= t (phi summing
    to one and balancing the wrenches); closure needs ``margin > 0`` and wrenches of full rank."""

    closure: bool
    margin: float
    rank: int


def form_closure(W: np.ndarray, *, tol: float = 1e-9) -> ClosureTest:
    """Frictional form closure (eq. 13) of the primitive wrenches ``W`` (n, d), by a linear program.

    maximize t  subject to  sum_i phi_i w_i = 0,  sum_i phi_i = 1,  phi_i >= t.
    The origin is strictly inside the convex hull iff t* > 0 and the w_i span R^d.
    """
    W = np.asarray(W, dtype=np.float64)
    n, d = W.shape
    rank = int(np.linalg.matrix_rank(W, tol=1e-9 * max(1.0, np.abs(W).max())))
    # variables (phi_1..phi_n, t); linprog minimizes, so minimize -t
    c = np.zeros(n + 1)
    c[-1] = -1.0
    A_eq = np.zeros((d + 1, n + 1))
    A_eq[:d, :n] = W.T
    A_eq[d, :n] = 1.0
    b_eq = np.zeros(d + 1)
    b_eq[d] = 1.0
    A_ub = np.hstack([-np.eye(n), np.ones((n, 1))])  # t - phi_i <= 0
    b_ub = np.zeros(n)
    bounds = [(0.0, None)] * n + [(None, 1.0)]
    res = linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=b_eq, bounds=bounds, method="highs")
    margin = float(res.x[-1]) if res.status == 0 else 0.0
    return ClosureTest(closure=bool(margin > tol and rank == d), margin=max(margin, 0.0), rank=rank)


def epsilon_quality(W: np.ndarray) -> float:
    """Ferrari-Canny epsilon (Q1) of the primitive wrenches ``W`` (n, d): the distance from the
    origin to the nearest facet of their convex hull, 0 when the origin is not strictly inside."""
    W = np.asarray(W, dtype=np.float64)
    try:
        hull = ConvexHull(W)
    except QhullError:  # the wrenches span less than R^d: no interior at all
        return 0.0
    # facets: normal . x + offset <= 0 inside; distance of the origin is -offset (unit normals)
    dist = -hull.equations[:, -1]
    return float(max(dist.min(), 0.0))


def contact_centre_distance(points) -> float:
    """The paper's quality of eq. (14): distance of the contacts' mean from the origin."""
    P = as_points("points", points)
    return float(np.linalg.norm(P.mean(axis=0)))

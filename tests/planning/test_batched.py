"""The batched interior-point solver (gpgrasp.planning.batched) against IPOPT on sphere models."""

import numpy as np
import pytest

from gpgrasp.objects import load_object
from gpgrasp.planning.batched import STATUS, BatchOptions, solve_batched
from gpgrasp.planning.nlp import GraspNLP
from gpgrasp.planning.problem import IPOPT_DEFAULTS, IpoptSolver
from gpgrasp.planning.wrenches import form_closure, primitive_wrenches, rotate_min
from gpgrasp.sensing import sample_surface
from gpgrasp.shape.gpis import GPIS
from gpgrasp.shape.modeling import ViewSpec, model_from_mesh


def paper_starts(nlp, n, rng, s_thresh=0.03):
    """The paper's starts: each contact uniform in the ball of radius 0.1 (normalized frame)."""
    v = rng.normal(size=(n, nlp.k, 3))
    v /= np.linalg.norm(v, axis=2, keepdims=True)
    P0 = v * 0.1 * rng.random((n, nlp.k, 1)) ** (1.0 / 3.0)
    return nlp.initial_x(P0), nlp.parameters(P0, s_thresh)


def in_form_closure(nlp, x, par):
    k, m = nlp.k, nlp.m
    P = x[: 3 * k].reshape(k, 3)
    n = nlp.normals(x[None])[0]
    a, e1, e2 = (par[i * 3 * k : (i + 1) * 3 * k].reshape(k, 3) for i in range(3))
    W = primitive_wrenches(P, n, nlp.mu, m, tangents=(rotate_min(a, n, e1), rotate_min(a, n, e2)))
    return form_closure(W).closure


def violation(nlp, x, par):
    g = nlp.evaluate(x[None], par[None], jac=False)[0][0, 1:]
    return max(np.abs(g[nlp.eq]).max(), np.maximum(g[~nlp.eq], 0.0).max())


@pytest.fixture(scope="module")
def full_sphere():
    """Seen all round: the optimum of eq. (14) is 0 (contacts whose centroid is the centre)."""
    cloud = sample_surface(load_object("sphere").mesh, 60, np.random.default_rng(0))
    nlp = GraspNLP(GPIS().fit(cloud.points, cloud.normals))
    X0, PAR = paper_starts(nlp, 6, np.random.default_rng(1))
    # 200 iterations, not the default 100: the claim is where the batch ends, not how soon, and the
    # count moves with the machine's floating point (one start took 145 on an AMD EPYC, under 100
    # on the machine the test was written on)
    return nlp, X0, PAR, solve_batched(nlp, X0, PAR, BatchOptions(max_iter=200))


@pytest.fixture(scope="module")
def partial_sphere():
    """Seen from one side: the variance bound is active and the multipliers are not zero."""
    mesh, rng = load_object("sphere").mesh, np.random.default_rng(0)
    res = model_from_mesh(mesh, ViewSpec(view="partial"), points=300, rng=rng, evaluate=False)
    nlp = GraspNLP(res.gp)
    X0, PAR = paper_starts(nlp, 8, np.random.default_rng(1))
    return nlp, X0, PAR, solve_batched(nlp, X0, PAR)


def test_converges_to_the_known_optimum_like_ipopt(full_sphere):
    nlp, X0, PAR, res = full_sphere
    assert res.converged.all(), [STATUS[s] for s in res.status]
    ipopt = IpoptSolver(nlp)
    for i in range(len(X0)):
        x = res.x[i]
        f = nlp.evaluate(x[None], PAR[i : i + 1], jac=False)[0][0, 0]
        ref = ipopt.solve(X0[i], PAR[i])
        assert ref.success
        assert f < 1e-6 and ref.objective < 1e-6  # both at the optimum, 0
        assert violation(nlp, x, PAR[i]) <= 1e-5
        assert np.abs(nlp.gp.predict(x[:9].reshape(3, 3), normalized=True).d).max() <= 1e-5
        assert in_form_closure(nlp, x, PAR[i])
        assert np.all(x >= nlp.lbx) and np.all(x <= nlp.ubx)


def test_ipopt_accepts_the_result_and_its_multipliers(partial_sphere):
    """Warm-started from the result, IPOPT stops at once and where the batch stopped."""
    nlp, _, PAR, res = partial_sphere
    assert res.converged.sum() >= 7
    warm = IpoptSolver(nlp, warm=True)
    for i in np.flatnonzero(res.converged):
        r = warm.solve(res.x[i], PAR[i], res.lam_g[i], res.lam_x[i])
        assert r.success and r.iterations <= 2, (i, r.status, r.iterations)
        assert np.abs(r.x - res.x[i]).max() <= 1e-4
        assert violation(nlp, res.x[i], PAR[i]) <= IPOPT_DEFAULTS["constr_viol_tol"]


def test_multipliers_have_casadi_signs(partial_sphere):
    """grad f + J' lam_g + lam_x = 0, lam_g >= 0 on the inequalities, lam_x < 0 at lower bounds."""
    nlp, _, PAR, res = partial_sphere
    c = np.flatnonzero(res.converged)
    _, J = nlp.evaluate(res.x[c], PAR[c])
    stat = J[:, 0] + np.einsum("bri,br->bi", J[:, 1:], res.lam_g[c]) + res.lam_x[c]
    assert np.abs(stat).max() <= IPOPT_DEFAULTS["dual_inf_tol"]
    assert res.lam_g[c][:, ~nlp.eq].min() >= -1e-8
    assert np.abs(res.lam_g[c][:, ~nlp.eq]).max() > 1e-3  # an active variance bound: not vacuous
    at_lower = res.x[c] - nlp.lbx < 1e-4
    assert at_lower.any()
    assert res.lam_x[c][at_lower].max() < 0.0
    flipped = J[:, 0] - np.einsum("bri,br->bi", J[:, 1:], res.lam_g[c]) - res.lam_x[c]
    assert np.abs(flipped).max() > 10 * np.abs(stat).max()


def test_starts_do_not_influence_each_other(partial_sphere):
    """A start's result is the same alone, in a smaller batch, or in another order."""
    nlp, X0, PAR, res = partial_sphere
    for idx in ([3], [5, 0, 2], [7, 6, 5, 4, 3, 2, 1]):
        sub = solve_batched(nlp, X0[idx], PAR[idx])
        np.testing.assert_array_equal(sub.iterations, res.iterations[idx])
        np.testing.assert_array_equal(sub.status, res.status[idx])
        for name in ("x", "lam_g", "lam_x"):
            np.testing.assert_allclose(getattr(sub, name), getattr(res, name)[idx], rtol=0, atol=1e-10)


def test_an_infeasible_problem_is_reported_not_converged(partial_sphere):
    """S_thresh below the model's least variance: no start may be reported converged."""
    nlp, X0, _, _ = partial_sphere
    gp = nlp.gp
    floor = gp.predict(gp.X_, normalized=True).cov.min()
    P0 = X0[:4, : 3 * nlp.k].reshape(4, nlp.k, 3)
    PAR = nlp.parameters(P0, 0.01 * floor)
    res = solve_batched(nlp, nlp.initial_x(P0), PAR, BatchOptions(max_iter=60))
    assert not res.converged.any()
    assert set(res.status.tolist()) <= {STATUS.index("infeasible"), STATUS.index("max_iter")}
    assert (res.constr_viol > 1e-5).all()


def test_exact_hessian_variant_converges(partial_sphere):
    nlp, X0, PAR, _ = partial_sphere
    res = solve_batched(nlp, X0[:4], PAR[:4], BatchOptions(hessian="exact", mu_strategy="monotone"))
    assert res.converged.sum() >= 3
    warm = IpoptSolver(nlp, warm=True)
    for i in np.flatnonzero(res.converged):
        assert warm.solve(res.x[i], PAR[i], res.lam_g[i], res.lam_x[i]).iterations <= 3


def test_lagrangian_hessian_matches_differences(partial_sphere, rng):
    """GraspNLP.lagrangian_hessian against central differences of the Lagrangian's gradient,
    f_cov's curvature aside (it leaves that out)."""
    nlp, _, PAR, res = partial_sphere
    X = res.x[:3] + 1e-3 * rng.standard_normal((3, nlp.nx))
    lam = rng.standard_normal((3, nlp.ng))
    lam[:, nlp.k : 2 * nlp.k] = 0.0
    _, _, D = nlp.evaluate_curvature(X, PAR[:3])
    H = nlp.lagrangian_hessian(D, lam)

    def grad(Xs):
        _, J = nlp.evaluate(Xs, PAR[:3])
        return J[:, 0] + np.einsum("bri,br->bi", J[:, 1:], lam)

    h = 1e-6
    ref = np.stack([(grad(X + h * e) - grad(X - h * e)) / (2 * h) for e in np.eye(nlp.nx)], axis=2)
    np.testing.assert_allclose(H, ref, atol=1e-5 * max(1.0, np.abs(ref).max()))
    np.testing.assert_array_equal(H, H.transpose(0, 2, 1))


def test_input_validation(partial_sphere):
    nlp, X0, PAR, _ = partial_sphere
    with pytest.raises(ValueError, match="X0 must be"):
        solve_batched(nlp, X0[:, :5], PAR)
    with pytest.raises(ValueError, match="PAR must be"):
        solve_batched(nlp, X0, PAR[:3])
    with pytest.raises(ValueError, match="hessian"):
        solve_batched(nlp, X0, PAR, BatchOptions(hessian="sr1"))
    with pytest.raises(ValueError, match="finite"):
        solve_batched(nlp, np.full_like(X0, np.nan), PAR)

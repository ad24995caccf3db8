import numpy as np
import pytest

from gpgrasp.objects import load_object
from gpgrasp.planning.nlp import GraspNLP
from gpgrasp.shape.modeling import ViewSpec, model_from_mesh


@pytest.fixture(scope="module")
def cylinder_gp():
    res = model_from_mesh(
        load_object("cylinder").mesh, ViewSpec(view="partial"), rng=np.random.default_rng(0), evaluate=False
    )
    return res.gp


@pytest.mark.parametrize("k", [2, 3, 4])
def test_jacobian_matches_finite_differences(cylinder_gp, k):
    nlp = GraspNLP(cylinder_gp, k=k)
    rng = np.random.default_rng(k)
    P0 = rng.uniform(-0.8, 0.8, size=(3, k, 3))
    X = nlp.initial_x(P0)
    X[:, 3 * k :] += rng.uniform(0, 0.01, size=X[:, 3 * k :].shape)
    PAR = nlp.parameters(P0, 0.03)
    _, J = nlp.evaluate(X, PAR)
    h = 1e-6
    for i in range(nlp.nx):
        e = np.zeros(nlp.nx)
        e[i] = h
        up, _ = nlp.evaluate(X + e, PAR, jac=False)
        dn, _ = nlp.evaluate(X - e, PAR, jac=False)
        np.testing.assert_allclose(
            J[:, :, i], (up - dn) / (2 * h), rtol=1e-5, atol=2e-5, err_msg=f"column {i}"
        )


def test_batch_equals_one_by_one(cylinder_gp):
    nlp = GraspNLP(cylinder_gp)
    rng = np.random.default_rng(0)
    P0 = rng.uniform(-0.5, 0.5, size=(5, 3, 3))
    X, PAR = nlp.initial_x(P0), nlp.parameters(P0, 0.05)
    out, J = nlp.evaluate(X, PAR)
    for b in range(5):
        o1, J1 = nlp.evaluate(X[b : b + 1], PAR[b : b + 1])
        np.testing.assert_allclose(out[b], o1[0], rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(J[b], J1[0], rtol=1e-9, atol=1e-10)


def test_constraint_layout(cylinder_gp):
    nlp = GraspNLP(cylinder_gp, k=3, m=8)
    assert nlp.nx == 9 + 24 and nlp.ng == 3 + 3 + 6 + 1 + 3
    assert nlp.eq.sum() == 10
    assert np.all(nlp.lbx[9:] == nlp.phi_min) and nlp.phi_min == pytest.approx(0.1 / 24)
    with pytest.raises(ValueError, match="phi_min"):
        GraspNLP(cylinder_gp, phi_min=0.05)


@pytest.mark.parametrize("k", [2, 3])
def test_jacobian_of_the_normal_rows_matches_finite_differences(cylinder_gp, k):
    nlp = GraspNLP(cylinder_gp, k=k, normal_thresh=np.radians(20), w_min=0.3)
    assert nlp.ng == 2 * k + 7 + k * (k - 1) // 2 + 2 * k
    rng = np.random.default_rng(10 + k)
    P0 = rng.uniform(-0.9, 0.9, size=(3, k, 3))
    X = nlp.initial_x(P0)
    PAR = nlp.parameters(P0, 0.03)
    _, J = nlp.evaluate(X, PAR)
    rows = 1 + np.r_[nlp.row_normal + np.arange(k), nlp.row_wmin + np.arange(k)]
    h = 1e-6
    for i in range(3 * k):
        e = np.zeros(nlp.nx)
        e[i] = h
        up, _ = nlp.evaluate(X + e, PAR, jac=False)
        dn, _ = nlp.evaluate(X - e, PAR, jac=False)
        fd = (up - dn) / (2 * h)
        np.testing.assert_allclose(J[:, rows, i], fd[:, rows], rtol=1e-5, atol=2e-5, err_msg=f"column {i}")


def test_normal_rows_say_sigma_theta_below_the_cap(cylinder_gp):
    theta = np.radians(20)
    nlp = GraspNLP(cylinder_gp, k=3, normal_thresh=theta, w_min=0.3)
    P = cylinder_gp.X_[:9].reshape(3, 3, 3) * np.array([1.0, 1.02, 1.1])[:, None, None]
    out, _ = nlp.evaluate(nlp.initial_x(P), nlp.parameters(P, 0.03), jac=False)
    pr = cylinder_gp.predict(P.reshape(-1, 3), normalized=True, w_cov=True)
    g_normal = out[:, 1 + nlp.row_normal : 1 + nlp.row_normal + 3].ravel()
    assert np.array_equal(g_normal <= 0, pr.normal_std <= theta)
    assert (g_normal <= 0).any() and (g_normal > 0).any()
    g_w = out[:, 1 + nlp.row_wmin :].ravel()
    np.testing.assert_allclose(g_w, 0.09 - pr.w_norm**2)


@pytest.mark.parametrize("kw", [{"normal_thresh": -0.1}, {"normal_thresh": np.nan}, {"w_min": -1.0}])
def test_bad_normal_settings_are_value_errors(cylinder_gp, kw):
    with pytest.raises(ValueError, match=r"normal_thresh|w_min"):
        GraspNLP(cylinder_gp, **kw)


def test_a_margin_narrows_the_cones_of_eq_13(cylinder_gp):
    margin = np.radians(10.0)
    nlp = GraspNLP(cylinder_gp, k=3, margin=margin)
    assert nlp.mu == 0.8 and nlp.mu_eff == pytest.approx(np.tan(np.arctan(0.8 * np.cos(np.pi / 8)) - margin))
    same = GraspNLP(cylinder_gp, k=3, mu=nlp.mu_eff)
    assert GraspNLP(cylinder_gp, k=3, margin=0.0).mu_eff == 0.8  # the paper's cones
    rng = np.random.default_rng(5)
    P0 = rng.uniform(-0.8, 0.8, size=(4, 3, 3))
    X, PAR = nlp.initial_x(P0), nlp.parameters(P0, 0.03)
    X[:, 9:] += rng.uniform(0, 0.01, size=X[:, 9:].shape)
    out, J = nlp.evaluate(X, PAR)
    out2, J2 = same.evaluate(X, PAR)
    np.testing.assert_array_equal(out, out2)
    np.testing.assert_array_equal(J, J2)
    h = 1e-6
    for i in range(nlp.nx):  # and its Jacobian is exact
        e = np.zeros(nlp.nx)
        e[i] = h
        fd = (nlp.evaluate(X + e, PAR, jac=False)[0] - nlp.evaluate(X - e, PAR, jac=False)[0]) / (2 * h)
        np.testing.assert_allclose(J[:, :, i], fd, rtol=1e-5, atol=2e-5, err_msg=f"column {i}")


@pytest.mark.parametrize("bad", [-0.1, np.nan, np.radians(36.5)])
def test_bad_margin_is_a_value_error_naming_it(cylinder_gp, bad):
    with pytest.raises(ValueError, match="margin"):
        GraspNLP(cylinder_gp, margin=bad)

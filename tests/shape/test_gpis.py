import warnings

import numpy as np
import pytest
from scipy.linalg import cho_solve

from gpgrasp._io import save_versioned_npz
from gpgrasp.objects import load_object
from gpgrasp.sensing import sample_surface
from gpgrasp.shape.gpis import GPIS
from gpgrasp.shape.kernels import cross_covariance
from gpgrasp.shape.modeling import ViewSpec, model_from_mesh


@pytest.fixture(scope="module")
def cylinder_gp():
    cloud = sample_surface(load_object("cylinder").mesh, 120, np.random.default_rng(3))
    return GPIS().fit(cloud.points, cloud.normals), cloud


def test_prediction_equals_the_textbook_formulas(cylinder_gp, rng):
    """eqs. (7)-(8) with K* formed explicitly and Cholesky solves."""
    gp, _ = cylinder_gp
    q = rng.uniform(-1.2, 1.2, size=(40, 3))
    Ks = cross_covariance(q, gp.X_, gp.n_surface_, gp.psi_)  # (m, 4, N)
    mean = Ks @ cho_solve((gp.L_, True), gp.y_)
    var = gp.psi_**3 - np.einsum("mn,nm->m", Ks[:, 0], cho_solve((gp.L_, True), Ks[:, 0].T))
    p = gp.predict(q, normalized=True)
    np.testing.assert_allclose(p.d, mean[:, 0], atol=1e-10)
    np.testing.assert_allclose(p.w, mean[:, 1:], atol=1e-10)
    np.testing.assert_allclose(p.cov, var, atol=1e-9)


def test_gradients_match_finite_differences(cylinder_gp, rng):
    gp, _ = cylinder_gp
    q = rng.uniform(-1.1, 1.1, size=(25, 3))
    p = gp.predict(q, normalized=True, grad=True, hess=True)
    h = 1e-6
    for i in range(3):
        e = np.zeros(3)
        e[i] = h
        a = gp.predict(q + e, normalized=True)
        b = gp.predict(q - e, normalized=True)
        np.testing.assert_allclose((a.d - b.d) / (2 * h), p.w[:, i], atol=1e-5)
        np.testing.assert_allclose((a.cov - b.cov) / (2 * h), p.grad_cov[:, i], atol=1e-5)
        np.testing.assert_allclose((a.w - b.w) / (2 * h), p.hess_d[:, :, i], atol=1e-5)


def test_variance_is_small_at_training_points_and_large_far_away(cylinder_gp):
    gp, cloud = cylinder_gp
    p_train = gp.predict(cloud.points)
    assert p_train.cov.max() < 3 * gp.sigma**2
    p_far = gp.predict(np.array([[0.0, 0.0, 0.95 * gp.valid_radius_n]]), normalized=True)
    assert p_far.cov[0] > 100 * p_train.cov.max()
    assert np.all(np.abs(p_train.d) < 0.01)


def test_metric_and_normalized_queries_agree(cylinder_gp, rng):
    gp, _ = cylinder_gp
    q_m = rng.uniform(-0.05, 0.15, size=(10, 3))
    a = gp.predict(q_m)
    b = gp.predict(gp.to_normalized(q_m), normalized=True)
    np.testing.assert_allclose(a.d, b.d)
    np.testing.assert_allclose(a.cov, b.cov)
    np.testing.assert_allclose(gp.to_metric(gp.to_normalized(q_m)), q_m)


def test_fit_is_invariant_to_translation_and_scale(rng):
    cloud = sample_surface(load_object("sphere").mesh, 60, rng)
    gp1 = GPIS().fit(cloud.points, cloud.normals)
    gp2 = GPIS().fit(cloud.points * 3.0 + [1.0, -2.0, 0.5], cloud.normals)
    q = rng.uniform(-1, 1, size=(20, 3))
    p1, p2 = gp1.predict(q, normalized=True), gp2.predict(q, normalized=True)
    np.testing.assert_allclose(p1.d, p2.d, atol=1e-8)
    np.testing.assert_allclose(p1.cov, p2.cov, atol=1e-8)


def test_sphere_full_view_is_accurate(rng):
    res = model_from_mesh(load_object("sphere").mesh, ViewSpec(view="full"), rng=rng)
    assert res.metrics["surface_error_mm"] < 1.0
    assert res.metrics["normal_error_deg"] < 5.0


def test_cylinder_full_view_is_accurate(rng):
    res = model_from_mesh(load_object("cylinder").mesh, ViewSpec(view="full"), rng=rng)
    assert res.metrics["surface_error_mm"] < 1.0
    assert res.metrics["normal_error_deg"] < 10.0


def test_jug_partial_view_is_unsure_where_it_was_not_seen(rng):
    res = model_from_mesh(load_object("jug").mesh, ViewSpec(view="partial"), rng=rng)
    m = res.metrics
    assert 0.2 < m["seen_fraction"] < 0.8
    assert m["var_unseen"] > 5 * m["var_seen"]


def test_filter_keeps_few_points_and_stays_accurate(rng):
    res = model_from_mesh(load_object("cylinder").mesh, ViewSpec(view="full"), points=1000, rng=rng)
    assert res.filter is not None and res.filter.converged
    assert res.gp.n_train <= 150
    assert res.metrics["surface_error_mm"] < 1.5


def test_save_load_round_trip(cylinder_gp, tmp_path, rng):
    gp, _ = cylinder_gp
    path = tmp_path / "m.npz"
    gp.save(path, meta={"object": "cylinder"})
    gp2 = GPIS.load(path)
    q = rng.uniform(-1, 1, size=(30, 3))
    a, b = gp.predict(q, grad=True), gp2.predict(q, grad=True)
    np.testing.assert_array_equal(a.d, b.d)
    np.testing.assert_array_equal(a.cov, b.cov)
    np.testing.assert_array_equal(a.grad_cov, b.grad_cov)
    assert gp2.meta_["object"] == "cylinder"
    assert gp2.sigma == gp.sigma and gp2.psi_factor == gp.psi_factor


def test_load_refuses_other_schema_and_corrupt_files(tmp_path):
    other = tmp_path / "other.npz"
    save_versioned_npz(other, "gpis", 99, {"X_n": np.zeros((3, 3))})
    with pytest.raises(ValueError, match="schema 99"):
        GPIS.load(other)
    wrong_kind = tmp_path / "kind.npz"
    save_versioned_npz(wrong_kind, "hand-samples", 1, {"a": np.zeros(2)})
    with pytest.raises(ValueError, match="hand-samples"):
        GPIS.load(wrong_kind)
    corrupt = tmp_path / "corrupt.npz"
    corrupt.write_bytes(b"not a zip file")
    with pytest.raises(ValueError, match="not a readable"):
        GPIS.load(corrupt)
    with pytest.raises(ValueError, match="does not exist"):
        GPIS.load(tmp_path / "missing.npz")


def test_paper_psi_needs_explicit_jitter_which_is_recorded(rng):
    cloud = sample_surface(load_object("cylinder").mesh, 100, rng)
    with pytest.raises(ValueError, match="not positive definite"):
        GPIS(psi_factor=1.0).fit(cloud.points, cloud.normals)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gp = GPIS(psi_factor=1.0, max_jitter=1e3).fit(cloud.points, cloud.normals)
    assert gp.jitter_ > 0
    assert any("jitter" in str(w.message) for w in caught)


@pytest.mark.parametrize(
    "points, normals, match",
    [
        (np.zeros((0, 3)), np.zeros((0, 3)), "empty"),
        (np.zeros((2, 3)), np.ones((2, 3)), "at least 3"),
        (np.array([[0, 0, np.nan], [1, 0, 0], [0, 1, 0]]), np.ones((3, 3)), "finite"),
        (np.array([[0, 0, np.inf], [1, 0, 0], [0, 1, 0]]), np.ones((3, 3)), "finite"),
        (np.eye(3), np.array([[1, 0, 0], [0, 0, 0], [0, 0, 1.0]]), "non-zero length"),
        (np.eye(3), np.ones((4, 3)), "differ in length"),
        (np.ones((5, 3)), np.ones((5, 3)), "identical"),
        (np.ones((5, 2)), np.ones((5, 2)), r"\(n, 3\)"),
    ],
)
def test_bad_input_is_a_clear_value_error(points, normals, match):
    with pytest.raises(ValueError, match=match):
        GPIS().fit(points, normals)


@pytest.mark.parametrize("kw", [{"sigma": -0.01}, {"sigma": 0.0}, {"psi_factor": -1}, {"outer_radius": 0.9}])
def test_bad_parameters_are_refused(kw):
    pts = np.random.default_rng(0).normal(size=(10, 3))
    with pytest.raises(ValueError):
        GPIS(**kw).fit(pts, pts)


def test_predict_before_fit_is_a_clear_error():
    with pytest.raises(ValueError, match="not fitted"):
        GPIS().predict(np.zeros((1, 3)))


def test_the_optimizer_path_agrees_with_the_batched_path(cylinder_gp, rng):
    gp, _ = cylinder_gp
    q = rng.uniform(-1.1, 1.1, size=(1500, 3))  # several chunks, run in threads
    a = gp.predict(q, normalized=True, grad=True)
    b = gp.predict(q, normalized=True, hess=True)
    for f in ("d", "w", "cov", "grad_cov"):
        np.testing.assert_allclose(getattr(a, f), getattr(b, f), atol=1e-9)


def test_filter_predictions_equal_a_full_fit_of_the_kept_points(rng):
    """The filter's incremental Cholesky must describe the same GP as a fit from scratch."""
    from gpgrasp.shape.selection import select_informative

    cloud = sample_surface(load_object("jug").mesh, 400, rng)
    gp = GPIS()
    c, s = gp.normalization(cloud.points)
    Xf, yf = gp.fixed_points()
    Pn = (cloud.points - c) / s
    res = select_informative(
        Pn,
        cloud.normals,
        Xf,
        yf,
        sigma=gp.sigma,
        psi_factor=gp.psi_factor,
        tol_distance=0.02,
        tol_normal_deg=45.0,
    )
    assert res.converged
    gp.fit(cloud.points[res.indices], cloud.normals[res.indices], center=c, scale=s)
    p = gp.predict(cloud.points)
    rest = np.setdiff1d(np.arange(len(Pn)), res.indices)
    dist = np.abs(p.d) / np.linalg.norm(p.w, axis=1)
    cos = np.einsum("ij,ij->i", p.w / np.linalg.norm(p.w, axis=1, keepdims=True), cloud.normals)
    # the refit reproduces the filter's final state: every other point within its tolerances
    assert dist[rest].max() <= 0.02 + 1e-6
    assert np.degrees(np.arccos(np.clip(cos[rest], -1, 1))).max() <= 45.0 + 1e-4
    assert res.max_distance == pytest.approx(dist[rest].max(), rel=1e-5, abs=1e-9)


def test_mean_derivatives_equal_the_full_prediction(cylinder_gp, rng):
    gp, _ = cylinder_gp
    q = rng.uniform(-1.0, 1.0, size=(700, 3))  # more than one chunk
    full = gp.predict(q, normalized=True, hess=True)
    mean = gp.predict_mean_derivatives(q, normalized=True)
    assert mean.cov is None and mean.grad_cov is None
    for name in ("d", "w", "hess_d"):
        np.testing.assert_array_equal(getattr(mean, name), getattr(full, name))
    metric = gp.predict_mean_derivatives(gp.to_metric(q[:5]))
    np.testing.assert_allclose(metric.d, full.d[:5], atol=1e-12)


def test_the_filter_reports_the_points_it_skips():
    from gpgrasp.shape.selection import SKIP_REASON
    from twin_cloud import twin_cloud

    P, N, idx = twin_cloud()
    gp = GPIS(sigma=1e-8)
    res = gp.fit_informative(P, N)
    n = len(P) - len(idx)
    twin = {int(i): int(j) for i, j in zip(idx, range(n, len(P)), strict=True)}
    twin.update({j: i for i, j in twin.items()})
    assert len(res.skipped) == len(idx) and res.skip_reason == SKIP_REASON
    assert not set(res.skipped.tolist()) & set(res.indices.tolist())
    assert all(twin[int(k)] in set(res.indices.tolist()) for k in res.skipped)  # its twin was kept
    want = {"filter_skipped": len(idx), "filter_padded": 0, "filter_skip_reason": SKIP_REASON}
    assert res.summary() == want
    clean = GPIS().fit_informative(P[:n], N[:n])  # nothing to skip: no reason recorded
    assert len(clean.skipped) == 0 and clean.skip_reason is None
    assert clean.summary() == {"filter_skipped": 0, "filter_padded": 0}


def test_padding_to_three_points_is_warned_and_recorded():
    cloud = sample_surface(load_object("sphere").mesh, 50, np.random.default_rng(1))
    gp = GPIS()
    with pytest.warns(UserWarning, match="kept 1 point"):
        res = gp.fit_informative(cloud.points, cloud.normals, max_points=1)
    assert res.padded == 2 and len(res.indices) == 3 and gp.n_train == 3
    assert res.iterations == 1 and res.indices[0] not in res.indices[1:]  # the chosen point stays
    with pytest.warns(UserWarning, match="kept 0 point"):
        res = gp.fit_informative(cloud.points, cloud.normals, tol_distance=100.0, tol_normal_deg=180.0)
    assert res.padded == 3 and res.indices.tolist() == [0, 1, 2] and res.summary()["filter_padded"] == 3
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert gp.fit_informative(cloud.points, cloud.normals).padded == 0


# ------------------------------------------------------------ normal uncertainty
@pytest.fixture(scope="module")
def small_gp():
    cloud = sample_surface(load_object("sphere").mesh, 12, np.random.default_rng(5))
    return GPIS(n_outer=8).fit(cloud.points, cloud.normals), cloud


def _posterior_cov_d(gp, xa, xb):
    """The posterior covariance of f_d between the rows of xa and xb (textbook form)."""
    from gpgrasp.shape.kernels import thin_plate

    ka = cross_covariance(xa, gp.X_, gp.n_surface_, gp.psi_)[:, 0]
    kb = cross_covariance(xb, gp.X_, gp.n_surface_, gp.psi_)[:, 0]
    prior = thin_plate(np.linalg.norm(xa - xb, axis=1), gp.psi_)
    return prior - np.einsum("mn,nm->m", ka, cho_solve((gp.L_, True), kb.T))


def test_w_cov_is_the_mixed_second_difference_of_the_posterior_covariance(cylinder_gp, rng):
    """Sigma_ab = d2 cov(f_d(x), f_d(x')) / dx_a dx'_b at x = x', by central differences of values."""
    gp, _ = cylinder_gp
    q = rng.uniform(-0.9, 0.9, size=(6, 3))
    S = gp.predict(q, normalized=True, w_cov=True).w_cov
    h = 1e-4  # the rho^3 term of k leaves an O(h) bias on the diagonal: 8e-4 here
    E = np.eye(3) * h
    for a in range(3):
        for b in range(3):
            fd = (
                _posterior_cov_d(gp, q + E[a], q + E[b])
                - _posterior_cov_d(gp, q + E[a], q - E[b])
                - _posterior_cov_d(gp, q - E[a], q + E[b])
                + _posterior_cov_d(gp, q - E[a], q - E[b])
            ) / (4 * h * h)
            np.testing.assert_allclose(S[:, a, b], fd, rtol=2e-3, atol=2e-3)


def test_w_cov_equals_the_textbook_formula_and_stays_below_the_prior(cylinder_gp, rng):
    gp, _ = cylinder_gp
    q = rng.uniform(-1.1, 1.1, size=(1200, 3))  # more than one chunk
    Ks = cross_covariance(q, gp.X_, gp.n_surface_, gp.psi_)[:, 1:]  # cov(w*, y), (m, 3, N)
    prior = 6.0 * gp.psi_ * np.eye(3)  # -H(0), eq. (5)
    Kinv_Ks = np.stack([cho_solve((gp.L_, True), K.T).T for K in Ks])
    ref = prior - np.einsum("mcn,mbn->mcb", Ks, Kinv_Ks)
    for p in (
        gp.predict(q, normalized=True, w_cov=True),
        gp.predict(q, normalized=True, hess=True, w_cov=True),
    ):
        np.testing.assert_allclose(p.w_cov, ref, atol=1e-9)
        np.testing.assert_allclose(p.w_cov, p.w_cov.transpose(0, 2, 1), atol=1e-12)
        gain = np.linalg.eigvalsh(prior - p.w_cov)  # what the data explained: PSD
        assert gain.min() > -1e-9
        assert np.linalg.eigvalsh(p.w_cov).min() > -1e-9


def test_w_cov_matches_monte_carlo_samples_of_the_posterior(small_gp):
    """Joint prior samples of training and query outputs, conditioned pathwise (Matheron's rule)."""
    from gpgrasp.shape.kernels import train_covariance

    gp, _ = small_gp
    ns = gp.n_surface_
    Xs, Xf = gp.X_[:ns], gp.X_[ns:]
    q = np.vstack([gp.X_[:2], gp.X_[:3] * 1.05 + 0.02])  # on and near the data
    nq, nf = len(q), len(Xf)
    X_all = np.vstack([Xs, q, Xf])  # gradients observed at the first ns + nq inputs
    n_all = len(X_all)
    C = train_covariance(X_all, ns + nq, gp.psi_)
    i_d = np.r_[np.arange(ns), ns + nq + np.arange(nf)]  # training value rows
    i_w = n_all + np.arange(3 * ns)  # training gradient rows
    i_train = np.r_[i_d, i_w]
    i_qw = n_all + 3 * ns + np.arange(3 * nq)  # query gradient rows
    vals, vecs = np.linalg.eigh(C)
    root = vecs * np.sqrt(np.clip(vals, 0.0, None))
    rng = np.random.default_rng(7)
    S = 40_000
    z = root @ rng.normal(size=(len(C), S))  # joint prior samples of every output
    eps = gp.sigma * rng.normal(size=(len(i_train), S))
    K = C[np.ix_(i_train, i_train)] + gp.sigma**2 * np.eye(len(i_train))
    post = z[i_qw] - C[np.ix_(i_qw, i_train)] @ np.linalg.solve(K, z[i_train] + eps)
    post = post.reshape(nq, 3, S)
    mc = np.einsum("qcs,qbs->qcb", post, post) / S
    p = gp.predict(q, normalized=True, w_cov=True)
    scale = np.sqrt(np.einsum("qcc->qc", p.w_cov))
    tol = 5.0 / np.sqrt(S) * scale[:, :, None] * scale[:, None, :]  # 5 standard errors
    assert np.all(np.abs(mc - p.w_cov) < tol + 1e-6)
    # the angular spread of sampled normals (mean + sample) against normal_std, to first order
    w_samp = p.w[:, :, None] + post
    n_mean = p.w / np.linalg.norm(p.w, axis=1, keepdims=True)
    n_samp = w_samp / np.linalg.norm(w_samp, axis=1, keepdims=True)
    ang = np.arccos(np.clip(np.einsum("qc,qcs->qs", n_mean, n_samp), -1, 1))
    rms = np.sqrt((ang**2).mean(1) / 2)  # two tangent directions
    small = p.normal_std < 0.25  # where first order holds
    assert small.sum() >= 2 and p.normal_std.max() > 0.25
    np.testing.assert_allclose(rms[small], p.normal_std[small], rtol=0.1)


def test_normal_std_is_small_at_training_normals_and_large_far_from_them(cylinder_gp):
    gp, _ = cylinder_gp
    train = gp.predict(gp.surface_points_m, w_cov=True)
    assert np.degrees(train.normal_std).max() < 3.0
    assert train.w_norm.min() > 0.5
    far = gp.predict(np.array([[0.0, 0.0, 0.95 * gp.valid_radius_n]]), normalized=True, w_cov=True)
    assert far.normal_std[0] > 10 * train.normal_std.max()


def test_normal_std_of_an_isotropic_covariance_and_of_a_zero_gradient():
    from gpgrasp.shape.gpis import normal_std

    w = np.array([[0.0, 0.0, 2.0], [3.0, 4.0, 0.0], [0.0, 0.0, 0.0]])
    S = np.stack([0.01 * np.eye(3), np.diag([0.04, 0.04, 0.04]), np.eye(3)])
    np.testing.assert_allclose(normal_std(w, S), [0.1 / 2.0, 0.2 / 5.0, np.inf])
    # variance along the normal does not turn it
    np.testing.assert_allclose(normal_std(w[:1], np.diag([0.0, 0.0, 9.0])[None]), [0.0])


def test_w_cov_batched_equals_a_loop_and_is_frame_free(cylinder_gp, rng):
    gp, _ = cylinder_gp
    q = rng.uniform(-1.0, 1.0, size=(7, 3))
    batch = gp.predict(q, normalized=True, w_cov=True)
    for i in range(len(q)):
        one = gp.predict(q[i : i + 1], normalized=True, w_cov=True)
        np.testing.assert_allclose(one.w_cov[0], batch.w_cov[i], atol=1e-12)
        np.testing.assert_allclose(one.cov[0], batch.cov[i], atol=1e-12)
    metric = gp.predict(gp.to_metric(q), w_cov=True)
    np.testing.assert_allclose(metric.normal_std, batch.normal_std, atol=1e-12)
    with pytest.raises(ValueError, match="w_cov=True"):
        _ = gp.predict(q).normal_std


def test_grad_w_cov_matches_finite_differences(cylinder_gp, rng):
    gp, _ = cylinder_gp
    q = rng.uniform(-1.1, 1.1, size=(20, 3))
    p = gp.predict(q, normalized=True, hess=True, w_cov=True)
    assert p.grad_w_cov.shape == (20, 3, 3, 3)
    h = 1e-6
    for a in range(3):
        e = np.zeros(3)
        e[a] = h
        fd = (
            gp.predict(q + e, normalized=True, w_cov=True).w_cov
            - gp.predict(q - e, normalized=True, w_cov=True).w_cov
        ) / (2 * h)
        np.testing.assert_allclose(p.grad_w_cov[..., a], fd, atol=1e-5 * max(1.0, np.abs(fd).max()))


def _textbook(gp, q):
    """eqs. (7)-(8) from K of the layout (``train_covariance`` plus each row's noise and the jitter,
    Cholesky solves; no factor of the model's, so no row order): d, w, cov, grad_cov, w_cov."""
    from scipy.linalg import cho_factor

    from gpgrasp.shape.kernels import train_covariance

    K = train_covariance(gp.X_, gp.n_surface_, gp.psi_)
    K[np.diag_indices_from(K)] += gp._noise_var() + gp.jitter_
    fac = cho_factor(K, lower=True)
    Ks = cross_covariance(q, gp.X_, gp.n_surface_, gp.psi_)  # (m, 4, N): rows 1-3 are d row 0 / dx
    mean = Ks @ cho_solve(fac, gp.y_)
    beta = cho_solve(fac, Ks.reshape(-1, K.shape[0]).T).T.reshape(Ks.shape)  # K^-1 cov(y, y*)
    return {
        "d": mean[:, 0],
        "w": mean[:, 1:],
        "cov": gp.psi_**3 - np.einsum("mn,mn->m", Ks[:, 0], beta[:, 0]),
        "grad_cov": -2.0 * np.einsum("mcn,mn->mc", Ks[:, 1:], beta[:, 0]),
        "w_cov": 6.0 * gp.psi_ * np.eye(3) - np.einsum("mcn,mbn->mcb", Ks[:, 1:], beta[:, 1:]),
    }


@pytest.fixture(scope="module")
def seventy_gp():
    """About 70 surface points (N = 4 ns + 21 ~ 300), as a filtered view gives: a fitted model and
    a copy updated by touch (its factor in another row order, its inverse to be formed anew)."""
    cloud = sample_surface(load_object("jug").mesh, 80, np.random.default_rng(5))
    fitted = GPIS().fit(cloud.points[:66], cloud.normals[:66])
    updated = GPIS().fit(cloud.points[:66], cloud.normals[:66])
    updated.predict(cloud.points[:3], grad=True)  # the factor's inverse formed before the update
    updated.update(cloud.points[66:72], cloud.normals[66:72]).update(cloud.points[72:])
    return {"fitted": fitted, "updated": updated}


@pytest.mark.parametrize("which", ["fitted", "updated"])
def test_batched_prediction_with_every_option_equals_the_textbook_formulas(seventy_gp, rng, which):
    """The inverse-factor path against Cholesky solves of K, over several threaded chunks. The
    (co)variances agree to 1e-12 of their prior scale (psi^3 for f_cov, 6 psi for w_cov; measured
    about 3e-14); f_d and f_w to 1e-10 (the updated model's alpha_, from its appended factor, differs
    from a refit's by about 1e-11, as before the inverse-factor path)."""
    gp = seventy_gp[which]
    q = rng.uniform(-1.0, 1.0, size=(5000, 3))  # 5 chunks: the threaded path
    sub = np.arange(0, len(q), 23)
    ref = _textbook(gp, q[sub])
    tol = {"d": 1e-10, "w": 1e-10, "cov": 1e-12 * gp.psi_**3, "grad_cov": 1e-12 * gp.psi_**3}
    tol["w_cov"] = 1e-12 * 6.0 * gp.psi_
    runs = [
        ({"cov": False}, ("d", "w")),
        ({}, ("d", "w", "cov")),
        ({"grad": True}, ("d", "w", "cov", "grad_cov")),
        ({"w_cov": True}, ("d", "w", "cov", "w_cov")),
        ({"grad": True, "w_cov": True}, ("d", "w", "cov", "grad_cov", "w_cov")),
    ]
    for kw, fields in runs:
        p = gp.predict(q, normalized=True, **kw)
        for f in fields:
            got = getattr(p, f)[sub]
            np.testing.assert_allclose(got, ref[f], rtol=0, atol=tol[f], err_msg=f"{kw} {f}")
        absent = {"cov", "grad_cov", "w_cov"} - set(fields)
        assert all(getattr(p, f) is None for f in absent), kw
    assert gp.predict(q[sub], normalized=True).cov.min() > 0.0  # inside the valid radius


def test_batched_prediction_does_not_depend_on_the_blas_threads(seventy_gp, rng):
    """predict runs BLAS on one thread (its own threads give the parallelism), so a process's BLAS
    threads change no bit: the planner's results must not depend on its workers."""
    from threadpoolctl import threadpool_limits

    gp = seventy_gp["updated"]
    q = rng.uniform(-1.0, 1.0, size=(300, 3))  # one chunk, where BLAS would thread
    with threadpool_limits(1, user_api="blas"):
        a = gp.predict(q, normalized=True, grad=True, w_cov=True)
    with threadpool_limits(2, user_api="blas"):
        b = gp.predict(q, normalized=True, grad=True, w_cov=True)
    for f in ("d", "w", "cov", "grad_cov", "w_cov"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)


def test_normal_spread_on_a_sphere_near_a_box_edge_and_bad_input():
    """How far the mean normal turns within a radius: on a sphere about atan(r / R) (the GP's own
    normal error on top), growing with the radius; on a box, near an edge (which the GP rounds
    off) several times what it is at a face's centre; one sample more never lowers it."""
    sphere = load_object("sphere").mesh
    cloud = sample_surface(sphere, 400, np.random.default_rng(0))
    gp = GPIS().fit(cloud.points, cloud.normals)
    P = sample_surface(sphere, 50, np.random.default_rng(1)).points
    last = 0.0
    for r in (0.005, 0.01, 0.02):
        s = gp.normal_spread(P, r)
        assert s.shape == (50,) and np.all(s >= 0)
        expect = np.arctan(r / 0.05)
        assert 0.9 * expect < np.median(s) < 1.6 * expect
        assert np.median(s) > last
        last = np.median(s)
    box = load_object("box").mesh
    cloud = sample_surface(box, 400, np.random.default_rng(0))
    gp = GPIS().fit(cloud.points, cloud.normals)
    lo, hi = box.bounds
    mid = 0.5 * (lo + hi)
    face = np.array([[mid[0], mid[1], hi[2]]])  # the top face's centre
    edge = np.array([[mid[0], hi[1] - 0.002, hi[2]]])  # 2 mm from the top's edge
    s_face, s_edge = gp.normal_spread(face, 0.005)[0], gp.normal_spread(edge, 0.005)[0]
    assert np.degrees(s_edge) > 30.0 and s_edge > 3 * s_face
    assert np.all(gp.normal_spread(P, 0.005, samples=16) >= gp.normal_spread(P, 0.005, samples=8) - 1e-12)
    assert gp.normal_spread(np.zeros((0, 3)), 0.005).shape == (0,)
    with pytest.raises(ValueError, match="radius_m"):
        gp.normal_spread(P, 0.0)
    with pytest.raises(ValueError, match="samples"):
        gp.normal_spread(P, 0.005, samples=2)

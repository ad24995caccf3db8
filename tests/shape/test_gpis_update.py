"""GPIS.update: observations from touch added by a block Cholesky append (issue 14)."""

import copy

import numpy as np
import pytest
from scipy.linalg import cho_solve, cholesky

from gpgrasp._io import load_versioned_npz
from gpgrasp.objects import load_object
from gpgrasp.sensing import sample_surface
from gpgrasp.shape.gpis import GPIS, SCHEMA, SCHEMA_UPDATED, TouchNoise
from gpgrasp.shape.kernels import cross_covariance, train_covariance

SPHERE_C = np.array([0.0, 0.0, 0.05])  # the built-in sphere: centre and radius, metres
SPHERE_R = 0.05
NOISE = TouchNoise(surface=0.02, normal=0.05, outside=0.4, outside_value=0.8)


def _cap_cloud():
    """The upper half of the sphere, as a camera above it would see it."""
    cloud = sample_surface(load_object("sphere").mesh, 400, np.random.default_rng(2))
    idx = np.flatnonzero(cloud.points[:, 2] > SPHERE_C[2])[:60]
    return cloud.points[idx], cloud.normals[idx]


@pytest.fixture(scope="module")
def cap():
    P, N = _cap_cloud()
    return GPIS().fit(P, N), P, N


def _fresh(cap):
    return copy.deepcopy(cap[0])


def _touches(k, seed=9):
    """``k`` true surface points of the unseen lower half, with their normals."""
    t = sample_surface(load_object("sphere").mesh, 200, np.random.default_rng(seed))
    low = np.flatnonzero(t.points[:, 2] < SPHERE_C[2] - 0.5 * SPHERE_R)[:k]
    return t.points[low], t.normals[low]


def _path(n=9):
    """A finger's straight path past the equator, 5 mm outside the sphere, that meets nothing."""
    return SPHERE_C + np.column_stack(
        [np.full(n, SPHERE_R + 0.005), np.linspace(-0.03, 0.03, n), np.zeros(n)]
    )


def _reference(gp0, P, N, Pa, Na, Pb, Po, noise):
    """Textbook GP (eqs. 7-8) of the union, in an order of our own: the touched points with normals
    first, then the camera's, then value-only touches, free-space points and the fixed points."""
    to_n = gp0.to_normalized
    Xf, yf = gp0.fixed_points()
    Xs = np.vstack([to_n(Pa), to_n(P)])
    X = np.vstack([Xs, to_n(Pb), to_n(Po), Xf])
    ns, ka, n_fit = len(Xs), len(Pa), len(P)
    y = np.concatenate(
        [np.zeros(ns + len(Pb)), np.full(len(Po), noise.outside_value), yf, Na.reshape(-1), N.reshape(-1)]
    )
    var = np.concatenate(
        [
            np.full(ka, noise.surface**2),
            np.full(n_fit, gp0.sigma**2),
            np.full(len(Pb), noise.surface**2),
            np.full(len(Po), noise.outside**2),
            np.full(len(Xf), gp0.sigma**2),
            np.full(3 * ka, noise.normal**2),
            np.full(3 * n_fit, gp0.sigma**2),
        ]
    )
    K = train_covariance(X, ns, gp0.psi_)
    K[np.diag_indices_from(K)] += var + gp0.jitter_
    L = cholesky(K, lower=True)

    def predict(q):
        Ks = cross_covariance(q, X, ns, gp0.psi_)  # (m, 4, N)
        mean = Ks @ cho_solve((L, True), y)
        KinvKs = np.stack([cho_solve((L, True), k.T).T for k in Ks])
        cov = np.einsum("mrn,msn->mrs", Ks, KinvKs)
        return mean, gp0.psi_**3 - cov[:, 0, 0], 6.0 * gp0.psi_ * np.eye(3) - cov[:, 1:, 1:]

    return predict


@pytest.mark.parametrize("kinds", ["normals", "value_only", "outside", "normals+outside"])
def test_update_equals_a_refit_on_the_union(cap, rng, kinds):
    gp0, P, N = cap
    gp = _fresh(cap)
    T, TN = _touches(10)
    Pa, Na = (T, TN) if "normals" in kinds else (np.zeros((0, 3)), np.zeros((0, 3)))
    Pb = T if kinds == "value_only" else np.zeros((0, 3))
    Po = _path() if "outside" in kinds else np.zeros((0, 3))
    if kinds == "outside":
        gp.update(outside=Po, noise=NOISE)
    else:
        gp.update(T, TN if "normals" in kinds else None, outside=Po if len(Po) else None, noise=NOISE)
    assert gp.perm_ is not None and sorted(gp.perm_) == list(range(len(gp.y_)))
    ref = _reference(gp0, P, N, Pa, Na, Pb, Po, NOISE)
    q = rng.uniform(-1.1, 1.1, size=(60, 3))
    mean, var, w_cov = ref(q)
    for p in (
        gp.predict(q, normalized=True, w_cov=True),
        gp.predict(q, normalized=True, hess=True, w_cov=True),
    ):
        np.testing.assert_allclose(p.d, mean[:, 0], atol=1e-8)
        np.testing.assert_allclose(p.w, mean[:, 1:], atol=1e-8)
        np.testing.assert_allclose(p.cov, var, atol=1e-8)
        np.testing.assert_allclose(p.w_cov, w_cov, atol=1e-8)
    # the layout predict reads: X_ holds every input once, the first n_surface_ with normals
    assert gp.n_surface_ == len(P) + len(Pa) and len(gp.X_) == len(P) + len(T) * (
        kinds != "outside"
    ) + 21 + len(Po)


def test_gradients_of_an_updated_model_match_finite_differences(cap, rng):
    """The solves scatter K^-1 k back from the factor's order: grad_cov and grad_w_cov see it."""
    gp = _fresh(cap).update(*_touches(6), outside=_path(4), noise=NOISE)
    q = rng.uniform(-1.0, 1.0, size=(15, 3))
    p = gp.predict(q, normalized=True, grad=True, hess=True, w_cov=True)
    batched = gp.predict(q, normalized=True, grad=True)
    np.testing.assert_allclose(batched.grad_cov, p.grad_cov, atol=1e-9)
    h = 1e-6
    for a in range(3):
        e = np.zeros(3)
        e[a] = h
        hi, lo = (
            gp.predict(q + e, normalized=True, w_cov=True),
            gp.predict(q - e, normalized=True, w_cov=True),
        )
        np.testing.assert_allclose((hi.d - lo.d) / (2 * h), p.w[:, a], atol=1e-5)
        np.testing.assert_allclose((hi.cov - lo.cov) / (2 * h), p.grad_cov[:, a], atol=1e-5)
        np.testing.assert_allclose((hi.w - lo.w) / (2 * h), p.hess_d[:, :, a], atol=1e-5)
        fd = (hi.w_cov - lo.w_cov) / (2 * h)
        np.testing.assert_allclose(p.grad_w_cov[..., a], fd, atol=1e-5 * max(1.0, np.abs(fd).max()))


def test_variance_near_a_touched_point_falls(cap):
    gp0 = cap[0]
    T, TN = _touches(5)
    near = T + 0.003 * TN  # 3 mm off the surface
    before, before_near = gp0.predict(T, w_cov=True), gp0.predict(near)
    gp = _fresh(cap).update(T, TN)
    after, after_near = gp.predict(T, w_cov=True), gp.predict(near)
    assert before.cov.min() > 0.1  # unseen: the model was unsure there
    assert after.cov.max() < 1.5 * TouchNoise().surface ** 2
    assert np.all(after_near.cov < 0.05 * before_near.cov)
    assert np.all(np.abs(after.d) < 0.01) and np.abs(before.d).min() > 0.1
    assert np.all(after.normal_std < 0.2 * before.normal_std)
    # the camera's points stay where they were
    np.testing.assert_allclose(gp.predict(cap[1]).d, gp0.predict(cap[1]).d, atol=2e-3)


def test_a_value_only_touch_lowers_f_cov_but_leaves_the_normal_unsure(cap):
    T, TN = _touches(5)
    with_n = _fresh(cap).update(T, TN).predict(T, w_cov=True)
    value_only = _fresh(cap).update(T).predict(T, w_cov=True)
    assert value_only.cov.max() < 1.5 * TouchNoise().surface ** 2
    assert np.all(value_only.normal_std > 2 * with_n.normal_std)


def test_free_space_along_a_finger_path_raises_f_d_there(cap):
    gp0 = cap[0]
    path = _path()
    mid = 0.5 * (path[1:] + path[:-1])  # between the observed points too
    gp = _fresh(cap).update(outside=path)
    before, after = gp0.predict(path), gp.predict(path)
    assert np.all(before.d < TouchNoise().outside_value)
    assert np.all(after.d > before.d + 0.1)
    assert np.all(gp.predict(mid).d > gp0.predict(mid).d + 0.1)
    assert np.all(after.cov < before.cov)
    np.testing.assert_allclose(gp.predict(cap[1]).d, 0.0, atol=2e-3)  # the seen surface stays put


def test_repeated_updates_equal_one_update_with_all_points(cap, rng):
    T, TN = _touches(10)
    path = _path(6)
    one = _fresh(cap).update(T, TN, outside=path, noise=NOISE)
    two = _fresh(cap).update(T[:4], TN[:4], noise=NOISE).update(T[4:], TN[4:], outside=path, noise=NOISE)
    np.testing.assert_array_equal(one.X_, two.X_)
    np.testing.assert_array_equal(one.y_, two.y_)
    np.testing.assert_array_equal(one.noise_var_, two.noise_var_)
    assert one.n_surface_ == two.n_surface_ and not np.array_equal(one.perm_, two.perm_)
    q = rng.uniform(-1.1, 1.1, size=(40, 3))
    a, b = one.predict(q, normalized=True, w_cov=True), two.predict(q, normalized=True, w_cov=True)
    for f in ("d", "w", "cov", "w_cov"):
        np.testing.assert_allclose(getattr(a, f), getattr(b, f), atol=1e-9)
    assert [u["with_normal"] for u in two.updates_] == [4, 6] and two.updates_[1]["outside"] == 6
    assert one.updates_ == [{"with_normal": 10, "value_only": 0, "outside": 6, "noise": NOISE.to_dict()}]


def test_an_updated_model_round_trips_through_save_load(cap, tmp_path, rng):
    gp = _fresh(cap).update(*_touches(5), noise=NOISE).update(_touches(3, seed=4)[0], outside=_path(3))
    path = tmp_path / "touched.npz"
    gp.save(path, meta={"object": "sphere"})
    _, meta = load_versioned_npz(path, "gpis", SCHEMA_UPDATED)
    assert meta["params"]["updates"] == gp.updates_
    back = GPIS.load(path)
    q = rng.uniform(-1, 1, size=(30, 3))
    a, b = gp.predict(q, grad=True, w_cov=True), back.predict(q, grad=True, w_cov=True)
    for f in ("d", "w", "cov", "grad_cov", "w_cov"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    np.testing.assert_array_equal(back.perm_, gp.perm_)
    np.testing.assert_array_equal(back.noise_var_, gp.noise_var_)
    assert back.updates_ == gp.updates_ and back.meta_ == {"object": "sphere"}
    back.update(outside=_path(2))  # and it updates on
    assert len(back.updates_) == 3
    fitted = tmp_path / "fitted.npz"
    cap[0].save(fitted)  # a fitted model's file is as before
    arrays, _ = load_versioned_npz(fitted, "gpis", SCHEMA)
    assert "perm" not in arrays and GPIS.load(fitted).perm_ is None


def test_load_refuses_an_updated_file_with_a_bad_order_or_count(cap, tmp_path):
    from gpgrasp._io import save_versioned_npz

    gp = _fresh(cap).update(_touches(3)[0], outside=_path(3))
    good = tmp_path / "good.npz"
    gp.save(good)
    arrays, meta = load_versioned_npz(good, "gpis", SCHEMA_UPDATED)
    swapped = dict(arrays, perm=arrays["perm"][::-1].copy())
    save_versioned_npz(tmp_path / "swapped.npz", "gpis", SCHEMA_UPDATED, swapped, meta)
    with pytest.raises(ValueError, match="perm_"):
        GPIS.load(tmp_path / "swapped.npz")
    dup = dict(arrays, perm=np.zeros_like(arrays["perm"]))
    save_versioned_npz(tmp_path / "dup.npz", "gpis", SCHEMA_UPDATED, dup, meta)
    with pytest.raises(ValueError, match="inconsistent"):
        GPIS.load(tmp_path / "dup.npz")
    meta_bad = {**meta, "params": {**meta["params"], "updates": [{"with_normal": 0}]}}
    save_versioned_npz(tmp_path / "upd.npz", "gpis", SCHEMA_UPDATED, arrays, meta_bad)
    with pytest.raises(ValueError, match="updates"):
        GPIS.load(tmp_path / "upd.npz")


def test_a_factor_copied_without_its_row_order_is_refused(cap):
    """Variances from a factor read in the wrong order would be silently wrong: refuse instead."""
    gp = _fresh(cap).update(*_touches(4))
    copied = GPIS()
    for key in ("X_", "y_", "n_surface_", "psi_", "L_", "alpha_", "center_", "scale_", "normals_", "jitter_"):
        setattr(copied, key, getattr(gp, key))
    with pytest.raises(ValueError, match="perm_"):
        copied.predict(np.zeros((1, 3)))
    copied.perm_ = gp.perm_
    np.testing.assert_array_equal(copied.predict(np.zeros((1, 3))).cov, gp.predict(np.zeros((1, 3))).cov)


@pytest.mark.parametrize(
    "kw, match",
    [
        ({}, "at least one point"),
        ({"points": np.zeros((0, 3))}, "at least one point"),
        ({"points": np.zeros((4, 2))}, r"\(n, 3\)"),
        ({"points": [[0.0, 0.0, np.nan]]}, "finite"),
        ({"outside": [[np.inf, 0.0, 0.0]]}, "finite"),
        ({"points": [[0.0, 0.0, 0.0]], "normals": [[0.0, 0.0, 0.9]]}, "unit vectors, row 0 has length 0.9"),
        ({"points": [[0.0, 0.0, 0.0]], "normals": [[0.0, 0.0, 0.0]]}, "unit vectors"),
        ({"points": [[0.0, 0.0, 0.0]], "normals": [[0.0, 0.0, 1.0]] * 2}, "differ in length"),
        ({"normals": [[0.0, 0.0, 1.0]]}, "differ in length"),
        ({"points": [[1.0, 0.0, 0.0]]}, r"points\[0\] lies .* outside the valid radius"),
        ({"outside": [[0.0, 0.0, 0.05], [0.0, 0.0, -1.0]]}, r"outside\[1\] lies"),
        ({"outside": [[0.0, 0.0, 0.05]], "noise": {"outside": 0.1}}, "TouchNoise"),
    ],
)
def test_bad_input_is_a_clear_value_error_and_leaves_the_model_as_it_was(cap, kw, match):
    gp = _fresh(cap)
    L, X = gp.L_, gp.X_
    with pytest.raises(ValueError, match=match):
        gp.update(**kw)
    assert gp.L_ is L and gp.X_ is X and gp.perm_ is None and gp.updates_ == []


def test_new_points_farther_apart_than_psi_are_refused(cap):
    gp = _fresh(cap)
    r = 0.95 * gp.valid_radius_n
    pair = np.array([[0.0, 0.0, r], [0.0, 0.0, -r]])  # each in the valid ball, 2 r > psi apart
    assert 2 * r > gp.psi_
    with pytest.raises(ValueError, match=r"span .* more than psi"):
        gp.update(outside=pair, normalized=True)


@pytest.mark.parametrize("field", ["surface", "normal", "outside", "outside_value"])
@pytest.mark.parametrize("value", [0.0, -0.1, np.nan, np.inf])
def test_bad_noise_is_refused(field, value):
    with pytest.raises(ValueError, match=f"TouchNoise.{field}"):
        TouchNoise(**{field: value})


def test_update_before_fit_is_a_clear_error():
    with pytest.raises(ValueError, match="not fitted"):
        GPIS().update(np.zeros((1, 3)))


def test_fit_after_update_starts_afresh(cap):
    P, N = cap[1], cap[2]
    gp = _fresh(cap).update(*_touches(3)).fit(P, N)
    assert gp.perm_ is None and gp.noise_var_ is None and gp.updates_ == []
    np.testing.assert_array_equal(gp.L_, cap[0].L_)

"""Where the object is, from touch: GPIS.translate and registration.locate (issue 14)."""

import copy

import numpy as np
import pytest
from test_gpis_update import SPHERE_C, SPHERE_R, _cap_cloud

from gpgrasp.shape.gpis import GPIS, TouchNoise
from gpgrasp.shape.registration import locate

T_TRUE = np.array([0.006, -0.004, 0.003])  # the object 7.8 mm from where the model has it


@pytest.fixture(scope="module")
def cap():
    P, N = _cap_cloud()
    return GPIS().fit(P, N)


def _on_sphere(k, upper: bool, offset=T_TRUE, seed=0):
    """``k`` points of the true sphere moved by ``offset``: on the cap the model saw (``upper``) or
    on the lower half it did not."""
    v = np.random.default_rng(seed).normal(size=(8 * k, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    v = v[v[:, 2] > 0.3] if upper else v[v[:, 2] < -0.3]
    return SPHERE_C + SPHERE_R * v[:k] + offset


def test_a_translated_model_is_the_old_one_moved(cap, tmp_path):
    gp = copy.deepcopy(cap).translate(T_TRUE)
    x = _on_sphere(20, True, offset=np.zeros(3), seed=3) + np.random.default_rng(4).normal(0, 0.01, (20, 3))
    a, b = cap.predict(x, w_cov=True), gp.predict(x + T_TRUE, w_cov=True)
    for name in ("d", "w", "cov", "w_cov"):
        np.testing.assert_allclose(getattr(b, name), getattr(a, name), rtol=1e-10, atol=1e-12)
    # an update after the move sees the moved model, and the pair round-trips through a file
    touch = _on_sphere(3, False)
    gp.update(touch, None, noise=TouchNoise())
    assert np.abs(gp.predict(touch, cov=False).d).max() < 0.05
    gp.save(tmp_path / "moved.npz")
    back = GPIS.load(tmp_path / "moved.npz")
    np.testing.assert_allclose(back.predict(x).d, gp.predict(x).d, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("bad", [[0.0, 0.0], [np.nan, 0.0, 0.0], "x"])
def test_a_bad_offset_is_refused_and_the_model_kept(cap, bad):
    gp = copy.deepcopy(cap)
    with pytest.raises(ValueError, match="offset_m"):
        gp.translate(bad)
    np.testing.assert_array_equal(gp.center_, cap.center_)


def test_touches_where_the_model_is_sure_find_the_offset(cap):
    touches = _on_sphere(8, True)
    before = cap.predict(touches, cov=False).d
    r = locate(cap, touches, prior_sigma_m=0.02)
    assert np.linalg.norm(r.offset_m - T_TRUE) < 1e-3, r.offset_m
    assert r.rms_before_m > 3e-3 and r.rms_after_m < 5e-4
    moved = copy.deepcopy(cap).translate(r.offset_m)
    assert np.abs(moved.predict(touches, cov=False).d).max() < 0.2 * np.abs(before).max()
    assert r.to_dict()["iterations"] == r.iterations <= 10


def test_the_prior_holds_the_model_where_it_is_sure_of_the_pose(cap):
    r = locate(cap, _on_sphere(8, True), prior_sigma_m=1e-5)
    assert np.linalg.norm(r.offset_m) < 1e-6
    assert np.allclose(np.sqrt(np.diag(r.cov_m2)), 1e-5, rtol=1e-3)


def test_a_touch_where_the_model_is_unsure_weighs_less(cap):
    """The same offset felt on the lower half, which the camera did not see: the posterior on the
    offset is wider there (the touch may as well be shape the model does not know)."""
    sure = locate(cap, _on_sphere(8, True), prior_sigma_m=0.02)
    unsure = locate(cap, _on_sphere(8, False), prior_sigma_m=0.02)
    assert (np.diag(unsure.cov_m2) > 2.0 * np.diag(sure.cov_m2)).sum() >= 1
    assert np.trace(unsure.cov_m2) > np.trace(sure.cov_m2)


def test_one_touch_moves_the_model_along_its_normal_only(cap):
    top = SPHERE_C + np.array([0.0, 0.0, SPHERE_R + 0.004])  # 4 mm above the cap's top
    r = locate(cap, top[None], prior_sigma_m=0.02)
    assert 2.5e-3 < r.offset_m[2] < 4.5e-3 and np.abs(r.offset_m[:2]).max() < 2e-4, r.offset_m
    std = np.sqrt(np.diag(r.cov_m2))
    assert std[0] == pytest.approx(0.02, rel=0.05) and std[2] < 0.5 * std[0]


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"points_m": np.zeros((0, 3))}, "points_m"),
        ({"points_m": [[np.nan, 0.0, 0.0]]}, "points_m"),
        ({"prior_sigma_m": 0.0}, "prior_sigma_m"),
        ({"touch_sigma_m": -1.0}, "touch_sigma_m"),
        ({"iterations": 0}, "iterations"),
    ],
)
def test_bad_input_is_a_clear_value_error(cap, kw, match):
    args = {"points_m": _on_sphere(3, True), "prior_sigma_m": 0.01, **kw}
    with pytest.raises(ValueError, match=match):
        locate(cap, args.pop("points_m"), **args)
    with pytest.raises(ValueError, match="not fitted"):
        locate(GPIS(), _on_sphere(3, True), prior_sigma_m=0.01)

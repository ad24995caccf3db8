"""A noisy cloud's noise, estimated from local plane fits, sets the GP's sigma and the filter's
tolerances (``noise_m="auto"``); ``noise_m=None`` keeps the paper's fixed ones."""

from __future__ import annotations

import numpy as np
import pytest

from gpgrasp.objects import load_object
from gpgrasp.sensing import estimate_noise, sample_surface, save_cloud
from gpgrasp.shape.gpis import GPIS
from gpgrasp.shape.modeling import ViewSpec, model_from_mesh, model_meta, model_source
from gpgrasp.shape.selection import NOISE_SIGMAS, TOL_DISTANCE, TOL_NORMAL_DEG, Tolerances


@pytest.mark.parametrize("sigma_m", [0.0005, 0.002])
def test_noise_of_a_plane_is_recovered(sigma_m):
    rng = np.random.default_rng(3)
    P = np.column_stack([rng.uniform(-0.1, 0.1, (3000, 2)), rng.normal(0.0, sigma_m, 3000)])
    est = estimate_noise(P)
    assert est.noise_m == pytest.approx(sigma_m, rel=0.15)
    assert est.k == 16 and est.radius_m > 0


def test_noise_near_the_point_spacing_reads_low_as_documented():
    rng = np.random.default_rng(3)
    P = np.column_stack([rng.uniform(-0.1, 0.1, (3000, 2)), rng.normal(0.0, 0.004, 3000)])
    assert 0.6 * 0.004 < estimate_noise(P).noise_m < 0.85 * 0.004


def test_a_clean_curved_cloud_reads_little_noise():
    cloud = sample_surface(load_object("sphere").mesh, 1000, np.random.default_rng(0))
    assert estimate_noise(cloud.points).noise_m < 5e-5  # the quadric takes the 5 cm radius


def test_tolerances_widen_to_three_sigma_and_never_shrink():
    base = Tolerances()
    assert (base.tol_distance, base.tol_normal_deg) == (TOL_DISTANCE, TOL_NORMAL_DEG)
    assert base.for_noise(0.001, 1.0) == base  # below the clean-cloud defaults: unchanged
    wide = base.for_noise(0.02, 20.0)
    assert wide.tol_distance == pytest.approx(NOISE_SIGMAS * 0.02)
    assert wide.tol_normal_deg == pytest.approx(NOISE_SIGMAS * 20.0)
    assert base.for_noise(0.0, 60.0).tol_normal_deg == 90.0
    with pytest.raises(ValueError, match="noise_n"):
        base.for_noise(-1.0)


def test_noise_aware_filter_keeps_fewer_points_on_a_noisy_partial_cloud():
    mesh = load_object("cylinder").mesh
    view = ViewSpec(view="partial", noise=0.002, normals="pca")
    fixed = model_from_mesh(mesh, view, points=600, rng=np.random.default_rng(0), eval_points=500)
    aware = model_from_mesh(
        mesh, view, points=600, rng=np.random.default_rng(0), eval_points=500, noise_m="auto"
    )
    assert fixed.noise["noise_source"] == "off" and fixed.gp.sigma == 0.01
    assert aware.noise["noise_source"] == "estimated" and 0.001 < aware.noise["noise_m"] < 0.0025
    assert aware.gp.sigma > 0.01 and aware.noise["tol_distance"] > TOL_DISTANCE
    assert aware.gp.n_train < 0.6 * fixed.gp.n_train
    assert aware.metrics["surface_error_seen_mm"] < 3.0


def test_a_given_noise_is_used_and_the_estimate_recorded():
    mesh = load_object("cylinder").mesh
    res = model_from_mesh(
        mesh,
        ViewSpec(view="partial", noise=0.001, normals="pca"),
        points=300,
        rng=np.random.default_rng(0),
        evaluate=False,
        noise_m=0.003,
    )
    assert res.noise["noise_source"] == "given" and res.noise["noise_m"] == 0.003
    assert res.noise["noise_m_estimated"] < 0.0015
    assert res.gp.sigma == pytest.approx(0.003 / res.gp.scale_, rel=1e-6)


def test_a_cloud_file_records_its_source_and_an_unknown_view(tmp_path):
    cloud = sample_surface(load_object("box").mesh, 300, np.random.default_rng(0))
    save_cloud(tmp_path / "c.ply", cloud)
    res = model_source(tmp_path / "c.ply", points=300, rng=np.random.default_rng(0), noise_m="auto")
    assert res.obj is None  # a cloud has no true shape
    meta = model_meta(res.obj, res, tmp_path / "c.ply", 0)
    assert meta["source"] == "cloud" and meta["files"] == [str(tmp_path / "c.ply")]
    assert meta["view"] == "unknown" and meta["summary"]["noise_source"] == "estimated"
    assert isinstance(res.gp, GPIS)

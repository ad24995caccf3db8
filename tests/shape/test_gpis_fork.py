"""A process forked after a threaded prediction predicts too (its own prediction threads)."""

import multiprocessing as mp

import numpy as np
import pytest

from gpgrasp.objects import make_cylinder
from gpgrasp.sensing import sample_surface
from gpgrasp.shape.gpis import GPIS


def _predict_count(gp):
    return int(np.isfinite(gp.predict(np.zeros((4096, 3))).d).sum())


@pytest.mark.skipif("fork" not in mp.get_all_start_methods(), reason="needs fork")
def test_a_forked_worker_predicts_after_the_parent_used_its_threads(monkeypatch):
    monkeypatch.setenv("GPGRASP_THREADS", "2")
    cloud = sample_surface(make_cylinder(), 60, np.random.default_rng(0))
    gp = GPIS().fit(cloud.points, cloud.normals)
    assert _predict_count(gp) == 4096  # threads started in this process
    with mp.get_context("fork").Pool(1) as pool:
        assert pool.apply_async(_predict_count, (gp,)).get(timeout=60) == 4096

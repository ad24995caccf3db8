"""Fixtures for the execution tests: hand-made cylinder grasps and their configurations (stage 3)."""

from __future__ import annotations

import pytest

from cylinder_grasps import cylinder_grasp
from gpgrasp.ik import configure_grasps
from gpgrasp.ik.collision import SignedDistanceGrid
from gpgrasp.objects import load_object


@pytest.fixture(scope="session")
def allegro_grasp(allegro):
    """A well-placed Allegro grasp: thumb opposite index and middle at +-40 degrees, mid-height,
    configured by the project's own inverse kinematics (the cylinder's mesh as the geometry)."""
    g = cylinder_grasp([180.0, 40.0, -40.0])
    sd = SignedDistanceGrid.from_mesh(load_object("cylinder").mesh)
    (r,) = configure_grasps([g], allegro, signed_distance=sd, table_z_obj=0.0)
    assert r.best is not None and not r.best.collision, "no configuration for the test grasp"
    assert r.best.approach is not None and r.best.approach.clear
    return g, r.best

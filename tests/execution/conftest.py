"""Fixtures for the execution tests: hand-made cylinder grasps and their configurations (stage 3)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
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


def _thumb_beyond(allegro_grasp, beyond_m: float):
    """The well-placed grasp with the thumb's planned contact (normal -x) moved ``beyond_m`` off the
    true surface along its normal, the configuration kept: the thumb reaches its planned point with
    the surface ``beyond_m`` further along its push direction; the other fingers as planned."""
    g, cfg = allegro_grasp
    P = g.contacts_m.copy()
    P[0] += beyond_m * g.normals[0]
    centre = np.array([0.0, 0.0, 0.06])
    return replace(g, contacts_m=P, contacts_n=(P - centre) / 0.07), cfg


@pytest.fixture(scope="session")
def grasp_1cm_beyond(allegro_grasp):
    return _thumb_beyond(allegro_grasp, 0.01)


@pytest.fixture(scope="session")
def grasp_3cm_beyond(allegro_grasp):
    return _thumb_beyond(allegro_grasp, 0.03)

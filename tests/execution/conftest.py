"""Fixtures for the execution tests: hand-made cylinder grasps and their configurations (stage 3)."""

from __future__ import annotations

import numpy as np
import pytest

from gpgrasp.hands import Hand
from gpgrasp.ik import configure_grasps
from gpgrasp.ik.collision import SignedDistanceGrid
from gpgrasp.objects import load_object
from gpgrasp.planning.planner import GraspCandidate

RADIUS_M, HEIGHT_M = 0.035, 0.12  # the built-in cylinder


def cylinder_grasp(angles_deg, z_m: float = 0.06, variance: float = 1e-4) -> GraspCandidate:
    """Contacts on the built-in cylinder's side at ``angles_deg`` about its axis, height ``z_m``.

    ``contacts_n`` uses a GP-like normalization (centre at mid-height, radius 0.07 m), so that the
    simulator recovers a plausible scale from the record.
    """
    a = np.radians(np.asarray(angles_deg, dtype=np.float64))
    n = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=1)
    P = RADIUS_M * n + [0.0, 0.0, z_m]
    centre, scale = np.array([0.0, 0.0, HEIGHT_M / 2]), 0.07
    return GraspCandidate(
        contacts_m=P,
        normals=n,
        contacts_n=(P - centre) / scale,
        variances=np.full(len(a), variance),
        Q_cm=0.0,
        epsilon=0.1,
        phi=np.full(8 * len(a), 1.0 / (8 * len(a))),
        s_thresh=0.03,
        mu=0.8,
        start=0,
        iterations=0,
        seconds=0.0,
        status="hand-made",
        violation=0.0,
    )


def cylinder_signed_distance(points) -> np.ndarray:
    """Exact signed distance (m, negative inside) to the built-in cylinder."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    dr = np.linalg.norm(p[:, :2], axis=1) - RADIUS_M
    dz = np.maximum(-p[:, 2], p[:, 2] - HEIGHT_M)
    inside = np.maximum(dr, dz)
    outside = np.hypot(np.maximum(dr, 0.0), np.maximum(dz, 0.0))
    return np.where((dr < 0) & (dz < 0), inside, outside)


@pytest.fixture(scope="session")
def barrett() -> Hand:
    return Hand.load("barrett")


@pytest.fixture(scope="session")
def allegro() -> Hand:
    return Hand.load("allegro")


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

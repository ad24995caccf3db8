"""Fixtures for the IK tests: the built-in hands and their shipped models, loaded once."""

from __future__ import annotations

import numpy as np
import pytest

from gpgrasp.ik.learning import IKModel


@pytest.fixture(scope="session")
def barrett_ik(barrett) -> IKModel:
    return IKModel.for_hand(barrett)


@pytest.fixture(scope="session")
def allegro_ik(allegro) -> IKModel:
    return IKModel.for_hand(allegro)


@pytest.fixture(scope="session")
def leap_ik(leap) -> IKModel:
    return IKModel.for_hand(leap)


@pytest.fixture(scope="session", params=["barrett", "allegro", "leap"])
def hand_ik(request, barrett, allegro, leap, barrett_ik, allegro_ik, leap_ik):
    """(hand, its shipped IK model) for every built-in hand."""
    models = {"barrett": (barrett, barrett_ik), "allegro": (allegro, allegro_ik), "leap": (leap, leap_ik)}
    return models[request.param]


@pytest.fixture
def random_transform():
    """``random_transform(rng, shift_m=0.3)``: a random rigid transform (uniform rotation)."""
    from scipy.spatial.transform import Rotation

    def draw(rng: np.random.Generator, shift_m: float = 0.3) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = Rotation.random(random_state=rng).as_matrix()
        T[:3, 3] = rng.uniform(-shift_m, shift_m, 3)
        return T

    return draw


@pytest.fixture
def synthetic_grasp(random_transform):
    """``synthetic_grasp(hand, fingers, seed, offset_m, grasp_like=None)``: a GraspCandidate whose
    contacts are the fingertips (and outward normals the flipped pad normals) of a sampled
    configuration (grasp-like with a ``GraspLike``), moved by a random rotation and ``offset_m``;
    returns ``(grasp, joints, hand2obj)``."""
    from gpgrasp.planning.planner import GraspCandidate

    def make(hand, fingers, seed: int, offset_m=(0.0, 0.0, 0.0), grasp_like=None):
        rng = np.random.default_rng(seed)
        s = hand.sample(1, rng, progress=False, grasp_like=grasp_like)
        cols = [s.fingers.index(f) for f in fingers]
        T = random_transform(rng, shift_m=0.0)
        T[:3, 3] = offset_m
        P = s.tips[0, cols] @ T[:3, :3].T + T[:3, 3]
        N = -s.normals[0, cols] @ T[:3, :3].T
        k = len(fingers)
        g = GraspCandidate(
            contacts_m=P,
            normals=N,
            contacts_n=P / 0.1,
            variances=np.full(k, 0.01),
            Q_cm=1.0,
            epsilon=0.1,
            phi=np.full((k, 8), 0.1),
            s_thresh=0.03,
            mu=0.8,
            start=seed,
            iterations=10,
            seconds=0.1,
            status="synthetic",
            violation=0.0,
            gp_scale_m=0.1,
            gp_centre_m=np.zeros(3),
        )
        return g, s.joints[0], T

    return make

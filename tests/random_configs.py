"""Random hand configurations for tests: a rotation and a configuration drawn from a seeded
generator (joints inside the limits, any palm pose within 10 cm of the origin)."""

from __future__ import annotations

import mujoco
import numpy as np

from gpgrasp.ik.configuration import HandConfiguration


def random_rotation(rng) -> np.ndarray:
    """A uniformly random rotation matrix (a normalized Gaussian quaternion)."""
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, q)
    return R.reshape(3, 3)


def random_configuration(hand, rng, fingers=("thumb", "index", "middle")) -> HandConfiguration:
    """A HandConfiguration of ``hand`` placing ``fingers``, joints at random inside the limits."""
    lo, hi = hand.joint_limits.T
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = random_rotation(rng), rng.uniform(-0.1, 0.1, 3)
    k = len(fingers)
    return HandConfiguration(
        hand=hand.name,
        joints=lo + (hi - lo) * rng.uniform(0.1, 0.9, hand.dof),
        hand2obj=T,
        fingers=tuple(fingers),
        likelihood=1.0,
        min_mahalanobis=0.5,
        error_before_m=np.zeros(k),
        error_after_m=np.zeros(k),
        collision=False,
    )

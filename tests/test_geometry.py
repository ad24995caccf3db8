"""The shared rotation helpers (gpgrasp/_geometry.py) against scipy and the cross product."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from gpgrasp._geometry import quat_to_mat, rotation_matrix, skew


def test_rotation_matrix(rng):
    for _ in range(10):
        w = rng.normal(size=3)
        np.testing.assert_allclose(rotation_matrix(w), Rotation.from_rotvec(w).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(rotation_matrix(np.zeros(3)), np.eye(3))


def test_skew_is_the_cross_product_and_batches_like_a_loop(rng):
    v, y = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
    S = skew(v)
    assert S.shape == (5, 3, 3)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", S, y), np.cross(v, y), atol=1e-15)
    for i in range(5):
        np.testing.assert_array_equal(skew(v[i]), S[i])


def test_quat_to_mat_matches_scipy(rng):
    for _ in range(5):
        R = Rotation.random(random_state=rng)
        x, y, z, w = R.as_quat()
        np.testing.assert_allclose(quat_to_mat([w, x, y, z]), R.as_matrix(), atol=1e-12)

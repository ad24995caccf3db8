"""Small rotation helpers shared by every stage: quaternions to matrices, cross-product matrices.

Pure functions on float64 arrays. Quaternions are MuJoCo's ``(w, x, y, z)``.
"""

from __future__ import annotations

import mujoco
import numpy as np

__all__ = ["quat_to_mat", "rotation_matrix", "skew"]


def quat_to_mat(quat) -> np.ndarray:
    """Rotation matrix (3, 3) of a unit quaternion ``(w, x, y, z)`` (MuJoCo's convention)."""
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, np.asarray(quat, dtype=np.float64))
    return R.reshape(3, 3)


def skew(v: np.ndarray) -> np.ndarray:
    """The cross-product matrix [v]x, ``[v]x y = v x y``: (3, 3) for v (3,), (n, 3, 3) for rows (n, 3)."""
    v = np.asarray(v, dtype=np.float64)
    S = np.zeros((*v.shape[:-1], 3, 3))
    S[..., 0, 1], S[..., 0, 2] = -v[..., 2], v[..., 1]
    S[..., 1, 0], S[..., 1, 2] = v[..., 2], -v[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -v[..., 1], v[..., 0]
    return S


def rotation_matrix(w: np.ndarray) -> np.ndarray:
    """Rodrigues: the rotation (3, 3) by angle |w| about w/|w| (first order below 1e-12 rad)."""
    th = float(np.linalg.norm(w))
    K = skew(w)
    if th < 1e-12:
        return np.eye(3) + K
    return np.eye(3) + (np.sin(th) / th) * K + ((1.0 - np.cos(th)) / th**2) * (K @ K)

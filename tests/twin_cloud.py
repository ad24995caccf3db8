"""A cloud the informative-point filter must skip points of (tests/shape, the model command)."""

import numpy as np

from gpgrasp.objects import load_object
from gpgrasp.sensing import sample_surface


def twin_cloud(n: int = 200, every: int = 10, seed: int = 0):
    """Sphere samples plus, for every ``every``-th, a twin at the same place with the opposite
    normal: no GP holds both, and with a tiny sigma (1e-8) the twin's update cannot be factored.
    Returns points, normals and the indices of the twinned samples."""
    cloud = sample_surface(load_object("sphere").mesh, n, np.random.default_rng(seed))
    idx = np.arange(0, n, every)
    P = np.vstack([cloud.points, cloud.points[idx]])
    N = np.vstack([cloud.normals, -cloud.normals[idx]])
    return P, N, idx

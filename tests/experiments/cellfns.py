"""Top-level cell functions for the executor tests (importable by worker processes)."""

import time

import numpy as np


def slow_square(cell: dict) -> dict:
    """A deterministic cell that takes a little while (so that a run can be killed part-way)."""
    time.sleep(float(cell.get("sleep", 0.0)))
    rng = np.random.default_rng(int(cell["seed"]))
    return {"value": float(cell["x"]) ** 2, "draw": float(rng.normal())}

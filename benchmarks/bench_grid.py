"""The GP's signed-distance grid (``SignedDistanceGrid.from_gp``): evaluated in a band against everywhere.

    python benchmarks/bench_grid.py [--json] [--repeats 3] [--seed S]

For each built-in object and the shared meshes (one partial view, 1,000 points, the GP of the
pipeline), the grid of the hand's collision test and of the synthesis' clearance built two ways,
timed alternately in one run: the GP evaluated at every grid point (``coarse=1``, before) and on a
grid twice as sparse plus the band around the surface (``coarse=2``, the default). Columns: the
grid's points, the share of them the band evaluates, the best wall seconds of each and their
ratio, the largest difference of the two grids (0: the same grid). A re-grasp round rebuilds the
grid after every GP update (issue 14: a round under 1 s on 2 cores).

Then the default grid built with the inside's distance transform over the whole grid
(``whole_s``, before 2026-12-21) and over the inside's bounding box (``box_s``, the default),
alternately, their ratio ``box_speedup`` and whether the grids are the same (``box_same``).
"""

from __future__ import annotations

import time

import numpy as np

from _common import emit, parser, shared_objects
from gpgrasp.ik import collision
from gpgrasp.ik.collision import SignedDistanceGrid
from gpgrasp.objects import BUILTIN_OBJECTS, load_object
from gpgrasp.shape.gpis import GPIS
from gpgrasp.shape.modeling import ViewSpec, model_from_mesh


def counted(gp, coarse: int) -> tuple[SignedDistanceGrid, int]:
    """The grid and the number of points the GP was evaluated at."""
    n = [0]
    predict = gp.predict

    def counting(X, *a, **k):
        n[0] += len(X)
        return predict(X, *a, **k)

    gp.predict = counting
    try:
        return SignedDistanceGrid.from_gp(gp, coarse=coarse), n[0]
    finally:
        del gp.predict


def _whole_inside_distance(inside, h):
    from scipy.ndimage import distance_transform_edt

    return distance_transform_edt(inside, sampling=h) - 0.5 * h


def box_against_whole(gp, repeats: int) -> dict:
    """The default grid with the inside's transform over its box against the whole grid."""
    box_fn = collision._inside_distance
    best = {"whole": np.inf, "box": np.inf}
    grids = {}
    try:
        for _ in range(repeats):
            for name, fn in (("whole", _whole_inside_distance), ("box", box_fn)):
                collision._inside_distance = fn
                t = time.perf_counter()
                grids[name] = SignedDistanceGrid.from_gp(gp)
                best[name] = min(best[name], time.perf_counter() - t)
    finally:
        collision._inside_distance = box_fn
    return {
        "whole_s": round(best["whole"], 3),
        "box_s": round(best["box"], 3),
        "box_speedup": round(best["whole"] / best["box"], 2),
        "box_same": bool(np.array_equal(grids["whole"].values_m, grids["box"].values_m)),
    }


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args()
    objects = [(name, name) for name in BUILTIN_OBJECTS]
    objects += shared_objects(["bunny", "mustard", "coffee_can", "cracker_box"])
    rows = []
    for label, source in objects:
        gp = model_from_mesh(
            load_object(source).mesh, ViewSpec(), points=1000, gp=GPIS(),
            rng=np.random.default_rng(args.seed), evaluate=False,
        ).gp  # fmt: skip
        best = {1: np.inf, 2: np.inf}
        for _ in range(args.repeats):
            for coarse in (1, 2):
                t = time.perf_counter()
                SignedDistanceGrid.from_gp(gp, coarse=coarse)
                best[coarse] = min(best[coarse], time.perf_counter() - t)
        every, _ = counted(gp, 1)
        band, n_band = counted(gp, 2)
        rows.append(
            {
                "object": label,
                "grid_points": every.values_m.size,
                "evaluated": round(n_band / every.values_m.size, 3),
                "every_s": round(best[1], 3),
                "band_s": round(best[2], 3),
                "speedup": round(best[1] / best[2], 2),
                "max_diff_m": float(np.abs(band.values_m - every.values_m).max()),
                **box_against_whole(gp, args.repeats),
            }
        )
    emit(
        "SignedDistanceGrid.from_gp: the GP evaluated in a band (coarse=2) against everywhere (coarse=1)",
        list(rows[0]),
        rows,
        args.json,
        {
            "speedup_median": float(np.median([r["speedup"] for r in rows])),
            "max_diff_m": max(r["max_diff_m"] for r in rows),
            "box_speedup_median": float(np.median([r["box_speedup"] for r in rows])),
            "box_same_everywhere": all(r["box_same"] for r in rows),
        },
    )


if __name__ == "__main__":
    main()

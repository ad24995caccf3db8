"""Table 3 of the paper: points kept by the filter, filter and fit seconds, query rate, accuracy.

    python benchmarks/bench_shape.py [--json] [--view partial|full]

For each object: 1,000 raw points from the view, the informative-point filter, the GPIS fit, the
query rate of f_d + f_w + f_cov (points/s, batched; beside it the same queries with scipy's
unblocked ``solve_triangular`` in place of the blocked solve, and the ratio), the rate with the
normal's covariance too (``w_cov=True``) and the surface error on 2,000 fresh true surface points.
The paper's Table 3 (full laser-scanned clouds): 59-71 points kept, 16-25 s of filtering and
0.3-0.5 s of modelling on a 2.4 GHz machine.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.linalg import solve_triangular

from _common import emit, parser, shared_objects
from gpgrasp.objects import load_object
from gpgrasp.shape.modeling import ViewSpec, model_from_mesh

PAPER = {
    "cylinder": (59, 24.51, 0.34),
    "bunny": (71, 24.15, 0.51),
    "spray_bottle": (61, 22.62, 0.28),
    "jug": (71, 16.25, 0.31),
}


class _UnblockedFactor:
    """The solve before the blocked one: scipy's ``solve_triangular`` (LAPACK dtrtrs) on all rows."""

    def __init__(self, L):
        self.L = L

    def forward(self, V):
        V[:] = solve_triangular(self.L, V.T, lower=True, check_finite=False).T
        return V


def query_rate(gp, rng, n=200_000, repeats=3, **kw) -> float:
    q = gp.to_metric(rng.uniform(-1.0, 1.0, size=(n, 3)))
    best = np.inf
    for _ in range(repeats):
        t = time.perf_counter()
        gp.predict(q, **kw)
        best = min(best, time.perf_counter() - t)
    return n / best


def query_rates(gp, rng) -> dict:
    """Blocked and unblocked rates, interleaved so that both see the same machine load."""
    blocked, unblocked = [], []
    for _ in range(2):
        blocked.append(query_rate(gp, rng))
        gp._factor()
        saved, gp._blocked = gp._blocked, _UnblockedFactor(gp.L_)
        try:
            unblocked.append(query_rate(gp, rng))
        finally:
            gp._blocked = saved
    return {
        "query_pts_per_s": round(max(blocked)),
        "unblocked_pts_per_s": round(max(unblocked)),
        "speedup": round(max(blocked) / max(unblocked), 2),
        "w_cov_pts_per_s": round(query_rate(gp, rng, n=50_000, w_cov=True)),
    }


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--view", choices=("full", "partial"), default="full")
    args = p.parse_args()
    objects = [(n, n) for n in ("cylinder", "jug", "spray_bottle")] + shared_objects(["bunny", "mustard"])
    rows = []
    for label, src in objects:
        rng = np.random.default_rng(args.seed)
        obj = load_object(src)
        res = model_from_mesh(obj.mesh, ViewSpec(view=args.view), points=1000, rng=rng)
        paper = PAPER.get(label, (None, None, None))
        rows.append(
            {
                "object": label,
                "raw": len(res.cloud),
                "kept": res.gp.n_train,
                "filter_s": round(res.filter_seconds, 3),
                "fit_s": round(res.fit_seconds, 4),
                **query_rates(res.gp, rng),
                "surface_error_mm": res.metrics["surface_error_mm"],
                "normal_error_deg": res.metrics["normal_error_deg"],
                "var_seen": res.metrics["var_seen"],
                "var_unseen": res.metrics["var_unseen"],
                "paper_kept": paper[0],
                "paper_filter_s": paper[1],
                "paper_fit_s": paper[2],
            }
        )
    emit(f"Table 3 ({args.view} view, 1,000 raw points)", list(rows[0]), rows, args.json)


if __name__ == "__main__":
    main()

"""GPIS.update from touch: the block Cholesky append against a refit on the union.

    python benchmarks/bench_update.py [--json] [--points 100] [--new 10] [--repeats 30]

A GPIS fitted to ``--points`` true surface points of each object gains ``--new`` observations of
one kind: touched points with normals, touched points without, or free-space points 5 mm
outside the surface. ``update_ms`` is the median (``update_min_ms`` the best) of ``--repeats``
updates, each on a fresh copy of the fitted model; ``refit_ms`` the same for a refit from scratch
on the union (``train_covariance``, Cholesky, solve: what update avoids); ``max_diff`` the largest
difference of f_d, f_cov and w_cov between the two at 500 points. ``query_ratio`` is the query
rate (f_d + f_w + f_cov, 50,000 points) of the updated model over that of the refit one: the cost
of gathering right-hand sides into the factor's row order. Target: update under 50 ms for 10 new
points on a 100-point model.
"""

from __future__ import annotations

import copy
import time

import numpy as np
from scipy.linalg import cho_solve, cholesky

from _common import emit, parser
from gpgrasp.objects import load_object
from gpgrasp.sensing import sample_surface
from gpgrasp.shape.gpis import GPIS
from gpgrasp.shape.kernels import train_covariance

KINDS = ("with_normal", "value_only", "outside")


def refit(gp: GPIS) -> GPIS:
    """The same training set factored from scratch in the layout (no row order)."""
    out = copy.copy(gp)
    K = train_covariance(gp.X_, gp.n_surface_, gp.psi_)
    K[np.diag_indices_from(K)] += gp.noise_var_ + gp.jitter_
    out.L_ = np.asfortranarray(cholesky(K, lower=True, check_finite=False))
    out.alpha_ = cho_solve((out.L_, True), gp.y_, check_finite=False)
    out.perm_ = None
    for key in ("_factor_key", "_small_key", "_order_key"):
        out.__dict__.pop(key, None)
    return out


def add(gp: GPIS, kind: str, P, N):
    if kind == "with_normal":
        return gp.update(P, N)
    if kind == "value_only":
        return gp.update(P)
    return gp.update(outside=P + 0.005 * N)


def timed(fn, repeats: int) -> np.ndarray:
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return 1e3 * np.array(out)


def rate(gp: GPIS, q) -> float:
    best = np.inf
    for _ in range(3):
        t = time.perf_counter()
        gp.predict(q, normalized=True)
        best = min(best, time.perf_counter() - t)
    return len(q) / best


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--points", type=int, default=100)
    p.add_argument("--new", type=int, default=10)
    p.add_argument("--repeats", type=int, default=30)
    args = p.parse_args()
    rows = []
    for name in ("sphere", "cylinder", "jug"):
        rng = np.random.default_rng(args.seed)
        mesh = load_object(name).mesh
        cloud = sample_surface(mesh, args.points, rng)
        touch = sample_surface(mesh, args.new, rng)
        gp0 = GPIS().fit(cloud.points, cloud.normals)
        q = rng.uniform(-1.0, 1.0, size=(50_000, 3))
        for kind in KINDS:
            copies = [copy.deepcopy(gp0) for _ in range(args.repeats)]
            it = iter(copies)
            P, N = touch.points, touch.normals
            t_up = timed(lambda it=it, kind=kind, P=P, N=N: add(next(it), kind, P, N), args.repeats)
            gp = copies[-1]
            t_re = timed(lambda gp=gp: refit(gp), args.repeats)
            ref = refit(gp)
            qs = q[:500]
            a, b = gp.predict(qs, normalized=True, w_cov=True), ref.predict(qs, normalized=True, w_cov=True)
            diff = max(float(np.abs(getattr(a, f) - getattr(b, f)).max()) for f in ("d", "cov", "w_cov"))
            rows.append(
                {
                    "object": name,
                    "kind": kind,
                    "n_train": gp0.n_train,
                    "new": args.new,
                    "rows": f"{len(gp0.y_)}->{len(gp.y_)}",
                    "update_ms": round(float(np.median(t_up)), 2),
                    "update_min_ms": round(float(t_up.min()), 2),
                    "refit_ms": round(float(np.median(t_re)), 2),
                    "max_diff": float(f"{diff:.2g}"),
                    "query_ratio": round(rate(gp, q) / rate(ref, q), 3),
                }
            )
    worst = max(r["update_ms"] for r in rows)
    emit(
        f"GPIS.update: {args.new} new points on a {args.points}-point model (median of {args.repeats})",
        list(rows[0]),
        rows,
        args.json,
        {"target_ms": 50.0, "worst_update_ms": worst, "met": worst < 50.0},
    )


if __name__ == "__main__":
    main()

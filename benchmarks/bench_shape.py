"""Table 3 of the paper: points kept by the filter, filter and fit seconds, query rate, accuracy.

    python benchmarks/bench_shape.py [--json] [--view partial|full]
    python benchmarks/bench_shape.py --noise-sweep [--json] [--seed S]

For each object: 1,000 raw points from the view, the informative-point filter, the GPIS fit, the
query rate of f_d + f_w + f_cov (200,000 points in the cube [-1, 1]^3 of the normalized frame, one
``predict`` call: points per wall second, ``query_pts_per_s``, and per CPU second of this process,
``query_cpu_pts_per_s``, the best of 3), the same for the implementation before the
inverse-factor path (``benchmarks/_gpis_before.py``: blocked triangular solves, query-major
arrays), timed alternately in the same run, and their ratios; the rate with the normal's
covariance too (``w_cov=True``) and the surface error on 2,000 fresh true surface points. The
threads of the prediction (``GPGRASP_THREADS``) and of BLAS are printed with the table. Issue 12's
target: 200,000 points/s with about 70 training points on 2 cores.
The paper's Table 3 (full laser-scanned clouds): 59-71 points kept, 16-25 s of filtering and
0.3-0.5 s of modelling on a 2.4 GHz machine.

``--noise-sweep``: one partial view (azimuth 30, elevation 20, 0.6 m) with 0, 1, 2 and 3 mm of
Gaussian depth noise along the rays, its 1,000 points given PCA normals (no true normals, as a
real sensor), modelled twice: with the noise estimated (``noise_m="auto"``: the GP's sigma and the
filter's tolerances set from it) and with the paper's fixed sigma 0.01 and tolerances. Columns:
the estimated noise, points kept, the filter's and the final fit's seconds, noise estimate +
filter + fit as wall and as CPU seconds, and the mean surface error on the seen side and on the
whole true surface (2,000 fresh points). Run it with ``OMP_NUM_THREADS=1`` on a shared machine.
"""

from __future__ import annotations

import copy
import time

import numpy as np

from _common import emit, parser, shared_objects
from _gpis_before import use_before
from gpgrasp.objects import load_object
from gpgrasp.shape.gpis import GPIS, _threads
from gpgrasp.shape.modeling import ViewSpec, evaluate_model, fit_cloud, model_from_mesh, view_cloud

PAPER = {
    "cylinder": (59, 24.51, 0.34),
    "bunny": (71, 24.15, 0.51),
    "spray_bottle": (61, 22.62, 0.28),
    "jug": (71, 16.25, 0.31),
}


def query_times(gp, q, **kw) -> tuple[float, float]:
    """Wall and CPU seconds (this process, every thread) of one ``predict`` of the points ``q``."""
    w, c = time.perf_counter(), time.process_time()
    gp.predict(q, **kw)
    return time.perf_counter() - w, time.process_time() - c


def query_rates(gp, rng, n=200_000, repeats=3) -> dict:
    """Rates of the library's prediction and of the one before it, alternated so that both see the
    same machine load; the best of ``repeats`` each, wall and CPU."""
    q = gp.to_metric(rng.uniform(-1.0, 1.0, size=(n, 3)))
    before = use_before(copy.copy(gp))
    now, old = [], []
    for _ in range(repeats):
        now.append(query_times(gp, q))
        old.append(query_times(before, q))
    wall, cpu = min(t[0] for t in now), min(t[1] for t in now)
    wall_b, cpu_b = min(t[0] for t in old), min(t[1] for t in old)
    w_wall, _ = query_times(gp, q[:50_000], w_cov=True)
    return {
        "query_pts_per_s": round(n / wall),
        "query_cpu_pts_per_s": round(n / cpu),
        "before_pts_per_s": round(n / wall_b),
        "before_cpu_pts_per_s": round(n / cpu_b),
        "speedup_wall": round(wall_b / wall, 2),
        "speedup_cpu": round(cpu_b / cpu, 2),
        "w_cov_pts_per_s": round(50_000 / w_wall),
    }


def threads_used() -> dict:
    """The prediction's threads and BLAS's (library, threads, kernel) as this run had them."""
    from threadpoolctl import threadpool_info

    blas = [
        f"{i['internal_api']} {i.get('version')} {i.get('architecture')}, {i['num_threads']} threads"
        for i in threadpool_info()
        if i["user_api"] == "blas"
    ]
    return {
        "predict_threads": _threads(),
        "blas": blas,
        "note": "with >= 2 chunks per predict thread each chunk runs with 1 BLAS thread",
    }


NOISE_SWEEP_MM = (0.0, 1.0, 2.0, 3.0)


def noise_sweep(objects, seed: int) -> list[dict]:
    """Noise estimate + filter + fit timed as wall and as CPU seconds of this process (with a
    single BLAS thread the CPU time is the wall time of an unloaded core)."""
    rows = []
    for label, src in objects:
        mesh = load_object(src).mesh
        for noise_mm in NOISE_SWEEP_MM:
            view = ViewSpec(view="partial", noise=noise_mm / 1000.0, normals="pca")
            row = {"object": label, "noise_mm": noise_mm}
            for tag, noise_m in (("", "auto"), ("fixed_", None)):
                rng = np.random.default_rng(seed)
                cloud = view_cloud(mesh, view, 1000, rng)
                w0, c0 = time.perf_counter(), time.process_time()
                res = fit_cloud(cloud, GPIS(), noise_m=noise_m)
                wall, cpu = time.perf_counter() - w0, time.process_time() - c0
                poses = view.camera_poses(mesh)
                metrics = evaluate_model(res.gp, mesh, poses, view.intrinsics, 2000, rng)
                if noise_m is not None:
                    row["est_mm"] = round(res.noise["noise_m"] * 1000.0, 3)
                row[f"{tag}kept"] = res.gp.n_train
                row[f"{tag}filter_s"] = round(res.filter_seconds, 3)
                row[f"{tag}fit_s"] = round(res.fit_seconds, 4)
                row[f"{tag}wall_s"] = round(wall, 3)
                row[f"{tag}cpu_s"] = round(cpu, 3)
                row[f"{tag}err_seen_mm"] = metrics["surface_error_seen_mm"]
                row[f"{tag}err_mm"] = metrics["surface_error_mm"]
            rows.append(row)
    return rows


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--view", choices=("full", "partial"), default="full")
    p.add_argument("--noise-sweep", action="store_true", help="partial PCA-normal views, 0-3 mm noise")
    args = p.parse_args()
    objects = [(n, n) for n in ("cylinder", "jug", "spray_bottle")] + shared_objects(["bunny", "mustard"])
    if args.noise_sweep:
        rows = noise_sweep([*objects, *shared_objects(["coffee_can"])], args.seed)
        title = "Noise sweep (one partial view, 1,000 points, PCA normals; estimated noise vs fixed)"
        emit(title, list(rows[0]), rows, args.json)
        return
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
    emit(f"Table 3 ({args.view} view, 1,000 raw points)", list(rows[0]), rows, args.json, threads_used())


if __name__ == "__main__":
    main()

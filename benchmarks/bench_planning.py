"""Table 4 of the paper: grasps found of 1,000 starts, seconds per trial and quality Q, per object;
and the same starts solved with scipy's SLSQP (the easy alternative) for comparison.

    python benchmarks/bench_planning.py [--json] [--starts 1000] [--slsqp-starts 200]

Models are fitted to a partial view (1,000 raw points, the informative-point filter), as the
paper's Table 4 used the partial-view models of Fig. 4. S_thresh = 0.03, mu = 0.8, 8 cone edges.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.optimize import minimize

from _common import emit, parser, shared_objects
from gpgrasp.objects import load_object
from gpgrasp.planning.planner import PlannerSettings, _StartSolver, initial_contacts, plan_grasps
from gpgrasp.shape.modeling import ViewSpec, model_from_mesh

PAPER = {  # Table 4: grasps of 1000, seconds per trial, Q (cm)
    "cylinder": ("797", "17.51 +- 8.03", "0.065 +- 0.064"),
    "bunny": ("864", "18.31 +- 10.25", "0.0104 +- 0.029"),
    "spray_bottle": ("986", "8.46 +- 3.25", "0.013 +- 0.32"),
    "jug": ("914", "26.52 +- 13.58", "0.38 +- 0.75"),
}


def _slsqp_one(nlp, x0: np.ndarray, par: np.ndarray):
    """One SLSQP solve of the planner's NLP (same functions, same exact Jacobian)."""
    cache: dict = {}

    def ev(x):
        key = x.tobytes()
        if key not in cache:
            cache.clear()
            out, J = nlp.evaluate(x[None], par[None])
            cache[key] = (out[0], J[0])
        return cache[key]

    eq, iq = 1 + np.flatnonzero(nlp.eq), 1 + np.flatnonzero(~nlp.eq)
    cons = [
        {"type": "eq", "fun": lambda x: ev(x)[0][eq], "jac": lambda x: ev(x)[1][eq]},
        {"type": "ineq", "fun": lambda x: -ev(x)[0][iq], "jac": lambda x: -ev(x)[1][iq]},
    ]
    bounds = list(zip(nlp.lbx, nlp.ubx, strict=True))
    return minimize(
        lambda x: ev(x)[0][0],
        x0,
        jac=lambda x: ev(x)[1][0],
        method="SLSQP",
        constraints=cons,
        bounds=bounds,
        options={"maxiter": 300, "ftol": 1e-9},
    )


def slsqp_starts(gp, P0, s_thresh: float):
    """Solve each start with scipy's SLSQP and judge it with the planner's own checks."""
    settings = {
        "contacts": P0.shape[1],
        "cone_edges": 8,
        "mu": 0.8,
        "phi_min": None,
        "d_min_m": 0.02,
        "s_thresh": s_thresh,
    }
    solver = _StartSolver(gp, settings)
    nlp = solver.nlp
    records = []
    for i, p0 in enumerate(P0):
        par = nlp.parameters(p0[None], s_thresh)[0]
        x0 = nlp.initial_x(p0[None])[0]
        t0 = time.perf_counter()
        res = _slsqp_one(nlp, x0, par)
        secs = time.perf_counter() - t0
        rec, _ = solver.check(i, res.x, par, bool(res.success), str(res.message), int(res.nit), secs)
        records.append(rec)
    return records


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--starts", type=int, default=1000)
    p.add_argument("--slsqp-starts", type=int, default=200, help="starts also solved with SLSQP")
    p.add_argument("--s-thresh", type=float, default=0.03)
    args = p.parse_args()
    objects = [(n, n) for n in ("cylinder", "jug", "spray_bottle")] + shared_objects(["bunny"])
    rows = []
    for label, src in objects:
        gp = model_from_mesh(
            load_object(src).mesh,
            ViewSpec(view="partial"),
            rng=np.random.default_rng(args.seed),
            evaluate=False,
        ).gp
        res = plan_grasps(
            gp,
            PlannerSettings(
                starts=args.starts, s_thresh=args.s_thresh, seed=args.seed, normal_thresh_deg=None
            ),
        )  # the paper's planner (Table 4)
        s = res.summary()
        n_sl = min(args.slsqp_starts, args.starts)
        P0 = initial_contacts(gp, args.starts, 3, np.random.default_rng(args.seed), "paper")[:n_sl]
        sl = slsqp_starts(gp, P0, args.s_thresh)
        ip_sub = res.starts[:n_sl]
        ip_t = np.median([r.seconds for r in ip_sub])
        sl_t = np.median([r.seconds for r in sl])
        paper = PAPER.get(label, ("", "", ""))
        rows.append(
            {
                "object": label,
                "n_train": gp.n_train,
                "kept_of_starts": f"{s['kept_before_dedup']}/{s['starts']}",
                "distinct": s["grasps"],
                "s_per_trial_median": round(s["seconds_per_trial_median"], 4),
                "s_per_trial": f"{s['seconds_per_trial_mean']:.4f} +- {s['seconds_per_trial_std']:.4f}",
                "Q_cm": "-" if s["Q_cm_mean"] is None else f"{s['Q_cm_mean']:.3f} +- {s['Q_cm_std']:.3f}",
                "max_variance": round(s["max_variance"], 4),
                "wall_s": s["wall_seconds"],
                "slsqp_kept": f"{sum(r.kept for r in sl)}/{n_sl}",
                "ipopt_kept_same_starts": f"{sum(r.kept for r in ip_sub)}/{n_sl}",
                "slsqp_s_median": round(float(sl_t), 4),
                "slsqp_over_ours": round(float(sl_t / ip_t), 2),
                "paper_kept": paper[0],
                "paper_s": paper[1],
                "paper_Q_cm": paper[2],
            }
        )
    emit(
        f"Table 4 (partial-view models, {args.starts} starts, S_thresh {args.s_thresh})",
        list(rows[0]),
        rows,
        args.json,
    )


if __name__ == "__main__":
    main()

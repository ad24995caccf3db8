"""DexGraspBench's judge beside ours (issue 16): the share of realizable Allegro grasps that pass
``--protocol dexgraspbench`` and our own trial, on the same grasps.

Per object (the built-in ones, and the shared meshes where present) and route (``hand``: the
hand-aware synthesis; ``contact``: the paper's contact planning and stage 3): the pipeline's model,
plan and configure stages (``gpgrasp run OBJECT --quick --planner ROUTE``'s, partial view), then
every grasp with a collision-free configuration (what ``gpgrasp export`` writes) run once under
DexGraspBench's protocol (``gpgrasp simulate --protocol dexgraspbench``: the object placed exactly,
the joints moved open-loop, so trials of a grasp agree) and ``--trials`` times under ours
(``--protocol gpgrasp``: pose and friction perturbed; the uncertainty-aware controller, the
robot's mass estimated from its GP). ``--mu`` is the pipeline's planning friction (``gpgrasp run
--mu``): 0.6, their judge's friction, plans for their judge (chosen on seed 1 of the built-in
objects: 27 of 46 grasps passed their judge against 24 of 43 at the default 0.8).

``--rehearse``: the export is the first ``--grasps`` of a pool (the pipeline's realizable grasps
of ``gpgrasp run --grasps POOL``) ranked by their judge on the object the robot believes
(``gpgrasp export --rehearse --grasps 3``;
:func:`~gpgrasp.execution.rehearsal.rehearse_dexgraspbench`), the pool's order breaking ties.
Every grasp of the pool is judged on the true object too, so the row holds their judge's figure
on the whole pool (``dgb_pool``), on the pipeline's first ``--grasps`` (``dgb_first``: the export
without rehearsal), on the grasps that passed the rehearsal (``dgb_passing``) and on the rehearsed
export (``dgb``); our protocol runs on the exported grasps.

    python benchmarks/bench_dgb.py --json [--objects cylinder,jug] [--routes hand,contact] [--trials 3]
                                   [--mu 0.6] [--rehearse [--pool 12]]
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import emit, parser
from bench_touch import BUILTIN, wilson

TARGET = 0.75  # BODex's Allegro figure in simulation, the goal


def _configured(source: str, route: str, args):
    """The pipeline's stages on ``source``; its realizable grasps as ``simulate_grasps`` takes them
    and the GP, or a note where none is realizable."""
    from gpgrasp.execution import realizable_grasps
    from gpgrasp.experiments.pipeline import Pipeline, _Stages
    from gpgrasp.hands import Hand
    from gpgrasp.objects import load_object

    pool = args.pool if args.rehearse else None
    cfg = Pipeline(hand="allegro", planner=route, quick=True, seed=args.seed, mu=args.mu, grasps=pool)
    with tempfile.TemporaryDirectory() as tmp:
        st = _Stages(cfg, load_object(source), Hand.load("allegro"), Path(tmp), False)
        st.model()
        st.plan()
        try:
            st.configure()
        except ValueError as exc:
            return None, st, str(exc)[:80]
    grasps = [(r.index, r.grasp, [r.best]) for r in realizable_grasps(st.configs)]
    return grasps, st, None


def _rehearsed(pool, obj, gp, args):
    """The export of ``pool``: its first ``--grasps`` in the rehearsal's order (their judge on the
    believed object, :func:`~gpgrasp.execution.rehearsal.rehearsal_order`; ties in the pool's
    order), and the row's pool figures: their judge on the true object for every grasp of the
    pool (``pool_true``, 1 = passed, beside the rehearsal's ``pool_believed``), on the pipeline's
    first ``--grasps`` and on the grasps that passed the rehearsal."""
    from gpgrasp.execution import TrialSettings, simulate_grasps
    from gpgrasp.execution.rehearsal import rehearsal_order, rehearse_dexgraspbench

    sq = args.squeeze_m[0]
    believed = rehearse_dexgraspbench("allegro", gp, pool, squeeze_m=sq, workers=args.workers)
    truth = simulate_grasps(
        "allegro", obj, pool, controllers=("uncertainty",), trials=1, seed=args.seed,
        settings=TrialSettings.dexgraspbench(dgb_squeeze_m=sq), workers=args.workers,
    )  # fmt: skip
    by_grasp = {r["grasp"]: r["successes"] for r in truth.results()}
    true = [int(by_grasp.get(g, 0)) for g, _, _ in pool]
    thinks = [int(o["successes"]) for o in believed]
    k = args.grasps
    pool_row = {
        "pool": len(pool),
        "pool_true": true,
        "pool_believed": thinks,
        "dgb_pool": sum(true),
        "first": len(true[:k]),
        "dgb_first": sum(true[:k]),
        "rehearsal_passed": sum(thinks),
        "dgb_passing": sum(t for t, b in zip(true, thinks, strict=True) if b),
        "rehearsal_agrees": sum(t == b for t, b in zip(true, thinks, strict=True)),
    }
    return [pool[i] for i in rehearsal_order(believed)][:k], pool_row


def run_row(label: str, source: str, route: str, args) -> dict:
    from gpgrasp.execution import TrialSettings, simulate_grasps

    t0 = time.perf_counter()
    grasps, st, note = _configured(source, route, args)
    row = {"object": label, "route": route}
    if note is not None:
        return {**row, "grasps": 0, "note": note, "wall_s": round(time.perf_counter() - t0, 1)}
    obj = st._object_source()
    if args.rehearse:
        grasps, pool_row = _rehearsed(grasps, obj, st.gp, args)
        row.update(pool_row)
    # their judge places the object exactly and moves the joints open-loop: one trial per grasp
    protocols = [("ours", TrialSettings(), args.trials)]
    for i, sq in enumerate(args.squeeze_m):
        name = "dgb" if i == 0 else f"dgb_squeeze_{sq:g}"
        protocols.insert(i, (name, TrialSettings.dexgraspbench(dgb_squeeze_m=sq), 1))
    for name, settings, trials in protocols:
        sim = simulate_grasps(
            "allegro", obj, grasps, controllers=("uncertainty",), trials=trials, seed=args.seed,
            settings=settings.knowing(gp=st.gp), workers=args.workers,
        )  # fmt: skip
        ok = int(sum(r.success for r in sim.trials))
        failures: dict = {}
        for r in sim.trials:
            if not r.success:
                failures[r.reason] = failures.get(r.reason, 0) + 1
        row.update({name: ok, f"{name}_trials": len(sim.trials), f"{name}_ci": wilson(ok, len(sim.trials)),
                    f"{name}_failures": failures})  # fmt: skip
    return {**row, "grasps": len(grasps), "wall_s": round(time.perf_counter() - t0, 1)}


def _pool_extra(rows, args) -> dict:
    """With ``--rehearse``: their judge pooled over the rows on the whole pool and on the first
    ``--grasps`` of each (the export without rehearsal), beside the rehearsed export's."""
    if not args.rehearse:
        return {}
    keys = ("pool", "dgb_pool", "first", "dgb_first", "rehearsal_passed", "dgb_passing", "rehearsal_agrees")
    total = {k: sum(r.get(k, 0) for r in rows) for k in keys}
    return {
        "dgb_pool": f"{total['dgb_pool']}/{total['pool']}",
        "dgb_pool_ci": wilson(total["dgb_pool"], total["pool"]),
        "dgb_first": f"{total['dgb_first']}/{total['first']}",
        "dgb_first_ci": wilson(total["dgb_first"], total["first"]),
        "rehearsal_passed": f"{total['rehearsal_passed']}/{total['pool']}",
        "rehearsal_agrees": f"{total['rehearsal_agrees']}/{total['pool']}",
        # the export of only the grasps that passed the rehearsal (none where none did)
        "dgb_passing": f"{total['dgb_passing']}/{total['rehearsal_passed']}",
        "dgb_passing_ci": wilson(total["dgb_passing"], total["rehearsal_passed"]),
        "rows_none_passing": sum(1 for r in rows if r.get("pool") and not r.get("rehearsal_passed")),
    }


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--objects", default=",".join(BUILTIN) + ",shared", help="comma list; 'shared' adds them")
    p.add_argument("--routes", default="hand,contact")
    p.add_argument("--trials", type=int, default=3, help="trials per grasp of our protocol")
    p.add_argument("--workers", type=int, default=None, help="trial worker processes (default all cores)")
    p.add_argument("--mu", type=float, default=0.8,
                   help="the pipeline's planning friction (run --mu; their judge's: 0.6)")  # fmt: skip
    p.add_argument("--squeeze-m", type=lambda v: [float(x) for x in v.split(",")], default=None,
                   help="comma list of their judge's squeeze depths (the export's, m): the first is "
                   "'dgb', each other one 'dgb_squeeze_<value>' (default: the export's own)")  # fmt: skip
    p.add_argument(
        "--rehearse",
        action="store_true",
        help="export the pool's first --grasps by their judge on the GP's shape",
    )
    p.add_argument(
        "--pool", type=int, default=12, help="with --rehearse: the run's realizable grasps (--grasps)"
    )
    p.add_argument(
        "--grasps", type=int, default=3, help="with --rehearse: the grasps exported (the quick run's)"
    )
    args = p.parse_args()
    if args.squeeze_m is None:
        from gpgrasp.formats.dexgraspbench import SQUEEZE_M

        args.squeeze_m = [SQUEEZE_M]
    from bench_synthesis import object_sources

    sources = object_sources(args.objects)
    t0 = time.perf_counter()
    rows = [run_row(label, src, route, args) for label, src in sources for route in args.routes.split(",")]
    by_squeeze = {}
    for i, sq in enumerate(args.squeeze_m):  # every squeeze depth, pooled over the rows
        k = "dgb" if i == 0 else f"dgb_squeeze_{sq:g}"
        ok, n = sum(r.get(k, 0) for r in rows), sum(r.get(k + "_trials", 0) for r in rows)
        by_squeeze[f"{sq:g}"] = f"{ok}/{n}"
    n, m = sum(r.get("dgb_trials", 0) for r in rows), sum(r.get("ours_trials", 0) for r in rows)
    dgb, ours = sum(r.get("dgb", 0) for r in rows), sum(r.get("ours", 0) for r in rows)
    extra = {
        "command": " ".join(sys.argv),
        "planning_mu": args.mu,
        "grasps": sum(r.get("grasps", 0) for r in rows),
        "dgb": f"{dgb}/{n}",
        "dgb_share": round(dgb / n, 3) if n else None,
        "dgb_ci": wilson(dgb, n),
        "ours": f"{ours}/{m}",
        "ours_share": round(ours / m, 3) if m else None,
        "ours_ci": wilson(ours, m),
        "dgb_by_squeeze_m": by_squeeze,
        "target_dgb_share": TARGET,
        **_pool_extra(rows, args),
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    columns = ["object", "route", "pool", "dgb_pool", "first", "dgb_first", "rehearsal_passed", "grasps",
               "dgb", "dgb_ci", "ours", "ours_trials", "ours_ci", "dgb_failures", "ours_failures", "wall_s",
               "note"]  # fmt: skip
    emit("bench_dgb", columns, rows, args.json, extra)


if __name__ == "__main__":
    main()

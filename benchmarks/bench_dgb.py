"""DexGraspBench's judge beside ours (issue 16): the share of realizable Allegro grasps that pass
``--protocol dexgraspbench`` and our own trial, on the same grasps.

Per object (the built-in ones, and the shared meshes where present) and route (``hand``: the
hand-aware synthesis; ``contact``: the paper's contact planning and stage 3): the pipeline's model,
plan and configure stages (``gpgrasp run OBJECT --quick --planner ROUTE``'s, partial view), then
every grasp with a collision-free configuration (what ``gpgrasp export`` writes) run ``--trials``
times under each protocol (``gpgrasp simulate --protocol dexgraspbench|gpgrasp``, the
uncertainty-aware controller, the robot's mass estimated from its GP). DexGraspBench's protocol
places the object exactly, so its trials of a grasp agree; ours perturbs pose and friction.

    python benchmarks/bench_dgb.py --json [--objects cylinder,jug] [--routes hand,contact] [--trials 3]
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

    cfg = Pipeline(hand="allegro", planner=route, quick=True, seed=args.seed)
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


def run_row(label: str, source: str, route: str, args) -> dict:
    from gpgrasp.execution import TrialSettings, simulate_grasps

    t0 = time.perf_counter()
    grasps, st, note = _configured(source, route, args)
    row = {"object": label, "route": route}
    if note is not None:
        return {**row, "grasps": 0, "note": note, "wall_s": round(time.perf_counter() - t0, 1)}
    obj = st._object_source()
    for name, settings in (("dgb", TrialSettings.dexgraspbench()), ("ours", TrialSettings())):
        sim = simulate_grasps(
            "allegro", obj, grasps, controllers=("uncertainty",), trials=args.trials, seed=args.seed,
            settings=settings.knowing(gp=st.gp), workers=args.workers,
        )  # fmt: skip
        ok = int(sum(r.success for r in sim.trials))
        failures: dict = {}
        for r in sim.trials:
            if not r.success:
                failures[r.reason] = failures.get(r.reason, 0) + 1
        row.update({name: ok, f"{name}_ci": wilson(ok, len(sim.trials)), f"{name}_failures": failures})
    n = len(grasps) * args.trials
    return {**row, "grasps": len(grasps), "trials": n, "wall_s": round(time.perf_counter() - t0, 1)}


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--objects", default=",".join(BUILTIN) + ",shared", help="comma list; 'shared' adds them")
    p.add_argument("--routes", default="hand,contact")
    p.add_argument("--trials", type=int, default=3, help="trials per grasp and protocol")
    p.add_argument("--workers", type=int, default=None, help="trial worker processes (default all cores)")
    args = p.parse_args()
    from bench_synthesis import SHARED, _shared

    sources = []
    for name in args.objects.split(","):
        if name == "shared":
            sources += [(n, path) for n in SHARED if (path := _shared(n))]
        elif name in SHARED:
            if path := _shared(name):
                sources.append((name, path))
        else:
            sources.append((name, name))
    t0 = time.perf_counter()
    rows = [run_row(label, src, route, args) for label, src in sources for route in args.routes.split(",")]
    n = sum(r.get("trials", 0) for r in rows)
    dgb, ours = sum(r.get("dgb", 0) for r in rows), sum(r.get("ours", 0) for r in rows)
    extra = {
        "command": " ".join(sys.argv),
        "total_trials": n,
        "dgb": f"{dgb}/{n}",
        "dgb_share": round(dgb / n, 3) if n else None,
        "dgb_ci": wilson(dgb, n),
        "ours": f"{ours}/{n}",
        "ours_share": round(ours / n, 3) if n else None,
        "target_dgb_share": TARGET,
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    columns = ["object", "route", "grasps", "trials", "dgb", "dgb_ci", "ours", "ours_ci", "dgb_failures",
               "ours_failures", "wall_s", "note"]  # fmt: skip
    emit("bench_dgb", columns, rows, args.json, extra)


if __name__ == "__main__":
    main()

"""Touch, learn, re-grasp (issue 14): single-shot success against success after re-grasps with the
touches, and exploratory touches before the first grasp, on partial views.

Per object (the built-in ones, and the shared meshes where present) and hand: the pipeline's
model, plan and configure stages (``gpgrasp run``'s, partial view, ``--s-thresh``, ``--starts``),
then for each of its first ``--grasps`` executed grasps ``--trials`` seeded trials (the run's trial
seeds), each as a chain of :func:`gpgrasp.experiments.regrasp.regrasp` (guarded closing):

* ``single`` / ``after``: the first attempt's success and the final one's after at most
  ``--rounds`` re-grasps, on the same grasps and seeds, each with its Wilson 95 % interval (a
  chain may turn to the run's next ``--alternatives`` planned grasps: the pipeline plans
  ``--grasps`` plus that many, in its order, and the chains start from the first ``--grasps``);
* ``explore``: the success of a chain that spends ``--explore`` exploratory touches before its
  first grasp and then executes once (``explore_gain_per_touch``: its gain over single shot per
  touch spent; ``regrasp_gain_per_touch`` the re-grasp chains' gain per touch they spent);
* ``var_ratio``: the mean over touched chains of the variance at the final contacts after the
  updates over before any touch (target <= 0.5);
* ``round_s``: the median seconds of a round (GP update + re-plan + its configuration; target
  under 1 s on 2 cores), ``probe_s`` of the probe of a re-planned grasp
  (``RegraspOptions.probe_replanned``: its update, and the re-plan where it contradicted the
  plan), ``sim_s`` the simulated seconds of all attempts (exploratory probes and those of the
  re-planned grasps counted at ``PROBE_S`` each), ``wall_s`` the wall time of the row.

``--chains FILE`` writes every chain's attempts in brief (per row: the grasp, the outcome, the
kind of the robot's judgement, :data:`~gpgrasp.experiments.regrasp.REGRASP_KINDS`, and how the
next grasp was found), for the failure analysis the totals do not show. ``--trial-set
FIELD=VALUE`` sets trial settings as ``bench_synthesis.py``'s does (recorded in the JSON).

    python benchmarks/bench_touch.py --json [--objects cylinder,jug] [--hands allegro] [--trials 10]
"""

from __future__ import annotations

import math
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import emit, parser

BUILTIN = ["cylinder", "jug", "spray_bottle", "sphere", "box"]
PROBE_S = 1.0  # a single-finger touch: 3 cm in and out at the guarded search's 2-3 cm/s, about 1 s


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float | None, float | None]:
    """The Wilson score interval of k successes in n trials."""
    if n == 0:
        return None, None
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return round(max(0.0, c - h), 3), round(min(1.0, c + h), 3)


def _stages(source: str, hand: str, args):
    """The pipeline's model, plan and configure stages (files in a throwaway folder)."""
    from gpgrasp.experiments.pipeline import Pipeline, _Stages
    from gpgrasp.hands import Hand
    from gpgrasp.objects import load_object

    # the chains' first grasps, then their alternatives (--planned: as many, without using them)
    grasps = args.planned or args.grasps + args.alternatives
    cfg = Pipeline(hand=hand, s_thresh=args.s_thresh, starts=args.starts, grasps=grasps, seed=args.seed)
    with tempfile.TemporaryDirectory() as tmp:
        st = _Stages(cfg, load_object(source), Hand.load(hand), Path(tmp), False)
        st.model()
        st.plan()
        st.configure()
    return st


def _options(args):
    from gpgrasp.experiments.regrasp import RegraspOptions

    kept = {} if args.keep_held is None else {"keep_held": bool(args.keep_held)}
    if args.slip_m is not None:
        kept["slip_m"] = args.slip_m
    if args.explore_confirmed is not None:
        kept["explore_confirmed"] = bool(args.explore_confirmed)
    if args.locate_sigma_m is not None:
        kept["locate_sigma_m"] = args.locate_sigma_m or None
    if args.locate_min_m is not None:
        kept["locate_min_m"] = args.locate_min_m
    if args.warm_start is not None:
        kept["warm_start"] = bool(args.warm_start)
    if args.sampled is not None:
        kept["sampled"] = args.sampled
    if args.felt_weight is not None:
        kept["felt_weight"] = args.felt_weight or None
    if args.probe_replanned is not None:
        kept["probe_replanned"] = args.probe_replanned
    return RegraspOptions(rounds=args.rounds, **kept)


def run_row(label: str, source: str, hand: str, args) -> dict:
    from bench_synthesis import _settings, robot_settings
    from gpgrasp.execution import trial_seed
    from gpgrasp.experiments.regrasp import regrasp, summarize

    t0 = time.perf_counter()
    try:
        st = _stages(source, hand, args)
    except ValueError as exc:
        return {"object": label, "hand": hand, "note": str(exc)[:80], "wall_s": time.perf_counter() - t0}
    settings = robot_settings({"disturbance": False, **_settings(args.trial_set)}, st.gp)
    obj = st._object_source()
    chains, explored = [], []
    for r in st.selected[: args.grasps]:
        others = [(o.index, o.grasp, o.best) for o in st.selected if o is not r][: args.alternatives]
        for t in range(args.trials):
            common = {
                "controller": args.controller,
                "seed": trial_seed(args.seed, r.index, t),
                "settings": settings,
                "table_z_obj": st._table_z(),
            }
            start = (r.index, r.grasp, r.best)
            chains.append(
                regrasp(st.gp, hand, obj, start, options=_options(args), alternatives=others, **common)
            )
            if args.explore:
                opts = replace(_options(args), rounds=0, explore=args.explore)
                explored.append(regrasp(st.gp, hand, obj, start, options=opts, **common))
    s = summarize(chains)
    n = s["chains"]
    single, after = s["single_shot_successes"], s["successes"]
    ex = sum(c.success for c in explored)
    spent = sum(c.touches_spent for c in chains)
    ex_spent = sum(c.explored for c in explored)
    probed = sum(c.probed for c in chains)
    sim = s["simulated_seconds"] + sum(
        r["simulated_seconds"] for c in explored for r in c.rounds
    ) + PROBE_S * (ex_spent + probed)  # fmt: skip
    return {
        "object": label,
        "hand": hand,
        "trials": n,
        "single": single,
        "single_ci": wilson(single, n),
        "after": after,
        "after_ci": wilson(after, n),
        "gain_pts": round(100.0 * (after - single) / n, 1) if n else None,
        "regrasped": s["regrasped"],
        "touches": spent,
        "regrasp_gain_per_touch": round((after - single) / spent, 4) if spent else None,
        "explore": ex if explored else None,
        "explore_ci": wilson(ex, len(explored)) if explored else None,
        "explore_gain_per_touch": round((ex - single) / ex_spent, 4) if ex_spent else None,
        "var_ratio": None if s["final_variance_ratio"] is None else round(s["final_variance_ratio"], 3),
        "round_s": None if s["round_seconds_median"] is None else round(s["round_seconds_median"], 3),
        "probe_s": None if s["probe_seconds_median"] is None else round(s["probe_seconds_median"], 3),
        "sim_s": round(sim, 1),
        "wall_s": round(time.perf_counter() - t0, 1),
        "reasons": sorted({r["regrasp_kind"] for c in chains for r in c.rounds if r["regrasp_kind"]}),
        "chains": [_chain_digest(c) for c in chains] if args.chains else None,
    }


def _chain_digest(c) -> dict:
    """A chain's attempts in brief (``--chains``): which grasp, how it ended, why it re-grasped."""
    return {
        "grasp": c.grasp,
        "seed": c.seed,
        "success": c.success,
        "rounds": [
            {
                k: r.get(k)
                for k in (
                    "grasp",
                    "success",
                    "reason",
                    "regrasp_kind",
                    "regrasp_reason",
                    "replanned_from",
                    "stopped",
                )
            }
            for r in c.rounds
        ],
    }


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--objects", default=",".join(BUILTIN) + ",shared", help="comma list; 'shared' adds them")
    p.add_argument("--hands", default="allegro,barrett")
    p.add_argument("--trials", type=int, default=10, help="seeded trials per grasp")
    p.add_argument("--grasps", type=int, default=1, help="executed grasps per object and hand")
    p.add_argument("--rounds", type=int, default=2, help="re-grasp rounds at most")
    p.add_argument("--alternatives", type=int, default=2,
                   help="other planned grasps a chain may turn to (0: none)")  # fmt: skip
    p.add_argument("--planned", type=int, default=None,
                   help="grasps the pipeline plans (default --grasps + --alternatives)")  # fmt: skip
    p.add_argument("--explore", type=int, default=2, help="exploratory touches (0: not measured)")
    p.add_argument("--s-thresh", type=float, default=0.10)
    p.add_argument("--keep-held", type=int, choices=(0, 1), default=None,
                   help="RegraspOptions.keep_held (default its own)")  # fmt: skip
    p.add_argument("--slip-m", type=float, default=None, help="RegraspOptions.slip_m (default its own)")
    p.add_argument("--explore-confirmed", type=int, choices=(0, 1), default=None,
                   help="RegraspOptions.explore_confirmed (default its own)")  # fmt: skip
    p.add_argument("--locate-sigma-m", type=float, default=None,
                   help="RegraspOptions.locate_sigma_m (default its own; 0: off)")  # fmt: skip
    p.add_argument("--locate-min-m", type=float, default=None,
                   help="RegraspOptions.locate_min_m (default its own)")  # fmt: skip
    p.add_argument("--warm-start", type=int, choices=(0, 1), default=None,
                   help="RegraspOptions.warm_start (default its own)")  # fmt: skip
    p.add_argument("--sampled", type=int, default=None, help="RegraspOptions.sampled (default its own)")
    p.add_argument("--felt-weight", type=float, default=None,
                   help="RegraspOptions.felt_weight (default its own; 0: off)")  # fmt: skip
    p.add_argument("--probe-replanned", type=int, default=None,
                   help="RegraspOptions.probe_replanned (default its own; 0: off)")  # fmt: skip
    p.add_argument("--starts", type=int, default=60)
    p.add_argument("--chains", default=None, help="write every chain's attempts in brief to this JSON file")
    p.add_argument("--controller", default="uncertainty", choices=("uncertainty", "position"))
    p.add_argument("--trial-set", nargs="+", action="extend", default=[], metavar="FIELD=VALUE",
                   help="TrialSettings fields, e.g. closing_timeout_s=5 or controller.approach_speed=None "
                   "(values read as Python literals)")  # fmt: skip
    args = p.parse_args()
    from bench_synthesis import object_sources

    sources = object_sources(args.objects)
    t0 = time.perf_counter()
    rows = [run_row(label, src, hand, args) for label, src in sources for hand in args.hands.split(",")]
    n = sum(r.get("trials", 0) for r in rows)
    single = sum(r.get("single", 0) for r in rows)
    after = sum(r.get("after", 0) for r in rows)
    ratios = [r["var_ratio"] for r in rows if r.get("var_ratio") is not None]
    rounds = [r["round_s"] for r in rows if r.get("round_s") is not None]
    probes = [r["probe_s"] for r in rows if r.get("probe_s") is not None]
    extra = {
        "command": " ".join(sys.argv),
        "trial_set": list(args.trial_set),
        "total_trials": n,
        "single_shot": f"{single}/{n}",
        "after_regrasps": f"{after}/{n}",
        "gain_points": round(100.0 * (after - single) / n, 1) if n else None,
        "target_gain_points": 25,
        "var_ratio_mean_of_rows": round(sum(ratios) / len(ratios), 3) if ratios else None,
        "round_s_median_of_rows": sorted(rounds)[len(rounds) // 2] if rounds else None,
        "round_s_max_of_rows": max(rounds) if rounds else None,
        "probe_s_median_of_rows": sorted(probes)[len(probes) // 2] if probes else None,
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    columns = ["object", "hand", "trials", "single", "single_ci", "after", "after_ci", "gain_pts",
               "regrasped", "touches", "explore", "explore_ci", "explore_gain_per_touch", "var_ratio",
               "round_s", "probe_s", "sim_s", "wall_s", "reasons"]  # fmt: skip
    if args.chains:
        import json

        digest = [
            {"object": r["object"], "hand": r["hand"], "chains": r.pop("chains")}
            for r in rows
            if "chains" in r
        ]
        Path(args.chains).write_text(json.dumps(digest, indent=1))
    for r in rows:
        r.pop("chains", None)
    emit("bench_touch", columns, rows, args.json, extra)


if __name__ == "__main__":
    main()

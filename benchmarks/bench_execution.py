"""Grasp execution in MuJoCo: trials per second per hand, and Tables 6 and 7 in simulation.

    python benchmarks/bench_execution.py [--json] [--quick] [--trials 10] [--starts 40]
                                         [--objects cylinder spray_bottle jug] [--hands allegro barrett]
                                         [--workers 2] [--throughput-only]

Throughput: a well-placed symmetric grasp of the cylinder per hand (Barrett: f1, f2 at +-60
degrees, f3 opposite; Allegro: thumb opposite index and middle at +-40 degrees), run with both
controllers over the worker processes; trials per second (the issue's target: at least 4 per hand
on 2 cores) and seconds of one trial in one process.

Friction the robot does not know: the same Allegro grasp with the cylinder's true friction swept
0.3-0.9 while the forces are planned at a fixed mu (the default ``assumed_mu`` 0.5, and the
planner's 0.8): % stable after lifting per controller.

Tables 6 and 7: for each object (cylinder, spray bottle, jug, and the mustard bottle and bunny
where ../shared/objects has them), one partial view (the modelling stage's default camera), the
GPIS, grasps planned with S_thresh 0.03, 0.06 and 0.10 (``--starts`` IPOPT starts each); per
band the three grasps with the largest summed variance that get a collision-free configuration;
each executed ``--trials`` times with the uncertainty-aware and the position controller. Table 6
is the percentage of stable grasps of the uncertainty-aware controller per S_thresh, Table 7 the
two controllers at S_thresh 0.03 (the grasps of Table 6's first row), with the paper's values
(real Allegro hand) beside. A last Table 7 row repeats the cylinder from a full view (no unseen
side), a diagnostic of what the partial view costs. The configurations come from stage 3
(``gpgrasp.ik.configure_grasps``: the virtual-frame GMM, the refinement and the planned
approach). For the throughput the Barrett hand's configuration is the IK's closest one with the
acceptance tests off (its pads cannot face the cylinder's side at mid-height): the figure is the
simulator's speed, not a grasp's quality.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import replace

import numpy as np

from _common import emit, machine, parser, shared_objects
from gpgrasp.execution import TrialSettings, simulate_grasps
from gpgrasp.execution.trial import get_scene
from gpgrasp.experiments.execution_tables import TablesOptions, run_tables
from gpgrasp.hands import Hand
from gpgrasp.ik import CollisionOptions, ConfigureOptions, ScreenOptions, configure_grasps
from gpgrasp.ik.collision import SignedDistanceGrid
from gpgrasp.ik.configure import configuration_provider
from gpgrasp.objects import load_object
from gpgrasp.planning.planner import GraspCandidate

PAPER_T6 = {  # uncertainty-aware controller, real Allegro hand, % of 30 trials
    "cylinder": {0.03: 40.0, 0.06: 43.3, 0.10: 30.0},
    "spray_bottle": {0.03: 63.3, 0.06: 33.3, 0.10: 26.7},
    "jug": {0.03: 56.7, 0.06: 30.0, 0.10: 23.3},
}
PAPER_T7 = {"cylinder": (40.0, 16.7), "spray_bottle": (63.3, 10.0), "jug": (56.7, 13.3)}
THROUGHPUT_GRASPS = {"barrett": ([60.0, -60.0, 180.0], 0.06), "allegro": ([180.0, 40.0, -40.0], 0.06)}


def _cylinder_grasp(angles_deg, z_m):
    a = np.radians(angles_deg)
    n = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=1)
    P = 0.035 * n + [0.0, 0.0, z_m]
    return GraspCandidate(
        contacts_m=P,
        normals=n,
        contacts_n=(P - [0.0, 0.0, 0.06]) / 0.07,
        variances=np.full(len(a), 1e-4),
        Q_cm=0.0,
        epsilon=0.1,
        phi=np.full(8 * len(a), 1 / (8 * len(a))),
        s_thresh=0.03,
        mu=0.8,
        start=0,
        iterations=0,
        seconds=0.0,
        status="hand-made",
        violation=0.0,
        gp_scale_m=0.07,
        gp_centre_m=np.array([0.0, 0.0, 0.06]),
    )


def throughput(hand_name: str, trials: int, workers: int) -> dict:
    hand = Hand.load(hand_name)
    angles, z = THROUGHPUT_GRASPS[hand_name]
    grasp = _cylinder_grasp(angles, z)
    sd = SignedDistanceGrid.from_mesh(load_object("cylinder").mesh)
    relaxed = {} if hand_name == "allegro" else {"max_error_m": None, "max_pad_angle_deg": None}
    options = ConfigureOptions(
        screen=ScreenOptions(**relaxed), collision=CollisionOptions(keep_colliding=True)
    )
    (r,) = configure_grasps([grasp], hand, signed_distance=sd, table_z_obj=0.0, options=options)
    if r.best is None:
        return {"hand": hand_name, "trials": 0, "note": "no configuration for the throughput grasp"}
    cfg = r.best
    settings = TrialSettings()
    simulate_grasps(
        hand_name, "cylinder", [(0, grasp, [cfg])], trials=1, workers=1, settings=settings
    )  # warm
    t = time.perf_counter()
    sim = simulate_grasps(hand_name, "cylinder", [(0, grasp, [cfg])], trials=trials, workers=workers)
    wall = time.perf_counter() - t
    t = time.perf_counter()
    one = simulate_grasps(hand_name, "cylinder", [(0, grasp, [cfg])], trials=2, workers=1)
    single = (time.perf_counter() - t) / len(one.trials)
    rates = {r["controller"]: 100.0 * r["successes"] / r["trials"] for r in sim.results()}
    return {
        "hand": hand_name,
        "trials": len(sim.trials),
        "workers": workers,
        "trials_per_s": len(sim.trials) / wall,
        "s_per_trial_1_process": single,
        "relaxed_ik": bool(relaxed),
        "target_trials_per_s": 4.0,
        "stable_unc_%": rates.get("uncertainty"),
        "stable_pos_%": rates.get("position"),
    }


FRICTION_SWEEP = (0.3, 0.5, 0.7, 0.9)


def friction_sweep(trials: int, workers: int, assumed_mu=(0.5, None)) -> list[dict]:
    """The throughput's Allegro cylinder grasp with the object's true friction swept over
    FRICTION_SWEEP (``TrialSettings.friction``; each trial draws +-20 % about it), the forces
    planned at a fixed mu (``assumed_mu``: 0.5, the default, and None, the planner's 0.8): % stable
    after lifting per controller, no disturbances. The robot's mass is the true one (given)."""
    hand = Hand.load("allegro")
    angles, z = THROUGHPUT_GRASPS["allegro"]
    grasp = _cylinder_grasp(angles, z)
    sd = SignedDistanceGrid.from_mesh(load_object("cylinder").mesh)
    (r,) = configure_grasps([grasp], hand, signed_distance=sd, table_z_obj=0.0)
    if r.best is None:
        return []
    rows = []
    for mu in assumed_mu:
        for friction in FRICTION_SWEEP:
            base = TrialSettings(disturbance=False, assumed_mu=mu, friction=friction)
            settings = base.knowing(mass_kg=get_scene("allegro", "cylinder", base).mass_kg)
            sim = simulate_grasps(
                "allegro",
                "cylinder",
                [(0, grasp, [r.best])],
                trials=trials,
                workers=workers,
                settings=settings,
            )
            row = {"assumed_mu": grasp.mu if mu is None else mu, "true_friction": friction}
            for res in sim.results():
                row[f"{res['controller']}_%"] = 100.0 * res["successes"] / res["trials"]
                row[f"{res['controller']}_failures"] = res["failures"]
            rows.append(row)
    return rows


def _cell(cells, obj, hand, s, ctl):
    return next(
        (
            c
            for c in cells
            if c["object"] == obj and c["hand"] == hand and c["s_thresh"] == s and c["controller"] == ctl
        ),
        None,
    )


def _table7_row(cells, obj, label, hands) -> dict:
    """Table 7's figures for one object at S_thresh 0.03: per hand and controller, % stable and
    % passing the disturbances."""
    row = {"object": label}
    for h in hands:
        for ctl, short in (("uncertainty", "unc"), ("position", "pos")):
            c = _cell(cells, obj, h, 0.03, ctl)
            row[f"{h}_{short}_%"] = None if c is None else c["stable_percent"]
            row[f"{h}_{short}_disturb_%"] = None if c is None else c["disturbance_percent"]
    return row


def main() -> int:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--trials", type=int, default=10, help="trials per grasp and controller (default 10)")
    p.add_argument("--starts", type=int, default=40, help="IPOPT starts per S_thresh (default 40)")
    p.add_argument("--objects", nargs="+", default=None, help="objects (default: all available)")
    p.add_argument("--hands", nargs="+", default=["allegro", "barrett"], choices=["allegro", "barrett"])
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    p.add_argument("--quick", action="store_true", help="3 trials, 20 starts, the cylinder only")
    p.add_argument("--throughput-only", action="store_true", help="skip Tables 6 and 7")
    args = p.parse_args()
    if args.quick:
        args.trials, args.starts = 3, 20
        args.objects = args.objects or ["cylinder"]
    objects = (
        [(n, n) for n in args.objects if n in ("cylinder", "spray_bottle", "jug", "sphere", "box")]
        if args.objects
        else [(n, n) for n in ("cylinder", "spray_bottle", "jug")] + shared_objects(["mustard", "bunny"])
    )
    if args.objects:
        objects += shared_objects([n for n in args.objects if n in ("mustard", "bunny")])
    t0 = time.perf_counter()
    thr = [throughput(h, max(10, args.trials), args.workers) for h in args.hands]
    out = {"throughput": thr, "friction_sweep": friction_sweep(args.trials, args.workers)}
    t6, t7 = [], []
    provider = configuration_provider()
    if not args.throughput_only:
        opts = TablesOptions(
            s_thresholds=(0.03, 0.06, 0.10),
            grasps_per_cell=3,
            trials=args.trials,
            starts=args.starts,
            seed=args.seed,
            provider_label=provider.label,
        )
        res = run_tables(objects, args.hands, provider, opts, workers=args.workers)
        cells = res["cells"]
        for label, _ in objects:
            for s in (0.03, 0.06, 0.10):
                row = {"object": label, "S_thresh": s}
                for h in args.hands:
                    c = _cell(cells, label, h, s, "uncertainty")
                    row[f"{h}_unc_%"] = None if c is None else c["stable_percent"]
                    row[f"{h}_grasps"] = None if c is None else c["grasps"]
                row["paper_allegro_unc_%"] = PAPER_T6.get(label, {}).get(s)
                t6.append(row)
            row = _table7_row(cells, label, label, args.hands)
            row["paper_unc_%"], row["paper_pos_%"] = PAPER_T7.get(label, (None, None))
            t7.append(row)
        # diagnostic: the cylinder seen whole (no unseen side), S_thresh 0.03, the same trials
        diag_opts = replace(opts, s_thresholds=(0.03,), view="full")
        diag = run_tables([("cylinder", "cylinder")], args.hands, provider, diag_opts, workers=args.workers)[
            "cells"
        ]
        full = _table7_row(diag, "cylinder", "cylinder (full view)", args.hands)
        full["paper_unc_%"], full["paper_pos_%"] = None, None
        t7.append(full)
        cells = cells + [{**c, "object": "cylinder (full view)"} for c in diag]
        out.update(table6=t6, table7=t7, cells=cells, configurations=provider.label)
    out["seconds"] = time.perf_counter() - t0
    out["settings"] = {
        "trials": args.trials,
        "starts": args.starts,
        "seed": args.seed,
        "workers": args.workers,
    }
    if args.json:
        emit("execution", [], [], True, out)
        return 0
    print(f"execution benchmark ({machine()['cpus']} CPUs, {args.workers} workers)")
    emit("trials per second (symmetric cylinder grasp, both controllers)", list(thr[0]), thr, False)
    sweep = [{k: v for k, v in r.items() if not k.endswith("failures")} for r in out["friction_sweep"]]
    if sweep:
        print()
        emit(
            "% stable vs the true friction, forces planned at a fixed mu (Allegro, cylinder)",
            list(sweep[0]),
            sweep,
            False,
        )
    if not args.throughput_only:
        print(f"\nconfigurations: {provider.label}")
        print(f"{args.trials} trials per grasp and controller, {args.starts} IPOPT starts per S_thresh\n")
        emit("Table 6: % stable grasps, uncertainty-aware controller", list(t6[0]), t6, False)
        print()
        emit(
            "Table 7: % stable grasps at S_thresh 0.03 (and % passing all six disturbances)",
            list(t7[0]),
            t7,
            False,
        )
        print("\nfailures per cell:")
        for c in cells:
            print(
                f"  {c['object']:>12s} {c['hand']:>7s} {c['s_thresh']:.2f} {c['controller']:>11s} "
                f"{c['grasps']} grasps of {c['planned_grasps']} planned: {c['failures']}"
            )
    print(f"\ntotal {out['seconds']:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())

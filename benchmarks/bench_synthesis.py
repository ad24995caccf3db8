"""Hand-aware grasp synthesis (gpgrasp.synthesis) on partial views, both hands.

Per object (the built-in ones, and the shared meshes where present) and hand: one partial view
(the pipeline's default camera), a GPIS, then ``synthesize_grasps`` from ``--seeds`` sampled palm
poses. Figures per row:

* ``pass``: the fraction of started syntheses that end collision-free (the stage-3 test on the
  GP's grid and the table, and no self-collision) with every contact pad within 2 mm of the GP
  surface and in form closure on the GP's normals;
* ``realizable``: of the started syntheses, the fraction that end in a collision-free
  configuration (the hand's links, itself and the table) with every contact pad within
  ``REALIZABLE_PAD_M`` (2 mm) of the GP surface, whatever their closure, variance and normals:
  issue 12's criterion, below the acceptance test's ``pass``, which adds those;
* ``closure_true``: of those, the fraction in frictional form closure on the TRUE mesh's normals
  at the pads' closest points (mu 0.8, the LP of planning/wrenches.py). Only this judge reads the
  true mesh; ``closure_true_smooth`` the same judge on the mesh's smooth normals there (its
  vertex normals interpolated across the closest face, the faces parted at edges sharper than
  ``CREASE_DEG``), a second figure: on a coarse scan a face's normal is off the surface's by
  several degrees (the shared bunny's 8,000 faces: 7 degrees median, 17 at the 90th
  percentile, against its vertex normals, over 2,000 surface samples);
* ``ms_median`` / ``cpu_ms_median``: median wall / CPU (thread) milliseconds per synthesis (one
  seed's solve), BLAS on one thread (wall time counts other users of a shared machine);
* ``paper_tried`` / ``paper_realizable``: the paper's route on the same view and seed: the contact
  planner's grasps (``--starts``) configured by stage 3 (``configure_in_groups``, until 3 are
  realizable), how many grasps it tried and how many got a collision-free configuration. Its
  configurations (colliding ones too) are the synthesis's stage-3 seeds, besides ``--seeds``
  sampled approaches; ``pass_stage3_seeds`` / ``pass_sampled_seeds`` split the pass rate. The
  synthesis is seeded, as the pipeline's hand route, by the first ``STAGE3_MAX_TRIED`` grasps
  stage 3 tried;
* ``lift_hand`` / ``lift_paper`` (with ``--execute TRIALS``): each route's first ``--grasps``
  grasps (the synthesis's ranking; stage 3's realizable ones in the pipeline's order), each
  executed TRIALS times with the uncertainty-aware controller, the robot knowing the GP's mass
  estimate: the fraction of trials that lift and hold (the paper's stable grasp). A row with no
  grasp to execute counts as 0 % in ``lift_*_min_of_rows``; ``failures_*`` count the causes.
  With ``--rehearse R`` each route's first ``--rehearse-max`` grasps are rehearsed R times on the
  GP's own shape (:mod:`gpgrasp.execution.rehearsal`) and the executed ones are the best
  rehearsed (``rehearsal_s`` the seconds it took, per row and route).
  ``--set FIELD=VALUE`` overrides any SynthesisOptions field (e.g. ``clearance_m=0.008``).

    python benchmarks/bench_synthesis.py --json [--seeds 8] [--starts 60] [--objects jug] [--hands barrett]
                                         [--execute 10 [--grasps 3] [--workers 2]]
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import emit, machine, parser

REALIZABLE_PAD_M = 0.002  # issue 12: every contact pad within 2 mm of the GP surface
BUILTIN = ["cylinder", "jug", "spray_bottle", "sphere", "box"]
_SHARED = ["/work/shared/objects", str(Path(__file__).resolve().parents[2] / "shared" / "objects")]
SHARED = {
    "bunny": "stanford_bunny.stl",
    "mustard": "ycb/YcbMustardBottle/textured_simple_reoriented.obj",
    "coffee_can": "ycb/YcbMasterChefCan/textured_simple_reoriented.obj",
    "cracker_box": "ycb/YcbCrackerBox/textured_simple_reoriented.obj",
}


def _shared(name: str) -> str | None:
    for root in _SHARED:
        p = Path(root) / SHARED[name]
        if p.is_file():
            return str(p)
    print(f"note: shared mesh {SHARED[name]} not found, {name} skipped", file=sys.stderr)
    return None


def object_sources(names: str) -> list[tuple[str, str]]:
    """(label, source) of a comma list of objects: built-in names, shared labels, and 'shared' for
    every shared mesh present (the others skipped with a note)."""
    sources = []
    for name in names.split(","):
        if name == "shared":
            sources += [(n, path) for n in SHARED if (path := _shared(n))]
        elif name in SHARED:
            if path := _shared(name):
                sources.append((name, path))
        else:
            sources.append((name, name))
    return sources


#: Faces meeting at more than this keep their own normals in the smooth judge (a box's edges, a
#: cylinder's rims); below it, a scan's facets are smoothed across.
CREASE_DEG = 30.0


def crease_smoothed(obj_mesh):
    """The mesh with its faces parted at edges sharper than :data:`CREASE_DEG`, so that its
    vertex normals average only across smooth surface: the smooth judge's mesh."""
    import trimesh

    return trimesh.graph.smooth_shade(obj_mesh, angle=np.radians(CREASE_DEG), facet_minarea=None)


def true_closure(obj_mesh, gp, contacts_m, mu=0.8, m=8, smooth=False) -> bool:
    """Form closure with the true mesh's normals at the pads' closest points (the judge): the
    closest faces' normals, or with ``smooth`` (``obj_mesh`` from :func:`crease_smoothed`) its
    vertex normals interpolated there."""
    import trimesh

    from gpgrasp.planning.wrenches import form_closure, primitive_wrenches

    closest, _, tri = trimesh.proximity.closest_point(obj_mesh, contacts_m)
    normals = obj_mesh.face_normals[tri]
    if smooth:
        bary = trimesh.triangles.points_to_barycentric(obj_mesh.triangles[tri], closest)
        normals = np.einsum("kj,kjd->kd", bary, obj_mesh.vertex_normals[obj_mesh.faces[tri]])
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return form_closure(primitive_wrenches(gp.to_normalized(contacts_m), normals, mu, m)).closure


def robot_settings(trial_settings, gp):
    """TrialSettings with the ``--trial-set`` overrides ``trial_settings`` and the robot knowing
    the GP's mass estimate."""
    from gpgrasp.execution import TrialSettings

    overrides = (f"{k}={json.dumps(v)}" for k, v in (trial_settings or {}).items())
    return TrialSettings().with_overrides(overrides).knowing(gp=gp)


def execute(hand, source, gp, grasps, trials, seed, workers, trial_settings=None):
    """``trials`` trials of each of ``grasps`` (GraspConfigurations) with the uncertainty-aware
    controller, the robot knowing the GP's mass estimate: ``(successes, trials, failure causes)``."""
    from gpgrasp.execution import simulate_grasps

    if not grasps or trials <= 0:
        return 0, 0, {}
    sim = simulate_grasps(
        hand,
        source,
        [(i, g.grasp, list(g.configurations)) for i, g in enumerate(grasps)],
        controllers=("uncertainty",),
        trials=trials,
        seed=seed,
        settings=robot_settings(trial_settings, gp),
        workers=workers,
    )
    rows = sim.results()
    causes: dict = {}
    for r in rows:
        for k, v in r["failures"].items():
            causes[k] = causes.get(k, 0) + v
    return sum(r["successes"] for r in rows), sum(r["trials"] for r in rows), causes


def rehearsed(hand, gp, table, grasps, trials, seed, workers, trial_settings, mu):
    """``grasps`` (GraspConfigurations) in the order of their rehearsals on the GP's own shape
    (:func:`gpgrasp.execution.rehearsal.rehearse`: the robot's knowledge only), ties as given."""
    from gpgrasp.execution.rehearsal import rehearsal_order, rehearse

    items = [(i, g.grasp, list(g.configurations)) for i, g in enumerate(grasps)]
    settings = robot_settings(trial_settings, gp)
    out = rehearse(hand.name, gp, items, table_z_obj=table, trials=trials, seed=seed, settings=settings,
                   mu=mu, workers=workers)  # fmt: skip
    return [grasps[i] for i in rehearsal_order(out)]


def paper_route(gp, hand, table, starts, sd, seed, opts):
    """The hand route's seeds as the pipeline's (:func:`~gpgrasp.synthesis.stage3_seeds`: the
    first ``STAGE3_MAX_TRIED`` grasps configured, placements of the rest), and the paper's route:
    stage 3 on the planned grasps, the smallest summed variance first, until 3 are realizable
    (the first ``STAGE3_MAX_TRIED`` results are the same grasps, configured once)."""
    from gpgrasp.ik import configure_in_groups
    from gpgrasp.planning.planner import PlannerSettings, plan_grasps
    from gpgrasp.synthesis import stage3_seeds
    from gpgrasp.synthesis.seeds import STAGE3_MAX_TRIED, seeding_options

    settings = PlannerSettings(starts=int(starts), contacts=len(hand.contact_fingers), seed=seed)
    grasps = list(plan_grasps(gp, settings, workers=1).grasps)
    order = sorted(range(len(grasps)), key=lambda i: (float(grasps[i].variances.sum()), i))
    cfgs, results = stage3_seeds(
        gp, hand, table_z_obj=table, grasps=grasps, signed_distance=sd, seed=seed, options=opts, order=order
    )
    missing = 3 - sum(r.best is not None for r in results)
    if missing > 0 and len(order) > STAGE3_MAX_TRIED:
        stage3 = seeding_options(seed)
        results += configure_in_groups(
            grasps,
            hand,
            gp,
            order[STAGE3_MAX_TRIED:],
            missing,
            signed_distance=sd,
            table_z_obj=table,
            options=stage3,
        )
    return cfgs, results


def run_one(label, source, hand, seeds, seed, starts, stage3=True, overrides=None, run=None):
    from threadpoolctl import threadpool_limits

    from gpgrasp.hands import Hand
    from gpgrasp.ik.collision import SignedDistanceGrid
    from gpgrasp.objects import load_object
    from gpgrasp.shape.gpis import GPIS
    from gpgrasp.shape.modeling import ViewSpec, model_from_mesh
    from gpgrasp.synthesis import SynthesisOptions, synthesize_grasps

    obj = load_object(source)
    hand = Hand.load(hand)
    table = float(obj.mesh.bounds[0, 2])
    gp = model_from_mesh(
        obj.mesh, ViewSpec(), points=1000, gp=GPIS(), rng=np.random.default_rng(seed), evaluate=False
    ).gp
    sd = SignedDistanceGrid.from_gp(gp)
    run = run or {}
    n_exec = int(run.get("trials", 0))
    opts = SynthesisOptions(
        seeds=seeds, max_configurations=10**6, plan_approach=n_exec > 0, **(overrides or {})
    )
    cfgs, results, t3 = [], [], 0.0
    if stage3:  # the paper's route on the same view: planned contacts, then stage 3
        t0 = time.perf_counter()
        with threadpool_limits(1, user_api="blas"):
            cfgs, results = paper_route(gp, hand, table, starts, sd, seed, opts)
        t3 = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = synthesize_grasps(
        gp, hand, table_z_obj=table, seeds=cfgs, options=opts, signed_distance=sd, seed=seed
    )
    wall = time.perf_counter() - t0
    passed = list(res.grasps)
    true_ok = [true_closure(obj.mesh, gp, g.grasp.contacts_m) for g in passed]
    smoothed = crease_smoothed(obj.mesh) if passed else None
    smooth_ok = [true_closure(smoothed, gp, g.grasp.contacts_m, smooth=True) for g in passed]
    at = res.attempts
    kinds = {k: [a for a in at if a["seed_kind"] == k] for k in ("stage3", "sampled")}
    realizable = sum(r.best is not None for r in results)
    lifted = {}
    if n_exec:
        from gpgrasp.execution.runner import realizable_grasps

        k, w = int(run.get("grasps", 3)), run.get("workers")
        n_reh, max_reh = int(run.get("rehearse", 0)), int(run.get("rehearse_max", 12))
        for route, pool in (("hand", passed), ("paper", realizable_grasps(results))):
            chosen, reh_s = pool[:k], None
            if n_reh and len(pool) > k:  # rank the first max_reh by the robot's own rehearsals
                t0 = time.perf_counter()
                ts = run.get("trial_settings")
                chosen = rehearsed(hand, gp, table, pool[:max_reh], n_reh, seed, w, ts, opts.mu)[:k]
                reh_s = round(time.perf_counter() - t0, 2)
            ok, n, causes = execute(hand.name, source, gp, chosen, n_exec, seed, w, run.get("trial_settings"))
            lifted[route] = {"grasps": len(chosen), "successes": ok, "trials": n, "failures": causes,
                             "rehearsal_s": reh_s}  # fmt: skip
    return {
        "object": label,
        "hand": hand.name,
        "started": res.started,
        "passed": len(passed),
        "pass": len(passed) / max(res.started, 1),
        "realizable": _realizable(at) / max(res.started, 1),
        "pass_stage3_seeds": _frac(kinds["stage3"]),
        "pass_sampled_seeds": _frac(kinds["sampled"]),
        "started_sampled": len(kinds["sampled"]),
        "closure_true": (sum(true_ok) / len(true_ok)) if true_ok else None,
        "closure_true_smooth": (sum(smooth_ok) / len(smooth_ok)) if smooth_ok else None,
        "ms_median": 1e3 * float(np.median([a["seconds"] for a in at])) if at else None,
        "cpu_ms_median": 1e3 * float(np.median([a["cpu_seconds"] for a in at])) if at else None,
        "paper_tried": len(results),
        "paper_realizable": realizable,
        "paper_rate": realizable / len(results) if results else None,
        "stage3_s": round(t3, 2),
        "attempt_seconds": [a["seconds"] for a in at],
        "attempt_cpu_seconds": [a["cpu_seconds"] for a in at],
        "synthesis_s": round(wall, 2),
        **{
            f"lift_{route}": (v["successes"] / v["trials"] if v["trials"] else None)
            for route, v in lifted.items()
        },
        "execution": lifted,
    }


def _settings(pairs) -> dict:
    """``FIELD=VALUE`` pairs as SynthesisOptions overrides (values as Python literals)."""
    import ast

    out = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep:
            raise SystemExit(f"--set and --trial-set take FIELD=VALUE, got {pair!r}")
        out[key] = ast.literal_eval(value)
    return out


def _median_ms(rows, key):
    secs = [t for r in rows for t in r[key]]
    return 1e3 * float(np.median(secs)) if secs else None


def _realizable(attempts) -> int:
    """How many ``attempts`` ended collision-free with every pad within ``REALIZABLE_PAD_M``."""
    return sum(
        not a["collision"] and not a["self_collision"] and max(a["pad_distance_m"]) <= REALIZABLE_PAD_M
        for a in attempts
    )


def _frac(attempts):
    return sum(a["passed"] for a in attempts) / len(attempts) if attempts else None


def main(argv=None):
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=8, help="sampled approaches per object and hand")
    p.add_argument("--starts", type=int, default=60, help="contact-planner starts of the paper's route")
    p.add_argument("--no-stage3", action="store_true", help="only sampled seeds, no paper's route")
    p.add_argument("--max-nfev", type=int, default=None, help="SynthesisOptions.max_nfev (default its own)")
    p.add_argument(
        "--mu", type=float, default=None, help="SynthesisOptions.mu, the solve's friction (judge: 0.8)"
    )
    p.add_argument(
        "--max-normal-std-deg",
        type=float,
        default=None,
        help="SynthesisOptions.max_normal_std_deg (default off)",
    )
    p.add_argument(
        "--execute",
        type=int,
        default=0,
        metavar="TRIALS",
        help="also execute each route's first --grasps grasps TRIALS times (uncertainty-aware controller)",
    )
    p.add_argument("--grasps", type=int, default=3, help="grasps executed per route (with --execute)")
    p.add_argument(
        "--rehearse",
        type=int,
        default=0,
        metavar="TRIALS",
        help="with --execute, choose each route's --grasps by TRIALS rehearsals of each of its first "
        "--rehearse-max grasps on the GP's own shape (gpgrasp.execution.rehearsal; 0: the given order)",
    )
    p.add_argument("--rehearse-max", type=int, default=12, help="grasps rehearsed per route")
    p.add_argument("--workers", type=int, default=None, help="trial worker processes (default all cores)")
    p.add_argument(
        "--set",
        nargs="+",
        action="extend",
        default=[],
        metavar="FIELD=VALUE",
        help="other SynthesisOptions fields, e.g. clearance_m=0.008 (values read as Python literals)",
    )
    p.add_argument(
        "--trial-set",
        nargs="+",
        action="extend",
        default=[],
        metavar="FIELD=VALUE",
        help="TrialSettings fields for --execute, e.g. guarded=True or "
        "controller.gain_axes='contact' (values read as Python literals)",
    )
    p.add_argument("--objects", nargs="*", default=BUILTIN + list(SHARED))
    p.add_argument("--hands", nargs="*", default=["barrett", "allegro"])
    a = p.parse_args(argv)
    rows = []
    for name in a.objects:
        source = _shared(name) if name in SHARED else name
        if source is None:
            continue
        for hand in a.hands:
            overrides = {"max_normal_std_deg": a.max_normal_std_deg}
            if a.max_nfev is not None:
                overrides["max_nfev"] = a.max_nfev
            if a.mu is not None:
                overrides["mu"] = a.mu
            overrides.update(_settings(a.set))
            run = {
                "trials": a.execute,
                "grasps": a.grasps,
                "workers": a.workers,
                "trial_settings": _settings(a.trial_set),
                "rehearse": a.rehearse,
                "rehearse_max": a.rehearse_max,
            }
            rows.append(
                run_one(name, source, hand, a.seeds, a.seed, a.starts, not a.no_stage3, overrides, run)
            )
            brief = {k: v for k, v in rows[-1].items() if not k.startswith("attempt_") and k != "execution"}
            print(f"{name} {hand}: {brief}", file=sys.stderr, flush=True)
    started = sum(r["started"] for r in rows)
    passed = sum(r["passed"] for r in rows)
    true_n = sum(r["passed"] * (r["closure_true"] or 0.0) for r in rows)
    smooth_n = sum(r["passed"] * (r["closure_true_smooth"] or 0.0) for r in rows)
    ms = [r["ms_median"] for r in rows if r["ms_median"] is not None]
    cpu = [r["cpu_ms_median"] for r in rows if r["cpu_ms_median"] is not None]
    tried = sum(r["paper_tried"] for r in rows)
    extra = {
        "machine": machine(),
        "seeds": a.seeds,
        "starts": a.starts,
        "pass_overall": passed / max(started, 1),
        "realizable_overall": sum(r["realizable"] * r["started"] for r in rows) / max(started, 1),
        "closure_true_overall": (true_n / passed) if passed else None,
        "closure_true_smooth_overall": (smooth_n / passed) if passed else None,
        "ms_median_of_rows": float(np.median(ms)) if ms else None,
        "cpu_ms_median_of_rows": float(np.median(cpu)) if cpu else None,
        "ms_median_of_syntheses": _median_ms(rows, "attempt_seconds"),
        "cpu_ms_median_of_syntheses": _median_ms(rows, "attempt_cpu_seconds"),
        "overrides": {
            "max_nfev": a.max_nfev,
            "max_normal_std_deg": a.max_normal_std_deg,
            "mu": a.mu,
            **_settings(a.set),
        },
        "trial_settings": _settings(a.trial_set),
        "rehearse": a.rehearse,
        "rehearse_max": a.rehearse_max,
        "paper_realizable_overall": (sum(r["paper_realizable"] for r in rows) / tried) if tried else None,
        "rows_with_a_synthesis": sum(r["passed"] > 0 for r in rows),
        "rows_with_a_paper_grasp": sum(r["paper_realizable"] > 0 for r in rows),
    }
    if a.execute:
        for route in ("hand", "paper"):
            ok = sum(r["execution"][route]["successes"] for r in rows)
            n = sum(r["execution"][route]["trials"] for r in rows)
            causes: dict = {}
            for r in rows:
                for k, v in r["execution"][route]["failures"].items():
                    causes[k] = causes.get(k, 0) + v
            extra[f"lift_{route}_overall"] = ok / n if n else None
            extra[f"lift_{route}_trials"] = n
            # rows with no grasp to execute count as 0 % (nothing lifted)
            extra[f"lift_{route}_min_of_rows"] = (
                min((r[f"lift_{route}"] or 0.0) for r in rows) if rows else None
            )
            extra[f"failures_{route}"] = causes
    cols = [
        "object",
        "hand",
        "started",
        "passed",
        "pass",
        "realizable",
        "closure_true",
        "closure_true_smooth",
        "ms_median",
        "cpu_ms_median",
        "paper_tried",
        "paper_realizable",
    ]
    if a.execute:
        cols += ["lift_hand", "lift_paper"]
    emit("hand-aware synthesis, partial views", cols, rows, a.json, extra)


if __name__ == "__main__":
    main()

"""The ``gpgrasp`` command line: argparse only. Each command parses, calls the library, prints.

Errors a user can fix (bad input, missing files) print one line ``gpgrasp: error: ...`` and exit
with status 2; nothing is written in that case.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

COMMANDS: dict = {}


def command(name: str):
    """Register ``fn(subparsers)`` that adds the parser of one sub-command."""

    def deco(fn):
        COMMANDS[name] = fn
        return fn

    return deco


def _print_json(data) -> None:
    from ._io import to_json

    print(to_json(data))


def _check_out(path, *, what: str = "output", folder: bool = False, parents: bool = False) -> Path | None:
    """Fail early (before any work) when an output file or folder cannot be written; None passes.

    Every command that writes checks its outputs here (:func:`gpgrasp._io.check_writable`).
    """
    if path is None:
        return None
    from ._io import check_writable

    return check_writable(path, what=what, folder=folder, parents=parents)


# ----------------------------------------------------------------------------- model
def _add_view_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--view",
        choices=("full", "partial"),
        default="partial",
        help="full surface samples or one depth camera (default: partial)",
    )
    p.add_argument("--azimuth", type=float, default=30.0, help="camera azimuth, degrees (default 30)")
    p.add_argument("--elevation", type=float, default=20.0, help="camera elevation, degrees (default 20)")
    p.add_argument("--distance", type=float, default=0.6, help="camera distance, metres (default 0.6)")
    p.add_argument("--points", type=int, default=1000, help="raw cloud size (default 1000)")
    p.add_argument("--noise", type=float, default=0.0, help="depth noise std, metres (default 0)")
    p.add_argument(
        "--no-filter", action="store_true", help="fit every raw point (no informative-point filter)"
    )
    p.add_argument("--psi-factor", type=float, default=None, help="psi = factor x largest pairwise distance")
    p.add_argument("--sigma", type=float, default=0.01, help="GP output noise (default 0.01)")


def _noise_m(text: str | None) -> float | str | None:
    """``--noise-m``: ``auto`` (estimate), ``none`` (the paper's fixed sigma and tolerances) or metres."""
    if text is None or text == "auto":
        return "auto"
    if text == "none":
        return None
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not (math.isfinite(v) and v >= 0):
        raise ValueError(f"--noise-m must be auto, none or metres >= 0, got {text!r}")
    return v


def build_model(args, rng):
    """Shared by ``model``, ``demo`` and ``run``: the object, its view and the fitted GPIS."""
    from .shape.gpis import GPIS, PSI_FACTOR_DEFAULT
    from .shape.modeling import ViewSpec, model_depth, model_source

    psi_factor = PSI_FACTOR_DEFAULT if args.psi_factor is None else args.psi_factor
    gp = GPIS(sigma=args.sigma, psi_factor=psi_factor)
    noise_m = _noise_m(getattr(args, "noise_m", None))
    sources = args.object if isinstance(args.object, list) else [args.object]
    if getattr(args, "intrinsics", None):
        from .depth import DepthOptions, load_depth_views

        views = load_depth_views(sources, args.intrinsics, args.cam2world, args.mask, args.depth_scale)
        result = model_depth(
            views,
            points=args.points,
            filter=not args.no_filter,
            gp=gp,
            rng=rng,
            noise_m=noise_m,
            options=DepthOptions(table=args.table),
            depth_scale=args.depth_scale,
        )
        return result
    depth_flags = [f for f, v in (("--cam2world", "cam2world"), ("--mask", "mask")) if getattr(args, v, None)]
    if depth_flags or any(Path(s).suffix.lower() == ".png" for s in sources):
        what = ", ".join(depth_flags) if depth_flags else f"depth image {sources[0]}"
        raise ValueError(f"{what} needs --intrinsics K.json (the depth camera's pinhole intrinsics)")
    if len(sources) > 1:
        raise ValueError(
            f"{len(sources)} inputs given: only depth images (with --intrinsics) fuse; give one object"
        )
    view = ViewSpec(
        view=args.view,
        azimuth_deg=args.azimuth,
        elevation_deg=args.elevation,
        distance=args.distance,
        noise=args.noise,
    )
    return model_source(
        sources[0], view, points=args.points, filter=not args.no_filter, gp=gp, rng=rng, noise_m=noise_m
    )


def model_meta(obj, result, args) -> dict:
    from .shape.modeling import model_meta as meta

    source = args.object if not isinstance(args.object, list) else " ".join(map(str, args.object))
    return meta(obj, result, source, args.seed)


def _cmd_model(args) -> int:
    import numpy as np

    out = _check_out(args.out, what="model")
    mesh_out = _check_out(args.mesh, what="surface mesh")
    fig_out = _check_out(args.figure, what="figure")
    if mesh_out is not None and mesh_out.suffix.lower() not in (".ply", ".obj", ".stl"):
        raise ValueError(f"--mesh must end in .ply, .obj or .stl, got {mesh_out.name}")
    rng = np.random.default_rng(args.seed)
    result = build_model(args, rng)
    obj = result.obj
    surface = None
    if mesh_out is not None or fig_out is not None:
        from .shape.meshing import surface_mesh

        surface = surface_mesh(result.gp, resolution=args.resolution)
    # everything is computed: now write
    result.gp.save(out, meta=model_meta(obj, result, args))
    if mesh_out is not None:
        from .shape.meshing import export_surface

        export_surface(surface, mesh_out)
    if fig_out is not None:
        from .shape.meshing import plot_gpis

        label = (
            Path(str(args.object[0])).name if len(args.object) == 1 else f"{len(args.object)} depth images"
        )
        plot_gpis(result.gp, surface, fig_out, title=f"{label} ({result.view_name} view)")
    summary = {"object": " ".join(map(str, args.object)), **result.summary(), "model": str(out)}
    if args.json:
        _print_json(summary)
    else:
        for k, v in summary.items():
            print(f"{k:>18}: {v}")
    return 0


@command("model")
def _add_model(sub) -> None:
    p = sub.add_parser(
        "model",
        help="fit a GP implicit surface to a view of an object (stage 1)",
        description="View OBJECT (a built-in name, a mesh path, or a point cloud "
        ".ply/.xyz/.npy), or read depth images (with --intrinsics), filter the cloud and fit the GPIS.",
    )
    p.add_argument(
        "object",
        nargs="+",
        help="built-in object (cylinder, spray_bottle, jug, sphere, box), mesh or cloud file; "
        "or DEPTH.png|DEPTH.npy ... with --intrinsics (several fuse into one cloud)",
    )
    d = p.add_argument_group("depth images")
    d.add_argument(
        "--intrinsics",
        action="append",
        metavar="K.json",
        help="pinhole intrinsics JSON {fx, fy, cx, cy, width, height}: once, or once per image",
    )
    d.add_argument(
        "--cam2world",
        action="append",
        metavar="T.json",
        help="camera pose JSON (4x4, OpenCV axes): once per image, or one file with a list "
        "(default: identity, the model in the camera frame)",
    )
    d.add_argument(
        "--depth-scale",
        type=float,
        default=0.001,
        help="metres per unit of a 16-bit PNG (default 0.001: millimetres); a float .npy is metres",
    )
    d.add_argument(
        "--mask", action="append", metavar="MASK.png", help="object mask, nonzero = object (per image)"
    )
    d.add_argument(
        "--table",
        choices=("auto", "none"),
        default="auto",
        help="find the table plane by RANSAC and remove it (default auto)",
    )
    p.add_argument(
        "--noise-m",
        default="auto",
        metavar="auto|none|METRES",
        help="the cloud's noise: auto (estimated from local plane fits, default), none (fixed sigma "
        "and tolerances), or metres; it sets the GP's sigma and the filter's tolerances",
    )
    _add_view_args(p)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="model file to write (.npz)")
    p.add_argument(
        "--mesh",
        help="also write the GP surface (.ply with per-vertex variance and normal_std, .obj or .stl)",
    )
    p.add_argument("--figure", help="also write a Fig. 4 style PNG")
    p.add_argument("--resolution", type=int, default=64, help="marching-cubes grid size (default 64)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_model)


# ----------------------------------------------------------------------------- plan
def run_planning(gp, args, *, progress: bool):
    """Shared by ``plan``, ``demo`` and ``run``: multi-start planning on a fitted model."""
    from .planning.planner import PlannerSettings, plan_grasps

    return plan_grasps(
        gp,
        PlannerSettings(
            starts=args.starts,
            s_thresh=args.s_thresh,
            mu=args.mu,
            contacts=args.contacts,
            init=args.init,
            seed=args.seed,
            solver=getattr(args, "solver", "batched"),
            normal_thresh_deg=getattr(args, "normal_thresh", None),
            normal_mode=getattr(args, "normal_mode", "filter"),
            normal_margin_deg=getattr(args, "normal_margin", None),
            margin_mode=getattr(args, "margin_mode", "constraint"),
            min_radius_m=None if getattr(args, "min_radius", None) is None else args.min_radius / 1000.0,
            facing_max_deg=getattr(args, "facing_max", None),
        ),
        workers=args.workers,
        progress=progress,
    )


def _normal_thresh_arg(text: str):
    """``--normal-thresh``: degrees, or ``none`` to lift the cap (checked by _check_normal_thresh)."""
    return None if text.strip().lower() == "none" else float(text)


def _check_normal_thresh(value):
    if value is None:
        return None
    from .planning.planner import check_normal_thresh_deg

    try:
        return check_normal_thresh_deg(value)
    except ValueError as exc:
        raise ValueError(str(exc).replace("normal_thresh_deg", "--normal-thresh")) from None


def _check_normal_margin(value, mu: float):
    """``--normal-margin``: None (the planner's default) or degrees in [0, atan(mu cos(pi/8)))."""
    if value is None:
        return None
    from .planning.planner import check_normal_margin_deg

    try:
        return check_normal_margin_deg(value, mu)
    except ValueError as exc:
        raise ValueError(str(exc).replace("normal_margin_deg", "--normal-margin")) from None


def _add_normal_args(p) -> None:
    p.add_argument(
        "--normal-thresh",
        type=_normal_thresh_arg,
        default=None,
        help="cap on the angular std of each contact's normal, degrees (75 recommended: closure "
        "on the true shape far more often), with the margin and the curvature and facing checks; "
        "'none' (the default): the paper's planner",
    )


def _add_s_thresh_args(p) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--s-thresh", type=float, default=0.03, help="bound on f_cov at the contacts (default 0.03)"
    )
    g.add_argument(
        "--s-thresh-relative",
        type=float,
        default=None,
        metavar="FRACTION",
        help="the bound as a fraction of the GP's prior variance psi^3 (the paper's 0.03 with "
        "psi = D is 0.03 / D^3; see README)",
    )


def _table4(summary: dict) -> str:
    """Table 4's columns: grasps found of starts, seconds per trial, quality Q."""
    q = "-" if summary["Q_cm_mean"] is None else f"{summary['Q_cm_mean']:.3f} +- {summary['Q_cm_std']:.3f}"
    lines = [
        f"{'grasps (kept / starts)':>26}: {summary['kept_before_dedup']} / {summary['starts']}"
        f"  ({summary['grasps']} distinct)",
        f"{'time per trial (s)':>26}: {summary['seconds_per_trial_mean']:.4f} +- "
        f"{summary['seconds_per_trial_std']:.4f}  (median {summary['seconds_per_trial_median']:.4f})",
        f"{'Q (cm)':>26}: {q}",
        f"{'largest contact variance':>26}: {summary['max_variance']:.4f}",
    ]
    if summary.get("reason"):
        lines.append(f"{'note':>26}: {summary['reason']}")
    return "\n".join(lines)


def _cmd_plan(args) -> int:
    from dataclasses import replace

    from ._validation import check_choice, check_int, check_nonnegative, check_positive
    from .formats.grasps import save_grasps
    from .shape.gpis import GPIS

    out = _check_out(args.out, what="grasps file")
    fig_out = _check_out(args.figure, what="figure")
    check_int("--starts", args.starts, minimum=1)
    check_positive("--s-thresh", args.s_thresh)
    if args.s_thresh_relative is not None:
        check_positive("--s-thresh-relative", args.s_thresh_relative)
    _check_normal_thresh(args.normal_thresh)
    check_positive("--mu", args.mu)
    _check_normal_margin(args.normal_margin, args.mu)
    if args.min_radius is not None:
        check_nonnegative("--min-radius", args.min_radius)
    if args.facing_max is not None and not 0.0 < check_positive("--facing-max", args.facing_max) <= 180.0:
        raise ValueError(f"--facing-max must be in (0, 180] degrees, got {args.facing_max!r}")
    check_int("--contacts", args.contacts, minimum=2)
    check_choice("--init", args.init, ("paper", "surface"))
    if args.workers is not None:
        check_int("--workers", args.workers, minimum=1)
    gp = GPIS.load(args.model)
    if args.s_thresh_relative is not None:
        from .experiments.pipeline import s_thresh_absolute

        args.s_thresh = s_thresh_absolute(gp, args.s_thresh_relative)
    result = run_planning(gp, args, progress=not args.json)
    result = replace(result, meta={"model": str(args.model), "model_meta": getattr(gp, "meta_", {})})
    figure = None
    if fig_out is not None:
        from .planning.figure import plot_grasps
        from .shape.meshing import surface_mesh

        best = sorted(result.grasps, key=lambda g: g.Q_cm)
        figure = (surface_mesh(gp, resolution=48), best)
    save_grasps(out, result)
    if figure is not None:
        plot_grasps(figure[0], figure[1], fig_out, title=f"{Path(args.model).name}: best grasps")
    summary = {**result.summary(), "out": str(out)}
    if args.json:
        _print_json(summary)
    else:
        print(_table4(summary))
        print(f"wrote {out}" + (f" and {fig_out}" if fig_out else ""))
    return 0


@command("plan")
def _add_plan(sub) -> None:
    p = sub.add_parser(
        "plan",
        help="plan fingertip contacts on a shape model with IPOPT (stage 2)",
        description="Multi-start contact planning under a shape-uncertainty bound.",
    )
    p.add_argument("model", help="model file from `gpgrasp model` (.npz)")
    p.add_argument("--starts", type=int, default=1000, help="initial guesses (default 1000)")
    _add_s_thresh_args(p)
    p.add_argument("--mu", type=float, default=0.8, help="friction coefficient (default 0.8)")
    _add_normal_args(p)
    p.add_argument(
        "--normal-mode",
        choices=("filter", "constraint"),
        default="filter",
        help="normal cap as a filter on the solutions (default) or as NLP constraints (slower)",
    )
    p.add_argument(
        "--normal-margin",
        type=float,
        default=None,
        metavar="DEG",
        help="closure robust to this much normal error, degrees: friction cones narrowed to "
        "tan(atan(mu cos(pi/8)) - DEG) (default 10 with the normal cap: planner.NORMAL_MARGIN_DEG; "
        "0 with --normal-thresh none)",
    )
    p.add_argument(
        "--margin-mode",
        choices=("constraint", "filter"),
        default="constraint",
        help="narrowed cones in the NLP's closure constraint (default) or as a re-check of the solutions",
    )
    p.add_argument(
        "--min-radius",
        type=float,
        default=None,
        metavar="MM",
        help="least radius of curvature of the GP surface at a contact, mm (default 8 with the "
        "normal cap: planner.MIN_RADIUS_M; 0 lifts it)",
    )
    p.add_argument(
        "--facing-max",
        type=float,
        default=None,
        metavar="DEG",
        help="largest angle between a contact's normal and the nearest observed normal, degrees "
        "(default 90 with the normal cap: planner.FACING_MAX_DEG; 180 lifts it)",
    )
    p.add_argument("--contacts", type=int, default=3, help="number of contacts (default 3)")
    p.add_argument("--init", default="paper", help="initial guesses: paper (ball of radius 0.1) or surface")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: all cores)")
    p.add_argument(
        "--solver",
        choices=("batched", "ipopt"),
        default="batched",
        help="batched interior point finished by IPOPT (default), or IPOPT alone per start",
    )
    p.add_argument("--out", required=True, help="grasps file to write (.json)")
    p.add_argument("--figure", help="also write a Fig. 5 style PNG of the best grasps")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_plan)


# ----------------------------------------------------------------------------- run / demo
def _pipeline_from_args(args):
    from .experiments.pipeline import Pipeline

    return Pipeline(
        hand=args.hand,
        view=args.view,
        azimuth_deg=args.azimuth,
        elevation_deg=args.elevation,
        distance_m=args.distance,
        noise_m=args.noise,
        s_thresh=args.s_thresh,
        s_thresh_relative=args.s_thresh_relative,
        normal_thresh_deg=_check_normal_thresh(args.normal_thresh),
        mu=args.mu,
        normal_turn_deg=args.normal_turn,
        controller=args.controller,
        select=args.select,
        **({} if args.planner is None else {"planner": args.planner}),
        seed=args.seed,
        quick=args.quick,
        starts=args.starts,
        grasps=args.grasps,
        trials=args.trials,
        workers=args.workers,
        mass_kg=_check_mass(args.mass_kg),
        touch=args.touch,
        explore=args.explore,
        rehearse=args.rehearse,
    )


def _check_mass(mass_kg):
    from ._validation import check_positive

    return None if mass_kg is None else check_positive("--mass-kg", mass_kg)


def _add_mass_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--mass-kg",
        type=float,
        default=None,
        help="the object's mass as you know it, for the desired forces (default: estimated from the "
        "GP's volume x 500 kg/m^3, with a wider uncertainty)",
    )


def _print_run(result, as_json: bool) -> None:
    summary = result.summary()
    if as_json:
        _print_json(summary)
        return
    for name, stage in summary["stages"].items():
        figures = ", ".join(
            f"{k} {v}" for k, v in stage.items() if k != "seconds" and not isinstance(v, dict)
        )
        print(f"{name:>10}: {stage['seconds']:7.2f} s  {figures}")
    best = summary["best_grasp"]
    if best is not None:
        rates = ", ".join(f"{c} {r:.0%}" for c, r in best["by_controller"].items())
        print(f"best grasp {best['grasp']}: stable after lifting in {rates} of its trials")
    print(f"wrote {summary['out']}/ ({', '.join(summary['files'])})")


def _cmd_run(args) -> int:
    default = args.out is None
    out = Path(args.out or f"gpgrasp-output/{Path(args.object).stem}")
    # the default gpgrasp-output/ is created on demand; a folder given must have its parent
    _check_out(out, what="result folder", folder=True, parents=default)
    pipeline = _pipeline_from_args(args)
    if default:
        out.parent.mkdir(parents=True, exist_ok=True)
    result = pipeline.run(args.object, out, progress=not args.json)
    _print_run(result, args.json)
    return 0


def _add_pipeline_args(p: argparse.ArgumentParser, *, quick_default: bool, azimuth: float = 30.0) -> None:
    from .experiments.pipeline import PLANNERS

    p.add_argument(
        "--hand", default="allegro", help="allegro, barrett, leap or a hand spec .toml (default allegro)"
    )
    p.add_argument(
        "--view", choices=("partial", "full"), default="partial", help="camera view (default partial)"
    )
    p.add_argument(
        "--azimuth", type=float, default=azimuth, help=f"camera azimuth, degrees (default {azimuth:g})"
    )
    p.add_argument("--elevation", type=float, default=20.0, help="camera elevation, degrees (default 20)")
    p.add_argument("--distance", type=float, default=0.6, help="camera distance, metres (default 0.6)")
    p.add_argument("--noise", type=float, default=0.0, help="depth noise std, metres (default 0)")
    _add_s_thresh_args(p)
    _add_normal_args(p)
    p.add_argument(
        "--mu",
        type=float,
        default=0.8,
        help="friction coefficient the grasps are planned at, both routes (default 0.8)",
    )
    p.add_argument(
        "--normal-turn",
        type=float,
        default=None,
        metavar="DEG",
        help="hand route: reject a synthesized grasp where the GP's normal turns more than DEG "
        "within 5 mm of a rounded pad (default 40: SynthesisOptions.max_normal_spread_deg; 180 lifts "
        "it; flat pads, the Barrett's, are not capped)",
    )
    p.add_argument(
        "--controller",
        choices=("uncertainty", "position", "both"),
        default="both",
        help="finger-closing controller(s) to execute with (default both)",
    )
    p.add_argument(
        "--select",
        choices=("confident", "variance"),
        default="confident",
        help="which planned grasps to execute: the smallest summed variance first (default) or, as the "
        "paper's Tables 6 and 7, the largest",
    )
    p.add_argument(
        "--planner",
        choices=PLANNERS,
        default=None,
        help="stage 3: synthesize hand grasps on the GP seeded by the configured contact grasps "
        "(gpgrasp.synthesis; default hand) or execute those configured contact grasps (the paper's route)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--quick",
        action="store_true",
        default=quick_default,
        help="the quick profile: 100 starts, 3 grasps, 3 trials (default: 1000 starts, 10 trials)",
    )
    p.add_argument("--starts", type=int, default=None, help="planning starts (overrides the profile)")
    p.add_argument("--grasps", type=int, default=None, help="grasps executed (overrides the profile)")
    p.add_argument(
        "--trials", type=int, default=None, help="trials per grasp and controller (overrides the profile)"
    )
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: all cores)")
    _add_mass_arg(p)
    p.add_argument(
        "--touch",
        type=int,
        default=0,
        metavar="N",
        help="re-grasp rounds after a failed or weak closing: the touches update the GP, the grasp is "
        "planned again and executed (default 0: the paper's single shot)",
    )
    p.add_argument(
        "--explore",
        type=int,
        default=0,
        metavar="K",
        help="exploratory single-finger touches before the first grasp, at the planned contacts of "
        "highest variance (default 0)",
    )
    p.add_argument(
        "--rehearse",
        type=int,
        default=0,
        metavar="N",
        help="before execution, try each of the first 12 realizable grasps N times on the object as "
        "the robot believes it (the GP's shape, its assumed mass) and execute the best rehearsed "
        "(default 0: the synthesis's ranking)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON summary")


@command("run")
def _add_run(sub) -> None:
    p = sub.add_parser(
        "run",
        help="the whole pipeline on one object: model, plan, configure, simulate, report",
        description="Camera view -> GPIS -> planning -> hand configurations -> simulated "
        "execution, into one result folder with report.html.",
    )
    p.add_argument("object", help="built-in object or mesh file (OBJ/STL/PLY)")
    p.add_argument("--out", help="result folder (default gpgrasp-output/OBJECT)")
    _add_pipeline_args(p, quick_default=False)
    p.set_defaults(func=_cmd_run)


DEMO_AZIMUTH_DEG = 210.0


def _cmd_demo(args) -> int:
    args.object = "jug"
    _check_out(args.out, what="result folder", folder=True)
    result = _pipeline_from_args(args).run("jug", args.out, progress=not args.json)
    _print_run(result, args.json)
    return 0


@command("demo")
def _add_demo(sub) -> None:
    p = sub.add_parser(
        "demo",
        help="gpgrasp run jug with the quick profile, the camera on the side away from the handle "
        "(azimuth 210), into demo-output/",
    )
    p.add_argument("--out", default="demo-output", help="output folder (default demo-output)")
    # seen from the handle's side (the run default, azimuth 30) the contacts lie where the handle
    # keeps the palm out: few planned grasps get a collision-free Allegro configuration
    _add_pipeline_args(p, quick_default=True, azimuth=DEMO_AZIMUTH_DEG)
    p.set_defaults(func=_cmd_demo)


# ----------------------------------------------------------------------------- simulate
@command("simulate")
def _add_simulate(sub) -> None:
    p = sub.add_parser(
        "simulate",
        help="execute hand configurations in MuJoCo on the true object (stage 4)",
        description=(
            "Run every grasp of CONFIGS.json (its best configuration) on the true shape of OBJECT, "
            "TRIALS times per controller with seeded perturbations (object pose, friction, sensor "
            "noise), and count the stable grasps after lifting (paper Sec. 6.5)."
        ),
    )
    p.add_argument("configs", metavar="CONFIGS.json", help="hand configurations written by the IK stage")
    p.add_argument("--object", required=True, metavar="OBJECT_OR_MESH", help="built-in object or mesh file")
    p.add_argument(
        "--controller",
        choices=("uncertainty", "position", "both"),
        default="both",
        help="finger-closing controller (default: both)",
    )
    p.add_argument("--trials", type=int, default=10, help="trials per grasp and controller (default 10)")
    p.add_argument("--seed", type=int, default=0, help="seed of the trial seeds (default 0)")
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: all cores)")
    p.add_argument("--no-disturbance", action="store_true", help="skip the six-direction disturbance test")
    p.add_argument(
        "--protocol",
        choices=("gpgrasp", "dexgraspbench"),
        default="gpgrasp",
        help="gpgrasp: our trial (default); dexgraspbench: DexGraspBench's judge's settings (no table, "
        "gravity off, 0.1 kg, friction 0.6, pre-grasp -> grasp -> squeeze, six 1 N pushes of 2 s)",
    )
    _add_mass_arg(p)
    p.add_argument(
        "--set",
        metavar="KEY=VALUE",
        action="append",
        default=[],
        help="a trial setting (TrialSettings field, controller.FIELD or scene.FIELD; VALUE as "
        "JSON, else a string), repeatable, e.g. --set grip_slip_margin=0.9 --set "
        "controller.gain_axes=hand",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--animation", metavar="OUT.html", help="also write a plotly replay of one trial")
    p.set_defaults(func=_cmd_simulate)


def _cmd_simulate(args) -> int:
    from .execution import TrialSettings, grasps_to_execute, resolve_hand, simulate_grasps
    from .formats.configurations import load_configurations

    anim = _check_out(args.animation, what="animation")
    if args.trials < 1:
        raise ValueError(f"--trials must be >= 1, got {args.trials}")
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    mass_kg = _check_mass(args.mass_kg)
    data = grasps_to_execute(*load_configurations(args.configs), source=str(args.configs))
    hand = resolve_hand(data["hand"], data.get("model"))
    controllers = ("uncertainty", "position") if args.controller == "both" else (args.controller,)
    if args.protocol == "dexgraspbench":
        if args.animation:
            raise ValueError("--animation is not available with --protocol dexgraspbench")
        settings = TrialSettings.dexgraspbench()
    else:
        settings = TrialSettings(disturbance=not args.no_disturbance)
    settings = settings.with_overrides(args.set)
    if mass_kg is not None:
        settings, mass_note = settings.knowing(mass_kg=mass_kg), "given (--mass-kg)"
    else:  # the robot's mass from the shape model the configurations were planned on
        from dataclasses import replace

        from .execution.knowledge import mass_from_model

        estimate, mass_note = mass_from_model(data.get("model"), relative_to=args.configs)
        if estimate is not None:
            settings = replace(settings, nominal_mass_kg=estimate, nominal_mass_source="estimated")
        else:
            mass_note += f"; the prior {settings.prior_mass_kg:g} kg assumed"
    record = None
    if anim is not None:
        first = next((i for i, _, cfgs in data["grasps"] if cfgs), None)
        if first is None:
            raise ValueError(f"{args.configs} holds no grasp with a configuration: nothing to animate")
        record = (first, controllers[0], 0)
    sim = simulate_grasps(
        hand,
        args.object,
        data["grasps"],
        controllers=controllers,
        trials=args.trials,
        seed=args.seed,
        settings=settings,
        workers=args.workers,
        progress=not args.json,
        record=record,
    )
    if anim is not None:
        from .execution.animation import write_animation

        write_animation(sim.recorded, anim)
    out = sim.to_dict()
    out["configs"] = str(args.configs)
    robot_mass = settings.robot_mass()
    out["robot_mass"] = {"mass_kg": robot_mass[0], "rel_sigma": robot_mass[1], "source": mass_note}
    if anim is not None:
        out["animation"] = str(anim)
    if args.json:
        _print_json(out)
        return 0
    print(f"{sim.hand} on {args.object}: {len(sim.trials)} trials in {sim.seconds:.1f} s")
    print(f"mass assumed by the robot: {robot_mass[0]:.3f} kg +- {100 * robot_mass[1]:.0f} % ({mass_note})")
    print(
        f"{'grasp':>5s} {'controller':>11s} {'stable':>7s} {'disturb.':>8s} {'force N':>8s} "
        f"{'close s':>8s} {'s/trial':>8s}  failures"
    )
    for r in sim.results():
        fails = ", ".join(f"{k} {v}" for k, v in r["failures"].items())
        dist = "-" if r["disturbance_successes"] is None else f"{r['disturbance_successes']}/{r['trials']}"
        print(
            f"{r['grasp']:5d} {r['controller']:>11s} {r['successes']:3d}/{r['trials']:<3d} "
            f"{dist:>8s} {r['mean_contact_force_n']:8.2f} "
            f"{r['closing_seconds']:8.2f} {r['seconds_per_trial']:8.2f}  {fails}"
        )
    for c in controllers:
        rate = sim.success_rate(c)
        if rate is not None:
            print(f"{c}: {100 * rate:.1f} % stable grasps after lifting")
    for r in sim.results():
        for why, n in r["force_fallbacks"].items():
            print(f"grasp {r['grasp']} ({r['controller']}): {n} trial(s) with {why}")
    for s in sim.skipped:
        print(f"grasp {s['grasp']} skipped: {s['reason']}")
    if anim is not None:
        print(f"wrote {anim}")
    return 0


# ----------------------------------------------------------------------------- reproduce / batch
def _executor(args):
    from .experiments.executor import make_executor

    return make_executor(args.ray, args.workers)


def _cmd_reproduce(args) -> int:
    from .experiments.reproduce import reproduce

    gains = None
    if args.gains is not None:
        from .formats.gains import load_gains

        gains = load_gains(args.gains)
    _check_out(args.out, what="output folder", folder=True, parents=True)
    ex = _executor(args)
    try:
        summary = reproduce(
            args.out,
            quick=args.quick,
            executor=ex,
            seed=args.seed,
            progress=not args.json,
            gains=gains,
            planner=args.planner,
        )
    finally:
        ex.close()
    if args.json:
        _print_json(summary)
    else:
        print(
            f"reproduced in {summary['seconds']:.0f} s ({summary['executor']}): {', '.join(summary['files'])}"
        )
        _print_protocol(summary["protocol"])
        print(f"wrote {args.out}/")
    return 0


def _print_protocol(p: dict) -> None:
    """Issue 13's figures of a reproduction, one line each."""

    def pct(v):
        return "-" if v is None else f"{v:.1f} %"

    print(f"S_thresh {p['s_thresh']:g}, stable % per object (unc. / pos.):")
    for label, r in p["per_object_stable_percent"].items():
        print(f"  {label}: {pct(r['uncertainty'])} / {pct(r['position'])}")
    diff = p["difference_points"]
    unc, pos = pct(p["uncertainty_mean_percent"]), pct(p["position_mean_percent"])
    print(
        f"mean over objects: unc. {unc}, pos. {pos}, difference {'-' if diff is None else f'{diff:+.1f}'} "
        "points (paper, real Allegro: 40-63 % vs 10-17 %)"
    )
    tps = p["trials_per_second_per_core"]
    print(
        f"finger missed: {pct(p['finger_missed_percent'])} of {p['trials']} trials "
        f"(stopped short besides: {pct(p.get('finger_stopped_short_percent'))}); "
        f"{'-' if tps is None else f'{tps:.2f}'} trials/s/core"
    )
    print(
        "targets: "
        + ", ".join(
            f"{k}: {'-' if v is None else ('met' if v else 'missed')}" for k, v in p["targets"].items()
        )
    )


def _cmd_tune(args) -> int:
    from .experiments.tuning import tune_controllers, tune_profile

    profile = tune_profile(
        args.profile, candidates=args.candidates, trials=args.trials, grasps=args.grasps, planner=args.planner
    )
    _check_out(args.out, what="output folder", folder=True, parents=True)
    ex = _executor(args)
    try:
        doc = tune_controllers(args.out, profile=profile, seed=args.seed, executor=ex, progress=not args.json)
    finally:
        ex.close()
    if args.json:
        _print_json({k: v for k, v in doc.items() if k != "candidates"})
        return 0
    print(
        f"tuned in {doc['seconds']:.0f} s: {doc['trials']} trials, {profile.candidates} candidates per "
        f"controller, seed {doc['tuning_set']['seed']}"
    )
    for ctl, w in doc["winners"].items():
        lo, hi = w["wilson95_percent"]
        values = ", ".join(f"{k} {v:.4g}" for k, v in w["params"].items())
        print(
            f"  {ctl}: candidate {w['index']} ({values}): {w['successes']}/{w['trials']} stable "
            f"[{lo:.1f}, {hi:.1f}] %"
        )
    print(f"wrote {args.out}/gains.json (use: gpgrasp reproduce --gains {args.out}/gains.json)")
    return 0


def _batch_sources(arg: str) -> list[str]:
    from .objects import MESH_SUFFIXES

    p = Path(arg)
    if p.is_dir():
        files = sorted(str(f) for f in p.iterdir() if f.suffix.lower() in MESH_SUFFIXES)
        if not files:
            raise ValueError(f"{p} holds no mesh files ({', '.join(MESH_SUFFIXES)})")
        return files
    if p.is_file() and p.suffix.lower() in (".txt", ".lst", ".list"):
        lines = [ln.strip() for ln in p.read_text().splitlines() if ln.strip() and not ln.startswith("#")]
        files = [str((p.parent / ln) if not Path(ln).is_absolute() else Path(ln)) for ln in lines]
        missing = [f for f in files if not Path(f).is_file()]
        if missing:
            raise ValueError(f"{p} lists missing files: {', '.join(missing[:3])}")
        if not files:
            raise ValueError(f"{p} lists no mesh files")
        return files
    raise ValueError(f"{arg} is neither a folder of meshes nor a .txt list of mesh paths")


def _cmd_batch(args) -> int:
    from .experiments.reproduce import batch

    sources = _batch_sources(args.objects)
    _check_out(args.out, what="output folder", folder=True, parents=True)
    ex = _executor(args)
    try:
        summary = batch(
            sources,
            args.out,
            hand=args.hand,
            s_thresh=args.s_thresh,
            quick=not args.full,
            executor=ex,
            seed=args.seed,
            progress=not args.json,
        )
    finally:
        ex.close()
    if args.json:
        _print_json(summary)
    else:
        for row in summary["rows"]:
            print(", ".join(f"{k} {v}" for k, v in row.items() if k != "source"))
        print(f"wrote {args.out}/ ({', '.join(summary['files'])}, summary.json)")
    return 0


def _add_executor_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--ray",
        default=None,
        metavar="auto|ADDRESS",
        help="run the cells on Ray: 'auto' starts a local Ray, else an address to join",
    )
    p.add_argument("--workers", type=int, default=None, help="local worker processes (default: all cores)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="print one JSON summary")


@command("reproduce")
def _add_reproduce(sub) -> None:
    from .experiments.pipeline import PLANNERS

    p = sub.add_parser(
        "reproduce",
        help="regenerate the paper's Tables 3-7 and Figures 4-8, 11, 12",
        description="Runs the paper's experiments as resumable cells; rerun to continue.",
    )
    p.add_argument("--quick", action="store_true", help="fewer objects, starts, samples and trials (~10 min)")
    p.add_argument("--out", default="reproduction", help="output folder (default reproduction)")
    p.add_argument(
        "--gains",
        default=None,
        metavar="GAINS.json",
        help="the controllers' tuned parameters (gpgrasp tune-controllers); the tables are then made on "
        "the evaluation set (the shared meshes, other azimuths than the tuning's)",
    )
    p.add_argument(
        "--planner",
        choices=PLANNERS,
        default=None,
        help="stage 3: contact (the paper's route: the planned contacts configured) or hand (the "
        "hand-aware synthesis seeded by them); default contact, or with --gains the route they were "
        "tuned on",
    )
    _add_executor_args(p)
    p.set_defaults(func=_cmd_reproduce)


@command("tune-controllers")
def _add_tune(sub) -> None:
    from .experiments.pipeline import PLANNERS
    from .experiments.protocol import TUNING_SEED

    p = sub.add_parser(
        "tune-controllers",
        help="tune both controllers with the same budget on the tuning set (resumable)",
        description=(
            "Tunes the uncertainty-aware controller (alpha_p, alpha_f, grip_gain) and the PI baseline "
            "(k_iso, k_i, stop_force_n, grip_gain) by the same procedure and budget: N candidate "
            "settings each (the defaults and a seeded log-uniform Latin hypercube), every one run on "
            "the same trials of the built-in objects. Writes OUT/gains.json for gpgrasp reproduce "
            "--gains; rerun to continue an interrupted run."
        ),
    )
    p.add_argument(
        "--profile", default="quick", help="quick (a few minutes on 2 cores) or full (default quick)"
    )
    p.add_argument(
        "--candidates", type=int, default=None, help="settings per controller (overrides the profile)"
    )
    p.add_argument(
        "--trials", type=int, default=None, help="trials per grasp and candidate (overrides the profile)"
    )
    p.add_argument(
        "--grasps", type=int, default=None, help="grasps per object, view and hand (overrides the profile)"
    )
    p.add_argument(
        "--planner",
        choices=PLANNERS,
        default=None,
        help="stage 3's route of the tuning grasps (default the profile's: contact); reproduce --gains "
        "then takes it",
    )
    p.add_argument("--out", default="tuning", help="output folder (default tuning)")
    _add_executor_args(p)
    p.set_defaults(func=_cmd_tune, seed=TUNING_SEED)


@command("batch")
def _add_batch(sub) -> None:
    p = sub.add_parser("batch", help="the pipeline over your own objects (a folder or list of meshes)")
    p.add_argument("objects", help="a folder of meshes (OBJ/STL/PLY) or a .txt file listing mesh paths")
    p.add_argument("--out", required=True, help="output folder (cells.jsonl, batch.md/.csv, summary.json)")
    p.add_argument(
        "--hand", default="allegro", help="allegro, barrett, leap or a hand spec (default allegro)"
    )
    p.add_argument(
        "--s-thresh", type=float, default=0.03, help="bound on f_cov at the contacts (default 0.03)"
    )
    p.add_argument("--full", action="store_true", help="the full profile (1000 starts, 10 trials)")
    _add_executor_args(p)
    p.set_defaults(func=_cmd_batch)


# ----------------------------------------------------------------------------- hand
@command("hand")
def _add_hand(sub) -> None:
    p = sub.add_parser(
        "hand",
        help="hand models: summary, sampled configuration sets, figures",
        description=(
            "Inspect a hand (built-in barrett, allegro or leap, or a spec .toml), sample self-collision-"
            "free configurations uniformly in its joint space (paper Sec. 6.3), or draw it."
        ),
    )
    p.add_argument("hand", metavar="NAME_OR_SPEC", help="barrett, allegro, leap, or a hand spec .toml")
    p.add_argument("--info", action="store_true", help="DOF, limits, fingers, zero-pose tips")
    p.add_argument("--sample", type=int, metavar="N", help="sample N collision-free poses")
    p.add_argument("--out", metavar="SAMPLES.npz", help="where --sample writes its samples")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--figure", metavar="FIG.png", help="draw the hand (at --pose or a random pose)")
    p.add_argument("--pose", metavar="Q1,Q2,...", help="actuated joint angles in radians for --figure")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_run_hand)


def _run_hand(args) -> int:

    import numpy as np

    from ._io import to_json
    from .hands import Hand

    if args.sample is not None and not args.out:
        raise ValueError("--sample needs --out SAMPLES.npz")
    if args.out and args.sample is None:
        raise ValueError("--out goes with --sample N")
    if args.pose and not args.figure:
        raise ValueError("--pose goes with --figure FIG.png")
    if args.sample is not None and args.sample < 1:
        raise ValueError(f"--sample must be >= 1, got {args.sample}")
    _check_out(args.out, what="samples file")
    _check_out(args.figure, what="figure")
    hand = Hand.load(args.hand)
    result: dict = {"hand": hand.name}
    lines: list[str] = []
    if args.info or not (args.sample or args.figure):
        info = hand.info()
        result.update(info)
        lines.append(
            f"{hand.name}: {hand.dof} actuated DOF, fingers {', '.join(hand.fingers)} "
            f"(3-contact default: {', '.join(hand.contact_fingers)})"
        )
        lines.append(f"  {'joint':12s} {'lower':>8s} {'upper':>8s}  (rad)")
        for name, (lo, hi) in zip(info["joint_names"], info["joint_limits"], strict=True):
            lines.append(f"  {name:12s} {lo:8.4f} {hi:8.4f}")
        for c in info["couplings"]:
            off = f"{c['offset']:+g} " if c["offset"] else ""
            lines.append(f"  coupled: {c['joint']} = {off}{c['ratio']:g} * {c['follows']}")
        lines.append("  fingertips at the zero pose (palm frame, m):")
        for f, x in info["fingertips_zero_pose_m"].items():
            lines.append(f"  {f:12s} {x[0]:8.4f} {x[1]:8.4f} {x[2]:8.4f}")
    if args.sample is not None:
        samples = hand.sample(args.sample, args.seed, progress=True)
        samples.save(args.out)
        result.update(
            samples=len(samples),
            rejected_fraction=samples.rejected_fraction,
            seconds=samples.meta["seconds"],
            seed=args.seed,
            out=str(args.out),
        )
        lines.append(
            f"kept {len(samples)} configurations of {hand.name}, rejected "
            f"{100 * samples.rejected_fraction:.1f} % of the draws, "
            f"{samples.meta['seconds']:.1f} s -> {args.out}"
        )
    if args.figure:
        from .hands.figure import draw_hand

        if args.pose:
            try:
                q = np.array([float(v) for v in args.pose.split(",")])
            except ValueError:
                raise ValueError(f"--pose must be comma-separated numbers, got {args.pose!r}") from None
        else:
            q = hand.sample(1, np.random.default_rng(args.seed), progress=False).joints[0]
        draw_hand(hand, q, args.figure)
        result.update(figure=str(args.figure), pose=hand.check_joints(q)[0].tolist())
        lines.append(f"drew {hand.name} at q = {np.round(q, 3).tolist()} -> {args.figure}")
    print(to_json(result) if args.json else "\n".join(lines))
    return 0


# ----------------------------------------------------------------------------- train-ik
@command("train-ik")
def _add_train_ik(sub) -> None:
    p = sub.add_parser(
        "train-ik",
        help="train the virtual-frame GMM hand inverse kinematics of a hand (stage 3)",
        description=(
            "Sample self-collision-free configurations of a hand, encode them as G = (Theta, L, N) "
            "(paper eq. 18), choose the number of Gaussians by BIC and fit the mixture by EM "
            "(paper Sec. 4.1 and 6.3). Writes a versioned .npz and a BIC plot (Fig. 6 b/d)."
        ),
    )
    p.add_argument(
        "--hand", required=True, metavar="NAME_OR_SPEC", help="barrett, allegro, leap, or a spec .toml"
    )
    p.add_argument("--samples", type=int, default=1_000_000, help="configurations drawn (default 10^6)")
    p.add_argument(
        "--train-fraction",
        type=float,
        default=0.4,
        help="first part that trains, the rest tests (default 0.4)",
    )
    p.add_argument("--components", default="auto", metavar="auto|M", help="m, or auto: the smallest BIC")
    p.add_argument(
        "--m-grid", default="5:60:5", metavar="LO:HI:STEP", help="m values BIC compares (default 5:60:5)"
    )
    p.add_argument(
        "--bic-samples",
        type=int,
        default=20_000,
        help="training configurations of each BIC fit (default 20000)",
    )
    p.add_argument(
        "--fit-samples",
        type=int,
        default=None,
        help="training configurations of the final EM fit (default: the whole training set)",
    )
    p.add_argument(
        "--cv", type=int, default=0, metavar="K", help="K-fold cross-validation among the best by BIC"
    )
    p.add_argument("--fingers", default=None, help="comma-separated contact fingers (default: the hand's)")
    p.add_argument(
        "--grasp-like",
        action="store_true",
        help="sample only grasp-like configurations: the contact pads face each other (paper Sec. 6.3)",
    )
    p.add_argument(
        "--pad-angle",
        type=float,
        default=90.0,
        metavar="DEG",
        help="grasp-like: largest angle of a pad normal from the direction to the fingertips' centroid",
    )
    p.add_argument(
        "--max-radius",
        type=float,
        default=0.08,
        metavar="M",
        help="grasp-like: largest fingertip distance from their centroid, metres (0: no limit)",
    )
    p.add_argument(
        "--hold-fraction",
        type=float,
        default=0.8,
        metavar="F",
        help="grasp-like: a ball of F x the smallest fingertip-centroid distance must fit (0: no test)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, metavar="IK.npz", help="model file to write")
    p.add_argument("--figure", metavar="BIC.png", help="BIC plot (default: beside --out, *-bic.png)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_run_train_ik)


def _parse_grid(text: str) -> list[int]:
    try:
        if ":" in text:
            lo, hi, step = (int(v) for v in text.split(":"))
            if step < 1 or lo < 1 or hi < lo:
                raise ValueError
            return list(range(lo, hi + 1, step))
        return [int(v) for v in text.split(",")]
    except ValueError:
        raise ValueError(
            f"--m-grid must be LO:HI:STEP or M1,M2,... of positive integers, got {text!r}"
        ) from None


def _run_train_ik(args) -> int:
    from ._io import to_json
    from .hands import Hand
    from .ik.figure import plot_bic
    from .ik.learning import TrainRecipe, command_line, train_ik

    out = _check_out(args.out, what="IK model")
    if out.suffix.lower() != ".npz":
        raise ValueError(f"--out must end in .npz, got {out.name}")
    fig = _check_out(args.figure or out.with_name(out.stem + "-bic.png"), what="BIC figure")
    comps = args.components
    if comps != "auto":
        try:
            comps = int(comps)
        except ValueError:
            raise ValueError(f"--components must be 'auto' or an integer, got {comps!r}") from None
    grid = _parse_grid(args.m_grid)
    hand = Hand.load(args.hand)
    argv = ["train-ik", "--hand", args.hand, "--samples", args.samples, "--components", args.components]
    argv += [
        "--m-grid",
        args.m_grid,
        "--bic-samples",
        args.bic_samples,
        "--train-fraction",
        args.train_fraction,
    ]
    if args.fit_samples is not None:
        argv += ["--fit-samples", args.fit_samples]
    if args.cv:
        argv += ["--cv", args.cv]
    if args.fingers:
        argv += ["--fingers", args.fingers]
    grasp_like = None
    if args.grasp_like:
        from .hands.grasp_like import GraspLike

        grasp_like = GraspLike(
            max_pad_angle_deg=args.pad_angle,
            max_radius_m=args.max_radius or None,
            hold_fraction=args.hold_fraction or None,
        )
        argv += ["--grasp-like", "--pad-angle", args.pad_angle, "--max-radius", args.max_radius]
        argv += ["--hold-fraction", args.hold_fraction]
    argv += ["--seed", args.seed, "--out", args.out]
    recipe = TrainRecipe(
        samples=args.samples,
        train_fraction=args.train_fraction,
        components=comps,
        m_grid=grid,
        bic_samples=args.bic_samples,
        fit_samples=args.fit_samples,
        cv_folds=args.cv,
        seed=args.seed,
        fingers=args.fingers,
        grasp_like=grasp_like,
    )
    model = train_ik(hand, recipe, progress=True, command=command_line(argv))
    model.save(out)
    plot_bic(model, fig)
    meta = model.meta
    summary = {
        **model.summary(),
        "bic": meta["bic"],
        "mae_mean_rad": meta["mae_mean_rad"],
        "out": str(out),
        "figure": str(fig),
    }
    if args.json:
        print(to_json(summary))
        return 0
    print(
        f"{hand.name}: m = {model.n_components} Gaussians over G = (Theta, L, N) of "
        f"{', '.join(model.fingers)}"
    )
    samp = meta.get("sampling") or {}
    if samp.get("kind") == "grasp-like":
        print(f"  grasp-like sampling {samp['test']}: {samp['passed_fraction']:.3f} of the draws passed")
    print(
        f"  data: {meta['samples']} samples, {meta['n_train']} train "
        f"({meta['fit_samples']} in the final fit), "
        f"{meta['n_test']} test, seed {meta['seed']}"
    )
    if meta["bic"]:
        print("  BIC: " + ", ".join(f"m={m}: {v:.4g}" for m, v in meta["bic"].items()))
    print("  held-out mean absolute joint error (rad):")
    for name, v in meta["mae_rad"].items():
        print(f"    {name:12s} {v:.3f}")
    print(f"  {meta['seconds']['total']:.1f} s -> {out}, {fig}")
    return 0


# ----------------------------------------------------------------------------- ik
@command("ik")
def _add_ik(sub) -> None:
    p = sub.add_parser(
        "ik",
        help="hand configurations for planned grasps (stage 3)",
        description=(
            "For every grasp of GRASPS.json query the learned hand IK for all assignments of "
            "contacts to fingers (paper Sec. 4.2), draw candidate postures from the learned "
            "p(Theta | L, N), refine the best (fingertips, pad alignment, clearance from the GP's "
            "object and the table), keep those that fit and do not collide, and write CONFIGS.json."
        ),
    )
    p.add_argument("grasps", metavar="GRASPS.json", help="planned grasps (the planner's output)")
    p.add_argument(
        "--hand", required=True, metavar="NAME_OR_SPEC", help="barrett, allegro, leap, or a spec .toml"
    )
    p.add_argument("--ik", metavar="IK.npz", help="IK model (default: the built-in one of the hand)")
    p.add_argument(
        "--model", required=True, metavar="MODEL.npz", help="the GP shape model the grasps were planned on"
    )
    p.add_argument("--out", required=True, metavar="CONFIGS.json", help="configurations file to write")
    p.add_argument("--refine", choices=("lm", "cobyla", "none"), default="lm", help="refinement (default lm)")
    p.add_argument(
        "--keep-colliding",
        action="store_true",
        help="also list the configurations that hit the GP surface (collision: true), after the others",
    )
    p.add_argument(
        "--table-z",
        type=float,
        default=None,
        metavar="Z",
        help="height of the table in the object frame (metres): the hand stays above it",
    )
    # defaults None: the library's (gpgrasp.ik.options.ScreenOptions), read in _run_ik
    p.add_argument(
        "--samples",
        type=int,
        default=None,
        help="joint vectors drawn from p(Theta | L, N) per assignment (default: ScreenOptions.samples, 64)",
    )
    p.add_argument(
        "--candidates",
        type=int,
        default=None,
        help="most refinements per grasp (default: ScreenOptions.candidates, 6)",
    )
    p.add_argument(
        "--paper",
        action="store_true",
        help="the paper's query only: feasible assignments (f < 2), the mean of eq. 23, no draws",
    )
    p.add_argument("--figure", metavar="F.png", help="draw the hand on the GP surface (Figs. 11-12)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_run_ik)


def _run_ik(args) -> int:
    from dataclasses import replace

    from ._io import to_json
    from .formats.configurations import save_configurations
    from .formats.grasps import load_grasps
    from .hands import Hand
    from .ik.configure import configure_grasps, resolve_ik_model
    from .ik.options import CollisionOptions, ConfigureOptions, ScreenOptions
    from .shape.gpis import GPIS
    from .shape.meshing import surface_mesh

    out = _check_out(args.out, what="configurations")
    fig = _check_out(args.figure, what="figure")
    grasps = load_grasps(args.grasps)
    gp = GPIS.load(args.model)
    hand = Hand.load(args.hand)
    ks = sorted({g.k for g in grasps})
    model = resolve_ik_model(hand, args.ik, ks[0] if ks else None)
    surface = surface_mesh(gp)
    defaults = ConfigureOptions()
    samples = defaults.screen.samples if args.samples is None else args.samples
    options = ConfigureOptions(
        screen=ScreenOptions(
            samples=0 if args.paper else samples,
            candidates=defaults.screen.candidates if args.candidates is None else args.candidates,
            infeasible="skip" if args.paper else "refine",
        ),
        refine=None if args.refine == "none" else replace(defaults.refine, method=args.refine),
        collision=CollisionOptions(keep_colliding=args.keep_colliding),
    )
    results = configure_grasps(
        grasps,
        hand,
        gp,
        model,
        surface=surface,
        table_z_obj=args.table_z,
        options=options,
        progress=not args.json,
    )
    ik_path = args.ik if args.ik else f"built-in ({hand.name})"
    save_configurations(
        out,
        results,
        hand,
        model_path=args.model,
        grasps_file=args.grasps,
        ik_model=model,
        extra={"ik_file": str(ik_path)},
    )
    if fig is not None:
        from .ik.figure import plot_configurations

        plot_configurations(hand, results, fig, surface=surface)
    per = [r.summary() for r in results]
    n_ok = sum(1 for r in results if r.best is not None)
    summary = {
        "hand": hand.name,
        "ik": str(ik_path),
        "grasps_in": len(results),
        "feasible": sum(r.feasible for r in results),
        "with_configurations": n_ok,
        "out": str(out),
        "figure": None if fig is None else str(fig),
        "grasps": per,
    }
    if args.json:
        print(to_json(summary))
        return 0
    print(
        f"{hand.name}: {len(results)} grasps, {summary['feasible']} feasible, "
        f"{n_ok} with collision-free configurations"
    )
    head = ("grasp", "feasible", "configs", "err before", "err after", "colliding", "s")
    print("  " + " ".join(f"{h:>{w}s}" for h, w in zip(head, (5, 8, 7, 10, 10, 9, 7), strict=True)))
    for r in per:
        eb = "-" if r["fingertip_error_mm_before"] is None else f"{r['fingertip_error_mm_before']:.1f} mm"
        ea = "-" if r["fingertip_error_mm_after"] is None else f"{r['fingertip_error_mm_after']:.2f} mm"
        print(
            f"  {r['index']:5d} {('yes' if r['feasible'] else 'no'):>8s} {r['configurations']:7d} {eb:>10s} "
            f"{ea:>10s} {r['colliding']:9d} {r['seconds']:7.3f}"
        )
    print(f"wrote {out}" + (f", {fig}" if fig else ""))
    return 0


# ----------------------------------------------------------------------------- numeric flags
def _finite(flag, v):
    if not math.isfinite(v):
        raise ValueError(f"{flag} must be a finite number, got {v}")


def _positive(flag, v):
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{flag} must be a finite number > 0, got {v}")


def _nonnegative(flag, v):
    if not (math.isfinite(v) and v >= 0):
        raise ValueError(f"{flag} must be a finite number >= 0, got {v}")


def _at_least(minimum: int):
    def check(flag, v):
        if v < minimum:
            raise ValueError(f"{flag} must be >= {minimum}, got {v}")

    return check


def _in_range(lo: float, hi: float, *, open_lo: bool = False, open_hi: bool = False):
    def check(flag, v):
        above = v > lo if open_lo else v >= lo
        below = v < hi if open_hi else v <= hi
        if not (math.isfinite(v) and above and below):
            interval = f"{'(' if open_lo else '['}{lo:g}, {hi:g}{')' if open_hi else ']'}"
            raise ValueError(f"{flag} must be in {interval}, got {v}")

    return check


def _cv_folds(flag, v):
    if v < 0 or v == 1:
        raise ValueError(f"{flag} must be 0 (off) or >= 2, got {v}")


# every numeric option of every command, checked in main() before a command starts any work;
# a command's own later checks (and the library's) stay, these only name the flag
_NUMERIC_FLAGS: dict = {
    "azimuth": ("--azimuth", _finite),
    "elevation": ("--elevation", _finite),
    "distance": ("--distance", _positive),
    "noise": ("--noise", _nonnegative),
    "depth_scale": ("--depth-scale", _positive),
    "points": ("--points", _at_least(3)),
    "psi_factor": ("--psi-factor", _positive),
    "sigma": ("--sigma", _positive),
    "resolution": ("--resolution", _at_least(8)),
    "seed": ("--seed", _at_least(0)),
    "starts": ("--starts", _at_least(1)),
    "s_thresh": ("--s-thresh", _positive),
    "mu": ("--mu", _positive),
    "contacts": ("--contacts", _at_least(2)),
    "workers": ("--workers", _at_least(1)),
    "grasps": ("--grasps", _at_least(1)),
    "trials": ("--trials", _at_least(1)),
    "sample": ("--sample", _at_least(1)),
    "train_fraction": ("--train-fraction", _in_range(0.0, 1.0, open_lo=True, open_hi=True)),
    "bic_samples": ("--bic-samples", _at_least(1)),
    "fit_samples": ("--fit-samples", _at_least(1)),
    "cv": ("--cv", _cv_folds),
    "pad_angle": ("--pad-angle", _in_range(0.0, 180.0, open_lo=True)),
    "normal_turn": ("--normal-turn", _in_range(0.0, 180.0, open_lo=True)),
    "max_radius": ("--max-radius", _nonnegative),
    "hold_fraction": ("--hold-fraction", _in_range(0.0, 1.0)),
    "table_z": ("--table-z", _finite),
    "candidates": ("--candidates", _at_least(1)),
    "touch": ("--touch", _at_least(0)),
    "explore": ("--explore", _at_least(0)),
    "rehearse": ("--rehearse", _at_least(0)),
}
# the same name means another thing (or another lower bound) in some commands
_NUMERIC_FLAGS_BY_COMMAND: dict = {
    ("train-ik", "samples"): ("--samples", _at_least(1)),
    ("ik", "samples"): ("--samples", _at_least(0)),
}


def _check_numeric_flags(args: argparse.Namespace) -> None:
    """Raise ``ValueError`` naming the first numeric flag with a value its command cannot use."""
    for dest, value in vars(args).items():
        if value is None or isinstance(value, bool) or not isinstance(value, int | float):
            continue
        rule = _NUMERIC_FLAGS_BY_COMMAND.get((args.command, dest)) or _NUMERIC_FLAGS.get(dest)
        if rule is not None:
            flag, check = rule
            check(flag, value)


# ----------------------------------------------------------------------------- export
@command("export")
def _add_export(sub) -> None:
    p = sub.add_parser(
        "export",
        help="write hand configurations in another tool's format (DexGraspBench)",
        description=(
            "Write the best collision-free configuration of every grasp of CONFIGS.json (Allegro) as "
            "DexGraspBench grasp files, OUT/grasps/grasp_<i>.npy, beside the object folder they name, "
            "OUT/object (info/simplified.json and urdf/meshes/*.obj, the convex pieces of OBJECT). "
            "The pre-grasp is the grasp pose with the contact fingers opened 1 cm, the squeeze the "
            "grasp pose pressed 2 cm further (gpgrasp.formats.dexgraspbench). Their judge's friction "
            "is 0.6: grasps planned at a higher mu (the default 0.8) are noted; plan with "
            "'gpgrasp run --mu 0.6' for it. --rehearse first runs their judge on the object the "
            "robot believes (the GP of --model, or the model CONFIGS.json names) and orders the "
            "grasps by it, those that pass there first (gpgrasp.execution.rehearsal."
            "rehearse_dexgraspbench); --grasps K exports the first K."
        ),
    )
    p.add_argument("configs", metavar="CONFIGS.json", help="hand configurations written by the IK stage")
    p.add_argument("--format", required=True, choices=("dexgraspbench",), help="the format to write")
    p.add_argument("--object", required=True, metavar="OBJECT_OR_MESH", help="built-in object or mesh file")
    p.add_argument("--out", required=True, metavar="DIR", help="folder to create or fill")
    p.add_argument(
        "--mass-kg", type=float, default=0.1, help="the object's mass in the benchmark (default 0.1)"
    )
    p.add_argument(
        "--rehearse",
        action="store_true",
        help="first the grasps that pass their judge on the GP's shape (the robot's belief)",
    )
    p.add_argument(
        "--grasps", type=int, default=None, metavar="K", help="export the first K grasps (default: all)"
    )
    p.add_argument(
        "--model",
        metavar="MODEL.npz",
        help="with --rehearse: the GP the grasps were planned on (default: the one CONFIGS.json names)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_export)


def _export_rehearsal(args, header, results, chosen, hand, mass_kg):
    """``chosen`` (``(index, configuration)``) in the order of DexGraspBench's judge on the
    believed object (those that pass first, ties as given), and the rehearsal's figures;
    ``(chosen, None)`` without ``--rehearse``."""
    if not args.rehearse:
        if args.model is not None:
            raise ValueError("--model is read only with --rehearse")
        return chosen, None
    from .execution.rehearsal import rehearsal_order, rehearse_dexgraspbench
    from .shape.gpis import GPIS

    model = args.model or header.get("model")
    if model is None:
        raise ValueError(f"--rehearse needs the GP model: {args.configs} names none (give --model)")
    path = Path(model)
    if args.model is None and not path.is_absolute():
        path = Path(args.configs).parent / path
    if not path.is_file():
        raise ValueError(f"--rehearse: the GP model {path} does not exist (give --model)")
    gp = GPIS.load(path)
    by_index = {r.index: r.grasp for r in results}
    outcomes = rehearse_dexgraspbench(hand, gp, [(i, by_index[i], [c]) for i, c in chosen], mass_kg=mass_kg)
    figures = {
        "model": str(path),
        "grasps": len(chosen),
        "passed": [o["grasp"] for o in outcomes if o["successes"]],
        "outcomes": outcomes,
    }
    return [chosen[i] for i in rehearsal_order(outcomes)], figures


def _cmd_export(args) -> int:
    import os
    import shutil
    import tempfile

    from .execution.scene import prepare_object
    from .formats import dexgraspbench as dgb
    from .formats.configurations import load_configurations
    from .hands import Hand
    from .objects import load_object

    out = _check_out(args.out, what="export folder", folder=True, parents=True)
    mass_kg = _check_mass(args.mass_kg)
    clash = [out / n for n in ("object", "grasps") if (out / n).exists()]
    if clash:
        raise ValueError(f"cannot write export folder {out}: {clash[0]} exists (choose an empty --out)")
    header, results = load_configurations(args.configs)
    if header.get("hand") != "allegro":
        raise ValueError(
            f"{args.configs}: DexGraspBench export supports the Allegro hand only, got {header.get('hand')!r}"
        )
    hand = Hand.load("allegro")
    chosen, planned_mu = [], []
    for r in results:
        cfg = next((c for c in r.configurations if not c.collision), None)
        if cfg is not None:
            chosen.append((r.index, cfg))
            planned_mu.append(float(r.grasp.mu))
    if not chosen:
        raise ValueError(f"{args.configs} holds no collision-free configuration: nothing to export")
    mu_of = dict(zip((i for i, _ in chosen), planned_mu, strict=True))
    n_free = len(chosen)
    chosen, rehearsal = _export_rehearsal(args, header, results, chosen, hand, mass_kg)
    chosen = chosen[: args.grasps]
    planned_mu = [mu_of[i] for i, _ in chosen]
    obj_dir = (out / "object").absolute()
    records = []
    for index, cfg in chosen:
        try:
            records.append(dgb.grasp_record(hand, cfg, obj_dir))
        except ValueError as exc:
            raise ValueError(f"{args.configs}: grasp {index}: {exc}") from None
    sim = prepare_object(load_object(args.object), mass_kg=mass_kg)
    out.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=".export.", dir=out))
    try:  # everything into a staging folder, then renamed into place
        dgb.save_object(stage / "object", sim.pieces, float(sim.mesh.volume), mass_kg=mass_kg)
        (stage / "grasps").mkdir()
        paths = dgb.save_grasps(stage / "grasps", records)
        os.replace(stage / "object", out / "object")
        os.replace(stage / "grasps", out / "grasps")
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    summary = {
        "format": args.format,
        "configs": str(args.configs),
        "object": str(obj_dir),
        "pieces": len(sim.pieces),
        "mass_kg": mass_kg,
        "grasps": [str(out / "grasps" / p.name) for p in paths],
        "grasp_indices": [i for i, _ in chosen],
        "skipped": len(results) - n_free,
        "planned_mu": planned_mu,
        "judge_mu": dgb.DGB_FRICTION,
    }
    if rehearsal is not None:
        summary["rehearsal"] = rehearsal
    above = [i for (i, _), mu in zip(chosen, planned_mu, strict=True) if mu > dgb.DGB_FRICTION + 1e-9]
    if above:
        print(
            f"note: {len(above)} of {len(chosen)} grasps were planned at mu {max(planned_mu):g}, above "
            f"DexGraspBench's {dgb.DGB_FRICTION:g}: a grasp in closure only above it cannot hold against "
            f"their pushes; 'gpgrasp run --mu {dgb.DGB_FRICTION:g}' plans for their judge",
            file=sys.stderr,
        )
    if args.json:
        _print_json(summary)
        return 0
    print(
        f"wrote {len(paths)} DexGraspBench grasps to {out / 'grasps'} (object: {obj_dir}, "
        f"{len(sim.pieces)} convex pieces, {mass_kg:g} kg); {summary['skipped']} grasps without a "
        "collision-free configuration skipped"
        + ("" if args.grasps is None else f"; the first {len(chosen)} of {n_free}")
        + (
            ""
            if rehearsal is None
            else f", by their judge on the GP's shape ({len(rehearsal['passed'])} passed)"
        )
    )
    return 0


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    parser = argparse.ArgumentParser(
        prog="gpgrasp", description="Dexterous grasping under shape uncertainty."
    )
    parser.add_argument("--version", action="version", version=f"gpgrasp {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in COMMANDS.values():
        add(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        _check_numeric_flags(args)
        return int(args.func(args) or 0)
    except ValueError as exc:
        print(f"gpgrasp: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("gpgrasp: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

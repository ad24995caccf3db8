"""One object from a mesh to a lifted object: view -> GPIS -> planning -> hand configurations ->
simulated execution, with every stage's file, figures and a report in one result folder.

>>> from gpgrasp.experiments.pipeline import Pipeline            # doctest: +SKIP
>>> result = Pipeline(hand="allegro", quick=True).run("jug", out="jug-run")
>>> result.summary()["best_success_rate"]

The result folder is written to a temporary folder beside ``out`` and renamed into place at the
end, so an interrupted or failed run leaves nothing half-written.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from .._io import check_writable, write_json
from .._validation import check_choice, check_int, check_nonnegative, check_positive

__all__ = [
    "PROFILES",
    "Pipeline",
    "PipelineResult",
    "s_thresh_absolute",
    "s_thresh_relative",
    "synthesis_options",
    "synthesize_from",
]


def s_thresh_absolute(gp, relative: float) -> float:
    """The bound on f_cov that is ``relative`` times the GP's prior variance ``psi^3`` (eq. 6's
    k(0), normalized units; ``psi = psi_factor x`` the training inputs' largest pairwise distance D).

    The paper's S_thresh (0.03, 0.06, 0.10) are absolute under its kernel, psi = D: relative to the
    prior they are 0.03 / D^3 etc. Under this package's psi = 1.5 D the same fraction is
    1.5^3 = 3.375 times the paper's absolute value. The thin-plate posterior does not scale
    exactly with psi^3 (the kernel's shape changes with psi), so the correspondence is the
    prior's, not the posterior's.
    """
    from .._validation import check_positive

    return check_positive("s_thresh_relative", relative) * float(gp.psi_) ** 3


def s_thresh_relative(gp, s_thresh: float) -> float:
    """``s_thresh`` as a fraction of the GP's prior variance psi^3 (see :func:`s_thresh_absolute`)."""
    return float(s_thresh) / float(gp.psi_) ** 3


#: Grasps configured at a time (stage 3 stops once enough are realizable).

#: Per-stage effort: ``quick`` is the demo and the CI's profile, ``full`` the paper's.
PROFILES = {
    "quick": {"starts": 100, "grasps": 3, "trials": 3},
    "full": {"starts": 1000, "grasps": 3, "trials": 10},
}


PLANNERS = ("contact", "hand")
SYNTHESIS_SEEDS = 12  # sampled approaches of the hand route, besides stage 3's configurations
REHEARSE_MAX = 12  # realizable grasps rehearsed at most (``Pipeline.rehearse``)
#: Where the hand route synthesizes nothing and stage 3's first grasps are none realizable, stage 3
#: goes on to this many planned grasps in all (about 0.6 s each where none is realizable: the
#: cracker box's 203 took 145 s of its run and found none).
STAGE3_FALLBACK_TRIED = 64


def synthesis_options(
    sampled: int = SYNTHESIS_SEEDS,
    keep: int = 3,
    s_thresh: float | None = None,
    mu: float | None = None,
    normal_turn_deg: float | None = None,
):
    """The hand route's :class:`~gpgrasp.synthesis.SynthesisOptions`: ``sampled`` sampled
    approaches, ``keep`` configurations kept, the planner's variance bound ``s_thresh``, friction
    ``mu`` and cap on the GP normal's turn at the pads ``normal_turn_deg``
    (``max_normal_spread_deg``; each default the synthesis's own)."""
    from ..synthesis import SynthesisOptions

    extra = {} if s_thresh is None else {"s_thresh": float(s_thresh)}
    if mu is not None:
        extra["mu"] = float(mu)
    if normal_turn_deg is not None:
        extra["max_normal_spread_deg"] = float(normal_turn_deg)
    return SynthesisOptions(seeds=int(sampled), max_configurations=int(keep), **extra)


def synthesize_from(
    gp, hand, table_z_obj: float, seeds, *, options=None, signed_distance=None, seed: int = 0
) -> tuple[list, dict]:
    """Stage 3's hand route (and the re-grasp's re-plan, :mod:`gpgrasp.experiments.regrasp`): the
    hand-aware synthesis on ``gp`` seeded by ``seeds`` (configurations, colliding ones too; tried
    first) and ``options`` (default :func:`synthesis_options`); ``(GraspConfigurations, figures)``,
    none when nothing passed (``figures["fallback"]`` then says what the caller does instead)."""
    from ..synthesis import synthesize_grasps

    res = synthesize_grasps(
        gp,
        hand,
        table_z_obj=table_z_obj,
        seeds=seeds,
        options=options or synthesis_options(),
        signed_distance=signed_distance,
        seed=seed,
    )
    figures = {k: v for k, v in res.summary().items() if k != "reason"}
    figures["reason"] = res.reason
    if not res.grasps:
        figures["fallback"] = f"stage 3's realizable grasps are executed: {res.reason}"
    return list(res.grasps), figures


@dataclass(frozen=True)
class Pipeline:
    """Settings of a run (see ``gpgrasp run --help``); ``quick`` picks :data:`PROFILES`.

    ``select`` orders the planned grasps for stage 3 and execution: ``"confident"`` (the default)
    the smallest summed variance first, the grasps most likely to hold; ``"variance"`` the
    largest first, the paper's choice for Tables 6 and 7 (Sec. 6.5), which stresses the
    controllers with the least certain contacts. ``mass_kg`` is the object's mass as the user
    knows it (the desired forces of eq. 28); without it the execution estimates it from the GP's
    volume (:mod:`gpgrasp.execution.knowledge`).

    ``planner`` picks stage 3: ``"contact"`` (the paper's route, the reproduction's) configures
    the planned contact grasps (:func:`~gpgrasp.ik.configure_in_groups`); ``"hand"`` (the
    default: more runs end with a realizable grasp, benchmarks/bench_synthesis.py) seeds the
    hand-aware synthesis
    (:func:`~gpgrasp.synthesis.synthesize_grasps`) with those configurations, colliding ones too,
    and :data:`SYNTHESIS_SEEDS` sampled approaches, and executes what it synthesizes (stage 3's
    realizable grasps when it synthesizes none, the reason recorded).

    ``touch`` (re-grasp rounds) and ``explore`` (exploratory touches before the first grasp), both
    0 by default (the run is then exactly the paper's): each executed grasp's trials are run again
    as touch-learn-re-grasp chains (:func:`~gpgrasp.experiments.regrasp.regrasp`, guarded closing,
    the same trial seeds), recorded in ``trials.json`` under ``"touch"`` and drawn in the report;
    the trials above them are those of the run without touch.

    ``rehearse`` (trials per grasp, 0 by default): before execution the first
    :data:`REHEARSE_MAX` realizable grasps are tried that many times each on the object as the
    robot believes it (:mod:`gpgrasp.execution.rehearsal`: the GP's shape on the table, the mass
    the trials assume, the planner's friction) and the ``grasps`` executed are the best
    rehearsed; the hand route then keeps up to :data:`REHEARSE_MAX` syntheses.
    """

    hand: str = "allegro"
    view: str = "partial"
    azimuth_deg: float = 30.0
    elevation_deg: float = 20.0
    distance_m: float = 0.6
    points: int = 1000
    noise_m: float = 0.0
    s_thresh: float = 0.03
    s_thresh_relative: float | None = None
    normal_thresh_deg: float | None = None  # the paper's planner, as PlannerSettings (a test checks)
    mu: float = 0.8
    normal_turn_deg: float | None = None  # the synthesis's own cap (SynthesisOptions)
    controller: str = "both"
    select: str = "confident"
    planner: str = "hand"
    seed: int = 0
    quick: bool = False
    starts: int | None = None
    grasps: int | None = None
    trials: int | None = None
    workers: int | None = None
    mass_kg: float | None = None
    touch: int = 0
    explore: int = 0
    rehearse: int = 0

    def __post_init__(self):
        check_choice("view", self.view, ("full", "partial"))
        check_choice("controller", self.controller, ("uncertainty", "position", "both"))
        check_choice("select", self.select, ("confident", "variance"))
        check_choice("planner", self.planner, PLANNERS)
        check_positive("s_thresh", self.s_thresh)
        if self.s_thresh_relative is not None:
            check_positive("s_thresh_relative", self.s_thresh_relative)
        if self.normal_thresh_deg is not None:
            from ..planning.planner import check_normal_thresh_deg

            check_normal_thresh_deg(self.normal_thresh_deg)
        check_positive("mu", self.mu)
        if (
            self.normal_turn_deg is not None
            and not 0.0 < check_positive("normal_turn_deg", self.normal_turn_deg) <= 180.0
        ):
            raise ValueError(f"normal_turn_deg must be in (0, 180] degrees, got {self.normal_turn_deg!r}")
        if self.mass_kg is not None:
            check_positive("mass_kg", self.mass_kg)
        check_positive("distance_m", self.distance_m)
        check_nonnegative("noise_m", self.noise_m)
        for name in ("azimuth_deg", "elevation_deg"):
            if not np.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite, got {getattr(self, name)}")
        check_int("points", self.points, minimum=3)
        check_int("touch", self.touch, minimum=0)
        check_int("explore", self.explore, minimum=0)
        check_int("rehearse", self.rehearse, minimum=0)
        prof = PROFILES["quick" if self.quick else "full"]
        for name in ("starts", "grasps", "trials"):
            if getattr(self, name) is None:
                object.__setattr__(self, name, prof[name])
            check_int(name, getattr(self, name), minimum=1)

    @property
    def controllers(self) -> tuple[str, ...]:
        return ("uncertainty", "position") if self.controller == "both" else (self.controller,)

    def run(
        self, obj: str | os.PathLike, out: str | os.PathLike, *, progress: bool = False
    ) -> PipelineResult:
        """Run every stage on ``obj`` (a built-in name or a mesh path) into the folder ``out``."""
        return run_pipeline(self, obj, out, progress=progress)


@dataclass(frozen=True)
class PipelineResult:
    """Where the run's files are, each stage's seconds and headline figures, and the best grasp."""

    out: Path
    settings: dict
    stages: dict = field(default_factory=dict)
    files: list = field(default_factory=list)
    best: dict | None = None

    def summary(self) -> dict:
        return {
            "out": str(self.out),
            "settings": self.settings,
            "stages": self.stages,
            "best_grasp": self.best,
            "best_success_rate": None if self.best is None else self.best.get("success_rate"),
            "files": list(self.files),
        }


def _prepare_out(out: Path) -> Path:
    """Check that ``out`` can be created or replaced; return a fresh temporary folder beside it."""
    check_writable(out, what="the result folder", folder=True)
    parent = out.parent if str(out.parent) else Path(".")
    return Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=parent))


def _finish_out(tmp: Path, out: Path) -> None:
    """Rename the finished temporary folder onto ``out`` (replacing an earlier result)."""
    old = None
    if out.exists():
        old = out.with_name(f".{out.name}.old-{os.getpid()}")
        os.replace(out, old)
    os.replace(tmp, out)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def run_pipeline(cfg: Pipeline, obj_source, out, *, progress: bool = False) -> PipelineResult:
    """The whole pipeline; see :class:`Pipeline`."""
    from ..hands import Hand
    from ..objects import load_object

    out = Path(out)
    obj = load_object(obj_source)  # an unknown object fails here, before anything is written
    hand = Hand.load(cfg.hand)
    tmp = _prepare_out(out)
    warm = _warm_pieces(obj)
    try:
        stages = _Stages(cfg, obj, hand, tmp, progress)
        stages.model()
        stages.plan()
        stages.configure()
        if warm is not None and not warm.wait(0):  # the true object's pieces, decomposed while planning
            stages._say("      waiting for the simulated object's convex pieces (CoACD)")
            warm.wait()
        stages.execute()
        stages.touch()
        stages.report()
        result = PipelineResult(
            out=out,
            settings={"object": str(obj_source), **asdict(cfg)},
            stages=stages.stages,
            files=sorted([p.name for p in tmp.iterdir()] + ["summary.json"]),
            best=stages.best,
        )
        write_json(tmp / "summary.json", result.summary())
        _finish_out(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        if warm is not None:
            warm.stop()
    return result


def _warm_pieces(obj):
    """A background process decomposing the simulated object into the cache (CoACD, 10-60 s on
    a scanned mesh) while the robot's stages run, or None where the pieces are cached already.
    Only the simulation reads them: the robot's stages never see the true mesh."""
    from .._pool import Background
    from ..execution import TrialSettings
    from ..execution.scene import pieces_cached, warm_pieces

    scene = TrialSettings().scene
    if pieces_cached(obj, scene):
        return None
    return Background(warm_pieces, _object_source(obj), scene.to_dict())


def _object_source(obj) -> str:
    """What the simulation loads the object from: a built-in's name, else its mesh path."""
    return obj.name if obj.source == "builtin" else obj.source


class _Stages:
    """The stages of one run, each writing its files into the temporary folder."""

    def __init__(self, cfg: Pipeline, obj, hand, folder: Path, progress: bool):
        self.cfg, self.obj, self.hand, self.dir = cfg, obj, hand, folder
        self.progress = progress
        self.stages: dict = {}  # per stage: its seconds and headline figures
        self.best: dict | None = None  # the grasp lifted most often
        self.rng = np.random.default_rng(cfg.seed)

    def _say(self, msg: str) -> None:
        if self.progress:
            print(msg, flush=True)

    def _timed(self, name: str, figures: dict, t0: float) -> None:
        self.stages[name] = {"seconds": round(time.perf_counter() - t0, 3), **figures}

    def model(self) -> None:
        from ..shape.gpis import GPIS
        from ..shape.meshing import export_surface, plot_gpis, surface_mesh
        from ..shape.modeling import ViewSpec, model_from_mesh, model_meta

        cfg = self.cfg
        self._say(f"[1/4] shape model of {self.obj.name} ({cfg.view} view)")
        t0 = time.perf_counter()
        view = ViewSpec(
            view=cfg.view,
            azimuth_deg=cfg.azimuth_deg,
            elevation_deg=cfg.elevation_deg,
            distance=cfg.distance_m,
            noise=cfg.noise_m,
        )
        self.model_result = model_from_mesh(self.obj.mesh, view, points=cfg.points, gp=GPIS(), rng=self.rng)
        self.gp = self.model_result.gp
        self.surface = surface_mesh(self.gp, resolution=56)
        self.gp.save(
            self.dir / "model.npz", meta=model_meta(self.obj, self.model_result, self.obj.name, cfg.seed)
        )
        export_surface(self.surface, self.dir / "surface.ply")
        plot_gpis(
            self.gp,
            self.surface,
            self.dir / "shape.png",
            title=f"{self.obj.name} ({cfg.view} view)",
            true_mesh=self.obj.mesh,
        )
        self._timed("model", self.model_result.summary(), t0)

    def plan(self) -> None:
        from ..formats.grasps import save_grasps
        from ..planning.figure import plot_grasps
        from ..planning.planner import PlannerSettings, plan_grasps

        cfg = self.cfg
        s_thresh = cfg.s_thresh
        if cfg.s_thresh_relative is not None:
            s_thresh = s_thresh_absolute(self.gp, cfg.s_thresh_relative)
        self.s_thresh = s_thresh
        self._say(
            f"[2/4] planning contacts from {cfg.starts} starts (S_thresh {s_thresh:.4g}, "
            f"{s_thresh_relative(self.gp, s_thresh):.3g} of the prior variance psi^3)"
        )
        t0 = time.perf_counter()
        res = plan_grasps(
            self.gp,
            PlannerSettings(
                starts=cfg.starts,
                s_thresh=s_thresh,
                mu=cfg.mu,
                contacts=len(self.hand.contact_fingers),
                seed=cfg.seed,
                normal_thresh_deg=cfg.normal_thresh_deg,
            ),
            workers=cfg.workers,
            progress=self.progress,
        )
        res = replace(res, meta={"model": "model.npz"})
        save_grasps(self.dir / "grasps.json", res)
        self.plan_result = res
        best = sorted(res.grasps, key=lambda g: g.Q_cm)
        plot_grasps(self.surface, best, self.dir / "grasps.png", title=f"{self.obj.name}: best grasps")
        s = res.summary()
        self._timed(
            "plan",
            {
                k: s[k]
                for k in (
                    "starts",
                    "converged",
                    "kept_before_dedup",
                    "grasps",
                    "seconds_per_trial_median",
                    "max_variance",
                    "reason",
                )
            },
            t0,
        )
        if not res.grasps and self.cfg.planner == "contact":  # the hand route synthesizes from sampled seeds
            raise ValueError(f"planning found no grasp on {self.obj.name}: {res.reason}")

    def configure(self) -> None:
        from ..execution import realizable_grasps
        from ..formats.configurations import save_configurations
        from ..ik.figure import plot_configurations

        cfg = self.cfg
        grasps = self.plan_result.grasps
        self._say(f"[3/4] {self.hand.name} configurations for up to {len(grasps)} grasps")
        t0 = time.perf_counter()
        # "variance": the paper's order (Sec. 6.5), the largest summed variance first (a stress test);
        # "confident": the smallest first (what a user who wants the object lifted picks). In small
        # groups, stopping once cfg.grasps are realizable (the rest would not be executed).
        sign = -1.0 if cfg.select == "variance" else 1.0
        order = sorted(range(len(grasps)), key=lambda i: (sign * float(grasps[i].variances.sum()), i))
        hand_route = cfg.planner == "hand"
        figures = {"planner": cfg.planner}
        grasps_file = "grasps.json"
        if hand_route:  # stage 3 seeds the synthesis (colliding configurations and placements too)
            from ..ik.collision import SignedDistanceGrid
            from ..synthesis.seeds import stage3_seeds

            sd = SignedDistanceGrid.from_gp(self.gp)
            seeds, results = stage3_seeds(
                self.gp,
                self.hand,
                table_z_obj=self._table_z(),
                grasps=grasps,
                wanted=cfg.grasps,
                signed_distance=sd,
                seed=cfg.seed,
                options=self._synthesis_options(),
                order=order,
            )
            figures["contact_realizable"] = len(realizable_grasps(results))
            synthesized, synthesis = self._synthesize(seeds, sd)
            figures.update({f"synthesis_{k}": v for k, v in synthesis.items()})
            if synthesized:
                results, grasps_file = synthesized, None  # new grasps, not indices into grasps.json
            elif not realizable_grasps(results):  # the fallback: stage 3 on the grasps it did not try
                results += self._stage3(grasps, order[len(results) : STAGE3_FALLBACK_TRIED], sd)
        else:
            results = self._stage3(grasps, order)
        save_configurations(
            self.dir / "configs.json",
            results,
            self.hand,
            model_path="model.npz",
            grasps_file=grasps_file,
            extra={"planner": cfg.planner, **({"synthesis": synthesis} if hand_route else {})},
        )
        self.configs = results
        realizable = realizable_grasps(results)
        plot_configurations(
            self.hand,
            realizable or results,
            self.dir / "hand.png",
            surface=self.surface,
            title=f"{self.obj.name}: {self.hand.name} configurations",
        )
        best_err = [1e3 * r.best.error_after_m.mean() for r in realizable]
        self._timed(
            "configure",
            {
                **figures,
                "grasps": len(results),
                "feasible": int(sum(r.feasible for r in results)),
                "realizable": len(realizable),
                "fingertip_error_mm_median": float(np.median(best_err)) if best_err else None,
            },
            t0,
        )
        if not realizable:
            raise ValueError(
                f"no planned grasp on {self.obj.name} has a collision-free {self.hand.name} configuration "
                f"({len(results)} grasps tried); try more starts (--starts) or another view"
            )
        self.selected = realizable_grasps(results, cfg.grasps)  # already in the chosen order
        if cfg.rehearse and len(realizable) > cfg.grasps:
            self.selected = self._rehearsed(realizable[:REHEARSE_MAX])[: cfg.grasps]

    def _rehearsed(self, realizable) -> list:
        """``realizable`` (GraspConfigurations) best rehearsed first (:func:`rehearse` on the
        believed object with the run's first controller, the trials' own settings and seed); the
        outcomes go to the summary."""
        from ..execution import TrialSettings
        from ..execution.rehearsal import rehearsal_order, rehearse

        cfg = self.cfg
        self._say(f"      rehearsing {len(realizable)} grasps x {cfg.rehearse} on the GP's own shape")
        t0 = time.perf_counter()
        out = rehearse(
            cfg.hand,
            self.gp,
            [(r.index, r.grasp, list(r.configurations)) for r in realizable],
            table_z_obj=self._table_z(),
            trials=cfg.rehearse,
            seed=cfg.seed,
            settings=TrialSettings().knowing(mass_kg=cfg.mass_kg, gp=self.gp),
            mu=cfg.mu,
            controller=cfg.controllers[0],
            workers=cfg.workers,
        )
        order = rehearsal_order(out)
        ranked = [int(realizable[i].index) for i in order]
        figures = {"grasps": len(out), "trials": cfg.rehearse, "order": ranked, "outcomes": out}
        self._timed("rehearse", figures, t0)
        return [realizable[i] for i in order]

    def _stage3(self, grasps, order, signed_distance=None) -> list:
        """Stage 3 (colliding configurations dropped) on the planned grasps of ``order``, until
        ``grasps`` of the run are realizable: the contact route, and the hand route where the
        synthesis kept nothing."""
        from ..ik import CollisionOptions, ConfigureOptions, ScreenOptions, configure_in_groups

        if not order:
            return []
        options = ConfigureOptions(
            screen=ScreenOptions(seed=self.cfg.seed, degenerate="skip"), collision=CollisionOptions()
        )
        return configure_in_groups(
            grasps,
            self.hand,
            self.gp,
            order,
            self.cfg.grasps,
            signed_distance=signed_distance,
            table_z_obj=self._table_z(),
            options=options,
        )

    def _synthesis_options(self):
        return synthesis_options(
            keep=max(self.cfg.grasps, REHEARSE_MAX) if self.cfg.rehearse else self.cfg.grasps,
            s_thresh=self.s_thresh,
            mu=self.cfg.mu,
            normal_turn_deg=self.cfg.normal_turn_deg,
        )

    def _synthesize(self, seeds, signed_distance) -> tuple[list, dict]:
        """The hand route: synthesis from stage 3's ``seeds`` and sampled approaches;
        ``(GraspConfigurations, figures)``, none when nothing passed (then stage 3's realizable
        grasps are executed, ``figures["fallback"]`` says so)."""
        cfg = self.cfg
        self._say(f"      synthesis from {len(seeds)} stage-3 seeds and {SYNTHESIS_SEEDS} sampled approaches")
        return synthesize_from(
            self.gp,
            self.hand,
            self._table_z(),
            seeds,
            options=self._synthesis_options(),
            signed_distance=signed_distance,
            seed=cfg.seed,
        )

    def _table_z(self) -> float:
        """The table under the object in stage 3: the mesh's lowest point."""
        return float(self.obj.mesh.bounds[0, 2])

    def execute(self) -> None:
        from ..execution import TrialSettings, simulate_grasps
        from ..execution.animation import write_animation

        cfg = self.cfg
        self._say(
            f"[4/4] simulating {len(self.selected)} grasps x {cfg.trials} trials x "
            f"{len(cfg.controllers)} controller(s)"
        )
        t0 = time.perf_counter()
        grasps = [(r.index, r.grasp, list(r.configurations)) for r in self.selected]
        first = grasps[0][0]
        sim = simulate_grasps(
            self.cfg.hand,
            self._object_source(),
            grasps,
            controllers=cfg.controllers,
            trials=cfg.trials,
            seed=cfg.seed,
            # what the robot knows of the mass: the user's, else the GP's volume x a density prior
            settings=TrialSettings().knowing(mass_kg=cfg.mass_kg, gp=self.gp),
            workers=cfg.workers,
            progress=self.progress,
            record=(first, cfg.controllers[0], 0),
        )
        recorded = sim.recorded
        sim = replace(sim, meta={**sim.meta, "configs": "configs.json"}, recorded=None)
        self.trials_doc = sim.to_dict()
        write_json(self.dir / "trials.json", self.trials_doc)
        if recorded is not None:
            write_animation(
                recorded,
                self.dir / "animation.html",
                title=f"{self.obj.name}: grasp {first}, {cfg.controllers[0]} controller",
            )
        rows = sim.results()
        self.sim_rows = rows
        by_grasp: dict = {}
        for row in rows:
            by_grasp.setdefault(row["grasp"], {})[row["controller"]] = row
        best = None
        for gi, per in by_grasp.items():
            main = per.get(cfg.controllers[0])
            rate = main["successes"] / main["trials"] if main and main["trials"] else 0.0
            if best is None or rate > best["success_rate"]:
                best = {
                    "grasp": gi,
                    "controller": cfg.controllers[0],
                    "success_rate": rate,
                    "by_controller": {c: r["successes"] / max(r["trials"], 1) for c, r in per.items()},
                }
        self.best = best
        totals = {
            c: [
                sum(r["successes"] for r in rows if r["controller"] == c),
                sum(r["trials"] for r in rows if r["controller"] == c),
            ]
            for c in cfg.controllers
        }
        self._timed(
            "execute",
            {
                "grasps": len(grasps),
                "trials": int(sum(t for _, t in totals.values())),
                "success_rate": {c: (s / t if t else None) for c, (s, t) in totals.items()},
            },
            t0,
        )

    def touch(self) -> None:
        """With ``touch`` or ``explore``: every executed trial again as a touch-learn-re-grasp
        chain (in this process, one after another), added to trials.json under "touch"."""
        from ..execution import TrialSettings, trial_seed
        from .regrasp import RegraspOptions, regrasp, summarize

        cfg = self.cfg
        self.touch_records = []
        if not (cfg.touch or cfg.explore):
            return
        settings = TrialSettings().knowing(mass_kg=cfg.mass_kg, gp=self.gp)
        options = RegraspOptions(rounds=cfg.touch, explore=cfg.explore)
        self._say(
            f"      touch: up to {cfg.touch} re-grasp(s), {cfg.explore} exploratory touch(es) per trial"
        )
        t0 = time.perf_counter()
        for r in self.selected:
            others = [(o.index, o.grasp, o.best) for o in self.selected if o is not r]
            for controller in cfg.controllers:
                for t in range(cfg.trials):
                    self.touch_records.append(
                        regrasp(
                            self.gp,
                            cfg.hand,
                            self._object_source(),
                            (r.index, r.grasp, r.best),
                            controller=controller,
                            seed=trial_seed(cfg.seed, r.index, t),
                            settings=settings,
                            options=options,
                            table_z_obj=self._table_z(),
                            alternatives=others,
                        )
                    )
        summary = summarize(self.touch_records)
        self._timed("touch", summary, t0)
        chains = [rec.to_dict() for rec in self.touch_records]
        self.trials_doc["touch"] = {"options": options.to_dict(), "summary": summary, "chains": chains}
        write_json(self.dir / "trials.json", self.trials_doc)

    def _touch_report(self) -> tuple[list, list]:
        """The report's touch part: the touched points and free-space points of the first chain
        that re-grasped (else explored), the GP surface after its touches coloured by variance
        (switched on in the legend), and a table row per chain with the mean variance at its final
        contacts before any touch and after the last update."""
        from ..shape.meshing import surface_mesh
        from .report import points_trace, surface_trace, table_html

        records = getattr(self, "touch_records", [])
        if not records:
            return [], []
        rows = [
            {
                "grasp": rec.grasp,
                "controller": rec.controller,
                "seed": rec.seed,
                "explored": rec.explored,
                "re-grasps": len(rec.rounds) - 1,
                "single shot": rec.single_shot,
                "success": rec.success,
                "why re-grasped": "; ".join(r["regrasp_reason"] for r in rec.rounds if r["regrasp_reason"]),
                "final f_cov before": float(np.mean(rec.rounds[-1]["variance_final_prior"])),
                "final f_cov after": float(np.mean(rec.rounds[-1]["variance_final_after"])),
            }
            for rec in records
        ]
        shown = next((r for r in records if len(r.rounds) > 1 or r.explored), None)
        traces = []
        if shown is not None:
            touches = [t for r in shown.rounds[:-1] for t in r["touches"]]
            touches += [t for r in shown.rounds for t in (r.get("probes") or {}).get("touches", [])]
            touches += (shown.exploration or {}).get("touches", [])
            for kind, color, label in (
                ("contact", "orange", "touched points"),
                ("free", "cyan", "free space"),
            ):
                pts = [p for t in touches if t["kind"] == kind for p in t["points_m"]]
                if pts:
                    traces.append(points_trace(np.asarray(pts), f"{label} (seed {shown.seed})", color, 5.0))
            after = surface_trace(surface_mesh(shown.gp, resolution=40), name="GP surface after the touches")
            after.visible, after.showlegend, after.showscale = "legendonly", True, False
            traces.append(after)
        return traces, [("Touch and re-grasp", table_html(rows))]

    def _object_source(self) -> str:
        return _object_source(self.obj)

    def report(self) -> None:
        from ..hands.geometry import hand_link_meshes
        from .report import (
            contact_traces,
            mesh_trace,
            normal_std_trace,
            points_trace,
            render_report,
            scene_figure,
            surface_trace,
            table_html,
        )

        cfg = self.cfg
        best = self.best
        chosen = next((r for r in self.selected if best and r.index == best["grasp"]), self.selected[0])
        g, conf = chosen.grasp, chosen.best
        radius = float(self.obj.mesh.extents.max()) / 2
        traces = [
            surface_trace(self.surface),
            mesh_trace(self.obj.mesh, "true object", opacity=0.15),
            points_trace(self.gp.surface_points_m, "training points", color="black", size=2.5),
            *contact_traces(g.contacts_m, g.normals, 0.3 * radius, name=f"grasp {chosen.index}"),
        ]
        if (std_trace := normal_std_trace(self.surface)) is not None:
            traces.insert(1, std_trace)
        touch_traces, touch_sections = self._touch_report()
        traces += touch_traces
        for name, mesh, _ in hand_link_meshes(self.hand, conf.joints, conf.hand2obj):
            traces.append(mesh_trace(mesh, name, color="steelblue", opacity=0.6))
        fig = scene_figure(
            traces, title=f"{self.obj.name}: grasp {chosen.index} with the {self.hand.name} hand"
        )
        stages = self.stages
        sections = [
            (
                "Summary",
                table_html(
                    [
                        {
                            "object": self.obj.name,
                            "hand": self.hand.name,
                            "view": cfg.view,
                            "S_thresh": self.s_thresh,
                            "S_thresh / psi^3": s_thresh_relative(self.gp, self.s_thresh),
                            "best grasp": None if best is None else best["grasp"],
                            "best success rate": None if best is None else best["success_rate"],
                        }
                    ]
                ),
            ),
            ("Stages", table_html([{"stage": k, "seconds": v["seconds"]} for k, v in stages.items()])),
            ("Shape model", table_html([{k: v for k, v in stages["model"].items() if k != "seconds"}])),
            ("Planning", table_html([{k: v for k, v in stages["plan"].items() if k != "seconds"}])),
            (
                "Hand configurations",
                table_html([{k: v for k, v in stages["configure"].items() if k != "seconds"}]),
            ),
            (
                "Execution",
                table_html(
                    [{k: v for k, v in r.items() if not isinstance(v, (dict, list))} for r in self.sim_rows]
                ),
            ),
            *touch_sections,
        ]
        images = {
            "shape model (Fig. 4)": self.dir / "shape.png",
            "planned grasps (Fig. 5)": self.dir / "grasps.png",
            "hand configurations (Figs. 11-12)": self.dir / "hand.png",
        }
        render_report(
            self.dir / "report.html",
            title=f"gpgrasp run: {self.obj.name}",
            figure=fig,
            sections=sections,
            images=images,
        )

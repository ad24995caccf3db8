"""The paper's experiments as independent cells: Tables 3-7 and Figures 4-8, 11 and 12.

The grid (object x S_thresh x grasp x controller x trial, plus the shape, planning and hand stages
that feed it) runs as cells through one executor interface (:mod:`gpgrasp.experiments.executor`:
local processes or Ray), stage by stage. Each finished cell is appended to ``cells.jsonl`` in the
output folder's work area, so an interrupted run, rerun with the same arguments, picks up where it
stopped. The same machinery runs ``gpgrasp batch`` over a user's own objects.

Stages and their cells (all keyed by what they depend on):

``shape/OBJECT/VIEW``       view the object (full and partial), filter, fit; save the model
``plan/OBJECT/S``           plan on the partial-view model with S_thresh = S; save the grasps
``select/OBJECT/S/HAND``    hand configurations, best-scoring realizable grasps first (the paper's
                            choice: largest summed variance); save them
``trial/OBJECT/S/HAND/G/CONTROLLER/T``  one simulated execution (the trial's seed from the run's)
``ik/HAND``                 the learned hand IK on held-out configurations (Table 5, Figs. 7-8)

``work/manifest.json`` records what the cells depend on beyond their keys (objects, azimuths,
profile, seed, controller parameters); a rerun with other settings into the same folder is refused.
With the tuned parameters of ``gpgrasp tune-controllers`` (``gains``) the run is the evaluation of
the fair protocol (:mod:`gpgrasp.experiments.protocol`): the shared meshes from other azimuths,
every rate with its Wilson interval, the failure causes tabled, the tuning's record in
``summary.json``.
"""

from __future__ import annotations

import os
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from .._io import check_writable, write_json
from .._validation import check_choice
from .executor import LocalPool, run_cells
from .protocol import shared_objects_dir

__all__ = [
    "PROFILES",
    "ExperimentGrid",
    "Profile",
    "ik_cell",
    "plan_cell",
    "select_cell",
    "shape_cell",
    "trial_cell",
]

SHARED_OBJECTS = shared_objects_dir()


@dataclass(frozen=True)
class Profile:
    """How much of each stage a run does."""

    starts: int
    trials: int
    grasps_per_cell: int = 3
    hands: tuple[str, ...] = ("allegro", "barrett")
    s_thresholds: tuple[float, ...] = (0.03, 0.06, 0.10)
    ik_test: int = 20000
    shared: bool = True
    max_tried: int | None = None  # grasps given to stage 3 per cell at most (None: all planned)
    planner: str = "contact"  # stage 3: the paper's contact route, or "hand" (the pipeline's synthesis)

    def __post_init__(self):
        from .pipeline import PLANNERS

        check_choice("planner", self.planner, PLANNERS)


PROFILES = {
    "quick": Profile(starts=100, trials=3, ik_test=3000, shared=False, max_tried=24),
    "full": Profile(starts=1000, trials=10, max_tried=64),
}


def default_objects(shared: bool, shared_dir: Path = SHARED_OBJECTS) -> list[tuple[str, str]]:
    """(label, source) of the paper's objects: the built-ins, and the shared meshes where present."""
    objects = [("cylinder", "cylinder"), ("spray_bottle", "spray_bottle"), ("jug", "jug")]
    if shared:
        extra = {
            "bunny": shared_dir / "stanford_bunny.stl",
            "mustard": shared_dir / "ycb" / "YcbMustardBottle" / "textured_simple_reoriented.obj",
        }
        objects += [(label, str(p)) for label, p in extra.items() if p.is_file()]
    return objects


# ------------------------------------------------------------------------------ cells
def shape_cell(cell: dict) -> dict:
    """View, filter and fit one object; save the model; return the shape figures."""
    from ..objects import load_object
    from ..shape.gpis import GPIS
    from ..shape.modeling import ViewSpec, model_from_mesh, model_meta

    obj = load_object(cell["source"])
    rng = np.random.default_rng(cell["seed"])
    view = ViewSpec(view=cell["view"], azimuth_deg=cell.get("azimuth_deg", ViewSpec().azimuth_deg))
    res = model_from_mesh(obj.mesh, view, points=cell.get("points", 1000), gp=GPIS(), rng=rng)
    res.gp.save(cell["model"], meta=model_meta(obj, res, cell["source"], cell["seed"]))
    t0 = time.perf_counter()
    q = res.gp.to_metric(rng.uniform(-1.0, 1.0, size=(100_000, 3)))
    res.gp.predict(q)
    return {**res.summary(), "query_points_per_s": round(len(q) / (time.perf_counter() - t0))}


def _prior_variance(model_path) -> float | None:
    """The GP's prior variance psi^3 (normalized units) of a saved model, None where it is absent."""
    from ..shape.gpis import GPIS

    try:
        return float(GPIS.load(model_path).psi_) ** 3
    except (OSError, ValueError):
        return None


def _object_friction(label: str, grid) -> float | str:
    """The true (simulated) friction coefficient of an object of the grid."""
    from ..execution.scene import DEFAULT_FRICTION
    from ..objects import load_object

    src = dict(grid.objects).get(label, label)
    try:
        f = load_object(src).friction
    except (OSError, ValueError):
        return "-"
    return float(DEFAULT_FRICTION if f is None else f)


def plan_cell(cell: dict) -> dict:
    """Plan on a saved model; save the grasps; return Table 4's figures."""
    from ..formats.grasps import save_grasps
    from ..planning.planner import PlannerSettings, plan_grasps
    from ..shape.gpis import GPIS

    gp = GPIS.load(cell["model"])
    res = plan_grasps(
        gp,
        PlannerSettings(
            starts=cell["starts"],
            s_thresh=cell["s_thresh"],
            seed=cell["seed"],
            contacts=cell.get("contacts", 3),
            normal_thresh_deg=None,
        ),
        workers=cell.get("workers", 1),
    )
    save_grasps(cell["grasps"], replace(res, meta={"model": cell["model"]}))
    return res.summary()


def select_cell(cell: dict) -> dict:
    """Hand configurations for the planned grasps, taken in the paper's order (largest summed
    variance first) until ``grasps_per_cell`` are realizable; save and return them. With
    ``cell["planner"] == "hand"`` those configurations, colliding ones too, seed the hand-aware
    synthesis under the cell's variance bound (the pipeline's hand route,
    :func:`~gpgrasp.experiments.pipeline.synthesize_from`), whose grasps are kept where it passes
    any (stage 3's realizable ones otherwise)."""
    from ..execution.runner import realizable_grasps
    from ..formats.configurations import save_configurations
    from ..formats.grasps import load_grasps
    from ..ik import ConfigureOptions, ScreenOptions, configure_in_groups
    from ..objects import load_object
    from ..shape.gpis import GPIS

    gp = GPIS.load(cell["model"])
    grasps = load_grasps(cell["grasps"])
    order = sorted(range(len(grasps)), key=lambda i: -float(np.sum(grasps[i].variances)))
    if cell.get("max_tried"):
        order = order[: int(cell["max_tried"])]
    table_z = float(load_object(cell["source"]).mesh.bounds[0, 2])
    t0 = time.perf_counter()
    n = cell["grasps_per_cell"]
    synthesis = None
    if cell.get("planner", "contact") == "hand":
        tried, synthesized, synthesis = _hand_route(gp, grasps, order, cell, table_z)
    else:
        options = ConfigureOptions(screen=ScreenOptions(degenerate="skip"))
        tried = configure_in_groups(grasps, cell["hand"], gp, order, n, table_z_obj=table_z, options=options)
        synthesized = []
    chosen = realizable_grasps(synthesized or tried, n)
    save_configurations(
        cell["configs"],
        chosen,
        cell["hand"],
        model_path=cell["model"],
        grasps_file=None if synthesized else cell["grasps"],
    )
    out = {
        "planned": len(grasps),
        "tried": len(tried),
        "feasible": int(sum(r.feasible for r in tried)),
        "realizable": len(realizable_grasps(tried)),
        "chosen": [r.index for r in chosen],
        "summed_variance": [float(np.sum(r.grasp.variances)) for r in chosen],
        "seconds": round(time.perf_counter() - t0, 3),
    }
    if synthesis is not None:
        out["synthesis"] = synthesis
    return out


def _hand_route(gp, grasps, order, cell: dict, table_z: float) -> tuple[list, list, dict]:
    """Stage 3's configurations of ``grasps`` (in ``order``; colliding ones kept as seeds) and the
    hand-aware synthesis they seed: ``(stage 3's results, the synthesized ones, its figures)``."""
    from ..execution.trial import get_hand
    from ..ik.collision import SignedDistanceGrid
    from ..synthesis.seeds import stage3_seeds
    from .pipeline import synthesis_options, synthesize_from

    hand, n, seed = get_hand(cell["hand"]), cell["grasps_per_cell"], int(cell.get("seed", 0))
    options = synthesis_options(keep=n, s_thresh=cell["s_thresh"])
    sd = SignedDistanceGrid.from_gp(gp)
    seeds, tried = stage3_seeds(
        gp, hand, table_z_obj=table_z, grasps=grasps, wanted=n, signed_distance=sd, seed=seed,
        options=options, order=order, max_tried=cell.get("max_tried"),
    )  # fmt: skip
    synthesized, figures = synthesize_from(
        gp, hand, table_z, seeds, options=options, signed_distance=sd, seed=seed
    )
    return tried, synthesized, figures


def ik_cell(cell: dict) -> dict:
    """Table 5 and Figs. 7-8: the shipped IK model of a hand against fresh test configurations.

    ``n`` configurations sampled as the model's training data was (grasp-like where it was,
    seeded), queried by their own (L, N); the joint MAE of Gaussian mixture regression per joint
    (overall, with its spread over ten parts) and for the first four test cases.
    """
    from ..hands import Hand
    from ..ik.learning import IKModel, joint_mae, training_data

    hand = Hand.load(cell["hand"])
    model = IKModel.for_hand(hand)
    rng = np.random.default_rng([int(cell["seed"]), 5])
    samples = hand.sample(int(cell["n"]), rng, progress=False, grasp_like=model.grasp_like)
    G = training_data(hand, samples, model.fingers)
    h = len(model.joint_index)
    mae, spread = joint_mae(model, G)
    lo, hi = model.joint_limits[:, 0], model.joint_limits[:, 1]
    cases = G[:4]
    pred = np.clip(model.predict(cases[:, h:]), lo, hi)
    names = [hand.joint_names[j] for j in model.joint_index]
    return {
        "hand": hand.name,
        "joints": names,
        "test_samples": len(G),
        "components": model.n_components,
        "mae_rad": mae.tolist(),
        "mae_spread_rad": spread.tolist(),
        "cases_truth": cases[:, :h].tolist(),
        "cases_predicted": pred.tolist(),
        "cases_mae_rad": np.abs(pred - cases[:, :h]).tolist(),
        "joint_index": [int(j) for j in model.joint_index],
    }


def trial_cell(cell: dict) -> dict:
    """One simulated execution (:func:`gpgrasp.execution.trial.run_trial`)."""
    from ..execution.trial import run_trial

    return run_trial(cell).to_dict()


# ------------------------------------------------------------------------------ the grid
@dataclass
class ExperimentGrid:
    """Objects x S_thresh x hands x grasps x controllers x trials, run stage by stage.

    ``work`` holds the models, grasps, configurations and ``cells.jsonl``; the results of a
    stage are read back from that file, so a rerun skips finished cells (:meth:`bind` refuses a
    work folder made with other settings). ``azimuths`` gives the camera azimuth (degrees) of an
    object's partial view by label (absent: the modelling stage's default); ``params`` the
    controller parameters per controller (absent: :class:`ControllerParams`' defaults).
    """

    objects: list[tuple[str, str]]
    profile: Profile
    work: Path
    seed: int = 0
    controllers: tuple[str, ...] = ("uncertainty", "position")
    executor: object = None
    progress: bool = False
    records: dict = field(default_factory=dict)
    azimuths: dict = field(default_factory=dict)
    params: dict = field(default_factory=dict)

    def __post_init__(self):
        self.work = Path(self.work)
        for sub in ("models", "grasps", "configs"):
            (self.work / sub).mkdir(parents=True, exist_ok=True)
        self.executor = self.executor or LocalPool()
        self.cells_file = self.work / "cells.jsonl"

    def run(self, fn, cells: list[dict], desc: str) -> dict[str, dict]:
        """Run the ``cells`` not yet done (``fn`` a top-level cell function); their records by key."""
        return self._run(fn, cells, desc)

    def _run(self, fn, cells: list[dict], desc: str) -> dict[str, dict]:
        recs = run_cells(fn, cells, self.cells_file, self.executor, progress=self.progress, desc=desc)
        out = {r["key"]: r for r in recs}
        self.records.update(out)
        return out

    def model_path(self, label: str, view: str) -> str:
        return str(self.work / "models" / f"{label}-{view}.npz")

    def bind(self, manifest: dict) -> None:
        """Tie the work folder to ``manifest`` (what its cells depend on beyond their keys):
        written on the first run, a ``ValueError`` when a later run's differs (its finished
        cells would be taken for this run's)."""
        import json

        from .._io import to_json

        path = self.work / "manifest.json"
        want = json.loads(to_json(manifest))
        if path.is_file():
            try:
                have = json.loads(path.read_text())
            except (OSError, ValueError):
                have = None
            if have != want:
                diff = sorted(k for k in set(want) | set(have or {}) if (have or {}).get(k) != want.get(k))
                raise ValueError(
                    f"{self.work} holds the cells of a run with other settings ({', '.join(diff)}); "
                    "give another output folder or remove it"
                )
            return
        write_json(path, want)

    def run_shapes(self, views=("full", "partial")) -> dict:
        cells = [
            {
                "key": f"shape/{label}/{view}",
                "source": src,
                "view": view,
                "seed": self.seed,
                "model": self.model_path(label, view),
            }
            for label, src in self.objects
            for view in views
        ]
        for c in cells:
            label = c["key"].split("/")[1]
            if label in self.azimuths:
                c["azimuth_deg"] = float(self.azimuths[label])
        return self._run(shape_cell, cells, "shape models")

    def run_plans(self) -> dict:
        cells = [
            {
                "key": f"plan/{label}/{s:g}",
                "model": self.model_path(label, "partial"),
                "s_thresh": s,
                "starts": self.profile.starts,
                "seed": self.seed,
                "grasps": str(self.work / "grasps" / f"{label}-{s:g}.json"),
            }
            for label, _ in self.objects
            for s in self.profile.s_thresholds
        ]
        return self._run(plan_cell, cells, "planning")

    def run_selections(self) -> dict:
        cells = [
            {
                "key": f"select/{label}/{s:g}/{hand}",
                "source": src,
                "hand": hand,
                "model": self.model_path(label, "partial"),
                "grasps": str(self.work / "grasps" / f"{label}-{s:g}.json"),
                "configs": str(self.work / "configs" / f"{label}-{s:g}-{hand}.json"),
                "grasps_per_cell": self.profile.grasps_per_cell,
                "max_tried": self.profile.max_tried,
                **(
                    {"planner": "hand", "s_thresh": s, "seed": self.seed}
                    if self.profile.planner == "hand"
                    else {}
                ),
            }
            for label, src in self.objects
            for s in self.profile.s_thresholds
            for hand in self.profile.hands
        ]
        return self._run(select_cell, cells, "hand configurations")

    def robot_settings(self, label: str):
        """The trials' settings for an object: what the robot knows of the mass, the partial-view
        GP's volume x the density prior."""
        from ..execution.settings import TrialSettings
        from ..shape.gpis import GPIS

        return TrialSettings().knowing(gp=GPIS.load(self.model_path(label, "partial")))

    def chosen_grasps(self, label: str, s: float, hand: str) -> list:
        """(index, grasp, configuration) of the grasps the selection stage chose."""
        from ..execution.runner import realizable_grasps
        from ..formats.configurations import load_configurations

        _, results = load_configurations(self.work / "configs" / f"{label}-{s:g}-{hand}.json")
        return [(r.index, r.grasp, r.best) for r in realizable_grasps(results)]

    def trial_cells(self) -> list[dict]:
        from dataclasses import replace

        from ..execution.controller import ControllerParams
        from ..execution.runner import cells_for

        cells = []
        for label, src in self.objects:
            base = self.robot_settings(label)
            for s in self.profile.s_thresholds:
                for hand in self.profile.hands:
                    chosen = self.chosen_grasps(label, s, hand)
                    for ctl in self.controllers:
                        settings = base
                        if ctl in self.params:
                            settings = replace(base, controller=ControllerParams.from_dict(self.params[ctl]))
                        for c in cells_for(
                            hand,
                            src,
                            chosen,
                            controllers=(ctl,),
                            trials=self.profile.trials,
                            seed=self.seed,
                            settings=settings,
                        ):
                            c["key"] = (
                                f"trial/{label}/{s:g}/{hand}/{c['grasp_index']}/{c['controller']}/{c['seed']}"
                            )
                            c["label"], c["s_thresh"] = label, s
                            cells.append(c)
        return cells

    def run_trials(self) -> dict:
        return self._run(trial_cell, self.trial_cells(), "trials")

    def run_ik(self) -> dict:
        cells = [
            {"key": f"ik/{hand}", "hand": hand, "n": self.profile.ik_test, "seed": self.seed}
            for hand in ("barrett", "allegro")
        ]
        return self._run(ik_cell, cells, "IK evaluation")

    def run_all(self) -> dict:
        self.run_ik()
        self.run_shapes()
        self.run_plans()
        self.run_selections()
        self.run_trials()
        return self.records

    # ---------------------------------------------------------------------- tables
    def success_rows(self) -> list[dict]:
        """Per object, S_thresh, hand and controller: trials, successes, stable % with its Wilson
        95 % interval, disturbance %, the grasps executed and the failures by cause."""
        from ..execution.runner import count_reasons
        from .tables import wilson_interval

        groups: dict = {}
        for rec in self.records.values():
            if not rec["key"].startswith("trial/"):
                continue
            c, r = rec["cell"], rec["result"]
            k = (c["label"], float(c["s_thresh"]), c["hand"], c["controller"])
            groups.setdefault(k, []).append((c, r))
        rows = []
        prior: dict = {}  # per object: the partial-view GP's prior variance psi^3
        for (label, s, hand, ctl), crs in sorted(groups.items()):
            rs = [r for _, r in crs]
            if label not in prior:
                prior[label] = _prior_variance(self.model_path(label, "partial"))
            wins = int(sum(bool(r["success"]) for r in rs))
            rows.append(
                {
                    "object": label,
                    "s_thresh": s,
                    "s_thresh_relative": None if prior[label] is None else s / prior[label],
                    "hand": hand,
                    "controller": ctl,
                    "grasps": len({c["grasp_index"] for c, _ in crs}),
                    "trials": len(rs),
                    "successes": wins,
                    "stable_percent": 100.0 * wins / len(rs),
                    "stable_wilson95": [100.0 * v for v in wilson_interval(wins, len(rs))],
                    "disturbance_percent": 100.0 * float(np.mean([r["disturbance_success"] for r in rs])),
                    "failures": count_reasons(_Reasons(r) for r in rs),
                    "wall_seconds": float(sum(r["wall_seconds"] for r in rs)),
                }
            )
        return rows

    def summary(self) -> dict:
        return {
            "objects": self.objects,
            "profile": asdict(self.profile),
            "seed": self.seed,
            "cells": len(self.records),
            "work": str(self.work),
            "executor": self.executor.describe(),
            "pid": os.getpid(),
        }


class _Reasons:
    """A trial record seen as :func:`count_reasons` reads a result (its ``reason``)."""

    def __init__(self, rec: dict):
        self.reason = rec.get("reason")


# ------------------------------------------------------------------------------ tables
def _result(grid: ExperimentGrid, key: str) -> dict | None:
    rec = grid.records.get(key)
    return None if rec is None else rec["result"]


def table3(grid: ExperimentGrid):
    """Table 3: points kept by the filter and seconds of filtering and modelling (full views, as
    the paper's laser scans), with the partial views' figures beside."""
    from .tables import PAPER, Table

    rows = []
    for label, _ in grid.objects:
        full = _result(grid, f"shape/{label}/full") or {}
        part = _result(grid, f"shape/{label}/partial") or {}
        paper = PAPER["table3"].get(label, ("-", "-", "-"))
        rows.append(
            {
                "object": label,
                "raw points": full.get("n_raw"),
                "kept (Nb.)": full.get("n_train"),
                "filter s (Time1)": full.get("filter_seconds"),
                "fit s (Time2)": full.get("fit_seconds"),
                "surface error mm": full.get("surface_error_mm"),
                "query points/s": full.get("query_points_per_s"),
                "partial: kept": part.get("n_train"),
                "partial: var seen": part.get("var_seen"),
                "partial: var unseen": part.get("var_unseen"),
                "paper Nb.": paper[0],
                "paper Time1 s": paper[1],
                "paper Time2 s": paper[2],
            }
        )
    return Table(
        "table3",
        "Table 3: GPIS training points and computation time",
        rows,
        seed=grid.seed,
        notes=[
            "1,000 raw points per view; full view = uniform surface samples, partial = one depth camera.",
            "Paper: 8 GB machine with a 2.4 GHz CPU, full laser-scanned clouds.",
            "'-' where the paper has no row.",
        ],
    )


def table4(grid: ExperimentGrid):
    """Table 4: grasps found of the starts, seconds per trial and Q, S_thresh = 0.03."""
    from .tables import PAPER, Table

    s = min(grid.profile.s_thresholds)
    rows = []
    for label, _ in grid.objects:
        r = _result(grid, f"plan/{label}/{s:g}") or {}
        paper = PAPER["table4"].get(label, ("-", "-", "-"))
        q = "-" if r.get("Q_cm_mean") is None else f"{r['Q_cm_mean']:.3f} +- {r['Q_cm_std']:.3f}"
        rows.append(
            {
                "object": label,
                "grasps (Nb.) of starts": f"{r.get('kept_before_dedup')} / {r.get('starts')}",
                "distinct grasps": r.get("grasps"),
                "s per trial": f"{r.get('seconds_per_trial_mean', 0):.4f} +- "
                f"{r.get('seconds_per_trial_std', 0):.4f}",
                "s per trial (median)": r.get("seconds_per_trial_median"),
                "Q (cm)": q,
                "paper Nb. of 1000": paper[0],
                "paper s per trial": paper[1],
                "paper Q (cm)": paper[2],
            }
        )
    return Table(
        "table4",
        f"Table 4: contact planning (partial-view models, S_thresh {s:g})",
        rows,
        seed=grid.seed,
        notes=[
            "Grasps: starts that converged to a grasp passing the constraint and form-closure checks.",
            "Solver: batched interior point finished by warm-started IPOPT (IPOPT alone for the rest).",
        ],
    )


def table5(grid: ExperimentGrid):
    """Table 5: the joint MAE of the IK model (rad), four Barrett test cases and overall; the
    Allegro's overall MAE (the paper's Fig. 8) beside."""
    from .tables import PAPER, Table

    b = _result(grid, "ik/barrett") or {}
    a = _result(grid, "ik/allegro") or {}
    rows = []
    for j, name in enumerate(b.get("joints", [])):
        row = {"joint": name}
        for c in range(len(b["cases_mae_rad"])):
            row[f"case {c + 1}"] = round(b["cases_mae_rad"][c][j], 3)
        row["overall"] = f"{b['mae_rad'][j]:.3f} +- {b['mae_spread_rad'][j]:.3f}"
        row["paper overall"] = PAPER["table5"].get(f"J{j + 1}", "-")
        rows.append(row)
    notes = [
        f"Barrett: {b.get('test_samples')} fresh test configurations, m = {b.get('components')} "
        "(the paper: 6 x 10^5 test configurations, m = 36)."
    ]
    if a:
        mean = float(np.mean(a["mae_rad"]))
        notes.append(
            f"Allegro ({len(a['joints'])} joints, {a['test_samples']} test configurations, m = "
            f"{a['components']}): mean joint MAE {mean:.3f} rad (the paper: about 0.2 rad, Fig. 8)."
        )
    title = "Table 5: joint MAE of the IK model (rad), Barrett hand"
    return Table("table5", title, rows, seed=grid.seed, notes=notes)


def _pooled(rows: list[dict]) -> tuple[int, int, int]:
    """(successes, trials, grasps) of success rows pooled."""
    return (
        sum(r["successes"] for r in rows),
        sum(r["trials"] for r in rows),
        sum(r["grasps"] for r in rows),
    )


def _rate(rows: list[dict]) -> tuple:
    """(stable %, Wilson 95 % cell, trials) of success rows pooled; ``"-"`` where there are none."""
    from .tables import rate_interval

    k, n, _ = _pooled(rows)
    return ("-", "-", 0) if n == 0 else (round(100.0 * k / n, 1), rate_interval(k, n), n)


def _select(rows: list[dict], **match) -> list[dict]:
    return [r for r in rows if all(r[k] == v for k, v in match.items())]


def table6(grid: ExperimentGrid):
    """Table 6: % stable grasps of the uncertainty-aware controller, by object and S_thresh, each
    cell with its Wilson 95 % interval and its grasps and trials; the objects pooled per band."""
    from .tables import PAPER, Table

    rows = []
    unc = _select(grid.success_rows(), controller="uncertainty")
    labels = [label for label, _ in grid.objects]
    for label in [*labels, "all objects"]:
        prior = None if label == "all objects" else _prior_variance(grid.model_path(label, "partial"))
        for s in grid.profile.s_thresholds:
            row = {"object": label, "S_thresh <": s}
            row["S_thresh / psi^3"] = "-" if prior is None else float(f"{s / prior:.3g}")
            row["friction"] = "-" if label == "all objects" else _object_friction(label, grid)
            for hand in grid.profile.hands:
                match = dict(s_thresh=float(s), hand=hand)
                sel = unc if label == "all objects" else _select(unc, object=label)
                cell = _select(sel, **match)
                pct, ci, n = _rate(cell)
                grasps = _pooled(cell)[2]
                row[f"{hand} stable %"], row[f"{hand} 95% CI"] = pct, ci
                row[f"{hand} grasps / trials"] = f"{grasps} / {n}"
            row["paper (real Allegro) %"] = PAPER["table6"].get(label, {}).get(s, "-")
            rows.append(row)
    return Table(
        "table6",
        "Table 6: % stable grasps after lifting, uncertainty-aware controller",
        rows,
        seed=grid.seed,
        notes=[
            "95% CI: the Wilson score interval of the cell's trials; grasps / trials: how many "
            "grasps were executed in the band and the trials behind the rate.",
            "'-' in a hand's column: no planned grasp of that band had a collision-free configuration.",
            "S_thresh / psi^3: the bound as a fraction of the GP's prior variance (psi = 1.5 D here; "
            "the paper's 0.03/0.06/0.10 with psi = D are 0.03/D^3 etc. of its prior, i.e. 3.375 x "
            "its values in absolute terms under psi = 1.5 D).",
            "friction: the true friction of the simulated object (trials draw +-20 % about it); "
            "the robot plans its forces with TrialSettings.assumed_mu.",
            *_gains_notes(grid),
        ],
    )


def _gains_notes(grid: ExperimentGrid) -> list[str]:
    if not grid.params:
        return ["Controller parameters: ControllerParams' defaults (not tuned)."]
    return [
        "Controller parameters tuned by gpgrasp tune-controllers on the tuning set (summary.json "
        "'tuning'): "
        + "; ".join(
            f"{ctl}: " + ", ".join(f"{k} {v:.4g}" for k, v in p.items()) for ctl, p in grid.params.items()
        )
    ]


def table7(grid: ExperimentGrid):
    """Table 7: the two controllers at the smallest S_thresh, per hand and both hands pooled,
    each with its Wilson 95 % interval; the objects pooled; the paper's real-robot figures."""
    from .tables import PAPER, Table

    s = float(min(grid.profile.s_thresholds))
    band = _select(grid.success_rows(), s_thresh=s)
    rows = []
    for label in [*(label for label, _ in grid.objects), "all objects"]:
        sel = band if label == "all objects" else _select(band, object=label)
        row = {"object": label, "friction": "-" if label == "all objects" else _object_friction(label, grid)}
        for hand in grid.profile.hands:
            for ctl, short in (("uncertainty", "unc."), ("position", "pos.")):
                cell = _select(sel, hand=hand, controller=ctl)
                pct, ci, n = _rate(cell)
                row[f"{hand} {short} %"], row[f"{hand} {short} 95% CI"] = pct, ci
                row[f"{hand} {short} trials"] = n
                row[f"{hand} {short} disturbance %"] = (
                    "-"
                    if not cell
                    else round(sum(r["disturbance_percent"] * r["trials"] for r in cell) / n, 1)
                )
        for ctl, short in (("uncertainty", "unc."), ("position", "pos.")):
            pct, ci, n = _rate(_select(sel, controller=ctl))
            row[f"both hands {short} %"], row[f"both hands {short} 95% CI"] = pct, ci
        paper = PAPER["table7"].get(label)
        if label == "all objects":
            paper = ("40-63", "10-17")
        row["paper unc. %"], row["paper pos. %"] = paper if paper else ("-", "-")
        rows.append(row)
    return Table(
        "table7",
        f"Table 7: uncertainty-aware (unc.) vs position (pos.) control, S_thresh < {s:g}",
        rows,
        seed=grid.seed,
        notes=[
            "95% CI: Wilson score interval; 'both hands': the trials of both hands pooled.",
            "Paper (real Allegro, 30 trials per object): unc. 40-63 %, pos. 10-17 % (cylinder, "
            "spray bottle, jug); its 'all objects' row gives that range.",
            "Disturbance: the grasp also holds the object's weight applied along "
            "+-x, +-y, +-z in turn (DexGraspBench style).",
            "'-': no planned grasp of the band had a collision-free configuration (see Table 6).",
            *_gains_notes(grid),
        ],
    )


def failures_table(grid: ExperimentGrid):
    """The failure causes per object and controller (every band and hand), with the share of
    "finger missed"."""
    from .tables import Table

    srows = grid.success_rows()
    causes = sorted({c for r in srows for c in r["failures"]})
    rows = []
    for label in [*(label for label, _ in grid.objects), "all objects"]:
        sel = srows if label == "all objects" else _select(srows, object=label)
        for ctl in grid.controllers:
            cell = _select(sel, controller=ctl)
            k, n, _ = _pooled(cell)
            row = {"object": label, "controller": ctl, "trials": n, "stable": k}
            for c in causes:
                row[c] = sum(r["failures"].get(c, 0) for r in cell)
            missed = row.get("finger missed", 0)
            row["finger missed %"] = "-" if n == 0 else round(100.0 * missed / n, 1)
            rows.append(row)
    return Table(
        "failures",
        "Failure causes per object and controller (all S_thresh bands and hands)",
        rows,
        seed=grid.seed,
        notes=["Each failed trial counts once, under the first cause (TrialResult.reason)."],
    )


def protocol_targets(grid: ExperimentGrid) -> dict:
    """Issue 13's figures on this run: the controllers at the smallest band (per object, both hands
    pooled), the share of "finger missed" over all trials (and, apart, of "finger stopped
    short": a finger stopped on its way, e.g. by a link on the object) and the trials per second
    per core."""
    s = float(min(grid.profile.s_thresholds))
    srows = grid.success_rows()
    per_object = {}
    for label, _ in grid.objects:
        rates = {}
        for ctl in ("uncertainty", "position"):
            k, n, _ = _pooled(_select(srows, object=label, s_thresh=s, controller=ctl))
            rates[ctl] = None if n == 0 else 100.0 * k / n
        per_object[label] = rates
    both = [v for v in per_object.values() if None not in v.values()]
    unc = float(np.mean([v["uncertainty"] for v in both])) if both else None
    pos = float(np.mean([v["position"] for v in both])) if both else None
    k, n, _ = _pooled(srows)
    missed = sum(r["failures"].get("finger missed", 0) for r in srows)
    short = sum(r["failures"].get("finger stopped short", 0) for r in srows)
    wall = sum(r["wall_seconds"] for r in srows)
    return {
        "s_thresh": s,
        "per_object_stable_percent": per_object,
        "uncertainty_mean_percent": unc,
        "position_mean_percent": pos,
        "difference_points": None if unc is None else unc - pos,
        "objects_where_uncertainty_is_below": [
            o for o, v in per_object.items() if v in both and v["uncertainty"] < v["position"]
        ],
        "finger_missed_percent": None if n == 0 else 100.0 * missed / n,
        "finger_stopped_short_percent": None if n == 0 else 100.0 * short / n,
        "trials": n,
        "trials_per_second_per_core": None if wall <= 0 else n / wall,
        "targets": {
            "uncertainty_mean_percent >= 80": None if unc is None else unc >= 80,
            "difference_points >= 20": None if unc is None else unc - pos >= 20,
            "uncertainty never below position": None
            if unc is None
            else all(v["uncertainty"] >= v["position"] for v in both),
            "finger_missed_percent < 10": None if n == 0 else 100.0 * missed / n < 10,
            "trials_per_second_per_core >= 4": None if wall <= 0 else n / wall >= 4,
        },
    }


# ------------------------------------------------------------------------------ runs
def _models(grid: ExperimentGrid, view: str):
    from ..shape.gpis import GPIS

    return [(label, view, GPIS.load(grid.model_path(label, view))) for label, _ in grid.objects]


def _figures(grid: ExperimentGrid, out: Path) -> list[Path]:
    from ..formats.configurations import load_configurations
    from ..formats.grasps import load_grasps
    from ..hands import Hand
    from .figures import figure4, figure5, figure_hand_grasps

    paths = []
    views = [
        v for v in ("full", "partial") if (grid.work / "models" / f"{grid.objects[0][0]}-{v}.npz").is_file()
    ]
    models = [m for v in views for m in _models(grid, v)]
    figure4(models, out / "fig4.png")
    paths.append(out / "fig4.png")
    s = min(grid.profile.s_thresholds)
    gps = {label: gp for label, view, gp in models if view == "partial"}
    plans = []
    for label, _ in grid.objects:
        plans.append((label, gps[label], load_grasps(grid.work / "grasps" / f"{label}-{s:g}.json")))
    figure5(plans, out / "fig5.png")
    paths.append(out / "fig5.png")
    paths += _ik_figures(grid, out)
    for hand_name, fig in (("barrett", "fig11"), ("allegro", "fig12")):
        if hand_name not in grid.profile.hands:
            continue
        items = []
        for label, _ in grid.objects:
            for r in load_configurations(grid.work / "configs" / f"{label}-{s:g}-{hand_name}.json")[1]:
                if r.best is not None:
                    items.append((label, gps[label], r))
                    break
        figure_hand_grasps(
            Hand.load(hand_name),
            items[:5],
            out / f"{fig}.png",
            title=f"Fig. {fig[3:]}: grasps for the {hand_name} hand (S_thresh {s:g})",
        )
        paths.append(out / f"{fig}.png")
    return paths


def _ik_figures(grid: ExperimentGrid, out: Path) -> list[Path]:
    """Fig. 6 (BIC of both hands' models), Fig. 7 (four Barrett cases), Fig. 8 (Allegro MAE)."""
    from ..hands import Hand
    from ..ik.learning import IKModel
    from .figures import figure6, figure7, figure8

    hands = {n: Hand.load(n) for n in ("barrett", "allegro")}
    figure6([(n, IKModel.for_hand(h)) for n, h in hands.items()], out / "fig6.png")
    paths = [out / "fig6.png"]
    b, a = _result(grid, "ik/barrett"), _result(grid, "ik/allegro")
    if b:
        figure7(hands["barrett"], b, out / "fig7.png")
        paths.append(out / "fig7.png")
    if a:
        figure8(a, out / "fig8.png")
        paths.append(out / "fig8.png")
    return paths


def reproduce(
    out: str | os.PathLike,
    *,
    quick: bool = False,
    executor=None,
    seed: int = 0,
    progress: bool = False,
    objects: list[tuple[str, str]] | None = None,
    profile: Profile | None = None,
    gains: dict | None = None,
    planner: str | None = None,
) -> dict:
    """Regenerate the paper's tables (Markdown and CSV) and figures (PNG) into ``out``.

    ``planner`` is stage 3's route (:attr:`Profile.planner`; None: the profile's, or with
    ``gains`` the route they were tuned on; a ``ValueError`` where it differs from theirs).

    ``gains`` (a document of :func:`gpgrasp.formats.gains.load_gains`): the controllers run with
    its tuned parameters on the evaluation set (:mod:`gpgrasp.experiments.protocol`: the shared
    meshes from other azimuths, unless ``objects`` is given), and the tuning's record is written
    into ``summary.json``. A ``ValueError`` when the gains were tuned on an object or azimuth of
    this run.
    """
    from .tables import machine_info

    profile = profile or PROFILES["quick" if quick else "full"]
    if gains is not None:
        tuned = (gains.get("procedure") or {}).get("planner", "contact")
        if planner is not None and planner != tuned:
            raise ValueError(f"the gains were tuned on the {tuned} route: reproduce with --planner {tuned}")
        planner = tuned
    if planner is not None:
        profile = replace(profile, planner=planner)
    azimuths: dict = {}
    params: dict = {}
    if gains is not None:
        from ..formats.gains import controller_overrides
        from .protocol import EVALUATION_AZIMUTHS_DEG, evaluation_objects, view_labels

        params = controller_overrides(gains)
        objects, azimuths = view_labels(
            objects or evaluation_objects(SHARED_OBJECTS), EVALUATION_AZIMUTHS_DEG
        )
        _check_not_tuned_on(gains, objects, azimuths)
    objects = objects or default_objects(profile.shared)
    out = check_writable(out, what="output folder", folder=True, parents=True)
    out.mkdir(parents=True, exist_ok=True)
    grid = ExperimentGrid(
        objects,
        profile,
        out / "work",
        seed,
        executor=executor,
        progress=progress,
        azimuths=azimuths,
        params=params,
    )
    grid.bind(
        {"objects": objects, "profile": asdict(profile), "seed": seed, "azimuths": azimuths, "params": params}
    )
    t0 = time.perf_counter()
    timings = {}
    for name, stage in (
        ("ik", grid.run_ik),
        ("shapes", grid.run_shapes),
        ("plans", grid.run_plans),
        ("selections", grid.run_selections),
        ("trials", grid.run_trials),
    ):
        t = time.perf_counter()
        stage()
        timings[name] = round(time.perf_counter() - t, 2)
    tables = [table3(grid), table4(grid), table5(grid), table6(grid), table7(grid), failures_table(grid)]
    files = [p for t in tables for p in t.write(out)]
    files += _figures(grid, out)
    summary = {
        "seconds": round(time.perf_counter() - t0, 2),
        "stage_seconds": timings,
        "machine": machine_info(),
        **grid.summary(),
        "azimuths_deg": azimuths,
        "controller_params": {ctl: _full_params(params.get(ctl)) for ctl in grid.controllers},
        "tuning": gains,
        "protocol": protocol_targets(grid),
        "tables": {t.name: {"rows": len(t.rows), "filled": t.filled()} for t in tables},
        "files": sorted(p.name for p in files),
    }
    write_json(out / "summary.json", summary)
    return summary


def _full_params(overrides: dict | None) -> dict:
    """The full parameter set a controller ran with (the defaults under ``overrides``)."""
    from ..execution.controller import ControllerParams

    return ControllerParams.from_dict(overrides).to_dict()


def _check_not_tuned_on(gains: dict, objects, azimuths: dict) -> None:
    """A ``ValueError`` where the gains' tuning set holds an object (its source) or an azimuth
    of the run: the tables would report what was tuned on."""
    tuned = gains.get("tuning_set") or {}
    sources = {str(s) for s in tuned.get("sources", [])}
    same = sorted(label for label, src in objects if str(src) in sources)
    if same:
        raise ValueError(f"the gains were tuned on {', '.join(same)}: evaluate on other objects")
    tuned_az = {float(a) for a in tuned.get("azimuths_deg", [])}
    if tuned_az & set(azimuths.values()):
        raise ValueError(f"the gains were tuned from the azimuths {sorted(tuned_az)}: evaluate from others")


def batch(
    sources: list[str],
    out: str | os.PathLike,
    *,
    hand: str = "allegro",
    s_thresh: float = 0.03,
    quick: bool = True,
    executor=None,
    seed: int = 0,
    progress: bool = False,
) -> dict:
    """The pipeline over a user's object set (mesh paths), as cells; returns and writes per-object
    figures (``batch.md``/``.csv``) and ``summary.json``."""
    from .tables import Table, machine_info

    base = PROFILES["quick" if quick else "full"]
    profile = Profile(
        starts=base.starts,
        trials=base.trials,
        hands=(hand,),
        s_thresholds=(float(s_thresh),),
        grasps_per_cell=base.grasps_per_cell,
        shared=False,
    )
    labels: dict[str, int] = {}
    objects = []
    for src in sources:
        stem = Path(src).stem if Path(src).suffix else str(src)
        labels[stem] = labels.get(stem, 0) + 1
        objects.append((stem if labels[stem] == 1 else f"{stem}-{labels[stem]}", str(src)))
    out = check_writable(out, what="output folder", folder=True, parents=True)
    out.mkdir(parents=True, exist_ok=True)
    grid = ExperimentGrid(objects, profile, out / "work", seed, executor=executor, progress=progress)
    t0 = time.perf_counter()
    grid.run_shapes(views=("partial",))
    grid.run_plans()
    grid.run_selections()
    grid.run_trials()
    by = {(r["object"], r["controller"]): r for r in grid.success_rows()}
    rows = []
    for label, src in objects:
        shape = _result(grid, f"shape/{label}/partial") or {}
        plan = _result(grid, f"plan/{label}/{s_thresh:g}") or {}
        sel = _result(grid, f"select/{label}/{s_thresh:g}/{hand}") or {}
        row = {
            "object": label,
            "source": src,
            "training points": shape.get("n_train"),
            "grasps planned": plan.get("grasps"),
            "realizable (tried)": f"{sel.get('realizable')} ({sel.get('tried')})",
            "executed": len(sel.get("chosen", [])),
        }
        for ctl in grid.controllers:
            r = by.get((label, ctl))
            row[f"{ctl} stable %"] = "-" if r is None else round(r["stable_percent"], 1)
        rows.append(row)
    table = Table("batch", f"gpgrasp batch: {hand}, S_thresh {s_thresh:g}", rows, seed=seed)
    files = table.write(out)
    summary = {
        "seconds": round(time.perf_counter() - t0, 2),
        "machine": machine_info(),
        **grid.summary(),
        "rows": rows,
        "files": [p.name for p in files],
    }
    write_json(out / "summary.json", summary)
    return summary

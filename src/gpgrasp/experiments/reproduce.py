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
``ikeval/HAND``             the learned hand IK on held-out configurations (Table 5, Figs. 7-8)
"""

from __future__ import annotations

import os
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from .._io import check_writable, write_json
from .executor import LocalPool, run_cells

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

SHARED_OBJECTS = Path(__file__).resolve().parents[3].parent / "shared" / "objects"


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
    res = model_from_mesh(
        obj.mesh, ViewSpec(view=cell["view"]), points=cell.get("points", 1000), gp=GPIS(), rng=rng
    )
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
    variance first) until ``grasps_per_cell`` are realizable; save and return them."""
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
    options = ConfigureOptions(screen=ScreenOptions(degenerate="skip"))
    tried = configure_in_groups(
        grasps, cell["hand"], gp, order, cell["grasps_per_cell"], table_z_obj=table_z, options=options
    )
    chosen = realizable_grasps(tried, cell["grasps_per_cell"])
    save_configurations(
        cell["configs"], chosen, cell["hand"], model_path=cell["model"], grasps_file=cell["grasps"]
    )
    return {
        "planned": len(grasps),
        "tried": len(tried),
        "feasible": int(sum(r.feasible for r in tried)),
        "realizable": len(realizable_grasps(tried)),
        "chosen": [r.index for r in chosen],
        "summed_variance": [float(np.sum(r.grasp.variances)) for r in chosen],
        "seconds": round(time.perf_counter() - t0, 3),
    }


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
    stage are read back from that file, so a rerun skips finished cells.
    """

    objects: list[tuple[str, str]]
    profile: Profile
    work: Path
    seed: int = 0
    controllers: tuple[str, ...] = ("uncertainty", "position")
    executor: object = None
    progress: bool = False
    records: dict = field(default_factory=dict)

    def __post_init__(self):
        self.work = Path(self.work)
        for sub in ("models", "grasps", "configs"):
            (self.work / sub).mkdir(parents=True, exist_ok=True)
        self.executor = self.executor or LocalPool()
        self.cells_file = self.work / "cells.jsonl"

    def _run(self, fn, cells: list[dict], desc: str) -> dict[str, dict]:
        recs = run_cells(fn, cells, self.cells_file, self.executor, progress=self.progress, desc=desc)
        out = {r["key"]: r for r in recs}
        self.records.update(out)
        return out

    def model_path(self, label: str, view: str) -> str:
        return str(self.work / "models" / f"{label}-{view}.npz")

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
            }
            for label, src in self.objects
            for s in self.profile.s_thresholds
            for hand in self.profile.hands
        ]
        return self._run(select_cell, cells, "hand configurations")

    def trial_cells(self) -> list[dict]:
        from ..execution.runner import cells_for, realizable_grasps
        from ..execution.settings import TrialSettings
        from ..formats.configurations import load_configurations
        from ..shape.gpis import GPIS

        cells = []
        for label, src in self.objects:
            # what the robot knows of the mass: the partial-view GP's volume x the density prior
            settings = TrialSettings().knowing(gp=GPIS.load(self.model_path(label, "partial")))
            for s in self.profile.s_thresholds:
                for hand in self.profile.hands:
                    path = self.work / "configs" / f"{label}-{s:g}-{hand}.json"
                    _, results = load_configurations(path)
                    chosen = [(r.index, r.grasp, r.best) for r in realizable_grasps(results)]
                    for c in cells_for(
                        hand,
                        src,
                        chosen,
                        controllers=self.controllers,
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
        """Per object, S_thresh, hand and controller: trials, stable %, disturbance %."""
        groups: dict = {}
        for rec in self.records.values():
            if not rec["key"].startswith("trial/"):
                continue
            c, r = rec["cell"], rec["result"]
            k = (c["label"], float(c["s_thresh"]), c["hand"], c["controller"])
            groups.setdefault(k, []).append(r)
        rows = []
        prior: dict = {}  # per object: the partial-view GP's prior variance psi^3
        for (label, s, hand, ctl), rs in sorted(groups.items()):
            if label not in prior:
                prior[label] = _prior_variance(self.model_path(label, "partial"))
            rows.append(
                {
                    "object": label,
                    "s_thresh": s,
                    "s_thresh_relative": None if prior[label] is None else s / prior[label],
                    "hand": hand,
                    "controller": ctl,
                    "trials": len(rs),
                    "stable_percent": 100.0 * float(np.mean([r["success"] for r in rs])),
                    "disturbance_percent": 100.0 * float(np.mean([r["disturbance_success"] for r in rs])),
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


def table6(grid: ExperimentGrid):
    """Table 6: % stable grasps of the uncertainty-aware controller, by object and S_thresh."""
    from .tables import PAPER, Table

    rows = []
    by = {(r["object"], r["s_thresh"], r["hand"], r["controller"]): r for r in grid.success_rows()}
    for label, _ in grid.objects:
        prior = _prior_variance(grid.model_path(label, "partial"))
        for s in grid.profile.s_thresholds:
            row = {"object": label, "S_thresh <": s}
            row["S_thresh / psi^3"] = "-" if prior is None else float(f"{s / prior:.3g}")
            row["friction"] = _object_friction(label, grid)
            for hand in grid.profile.hands:
                r = by.get((label, float(s), hand, "uncertainty"))
                sel = _result(grid, f"select/{label}/{s:g}/{hand}") or {}
                row[f"{hand} stable %"] = "-" if r is None else round(r["stable_percent"], 1)
                row[f"{hand} grasps x trials"] = f"{len(sel.get('chosen', []))} x {grid.profile.trials}"
            row["paper (real Allegro) %"] = PAPER["table6"].get(label, {}).get(s, "-")
            rows.append(row)
    return Table(
        "table6",
        "Table 6: % stable grasps after lifting, uncertainty-aware controller",
        rows,
        seed=grid.seed,
        notes=[
            "'-' in a hand's column: no planned grasp of that band had a collision-free configuration.",
            "S_thresh / psi^3: the bound as a fraction of the GP's prior variance (psi = 1.5 D here; "
            "the paper's 0.03/0.06/0.10 with psi = D are 0.03/D^3 etc. of its prior, i.e. 3.375 x "
            "its values in absolute terms under psi = 1.5 D).",
            "friction: the true friction of the simulated object (trials draw +-20 % about it); "
            "the robot plans its forces with TrialSettings.assumed_mu.",
        ],
    )


def table7(grid: ExperimentGrid):
    """Table 7: the two controllers at the smallest S_thresh."""
    from .tables import PAPER, Table

    s = float(min(grid.profile.s_thresholds))
    by = {(r["object"], r["s_thresh"], r["hand"], r["controller"]): r for r in grid.success_rows()}
    rows = []
    for label, _ in grid.objects:
        row = {"object": label, "friction": _object_friction(label, grid)}
        for hand in grid.profile.hands:
            for ctl, short in (("uncertainty", "unc."), ("position", "pos.")):
                r = by.get((label, s, hand, ctl))
                row[f"{hand} {short} %"] = "-" if r is None else round(r["stable_percent"], 1)
                row[f"{hand} {short} disturbance %"] = (
                    "-" if r is None else round(r["disturbance_percent"], 1)
                )
        paper = PAPER["table7"].get(label)
        row["paper unc. %"], row["paper pos. %"] = paper if paper else ("-", "-")
        rows.append(row)
    return Table(
        "table7",
        f"Table 7: uncertainty-aware (unc.) vs position (pos.) control, S_thresh < {s:g}",
        rows,
        seed=grid.seed,
        notes=[
            "Disturbance: the grasp also holds the object's weight applied along "
            "+-x, +-y, +-z in turn (DexGraspBench style).",
            "'-': no planned grasp of the band had a collision-free configuration (see Table 6).",
        ],
    )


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
) -> dict:
    """Regenerate the paper's tables (Markdown and CSV) and figures (PNG) into ``out``."""
    from .tables import machine_info

    profile = profile or PROFILES["quick" if quick else "full"]
    objects = objects or default_objects(profile.shared)
    out = check_writable(out, what="output folder", folder=True, parents=True)
    out.mkdir(parents=True, exist_ok=True)
    grid = ExperimentGrid(objects, profile, out / "work", seed, executor=executor, progress=progress)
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
    tables = [table3(grid), table4(grid), table5(grid), table6(grid), table7(grid)]
    files = [p for t in tables for p in t.write(out)]
    files += _figures(grid, out)
    summary = {
        "seconds": round(time.perf_counter() - t0, 2),
        "stage_seconds": timings,
        "machine": machine_info(),
        **grid.summary(),
        "tables": {t.name: {"rows": len(t.rows), "filled": t.filled()} for t in tables},
        "files": sorted(p.name for p in files),
    }
    write_json(out / "summary.json", summary)
    return summary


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

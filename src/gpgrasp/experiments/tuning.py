"""Both controllers tuned by one procedure with the same budget (issue 13): ``gpgrasp tune-controllers``.

The procedure, stated once (:func:`tune_controllers`):

1. The tuning set (:mod:`gpgrasp.experiments.protocol`): the built-in objects, each seen by one
   depth camera from the tuning azimuths, modelled, planned with S_thresh 0.03 (the band of
   Table 7), and given hand configurations exactly as ``gpgrasp reproduce`` does (the same stages
   and cells, :class:`~gpgrasp.experiments.reproduce.ExperimentGrid`); the ``grasps`` first
   realizable grasps (largest summed variance first) per object, view and hand.
2. Per controller, the same number ``candidates`` of parameter settings: the first is
   :class:`~gpgrasp.execution.controller.ControllerParams`' defaults, the others a Latin hypercube
   (seeded) over the ranges of :data:`SEARCH_SPACE`, uniform in the logarithm of every parameter.
   The uncertainty-aware controller's free parameters are ``alpha_p`` (eq. 27), ``alpha_f``
   (eq. 28) and ``grip_gain`` (the grip regulator); the baseline's (the paper's PI controller,
   footnote 8) ``k_iso``, ``k_i``, ``stop_force_n`` and its own ``grip_gain``.
3. Every candidate of both controllers runs the same trials: every tuning grasp ``trials`` times,
   with the same trial seeds (so the same perturbations of pose, friction and sensor noise).
4. A candidate's score is its share of stable grasps after lifting (the paper's success), with
   its Wilson 95 % interval; the winner has the most successes, ties going to the most
   disturbance successes, then to the lower index (the defaults first).

Each trial is a cell of the work folder's ``cells.jsonl`` (:func:`gpgrasp.experiments.executor.run_cells`),
so an interrupted run, rerun with the same arguments, continues where it stopped; the same seed
gives the same candidates, trials and gains.
"""

from __future__ import annotations

import os
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from .._io import check_writable
from .._validation import check_choice, check_int

__all__ = [
    "SEARCH_SPACE",
    "TUNE_PROFILES",
    "TuneProfile",
    "candidate_params",
    "score_candidates",
    "tune_controllers",
    "tune_profile",
]

#: The ranges searched, per controller and parameter: (low, high), sampled uniformly in the log.
#: Each spans the default by about a factor of 5-7 either way: alpha_p (m^2/s) gives the
#: uncertainty-free axis 1.2-40 /s (default 6 /s); alpha_f (N m/s) 0.1-10 x the default; the grip
#: gain (m/(N s)) 0.25-5 x; the baseline's k_iso (1/s) 1.5-40 about 6, k_i (1/s^2) 0.5-50 about
#: the critically damped k_iso^2/4 = 9 (0, the P controller, is the first candidate's), the
#: stop force 0.2-2 N about the paper's 0.5 N.
SEARCH_SPACE = {
    "uncertainty": {"alpha_p": (3e-5, 1e-3), "alpha_f": (3e-3, 0.3), "grip_gain": (5e-3, 0.1)},
    "position": {
        "k_iso": (1.5, 40.0),
        "k_i": (0.5, 50.0),
        "stop_force_n": (0.2, 2.0),
        "grip_gain": (5e-3, 0.1),
    },
}

TUNE_S_THRESH = 0.03


@dataclass(frozen=True)
class TuneProfile:
    """The tuning budget: ``candidates`` settings per controller (the same for both), each run on
    ``grasps`` grasps per object, view and hand (``hands``) ``trials`` times; the planner's
    ``starts`` and the grasps given to the hand stage at most (``max_tried``); the tuning
    azimuths ``azimuths_deg``; stage 3's route ``planner`` (``"contact"``: the paper's, or
    ``"hand"``: the hand-aware synthesis), which ``reproduce --gains`` then takes."""

    candidates: int
    trials: int
    grasps: int
    hands: tuple = ("allegro",)
    azimuths_deg: tuple = (30.0,)
    starts: int = 100
    max_tried: int = 24
    planner: str = "contact"

    def __post_init__(self):
        from .pipeline import PLANNERS

        check_choice("planner", self.planner, PLANNERS)
        check_int("candidates", self.candidates, minimum=1)
        check_int("trials", self.trials, minimum=1)
        check_int("grasps", self.grasps, minimum=1)
        check_int("starts", self.starts, minimum=1)
        check_int("max_tried", self.max_tried, minimum=1)
        if not self.hands or not self.azimuths_deg:
            raise ValueError("a tuning profile needs at least one hand and one azimuth")


TUNE_PROFILES = {
    # 5 objects x 1 view x 1 hand x 2 grasps x 3 trials = 30 trials per candidate, 8 candidates
    # per controller: 480 trials (about 3-4 minutes on 2 cores with the stages before them)
    "quick": TuneProfile(candidates=8, trials=3, grasps=2),
    # 5 objects x 2 views x 2 hands x 3 grasps x 3 trials = 180 trials per candidate, 24 per
    # controller: 8640 trials
    "full": TuneProfile(
        candidates=24,
        trials=3,
        grasps=3,
        hands=("allegro", "barrett"),
        azimuths_deg=(30.0, 210.0),
        starts=200,
    ),
}


def tune_profile(
    name: str,
    *,
    candidates: int | None = None,
    trials: int | None = None,
    grasps: int | None = None,
    planner: str | None = None,
) -> TuneProfile:
    """The named profile (``quick`` or ``full``) with the budget flags (and the route) given in
    place of its own."""
    if name not in TUNE_PROFILES:
        raise ValueError(f"unknown tuning profile {name!r} (known: {', '.join(TUNE_PROFILES)})")
    p = TUNE_PROFILES[name]
    given = (("candidates", candidates), ("trials", trials), ("grasps", grasps), ("planner", planner))
    over = {k: v for k, v in given if v is not None}
    return replace(p, **over)


def _defaults(controller: str) -> dict:
    from ..execution.controller import ControllerParams

    d = ControllerParams()
    if controller == "position":
        return {
            "k_iso": d.isotropic_gain,
            "k_i": d.k_i,
            "stop_force_n": d.stop_force_n,
            "grip_gain": d.grip_gain,
        }
    return {name: getattr(d, name) for name in SEARCH_SPACE[controller]}


def candidate_params(controller: str, n: int, seed: int) -> list[dict]:
    """``n`` parameter settings of ``controller``: its defaults, then ``n - 1`` points of a Latin
    hypercube (seeded by ``seed`` and the controller) over :data:`SEARCH_SPACE`, log-uniform."""
    from scipy.stats import qmc

    if controller not in SEARCH_SPACE:
        raise ValueError(f"unknown controller {controller!r} (known: {', '.join(SEARCH_SPACE)})")
    n = check_int("candidates", n, minimum=1)
    space = SEARCH_SPACE[controller]
    out = [_defaults(controller)]
    if n > 1:
        rng = np.random.default_rng([int(seed), list(SEARCH_SPACE).index(controller), 13])
        u = qmc.LatinHypercube(d=len(space), rng=rng).random(n - 1)
        lo = np.log([r[0] for r in space.values()])
        hi = np.log([r[1] for r in space.values()])
        for row in np.exp(lo + u * (hi - lo)):
            out.append({name: float(f"{v:.4g}") for name, v in zip(space, row, strict=True)})
    return out


def _tuning_cells(grid, candidates: dict[str, list[dict]]) -> list[dict]:
    """The trial cells of every candidate: the same grasps and trial seeds for all of them."""
    from ..execution.controller import ControllerParams
    from ..execution.runner import cells_for

    cells = []
    s = TUNE_S_THRESH
    for label, src in grid.objects:
        base = grid.robot_settings(label)
        for hand in grid.profile.hands:
            chosen = grid.chosen_grasps(label, s, hand)
            for ctl, cands in candidates.items():
                for i, params in enumerate(cands):
                    settings = replace(base, controller=ControllerParams.from_dict(params))
                    for c in cells_for(
                        hand, src, chosen, controllers=(ctl,), trials=grid.profile.trials, seed=grid.seed,
                        settings=settings,
                    ):  # fmt: skip
                        c["key"] = f"tune/{ctl}/{i}/{label}/{hand}/{c['grasp_index']}/{c['seed']}"
                        c.update(label=label, candidate=i, s_thresh=s)
                        cells.append(c)
    return cells


def score_candidates(records, candidates: dict[str, list[dict]]) -> tuple[dict, dict]:
    """Every candidate's score from its trial records, and each controller's winner (most
    successes, then most disturbance successes, then the lower index)."""
    from .tables import wilson_interval

    scored: dict = {ctl: [] for ctl in candidates}
    by: dict = {}
    for rec in records:
        c = rec["cell"]
        by.setdefault((c["controller"], int(c["candidate"])), []).append((c, rec["result"]))
    for ctl, cands in candidates.items():
        for i, params in enumerate(cands):
            crs = by.get((ctl, i), [])
            k = sum(bool(r["success"]) for _, r in crs)
            d = sum(bool(r["disturbance_success"]) for _, r in crs)
            fails: dict = {}
            per_object: dict = {}
            for c, r in crs:
                if r["reason"]:
                    fails[r["reason"]] = fails.get(r["reason"], 0) + 1
                o = per_object.setdefault(c["label"], [0, 0])
                o[0] += bool(r["success"])
                o[1] += 1
            lo, hi = wilson_interval(k, len(crs))
            scored[ctl].append(
                {
                    "index": i,
                    "params": params,
                    "trials": len(crs),
                    "successes": k,
                    "stable_percent": None if not crs else 100.0 * k / len(crs),
                    "wilson95_percent": [100.0 * lo, 100.0 * hi],
                    "disturbance_successes": d,
                    "failures": fails,
                    "per_object_successes_trials": per_object,
                }
            )
    winners = {
        ctl: max(rows, key=lambda r: (r["successes"], r["disturbance_successes"], -r["index"]))
        for ctl, rows in scored.items()
    }
    return scored, winners


def _procedure(profile: TuneProfile) -> dict:
    return {
        "search": "Latin hypercube, log-uniform in each parameter, seeded; "
        "candidate 0 = ControllerParams defaults",
        "candidates_per_controller": profile.candidates,
        "ranges": {ctl: {k: list(v) for k, v in space.items()} for ctl, space in SEARCH_SPACE.items()},
        "score": "stable grasps after lifting / trials (Wilson 95 % interval)",
        "tie_break": "most disturbance successes, then the lower candidate index",
        "same_trials": "every candidate of both controllers runs the same grasps with the same trial seeds",
        "s_thresh": TUNE_S_THRESH,
        "planner": profile.planner,
    }


def tune_controllers(
    out: str | os.PathLike,
    *,
    profile: TuneProfile,
    seed: int | None = None,
    executor=None,
    progress: bool = False,
    objects: list[tuple[str, str]] | None = None,
) -> dict:
    """Run the tuning (see the module docstring) into the folder ``out``: ``gains.json`` (the
    winners, every candidate's score, the procedure, the tuning set and its seeds),
    ``tuning.md``/``.csv`` and the resumable ``work/`` folder. Returns the gains document.

    ``objects`` (label, source): the tuning objects (default :data:`~.protocol.TUNING_OBJECTS`);
    ``seed`` default :data:`~.protocol.TUNING_SEED`.
    """
    from ..formats.gains import save_gains
    from .executor import LocalPool
    from .protocol import TUNING_OBJECTS, TUNING_SEED, view_labels
    from .reproduce import ExperimentGrid, Profile, trial_cell
    from .tables import machine_info

    seed = TUNING_SEED if seed is None else check_int("seed", seed, minimum=0)
    base_objects = objects or [(name, name) for name in TUNING_OBJECTS]
    views, azimuths = view_labels(base_objects, profile.azimuths_deg)
    candidates = {ctl: candidate_params(ctl, profile.candidates, seed) for ctl in SEARCH_SPACE}
    out = check_writable(out, what="output folder", folder=True, parents=True)
    out.mkdir(parents=True, exist_ok=True)
    grid_profile = Profile(
        starts=profile.starts,
        trials=profile.trials,
        grasps_per_cell=profile.grasps,
        hands=tuple(profile.hands),
        s_thresholds=(TUNE_S_THRESH,),
        shared=False,
        max_tried=profile.max_tried,
        planner=profile.planner,
    )
    grid = ExperimentGrid(
        views,
        grid_profile,
        out / "work",
        seed,
        executor=executor or LocalPool(),
        progress=progress,
        azimuths=azimuths,
    )
    grid.bind(
        {"tuning": True, "objects": views, "azimuths": azimuths, "profile": asdict(profile), "seed": seed}
    )
    t0 = time.perf_counter()
    grid.run_shapes(views=("partial",))
    grid.run_plans()
    grid.run_selections()
    cells = _tuning_cells(grid, candidates)
    records = list(grid.run(trial_cell, cells, "tuning trials").values())
    scored, winners = score_candidates(records, candidates)
    doc = {
        "controllers": {ctl: w["params"] for ctl, w in winners.items()},
        "winners": winners,
        "procedure": _procedure(profile),
        "tuning_set": {
            "objects": [label for label, _ in base_objects],
            "sources": [src for _, src in base_objects],
            "azimuths_deg": [float(a) for a in profile.azimuths_deg],
            "hands": list(profile.hands),
            "grasps_per_view_and_hand": profile.grasps,
            "trials_per_grasp": profile.trials,
            "grasps": {
                f"{label}/{hand}": len(grid.chosen_grasps(label, TUNE_S_THRESH, hand))
                for label, _ in views
                for hand in profile.hands
            },
            "seed": seed,
            "trial_seeds": "trial_seed(seed, grasp index, trial) (gpgrasp.execution.trial)",
            "candidate_seed": f"numpy default_rng([{seed}, controller index, 13])",
        },
        "profile": asdict(profile),
        "candidates": scored,
        "trials": len(cells),
        "settings": grid.robot_settings(views[0][0]).to_dict() if views else None,
        "seconds": round(time.perf_counter() - t0, 2),
        "machine": machine_info(),
    }
    _candidates_table(scored, seed).write(out)
    save_gains(Path(out) / "gains.json", doc)
    return doc


def _candidates_table(scored: dict, seed: int):
    from .tables import Table, rate_interval

    names = list(dict.fromkeys(k for space in SEARCH_SPACE.values() for k in space))
    rows = []
    for ctl, cands in scored.items():
        for r in cands:
            row = {"controller": ctl, "candidate": r["index"]}
            row.update({k: f"{r['params'][k]:.4g}" if k in r["params"] else "-" for k in names})
            row["stable %"] = "-" if r["stable_percent"] is None else round(r["stable_percent"], 1)
            row["95% CI"] = rate_interval(r["successes"], r["trials"])
            row["trials"] = r["trials"]
            rows.append(row)
    return Table(
        "tuning",
        "Controller tuning: every candidate on the tuning set (S_thresh 0.03)",
        rows,
        seed=seed,
        notes=[
            "Candidate 0: ControllerParams' defaults; '-': a parameter of the other controller.",
            "95% CI: Wilson score interval. Every candidate ran the same grasps with the same trial seeds.",
        ],
    )

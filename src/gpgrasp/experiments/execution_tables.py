"""Tables 6 and 7 in simulation in one call: model, plan, configure and execute per object.

:func:`run_tables` is the driver of ``benchmarks/bench_execution.py`` (a configurations provider
per call, no files); ``gpgrasp reproduce`` runs the same experiment as resumable cells
(:mod:`gpgrasp.experiments.reproduce`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from .._validation import check_int
from ..execution.runner import count_reasons, simulate_grasps
from ..execution.settings import TrialSettings
from ..execution.trial import CONTROLLER_NAMES, get_hand
from ..hands import Hand
from ..objects import load_object
from ..planning.planner import GraspCandidate

__all__ = ["ConfigurationProvider", "TablesOptions", "run_tables"]

ConfigurationProvider = Callable[[Hand, GraspCandidate, dict], list]


@dataclass(frozen=True)
class TablesOptions:
    """What the experiment varies and how much of it runs: the ``s_thresholds`` bands, the
    ``grasps_per_cell`` executed per (object, hand, band), ``trials`` per grasp and controller,
    the planner's ``starts``, the ``seed``, the ``controllers``, the camera ``view`` (the modelling
    stage's default partial camera; ``"full"`` for a diagnostic without the unseen side) and a
    label of the configurations provider for the record."""

    s_thresholds: tuple = (0.03, 0.06, 0.10)
    grasps_per_cell: int = 3
    trials: int = 10
    starts: int = 40
    seed: int = 0
    controllers: tuple = CONTROLLER_NAMES
    view: str = "partial"
    provider_label: str = ""

    def __post_init__(self):
        check_int("grasps_per_cell", self.grasps_per_cell, minimum=1)
        check_int("trials", self.trials, minimum=1)
        check_int("starts", self.starts, minimum=1)


def run_tables(
    objects: Sequence[tuple[str, str]],
    hands: Sequence[str],
    configurations: ConfigurationProvider,
    options: TablesOptions | None = None,
    *,
    settings: TrialSettings | None = None,
    workers: int | None = None,
    progress: bool = False,
) -> dict:
    """Tables 6 and 7 in simulation, from a partial camera view of each object.

    For each object (label, name or mesh path): fit the GPIS to one view, plan with each
    ``S_thresh``, rank the grasps by their summed variance (largest first, the paper's choice) and
    keep the first ``grasps_per_cell`` for which ``configurations(hand, grasp, context)`` gives a
    configuration (``context`` holds ``gp``, ``table_z_obj`` and ``object``); execute each with
    every controller ``trials`` times. Returns per (object, hand, S_thresh, controller) the
    percentage of stable grasps (and of the disturbance test), with the trials behind it.
    """
    from ..shape.modeling import ViewSpec, model_from_mesh

    o = options or TablesOptions()
    settings = settings or TrialSettings()
    cells_out = []
    t0 = time.perf_counter()
    for label, src in objects:
        obj = load_object(src)
        gp = model_from_mesh(
            obj.mesh, ViewSpec(view=o.view), rng=np.random.default_rng(o.seed), evaluate=False
        ).gp
        for s_thresh in o.s_thresholds:
            cells_out += _band_cells(
                label, src, obj, gp, float(s_thresh), hands, configurations, o, settings, workers, progress
            )
    return {
        "cells": cells_out,
        "settings": settings.to_dict(),
        "configurations": o.provider_label,
        "view": o.view,
        "seconds": time.perf_counter() - t0,
    }


def _band_cells(label, src, obj, gp, s_thresh, hands, configurations, o, settings, workers, progress) -> list:
    """One S_thresh band of one object: plan, then per hand choose, execute and tabulate."""
    from ..planning.planner import PlannerSettings, plan_grasps

    table_z = float(obj.mesh.bounds[0, 2])
    t_plan = time.perf_counter()
    plan = plan_grasps(
        gp,
        PlannerSettings(starts=o.starts, s_thresh=s_thresh, seed=o.seed, normal_thresh_deg=None),
        workers=workers,
    )  # the paper's planner
    plan_s = time.perf_counter() - t_plan
    ranked = sorted(plan.grasps, key=lambda g: -float(np.sum(g.variances)))
    cells = []
    for hand_name in hands:
        hand = get_hand(hand_name)
        chosen = []
        t_ik = time.perf_counter()
        for g in ranked:
            cfgs = configurations(hand, g, {"gp": gp, "table_z_obj": table_z, "object": obj})
            if cfgs:
                chosen.append((len(chosen), g, cfgs))
            if len(chosen) >= o.grasps_per_cell:
                break
        ik_s = time.perf_counter() - t_ik
        sim = None
        if chosen:
            sim = simulate_grasps(
                hand_name,
                src,
                chosen,
                controllers=o.controllers,
                trials=o.trials,
                seed=o.seed,
                settings=settings.knowing(gp=gp),  # the robot's mass from the GP
                workers=workers,
                progress=progress,
            )
        for ctl in o.controllers:
            rs = [r for r in sim.trials if r.controller == ctl] if sim else []
            cells.append(
                {
                    "object": label,
                    "hand": hand.name,
                    "s_thresh": s_thresh,
                    "controller": ctl,
                    "planned_grasps": len(plan.grasps),
                    "grasps": len(chosen),
                    "trials": len(rs),
                    "stable_percent": 100.0 * float(np.mean([r.success for r in rs])) if rs else None,
                    "disturbance_percent": (
                        100.0 * float(np.mean([r.disturbance_success for r in rs])) if rs else None
                    ),
                    "summed_variance": [float(np.sum(g.variances)) for _, g, _ in chosen],
                    "failures": count_reasons(rs),
                    "plan_seconds": plan_s,
                    "configuration_seconds": ik_s,
                    "trial_seconds": float(np.mean([r.wall_seconds for r in rs])) if rs else None,
                }
            )
    return cells

"""Tables 6 and 7 in simulation in one call: model, plan, configure and execute per object.

:func:`run_tables` is the driver of ``benchmarks/bench_execution.py`` (a configurations provider
per call, no files); ``gpgrasp reproduce`` runs the same experiment as resumable cells
(:mod:`gpgrasp.experiments.reproduce`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import numpy as np

from .._validation import check_int
from ..execution.runner import count_reasons, simulate_grasps
from ..execution.settings import TrialSettings
from ..execution.trial import CONTROLLER_NAMES, get_hand
from ..hands import Hand
from ..objects import load_object
from ..planning.planner import GraspCandidate

__all__ = ["ConfigurationProvider", "run_tables"]

ConfigurationProvider = Callable[[Hand, GraspCandidate, dict], list]


def run_tables(
    objects: Sequence[tuple[str, str]],
    hands: Sequence[str],
    configurations: ConfigurationProvider,
    *,
    s_thresholds: Sequence[float] = (0.03, 0.06, 0.10),
    grasps_per_cell: int = 3,
    trials: int = 10,
    starts: int = 40,
    seed: int = 0,
    controllers: Sequence[str] = CONTROLLER_NAMES,
    settings: TrialSettings | None = None,
    workers: int | None = None,
    progress: bool = False,
    provider_label: str = "",
    view: str = "partial",
) -> dict:
    """Tables 6 and 7 in simulation, from a partial camera view of each object.

    For each object (label, name or mesh path): fit the GPIS to one ``view`` (the modelling stage's
    default partial camera; ``"full"`` for a diagnostic without the unseen side), plan with each
    ``S_thresh``, rank the grasps by their summed variance (largest first, the paper's choice) and
    keep the first ``grasps_per_cell`` for which ``configurations(hand, grasp, context)`` gives a
    configuration (``context`` holds ``gp``, ``table_z_obj`` and ``object``); execute each with
    every controller ``trials`` times. Returns per (object, hand, S_thresh, controller) the
    percentage of stable grasps (and of the disturbance test), with the trials behind it.
    """
    from ..planning.planner import plan_grasps
    from ..shape.modeling import ViewSpec, model_from_mesh

    settings = settings or TrialSettings()
    grasps_per_cell = check_int("grasps_per_cell", grasps_per_cell, minimum=1)
    cells_out = []
    t0 = time.perf_counter()
    for label, src in objects:
        obj = load_object(src)
        model = model_from_mesh(
            obj.mesh, ViewSpec(view=view), rng=np.random.default_rng(seed), evaluate=False
        )
        gp = model.gp
        table_z = float(obj.mesh.bounds[0, 2])
        for s_thresh in s_thresholds:
            t_plan = time.perf_counter()
            plan = plan_grasps(
                gp, starts=starts, s_thresh=s_thresh, seed=seed, workers=workers, normal_thresh_deg=None
            )  # the paper's planner
            plan_s = time.perf_counter() - t_plan
            ranked = sorted(plan.grasps, key=lambda g: -float(np.sum(g.variances)))
            for hand_name in hands:
                hand = get_hand(hand_name)
                chosen = []
                t_ik = time.perf_counter()
                for g in ranked:
                    cfgs = configurations(hand, g, {"gp": gp, "table_z_obj": table_z, "object": obj})
                    if cfgs:
                        chosen.append((len(chosen), g, cfgs))
                    if len(chosen) >= grasps_per_cell:
                        break
                ik_s = time.perf_counter() - t_ik
                sim = (
                    simulate_grasps(
                        hand_name,
                        src,
                        chosen,
                        controllers=controllers,
                        trials=trials,
                        seed=seed,
                        settings=settings.knowing(gp=gp),  # the robot's mass from the GP
                        workers=workers,
                        progress=progress,
                    )
                    if chosen
                    else None
                )
                for ctl in controllers:
                    rs = [r for r in sim.trials if r.controller == ctl] if sim else []
                    cells_out.append(
                        {
                            "object": label,
                            "hand": hand.name,
                            "s_thresh": float(s_thresh),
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
    return {
        "cells": cells_out,
        "settings": settings.to_dict(),
        "configurations": provider_label,
        "view": view,
        "seconds": time.perf_counter() - t0,
    }

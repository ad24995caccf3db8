"""Many grasp trials: the cells of a simulation, a local worker pool, and the summaries.

:func:`cells_for` makes the plain-data cells (one per grasp, controller and trial, with the trial
seeds), :func:`run_trials` runs them in order over worker processes (:mod:`gpgrasp._pool`; the
results do not depend on the number of workers), and :func:`simulate_grasps` executes the
realizable grasps of a configuration stage into a :class:`SimulationResult`.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .._pool import Progress, imap, worker_count
from .._validation import check_choice, check_int
from ..ik.configuration import HandConfiguration
from ..planning.planner import GraspCandidate
from .settings import TrialSettings
from .trial import (
    CONTROLLER_NAMES,
    TrialResult,
    check_configuration,
    get_hand,
    get_scene,
    run_trial,
    trial_seed,
)

__all__ = [
    "SimulationResult",
    "cells_for",
    "count_reasons",
    "grasps_to_execute",
    "realizable_grasps",
    "resolve_hand",
    "run_trials",
    "simulate_grasps",
]


def cells_for(
    hand: str,
    object: str,
    grasps: Sequence[tuple[int, GraspCandidate, HandConfiguration]],
    *,
    controllers: Sequence[str] = CONTROLLER_NAMES,
    trials: int = 10,
    seed: int = 0,
    settings: TrialSettings | None = None,
) -> list[dict]:
    """The cells of ``trials`` trials per grasp and controller, with the trial seeds.

    A cell holds ``hand`` and ``object`` (names or paths), ``grasp_index``, ``grasp`` and
    ``configuration`` (their dict records), ``controller``, ``seed`` and ``settings`` (a dict).
    """
    trials = check_int("trials", trials, minimum=1)
    for c in controllers:
        check_choice("controller", c, CONTROLLER_NAMES)
    sd = (settings or TrialSettings()).to_dict()
    cells = []
    for index, grasp, cfg in grasps:
        g, c = grasp.to_dict(), cfg.to_dict()
        for ctl in controllers:
            for t in range(trials):
                cells.append(
                    {
                        "hand": hand,
                        "object": object,
                        "grasp_index": int(index),
                        "grasp": g,
                        "configuration": c,
                        "controller": ctl,
                        "seed": trial_seed(seed, index, t),
                        "settings": sd,
                    }
                )
    return cells


def run_trials(
    cells: Sequence[dict], *, workers: int | None = None, progress: bool = False
) -> list[TrialResult]:
    """Run ``cells`` (in order) over ``workers`` processes (default: the machine's cores).

    Each trial depends only on its cell, so the results are the same for any number of workers.
    """
    cells = list(cells)
    if worker_count(workers, len(cells)) > 1:
        # validate in this process first, so a bad cell is one clear error, not a pool traceback
        for c in {(c["hand"], c["object"], repr(c.get("settings"))): c for c in cells}.values():
            get_scene(str(c["hand"]), str(c["object"]), TrialSettings.from_dict(c.get("settings")))
    return [
        r
        for _, r in imap(
            run_trial, cells, workers=workers, progress=progress and Progress(desc="trials", unit="trial")
        )
    ]


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """Trials of several grasps and controllers, with per grasp and controller summaries.

    ``recorded`` is the trial run again with its frames recorded (for an animation) when
    :func:`simulate_grasps` was asked for one. A value: extend it with :func:`dataclasses.replace`.
    """

    hand: str
    object: str
    trials: tuple[TrialResult, ...]
    skipped: tuple[dict, ...]
    settings: dict
    seconds: float
    meta: dict = field(default_factory=dict)
    recorded: TrialResult | None = field(default=None, repr=False)

    def results(self) -> list[dict]:
        """Per grasp and controller: trials, successes, forces, closing and wall seconds, failures
        and ``force_fallbacks`` (trials whose desired forces are the friction-only fallback's, by
        reason), each a count by reason."""
        rows = []
        keys = sorted(
            {(r.grasp, r.controller) for r in self.trials}, key=lambda k: (k[0], CONTROLLER_NAMES.index(k[1]))
        )
        for g, c in keys:
            rs = [r for r in self.trials if r.grasp == g and r.controller == c]
            rows.append(
                {
                    "grasp": g,
                    "controller": c,
                    "trials": len(rs),
                    "successes": int(sum(r.success for r in rs)),
                    "disturbance_successes": (
                        int(sum(r.disturbance_success for r in rs))
                        if all(r.disturbance for r in rs)
                        else None
                    ),
                    "mean_contact_force_n": float(np.mean([np.mean(r.contact_forces_n) for r in rs])),
                    "closing_seconds": float(np.mean([r.closing_seconds for r in rs])),
                    "seconds_per_trial": float(np.mean([r.wall_seconds for r in rs])),
                    "failures": count_reasons(rs),
                    "force_fallbacks": _count(r.force_fallback for r in rs),
                }
            )
        return rows

    def success_rate(self, controller: str) -> float | None:
        rs = [r for r in self.trials if r.controller == controller]
        return None if not rs else float(np.mean([r.success for r in rs]))

    def to_dict(self, trials: bool = False) -> dict:
        d = {
            "hand": self.hand,
            "object": self.object,
            "results": self.results(),
            "skipped": self.skipped,
            "seconds": self.seconds,
            "settings": self.settings,
            **self.meta,
        }
        if trials:
            d["trials"] = [r.to_dict() for r in self.trials]
        return d


def realizable_grasps(results: Sequence, limit: int | None = None) -> list:
    """The grasps to execute, as every stage picks them: of ``results``
    (:class:`~gpgrasp.ik.configure.GraspConfigurations`, in the order of preference), those with a
    collision-free configuration, the first ``limit`` of them.

    The Mahalanobis ``feasible`` flag (eqs. 21-22) does not enter: a configuration refined from an
    assignment that failed the test reaches the contacts as well as any, and is executed.
    """
    if limit is not None:
        limit = check_int("limit", limit, minimum=0)
    chosen = [r for r in results if r.best is not None]
    return chosen if limit is None else chosen[:limit]


def grasps_to_execute(header: dict, results: Sequence, *, source: str = "configurations") -> dict:
    """What execution runs of a CONFIGS.json read by :func:`gpgrasp.formats.load_configurations`:
    ``{"hand", "model", "grasps": [(index, grasp, [cfg])]}``.

    The grasps :func:`realizable_grasps` picks carry their configurations (best first), whatever
    their ``feasible`` flag; the others are kept with an empty list. Each configuration is checked
    against the hand that will execute it (joints, limits, fingers); a ``ValueError`` names
    ``source`` (the file).
    """
    if "hand" not in header:
        raise ValueError(f"{source} is not a valid configurations file: missing 'hand'")
    chosen = {id(r) for r in realizable_grasps(results)}
    entries = [(r.index, r.grasp, list(r.configurations) if id(r) in chosen else []) for r in results]
    try:
        hand = get_hand(resolve_hand(header["hand"], header.get("model")))
    except ValueError as exc:
        raise ValueError(f"{source}: {exc}") from None
    for index, grasp, cfgs in entries:
        for cfg in cfgs:
            try:
                check_configuration(hand, cfg, grasp)
            except ValueError as exc:
                raise ValueError(f"{source}: grasp {index}: {exc}") from None
    return {"hand": hand.name, "model": header.get("model"), "grasps": entries}


def resolve_hand(name: str, model: str | None = None) -> str:
    """What :meth:`Hand.load` takes for the hand of a configurations file: a built-in name, or the
    spec ``.toml`` the file names as its model."""
    from ..hands import BUILTIN_HANDS

    if name in BUILTIN_HANDS:
        return name
    if model and str(model).endswith(".toml") and os.path.isfile(model):
        return str(model)
    raise ValueError(
        f"hand {name!r} is not built in ({', '.join(BUILTIN_HANDS)}) and the configurations file names "
        f"no spec .toml for it (model: {model!r})"
    )


def simulate_grasps(
    hand: str,
    object: str,
    grasps: Sequence[tuple[int, GraspCandidate, Sequence[HandConfiguration]]],
    *,
    controllers: Sequence[str] = CONTROLLER_NAMES,
    trials: int = 10,
    seed: int = 0,
    settings: TrialSettings | None = None,
    workers: int | None = None,
    progress: bool = False,
    record: tuple[int, str, int] | None = None,
) -> SimulationResult:
    """Execute every grasp (its best configuration) ``trials`` times with each controller.

    Parameters
    ----------
    hand, object : str
        Hand (built-in name or spec path) and object (built-in name or mesh path): the *true* shape.
    grasps : sequence of (index, GraspCandidate, configurations)
        The configurations best first (as in CONFIGS.json); grasps without one are skipped.
    controllers, trials, seed : sequence of str, int, int
        Which controllers, trials per grasp and controller, and the seed of the trial seeds.
    settings : TrialSettings, optional
    workers, progress : int, bool
        Worker processes (default: all cores) and a progress bar.
    record : (grasp index, controller, trial), optional
        Also run that trial again in this process with frames recorded (for an animation): the
        result's ``recorded``.
    """
    settings = settings or TrialSettings()
    h = get_hand(hand)
    usable, skipped = [], []
    for index, grasp, cfgs in grasps:
        if not cfgs:
            skipped.append({"grasp": int(index), "reason": "no hand configuration"})
            continue
        check_configuration(h, cfgs[0], grasp)
        usable.append((index, grasp, cfgs[0]))
    t0 = time.perf_counter()
    cells = cells_for(
        hand, object, usable, controllers=controllers, trials=trials, seed=seed, settings=settings
    )
    # build (and validate) the scene here: a bad object is one clear error before any work
    get_scene(hand, object, settings)
    results = run_trials(cells, workers=workers, progress=progress) if cells else []
    recorded = None
    if record is not None:
        gi, ctl, t = record
        match = [c for c in cells if c["grasp_index"] == gi and c["controller"] == ctl]
        if not match:
            raise ValueError(f"no trial of grasp {gi} with the {ctl} controller to record")
        cell = dict(match[min(t, len(match) - 1)])
        cell["record"] = True
        recorded = run_trial(cell)
    return SimulationResult(
        hand=h.name,
        object=str(object),
        trials=tuple(results),
        skipped=tuple(skipped),
        settings=settings.to_dict(),
        seconds=time.perf_counter() - t0,
        meta={"object_summary": get_scene(hand, object, settings).obj.summary()},
        recorded=recorded,
    )


def _count(reasons) -> dict:
    """How often each reason (not None) occurs."""
    out: dict = {}
    for reason in reasons:
        if reason:
            out[reason] = out.get(reason, 0) + 1
    return out


def count_reasons(rs) -> dict:
    """How often each failure reason occurs among the trials ``rs``."""
    return _count(r.reason for r in rs)

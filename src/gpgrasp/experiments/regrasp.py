"""Touch, learn, re-grasp (issue 14): the fingers' touches update the GP and the grasp is planned again.

:func:`regrasp` runs one trial's chain of attempts on the same world (the trial's seed: the same
perturbed object pose and friction in every round):

0. optionally, ``explore`` exploratory single-finger touches before the first grasp
   (:func:`~gpgrasp.execution.trial.probe_touches`) at the planned contacts of highest
   variance, the GP updated with them and the grasp re-planned;
1. the grasp executed with touch sensing on (:mod:`gpgrasp.execution.touch`);
2. the robot judges its own attempt from what it senses (:func:`regrasp_reason`): the closing
   failed (it did not lift), a contact finger touched nothing (a miss), a touch lay more than
   ``far_m`` from its planned contact (the model was wrong there), or after the lift fewer than
   :data:`HELD_PADS` pads still press on the object (a slip on lift). None of
   these: the attempt is final (whatever the judge then says);
3. otherwise it opens the hand, adds the touches to its GP (:meth:`GPIS.update`, a block Cholesky
   update; with ``locate_sigma_m`` the model is first moved to where the touches say the object
   stands, :func:`~gpgrasp.shape.registration.locate`), re-plans warm-started from the last
   configuration (the pipeline's hand-aware synthesis,
   :func:`~gpgrasp.experiments.pipeline.synthesize_from`, seeded by it, with ``sampled`` sampled
   approaches beside it; the synthesis plans the configuration and its approach: stage 3 in
   one), touches the re-planned grasp's ``probe_replanned`` contacts of highest variance with
   single-finger probes (re-planning once more where they contradict it), and executes again;
   at most ``rounds`` times. The last round is lifted and judged whatever the robot sensed.

What the robot uses is its GP, the nominal pose and its touches, in its object frame; the world
is reset to the trial's start between rounds (the object back where it stood: a simplification,
a real failed attempt can move it). Every number of a round is recorded (:class:`RegraspRecord`):
its touches, the variance at the planned contacts before and after the update, the outcome, and
the seconds of the update, the re-plan and its configuration.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field, replace

import numpy as np

from .._validation import check_int, check_nonnegative, check_positive
from ..execution.controller import GRAVITY_M_S2

__all__ = [
    "MODEL_ERROR_KINDS",
    "REGRASP_KINDS",
    "RegraspOptions",
    "RegraspRecord",
    "check_rounds",
    "regrasp",
    "regrasp_judgement",
    "regrasp_reason",
    "summarize",
]


@dataclass(frozen=True)
class RegraspOptions:
    """Settings of :func:`regrasp` (metres).

    ``rounds``: re-grasps after the first attempt (0: the first attempt only, today's trial).
    ``explore``: exploratory touches before the first grasp (0: none). ``far_m``: a touch farther
    than this from its planned contact makes the robot re-grasp: 1.5 cm, set before any run, above
    the pose the robot does not know (+-5 mm in x and y, +-5 degrees of yaw: up to about 1 cm at a
    contact 5 cm from the axis) so that only a shape error beyond the pose's triggers it.
    ``sampled``: sampled approaches the re-plan tries beside the warm start (4: about 0.1 s
    each, keeping a round under 1 s). ``probe_reach_m``: an exploratory touch starts this far
    outside its point and ends this far inside (3 cm each way: three times the largest pose
    error). ``sensing``: the touch sensors' noise; ``noise``: the GP update's noise
    (:class:`~gpgrasp.shape.gpis.TouchNoise`, its defaults). ``guarded``: every attempt closes
    guarded (``TrialSettings.guarded``, a plain trial's default too; False leaves the trial
    settings' own value): a finger that reaches its planned contact searches on past it, so
    that a miss is known as one and its free-space path reaches inside the model where the
    surface is not. ``keep_held``: an attempt after whose hold at least :data:`HELD_PADS` pads still
    press is kept, whatever it sensed while closing (a miss, a touch far from its plan): the robot
    does not give up a grasp that holds; off, those make it re-grasp even then. On by default:
    chosen on the touch benchmark's seed 1 (built-in objects, Allegro, 1 grasp x 5 trials, S_thresh
    0.10), where both lifted 5 of 20 after re-grasps (4 of 20 single shot) and it spent 67 touches
    against 100. ``slip_m`` (None: off): a pad whose sensed contact moved more than this in the hand
    during the lift and hold (``TrialResult.hold_drift_m``) makes the robot re-grasp, even where the
    grasp held: the object slid or turned in the hand. Off by default: on the touch benchmark's seed
    1 (as for ``keep_held``) 1 cm and 5 mm both re-grasped the jug's slipping grasps (4 chains
    against 1) and lifted the same 5 of 20 after re-grasps, with 85 touches against 67. Again on
    2026-12-25 on the whole seed 1 (every built-in and shared object, both hands, 10 trials per
    row, 17 chains whose first attempt slipped in the hand with nothing else to re-grasp on):
    1 cm 99 of 170 after re-grasps and 5 mm 94, against 107 off (the Allegro's jug 5 of 10
    against 10: its re-grasps slid in the hand in turn; measured with a first version of the
    closing's step within the joint limits).
    ``explore_confirmed``: after the exploratory touches, the planned grasp is kept (the GP updated
    all the same) where every probe touched within ``far_m`` of its point: the touches confirmed the
    model there; off, the grasp is re-planned after any exploration. Off by default: on the touch
    benchmark's seed 1 (2 probes per trial) every probe confirmed its point, so it kept the single
    shot's 4 of 20, where the re-plan after the probes lifted 9 of 20. ``locate_sigma_m`` (None:
    off): before each update the whole model is moved by the offset its surface touches say
    (:func:`~gpgrasp.shape.registration.locate`, a prior of this standard deviation on where the
    object stands, each touch weighed by the sensing noise and the GP's variance at it; recorded in
    the round's ``update["offset"]``), so that a pose error is not read as shape and folded into the
    surface; only an offset at least ``locate_min_m`` long is applied
    (``update["offset"]["applied"]``): a smaller one, within the trials' own pose noise
    (``TrialSettings.pose_noise_m``, 5 mm), the update takes as shape. On by default since the
    nineteenth session (2026-12-25): on the touch benchmark's tuning seed 1 (``--explore 0``)
    applied whatever its length it lifted 102 of 180 chains after re-grasps against 109 off (the
    Allegro's sphere 7 of 10 against 10), gated at 5 mm or 8 mm 108 of 180; on the
    re-grasp test's cylinder, planned on a model 1 cm off (``tests/experiments/test_regrasp.py``,
    seeds 0-5) the chains lifted in 5 of 6 seeds gated at 5 mm, 4 of 6 applied always, 2 of 6 off
    (the re-planned contacts up to 1 cm outside the true surface, on the fold).
    ``warm_start``: the re-plan first solves the last configuration moved onto the updated
    surface (the same grasp, corrected), and only where that does not pass the ``sampled``
    approaches; off, only the sampled approaches (another grasp).
    ``felt_weight`` (None: off): the robot judges a lifted grasp by the weight its wrist's force
    sensor carries after the hold (``TrialResult.hold_load_n``): at least this fraction of the
    weight it believes the object has (``TrialSettings.robot_mass``) and above
    :data:`WRIST_FLOOR_N`, the grasp is kept whatever its pads sensed (a finger pressing with the
    side of its link reads nothing on its pad, so the pads' count takes held grasps for slips);
    below, it is a slip on lift. 0.25: half the lower end of the estimated mass's two sigmas
    (``ESTIMATED_MASS_REL_SIGMA`` 0.5: m / (1 + 2 x 0.5) = m / 2), so that a model whose volume
    overstates the object's twice still keeps a grasp that carries it. On by default since the
    fourteenth session (2026-12-24): on the touch benchmark's tuning seed 1 (every built-in and
    shared object, both hands, 10 trials per row, S_thresh 0.10) it lifted 90 of 170 after
    re-grasps against 83 with the pads' count (74 single shot either way): the pads' count had
    re-grasped every held cylinder and spray-bottle grasp of the Allegro (a finger on the side
    of its link), and the spray bottle's re-grasps held 3 of 10 where its first grasps held 9.
    ``probe_replanned`` (0: off): before executing a re-planned grasp, that many single-finger
    touches at its contacts of highest variance (as ``explore`` does before the first grasp); where
    every probe touches within ``far_m`` of its point the grasp is executed as re-planned (the GP
    updated all the same), else it is re-planned once more on the probed GP. The re-plan after a
    failure lands where the model was least sure, often away from the touches that prompted it.
    1 by default since the fifteenth session (2026-12-24): on the touch benchmark's tuning seed 1
    (every built-in and shared object, both hands, 10 trials per row, S_thresh 0.10) the variance
    at the final contacts after the touches was 0.20 of its value before any (0.13 with 2
    probes, 0.58 without), and 90 of 170 chains lifted after re-grasps (91 with 2, 90 without).
    """

    rounds: int = 2
    explore: int = 0
    far_m: float = 0.015
    sampled: int = 4
    probe_reach_m: float = 0.03
    guarded: bool = True
    keep_held: bool = True
    slip_m: float | None = None
    explore_confirmed: bool = False
    locate_sigma_m: float | None = 0.01
    locate_min_m: float = 0.005
    warm_start: bool = True
    felt_weight: float | None = 0.25
    probe_replanned: int = 1
    sensing: dict = field(default_factory=dict)
    noise: dict = field(default_factory=dict)

    def __post_init__(self):
        check_int("rounds", self.rounds, minimum=0)
        check_int("explore", self.explore, minimum=0)
        check_int("probe_replanned", self.probe_replanned, minimum=0)
        check_positive("far_m", self.far_m)
        check_int("sampled", self.sampled, minimum=0 if self.warm_start else 1)
        check_positive("probe_reach_m", self.probe_reach_m)
        if self.slip_m is not None:
            check_positive("slip_m", self.slip_m)
        if self.locate_sigma_m is not None:
            check_positive("locate_sigma_m", self.locate_sigma_m)
        check_nonnegative("locate_min_m", self.locate_min_m)
        if self.felt_weight is not None and not 0.0 < self.felt_weight <= 1.0:
            raise ValueError(f"felt_weight must be in (0, 1] or None, got {self.felt_weight!r}")
        from ..execution.touch import TouchSensing
        from ..shape.gpis import TouchNoise

        TouchSensing.from_dict(self.sensing)
        TouchNoise(**self.noise)

    def to_dict(self) -> dict:
        return {
            "rounds": self.rounds,
            "explore": self.explore,
            "far_m": self.far_m,
            "sampled": self.sampled,
            "probe_reach_m": self.probe_reach_m,
            "guarded": self.guarded,
            "keep_held": self.keep_held,
            "slip_m": self.slip_m,
            "explore_confirmed": self.explore_confirmed,
            "locate_sigma_m": self.locate_sigma_m,
            "locate_min_m": self.locate_min_m,
            "warm_start": self.warm_start,
            "felt_weight": self.felt_weight,
            "probe_replanned": self.probe_replanned,
            "sensing": dict(self.sensing),
            "noise": dict(self.noise),
        }


@dataclass(frozen=True, eq=False)
class RegraspRecord:
    """One trial's chain: ``rounds`` (one dict per executed attempt, see :func:`regrasp`),
    ``single_shot`` (the first attempt's judged success, before any touch), ``success`` (the
    final attempt's), ``explored`` (exploratory touches spent), ``gp`` (the GP after every
    update; not serialized)."""

    grasp: int
    controller: str
    seed: int
    single_shot: bool | None
    success: bool
    rounds: tuple
    explored: int = 0
    exploration: dict | None = None
    gp: object = field(default=None, repr=False)

    @property
    def probed(self) -> int:
        """Probes spent on re-planned grasps (``RegraspOptions.probe_replanned``)."""
        return sum(len((r.get("probes") or {}).get("touches", ())) for r in self.rounds)

    @property
    def touches_spent(self) -> int:
        return self.explored + self.probed + sum(len(r["touches"]) for r in self.rounds[:-1])

    def to_dict(self) -> dict:
        return {
            "grasp": self.grasp,
            "controller": self.controller,
            "seed": self.seed,
            "single_shot": self.single_shot,
            "success": self.success,
            "regrasps": len(self.rounds) - 1,
            "explored": self.explored,
            "exploration": self.exploration,
            "rounds": list(self.rounds),
        }


#: The pads pressing after the hold that make a held grasp for the re-grasp loop's judgement: an
#: object is held between at least two (the trials lift on one sensing pad,
#: ``TrialSettings.min_lift_fingers``, since a pad's sensor misses a finger pressing with the
#: side of its link; one pressing pad after the hold is a slip).
HELD_PADS = 2
#: The least weight (N) the wrist must carry for ``RegraspOptions.felt_weight`` to call a grasp
#: held: five times the force sensors' noise (``TrialSettings.sensor_noise_n``, 0.1 N).
WRIST_FLOOR_N = 0.5


#: What a re-grasp answers (:func:`regrasp_judgement`'s kinds, in the order they are asked):
#: the attempt's own failure, or a sign that the model was wrong where the fingers went.
REGRASP_KINDS = (
    "closing failed",
    "slip in the hand",
    "slip on lift",
    "finger missed",
    "touch far from plan",
)
#: The kinds that show the model wrong (a finger met nothing, or the object far from where the
#: plan put it): the grasp is corrected on the updated model rather than replaced
#: (:func:`_alternative`).
MODEL_ERROR_KINDS = frozenset({"finger missed", "touch far from plan"})


def regrasp_reason(*args, **kwargs) -> str | None:
    """The text of :func:`regrasp_judgement` (its arguments; None: the robot keeps the grasp)."""
    judged = regrasp_judgement(*args, **kwargs)
    return None if judged is None else judged[1]


def regrasp_judgement(
    result,
    grasp,
    fingers,
    settings,
    far_m: float,
    keep_held: bool = False,
    slip_m: float | None = None,
    felt_weight: float | None = None,
) -> tuple[str, str] | None:
    """Why the robot re-grasps after the attempt ``result`` (a TrialResult with touches) of
    ``grasp`` (its planned contacts, the robot's object frame) with ``fingers`` (the
    configuration's, in the contacts' order), from what it senses: ``(kind, text)``, the kind one
    of :data:`REGRASP_KINDS`; None: it keeps the grasp.
    In order: the closing failed, (with ``slip_m``) a pad's contact that moved more than
    ``slip_m`` in the hand during the lift and hold (``result.hold_drift_m``), a miss, a touch far
    from its plan, a slip on lift (fewer than :data:`HELD_PADS` pads pressing after the hold);
    with ``keep_held`` a grasp that held (at least that many) is kept before the miss and the far
    touch are asked. With ``felt_weight`` the wrist decides instead of the pads' count, after the
    slip: a grasp whose wrist carries at least that fraction of the believed weight (and
    :data:`WRIST_FLOOR_N`) is kept, one that carries less is a slip on lift. ``settings`` gives
    the force above which a pad presses and the mass the robot believes."""
    if not result.lifted:
        return "closing failed", f"closing failed: {result.reason}"
    drift = np.asarray(result.hold_drift_m, dtype=np.float64)
    if slip_m is not None and len(drift) and np.nanmax(drift, initial=0.0) > slip_m:
        i = int(np.nanargmax(drift))
        return (
            "slip in the hand",
            f"slip in the hand: the {fingers[i]}'s contact moved {1e3 * drift[i]:.0f} mm",
        )
    if felt_weight is not None and result.hold_load_n is not None:
        need = max(WRIST_FLOOR_N, felt_weight * settings.robot_mass()[0] * GRAVITY_M_S2)
        if result.hold_load_n >= need:
            return None
        return "slip on lift", f"slip on lift: the wrist carries {result.hold_load_n:.2f} N of {need:.2f} N"
    held = sum(f >= settings.contact_n for f in result.hold_forces_n)
    if keep_held and held >= HELD_PADS:
        return None
    missed = [t.finger for t in result.touches if t.kind == "free"]
    if missed:
        return "finger missed", f"finger missed: {', '.join(missed)}"
    for t in result.touches:
        off = float(np.linalg.norm(t.points_m[0] - grasp.contacts_m[list(fingers).index(t.finger)]))
        if off > far_m:
            return "touch far from plan", f"touch {1e3 * off:.0f} mm from the planned contact ({t.finger})"
    if held < HELD_PADS:
        return "slip on lift", f"slip on lift: {held} pad(s) pressing after the hold"
    return None


def _variance(gp, points_m) -> list:
    return [float(v) for v in gp.predict(np.asarray(points_m).reshape(-1, 3)).cov]


def _update(gp, touches, options: RegraspOptions) -> dict:
    """Add ``touches`` to ``gp`` in place, the model first moved to where they say the object is
    (with ``options.locate_sigma_m``); what went in."""
    from ..execution.touch import TouchSensing, update_inputs
    from ..shape.gpis import TouchNoise
    from ..shape.registration import locate

    inp = update_inputs(touches, gp)
    P, N, Po = inp["points"], inp["normals"], inp["outside"]
    out = {"surface": 0, "outside": 0, "dropped": inp["dropped"], "offset": None}
    if len(P) + len(Po) == 0:
        return {**out, "error": "no touch to add"}
    if options.locate_sigma_m is not None and len(P):
        sensing = TouchSensing.from_dict(options.sensing)
        found = locate(gp, P, prior_sigma_m=options.locate_sigma_m, touch_sigma_m=max(sensing.noise_m, 1e-4))
        applied = bool(np.linalg.norm(found.offset_m) >= options.locate_min_m)
        out["offset"] = {**found.to_dict(), "applied": applied}
        if applied:
            gp.translate(found.offset_m)
            inp = update_inputs(touches, gp)  # the valid radius moved with the model
            P, N, Po = inp["points"], inp["normals"], inp["outside"]
            out["dropped"] = inp["dropped"]
    try:
        gp.update(P if len(P) else None, N if len(P) else None, outside=Po if len(Po) else None,
                  noise=TouchNoise(**options.noise))  # fmt: skip
    except ValueError as exc:  # e.g. the new points span more than psi: recorded, the model kept
        if out["offset"] is not None and out["offset"]["applied"]:  # ... where it stood
            gp.translate(-np.asarray(out["offset"]["offset_m"]))
        return {**out, "error": str(exc)}
    return {**out, "surface": len(P), "outside": len(Po), "error": None}


def _replan(gp, hand, table_z_obj, last_cfg, options: RegraspOptions, seed: int, s_thresh=None, other=None):
    """The re-plan warm-started from ``last_cfg``: ``(grasp, configuration, kind)`` or None. An
    ``other`` planned grasp's configuration (:func:`_alternative`), where given, is solved first
    on the updated GP; then the warm start alone (the grasp nearest the last one, moved onto the
    updated surface); where neither passes, ``options.sampled`` sampled approaches, the best kept (the
    warm start is not solved again: the sampled seeds do not depend on it, so the result is that
    of one synthesis from both)."""
    from ..ik.collision import SignedDistanceGrid
    from .pipeline import synthesis_options, synthesize_from

    sd = SignedDistanceGrid.from_gp(gp)  # the updated GP's, once for both tries
    tries = [(0, [other], "another planned grasp")] if other is not None else []
    tries += [(0, [last_cfg], "warm start")] if options.warm_start else []
    if options.sampled:
        tries.append((options.sampled, [], "sampled approaches"))
    for sampled, seeds, kind in tries:
        opts = synthesis_options(sampled=sampled, keep=1, s_thresh=s_thresh)
        found, _ = synthesize_from(gp, hand, table_z_obj, seeds, options=opts, signed_distance=sd, seed=seed)
        best = next((r for r in found if r.best is not None), None)
        if best is not None:
            return best.grasp, best.best, kind
    return None


def _cell(hand_key, obj, start, controller, seed, settings, options) -> dict:
    index, grasp, cfg = start
    return {
        "hand": hand_key,
        "object": obj,
        "grasp_index": int(index),
        "grasp": grasp.to_dict(),
        "configuration": cfg.to_dict(),
        "controller": controller,
        "seed": int(seed),
        "settings": settings.to_dict(),
        "touch": dict(options.sensing),
    }


def _explore(gp, hand, table_z_obj, cell, start, options, seed, count=None) -> tuple:
    """Exploratory touches at the ``count`` (default ``options.explore``) planned contacts of
    highest variance, the GP updated and the grasp re-planned (with ``options.explore_confirmed``,
    only where the touches contradict it); ``(start, record)``."""
    from ..execution.trial import probe_touches

    index, grasp, cfg = start
    count = options.explore if count is None else count
    order = np.argsort(-np.asarray(_variance(gp, grasp.contacts_m)))[:count]
    reach = (options.probe_reach_m, options.probe_reach_m)
    touches = probe_touches(cell, grasp.contacts_m[order], grasp.normals[order], reach)
    before = _variance(gp, grasp.contacts_m)
    t0 = time.perf_counter()
    added = _update(gp, touches, options)
    surprised = not options.explore_confirmed or _surprised(touches, grasp.contacts_m[order], options.far_m)
    new = None
    if added["error"] is None and surprised:
        new = _replan(gp, hand, table_z_obj, cfg, options, seed, grasp.s_thresh)
    record = {
        "touches": [t.to_dict() for t in touches],
        "update": added,
        "variance_before": before,
        "variance_after": _variance(gp, grasp.contacts_m),
        "replanned": None if new is None else new[2],
        "seconds": time.perf_counter() - t0,
    }
    return (start if new is None else (index, new[0], new[1])), record


def _surprised(touches, points_m, far_m: float) -> bool:
    """Whether the exploratory ``touches`` (one per probed point ``points_m``, in order)
    contradict the plan: a probe that met nothing, or a touch farther than ``far_m`` from its
    point."""
    for t, p in zip(touches, points_m, strict=True):
        if t.kind != "contact" or np.linalg.norm(t.points_m[0] - p) > far_m:
            return True
    return False


def regrasp(
    gp, hand, obj, start, *, controller, seed, settings=None, options=None, table_z_obj=0.0, alternatives=()
):
    """One trial's touch-learn-re-grasp chain (see the module).

    Parameters
    ----------
    gp : GPIS
        The robot's model (copied: the caller's is not changed).
    hand : str
        The hand's built-in name or spec path (what the trial cells carry).
    obj : str
        The object's built-in name or mesh path (the physics' true shape).
    start : (index, GraspCandidate, HandConfiguration)
        The first grasp and its configuration.
    controller, seed : str, int
        The closing controller and the trial's seed (its world, the same every round).
    settings : TrialSettings, optional
    options : RegraspOptions, optional
    table_z_obj : float
        The table's height in the object frame, as the re-plan's synthesis takes it.
    alternatives : sequence of (index, GraspCandidate, HandConfiguration)
        Other planned grasps, in their order (:func:`_alternative`).
    """
    from ..execution import TrialSettings, run_trial
    from ..execution.trial import get_hand

    options = options or RegraspOptions()
    settings = settings or TrialSettings()
    alternatives = list(alternatives)
    if options.guarded:
        settings = replace(settings, guarded=True)
    hand_key, hand = str(hand), get_hand(str(hand))
    gp = copy.deepcopy(gp)
    gp0 = copy.deepcopy(gp)
    exploration = None
    if options.explore:
        cell = _cell(hand_key, obj, start, controller, seed, settings, options)
        start, exploration = _explore(gp, hand, table_z_obj, cell, start, options, seed)
    rounds, single = [], None
    for r in range(options.rounds + 1):
        index, grasp, cfg = start
        res = run_trial(_cell(hand_key, obj, start, controller, seed, settings, options))
        if r == 0:
            single = bool(res.success)
        judged = regrasp_judgement(
            res,
            grasp,
            cfg.fingers,
            settings,
            options.far_m,
            options.keep_held,
            options.slip_m,
            options.felt_weight,
        )
        kind, why = judged or (None, None)
        rec = _round_record(r, index, grasp, res, judged, settings, gp0, gp)
        rounds.append(rec)
        if why is None or r == options.rounds:
            break
        t0 = time.perf_counter()
        rec["update"] = _update(gp, res.touches, options)
        rec["update_seconds"] = time.perf_counter() - t0
        rec["variance_after"] = _variance(gp, grasp.contacts_m)
        alt, alternatives = _alternative(alternatives, kind)
        other = None if alt is None else alt[2]
        new = _replan(gp, hand, table_z_obj, cfg, options, seed + r + 1, grasp.s_thresh, other)
        rec["round_seconds"] = time.perf_counter() - t0
        rec["replanned_from"] = None if new is None else new[2]
        if new is None:
            rec["stopped"] = "the re-plan found no configuration on the updated GP"
            break
        start = (alt[0] if new[2] == "another planned grasp" else index, new[0], new[1])
        if options.probe_replanned:  # touch the new plan's least-known contacts before executing it
            probe = replace(options, explore_confirmed=True)
            cell = _cell(hand_key, obj, start, controller, seed, settings, options)
            start, rec["probes"] = _explore(
                gp, hand, table_z_obj, cell, start, probe, seed + r + 1, options.probe_replanned
            )
    final = rounds[-1]
    final["variance_final_prior"] = final["variance_prior"]
    final["variance_final_after"] = _variance(gp, final["contacts_m"])
    return RegraspRecord(
        grasp=int(rounds[0]["grasp"]),
        controller=controller,
        seed=int(seed),
        single_shot=None if options.explore else single,
        success=bool(final["success"]),
        rounds=tuple(rounds),
        explored=0 if exploration is None else len(exploration["touches"]),
        exploration=exploration,
        gp=gp,
    )


def _round_record(r, index, grasp, res, judged, settings, gp0, gp) -> dict:
    """The record of attempt ``r`` (its result ``res``, the ``(kind, text)`` of the reason to
    re-grasp, or None), the variance at its planned contacts on the first model ``gp0`` and on the
    current ``gp``."""
    kind, why = judged or (None, None)
    return {
        "round": r,
        "grasp": int(index),
        "contacts_m": np.asarray(grasp.contacts_m).tolist(),
        "success": bool(res.success),
        "reason": res.reason,
        "regrasp_reason": why,
        "regrasp_kind": kind,
        "touches": [t.to_dict() for t in res.touches],
        "variance_prior": _variance(gp0, grasp.contacts_m),
        "variance_before": _variance(gp, grasp.contacts_m),
        "simulated_seconds": _simulated_seconds(res, settings),
        "trial_wall_seconds": float(res.wall_seconds),
        "hold_drift_m": list(res.hold_drift_m),
        "hold_load_n": res.hold_load_n,
        "perturbation": dict(res.perturbation),  # the world's draw: for the record, never read
    }


def _alternative(alternatives: list, kind: str) -> tuple:
    """``(alternative or None, the rest)``: after an attempt that failed (``kind``, one of
    :data:`REGRASP_KINDS`) with no sign of a
    wrong model (no miss, no touch far from its plan: a slip on lift, a closing that failed), the
    next planned grasp not yet tried, which the re-plan solves first on the updated GP, before the
    failed grasp's own warm start: in the same world the grasp that failed fails again. On the
    touch benchmark's tuning seed 1 (2 alternatives, the run planning 3 grasps) 99 of 170 chains
    lifted after re-grasps against 90, the same first grasps."""
    if alternatives and kind not in MODEL_ERROR_KINDS:
        return alternatives[0], alternatives[1:]
    return None, alternatives


def _simulated_seconds(res, settings) -> float:
    """The attempt's simulated time: settle, approach, closing, and the lift and hold if lifted."""
    t = settings.settle_s + settings.approach_s + res.closing_seconds
    return float(t + (settings.lift_s + settings.hold_s if res.lifted else 0.0))


def summarize(records) -> dict:
    """Counts over chains: single-shot and final successes, re-grasps, touches, variances, seconds
    (a round's: its update, re-plan and configuration; a probe's: the update and, where the probe
    contradicted the plan, the re-plan after it)."""
    records = list(records)
    rounds = [r for rec in records for r in rec.rounds if "round_seconds" in r]
    probes = [r["probes"]["seconds"] for r in rounds if r.get("probes")]
    v0 = [np.mean(rec.rounds[-1]["variance_final_prior"]) for rec in records]
    v1 = [np.mean(rec.rounds[-1]["variance_final_after"]) for rec in records]
    touched = [
        (a, b) for rec, a, b in zip(records, v0, v1, strict=True) if len(rec.rounds) > 1 or rec.explored
    ]
    return {
        "chains": len(records),
        "single_shot_successes": int(sum(bool(r.single_shot) for r in records)),
        "successes": int(sum(r.success for r in records)),
        "regrasped": int(sum(len(r.rounds) > 1 for r in records)),
        "rounds": int(sum(len(r.rounds) - 1 for r in records)),
        "touches_spent": int(sum(r.touches_spent for r in records)),
        "final_variance_ratio": float(np.mean([b / a for a, b in touched])) if touched else None,
        "round_seconds_median": float(np.median([r["round_seconds"] for r in rounds])) if rounds else None,
        "probe_seconds_median": float(np.median(probes)) if probes else None,
        "simulated_seconds": float(sum(r["simulated_seconds"] for rec in records for r in rec.rounds)),
    }


def check_rounds(touch, explore=0) -> tuple[int, int]:
    """``(touch, explore)`` checked: whole numbers >= 0 (a ValueError names the bad one)."""
    return check_int("touch", touch, minimum=0), check_int("explore", explore, minimum=0)

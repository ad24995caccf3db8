"""One grasp trial in MuJoCo (paper Sec. 6.5): a method per phase, from plain data.

:func:`run_trial` takes a cell (hand and object names or paths, the grasp and configuration
records, the controller, a seed and the settings), so cells can be shipped to worker processes or
a cluster executor (:mod:`gpgrasp.execution.runner` runs many). A trial is reproducible from its
seed: the seed draws the trial's perturbations (object pose +-5 mm and +-5 degrees about the
vertical, friction +-20 %, the touch sensors' noise), MuJoCo is deterministic, and everything a
trial changes in the cached model is set again at its start. The robot plans and controls with
what it knows (the grasp planned on the GP, the object's nominal pose, the mass it assumes:
:meth:`TrialSettings.robot_mass`); the perturbed pose, the true shape, mass and friction exist
only in the physics and in the judge.

The phases (:class:`Trial`), all in simulated time, every duration and threshold a field of
:class:`~gpgrasp.execution.settings.TrialSettings`:

1. *settle* (``settle_s``, 0.2 s): the object, placed at its perturbed pose, comes to rest; the
   hand waits at the pre-grasp pose: the configuration's pre-grasp planned on the GP
   (:func:`~gpgrasp.ik.approach.plan_approach`, the direction whose sweep stays clear of the
   object as the robot knows it and of the table), or without one ``open_m`` open and backed off
   ``backoff_m`` along the palm axis tilted off the contacts
   (:func:`~gpgrasp.ik.approach.backoff_direction`).
2. *approach* (``approach_s``, 0.8 s): the hand moves in a straight line (minimum-jerk timing) to
   the planned pose ``obj2world_nominal @ hand2obj``; the object counts as pushed when it moved
   more than ``pushed_shift_m`` or turned more than ``pushed_turn_deg``.
3. *close*: the chosen controller (:mod:`gpgrasp.execution.controller`) every ``control_dt``,
   guarded (``guarded``, the default): a finger that reached its planned contact along its push
   direction without touching goes on along it (at least ``search_speed``) for up to
   :func:`~gpgrasp.execution.controller.search_distance` (3 sigma of eq. 27's Sigma_cov, at least
   1 cm), then stops the closing with "finger missed"; a finger driven into a joint limit that
   stalled reports "joint limit"; joints at a limit are left out of the pseudo-inverse. Closing
   ends when every contact finger touches with a stable force for ``settled_s`` (a force being
   stable when its filtered value stayed within ``stable_rel`` of its mean, at least
   ``stable_abs_n``), or at ``closing_timeout_s``: with every finger touching the hand lifts,
   else "closing timeout". A trial whose closing failed does not lift. Unguarded, the closing of
   earlier releases (:meth:`UncertaintyController.done`, :meth:`PositionController.done`; lift
   after the timeout whatever the fingers found).
4. *lift* ``lift_m`` in ``lift_s`` and *hold* ``hold_s``, with the shared grip regulator on.
5. *judge* (the paper's "stable grasp after lifting"): at the end of the hold the object is in the
   hand (touching it, off the table, its centre risen more than ``lifted_fraction`` of the lift),
   and relative to the hand it moved less than ``max_shift_m`` and turned less than
   ``max_turn_deg`` since lift-off.
6. *disturb* (DexGraspBench style, stricter; ``disturbance``): from the closed grasp, six times,
   with gravity and the table gone, a force of the object's weight pushes it along +-x, +-y, +-z
   of the world for ``disturb_s`` (0.5 s) while the grip regulator holds; a direction passes when
   the object is still touched and moved less than ``max_shift_m`` and turned less than
   ``max_turn_deg`` relative to the hand; the trial passes if all six do.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, fields, replace

import numpy as np

from .._validation import check_choice, check_int
from ..hands import Hand
from ..ik.approach import OPEN_MARGIN_RAD, backoff_direction, exclusive_joints, open_pose
from ..ik.configuration import HandConfiguration
from ..objects import load_object
from ..planning.planner import GraspCandidate
from .controller import (
    CONTROLLERS,
    GRAVITY_M_S2,
    FingerTargets,
    ForceDistribution,
    balanced_squeeze,
    finger_targets,
    past_contact,
    search_distance,
)
from .knowledge import held_distribution, robot_distribution
from .scene import Scene, prepare_object
from .settings import TrialSettings
from .touch import (
    TOUCH_STREAM,
    TouchObservation,
    TouchRecorder,
    TouchSensing,
    noisy_touch,
    to_object_frame,
)

__all__ = [
    "CONTROLLER_NAMES",
    "DISTURBANCE_DIRECTIONS",
    "Trial",
    "TrialResult",
    "check_configuration",
    "get_hand",
    "get_scene",
    "probe_touches",
    "run_trial",
    "trial_seed",
]

CONTROLLER_NAMES = tuple(CONTROLLERS)
DISTURBANCE_DIRECTIONS = ("+x", "-x", "+y", "-y", "+z", "-z")
#: A finger off the object at the end of the closing that never came nearer than this to its
#: planned contact along its push direction "stopped short" (something stopped it on the way: a
#: link of it on a true edge that the GP rounds off, the box's index medial link on seed 4 of
#: the tuning set 11 mm short); one that came nearer and touched nothing "missed". 5 mm: above
#: the 2 mm within which the position baseline's fingers stop (``reach_tol_m``).
SHORT_M = 0.005
#: the seed stream of the wrist force sensor's noise (``TrialResult.hold_load_n``)
WRIST_STREAM = 0x57
_DIR_VEC = {
    "+x": (1, 0, 0),
    "-x": (-1, 0, 0),
    "+y": (0, 1, 0),
    "-y": (0, -1, 0),
    "+z": (0, 0, 1),
    "-z": (0, 0, -1),
}


@dataclass(frozen=True)
class TrialResult:
    """The outcome of one trial.

    ``success`` is the paper's stable grasp after lifting; ``reason`` says why not (None on
    success): "object pushed on approach", "hand blocked on approach" (the palm ended more than
    ``TrialSettings.blocked_m`` from its planned pose, ``approach_error_m``: the object, where the
    model did not put it, stopped the hand), "hand hit the table", "finger missed", "joint limit",
    "closing timeout", "object dropped", "object slipped". ``disturbance`` maps each direction to pass/fail
    (empty if the test was off); ``disturbance_success`` is True when all six pass.
    ``shift_m`` / ``turn_deg`` are the object's motion relative to the hand from lift-off to the
    end of the hold. ``contact_forces_n`` are the contact fingers' normal forces on the object at
    the end of closing, ``hold_forces_n`` at the end of the hold (the simulator's, not the noisy
    readings); ``sensed_forces_n`` what the touch sensors read at the end of closing
    (noise-free). ``closing_seconds`` is simulated time, ``wall_seconds`` the trial's wall time.
    ``force_fallback`` is None when ``desired_forces_n`` hold the weight inside the friction cones
    (:func:`~gpgrasp.execution.controller.force_distribution`), else why they are the
    friction-only fallback's (one force for every finger). ``assumed_mass_kg`` is the mass the
    desired forces were planned with and ``mass_source`` where it came from ("given", "estimated"
    from the GP's volume, or the "prior"; :meth:`TrialSettings.robot_mass`); ``assumed_mu`` the
    friction coefficient they were planned with (``TrialSettings.assumed_mu``). Guarded closing
    (``TrialSettings.guarded``): ``finger_status`` per contact finger ("contact", "no contact",
    "finger missed", "joint limit", or "stopped short": off the object and never nearer than
    :data:`SHORT_M` to its planned contact along its push direction, guarded or not),
    ``searched_m`` how far each fingertip went past its planned contact along its push
    direction, ``search_limit_m`` how far it was allowed to search;
    ``lifted`` is False where the closing failed (the reason says why: "finger missed", "joint
    limit", "finger stopped short", "closing timeout") and the hand did not lift (``shift_m``,
    ``turn_deg`` and ``hold_forces_n`` are then 0, every disturbance direction fails).
    ``touches``: with touch sensing on (the cell's ``"touch"``, :mod:`gpgrasp.execution.touch`),
    each contact finger's first touch and the free-space path of each finger that touched nothing,
    in the robot's object frame (the nominal pose); empty otherwise. ``grip_force_scale``: the
    factor by which the grip regulator had raised ``desired_forces_n`` by the end of the hold
    (``TrialSettings.grip_slip_margin``; 1 where it is off or never needed more).
    ``hold_drift_m``: with touch sensing on and the hand lifted, how far each contact finger's
    sensed contact (its pad's reading, with the touch noise) moved in the palm frame from
    lift-off to the end of the hold (None where the pad touched nothing at one of the two; empty
    otherwise): the object sliding or turning in the hand, as the robot feels it.
    ``hold_load_n``: where the hand lifted, the weight it carries at the end of the hold as its
    wrist's force sensor reads it (:meth:`Scene.wrist_load_n`, with ``sensor_noise_n``); None
    where it did not lift.
    """

    grasp: int
    controller: str
    seed: int
    success: bool
    reason: str | None
    disturbance: dict
    disturbance_success: bool
    shift_m: float
    turn_deg: float
    contact_forces_n: tuple
    sensed_forces_n: tuple
    hold_forces_n: tuple
    desired_forces_n: tuple
    fingers_in_contact: tuple
    closing_seconds: float
    closing_timed_out: bool
    wall_seconds: float
    perturbation: dict
    force_fallback: str | None = None
    assumed_mass_kg: float | None = None
    mass_source: str | None = None
    assumed_mu: float | None = None
    lifted: bool = True
    finger_status: tuple = ()
    searched_m: tuple = ()
    search_limit_m: tuple = ()
    approach_error_m: float = 0.0
    touches: tuple = ()
    grip_force_scale: float = 1.0
    hold_drift_m: tuple = ()
    hold_load_n: float | None = None
    frames: dict | None = field(default=None, repr=False, compare=False)

    def to_dict(self) -> dict:
        skip = ("frames", "touches", "hold_drift_m")
        d = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in skip}
        if self.touches:  # only trials run with touch sensing have them (the record is otherwise as before)
            d["touches"] = [t.to_dict() for t in self.touches]
        if self.hold_drift_m:  # the same
            d["hold_drift_m"] = list(self.hold_drift_m)
        d["disturbance"] = dict(self.disturbance)
        d["perturbation"] = dict(self.perturbation)
        for key in (
            "contact_forces_n",
            "sensed_forces_n",
            "hold_forces_n",
            "desired_forces_n",
            "fingers_in_contact",
            "finger_status",
            "searched_m",
            "search_limit_m",
        ):
            d[key] = list(d[key])
        return d


# ----------------------------------------------------------------------------- helpers
def trial_seed(seed: int, grasp_index: int, trial: int) -> int:
    """The seed of trial ``trial`` of grasp ``grasp_index`` (the same for every controller)."""
    ss = np.random.SeedSequence([int(seed) & 0xFFFFFFFF, int(grasp_index) & 0xFFFFFFFF, int(trial)])
    return int(ss.generate_state(1, dtype=np.uint32)[0])


def _rot_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _min_jerk(s: float) -> float:
    s = min(max(s, 0.0), 1.0)
    return s**3 * (10 - 15 * s + 6 * s * s)


def _relative_motion(rel0: np.ndarray, rel1: np.ndarray, com_obj: np.ndarray) -> tuple[float, float]:
    """Shift (m) of the object's centre of mass and turn (deg) between two obj2hand poses."""
    c0 = rel0[:3, :3] @ com_obj + rel0[:3, 3]
    c1 = rel1[:3, :3] @ com_obj + rel1[:3, 3]
    dR = rel0[:3, :3].T @ rel1[:3, :3]
    cosang = np.clip((np.trace(dR) - 1.0) / 2.0, -1.0, 1.0)
    return float(np.linalg.norm(c1 - c0)), float(np.degrees(np.arccos(cosang)))


# ----------------------------------------------------------------------------- per-process caches
_HANDS: dict = {}
_SCENES: dict = {}


def get_hand(key: str) -> Hand:
    if key not in _HANDS:
        _HANDS[key] = Hand.load(key)
    return _HANDS[key]


def get_scene(hand_key: str, object_key: str, settings: TrialSettings) -> Scene:
    key = (
        hand_key,
        object_key,
        settings.mass_kg,
        settings.density_kg_m3,
        settings.friction,
        repr(settings.scene.to_dict()),
    )
    if key not in _SCENES:
        if len(_SCENES) >= 8:
            _SCENES.pop(next(iter(_SCENES)))
        obj = prepare_object(
            load_object(object_key),
            mass_kg=settings.mass_kg,
            density_kg_m3=settings.density_kg_m3,
            friction=settings.friction,
            options=settings.scene,
        )
        _SCENES[key] = Scene(get_hand(hand_key), obj, settings.scene)
    return _SCENES[key]


# ----------------------------------------------------------------------------- one trial
def run_trial(cell: dict) -> TrialResult:
    """Run one trial from plain data (see :func:`cells_for` for the cell's keys; ``"touch"``, a
    :class:`~gpgrasp.execution.touch.TouchSensing` dict, records the touches)."""
    t_wall = time.perf_counter()
    return _trial_of(cell).run(t_wall)


def probe_touches(cell: dict, points_m, normals, reach_m: tuple = (0.03, 0.03)) -> tuple:
    """Exploratory single-finger touches before the grasp of ``cell`` (issue 14), in its world
    (the cell's seed: the perturbed pose, settled, the hand away).

    For each point and outward unit normal (k, 3) of the object as the robot knows it (its object
    frame), a fingertip moves along the normal from ``reach_m[0]`` outside the point to
    ``reach_m[1]`` inside it (the nominal pose maps the line into the world). The first surface of
    the true object on that line is a touch (the pads' noise, :class:`TouchSensing` of the cell's
    ``"touch"``, in the nominal frame); a line that meets nothing gives free-space points. The
    fingertip is a point (no pad radius) and moves kinematically: the object is not pushed.
    """
    trial = _trial_of({**cell, "touch": cell.get("touch") or {}})
    trial.perturb()
    return trial.probe(points_m, normals, reach_m)


def _trial_of(cell: dict) -> Trial:
    """The :class:`Trial` of a cell, every part checked."""
    try:
        hand_key = str(cell["hand"])
        object_key = str(cell["object"])
        grasp = GraspCandidate.from_dict(cell["grasp"])
        cfg = HandConfiguration.from_dict(cell["configuration"])
        controller = check_choice("controller", cell["controller"], CONTROLLER_NAMES)
        seed = check_int("seed", cell["seed"], minimum=0)
        grasp_index = int(cell.get("grasp_index", cfg.grasp_index))
    except KeyError as exc:
        raise ValueError(f"trial cell lacks {exc}") from None
    settings = TrialSettings.from_dict(cell.get("settings"))
    touch = None if cell.get("touch") is None else TouchSensing.from_dict(cell["touch"])
    hand = get_hand(hand_key)
    check_configuration(hand, cfg, grasp)
    scene = get_scene(hand_key, object_key, settings)
    return Trial(scene, grasp, cfg, controller, seed, grasp_index, settings, bool(cell.get("record")), touch)


def check_configuration(hand: Hand, cfg: HandConfiguration, grasp: GraspCandidate) -> None:
    if cfg.hand != hand.name:
        raise ValueError(f"the configuration is for hand {cfg.hand!r}, not {hand.name!r}")
    if cfg.joints.shape != (hand.dof,):
        raise ValueError(
            f"the configuration has {cfg.joints.shape[0]} joints; {hand.name} has {hand.dof} actuated joints"
        )
    for f in cfg.fingers:
        if f not in hand.fingers:
            raise ValueError(f"the configuration names finger {f!r}; {hand.name} has {list(hand.fingers)}")
    if len(cfg.fingers) != grasp.k:
        raise ValueError(
            f"the configuration places {len(cfg.fingers)} fingers on a grasp of {grasp.k} contacts"
        )
    hand.check_joints(cfg.joints, "configuration joints")


@dataclass
class _Closing:
    """What the closing phase leaves: its end, and the closed state for the disturbances."""

    steps: int
    timed_out: bool
    in_contact: tuple
    contact_forces: tuple
    sensed_forces: tuple
    q_target: np.ndarray
    state: np.ndarray
    f_filt: np.ndarray
    failure: str | None = None
    finger_status: tuple = ()
    searched_m: tuple = ()
    search_limit_m: tuple = ()
    touches: tuple = ()


class Trial:
    """One trial: :meth:`run` calls the phases in order, each a method of its own.

    State shared by the phases: the scene, the robot's plan (``targets``, the controller ``ctl``,
    the nominal and pre-grasp hand poses) and ``table_force`` (the largest hand-table force seen
    while approaching and closing). With ``touch`` (a :class:`~gpgrasp.execution.touch.TouchSensing`)
    the closing records the fingers' touches (its noise drawn from a stream of its own, so the
    trial is otherwise the same as without).
    """

    def __init__(self, scene, grasp, cfg, controller, seed, grasp_index, settings, record, touch=None):
        self.scene, self.grasp, self.cfg = scene, grasp, cfg
        self.controller_name, self.seed, self.grasp_index = controller, seed, grasp_index
        self.s, self.record = settings, record
        self.hand: Hand = scene.hand
        self.fingers = tuple(cfg.fingers)
        self.nsub = round(settings.control_dt / settings.scene.timestep)
        self.nsub_grip = round(settings.grip_dt / settings.scene.timestep)
        self.frames: list | None = [] if record else None
        self._finger_idx = [self.hand.fingers.index(f) for f in self.fingers]
        self.trace: list | None = [] if record else None
        self._next_frame = 0.0
        self.push = None  # the planned push directions, once known (rolling contact)
        self.table_force = 0.0
        self.approach_error_m = 0.0
        self.touch = touch
        self.touch_rec: TouchRecorder | None = None
        self.hold_drift: tuple = ()
        self.hold_load: float | None = None
        self._grip_f_d: np.ndarray | None = None  # grip_slip_margin: the grip's f_d, its factor, cap
        self._grip_scale, self._grip_cap = 1.0, np.inf
        self._limits: np.ndarray | None = None  # the contact fingers' force limits (_force_limits)

    # -- recording --------------------------------------------------------------------------
    def _capture(self, phase: str) -> None:
        if self.frames is None:
            return
        d = self.scene.data
        if d.time + 1e-9 < self._next_frame:
            return
        self._next_frame = d.time + 1.0 / 25.0
        self.frames.append(
            {
                "t": float(d.time),
                "phase": phase,
                "xpos": d.geom_xpos.copy(),
                "xmat": d.geom_xmat.copy(),
                "forces_n": self.scene.finger_object_forces()[self._finger_idx].copy(),
                "object_m": self.scene.object_com(),
                "object_pose": self.scene.object_pose(),
            }
        )

    def _advance(self, phase: str, nsub: int | None = None) -> None:
        self.scene.step(self.nsub if nsub is None else nsub)
        self._capture(phase)

    # -- sensing ------------------------------------------------------------------------------
    def _read(self):
        tips, J = self.scene.finger_kinematics(self.fingers, self.push)
        f_c = self.scene.touch(self.fingers) + self.noise.normal(
            0.0, self.s.sensor_noise_n, len(self.fingers)
        )
        return tips, J, f_c

    def _filter(self, f_c, dt: float):
        a = 1.0 if self.s.filter_s <= 0 else min(1.0, dt / self.s.filter_s)
        self.f_filt = (1 - a) * self.f_filt + a * f_c
        return self.f_filt

    def _target(self, q_target: np.ndarray) -> np.ndarray:
        """Clip servo targets into the joint limits and to where the servos saturate (no wind-up)."""
        sc = self.scene
        q = sc.joints()
        q_target = np.clip(q_target, q - sc.max_lead, q + sc.max_lead)
        return np.clip(q_target, sc.joint_lo, sc.joint_hi)

    def _grip(self, q_target, n_steps: int, phase: str, hand_path=None):
        """``n_steps`` of the grip regulator (lift, hold, disturbances), the hand along ``hand_path``;
        with ``grip_slip_margin`` its desired forces raised where a pad's friction nears the cone's
        margin (:class:`TrialSettings`)."""
        for i in range(n_steps):
            if hand_path is not None:
                self.scene.set_hand_target(hand_path(i))
            _x_c, J, f_c = self._read()
            f = self._filter(f_c, self.s.grip_dt)
            touching = f >= self.s.contact_n
            f_d = self._slip_forces(touching) if self.s.grip_slip_margin is not None else None
            dq = self.ctl.grip_step(f_c, touching, J, self.hand.dof, self.s.grip_dt, f_d)
            q_target = self._target(q_target + dq)
            self.scene.set_ctrl(q_target)
            self._advance(phase, self.nsub_grip)
        return q_target

    def _slip_forces(self, touching) -> np.ndarray:
        """The grip's desired forces (k,) N: the targets' f_d scaled up by one factor, the least
        that gives every finger ``touching`` enough normal force for its sensed tangential force
        to stay within ``grip_slip_margin`` of the assumed friction cone. One factor for all keeps
        eq. (28)'s distribution in balance (raising one finger alone pushes the object across the
        hand). Never lowered during the grip; at most what lets every finger stay within its
        actuators at the configured joints (the robot knows its hand)."""
        s = self.s
        f_t = self.scene.finger_tangential_forces(self.fingers)
        f_t = np.abs(f_t + self.noise.normal(0.0, s.sensor_noise_n, len(f_t)))
        if self._grip_f_d is None:  # the first step of the grip: its base and its cap
            self._grip_f_d = np.asarray(self.ctl.targets.f_d, dtype=np.float64).copy()
            ok = self._grip_f_d > 0
            if s.respect_force_limits and ok.any():
                self._grip_cap = float(np.min(self._force_limits()[ok] / self._grip_f_d[ok]))
        base = self._grip_f_d
        need = np.where(touching & (base > 0), f_t / (s.grip_slip_margin * self.forces.mu), 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(base > 0, need / base, 0.0)
        self._grip_scale = max(self._grip_scale, min(float(ratio.max(initial=0.0)), self._grip_cap))
        return self._grip_scale * base

    # -- the phases ---------------------------------------------------------------------------
    def run(self, t_wall: float) -> TrialResult:
        if self.s.protocol == "dexgraspbench":
            return self.run_dexgraspbench(t_wall)
        perturbation = self.perturb()
        self.plan()
        self.settle(perturbation)
        pushed = self.approach()
        closing = self.close()
        if closing.failure is None:
            shift, turn, in_hand, hold_forces = self.lift_and_hold(closing)
            grip_scale = self._grip_scale
            success = bool(in_hand and shift < self.s.max_shift_m and turn < self.s.max_turn_deg)
            reason = None if success else self._failure(pushed, closing, in_hand)
            disturbance = self.disturb(closing) if self.s.disturbance else {}
        else:  # the closing failed: the robot knows it and does not lift
            shift, turn, in_hand, hold_forces = 0.0, 0.0, False, (0.0,) * len(self.fingers)
            grip_scale = 1.0
            success = False
            reason = self._failure(pushed, closing, in_hand)
            disturbance = dict.fromkeys(DISTURBANCE_DIRECTIONS, False) if self.s.disturbance else {}
        frames = None
        if self.frames is not None:
            frames = {
                "frames": self.frames,
                "scene": self.scene,
                "closing": self.trace,
                "targets": self.targets,
            }
        return TrialResult(
            grasp=self.grasp_index,
            controller=self.controller_name,
            seed=self.seed,
            success=success,
            reason=reason,
            disturbance=disturbance,
            disturbance_success=bool(disturbance) and all(disturbance.values()),
            shift_m=shift,
            turn_deg=turn,
            contact_forces_n=closing.contact_forces,
            sensed_forces_n=closing.sensed_forces,
            hold_forces_n=hold_forces,
            desired_forces_n=tuple(float(v) for v in self.forces.f_d),
            force_fallback=self.force_fallback,
            assumed_mass_kg=float(self.forces.mass_kg),
            assumed_mu=float(self.forces.mu),
            mass_source=self.s.robot_mass()[2],
            fingers_in_contact=closing.in_contact,
            closing_seconds=closing.steps * self.s.control_dt,
            closing_timed_out=bool(closing.timed_out),
            lifted=closing.failure is None,
            finger_status=closing.finger_status,
            searched_m=closing.searched_m,
            search_limit_m=closing.search_limit_m,
            approach_error_m=self.approach_error_m,
            touches=closing.touches,
            grip_force_scale=float(grip_scale),
            hold_drift_m=self.hold_drift,
            hold_load_n=self.hold_load,
            wall_seconds=time.perf_counter() - t_wall,
            perturbation=perturbation,
            frames=frames,
        )

    def perturb(self) -> dict:
        """Draw the world the robot does not know (in a fixed order: the same for every
        controller): the object's pose offset and yaw, its friction, the sensor noise's seed."""
        s = self.s
        rng = np.random.default_rng(self.seed)
        dxy = rng.uniform(-s.pose_noise_m, s.pose_noise_m, 2)
        yaw = math.radians(rng.uniform(-s.yaw_noise_deg, s.yaw_noise_deg))
        fric = self.scene.obj.friction * (1.0 + rng.uniform(-s.friction_rel, s.friction_rel))
        self.noise = np.random.default_rng(rng.integers(2**63))
        self.obj2world_nom = np.eye(4)
        self.obj2world_nom[2, 3] = self.scene.obj.rest_z_m + s.rest_clearance_m
        self.obj2world = self.obj2world_nom.copy()
        self.obj2world[:3, :3] = _rot_z(yaw)
        self.obj2world[:2, 3] += dxy
        if self.touch is not None:
            stream = np.random.default_rng([self.seed, TOUCH_STREAM])
            self.touch_rec = TouchRecorder(self.fingers, self.touch, self.obj2world_nom, stream)
        return {"dx_m": float(dxy[0]), "dy_m": float(dxy[1]), "yaw_deg": math.degrees(yaw), "friction": fric}

    def plan(self) -> None:
        """What the robot decides from what it knows (the grasp on the GP, the nominal pose): the
        hand's grasp and pre-grasp poses, the desired forces (eq. 28), the targets and controller,
        and the open joints to start from."""
        s, hand, grasp, cfg = self.s, self.hand, self.grasp, self.cfg
        self.hand2world = self.obj2world_nom @ cfg.hand2obj
        planned = s.pregrasp == "planned" and cfg.approach is not None
        if planned:
            back = cfg.approach.direction
        elif s.pregrasp in ("normals", "planned"):
            back = backoff_direction(cfg.hand2obj[:3, 2], grasp.normals)
        else:
            back = -cfg.hand2obj[:3, 2]
        self.pre = self.hand2world.copy()
        self.pre[:3, 3] += (cfg.approach.distance_m if planned else s.backoff_m) * (
            self.obj2world_nom[:3, :3] @ back
        )
        scale_m, centre_m = grasp.normalization()
        self.forces, self.force_fallback = self._desired_forces(centre_m)
        self.targets: FingerTargets = finger_targets(
            grasp.contacts_m, grasp.normals, grasp.variances, cfg.hand2obj, scale_m, self.forces, s.controller
        )
        self.ctl = CONTROLLERS[self.controller_name](
            self.targets, s.controller, exclusive_joints(hand, self.fingers)
        )
        self.ctl.servo_kp = hand.servo_stiffness  # the robot knows its own servos
        self.ctl.q_posture = np.asarray(cfg.joints, dtype=np.float64).copy()  # ... and its plan
        self.push = self.targets.push if s.rolling_contact else None
        if planned:
            self.q_open = cfg.approach.open_joints.copy()
        elif s.pregrasp in ("normals", "planned"):
            self.q_open = open_pose(
                hand, cfg.joints, self.fingers, self.targets.push, s.open_m, OPEN_MARGIN_RAD
            )
        else:  # the open hand: the contact fingers' own joints at the zero pose (clipped)
            self.q_open = cfg.joints.copy()
            for cols in exclusive_joints(hand, self.fingers):
                self.q_open[cols] = hand.zero_pose[cols]

    def _desired_forces(self, centre_m: np.ndarray) -> tuple[ForceDistribution, str | None]:
        """Eq. (28)'s distribution about the GP's centre as the robot asks it
        (:func:`~gpgrasp.execution.knowledge.held_distribution`: the mass and friction it assumes,
        never the simulated object's, within its fingers' force limits), or the recorded
        friction-only fallback."""
        s, grasp = self.s, self.grasp
        self._centre_m = centre_m
        forces, reason = held_distribution(
            grasp.contacts_m,
            grasp.normals,
            s,
            planner_mu=grasp.mu,
            com_m=centre_m,
            gravity_dir=self._gravity_dir(),
            limits=self._force_limits(),
            fingers=self.fingers,
        )
        if forces is not None:
            return forces, reason
        mass_kg, mass_rel_sigma, _ = s.robot_mass()
        mu = grasp.mu if s.assumed_mu is None else s.assumed_mu
        return _fallback_forces(grasp.normals, mass_kg, mass_rel_sigma, mu, s), (
            f"friction-only desired forces: {reason}"
        )

    def _gravity_dir(self) -> np.ndarray:
        """Gravity in the robot's object frame (the nominal pose's)."""
        return self.obj2world_nom[:3, :3].T @ np.array([0.0, 0.0, -1.0])

    def _force_limits(self) -> np.ndarray:
        """(k,) N the contact fingers' actuators push along their contacts' inward normals at the
        configured joints (:meth:`Hand.fingertip_force_limits`; the robot knows its own hand),
        computed once per trial."""
        if self._limits is None:
            self._limits = self.hand.contact_force_limits(
                self.cfg.joints, self.fingers, self.cfg.hand2obj, self.grasp.normals
            )
        return self._limits

    def _forces_of(self, fingers) -> ForceDistribution | None:
        """Eq. (28)'s distribution on the planned contacts of ``fingers`` (indices, at least two)
        alone at the assumed friction, or None where they cannot hold the assumed weight in their
        cones (the touching fingers' share when the others found nothing)."""
        s, grasp = self.s, self.grasp
        idx = np.asarray(fingers, dtype=int)
        if len(idx) < 2:
            return None
        try:
            return robot_distribution(
                grasp.contacts_m[idx],
                grasp.normals[idx],
                s,
                mu=grasp.mu if s.assumed_mu is None else s.assumed_mu,
                com_m=self._centre_m,
                gravity_dir=self._gravity_dir(),
            )
        except ValueError:
            return None

    def settle(self, perturbation: dict) -> None:
        """The object comes to rest at its perturbed pose; the hand waits at the pre-grasp."""
        self.scene.reset(self.obj2world, self.pre, self.q_open, perturbation["friction"])
        self.f_filt = np.zeros(len(self.fingers))
        self._capture("settle")
        for _ in range(round(self.s.settle_s / self.s.control_dt)):
            self._advance("settle")

    def approach(self) -> bool:
        """Move to the grasp pose in a straight line; True when the hand pushed the object."""
        s, scene = self.s, self.scene
        obj_start = scene.object_pose()
        n_app = max(1, round(s.approach_s / s.control_dt))
        for i in range(n_app):
            a = _min_jerk((i + 1) / n_app)
            T = self.pre.copy()
            T[:3, 3] = self.pre[:3, 3] + a * (self.hand2world[:3, 3] - self.pre[:3, 3])
            scene.set_hand_target(T)
            self._advance("approach")
            self._watch_table()
        shift, turn = _relative_motion(obj_start, scene.object_pose(), scene.obj.com_m)
        self.approach_error_m = float(np.linalg.norm(self._palm_offset()[1]))
        return shift > s.pushed_shift_m or turn > s.pushed_turn_deg

    def close(self) -> _Closing:
        """Run the controller until every contact finger's closing is over (touching and steady,
        or its guarded search missed) or the timeout (see :class:`TrialSettings`)."""
        s, scene, ctl = self.s, self.scene, self.ctl
        k = len(self.fingers)
        q_target = self.q_open.copy()
        need = max(1, round(s.settled_s / s.control_dt))
        n_stall = max(1, round(s.stall_s / s.control_dt))
        history = np.zeros((need, k))
        tips = np.zeros((n_stall, k, 3))
        x_plan, push = self.targets.x_d.copy(), self.targets.push
        t, c = self.targets, s.controller
        limit_m = search_distance(t.sigma_cov, push, c.search_sigmas, c.search_floor_m, t.axes)
        searched = np.full(k, -np.inf)  # the farthest each tip came past its planned contact
        status = ["closing"] * k
        gave_up = np.zeros(k, dtype=bool)  # guarded: a search that ended
        stalled = np.zeros(k, dtype=bool)  # guarded: still, while the law wants past a joint limit
        done, steps = False, 0
        for steps in range(1, round(s.closing_timeout_s / s.control_dt) + 1):
            x_c, J, f_c = self._read()
            f = self._filter(f_c, s.control_dt)
            if self.touch_rec is not None:
                self.touch_rec.observe(scene, x_c, f, s.contact_n)
            past = past_contact(x_plan, x_c, push)
            searched = np.maximum(searched, past)
            if s.guarded:
                guard = self._guard(x_c, f, past, limit_m, status, gave_up)
                q, tol = scene.joints(), s.joint_limit_tol_rad
                lower, upper = q <= scene.joint_lo + tol, q >= scene.joint_hi - tol
                dq, info = ctl.step(
                    x_c,
                    f_c,
                    J,
                    self.hand.dof,
                    s.control_dt,
                    guard,
                    (lower, upper),
                    hold=gave_up,
                    touching=f >= s.contact_n,
                    q=q_target,
                )
                tips[(steps - 1) % n_stall] = x_c
                if steps >= n_stall:  # reported, not given up: it may move again as others close
                    stalled[:] = False
                    stalled[self._at_joint_limit(tips, f, info.get("blocked_joints"))] = True
            else:
                dq, info = ctl.step(
                    x_c, f_c, J, self.hand.dof, s.control_dt, touching=f >= s.contact_n, q=q_target
                )
            if self.trace is not None:
                self.trace.append((float(scene.data.time), x_c.copy(), f_c.copy(), info))
            q_target = self._target(q_target + dq)
            scene.set_ctrl(q_target)
            self._advance("closing")
            self._watch_table()
            history[(steps - 1) % need] = f
            if steps >= need:
                touching, stable = self._settled(history)
                over = (touching & stable) | gave_up if s.guarded else ctl.done(touching, stable)
                if over.all():
                    done = True
                    break
        contact = scene.contact_summary()
        forces = scene.finger_object_forces()
        in_contact = tuple(bool(contact["fingers"][i]) for i in self._finger_idx)
        never_near = searched < -SHORT_M  # never came near its planned contact
        touching = self.f_filt >= s.contact_n  # what the pads sense
        status = [
            "joint limit" if stalled[i] and not gave_up[i] and not touching[i] else st
            for i, st in enumerate(status)
        ]
        failure = None
        if s.guarded:
            if touching.sum() < s.min_lift_fingers:  # nothing to lift with: the robot does not
                failure = next((st for st in status if st in ("finger missed", "joint limit")), None)
                short = (never_near & ~touching).any()  # what the robot knows: its tips, its pads
                failure = failure or ("finger stopped short" if short else "closing timeout")
            elif not touching.all():  # the touching fingers lift, with eq. (28)'s share if it has one
                held = self._forces_of(np.flatnonzero(touching))
                if held is not None:
                    f_d = np.zeros(k)
                    f_d[touching] = held.f_d
                    ctl.targets = replace(ctl.targets, f_d=f_d)
        final = _final_status(status, in_contact, touching, never_near)
        return _Closing(
            steps=steps,
            timed_out=not done,
            in_contact=in_contact,
            contact_forces=tuple(float(forces[i]) for i in self._finger_idx),
            sensed_forces=tuple(float(v) for v in scene.touch(self.fingers)),
            q_target=q_target,
            state=scene.get_state(),
            f_filt=self.f_filt.copy(),
            failure=failure,
            finger_status=final,
            searched_m=tuple(float(max(v, 0.0)) for v in searched),
            search_limit_m=tuple(float(v) for v in limit_m),
            touches=() if self.touch_rec is None else self.touch_rec.observations(final),
        )

    def _guard(self, x_c, f, past, limit_m, status: list, gave_up: np.ndarray) -> tuple:
        """One step of the guarded closing's bookkeeping (``status`` and ``gave_up`` updated in
        place): ``(searching, approaching)``, the fingers that search past their planned
        contacts and those not yet there (neither touching nor given up); a search that touched
        is retargeted there, a search past its limit a miss."""
        s = self.s
        free = (f < s.contact_n) & ~gave_up
        near = past >= -s.controller.reach_tol_m
        searching = free & near
        for i in range(len(f)):
            if gave_up[i]:
                continue
            if status[i] == "searching" and f[i] >= s.contact_n:  # the search touched here
                self.ctl.retarget(i, x_c[i])
            if searching[i] and past[i] >= limit_m[i]:
                status[i], gave_up[i], searching[i] = "finger missed", True, False
            else:
                status[i] = "searching" if searching[i] else "closing"
        return searching, free & ~near & ~gave_up

    def _palm_offset(self) -> tuple[np.ndarray, np.ndarray]:
        """``(R, t)`` taking the planned palm frame into the palm's measured frame (the arm's
        kinematics): where the palm stopped short of or gave way from its planned pose."""
        T = np.linalg.inv(self.scene.palm_pose()) @ self.hand2world
        return T[:3, :3], T[:3, 3]

    def _at_joint_limit(self, tips: np.ndarray, f: np.ndarray, blocked) -> list[int]:
        """Fingers not touching whose tip moved less than ``stall_m`` over the window ``tips``
        (n, k, 3) while the law's free solution drives one of their own joints into a limit it
        is within ``joint_limit_tol_rad`` of (``blocked`` (dof,) bool, the controller's
        ``info["blocked_joints"]``; None: none): the step that keeps to the limits (the
        one-step re-solve, or :func:`~gpgrasp.execution.controller.bounded_joint_velocity` with
        ``ControllerParams.bounded_step``) does not move them."""
        if blocked is None:
            return []
        s, at_limit = self.s, np.asarray(blocked, dtype=bool)
        moved = np.linalg.norm(tips.max(axis=0) - tips.min(axis=0), axis=1)
        return [
            i
            for i, cols in enumerate(self.ctl.finger_joints)
            if f[i] < s.contact_n and moved[i] < s.stall_m and len(cols) and at_limit[cols].any()
        ]

    def _settled(self, history: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(touching, stable) per finger over the window of filtered forces ``history``."""
        s = self.s
        spread = history.max(axis=0) - history.min(axis=0)
        touching = history.min(axis=0) >= s.contact_n
        stable = spread <= np.maximum(s.stable_rel * history.mean(axis=0), s.stable_abs_n)
        return touching, stable

    def lift_and_hold(self, closing: _Closing) -> tuple[float, float, bool, tuple]:
        """Lift and hold with the grip regulator; the object's shift and turn relative to the hand
        since lift-off, whether it is in the hand, and the fingers' forces at the end."""
        s, scene = self.s, self.scene
        rel0 = np.linalg.inv(scene.palm_pose()) @ scene.object_pose()
        z0 = scene.object_com()[2]
        felt0 = self._felt_contacts()
        n_lift = max(1, round(s.lift_s / s.grip_dt))
        start = self.hand2world.copy()

        def lift_path(i):
            T = start.copy()
            T[2, 3] += s.lift_m * _min_jerk((i + 1) / n_lift)
            return T

        qt = self._grip(closing.q_target, n_lift, "lift", lift_path)
        self._grip(qt, round(s.hold_s / s.grip_dt), "hold")
        rel1 = np.linalg.inv(scene.palm_pose()) @ scene.object_pose()
        shift, turn = _relative_motion(rel0, rel1, scene.obj.com_m)
        if felt0 is not None:  # None where a pad touched nothing at one of the two
            moved = np.linalg.norm(self._felt_contacts() - felt0, axis=1)
            self.hold_drift = tuple(float(v) if np.isfinite(v) else None for v in moved)
        # the wrist's force sensor, its noise from a stream of its own (the trial is otherwise the
        # same): the weight the hand carries after the hold
        rng = np.random.default_rng((self.seed, WRIST_STREAM))
        self.hold_load = scene.wrist_load_n() + float(rng.normal(0.0, s.sensor_noise_n))
        end = scene.contact_summary()
        lifted = scene.object_com()[2] - z0 > s.lifted_fraction * s.lift_m
        in_hand = bool(end["hand_object"] and not end["object_table"] and lifted)
        forces = scene.finger_object_forces()
        return shift, turn, in_hand, tuple(float(forces[i]) for i in self._finger_idx)

    def _felt_contacts(self) -> np.ndarray | None:
        """The contact fingers' sensed contacts in the palm frame (k, 3), NaN where a pad touches
        nothing; None without touch sensing. The pads' readings with the touch noise, mapped by
        the arm's kinematics (what the robot feels, not where the object is)."""
        if self.touch_rec is None:
            return None
        palm = self.scene.palm_pose()
        out = np.full((len(self.fingers), 3), np.nan)
        for i, f in enumerate(self.fingers):
            hit = self.scene.pad_contact(f)
            if hit is not None:
                p, _ = noisy_touch(hit[0], hit[1], self.touch_rec.rng, self.touch)
                out[i] = (p - palm[:3, 3]) @ palm[:3, :3]
        return out

    def _failure(self, pushed: bool, closing: _Closing, in_hand: bool) -> str:
        """The first cause of a failed trial, in the order the phases could cause it."""
        if pushed:
            return "object pushed on approach"
        if self.approach_error_m > self.s.blocked_m:
            return "hand blocked on approach"
        if self.table_force > self.s.table_force_n:
            return "hand hit the table"
        if closing.failure is not None:
            return closing.failure
        if not all(closing.in_contact):
            return _contact_failure(closing.finger_status)
        if closing.timed_out:
            return "closing timeout"
        return "object slipped" if in_hand else "object dropped"

    def disturb(self, closing: _Closing) -> dict:
        """From the closed grasp, push the object with its weight along each world axis, gravity
        and table off; per direction, whether the hand kept it."""
        s, scene = self.s, self.scene
        weight = scene.mass_kg * GRAVITY_M_S2
        out = {}
        for name in DISTURBANCE_DIRECTIONS:
            scene.set_state(closing.state)
            self.f_filt = closing.f_filt.copy()
            self._grip_scale = 1.0  # grip_slip_margin: each push starts from the closed grasp
            scene.set_gravity(False)
            scene.set_table_contacts(False)
            r0 = np.linalg.inv(scene.palm_pose()) @ scene.object_pose()
            scene.push_object(weight * np.asarray(_DIR_VEC[name], dtype=np.float64))
            self._grip(closing.q_target, round(s.disturb_s / s.grip_dt), "disturb " + name)
            r1 = np.linalg.inv(scene.palm_pose()) @ scene.object_pose()
            sh, tu = _relative_motion(r0, r1, scene.obj.com_m)
            touching = scene.contact_summary()["hand_object"]
            out[name] = bool(touching and sh < s.max_shift_m and tu < s.max_turn_deg)
            scene.push_object(np.zeros(3))
        scene.set_gravity(True)
        scene.set_table_contacts(True)
        return out

    # -- DexGraspBench's judge (protocol="dexgraspbench") -------------------------------------
    def run_dexgraspbench(self, t_wall: float) -> TrialResult:
        """DexGraspBench's judge on this grasp (see :class:`TrialSettings`): pre-grasp, linear
        moves to the grasp and the squeeze, six pushes; success where the pre-grasp does not
        penetrate and all six directions pass."""
        perturbation = self.perturb()
        self.plan()
        penetration = self.dgb_pregrasp(perturbation)
        if penetration > self.s.dgb_max_penetration_m:
            reason = "pre-grasp penetrates the object"
            disturbance = dict.fromkeys(DISTURBANCE_DIRECTIONS, False)
            squeezed = self.scene.get_state()
        else:
            squeezed = self.dgb_approach()
            disturbance = self.dgb_push(squeezed)
            reason = None if all(disturbance.values()) else "object moved under push"
        self.scene.set_state(squeezed)
        forces = self.scene.finger_object_forces()
        contact = self.scene.contact_summary()
        self.scene.set_gravity(True)
        self.scene.set_table_contacts(True)
        n_move = 2 * max(1, round(self.s.dgb_move_s / self.s.control_dt))
        return TrialResult(
            grasp=self.grasp_index,
            controller=self.controller_name,
            seed=self.seed,
            success=reason is None,
            reason=reason,
            disturbance=disturbance,
            disturbance_success=all(disturbance.values()),
            shift_m=0.0,
            turn_deg=0.0,
            contact_forces_n=tuple(float(forces[i]) for i in self._finger_idx),
            sensed_forces_n=tuple(float(v) for v in self.scene.touch(self.fingers)),
            hold_forces_n=(0.0,) * len(self.fingers),
            desired_forces_n=tuple(float(v) for v in self.forces.f_d),
            force_fallback=self.force_fallback,
            assumed_mass_kg=float(self.forces.mass_kg),
            assumed_mu=float(self.forces.mu),
            mass_source=self.s.robot_mass()[2],
            fingers_in_contact=tuple(bool(contact["fingers"][i]) for i in self._finger_idx),
            closing_seconds=n_move * self.s.control_dt,
            closing_timed_out=False,
            lifted=False,
            wall_seconds=time.perf_counter() - t_wall,
            perturbation={**perturbation, "pregrasp_penetration_m": penetration},
            frames=None,
        )

    def dgb_pregrasp(self, perturbation: dict) -> float:
        """The hand at the grasp pose with each contact finger ``dgb_open_m`` open (the export's
        pre-grasp), gravity and table off; the hand's deepest penetration into the object (m)."""
        from ..formats.dexgraspbench import open_and_squeezed

        s = self.s
        q_pre, q_squeeze = open_and_squeezed(
            self.hand, self.cfg.joints, self.fingers, s.dgb_open_m, s.dgb_squeeze_m
        )
        self.dgb_q = (self.cfg.joints.copy(), q_pre, q_squeeze)  # grasp, pre-grasp, squeeze
        self.scene.reset(self.obj2world, self.hand2world, self.dgb_q[1], perturbation["friction"])
        self.scene.set_gravity(False)
        self.scene.set_table_contacts(False)
        self.f_filt = np.zeros(len(self.fingers))
        return self.scene.hand_object_penetration_m()

    def dgb_approach(self) -> np.ndarray:
        """Joints linearly from the pre-grasp to the grasp, then to the squeeze (``dgb_move_s``
        each; the hand's pose is the same in all three); the squeezed state."""
        q_grasp, q_pre, q_squeeze = self.dgb_q
        n = max(1, round(self.s.dgb_move_s / self.s.control_dt))
        for q0, q1 in ((q_pre, q_grasp), (q_grasp, q_squeeze)):
            for i in range(n):
                self.scene.set_ctrl(q0 + (i + 1) / n * (q1 - q0))
                self._advance("dgb approach")
        return self.scene.get_state()

    def dgb_push(self, squeezed: np.ndarray) -> dict:
        """From the squeezed state, ``dgb_force_n`` along each world axis for ``dgb_push_s``, the
        fingers held at the squeeze; per direction, whether the object moved under
        ``dgb_max_shift_m`` and turned under ``dgb_max_turn_deg`` (in the world)."""
        s, scene = self.s, self.scene
        out = {}
        n = max(1, round(s.dgb_push_s / s.control_dt))
        for name in DISTURBANCE_DIRECTIONS:
            scene.set_state(squeezed)
            scene.set_ctrl(self.dgb_q[2])
            p0 = scene.object_pose()
            scene.push_object(s.dgb_force_n * np.asarray(_DIR_VEC[name], dtype=np.float64))
            for _ in range(n):
                self._advance("dgb push " + name)
            sh, tu = _relative_motion(p0, scene.object_pose(), scene.obj.com_m)
            out[name] = bool(sh < s.dgb_max_shift_m and tu < s.dgb_max_turn_deg)
            scene.push_object(np.zeros(3))
        return out

    def probe(self, points_m, normals, reach_m: tuple) -> tuple:
        """:func:`probe_touches` after :meth:`perturb`: the object settles with the hand 1 m
        above it, then each line is cast against the object's collision geoms."""
        s, scene = self.s, self.scene
        P = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
        Nrm = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
        away = np.eye(4)
        away[2, 3] = 1.0
        scene.reset(self.obj2world, away, self.hand.zero_pose, self.scene.obj.friction)
        for _ in range(round(s.settle_s / s.control_dt)):
            scene.step(self.nsub)
        R, t = self.obj2world_nom[:3, :3], self.obj2world_nom[:3, 3]
        out = []
        for i, (p, n) in enumerate(zip(P, Nrm, strict=True)):
            start = R @ (p + reach_m[0] * n) + t
            u = -(R @ n)
            hit = scene.ray_to_object(start, u, reach_m[0] + reach_m[1])
            name = f"probe {i}"
            if hit is None:
                line = start + np.linspace(0.0, reach_m[0] + reach_m[1], self.touch.free_points)[:, None] * u
                out.append(
                    TouchObservation(name, "free", to_object_frame(line, self.obj2world_nom), None, 0.0, 0.0)
                )
                continue
            q, m = noisy_touch(hit[0], hit[1], self.touch_rec.rng, self.touch)
            pm = to_object_frame(q, self.obj2world_nom)
            nm = to_object_frame(m, self.obj2world_nom, directions=True)
            out.append(TouchObservation(name, "contact", pm, nm, 0.0, 0.0))
        return tuple(out)

    def _watch_table(self) -> None:
        self.table_force = max(self.table_force, self.scene.contact_summary()["hand_table_force_n"])


def _final_status(status, in_contact, touching, never_near) -> tuple:
    """Each contact finger's state at the end of the closing: its guarded search's end ("finger
    missed", "joint limit") where its pad does not touch, else "contact" where the finger is on
    the object, "stopped short" where it never came within :data:`SHORT_M` of its planned
    contact, "no contact" otherwise."""
    return tuple(
        st
        if st in ("finger missed", "joint limit") and not t
        else ("contact" if c else "stopped short" if far else "no contact")
        for st, c, t, far in zip(status, in_contact, touching, never_near, strict=True)
    )


def _contact_failure(finger_status) -> str:
    """Why a finger ended the closing off the object, from the closing's ``finger_status``: a
    search that ended without a touch ("finger missed"), a finger at its joint limits, a finger
    that stopped :data:`SHORT_M` or more before its planned contact ("finger stopped short": a
    link of it, or another finger, met something on the way, e.g. a true edge the GP rounds
    off), else "finger missed" (it reached its contact's neighbourhood and touched nothing)."""
    for st, reason in (
        ("finger missed", "finger missed"),
        ("joint limit", "joint limit"),
        ("stopped short", "finger stopped short"),
    ):
        if st in finger_status:
            return reason
    return "finger missed"


def _fallback_forces(
    normals, mass_kg: float, mass_rel_sigma: float, mu: float, s: TrialSettings
) -> ForceDistribution:
    """Desired forces where no distribution inside the cones holds the weight about the assumed
    centre (a grasp in form closure on the model need not hold the mass): normal forces that sum
    to what would hold ``safety`` times the weight by friction alone, with the stated relative
    uncertainties; the simulation then judges the grasp.

    ``s.fallback_forces``: ``"equal"`` shares the sum equally among the k contacts of the planned
    unit ``normals`` (k, 3); ``"balanced"`` shares it so that the normal forces push the object
    as little as possible, ``min |sum_i f_i n_i|`` with ``sum_i f_i`` fixed and every ``f_i >=
    f_min_n`` (:func:`balanced_squeeze`): equal forces on contacts that are not symmetric push
    the object across the hand (a thumb against two fingers at +-40 degrees: 1.4 N net of
    2.65 N each).
    """
    k = len(normals)
    f = max(s.f_min_n, s.safety * mass_kg * GRAVITY_M_S2 / (k * mu))
    if s.fallback_forces == "balanced":
        f_d = balanced_squeeze(normals, k * f, s.f_min_n)
    else:
        f_d = np.full(k, f)
    var = f_d**2 * (mass_rel_sigma**2 + s.mu_rel_sigma**2)
    return ForceDistribution(
        f_d=f_d,
        variance=var,
        mass_kg=mass_kg,
        mu=mu,
        safety=s.safety,
        mass_rel_sigma=mass_rel_sigma,
        mu_rel_sigma=s.mu_rel_sigma,
    )

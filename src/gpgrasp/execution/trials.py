"""Grasp trials in MuJoCo (paper Sec. 6.5): approach, close, lift, hold, and the disturbance test.

One trial (:func:`run_trial`) takes plain data (a cell: hand and object names or paths, the grasp
and configuration records, the controller, a seed and the settings), so cells can be shipped to
worker processes or a cluster executor; :func:`run_trials` runs many over a local process pool.
A trial is reproducible from its seed: the seed draws the trial's perturbations (object pose
+-5 mm and +-5 degrees about the vertical, friction +-20 %, the touch sensors' noise), MuJoCo is
deterministic, and everything a trial changes in the cached model is set again at its start.

The sequence, all in simulated time:

1. *settle* (0.2 s): the object, placed at its perturbed pose, comes to rest; the hand waits at the
   pre-grasp pose, 10 cm back from the planned pose, the contact fingertips opened along their
   contact normals: the configuration's pre-grasp planned on the GP
   (:func:`~gpgrasp.ik.approach.plan_approach`, the direction whose sweep stays clear of the
   object as the robot knows it and of the table), or without one 5 cm open and backed off along
   the palm axis tilted off the contacts (:func:`~gpgrasp.ik.approach.backoff_direction`).
2. *approach* (0.8 s): the hand moves in a straight line (minimum-jerk timing) to the planned pose.
   The robot believes the object is at its nominal pose: the hand pose is ``obj2world_nominal @
   hand2obj``; the perturbation is what it does not know.
3. *closing*: the chosen controller (:mod:`gpgrasp.execution.controller`) at 100 Hz until every
   contact finger is settled (uncertainty-aware: its force within 25 % of f_d; position: stopped)
   for 0.2 s, or 3 s have passed.
4. *lift* 10 cm in 1 s and *hold* 2 s, with the shared grip regulator on.
5. *success* (the paper's "stable grasp after lifting"): at the end of the hold the object is in
   the hand (touching it, off the table, lifted), and relative to the hand it moved less than 2 cm
   and turned less than 15 degrees since lift-off.
6. *disturbance* test (DexGraspBench style, stricter): from the closed grasp, six times, with
   gravity and the table gone, a force of the object's weight pushes it along +-x, +-y, +-z of the
   world for 1 s while the grip regulator holds; a direction passes when the object moved less
   than 2 cm and turned less than 15 degrees relative to the hand; the trial passes if all six do.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field, fields

import numpy as np

from .._validation import check_choice, check_int, check_nonnegative, check_positive
from ..hands import Hand
from ..ik.approach import backoff_direction, exclusive_joints, open_pose
from ..ik.configuration import HandConfiguration
from ..objects import load_object
from ..planning.planner import GraspCandidate
from .controller import CONTROLLERS, ControllerParams, ForceDistribution, finger_targets, force_distribution
from .scene import Scene, SceneOptions, prepare_object

__all__ = [
    "CONTROLLER_NAMES",
    "DISTURBANCE_DIRECTIONS",
    "SimulationResult",
    "TrialResult",
    "TrialSettings",
    "backoff_direction",
    "cells_for",
    "load_configurations",
    "open_pose",
    "resolve_hand",
    "run_tables",
    "run_trial",
    "run_trials",
    "simulate_grasps",
    "trial_seed",
]

CONTROLLER_NAMES = tuple(CONTROLLERS)
DISTURBANCE_DIRECTIONS = ("+x", "-x", "+y", "-y", "+z", "-z")
_DIR_VEC = {
    "+x": (1, 0, 0),
    "-x": (-1, 0, 0),
    "+y": (0, 1, 0),
    "-y": (0, -1, 0),
    "+z": (0, 0, 1),
    "-z": (0, 0, -1),
}
CONFIGS_KIND = "gpgrasp-configurations"


@dataclass(frozen=True)
class TrialSettings:
    """Everything a trial depends on besides its grasp, controller and seed (SI units).

    Phases: ``settle_s``, ``approach_s``, ``closing_timeout_s``, ``settled_s`` (how long every
    finger must stay settled), ``lift_m`` in ``lift_s``, ``hold_s``, ``disturb_s`` per direction
    (``disturbance`` switches the test off). ``control_dt`` is the closing controller's period,
    ``grip_dt`` the grip regulator's (lift, hold, disturbances). Pre-grasp:
    ``backoff_m`` along the approach direction; with ``pregrasp="planned"`` (the default) the
    configuration's own pre-grasp (``HandConfiguration.approach``, planned on the GP by
    :func:`~gpgrasp.ik.approach.plan_approach`) where it has one, else as ``"normals"``: the
    fingertips ``open_m`` off along the contact normals and the way back tilted to leave every
    contact (:func:`backoff_direction`); with ``"open"`` the contact fingers' own joints at the
    hand's zero pose (the open hand) and the way back straight along the palm axis.
    ``rolling_contact``: the controllers' x_c is the point of the rounded pad that touches along
    the push direction (:meth:`~gpgrasp.execution.scene.Scene.finger_kinematics`), not the pad's
    nominal contact point, which sits beside the touching point whenever the pad is tilted
    against its contact (the inverse kinematics keeps pads within 60 degrees, not aligned).
    Success: ``max_shift_m``, ``max_turn_deg``. Perturbations: ``pose_noise_m`` (uniform in x and
    y), ``yaw_noise_deg``, ``friction_rel`` (uniform, relative), ``sensor_noise_n`` (Gaussian, on
    every reading). Desired forces (:func:`~gpgrasp.execution.controller.force_distribution`):
    ``safety``, ``f_min_n``, ``mass_rel_sigma``, ``mu_rel_sigma``; ``contact_n`` is the filtered
    force above which a finger counts as touching for the grip regulator. The object: ``mass_kg``,
    ``density_kg_m3``, ``friction`` override the object's own values.
    """

    control_dt: float = 0.01
    grip_dt: float = 0.02
    settle_s: float = 0.2
    approach_s: float = 0.8
    closing_timeout_s: float = 3.0
    settled_s: float = 0.2
    lift_m: float = 0.10
    lift_s: float = 1.0
    hold_s: float = 2.0
    disturbance: bool = True
    disturb_s: float = 0.5
    backoff_m: float = 0.10
    open_m: float = 0.05
    pregrasp: str = "planned"
    rolling_contact: bool = True
    max_shift_m: float = 0.02
    max_turn_deg: float = 15.0
    pose_noise_m: float = 0.005
    yaw_noise_deg: float = 5.0
    friction_rel: float = 0.2
    sensor_noise_n: float = 0.1
    safety: float = 1.5
    f_min_n: float = 0.3
    mass_rel_sigma: float = 0.1
    mu_rel_sigma: float = 0.2
    contact_n: float = 0.2
    filter_s: float = 0.03
    mass_kg: float | None = None
    density_kg_m3: float | None = None
    friction: float | None = None
    controller: ControllerParams = field(default_factory=ControllerParams)
    scene: SceneOptions = field(default_factory=SceneOptions)

    def __post_init__(self):
        for name in (
            "control_dt",
            "grip_dt",
            "closing_timeout_s",
            "lift_s",
            "disturb_s",
            "max_shift_m",
            "max_turn_deg",
        ):
            check_positive(name, getattr(self, name))
        for name in (
            "settle_s",
            "approach_s",
            "settled_s",
            "lift_m",
            "hold_s",
            "backoff_m",
            "open_m",
            "pose_noise_m",
            "yaw_noise_deg",
            "friction_rel",
            "sensor_noise_n",
            "f_min_n",
            "mass_rel_sigma",
            "mu_rel_sigma",
            "contact_n",
            "filter_s",
        ):
            check_nonnegative(name, getattr(self, name))
        check_positive("safety", self.safety)
        check_choice("pregrasp", self.pregrasp, ("planned", "normals", "open"))
        if self.friction_rel >= 1:
            raise ValueError(f"friction_rel must be < 1, got {self.friction_rel}")
        if self.mass_kg is not None and not (isinstance(self.mass_kg, int | float) and self.mass_kg > 0):
            raise ValueError(f"mass_kg must be > 0, got {self.mass_kg!r}")
        for name in ("control_dt", "grip_dt"):
            steps = getattr(self, name) / self.scene.timestep
            if abs(steps - round(steps)) > 1e-9 or round(steps) < 1:
                raise ValueError(
                    f"{name} {getattr(self, name)} must be a whole number of time steps "
                    f"of {self.scene.timestep}"
                )

    def to_dict(self) -> dict:
        d = asdict(self)
        d["controller"] = self.controller.to_dict()
        d["scene"] = self.scene.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict | None) -> TrialSettings:
        d = dict(d or {})
        d["controller"] = ControllerParams.from_dict(d.get("controller"))
        d["scene"] = SceneOptions.from_dict(d.get("scene"))
        try:
            return cls(**d)
        except TypeError as exc:
            raise ValueError(f"unknown trial setting: {exc}") from None


@dataclass(frozen=True)
class TrialResult:
    """The outcome of one trial.

    ``success`` is the paper's stable grasp after lifting; ``reason`` says why not (None on
    success): "object pushed on approach", "hand hit the table", "finger missed", "closing
    timeout", "object dropped", "object slipped". ``disturbance`` maps each direction to pass/fail
    (empty if the test was off); ``disturbance_success`` is True when all six pass.
    ``shift_m`` / ``turn_deg`` are the object's motion relative to the hand from lift-off to the
    end of the hold. ``contact_forces_n`` are the contact fingers' normal forces on the object at
    the end of closing, ``hold_forces_n`` at the end of the hold (the simulator's, not the noisy
    readings); ``sensed_forces_n`` what the touch sensors read at the end of closing
    (noise-free). ``closing_seconds`` is simulated time, ``wall_seconds`` the trial's wall time.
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
    frames: dict | None = field(default=None, repr=False, compare=False)

    def to_dict(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "frames"}
        d["disturbance"] = dict(self.disturbance)
        d["perturbation"] = dict(self.perturbation)
        for key in (
            "contact_forces_n",
            "sensed_forces_n",
            "hold_forces_n",
            "desired_forces_n",
            "fingers_in_contact",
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


def _get_hand(key: str) -> Hand:
    if key not in _HANDS:
        _HANDS[key] = Hand.load(key)
    return _HANDS[key]


def _get_scene(hand_key: str, object_key: str, settings: TrialSettings) -> Scene:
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
        _SCENES[key] = Scene(_get_hand(hand_key), obj, settings.scene)
    return _SCENES[key]


def _gp_scale_and_centre(grasp: GraspCandidate) -> tuple[float, np.ndarray]:
    """The GP's normalization (metres per unit, centre) recovered from the grasp's two contact sets."""
    cm, cn = grasp.contacts_m, grasp.contacts_n
    dm = np.linalg.norm(cm[:, None] - cm[None], axis=2)
    dn = np.linalg.norm(cn[:, None] - cn[None], axis=2)
    mask = dn > 1e-9
    if not mask.any():
        raise ValueError("grasp has coincident contacts: the GP scale cannot be recovered")
    scale = float(np.median(dm[mask] / dn[mask]))
    centre = (cm - scale * cn).mean(axis=0)
    return scale, centre


# ----------------------------------------------------------------------------- one trial
def run_trial(cell: dict) -> TrialResult:
    """Run one trial from plain data (see :func:`cells_for` for the cell's keys)."""
    t_wall = time.perf_counter()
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
    hand = _get_hand(hand_key)
    _check_configuration(hand, cfg, grasp)
    scene = _get_scene(hand_key, object_key, settings)
    return _Trial(scene, grasp, cfg, controller, seed, grasp_index, settings, bool(cell.get("record"))).run(
        t_wall
    )


def _check_configuration(hand: Hand, cfg: HandConfiguration, grasp: GraspCandidate) -> None:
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


class _Trial:
    def __init__(self, scene, grasp, cfg, controller, seed, grasp_index, settings, record):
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

    def _grip(self, ctl, q_target, n_steps: int, phase: str, hand_path=None):
        for i in range(n_steps):
            if hand_path is not None:
                self.scene.set_hand_target(hand_path(i))
            _x_c, J, f_c = self._read()
            f = self._filter(f_c, self.s.grip_dt)
            dq = ctl.grip_step(f_c, f >= self.s.contact_n, J, self.hand.dof, self.s.grip_dt)
            q_target = self._target(q_target + dq)
            self.scene.set_ctrl(q_target)
            self._advance(phase, self.nsub_grip)
        return q_target

    def run(self, t_wall: float) -> TrialResult:
        s, scene, hand, grasp, cfg = self.s, self.scene, self.hand, self.grasp, self.cfg
        rng = np.random.default_rng(self.seed)
        # perturbations, drawn in a fixed order (the same world for every controller)
        dxy = rng.uniform(-s.pose_noise_m, s.pose_noise_m, 2)
        yaw = math.radians(rng.uniform(-s.yaw_noise_deg, s.yaw_noise_deg))
        fric = scene.obj.friction * (1.0 + rng.uniform(-s.friction_rel, s.friction_rel))
        self.noise = np.random.default_rng(rng.integers(2**63))
        perturbation = {
            "dx_m": float(dxy[0]),
            "dy_m": float(dxy[1]),
            "yaw_deg": math.degrees(yaw),
            "friction": fric,
        }

        obj2world_nom = np.eye(4)
        obj2world_nom[2, 3] = scene.obj.rest_z_m + 0.0005
        obj2world = obj2world_nom.copy()
        obj2world[:3, :3] = _rot_z(yaw)
        obj2world[:2, 3] += dxy
        hand2world = obj2world_nom @ cfg.hand2obj
        planned = s.pregrasp == "planned" and cfg.approach is not None
        if planned:
            back = cfg.approach.direction
        elif s.pregrasp in ("normals", "planned"):
            back = backoff_direction(cfg.hand2obj[:3, 2], grasp.normals)
        else:
            back = -cfg.hand2obj[:3, 2]
        back_world = obj2world_nom[:3, :3] @ back
        pre = hand2world.copy()
        pre[:3, 3] += (cfg.approach.distance_m if planned else s.backoff_m) * back_world

        # desired forces and the controller's targets, from what the robot knows
        scale_m, centre_m = _gp_scale_and_centre(grasp)
        gravity_obj = obj2world_nom[:3, :3].T @ np.array([0.0, 0.0, -1.0])
        try:
            forces = force_distribution(
                grasp.contacts_m,
                grasp.normals,
                mass_kg=scene.obj.mass_kg,
                mu=grasp.mu,
                com_m=centre_m,
                gravity_dir=gravity_obj,
                safety=s.safety,
                f_min_n=s.f_min_n,
                mass_rel_sigma=s.mass_rel_sigma,
                mu_rel_sigma=s.mu_rel_sigma,
            )
        except ValueError:
            forces = _fallback_forces(len(grasp.contacts_m), scene.obj.mass_kg, grasp.mu, s)
        targets = finger_targets(
            grasp.contacts_m, grasp.normals, grasp.variances, cfg.hand2obj, scale_m, forces, s.controller
        )
        ctl = CONTROLLERS[self.controller_name](targets, s.controller, exclusive_joints(hand, self.fingers))
        self.push = targets.push if s.rolling_contact else None
        q_plan = cfg.joints
        if planned:
            q_open = cfg.approach.open_joints.copy()
        elif s.pregrasp in ("normals", "planned"):
            q_open = open_pose(hand, q_plan, self.fingers, targets.push, s.open_m)
        else:  # the open hand: the contact fingers' own joints at the zero pose (clipped)
            q_open = q_plan.copy()
            for cols in exclusive_joints(hand, self.fingers):
                q_open[cols] = hand.zero_pose[cols]

        scene.reset(obj2world, pre, q_open, fric)
        self.f_filt = np.zeros(len(self.fingers))
        self._capture("settle")
        for _ in range(round(s.settle_s / s.control_dt)):
            self._advance("settle")
        obj_start = scene.object_pose()

        # approach
        n_app = max(1, round(s.approach_s / s.control_dt))
        table_force = 0.0
        for i in range(n_app):
            a = _min_jerk((i + 1) / n_app)
            T = pre.copy()
            T[:3, 3] = pre[:3, 3] + a * (hand2world[:3, 3] - pre[:3, 3])
            scene.set_hand_target(T)
            self._advance("approach")
            table_force = max(table_force, scene.contact_summary()["hand_table_force_n"])
        pushed = _relative_motion(obj_start, scene.object_pose(), scene.obj.com_m)
        pushed_on_approach = pushed[0] > 0.01 or pushed[1] > 10.0

        # closing
        q_target = q_open.copy()
        n_close = round(s.closing_timeout_s / s.control_dt)
        need = max(1, round(s.settled_s / s.control_dt))
        history = np.zeros((need, len(self.fingers)))
        done, steps = False, 0
        for steps in range(1, n_close + 1):
            x_c, J, f_c = self._read()
            f = self._filter(f_c, s.control_dt)
            dq, info = ctl.step(x_c, f_c, J, hand.dof, s.control_dt)
            if self.trace is not None:
                self.trace.append((float(scene.data.time), x_c.copy(), f_c.copy(), info))
            q_target = self._target(q_target + dq)
            scene.set_ctrl(q_target)
            self._advance("closing")
            table_force = max(table_force, scene.contact_summary()["hand_table_force_n"])
            history[(steps - 1) % need] = f
            if steps >= need:
                # stable: the filtered force has stayed within 15 % (at least 0.2 N) over the window
                spread = history.max(axis=0) - history.min(axis=0)
                touching = history.min(axis=0) >= s.contact_n
                stable = spread <= np.maximum(0.15 * history.mean(axis=0), 0.2)
                if ctl.done(touching, stable).all():
                    done = True
                    break
        timed_out = not done
        closing_s = steps * s.control_dt
        contact = scene.contact_summary()
        finger_idx = [hand.fingers.index(f) for f in self.fingers]
        in_contact = tuple(bool(contact["fingers"][i]) for i in finger_idx)
        contact_forces = tuple(float(scene.finger_object_forces()[i]) for i in finger_idx)
        sensed_forces = tuple(float(v) for v in scene.touch(self.fingers))
        closed_state = scene.get_state()
        closed_f_filt = self.f_filt.copy()

        # lift and hold
        rel0 = np.linalg.inv(scene.palm_pose()) @ scene.object_pose()
        z0 = scene.object_com()[2]
        n_lift = max(1, round(s.lift_s / s.grip_dt))
        start = hand2world.copy()

        def lift_path(i):
            T = start.copy()
            T[2, 3] += s.lift_m * _min_jerk((i + 1) / n_lift)
            return T

        qt = self._grip(ctl, q_target, n_lift, "lift", lift_path)
        self._grip(ctl, qt, round(s.hold_s / s.grip_dt), "hold")
        rel1 = np.linalg.inv(scene.palm_pose()) @ scene.object_pose()
        shift, turn = _relative_motion(rel0, rel1, scene.obj.com_m)
        end = scene.contact_summary()
        lifted = scene.object_com()[2] - z0 > 0.5 * s.lift_m
        in_hand = end["hand_object"] and not end["object_table"] and lifted
        hold_forces = tuple(float(scene.finger_object_forces()[i]) for i in finger_idx)
        success = bool(in_hand and shift < s.max_shift_m and turn < s.max_turn_deg)
        reason = None
        if not success:
            if pushed_on_approach:
                reason = "object pushed on approach"
            elif table_force > 1.0:
                reason = "hand hit the table"
            elif not all(in_contact):
                reason = "finger missed"
            elif timed_out:
                reason = "closing timeout"
            elif not in_hand:
                reason = "object dropped"
            else:
                reason = "object slipped"

        # disturbance test from the closed grasp
        disturbance = {}
        if s.disturbance:
            weight = scene.mass_kg * 9.81
            for name in DISTURBANCE_DIRECTIONS:
                scene.set_state(closed_state)
                self.f_filt = closed_f_filt.copy()
                scene.set_gravity(False)
                scene.set_table_contacts(False)
                r0 = np.linalg.inv(scene.palm_pose()) @ scene.object_pose()
                scene.push_object(weight * np.asarray(_DIR_VEC[name], dtype=np.float64))
                self._grip(ctl, q_target, round(s.disturb_s / s.grip_dt), "disturb " + name)
                r1 = np.linalg.inv(scene.palm_pose()) @ scene.object_pose()
                sh, tu = _relative_motion(r0, r1, scene.obj.com_m)
                touching = scene.contact_summary()["hand_object"]
                disturbance[name] = bool(touching and sh < s.max_shift_m and tu < s.max_turn_deg)
                scene.push_object(np.zeros(3))
            scene.set_gravity(True)
            scene.set_table_contacts(True)
        frames = None
        if self.frames is not None:
            frames = {"frames": self.frames, "scene": scene, "closing": self.trace, "targets": targets}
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
            contact_forces_n=contact_forces,
            sensed_forces_n=sensed_forces,
            hold_forces_n=hold_forces,
            desired_forces_n=tuple(float(v) for v in forces.f_d),
            fingers_in_contact=in_contact,
            closing_seconds=closing_s,
            closing_timed_out=bool(timed_out),
            wall_seconds=time.perf_counter() - t_wall,
            perturbation=perturbation,
            frames=frames,
        )


# ----------------------------------------------------------------------------- many trials
def _fallback_forces(k: int, mass_kg: float, mu: float, s: TrialSettings) -> ForceDistribution:
    """Desired forces where no distribution inside the cones holds the weight about the assumed
    centre (a grasp in form closure on the model need not hold the mass): every finger the normal
    force that would hold ``safety`` times the weight by friction alone, shared by the k contacts,
    with the stated relative uncertainties; the simulation then judges the grasp."""
    f = max(s.f_min_n, s.safety * mass_kg * 9.81 / (k * mu))
    var = f**2 * (s.mass_rel_sigma**2 + s.mu_rel_sigma**2)
    return ForceDistribution(
        f_d=np.full(k, f),
        variance=np.full(k, var),
        mass_kg=mass_kg,
        mu=mu,
        safety=s.safety,
        mass_rel_sigma=s.mass_rel_sigma,
        mu_rel_sigma=s.mu_rel_sigma,
    )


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
    n = len(cells)
    n_workers = workers if workers is not None else (os.cpu_count() or 1)
    n_workers = max(1, min(check_int("workers", n_workers, minimum=1), n))
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=n, desc="trials", unit="trial")
    out: list[TrialResult] = []
    try:
        if n_workers == 1 or n <= 1:
            from threadpoolctl import threadpool_limits

            with threadpool_limits(1):
                for c in cells:
                    out.append(run_trial(c))
                    if bar is not None:
                        bar.update(1)
        else:
            # validate in this process first, so a bad cell is one clear error, not a pool traceback
            for c in {(c["hand"], c["object"], repr(c.get("settings"))): c for c in cells}.values():
                _get_scene(str(c["hand"]), str(c["object"]), TrialSettings.from_dict(c.get("settings")))
            ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
            with ProcessPoolExecutor(n_workers, mp_context=ctx, initializer=_worker_init) as pool:
                for r in pool.map(run_trial, cells, chunksize=1):
                    out.append(r)
                    if bar is not None:
                        bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return out


def _worker_init() -> None:
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)


@dataclass
class SimulationResult:
    """Trials of several grasps and controllers, with per grasp and controller summaries."""

    hand: str
    object: str
    trials: list[TrialResult]
    skipped: list[dict]
    settings: dict
    seconds: float
    meta: dict = field(default_factory=dict)

    def results(self) -> list[dict]:
        """Per grasp and controller: trials, successes, forces, closing and wall seconds."""
        rows = []
        keys = sorted(
            {(r.grasp, r.controller) for r in self.trials}, key=lambda k: (k[0], CONTROLLER_NAMES.index(k[1]))
        )
        for g, c in keys:
            rs = [r for r in self.trials if r.grasp == g and r.controller == c]
            reasons: dict = {}
            for r in rs:
                if r.reason:
                    reasons[r.reason] = reasons.get(r.reason, 0) + 1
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
                    "failures": reasons,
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


def load_configurations(path) -> dict:
    """Read a CONFIGS.json of the IK stage; returns ``{"hand", "model", "grasps": [(index, grasp, [cfg])]}``.

    Entries that are not feasible or have no configuration are kept with an empty list. The file is
    read by :func:`gpgrasp.ik.configure.load_configurations`, and each configuration is checked
    against the hand that will execute it (joints, limits, fingers); a ``ValueError`` names the file.
    """
    from ..ik.configure import load_configurations as read_configurations

    header, results = read_configurations(path)
    entries = [(r.index, r.grasp, list(r.configurations) if r.feasible else []) for r in results]
    try:
        hand = _get_hand(resolve_hand(header["hand"], header.get("model")))
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    for index, grasp, cfgs in entries:
        for cfg in cfgs:
            try:
                _check_configuration(hand, cfg, grasp)
            except ValueError as exc:
                raise ValueError(f"{path}: grasp {index}: {exc}") from None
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
) -> tuple[SimulationResult, TrialResult | None]:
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
        Also run that trial again in this process with frames recorded (for an animation); it is
        returned as the second value.
    """
    settings = settings or TrialSettings()
    h = _get_hand(hand)
    usable, skipped = [], []
    for index, grasp, cfgs in grasps:
        if not cfgs:
            skipped.append({"grasp": int(index), "reason": "no hand configuration"})
            continue
        _check_configuration(h, cfgs[0], grasp)
        usable.append((index, grasp, cfgs[0]))
    t0 = time.perf_counter()
    cells = cells_for(
        hand, object, usable, controllers=controllers, trials=trials, seed=seed, settings=settings
    )
    # build (and validate) the scene here: a bad object is one clear error before any work
    _get_scene(hand, object, settings)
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
    sim = SimulationResult(
        hand=h.name,
        object=str(object),
        trials=results,
        skipped=skipped,
        settings=settings.to_dict(),
        seconds=time.perf_counter() - t0,
        meta={"object_summary": _get_scene(hand, object, settings).obj.summary()},
    )
    return sim, recorded


# ----------------------------------------------------------------------------- Tables 6 and 7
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
            plan = plan_grasps(gp, starts=starts, s_thresh=s_thresh, seed=seed, workers=workers)
            plan_s = time.perf_counter() - t_plan
            ranked = sorted(plan.grasps, key=lambda g: -float(np.sum(g.variances)))
            for hand_name in hands:
                hand = _get_hand(hand_name)
                chosen = []
                t_ik = time.perf_counter()
                for g in ranked:
                    cfgs = configurations(hand, g, {"gp": gp, "table_z_obj": table_z, "object": obj})
                    if cfgs:
                        chosen.append((len(chosen), g, cfgs))
                    if len(chosen) >= grasps_per_cell:
                        break
                ik_s = time.perf_counter() - t_ik
                sim, _ = (
                    simulate_grasps(
                        hand_name,
                        src,
                        chosen,
                        controllers=controllers,
                        trials=trials,
                        seed=seed,
                        settings=settings,
                        workers=workers,
                        progress=progress,
                    )
                    if chosen
                    else (None, None)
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
                            "failures": _count_reasons(rs),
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


def _count_reasons(rs) -> dict:
    out: dict = {}
    for r in rs:
        if r.reason:
            out[r.reason] = out.get(r.reason, 0) + 1
    return out

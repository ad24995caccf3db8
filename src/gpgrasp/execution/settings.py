"""The settings of a grasp trial: one frozen dataclass holding every duration, threshold and
perturbation a trial uses (SI units), with its JSON round trip."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from .._validation import check_choice, check_nonnegative, check_positive
from ..formats.dexgraspbench import DGB_FRICTION
from ..formats.dexgraspbench import OPEN_M as DGB_OPEN_M
from ..formats.dexgraspbench import SQUEEZE_M as DGB_SQUEEZE_M
from .controller import ControllerParams
from .knowledge import ESTIMATED_MASS_REL_SIGMA, PRIOR_MASS_KG
from .scene import SceneOptions

__all__ = ["PROTOCOLS", "TrialSettings"]

PROTOCOLS = ("gpgrasp", "dexgraspbench")
DGB_TORSIONAL_FRICTION = 0.02  # DexGraspBench's judge: friction (0.6, 0.02), condim 4
DGB_TIMESTEP_S = 0.004  # DexGraspBench's judge: its MuJoCo step
DGB_SERVO_KP = 5.0  # DexGraspBench's Allegro MJCF: position gains kp = 5 (N m/rad)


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
    contact (:func:`~gpgrasp.ik.approach.backoff_direction`); with ``"open"`` the contact
    fingers' own joints at the hand's zero pose (the open hand) and the way back straight along the palm axis.
    ``rolling_contact``: the controllers' x_c is the point of the rounded pad that touches along
    the push direction (:meth:`~gpgrasp.execution.scene.Scene.finger_kinematics`), not the pad's
    nominal contact point, which sits beside the touching point whenever the pad is tilted
    against its contact (the inverse kinematics keeps pads within 60 degrees, not aligned).
    Success: ``max_shift_m``, ``max_turn_deg``. Perturbations: ``pose_noise_m`` (uniform in x and
    y), ``yaw_noise_deg``, ``friction_rel`` (uniform, relative), ``sensor_noise_n`` (Gaussian, on
    every reading). Desired forces (:func:`~gpgrasp.execution.controller.force_distribution`):
    ``safety``, ``f_min_n``, ``mass_rel_sigma``, ``mu_rel_sigma``, planned with the friction
    coefficient ``assumed_mu`` (None: the planner's, ``GraspCandidate.mu``). The robot does not know
    the object's friction; 0.5 is a conservative value for a rubber or silicone fingertip on the
    household materials the objects stand for (dry plastic, glass, painted metal and card lie
    at about 0.5-1.0 against rubber), below the planner's 0.8, so that an object more slippery than
    planned is still held: the normal forces grow as 1/mu. With ``respect_force_limits`` a
    distribution that asks a finger for more than its actuators can push along its contact's
    normal at the configured joints (:meth:`~gpgrasp.hands.Hand.fingertip_force_limits`: 9-11 N
    for the Allegro's 0.7 N m servos) gives way to the friction-only fallback, as one that cannot
    hold the weight in its cones does: such a distribution comes from contacts close to losing
    closure at ``assumed_mu`` (tuning set, built-in objects, seeds 0 and 1, Allegro: 6 grasps
    asked 33-2900 N of a finger and lifted in 0 of 30 trials). ``contact_n`` is the filtered
    force above which a finger counts as touching for the grip regulator. ``fallback_forces``
    is what the robot asks where eq. (28) finds no distribution at ``assumed_mu``:
    ``"planner_mu"`` (the default) eq. (28) at the planner's friction (``GraspCandidate.mu``)
    where that holds the weight within the force limits, else the equal split; ``"equal"`` the
    friction-only total shared equally; ``"balanced"``
    (:func:`~gpgrasp.execution.controller.balanced_squeeze`) that total split so that the normal
    forces push the object least. A grasp the planner put in closure at its mu keeps its forces in
    balance there; the equal split of a one-sided grasp (three contacts on one side of a sphere)
    pushes the object out of the hand. On the tuning set (built-in objects, seeds 0 and 1,
    Allegro, 3 grasps x 5 trials) nearly every trial runs on the fallback (225 of 260 because
    eq. (28) finds no distribution in the cones at the assumed mu 0.5, 35 over the force limits).
    With the contact gain axes (2026-12-21) ``"planner_mu"`` lifted 85 of 150 trials on the hand
    route against 70 with ``"equal"`` (drops 16 against 45; the sphere 15 of 30 against 1) and 47
    of 110 against 37 on the paper's; earlier, with the hand-frame axes, ``"balanced"`` lifted 43
    of 150 against 59.

    ``grip_slip_margin`` (None: off) makes the grip regulator (lift, hold, disturbances) keep each
    touching finger's sensed contact force inside that fraction of the assumed friction cone: the
    desired forces are scaled by the least common factor that gives every finger at least
    ``f_t / (margin * mu)``, ``f_t`` its tangential force (the pad's 3-axis force sensing, with
    the sensor noise on each axis), never lowered during the grip, at most what keeps every
    finger within what its actuators push at the configured joints. A grip that holds eq. (28)'s
    f_d while the load the robot did not expect (a heavier object, a worse friction, a finger off
    its planned contact) comes onto the fingers as they lift, squeezes harder before the object
    slides, as a human grip does.
    One factor for every finger keeps the distribution in balance: raised finger by finger, the
    cylinder was pushed across the hand (0 of 5 lifted at 0.5 kg, against 5 of 5 without). Off
    by default: on the tuning set (built-in objects, seeds 0 and 1, Allegro, 3 grasps x 5 trials)
    0.9 lifted 70 of 150 trials on the hand route against 59 and 67 of 110 against 39 on the
    paper's (0.7: 68 and 67), nearly all of it on the sphere; on the evaluation set (seed 2 and
    the shared meshes, 3 grasps x 10 trials) 81 of 260 against 100 and 95 of 230 against 97, the
    cylinder's hand-route grasps 11 of 30 against 30 (14 turned or shifted in the hand).

    What the robot knows of the mass (:mod:`gpgrasp.execution.knowledge`): ``nominal_mass_kg``,
    given by the user (``nominal_mass_source="given"``, relative uncertainty ``mass_rel_sigma``) or
    estimated from the GP's volume (``"estimated"``, relative uncertainty
    ``estimated_mass_rel_sigma``); without one, ``prior_mass_kg`` with the estimated uncertainty.
    The simulated object (the physics and the judge only): ``mass_kg``, ``density_kg_m3``,
    ``friction`` override the object's own values; the robot never reads them.

    Thresholds of the trial's decisions: the object is placed ``rest_clearance_m`` above its rest
    height (it settles onto the table); the approach *pushed* the object when it moved more than
    ``pushed_shift_m`` or turned more than ``pushed_turn_deg``; a finger's force is *stable* when
    its filtered value stayed within ``stable_rel`` of its mean (at least ``stable_abs_n``) over
    ``settled_s``; the object is *lifted* when its centre rose more than ``lifted_fraction`` of
    ``lift_m``; the hand was *blocked on approach* when the palm ended more than ``blocked_m``
    from its planned pose (the arm's tracking error, which the robot reads from its encoders: the
    true object where the model put free space); the hand *hit the table* when its contact force
    with the table exceeded ``table_force_n`` at any step of the approach or closing.

    Guarded closing (``guarded``, both controllers): a finger that reached its planned contact
    without touching searches along its push direction (``ControllerParams.search_*``); where the
    search ends without a touch it reports "finger missed" and holds still; a finger that ends the
    closing off the object, its tip having moved less than ``stall_m`` in the last ``stall_s`` while
    the law wanted one of its joints past a limit it is within ``joint_limit_tol_rad`` of, reports
    "joint limit" (it keeps closing until then: as the others close, or with
    ``ControllerParams.bounded_step``'s least motion within its limits, it may move again). Closing
    ends when every contact finger touches with a stable force or has given up, or at the timeout;
    the hand then lifts where at least ``min_lift_fingers`` fingers touch (the grip regulator asking
    them for eq. 28's share of the weight where their planned contacts alone hold it in their
    cones), and a trial with fewer does not lift (the reason: the first finger's "finger missed" or
    "joint limit", else "finger stopped short" where a finger off its pad's touch never came within
    ``trial.SHORT_M`` of its planned contact, else "closing timeout"). With ``guarded=False`` the
    closing of the earlier releases: the controller's own end (:meth:`UncertaintyController.done`,
    :meth:`PositionController.done`), and the lift after the timeout whatever the fingers found. On
    by default since 2026-12-21 (the re-grasp chains had it already), with ``min_lift_fingers`` 1:
    on the tuning set (built-in objects, seeds 0, 1, 3 and 4, Allegro, 3 grasps x 5 trials per
    view), with the synthesis's ``held_variance`` ranking, the hand route lifted 163 of 300 trials
    guarded against 158 unguarded (150 with the variance ranking unguarded, the earlier defaults),
    "finger missed" 46 against 72, and the paper's route 96 of 230 against 85. Guarded with the
    variance ranking: 125 of 300; with ``min_lift_fingers`` 2, 144 (the hand stayed down on grasps
    that lift, 30 closing timeouts on seed 4).

    ``protocol="dexgraspbench"`` (:meth:`dexgraspbench`,
    :meth:`~gpgrasp.execution.trial.Trial.run_dexgraspbench`) runs DexGraspBench's judge on the
    grasp instead of the phases above, with its numbers (the ``dgb_*`` fields):
    no table, gravity off; the pre-grasp (each contact finger ``dgb_open_m``
    open) fails where the hand penetrates the object more than ``dgb_max_penetration_m``; the
    fingers move linearly to the grasp and on to the squeeze (``dgb_squeeze_m`` pressed),
    ``dgb_move_s`` each; then from the squeezed state ``dgb_force_n`` along each of +-x, +-y, +-z
    for ``dgb_push_s``, a direction passing when the object moved under ``dgb_max_shift_m`` and
    turned under ``dgb_max_turn_deg``.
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
    assumed_mu: float | None = 0.5
    respect_force_limits: bool = True
    contact_n: float = 0.2
    grip_slip_margin: float | None = None
    fallback_forces: str = "planner_mu"
    filter_s: float = 0.03
    nominal_mass_kg: float | None = None
    nominal_mass_source: str = "given"
    estimated_mass_rel_sigma: float = ESTIMATED_MASS_REL_SIGMA
    prior_mass_kg: float = PRIOR_MASS_KG
    mass_kg: float | None = None
    density_kg_m3: float | None = None
    friction: float | None = None
    rest_clearance_m: float = 0.0005
    pushed_shift_m: float = 0.01
    pushed_turn_deg: float = 10.0
    stable_rel: float = 0.15
    stable_abs_n: float = 0.2
    lifted_fraction: float = 0.5
    table_force_n: float = 1.0
    blocked_m: float = 0.01
    guarded: bool = True
    # the touch sensors cover the pads only: a finger pressing with the side of its distal link
    # reads nothing, and at 2 the hand stayed down on grasps that lift (tuning set, built-in
    # objects, seeds 0, 1, 3 and 4, guarded, held_variance: 163 of 300 trials lifted at 1
    # against 144 at 2, 158 unguarded; the jug's seed-4 view 15 of 15 against 0)
    min_lift_fingers: int = 1
    stall_s: float = 0.3
    stall_m: float = 0.001
    joint_limit_tol_rad: float = 0.01
    protocol: str = "gpgrasp"
    dgb_open_m: float = DGB_OPEN_M  # DexGraspBench's judge (our export's pre-grasp): fingers 1 cm open
    dgb_squeeze_m: float = DGB_SQUEEZE_M  # DexGraspBench's judge (our export's squeeze): 2 cm pressed
    dgb_move_s: float = 0.4  # DexGraspBench's judge: pre-grasp -> grasp, grasp -> squeeze, each
    dgb_force_n: float = 1.0  # DexGraspBench's judge: the constant external force
    dgb_push_s: float = 2.0  # DexGraspBench's judge: per direction
    dgb_max_shift_m: float = 0.05  # DexGraspBench's judge: success under 5 cm
    dgb_max_turn_deg: float = 15.0  # DexGraspBench's judge: success under 15 degrees
    dgb_max_penetration_m: float = 0.01  # DexGraspBench's judge: pre-grasp penetrating over 1 cm fails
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
            "pushed_shift_m",
            "pushed_turn_deg",
            "lifted_fraction",
            "table_force_n",
            "stall_s",
            "stall_m",
            "blocked_m",
            "dgb_move_s",
            "dgb_push_s",
            "dgb_max_shift_m",
            "dgb_max_turn_deg",
        ):
            check_positive(name, getattr(self, name))
        if not isinstance(self.min_lift_fingers, int) or self.min_lift_fingers < 1:
            raise ValueError(f"min_lift_fingers must be an integer >= 1, got {self.min_lift_fingers!r}")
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
            "estimated_mass_rel_sigma",
            "contact_n",
            "filter_s",
            "rest_clearance_m",
            "stable_rel",
            "stable_abs_n",
            "joint_limit_tol_rad",
            "dgb_open_m",
            "dgb_squeeze_m",
            "dgb_force_n",
            "dgb_max_penetration_m",
        ):
            check_nonnegative(name, getattr(self, name))
        check_positive("safety", self.safety)
        check_positive("prior_mass_kg", self.prior_mass_kg)
        if self.assumed_mu is not None:
            check_positive("assumed_mu", self.assumed_mu)
        if self.grip_slip_margin is not None and not 0 < self.grip_slip_margin <= 1:
            raise ValueError(f"grip_slip_margin must lie in (0, 1], got {self.grip_slip_margin!r}")
        if self.friction is not None:
            check_positive("friction", self.friction)
        check_choice("nominal_mass_source", self.nominal_mass_source, ("given", "estimated"))
        if self.nominal_mass_kg is not None:
            check_positive("nominal_mass_kg", self.nominal_mass_kg)
        check_choice("pregrasp", self.pregrasp, ("planned", "normals", "open"))
        check_choice("fallback_forces", self.fallback_forces, ("equal", "balanced", "planner_mu"))
        check_choice("protocol", self.protocol, PROTOCOLS)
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

    @classmethod
    def dexgraspbench(cls, **overrides) -> TrialSettings:
        """The ``"dexgraspbench"`` protocol with DexGraspBench's judge's object and simulation:
        0.1 kg, friction 0.6 with their condim-4 torsional friction 0.02
        (``SceneOptions.object_torsional_friction``; our own trials keep 0.005), placed exactly (no
        pose or friction perturbation; the judge has none), their 4 ms step with the joint targets
        set every step, and their Allegro's servos at kp 5 N m/rad (``SceneOptions.servo_kp``; our
        own model's are the published 24)."""
        d = {
            "protocol": "dexgraspbench",
            "mass_kg": 0.1,
            "friction": DGB_FRICTION,
            "pose_noise_m": 0.0,
            "yaw_noise_deg": 0.0,
            "friction_rel": 0.0,
            "control_dt": DGB_TIMESTEP_S,
            "scene": SceneOptions(
                object_torsional_friction=DGB_TORSIONAL_FRICTION,
                timestep=DGB_TIMESTEP_S,
                servo_kp=DGB_SERVO_KP,
            ),
        }
        d.update(overrides)
        return cls(**d)

    def robot_mass(self) -> tuple[float, float, str]:
        """``(mass_kg, relative sigma, source)`` the robot plans its forces with (eq. 28)."""
        if self.nominal_mass_kg is None:
            return float(self.prior_mass_kg), self.estimated_mass_rel_sigma, "prior"
        if self.nominal_mass_source == "estimated":
            return float(self.nominal_mass_kg), self.estimated_mass_rel_sigma, "estimated"
        return float(self.nominal_mass_kg), self.mass_rel_sigma, "given"

    def knowing(self, *, mass_kg: float | None = None, gp=None) -> TrialSettings:
        """These settings with the robot's mass: ``mass_kg`` where the user gave it, else the
        estimate from the GP ``gp`` (:func:`~gpgrasp.execution.knowledge.estimate_mass_kg`), else
        unchanged."""
        from dataclasses import replace

        if mass_kg is not None:
            return replace(
                self, nominal_mass_kg=check_positive("mass_kg", mass_kg), nominal_mass_source="given"
            )
        if gp is not None:
            from .knowledge import estimate_mass_kg

            return replace(self, nominal_mass_kg=estimate_mass_kg(gp), nominal_mass_source="estimated")
        return self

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

    def with_overrides(self, pairs) -> TrialSettings:
        """These settings with ``pairs`` (``"KEY=VALUE"`` strings, e.g. from the command line)
        set: KEY a field of these settings, or ``controller.FIELD`` / ``scene.FIELD``; VALUE read
        as JSON (``0.9``, ``true``, ``null``, ``[0.01, 1]``), else as a string (``contact``).
        Unknown keys and values the fields refuse raise a ``ValueError`` naming them."""
        import json

        d = self.to_dict()
        for pair in pairs:
            key, sep, raw = str(pair).partition("=")
            key = key.strip()
            if not sep or not key:
                raise ValueError(f"a setting must read KEY=VALUE, got {pair!r}")
            try:
                value = json.loads(raw)
            except json.JSONDecodeError:
                value = raw.strip()
            section, _, name = key.rpartition(".")
            target = {"": d, "controller": d["controller"], "scene": d["scene"]}.get(section)
            if target is None or name not in target or name == "isotropic_gain":
                known = sorted(k for k in d if k not in ("controller", "scene"))
                known += [f"controller.{k}" for k in d["controller"] if k != "isotropic_gain"]
                known += [f"scene.{k}" for k in d["scene"]]
                raise ValueError(f"unknown trial setting {key!r}; known: {', '.join(known)}")
            if isinstance(target[name], dict):
                raise ValueError(f"set the fields of {key!r} one by one ({key}.FIELD=VALUE)")
            target[name] = tuple(value) if isinstance(value, list) else value
        return TrialSettings.from_dict(d)

"""Hand-aware grasp synthesis on the GP: seeds, solves, the stage-3 tests, the records.

:func:`synthesize_grasps` is the entry point::

    from gpgrasp.synthesis import SynthesisOptions, synthesize_grasps
    result = synthesize_grasps(gp, "barrett", table_z_obj=0.0, options=SynthesisOptions(seeds=16))
    result.grasps        # GraspConfigurations records, as stage 3 writes them (CONFIGS.json)

Per seed (a palm pose and joints, object frame): the NLP of :mod:`gpgrasp.synthesis.problem` is
driven to feasibility from it, and the result is kept only when it passes the tests stage 3
applies (:class:`~gpgrasp.ik.collision.HandClearance` on the GP's signed-distance grid and the
table, ``Hand.self_collision``), every contact pad lies within ``max_pad_distance_m`` of the GP
surface (first-order distance ``|f_d| / |f_w|``) and the pads' contacts are in frictional form
closure on the GP's normals (the LP of :func:`~gpgrasp.planning.wrenches.form_closure`). Seeds
come from stage 3's configurations (``seeds=``, e.g. :func:`~gpgrasp.synthesis.seeds.stage3_seeds`:
the planned contact grasps configured by :func:`gpgrasp.ik.configure_in_groups`) and from palm
poses approaching the seen side, fingers closed onto the GP and screened before any solve
(:func:`~gpgrasp.synthesis.seeds.closing_seeds`).

The robot knows only the GP: nothing here reads a true mesh.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from .._validation import check_int, check_nonnegative, check_positive

__all__ = ["RANKINGS", "SynthesisOptions", "SynthesisResult", "synthesize_grasps"]

#: How the kept configurations are ordered (:attr:`SynthesisOptions.rank`): ``"hold"`` by the
#: largest normal force eq. (28) asks of a pad to hold the object's weight as the robot knows it
#: (the GP's volume times the density prior, the GP's centre; at ``hold_mu``, else at the
#: planner's ``mu``, within the fingers' force limits, as a trial asks it: ``_hold_forces``;
#: grasps that cannot hold it so last), then by pad alignment; ``"alignment"`` by pad alignment (as stage 3
#: ranks), then by the closure margin; ``"centre"`` by eq. (14)'s Q, the distance of the pads'
#: centroid from the GP's centre (the contact planner's objective), smallest first;
#: ``"variance"`` by the pads' summed GP variance, smallest first (the pipeline's "confident"
#: order of planned grasps); ``"held_variance"`` the grasps eq. (28) can hold so first (the
#: controller then has its distribution, not the friction-only fallback), each group by summed
#: variance.
RANKINGS = ("hold", "alignment", "centre", "variance", "held_variance")


@dataclass(frozen=True)
class SynthesisOptions:
    """Settings of :func:`synthesize_grasps` (metres, degrees).

    ``seeds`` sampled palm poses (besides the given ones); ``max_nfev`` evaluations per solve;
    ``mu``, ``cone_edges``, ``phi_min`` the friction cones and the closure margin of eq. (13)
    (``phi_min`` default ``0.1 / (k m)``, as the planner); ``s_thresh`` the variance bound of
    eq. (12); ``max_pad_angle_deg`` the pad normal against the GP normal (default the friction
    cone, atan(0.8)); ``d_min_m`` the least distance between two contacts; ``link_spacing_m`` /
    ``pad_link_spacing_m`` the points on the links / on the contact fingers' pad links;
    ``clearance_m`` / ``pad_link_clearance_m`` their least signed distance, each link's points
    through a soft minimum of temperature ``softmin_m`` / ``pad_softmin_m``
    (``face_clearance_m`` the rest of a contact finger's flat face, ``HandSurface.on_face``, with
    the pads' temperature); ``table_margin_m``
    above the table; ``max_normal_std_deg`` the cap on the normal's angular uncertainty (branch
    ``normals``; used once the GPIS provides it); ``pose_bound_n`` bounds the palm position in
    the GP's normalized frame; ``max_pad_distance_m`` the acceptance test of a pad;
    ``max_configurations`` the kept configurations; ``screen_depth_m`` drops a sampled seed whose
    closed hand still enters the object or the table deeper than this, a pad is more than
    ``screen_angle_deg`` off the surface normal or its variance is above ``screen_variance``
    (the screen of :mod:`~gpgrasp.synthesis.seeds`, each approach closed with ``closing_tries``
    random rolls and preshapes) before it is solved; ``aligned_tries`` (on by default since
    2026-12-21) adds two closings per approach, from the hand's home preshape with the axis
    its pads close across along the seen surface's narrowest extent
    (:func:`~gpgrasp.synthesis.seeds.aligned_rolls`): the Barrett closes round a cylinder only
    with fingers 1 and 2 side by side (spread 0, never drawn from the central 60 % of its range)
    and its palm's y within about 20 degrees of across the axis. ``far_side`` (0, the default)
    adds, for that share of the sampled approach points, the far side's point of the line
    through the object along the point's inward normal
    (:func:`~gpgrasp.synthesis.seeds.far_side_point`): the palm behind the seen side, the
    pads closing round onto it. Both measured on the tuning set (the built-in objects' partial
    views, ``bench_synthesis.py --seeds 12 --starts 64 --execute 5 --grasps 3``, seeds 0 and 1
    for the Barrett, 0, 1, 3 and 4 for the Allegro; the Barrett's contact point then 40 mm along
    its distal link): the Barrett's syntheses started 20, 29 with the aligned tries and 45 with
    far side 0.5 too, realizable 3, 7 and 13, passed 2, 3 and 8, lifted 6 of 10, 11 of 15 and
    31 of 35 trials; the Allegro lifted 175 of 295 trials with the aligned tries (as without)
    and 171 with far side 0.5. far side 0.5 is not the default: with it the re-grasp after a
    deliberate miss (``tests/experiments/test_regrasp.py``) lifted in 1 of 3 seeds against 2
    of 3, a re-plan from the far side missing again.
    ``retry_back_m`` (0.02, the default since 2026-12-25; 0: off): a solve that ends where
    the hand cannot be (a link in the GP's shape, the table or itself, or a pad more than
    ``max_pad_distance_m`` off the surface: a local minimum of the projected Levenberg-Marquardt)
    is solved once more from where it ended, the palm backed off that far along its approach
    axis and every joint but the preshape opened ``retry_open`` of the way to its lower limit,
    with ``retry_nfev`` evaluations (None: ``max_nfev``); the retry is kept where it passes and
    the first did not, or reaches the surface collision-free where the first did not
    (``attempts[i]["retried"]``; its seconds and evaluations count both solves).
    ``joint_margin_rad`` (0, the default) narrows the solve's bounds of the joints the execution
    closes each contact finger with (its exclusive joints: not the Barrett's spread) by that much
    on either side (:meth:`~gpgrasp.synthesis.problem.HandGraspNLP.joint_bounds`): a finger
    planned on a limit cannot move its tip the way that joint gave.
    ``plan_approach`` plans each kept configuration's
    pre-grasp on the GP (as stage 3 does; the execution approaches along it); ``solve_closure``
    carries eq. (13) with its cone weights phi into the solve (off: the solve reaches the
    surface, the cones and the clearances, and the closure LP judges the result);
    ``self_margin_m`` keeps the hand's own links this far apart in the solve (None: no
    self-contact rows); ``quality_nfev`` evaluations, once feasible, move the pads' centroid
    toward the GP's centre (eq. 14) while every constraint stays met (0, the default: feasibility
    only; 20 moved the median Q by under 0.1 mm on the cylinder and cost 56 ms, the constraints
    being active at the feasible point). ``rank`` orders the kept configurations (see
    :data:`RANKINGS`; ``hold_mu`` the friction of the ``"hold"`` ranking). ``closure_mu`` (None:
    ``mu``) asks a passing solve to be in closure at that friction too, e.g. the 0.5 the trials
    assume (``TrialSettings.assumed_mu``); ``normal_margin_sigmas`` asks it to be in closure with
    each pad's cone narrowed by that many standard deviations of its GP normal
    (:func:`~gpgrasp.planning.wrenches.narrowed_mu`; 0, the default: the GP's normals trusted. The
    GP's normal std at the pads is 40-50 degrees on the cylinder's partial view, and even 0.25
    sigma left 6 of 10 built-in views, seeds 0 and 1, without a passing synthesis).
    ``normal_margin_deg`` (3, the default; 0: the paper's cones) builds eq. (13)'s cones in the
    solve and its closure test with :attr:`solve_mu`, the narrowed cone of the planner's
    ``--normal-margin`` (:func:`~gpgrasp.planning.wrenches.narrowed_mu`): closure then holds for
    every true normal within that angle of the GP's, at the same pad-angle cap
    (``max_pad_angle_deg``, from ``mu``). ``rolling_pads`` puts each contact at the point of its
    rounded pad (the sphere of ``pad_radius_m``) that touches the GP surface, the pad's tilt on
    the surface within ``max_pad_angle_deg``, and slides a flat pad's (``FingerSpec.pad_shape``)
    over its face, the face tangent to the surface (two variables per pad,
    :meth:`~gpgrasp.synthesis.kinematics.HandExpressions.rolling_pads`): on a rounded pad the
    contact the execution's rolling x_c reports at the configured joints; a passing solve's pad
    tilt is checked against the cap plus the tangency's tolerance (off: the pad's nominal
    point on the surface, the sphere entering it by ``r (1 - cos tilt)`` and the controllers' x_c
    ``2 r sin(tilt / 2)`` beside it).
    ``max_normal_spread_deg`` (40, the default; None: off) rejects a solve where the GP's normal
    turns by more than that within ``normal_spread_m`` of a pad
    (:meth:`~gpgrasp.shape.gpis.GPIS.normal_spread`; 5 mm, the object-pose error of the trials):
    the finger lands within that error of its planned point, and near an edge the GP rounds off
    (or a spurious fold of the GP) the normal it meets there is not the one planned. Narrowing
    each pad's cone by that turn instead left 10 % and 4.5 % of the syntheses passing on the
    tuning set's seeds 0 and 1 (the GP's normal turns 8-10 degrees within 5 mm even on the
    cylinder's sides, and three pads seldom stay in closure at the mu 0.5 that leaves). The cap
    applies to rounded pads only (``FingerSpec.pad_shape`` ``"sphere"``, the Allegro's): a flat
    pad (the Barrett's) meets a convex surface with its own face's normal wherever on the face it
    lands, so the surface's turn under it moves the contact point, not the normal. Measured on
    the Barrett's tuning seeds 0 and 1 (``--hands barrett --workers 1``, copy of ``src`` at
    e302884 with the cap off): passing syntheses 10 -> 20 of 58 started, trials lifted 23 of 40
    -> 49 of 80 (the sphere 30 of 30); on evaluation seed 2 (the shared meshes too) the same 10
    grasps passed and lifted the same 75 of 100.
    """

    seeds: int = 16
    max_nfev: int = 40
    mu: float = 0.8
    cone_edges: int = 8
    phi_min: float | None = None
    s_thresh: float = 0.03
    max_pad_angle_deg: float | None = None
    # chosen on the tuning set (built-in objects' partial views, seeds 0 and 1, Allegro, 3 grasps x
    # 5 trials, 2026-12-21): at 0.02 the index and middle pads (24 mm wide) sat 2 mm apart, rubbed
    # and pushed each other while closing (20 of the cylinder's 30 seed-0 trials ended with the two
    # distal links touching and the index's touch sensor reading the middle finger); lifted 46,
    # 58, 70 and 73 (of 145) of 150 trials at 0.02, 0.035, 0.045 and 0.055, with 96.5, 97.3, 96.4
    # and 95.4 % in closure on the true mesh and 72, 72, 71 and 69 % of the syntheses passing.
    # 0.035, not 0.045: the 12 trials between them are within the trials' spread, and at 0.045 the
    # re-grasp loop's test (a cylinder of radius 35 mm, index and middle 45 mm apart) re-planned
    # grasps that lifted in 1 of 3 seeds against 2 of 3: a wide spread costs small objects
    d_min_m: float = 0.035
    link_spacing_m: float = 0.015
    pad_link_spacing_m: float = 0.004
    clearance_m: float = 0.003
    pad_link_clearance_m: float = -0.0005
    # the rest of a contact finger's flat face (HandSurface.on_face): 0.5 mm inside the 2 mm the
    # stage-3 test allows it (ik.collision.CLEARANCE_FACE_DEPTH_M), as pad_link_clearance_m is
    # inside its 1 mm tolerance
    face_clearance_m: float = -0.0015
    softmin_m: float = 0.002
    pad_softmin_m: float = 0.0005
    table_margin_m: float = 0.003
    max_normal_std_deg: float | None = None
    pose_bound_n: float = 3.0
    max_pad_distance_m: float = 0.002
    max_configurations: int = 3
    screen_depth_m: float = 0.01
    screen_angle_deg: float = 60.0
    screen_variance: float | None = 0.06
    closing_tries: int = 8
    aligned_tries: bool = True
    far_side: float = 0.0
    plan_approach: bool = True
    quality_nfev: int = 0
    solve_closure: bool = True
    self_margin_m: float | None = 0.002
    # the kept configurations' order (RANKINGS): chosen on the tuning set (the built-in objects'
    # partial views, seeds 0, 1, 3 and 4, Allegro, 5 trials x 3 grasps, 2026-12-21):
    # "held_variance" (eq. 28 as the trial asks it, _hold_forces) lifted 158 of 300 trials
    # against 150 with "variance" unguarded, 163 against 125 with guarded closing (the trials'
    # default since);
    # earlier (10 trials x 3 grasps) 111 of 300 with "variance", 102 "centre", 97 "alignment"
    rank: str = "held_variance"
    hold_mu: float = 0.5
    normal_margin_sigmas: float = 0.0
    closure_mu: float | None = None
    # chosen on the tuning set (built-in objects' partial views, seeds 0 and 1, Allegro at kp 24,
    # 2026-12-21): 3 degrees put 108 of 113 passing grasps in closure on the true mesh's normals
    # (95.6 %) against 100 of 112 without (1.5: 105 of 114), at the same pass rate, and lifted
    # 58 of 150 trials (3 grasps x 5) against 59 (1.5: 64); at kp 2 1.5 lifted 22 of 150 against 31
    normal_margin_deg: float = 3.0
    # off by default: on the tuning set (built-in objects, seeds 0 and 1, Allegro, 3 grasps x 5
    # trials per view) 28 of 150 trials lifted with it against 31 of 150 with the pads' points,
    # 36 against 41 with the fingers' force limits, 57 against 59 with the Allegro's servos at
    # kp 24; the Barrett passed 1 of 21 against 3
    rolling_pads: bool = False
    # chosen on the tuning set (built-in objects' partial views, seeds 0, 1, 3 and 4, Allegro, 3
    # grasps x 5 trials, 2026-12-21): lifted 175 of 295 trials at 40 degrees, 170 of 295 at 30,
    # 163 of 300 off; the box 35 of 55 at 30 and 40 against 22 of 60 (its pads on the edges the GP rounds
    # off, where the GP's normal is 50-70 degrees off the true one, held in closure on the GP and
    # dropped). Of the 308 started syntheses 59.7 %, 56.2 % and 70.1 % passed, 98.9 %, 100 % and
    # 96.3 % of those in closure on the true mesh's normals
    max_normal_spread_deg: float | None = 40.0
    normal_spread_m: float = 0.005
    # measured on the tuning set (built-in objects' partial views, seeds 0 and 1, both hands, 3
    # grasps x 5 trials: bench_synthesis.py --seeds 12 --starts 64 --execute 5 --grasps 3
    # --workers 1 --seed 0|1 --objects cylinder jug spray_bottle sphere box, 2026-12-25): off,
    # 2 cm with the first solve's 40 evaluations, 2 cm with 20: realizable Allegro 120, 137, 133
    # of 171 and Barrett 35, 44, 42 of 59; in closure on the true mesh Allegro 89 of 91, 90 of 95,
    # 90 of 92 and Barrett 18 of 20, 20 of 24, 19 of 23; lifted 149 of 225, 148 of 230, 151 of
    # 230 trials; median CPU per synthesis 141 / 144, 190 / 152, 159 / 141 ms (seeds 0 / 1, two
    # runs side by side). Of the failed first solves, 12 of 43 (the Barrett's) left a link in
    # the GP's shape with every pad on it, 22 both, 9 a pad off it only. Off by default all the
    # same: on the evaluation (seed 2, every built-in and shared object, 10 trials per grasp) 2 cm
    # with 20 made Allegro 118 of 128 realizable against 106 and Barrett 30 of 50 against 29 and
    # lifted the same trials, but the median CPU per synthesis rose from 112 to 156 ms, over
    # issue 12's 150 (on the tuning seed 0, 159 against 141). With 10 evaluations, on the tuning
    # set afterwards: realizable Allegro 126 and Barrett 37, closure 89 of 91 and 18 of 21, lifted
    # 149 of 225, median CPU 142 / 124 ms: the default since (more syntheses the hand can make,
    # nothing else changed, no median time). On the evaluation then: realizable Allegro 110 of 128
    # against 106 and Barrett 29 of 50 as off, the same trials lifted, median CPU 125 against
    # 112 ms; the touch benchmark's evaluation 91 of 170 after re-grasps against 89 (single
    # shot 53 against 57: the Allegro's jug planned another first grasp)
    retry_back_m: float = 0.02
    retry_open: float = 0.3
    retry_nfev: int | None = 10
    # off by default: on the tuning set (the same command, both hands, 2026-12-25) 0.1 rad lifted
    # 70 of 125 Allegro trials against 90 of 135 off (passed 79 of 171 syntheses against 91; the
    # jug 5 of 20 against 24 of 30, the box 14 of 15 against 8 of 15 on seed 1, the sphere 20 of
    # 30 against 19), "joint limit" 6 trials against 5; the Barrett's grasps were the same
    joint_margin_rad: float = 0.0
    ipopt: dict | None = None

    def __post_init__(self):
        check_int("seeds", self.seeds, minimum=0)
        check_int("max_nfev", self.max_nfev, minimum=1)
        check_int("cone_edges", self.cone_edges, minimum=3)
        check_int("max_configurations", self.max_configurations, minimum=1)
        check_int("closing_tries", self.closing_tries, minimum=1)
        check_int("quality_nfev", self.quality_nfev, minimum=0)
        for name in (
            "mu",
            "s_thresh",
            "d_min_m",
            "link_spacing_m",
            "pad_link_spacing_m",
            "softmin_m",
            "pad_softmin_m",
            "pose_bound_n",
            "max_pad_distance_m",
            "screen_depth_m",
            "screen_angle_deg",
        ):
            check_positive(name, getattr(self, name))
        check_positive("hold_mu", self.hold_mu)
        check_positive("normal_spread_m", self.normal_spread_m)
        check_nonnegative("retry_back_m", self.retry_back_m)
        check_nonnegative("joint_margin_rad", self.joint_margin_rad)
        if self.retry_nfev is not None:
            check_int("retry_nfev", self.retry_nfev, minimum=1)
        if not 0.0 <= check_nonnegative("retry_open", self.retry_open) <= 1.0:
            raise ValueError(f"retry_open must be in [0, 1], got {self.retry_open}")
        if not 0.0 <= check_nonnegative("far_side", self.far_side) <= 1.0:
            raise ValueError(f"far_side must be in [0, 1], got {self.far_side}")
        if not isinstance(self.aligned_tries, bool):
            raise ValueError(f"aligned_tries must be True or False, got {self.aligned_tries!r}")
        if self.max_normal_spread_deg is not None and not 0.0 < self.max_normal_spread_deg <= 180.0:
            raise ValueError(f"max_normal_spread_deg must be in (0, 180], got {self.max_normal_spread_deg}")
        if self.closure_mu is not None:
            check_positive("closure_mu", self.closure_mu)
        if not (math.isfinite(self.normal_margin_sigmas) and self.normal_margin_sigmas >= 0.0):
            raise ValueError(f"normal_margin_sigmas must be >= 0, got {self.normal_margin_sigmas}")
        from ..planning.planner import check_normal_margin_deg

        check_normal_margin_deg(self.normal_margin_deg, self.mu, self.cone_edges)
        if self.rank not in RANKINGS:
            raise ValueError(f"rank must be one of {', '.join(RANKINGS)}, got {self.rank!r}")
        if self.max_pad_angle_deg is not None and not 0.0 < self.max_pad_angle_deg < 90.0:
            raise ValueError(f"max_pad_angle_deg must be in (0, 90), got {self.max_pad_angle_deg}")

    @property
    def pad_angle_deg(self) -> float:
        """The largest pad-normal angle to the GP normal: ``max_pad_angle_deg``, else the friction
        cone's half-angle atan(mu)."""
        if self.max_pad_angle_deg is not None:
            return float(self.max_pad_angle_deg)
        return math.degrees(math.atan(self.mu))

    @property
    def solve_mu(self) -> float:
        """The friction of eq. (13)'s cones in the solve and its closure test: ``mu``, or with
        ``normal_margin_deg`` the narrowed cone robust to that much error of every contact normal
        (:func:`~gpgrasp.planning.wrenches.narrowed_mu`)."""
        if self.normal_margin_deg == 0:
            return float(self.mu)
        from ..planning.wrenches import narrowed_mu

        return float(narrowed_mu(self.mu, math.radians(self.normal_margin_deg), self.cone_edges))

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True, eq=False)
class SynthesisResult:
    """What :func:`synthesize_grasps` found: ``grasps`` (GraspConfigurations, one per kept
    configuration, best first), ``attempts`` (one dict per started solve), ``reason`` when none
    was kept, ``seconds`` in all."""

    grasps: tuple
    attempts: tuple
    seconds: float
    reason: str | None = None
    options: dict = field(default_factory=dict)

    @property
    def started(self) -> int:
        return len(self.attempts)

    def summary(self) -> dict:
        secs = [a["seconds"] for a in self.attempts]
        cpu = [a["cpu_seconds"] for a in self.attempts]
        return {
            "started": self.started,
            "kept": len(self.grasps),
            "passed": int(sum(a["passed"] for a in self.attempts)),
            "seconds": self.seconds,
            "seconds_per_synthesis_median": float(np.median(secs)) if secs else None,
            "cpu_seconds_per_synthesis_median": float(np.median(cpu)) if cpu else None,
            "reason": self.reason,
        }


def _as_hand(hand):
    from ..hands import Hand

    return hand if isinstance(hand, Hand) else Hand.load(hand)


def synthesize_grasps(
    gp,
    hand,
    *,
    table_z_obj: float | None = None,
    seeds=None,
    options: SynthesisOptions | None = None,
    signed_distance=None,
    seed: int = 0,
) -> SynthesisResult:
    """Hand-aware grasps on ``gp`` for ``hand`` (see the module).

    Parameters
    ----------
    gp : GPIS
        The fitted shape model (the only shape the robot knows).
    hand : Hand or str
    table_z_obj : float, optional
        The table's height in the object frame.
    seeds : sequence of HandConfiguration or (hand2obj, joints) pairs, optional
        Starts from stage 3 (tried first), besides ``options.seeds`` sampled ones.
    options : SynthesisOptions
    signed_distance : SignedDistanceGrid, optional
        The GP's grid for the stage-3 collision test (default built from ``gp``).
    seed : int
        Seed of the sampled seeds.
    """
    from threadpoolctl import threadpool_limits

    from ..ik.collision import HandClearance, SignedDistanceGrid
    from .seeds import closing_seeds, preshape_joints

    t_all = time.perf_counter()
    gp.check_fitted()
    hand = _as_hand(hand)
    opt = options or SynthesisOptions()
    if not isinstance(opt, SynthesisOptions):
        raise ValueError(f"options must be a SynthesisOptions, got {type(opt).__name__}")
    fingers = tuple(hand.contact_fingers)
    _check_size(gp, hand, fingers)
    starts = [_as_seed(s) for s in (seeds or ())]
    sd = signed_distance if signed_distance is not None else SignedDistanceGrid.from_gp(gp)
    rng = np.random.default_rng(int(seed))
    T, Q, _ = closing_seeds(
        gp, hand, opt.seeds, rng, sd, fingers=fingers, table_z_obj=table_z_obj, options=opt
    )
    n_stage3 = len(starts)
    starts += list(zip(T, Q, strict=True))
    if not starts:
        return SynthesisResult(
            (),
            (),
            time.perf_counter() - t_all,
            f"no seed: no stage-3 seed was given and none of {opt.seeds} sampled approaches closed onto "
            f"the GP surface within {1e3 * opt.screen_depth_m:.0f} mm of clearance",
            opt.to_dict(),
        )
    checker = HandClearance(hand, sd, table_z_obj)
    nlp = _nlp_for(gp, hand, fingers, opt, table_z_obj)
    attempts, kept = [], []
    keep = preshape_joints(hand) if opt.retry_back_m > 0 else None  # the retry's unopened joints
    with threadpool_limits(1, user_api="blas"):
        for si, (T0, q0) in enumerate(starts):
            x0, par = nlp.seed_vector(T0, q0)
            c0 = time.thread_time()
            x, secs, nfev, viol = nlp.solve(x0, par, opt.max_nfev)
            rec = _judge(gp, hand, nlp, checker, fingers, x, par, opt)
            retried = opt.retry_back_m > 0 and not _reached(rec, opt)
            if retried:  # a local minimum short of the surface or in it: once more, backed off
                x1 = nlp.backed_off(x, par, opt.retry_back_m, opt.retry_open, keep)
                x1, secs1, nfev1, viol1 = nlp.solve(x1, par, opt.retry_nfev or opt.max_nfev)
                rec1 = _judge(gp, hand, nlp, checker, fingers, x1, par, opt)
                secs, nfev = secs + secs1, nfev + nfev1
                if _better(rec1, rec, opt):
                    rec, viol = rec1, viol1
            cpu = time.thread_time() - c0
            rec.update(
                seed=si,
                seed_kind="stage3" if si < n_stage3 else "sampled",
                seconds=secs,
                cpu_seconds=cpu,
                evaluations=nfev,
                violation=viol,
                retried=retried,
            )
            attempts.append({k: v for k, v in rec.items() if k not in ("config", "grasp")})
            if rec["passed"]:
                kept.append(rec)
    kept = _ranked(gp, hand, kept, opt)[: opt.max_configurations]
    if opt.plan_approach:
        kept = _with_approaches(hand, kept, sd, table_z_obj)
    grasps = tuple(_record(i, r, gp) for i, r in enumerate(kept))
    reason = None if grasps else _reason(attempts)
    return SynthesisResult(grasps, tuple(attempts), time.perf_counter() - t_all, reason, opt.to_dict())


#: Built NLPs by hand, fingers, options, table and the GP's normalization (:func:`_nlp_for`).
_NLP_CACHE: dict = {}
_NLP_CACHE_SIZE = 4
#: SynthesisOptions fields the NLP does not read (seeds, acceptance, ranking, screening)
_NOT_IN_NLP = frozenset(
    {
        "seeds",
        "max_configurations",
        "plan_approach",
        "rank",
        "hold_mu",
        "closure_mu",
        "max_normal_spread_deg",
        "normal_spread_m",
        "normal_margin_sigmas",
        "screen_depth_m",
        "screen_angle_deg",
        "screen_variance",
        "closing_tries",
        "aligned_tries",
        "far_side",
        "max_nfev",
        "quality_nfev",
        "retry_back_m",
        "retry_open",
        "retry_nfev",
    }
)


def _nlp_for(gp, hand, fingers, opt: SynthesisOptions, table_z_obj):
    """The synthesis NLP on ``gp``: its CasADi kinematics and constraints depend on the hand,
    the options, the table and the GP's normalization only (the GP's posterior enters through
    numerical terms at every evaluation), so one built for the same of those is reused with
    ``gp`` in place (about 0.35 s saved on each re-plan after a touch update, which keeps the
    normalization)."""
    import copy

    from .problem import HandGraspNLP

    key = (
        id(hand),
        tuple(fingers),
        repr({k: v for k, v in opt.to_dict().items() if k not in _NOT_IN_NLP}),
        None if table_z_obj is None else float(table_z_obj),
        tuple(np.asarray(gp.center_, dtype=np.float64).round(12)),
        round(float(gp.scale_), 12),
    )
    hit = _NLP_CACHE.get(key)
    if hit is None or hit[0] is not hand:
        nlp = HandGraspNLP(gp, hand, fingers, opt, table_z_obj, closure=opt.solve_closure)
        if len(_NLP_CACHE) >= _NLP_CACHE_SIZE:
            _NLP_CACHE.pop(next(iter(_NLP_CACHE)))
        _NLP_CACHE[key] = (hand, nlp)
        return nlp
    nlp = copy.copy(hit[1])
    nlp.gp, nlp.opt, nlp.evaluations = gp, opt, 0  # the fields read while solving are opt's
    return nlp


def _as_seed(s):
    if hasattr(s, "hand2obj") and hasattr(s, "joints"):
        return np.asarray(s.hand2obj, dtype=np.float64), np.asarray(s.joints, dtype=np.float64)
    T, q = s
    return np.asarray(T, dtype=np.float64), np.asarray(q, dtype=np.float64)


def _check_size(gp, hand, fingers) -> None:
    """A clear error when the object is too large for the hand: the seen surface's extent
    across (its smallest principal width) beyond twice the pads' greatest reach from the palm."""
    P = gp.surface_points_m
    widths = np.ptp((P - P.mean(0)) @ np.linalg.svd(P - P.mean(0), full_matrices=False)[2].T, axis=0)
    rng = np.random.default_rng(0)
    lo, hi = hand.joint_limits[:, 0], hand.joint_limits[:, 1]
    tips = hand.fk(lo + (hi - lo) * rng.random((512, hand.dof)), fingers)[0]
    span = float(np.max(np.linalg.norm(tips[:, :, None] - tips[:, None, :], axis=-1)))
    if widths.min() > span:
        raise ValueError(
            f"the object is too large for the {hand.name} hand: its seen surface is at least "
            f"{widths.min():.3f} m across, the pads of {list(fingers)} span at most {span:.3f} m"
        )


def _judge(gp, hand, nlp, checker, fingers, x, par, opt) -> dict:
    """The stage-3 tests and the synthesis figures of one solve."""
    from ..planning.wrenches import (
        contact_centre_distance,
        form_closure,
        max_margin,
        narrowed_mu,
        primitive_wrenches,
    )
    from .problem import ROLLING_TANGENCY_DEG

    lo, hi = hand.joint_limits[:, 0], hand.joint_limits[:, 1]
    joints = np.clip(x[6 : 6 + hand.dof], lo, hi)
    hand2obj = nlp.pose(x, par)
    pads_n = nlp.kinematics(x, par)[0]
    pads_m = gp.to_metric(pads_n)
    pr = gp.predict(pads_m, w_cov=True)
    dist = np.abs(pr.d) / np.maximum(np.linalg.norm(pr.w, axis=1), 1e-12) * gp.scale_
    normals = pr.w / np.maximum(np.linalg.norm(pr.w, axis=1, keepdims=True), 1e-12)
    other, pad, table = checker.depth(joints, hand2obj, fingers)
    collides = bool(other > checker.tolerance_m or pad > checker.pad_depth_m or table > checker.tolerance_m)
    selfc = bool(hand.self_collision(joints)[0])
    ct = form_closure(primitive_wrenches(pads_n, normals, opt.solve_mu, opt.cone_edges))
    robust = ct.closure
    if ct.closure and opt.closure_mu is not None:  # in closure at the friction the robot assumes too
        robust = form_closure(primitive_wrenches(pads_n, normals, opt.closure_mu, opt.cone_edges)).closure
    if robust and opt.normal_margin_sigmas > 0:  # cones narrowed by the normals' uncertainty
        margin = np.minimum(
            opt.normal_margin_sigmas * pr.normal_std, 0.95 * max_margin(opt.mu, opt.cone_edges)
        )
        mu_eff = narrowed_mu(opt.mu, margin, opt.cone_edges)
        robust = form_closure(primitive_wrenches(pads_n, normals, mu_eff, opt.cone_edges)).closure
    spread, turned = None, False
    if opt.max_normal_spread_deg is not None:  # the normal may turn this much where the pad lands
        spread = np.degrees(gp.normal_spread(pads_m, opt.normal_spread_m))
        turned = bool(np.any(spread[_rounded_pads(hand, fingers)] > opt.max_normal_spread_deg))
    _, U = hand.fk(joints, fingers)
    cos = -np.einsum("ij,kj,ki->k", hand2obj[:3, :3], U[0], normals)
    ang = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    passed = bool(
        not collides
        and not selfc
        and dist.max() <= opt.max_pad_distance_m
        and ct.closure
        and robust
        and pr.cov.max() <= opt.s_thresh * 1.05
        and not turned
        and (not opt.rolling_pads or ang.max() <= opt.pad_angle_deg + ROLLING_TANGENCY_DEG)
    )
    return {
        "passed": passed,
        "collision": collides,
        "self_collision": selfc,
        "depth_m": max(other, table),
        "pad_distance_m": dist.tolist(),
        "pad_angle_deg": ang.tolist(),
        "variances": pr.cov.tolist(),
        "closure": bool(ct.closure),
        "robust_closure": bool(robust),
        "normal_std_deg": np.degrees(pr.normal_std).tolist(),
        "normal_spread_deg": None if spread is None else spread.tolist(),
        "closure_margin": float(ct.margin),
        "Q_cm": 100.0 * contact_centre_distance(pads_n) * gp.scale_,
        "joints": joints,
        "hand2obj": hand2obj,
        "contacts_m": pads_m,
        "contacts_n": pads_n,
        "normals": normals,
        "phi": (
            x[nlp.nm :].reshape(len(fingers), -1)
            if nlp.closure
            else np.full((len(fingers), opt.cone_edges), 1.0 / (len(fingers) * opt.cone_edges))
        ),
        "fingers": fingers,
        "hand": hand.name,
        "mu": opt.mu,
        "s_thresh": opt.s_thresh,
    }


def _rounded_pads(hand, fingers) -> np.ndarray:
    """(k,) bool: which of ``fingers`` touch with a rounded pad (``FingerSpec.pad_shape``
    ``"sphere"``), whose contact normal is the surface's where the pad lands; a flat pad meets a
    convex surface with its face's normal wherever on the face it lands."""
    return np.array([hand.spec.finger(f).pad_shape == "sphere" for f in fingers], dtype=bool)


def _ranked(gp, hand, kept: list, opt: SynthesisOptions) -> list:
    """``kept`` in the order of :data:`RANKINGS` ``opt.rank``; with ``"hold"`` or
    ``"held_variance"`` each record gains ``hold_force_n`` and ``hold_mu`` (:func:`_hold_forces`)."""

    def alignment(r):
        return float(np.sum(1.0 - np.cos(np.radians(r["pad_angle_deg"]))))

    if opt.rank in ("hold", "held_variance"):
        _hold_forces(gp, hand, kept, opt)
    keys = {
        "hold": lambda r: (r["hold_force_n"], alignment(r)),
        "variance": lambda r: (float(np.sum(r["variances"])), alignment(r)),
        "held_variance": lambda r: (
            not np.isfinite(r["hold_force_n"]),
            float(np.sum(r["variances"])),
            alignment(r),
        ),
        "centre": lambda r: (r["Q_cm"], alignment(r)),
        "alignment": lambda r: (alignment(r), -r["closure_margin"]),
    }
    return sorted(kept, key=keys[opt.rank])


def _hold_forces(gp, hand, kept: list, opt: SynthesisOptions) -> None:
    """Each record's ``hold_force_n`` and ``hold_mu``: the distribution of eq. (28) that a trial's
    robot would ask (:func:`~gpgrasp.execution.knowledge.held_distribution`, the trials'
    defaults): the weight it assumes (the GP's volume times the density prior, its relative
    uncertainty, else the trials' prior) about the GP's centre, at ``opt.hold_mu`` (the friction
    the trials assume) and, where that finds none within the fingers' force limits at the
    record's joints (:meth:`~gpgrasp.hands.Hand.contact_force_limits`), at the planner's
    ``opt.mu`` (the trials' ``fallback_forces="planner_mu"``); ``hold_force_n`` is that
    distribution's largest pad force, inf (``hold_mu`` None) where neither holds: the trial then
    falls back on the friction-only equal split, which pushes a one-sided grasp out of the hand."""
    from ..execution.knowledge import held_distribution
    from ..execution.settings import TrialSettings

    if not kept:
        return
    settings = TrialSettings(assumed_mu=opt.hold_mu)
    try:
        settings = settings.knowing(gp=gp)
    except ValueError:  # a GP surface that encloses nothing: the trials' prior mass
        pass
    for r in kept:
        normals = np.asarray(r["normals"], dtype=np.float64)
        limits = hand.contact_force_limits(r["joints"], r["fingers"], r["hand2obj"], normals)
        f, _ = held_distribution(
            r["contacts_m"], normals, settings, planner_mu=opt.mu, com_m=gp.center_, limits=limits
        )
        r["hold_force_n"], r["hold_mu"] = (math.inf, None) if f is None else (float(np.max(f.f_d)), f.mu)


def _with_approaches(hand, kept, sd, table_z_obj) -> list:
    """Each kept solve with its pre-grasp planned on the GP's grid (stage 3's
    :func:`~gpgrasp.ik.approach.plan_approach`); those with a clear approach first."""
    from ..ik.approach import plan_approach

    for r in kept:
        r["approach"] = plan_approach(
            hand, r["joints"], r["hand2obj"], r["fingers"], r["normals"], sd, table_z_obj
        )
    return sorted(kept, key=lambda r: not r["approach"].clear)


def _record(index: int, r: dict, gp):
    """A GraspConfigurations record (CONFIGS.json) of a kept solve on ``gp``."""
    from ..ik.configuration import HandConfiguration
    from ..ik.configure import GraspConfigurations
    from ..planning.planner import GraspCandidate
    from ..planning.wrenches import epsilon_quality, primitive_wrenches

    W = primitive_wrenches(r["contacts_n"], r["normals"], r["mu"], r["phi"].shape[1])
    g = GraspCandidate(
        contacts_m=r["contacts_m"],
        normals=r["normals"],
        contacts_n=r["contacts_n"],
        variances=np.asarray(r["variances"]),
        Q_cm=r["Q_cm"],
        epsilon=epsilon_quality(W),
        phi=r["phi"],
        s_thresh=r["s_thresh"],
        mu=r["mu"],
        start=int(r["seed"]),
        iterations=int(r["evaluations"]),
        seconds=float(r["seconds"]),
        status="synthesized",
        violation=float(r["violation"]),
        gp_scale_m=float(gp.scale_),
        gp_centre_m=np.asarray(gp.center_, dtype=np.float64).copy(),
    )
    figures = {
        k: r[k]
        for k in (
            "pad_distance_m",
            "closure_margin",
            "seconds",
            "evaluations",
            "violation",
            "seed",
            "seed_kind",
        )
    }
    hold = r.get("hold_force_n")
    figures["hold_force_n"] = None if hold is None or not math.isfinite(hold) else hold
    figures["hold_mu"] = r.get("hold_mu")
    figures["status"] = "passed"
    cfg = HandConfiguration(
        hand=r["hand"],
        joints=np.asarray(r["joints"]),
        hand2obj=np.asarray(r["hand2obj"]),
        fingers=tuple(r["fingers"]),
        likelihood=0.0,
        min_mahalanobis=0.0,
        error_before_m=np.asarray(r["pad_distance_m"]),
        error_after_m=np.asarray(r["pad_distance_m"]),
        collision=False,
        grasp_index=index,
        pad_angle_deg=np.asarray(r["pad_angle_deg"]),
        depth_m=float(r["depth_m"]),
        synthesis=figures,
        approach=r.get("approach"),
    )
    return GraspConfigurations(
        index=index,
        grasp=g,
        feasible=True,
        seconds=float(r["seconds"]),
        configurations=(cfg,),
        assignments=1,
        feasible_assignments=1,
        colliding=0,
        self_colliding=0,
        refined=1,
    )


def _reached(rec: dict, opt: SynthesisOptions) -> bool:
    """Whether a judged solve ended where the hand can be: collision-free (the GP's grid, the
    table, itself) with every pad within ``max_pad_distance_m`` of the GP surface."""
    near = max(rec["pad_distance_m"]) <= opt.max_pad_distance_m
    return bool(not rec["collision"] and not rec["self_collision"] and near)


def _better(new: dict, old: dict, opt: SynthesisOptions) -> bool:
    """Whether the retry's judged solve ``new`` is kept over the first ``old``: it passed where
    the first did not, else it reached the surface collision-free where the first did not."""
    if new["passed"] != old["passed"]:
        return bool(new["passed"])
    return _reached(new, opt) and not _reached(old, opt)


def _reason(attempts) -> str:
    if not attempts:
        return "no synthesis was started"
    n = len(attempts)
    far = sum(max(a["pad_distance_m"]) > 0.002 for a in attempts)
    col = sum(a["collision"] for a in attempts)
    selfc = sum(a["self_collision"] for a in attempts)
    open_ = sum(not (a["closure"] and a.get("robust_closure", True)) for a in attempts)
    return (
        f"none of {n} syntheses passed: {far} left a pad off the GP surface, {col} collided with "
        f"the GP shape or the table, {selfc} self-collided, {open_} were not in form closure "
        "(with cones narrowed by the normals' uncertainty where asked)"
    )

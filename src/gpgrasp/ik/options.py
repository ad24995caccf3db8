"""The settings of stage 3, :func:`~gpgrasp.ik.configure_grasps`: frozen dataclasses with documented defaults.

One place for the stage's defaults, read by the library, the pipeline and the CLI alike:

* :class:`ScreenOptions`: which assignments get candidates, how many are drawn and refined, which
  results are kept, the seed of the draws;
* :class:`~gpgrasp.ik.refine.RefineOptions`: the refinement (method, weights, margins);
* :class:`CollisionOptions`: the object's geometry and the collision test;
* :class:`~gpgrasp.ik.approach.ApproachOptions`: the planned pre-grasp;
* :class:`ConfigureOptions`: the four together, passed whole to :func:`configure_grasps`
  (:meth:`ConfigureOptions.paper` is the paper's stage).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .._validation import check_int, check_nonnegative, check_positive
from .approach import ApproachOptions
from .collision import (
    CLEARANCE_FACE_DEPTH_M,
    CLEARANCE_PAD_DEPTH_M,
    CLEARANCE_SPACING_M,
    CLEARANCE_TABLE_MARGIN_M,
    CLEARANCE_TOLERANCE_M,
    GRID_SPACING_M,
)
from .learning import FEASIBLE_F
from .refine import RefineOptions

__all__ = [
    "DEFAULT_OPTIONS",
    "SELF_MARGIN_M",
    "STAGE_REFINE",
    "CollisionOptions",
    "ConfigureOptions",
    "ScreenOptions",
]

SELF_MARGIN_M = 0.001  # the gap the stage's refinement keeps between the hand's own links
STAGE_REFINE = RefineOptions(self_margin_m=SELF_MARGIN_M)  # the stage's refinement: LM, self-contact kept


@dataclass(frozen=True)
class ScreenOptions:
    """Queries, candidates and the tests a configuration must pass (stage 3, steps 1, 2 and 4).

    Attributes
    ----------
    feasible_f : float
        The feasibility threshold on f_i (eqs. 21-22; the paper's 2): an assignment is feasible
        when some f_i is below it.
    infeasible : {"refine", "skip"}
        What becomes of the assignments that fail that test: ``"skip"`` (the paper's) configures
        only the feasible ones; ``"refine"`` (the default) gives them candidates too, ranked with
        the others by the screening score (planned contacts rarely look like the hand's
        training configurations; each configuration records its f, ``min_mahalanobis``).
    samples : int
        Joint vectors drawn from p(Theta | L, N) per assignment, besides the mean of eq. (23) (64).
    candidates : int
        Most candidates refined per grasp, the best by the screening score first (6: 12 found no
        more on cylinder and jug grasps; the pipeline's and ``gpgrasp ik``'s default).
    max_configurations : int
        Stop refining a grasp once this many collision-free configurations are kept (3).
    max_error_m, max_pad_angle_deg : float or None
        A configuration is kept only if every fingertip is within ``max_error_m`` (5 mm) of its
        contact and every pad within ``max_pad_angle_deg`` (60 degrees) of its contact's inward
        normal (None: no test); the others are counted (``inaccurate``, ``misaligned``).
    rest : tuple of float, optional
        Joints (dof,) of the fingers not in contact before refinement (default: the open hand).
    degenerate : {"raise", "skip"}
        What a grasp whose contacts have no virtual frame (coincident or collinear contacts, as a
        planner can return) gets: a ``ValueError`` naming it, or an empty result with the reason
        in ``degenerate`` (for batches of planned grasps).
    seed : int
        Seed of the draws (grasp ``i`` uses ``numpy.random.default_rng([seed, i])``).
    """

    feasible_f: float = FEASIBLE_F
    infeasible: str = "refine"
    samples: int = 64
    candidates: int = 6
    max_configurations: int = 3
    max_error_m: float | None = 0.005
    max_pad_angle_deg: float | None = 60.0
    rest: tuple[float, ...] | None = None
    degenerate: str = "raise"
    seed: int = 0

    def __post_init__(self):
        if self.infeasible not in ("refine", "skip"):
            raise ValueError(f"infeasible must be 'refine' or 'skip', got {self.infeasible!r}")
        if self.degenerate not in ("raise", "skip"):
            raise ValueError(f"degenerate must be 'raise' or 'skip', got {self.degenerate!r}")
        check_positive("feasible_f", self.feasible_f, allow_inf=True)
        check_int("samples", self.samples, minimum=0)
        check_int("candidates", self.candidates, minimum=1)
        check_int("max_configurations", self.max_configurations, minimum=1)
        if self.max_error_m is not None:
            check_positive("max_error_m", self.max_error_m)
        if self.max_pad_angle_deg is not None:
            check_positive("max_pad_angle_deg", self.max_pad_angle_deg)


@dataclass(frozen=True)
class CollisionOptions:
    """The object as the planner knows it, and the test of the hand against it and the table.

    Attributes
    ----------
    check : bool
        Keep the hand out of the object (refinement) and test it (dropped and counted when it
        enters); without, the object is ignored and ``collision`` flags only the table.
    geometry : {"auto", "gp", "mesh"}
        The GP's signed distance on a grid (``"gp"``), or the signed distance of a surface mesh
        (``"mesh"``: the one given, else the GP's surface mesh); ``"auto"`` takes the GP when
        there is one.
    grid_spacing_m : float
        Spacing of the signed-distance grid (3 mm).
    keep_largest : bool
        Only the largest inside piece of the GP counts, as its surface mesh keeps.
    kappa : float
        Shift of f_d by ``kappa`` GP standard deviations (0: the mean surface; see
        :meth:`~gpgrasp.ik.collision.SignedDistanceGrid.from_gp`).
    spacing_m, tolerance_m, pad_depth_m, face_depth_m : float
        Of the test (:class:`~gpgrasp.ik.collision.HandClearance`): the hand's surface points'
        spacing (4 mm), the depth that still counts as touching (1 mm), the depth the contact
        pads may sink (10 mm), the depth the rest of their flat faces may reach (2 mm).
    table_margin_m : float
        The clearance every hand point keeps above the table in the test (0: touching it is
        allowed).
    keep_colliding : bool
        Keep the colliding configurations (``collision=True``) after the others, for inspection;
        they are still counted in ``colliding``.
    move_other_fingers : bool
        Let the refinement (``lm``) move the fingers not in contact too, out of the object's way.
    """

    check: bool = True
    geometry: str = "auto"
    grid_spacing_m: float = GRID_SPACING_M
    keep_largest: bool = True
    kappa: float = 0.0
    spacing_m: float = CLEARANCE_SPACING_M
    tolerance_m: float = CLEARANCE_TOLERANCE_M
    pad_depth_m: float = CLEARANCE_PAD_DEPTH_M
    face_depth_m: float = CLEARANCE_FACE_DEPTH_M
    table_margin_m: float = CLEARANCE_TABLE_MARGIN_M
    keep_colliding: bool = False
    move_other_fingers: bool = True

    def __post_init__(self):
        if self.geometry not in ("auto", "gp", "mesh"):
            raise ValueError(f"collision must be 'auto', 'gp' or 'mesh', got {self.geometry!r}")
        check_nonnegative("table_margin_m", self.table_margin_m)


@dataclass(frozen=True)
class ConfigureOptions:
    """Every setting of :func:`~gpgrasp.ik.configure_grasps`, in four parts.

    Attributes
    ----------
    screen : ScreenOptions
        Queries, candidates, the tests of a kept configuration, the seed.
    refine : RefineOptions or None
        The refinement (:func:`~gpgrasp.ik.refine.refine_configuration`); default
        :data:`STAGE_REFINE`, Levenberg-Marquardt with the links kept :data:`SELF_MARGIN_M`
        apart; ``RefineOptions(method="cobyla")`` is the paper's; None keeps the poses of eq. (24).
    collision : CollisionOptions
        The object's geometry and the collision test.
    approach : ApproachOptions or None
        Plan the pre-grasp and approach on the same geometry
        (:func:`~gpgrasp.ik.approach.plan_approach`) for the collision-free configurations in
        rank order until one has a clear sweep, which then goes first (needs the collision
        geometry or a table); None plans none.
    """

    screen: ScreenOptions = field(default_factory=ScreenOptions)
    refine: RefineOptions | None = STAGE_REFINE
    collision: CollisionOptions = field(default_factory=CollisionOptions)
    approach: ApproachOptions | None = field(default_factory=ApproachOptions)

    @classmethod
    def paper(cls, **screen) -> ConfigureOptions:
        """The paper's stage: feasible assignments only, eq. (23)'s mean, COBYLA on the fingertips
        (then the same tests); ``screen`` sets other :class:`ScreenOptions` fields."""
        return cls(
            screen=ScreenOptions(infeasible="skip", samples=0, **screen),
            refine=RefineOptions(method="cobyla"),
        )


DEFAULT_OPTIONS = ConfigureOptions()  # the stage's defaults (frozen: safe to share)

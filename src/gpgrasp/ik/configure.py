"""Hand configurations for planned grasps: query, refinement, collision check (paper Sec. 4.2, 6.3).

:func:`configure_grasps` is the stage's entry point for the pipeline (``gpgrasp ik``, the demo,
end-to-end runs). For every planned :class:`~gpgrasp.planning.planner.GraspCandidate`:

1. **query** (the paper's): all k! assignments of contacts to fingers, each with its key
   q = (L, N), the test f_i < 2 of eqs. (21)-(22), the joints of eq. (23) and the pose of
   eq. (24) (:func:`~gpgrasp.ik.query.query_hand`);
2. **candidates**: per assignment, besides the mean of eq. (23), ``samples`` joint vectors drawn
   from the conditional mixture p(Theta | L, N) whose mean eq. (23) is (it is multimodal: the
   mean of two postures is often neither), each placed by eq. (24) and screened by a score:
   fingertip error, the pads' alignment with the contacts' inward normals (a pad facing away,
   the side (L, N) cannot tell, costs most), penetration of the object and the table on a
   coarse set of hand surface points, self-collision;
3. **refinement** of the best ``candidates`` (:func:`~gpgrasp.ik.refine.refine_configuration`:
   Levenberg-Marquardt on the fingertips plus pad alignment, clearance from the object and the
   table, and self-contact; or the paper's COBYLA on the fingertips alone);
4. **tests**: a configuration is kept when the hand does not hit itself, every fingertip is
   within ``max_error_m`` of its contact, every pad within ``max_pad_angle_deg`` of its
   contact's inward normal, and no point of the hand (but the contact pads' allowed sink)
   enters the object or the table (:class:`~gpgrasp.ik.collision.HandClearance`, on the same
   signed distance as the refinement). A grasp is done once ``max_configurations`` are kept.

The object is the one the planner knows: the GP's signed distance on a grid
(:class:`~gpgrasp.ik.collision.SignedDistanceGrid`, its largest inside piece, as the GP's
surface mesh keeps), or the signed distance of a given surface mesh.

Where this departs from the paper: the paper configures only the assignments that pass
eqs. (21)-(22), takes eq. (23)'s mean and refines it by COBYLA on the fingertip distances, then
checks collisions. On planned grasps that rarely works (the planner does not know the hand:
few planned (L, N) look like the hand's training data, the mean posture is often between two
modes, and fingertip-only refinement leaves the palm and links inside the object), so by
default infeasible assignments are tried too (``infeasible="refine"``; ``"skip"`` is the
paper's), candidates are drawn from the conditional mixture, and the refinement keeps the hand
out of the object and the table. ``refine="cobyla", infeasible="skip", samples=0`` is the
paper's stage (with the alignment and collision tests after it).

The CONFIGS.json document (:func:`configurations_document`, read back by
:func:`load_configurations`)::

    {"schema": 1, "kind": "gpgrasp-configurations", "hand": NAME, "model": MODEL_PATH,
     "grasps_file": GRASPS_PATH, "ik_model": {...},
     "grasps": [{"index": i, "grasp": <GraspCandidate dict>, "feasible": bool, "seconds": s,
                 "configurations": [<HandConfiguration dicts>, best first],
                 "assignments": k!, "feasible_assignments": n, "colliding": n,
                 "self_colliding": n, "refined": n, "inaccurate": n, "misaligned": n,
                 "duplicates": n}, ...]}

(the last four counts, and a configuration's ``pad_angle_deg`` and ``depth_m``, are new in
this version; readers default them when absent).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

import numpy as np

from .._io import read_json
from .._validation import check_int, check_positive
from ..planning.planner import GraspCandidate
from .approach import plan_approach
from .collision import HandClearance, SignedDistanceGrid
from .configuration import HandConfiguration
from .kinematics import HandKinematics
from .learning import FEASIBLE_F, IKModel
from .query import pose_candidates, query_hand
from .refine import ALIGN_WEIGHT_M, SPACING_M, refine_configuration

__all__ = [
    "CONFIGS_KIND",
    "CONFIGS_SCHEMA",
    "GraspConfigurations",
    "configuration_provider",
    "configurations_document",
    "configure_grasps",
    "load_configurations",
    "resolve_ik_model",
]

CONFIGS_KIND = "gpgrasp-configurations"
CONFIGS_SCHEMA = 1

DEFAULT_SAMPLES = 64  # draws from p(Theta | L, N) per assignment, besides eq. (23)'s mean
DEFAULT_CANDIDATES = 6  # most refinements per grasp (12 found no more on cylinder and jug grasps)
DEFAULT_MAX_CONFIGURATIONS = 3  # collision-free configurations after which a grasp is done
MAX_ERROR_M = 0.005  # largest fingertip error of a kept configuration
MAX_PAD_ANGLE_DEG = 60.0  # largest angle between a pad and its contact's inward normal
SELF_MARGIN_M = 0.001  # the gap the refinement keeps between the hand's own links
SCREEN_ERROR_M = 0.005  # screening score: this much fingertip error costs 1
SCREEN_ALIGN = 0.3  # ... this much 1 - cos(pad angle), summed over the pads, costs 1
SCREEN_DEPTH_M = 0.005  # ... this much penetration costs 1
SCREEN_SELF = 10.0  # ... and a self-collision this much
SCREEN_SPACING_M = 0.015  # spacing of the surface points of the screening


@dataclass(frozen=True, eq=False)
class GraspConfigurations:
    """The hand configurations found for one grasp.

    ``configurations`` are the kept ones, best first (the refinement's fingertip and alignment
    cost; colliding ones, kept with ``keep_colliding``, last). ``feasible``: some assignment of
    contacts to fingers passed the test of eqs. (21)-(22); ``assignments`` were queried and
    ``feasible_assignments`` passed it. Of the ``refined`` candidates, ``self_colliding``,
    ``inaccurate`` (a fingertip too far from its contact), ``misaligned`` (a pad turned too far
    from its contact's inward normal) and ``duplicates`` (the same as one kept) were dropped, and
    ``colliding`` entered the object or the table (dropped unless kept flagged): ``refined`` is
    their sum plus the kept. ``seconds`` is the time of the whole grasp. ``degenerate`` says why
    a grasp was not queried at all (its contacts have no virtual frame, e.g. they are
    collinear; only with ``degenerate="skip"``), else None.
    """

    index: int
    grasp: GraspCandidate
    feasible: bool
    seconds: float
    configurations: tuple[HandConfiguration, ...]
    assignments: int
    feasible_assignments: int
    colliding: int
    self_colliding: int
    refined: int = 0
    inaccurate: int = 0
    misaligned: int = 0
    duplicates: int = 0
    degenerate: str | None = None

    @property
    def best(self) -> HandConfiguration | None:
        """The first configuration that does not collide, or None."""
        return next((c for c in self.configurations if not c.collision), None)

    @property
    def collision(self) -> bool:
        """True when configurations were found but every one of them collided."""
        return self.best is None and self.colliding > 0

    def to_dict(self) -> dict:
        return {
            "index": self.index,
            "grasp": self.grasp.to_dict(),
            "feasible": self.feasible,
            "seconds": self.seconds,
            "configurations": [c.to_dict() for c in self.configurations],
            "assignments": self.assignments,
            "feasible_assignments": self.feasible_assignments,
            "colliding": self.colliding,
            "self_colliding": self.self_colliding,
            "refined": self.refined,
            "inaccurate": self.inaccurate,
            "misaligned": self.misaligned,
            "duplicates": self.duplicates,
            "degenerate": self.degenerate,
        }

    @classmethod
    def from_dict(cls, d: dict) -> GraspConfigurations:
        if not isinstance(d, dict) or not isinstance(d.get("configurations"), list):
            raise ValueError("not a grasp configurations record (an object with a configurations list)")
        try:
            return cls(
                index=int(d["index"]),
                grasp=GraspCandidate.from_dict(d["grasp"]),
                feasible=bool(d["feasible"]),
                seconds=float(d["seconds"]),
                configurations=tuple(HandConfiguration.from_dict(c) for c in d["configurations"]),
                assignments=int(d.get("assignments", 0)),
                feasible_assignments=int(d.get("feasible_assignments", 0)),
                colliding=int(d.get("colliding", 0)),
                self_colliding=int(d.get("self_colliding", 0)),
                refined=int(d.get("refined", 0)),
                inaccurate=int(d.get("inaccurate", 0)),
                misaligned=int(d.get("misaligned", 0)),
                duplicates=int(d.get("duplicates", 0)),
                degenerate=None if d.get("degenerate") is None else str(d["degenerate"]),
            )
        except (KeyError, TypeError, OverflowError) as exc:
            raise ValueError(f"not a grasp configurations record: {exc}") from None

    def summary(self) -> dict:
        """The per-grasp line of ``gpgrasp ik --json``."""
        b = self.best
        return {
            "index": self.index,
            "feasible": self.feasible,
            "configurations": sum(not c.collision for c in self.configurations),
            "fingertip_error_mm_before": None if b is None else float(1e3 * b.error_before_m.mean()),
            "fingertip_error_mm_after": None if b is None else float(1e3 * b.error_after_m.mean()),
            "collision": self.collision,
            "colliding": self.colliding,
            "self_colliding": self.self_colliding,
            "inaccurate": self.inaccurate,
            "misaligned": self.misaligned,
            "pad_angle_deg_max": (
                None if b is None or b.pad_angle_deg is None else float(b.pad_angle_deg.max())
            ),
            "degenerate": self.degenerate,
            "seconds": self.seconds,
        }


def _as_hand(hand):
    from ..hands import Hand

    return hand if isinstance(hand, Hand) else Hand.load(hand)


def resolve_ik_model(hand, ik_model=None, k: int | None = None) -> IKModel:
    """The IK model to use: ``ik_model`` (an ``IKModel`` or a path), else the built-in one of
    ``hand`` for ``k`` contacts (its contact fingers for 3, every finger when k equals their
    number). It is checked against the hand."""
    if isinstance(ik_model, IKModel):
        model = ik_model
    elif ik_model is not None:
        model = IKModel.load(ik_model)
        try:
            model.check_hand(hand)
        except ValueError as exc:
            raise ValueError(f"{ik_model}: {exc}") from None
    else:
        if k is None or k == len(hand.contact_fingers):
            fingers = hand.contact_fingers
        elif k == len(hand.fingers):
            fingers = hand.fingers
        else:
            raise ValueError(
                f"{k} contacts do not fit hand {hand.name!r}: it grasps with {len(hand.contact_fingers)} "
                f"contact fingers {list(hand.contact_fingers)} (or all {len(hand.fingers)} fingers)"
            )
        model = IKModel.for_hand(hand, fingers)
    model.check_hand(hand)
    if k is not None and k != model.k:
        raise ValueError(
            f"the IK model of {hand.name!r} is for {model.k} contacts (fingers {list(model.fingers)}), "
            f"the grasps have {k}"
        )
    return model


def configure_grasps(
    grasps,
    hand,
    gp=None,
    ik_model=None,
    *,
    surface=None,
    refine: str | None = "lm",
    check_collision: bool = True,
    keep_colliding: bool = False,
    rest=None,
    feasible_f: float = FEASIBLE_F,
    collision_options: dict | None = None,
    refine_options: dict | None = None,
    progress: bool = False,
    table_z_obj: float | None = None,
    collision: str = "auto",
    signed_distance=None,
    samples: int = DEFAULT_SAMPLES,
    candidates: int = DEFAULT_CANDIDATES,
    max_configurations: int = DEFAULT_MAX_CONFIGURATIONS,
    max_error_m: float | None = MAX_ERROR_M,
    max_pad_angle_deg: float | None = MAX_PAD_ANGLE_DEG,
    move_other_fingers: bool = True,
    infeasible: str = "refine",
    approach: bool = True,
    approach_options: dict | None = None,
    degenerate: str = "raise",
    seed: int = 0,
) -> list[GraspConfigurations]:
    """Hand configurations for planned grasps (the stage's entry point; see the module).

    Parameters
    ----------
    grasps : sequence of GraspCandidate (or their dicts)
        Planned grasps, contacts and outward normals in the object frame (metres).
    hand : Hand or str
        The hand (``"barrett"``, ``"allegro"``, a spec path or a loaded ``Hand``).
    gp : GPIS, optional
        The shape model the grasps were planned on: its signed distance is the collision
        geometry (``collision="gp"``). Needed unless ``surface`` or ``signed_distance`` is given
        or ``check_collision`` is False.
    ik_model : IKModel or path, optional
        Default: the built-in model of the hand for the grasps' number of contacts.
    surface : trimesh.Trimesh, optional
        The GP surface mesh (metres); the collision geometry when ``collision="mesh"`` (or
        "auto" without a GP).
    refine : {"lm", "cobyla"} or None
        Refinement (:func:`~gpgrasp.ik.refine.refine_configuration`): ``lm`` with the pad
        alignment, clearance, table and self-contact terms; ``cobyla`` the paper's (fingertip
        distances only); None keeps the poses of eq. (24).
    check_collision : bool
        Keep the hand out of the object (refinement) and test it (dropped and counted when it
        enters); without, the object is ignored and ``collision`` flags only the table.
    keep_colliding : bool
        Keep the colliding configurations (``collision=True``) after the others, for
        inspection; they are still counted in ``colliding``.
    rest : array (dof,), optional
        Joints of the fingers not in contact before refinement (default ``hand.zero_pose``).
    feasible_f : float
        The feasibility threshold on f_i (eqs. 21-22; the paper's 2): an assignment is feasible
        when some f_i is below it (``feasible``, ``feasible_assignments``).
    infeasible : {"refine", "skip"}
        What becomes of the assignments that fail that test: ``"skip"`` (the paper's) configures
        only the feasible ones; ``"refine"`` (the default) gives them candidates too, ranked with
        the others by the screening score, since planned contacts rarely look like the hand's
        training configurations (each configuration records its f, ``min_mahalanobis``).
    collision_options : dict, optional
        ``spacing_m``, ``tolerance_m``, ``pad_depth_m`` of the test
        (:class:`~gpgrasp.ik.collision.HandClearance`), and ``grid_spacing_m`` /
        ``keep_largest`` of the GP's signed-distance grid.
    refine_options : dict, optional
        Passed to the refinement (weights, margins, ``maxiter``).
    progress : bool
        Show a progress bar over the grasps.
    table_z_obj : float, optional
        The table's height in the object frame (the built-in objects stand on z = 0): no point
        of the hand may go below it (refinement and test).
    collision : {"auto", "gp", "mesh"}
        The object's geometry: the GP's signed distance on a grid (``"gp"``), or a signed
        distance of ``surface`` (``"mesh"``); ``"auto"`` takes the GP when there is one.
    signed_distance : callable, optional
        A prepared signed distance (``SignedDistanceGrid``) to use instead.
    samples : int
        Joint vectors drawn from p(Theta | L, N) per assignment, besides the mean of eq. (23).
    candidates : int
        Most candidates refined per grasp (the best by the screening score first).
    max_configurations : int
        Stop refining a grasp once this many collision-free configurations are kept.
    max_error_m, max_pad_angle_deg : float or None
        A configuration is kept only if every fingertip is within ``max_error_m`` of its
        contact and every pad within ``max_pad_angle_deg`` of its contact's inward normal
        (None: no test); the others are counted (``inaccurate``, ``misaligned``).
    move_other_fingers : bool
        Let the refinement move the fingers not in contact too (out of the object's way).
    approach : bool
        Plan the pre-grasp and approach on the same geometry
        (:func:`~gpgrasp.ik.approach.plan_approach`, ``approach_options`` passed to it), for the
        collision-free configurations in rank order until one has a clear sweep, which then goes
        first; needs the collision geometry or ``table_z_obj``.
    degenerate : {"raise", "skip"}
        What a grasp whose contacts have no virtual frame (coincident or collinear contacts, as
        a planner can return) gets: a ``ValueError`` naming it, or an empty result with the
        reason in ``degenerate`` (for batches of planned grasps).
    seed : int
        Seed of the draws (grasp ``i`` uses ``numpy.random.default_rng([seed, i])``).

    Returns
    -------
    list of GraspConfigurations
        One per grasp, in the input order; ``index`` is the grasp's position.
    """
    hand = _as_hand(hand)
    cands = [g if isinstance(g, GraspCandidate) else GraspCandidate.from_dict(g) for g in grasps]
    ks = {g.k for g in cands}
    if len(ks) > 1:
        raise ValueError(f"the grasps have different numbers of contacts {sorted(ks)}")
    k = ks.pop() if ks else None
    model = resolve_ik_model(hand, ik_model, k)
    if refine is not None and refine not in ("lm", "cobyla"):
        raise ValueError(f"refine must be 'lm', 'cobyla' or None, got {refine!r}")
    if infeasible not in ("refine", "skip"):
        raise ValueError(f"infeasible must be 'refine' or 'skip', got {infeasible!r}")
    if degenerate not in ("raise", "skip"):
        raise ValueError(f"degenerate must be 'raise' or 'skip', got {degenerate!r}")
    if collision not in ("auto", "gp", "mesh"):
        raise ValueError(f"collision must be 'auto', 'gp' or 'mesh', got {collision!r}")
    check_positive("feasible_f", feasible_f, allow_inf=True)
    samples = check_int("samples", samples, minimum=0)
    candidates = check_int("candidates", candidates, minimum=1)
    max_configurations = check_int("max_configurations", max_configurations, minimum=1)
    if max_error_m is not None:
        check_positive("max_error_m", max_error_m)
    if max_pad_angle_deg is not None:
        check_positive("max_pad_angle_deg", max_pad_angle_deg)
    if table_z_obj is not None:
        table_z_obj = float(table_z_obj)
        if not np.isfinite(table_z_obj):
            raise ValueError(f"table_z_obj must be finite, got {table_z_obj}")
    opts = dict(collision_options or {})
    grid_spacing = opts.pop("grid_spacing_m", 0.003)
    keep_largest = opts.pop("keep_largest", True)
    kappa = opts.pop("kappa", 0.0)
    sd = None
    if check_collision and cands:
        sd = signed_distance
        if sd is None:
            use = collision if collision != "auto" else ("gp" if gp is not None else "mesh")
            if use == "gp":
                if gp is None:
                    raise ValueError("collision='gp' needs the GP (gp=...)")
                sd = SignedDistanceGrid.from_gp(gp, grid_spacing, keep_largest=keep_largest, kappa=kappa)
            else:
                if surface is None:
                    if gp is None:
                        raise ValueError(
                            "the collision check needs the GP (gp=...), its surface mesh (surface=...) "
                            "or a signed distance (signed_distance=...)"
                        )
                    from ..shape.meshing import surface_mesh

                    surface = surface_mesh(gp, with_variance=False)
                sd = SignedDistanceGrid.from_mesh(surface, grid_spacing)
    checker = None
    if sd is not None or table_z_obj is not None:
        checker = HandClearance(hand, sd, table_z_obj, **opts)
    base = hand.zero_pose if rest is None else hand.check_joints(rest, "rest")[0]
    free = model.joint_index
    if move_other_fingers and refine == "lm" and checker is not None:
        free = np.arange(hand.dof)
    ropts = dict(refine_options or {})
    spacing = ropts.pop("spacing_m", SPACING_M)
    if refine == "lm":
        ropts.setdefault("self_margin_m", SELF_MARGIN_M)
    kin: dict = {}
    from tqdm import tqdm

    out = []
    for gi, g in enumerate(tqdm(cands, desc="hand configurations", unit="grasp", disable=not progress)):
        t0 = time.perf_counter()
        try:
            results = query_hand(model, hand, g.contacts_m, g.normals, rest=base, feasible_f=feasible_f)
        except ValueError as exc:
            if degenerate == "raise":
                raise ValueError(f"grasp {gi}: {exc}") from None
            out.append(
                GraspConfigurations(
                    index=gi,
                    grasp=g,
                    feasible=False,
                    seconds=time.perf_counter() - t0,
                    configurations=(),
                    assignments=0,
                    feasible_assignments=0,
                    colliding=0,
                    self_colliding=0,
                    degenerate=str(exc),
                )
            )
            continue
        feasible = [r for r in results if r.feasible]
        rng = np.random.default_rng([int(seed), gi])
        tried = feasible if infeasible == "skip" else results
        pool = _candidates(model, hand, g, tried, samples, rng, sd, table_z_obj)
        counts = dict.fromkeys(
            ("colliding", "self_colliding", "inaccurate", "misaligned", "duplicates", "refined"), 0
        )
        kept: list[HandConfiguration] = []
        for _score, r, q0, T0, err0 in pool:
            if sum(not c.collision for c in kept) >= max_configurations or counts["refined"] >= candidates:
                break
            counts["refined"] += 1
            joints, hand2obj, err_after = q0, T0, err0
            if refine is not None:
                fk = None
                if refine == "lm":
                    fk = kin.setdefault(r.fingers, HandKinematics(hand, r.fingers, spacing))
                lm_terms = {"normals": g.normals, "signed_distance": sd, "table_z_obj": table_z_obj}
                ref = refine_configuration(
                    hand,
                    q0,
                    T0,
                    g.contacts_m,
                    r.fingers,
                    joint_index=free if refine == "lm" else model.joint_index,
                    method=refine,
                    kinematics=fk,
                    **(lm_terms if refine == "lm" else {}),
                    **ropts,
                    **({"spacing_m": spacing} if refine == "lm" else {}),
                )
                joints, hand2obj, err_after = ref.joints, ref.hand2obj, ref.error_after_m
            ang = _pad_angles(hand, r.fingers, joints, hand2obj, g.normals)
            if hand.self_collision(joints)[0]:
                counts["self_colliding"] += 1
                continue
            if max_error_m is not None and float(np.max(err_after)) > max_error_m:
                counts["inaccurate"] += 1
                continue
            if max_pad_angle_deg is not None and float(ang.max()) > max_pad_angle_deg:
                counts["misaligned"] += 1
                continue
            depth = None
            collides = False
            if checker is not None:
                other, pad, table = checker.depth(joints, hand2obj, r.fingers)
                depth = max(other, table)
                collides = bool(
                    other > checker.tolerance_m or pad > checker.pad_depth_m or table > checker.tolerance_m
                )
            if any(_same(c, r.fingers, joints, hand2obj) for c in kept):
                counts["duplicates"] += 1
                continue
            if collides:
                counts["colliding"] += 1
                if not keep_colliding:
                    continue
            kept.append(
                HandConfiguration(
                    hand=hand.name,
                    joints=np.asarray(joints, dtype=np.float64).copy(),
                    hand2obj=np.asarray(hand2obj, dtype=np.float64).copy(),
                    fingers=r.fingers,
                    likelihood=float(np.exp(min(r.log_density, 700.0))),  # finite for JSON
                    min_mahalanobis=r.f_min,
                    error_before_m=np.asarray(err0, dtype=np.float64).copy(),
                    error_after_m=np.asarray(err_after, dtype=np.float64).copy(),
                    collision=collides,
                    grasp_index=gi,
                    pad_angle_deg=ang,
                    depth_m=depth,
                )
            )
        kept.sort(key=lambda c: (c.collision, _rank(c)))
        if approach and checker is not None:
            kept = _with_approach(kept, hand, g, sd, table_z_obj, approach_options or {})
        out.append(
            GraspConfigurations(
                index=gi,
                grasp=g,
                feasible=bool(feasible),
                seconds=time.perf_counter() - t0,
                configurations=tuple(kept),
                assignments=len(results),
                feasible_assignments=len(feasible),
                colliding=counts["colliding"],
                self_colliding=counts["self_colliding"],
                refined=counts["refined"],
                inaccurate=counts["inaccurate"],
                misaligned=counts["misaligned"],
                duplicates=counts["duplicates"],
            )
        )
    return out


def configuration_provider(**options):
    """A configurations provider for :func:`~gpgrasp.execution.trials.run_tables`: this stage.

    ``provider(hand, grasp, context)`` runs :func:`configure_grasps` on one grasp against the
    context's ``gp`` (its signed distance on a grid, built once per GP) and ``table_z_obj`` and
    returns the collision-free configurations, best first; ``options`` go to
    :func:`configure_grasps`.
    """
    cache: dict = {}

    def provider(hand, grasp, context: dict) -> list[HandConfiguration]:
        gp = context.get("gp")
        sd = options.get("signed_distance")
        if sd is None and gp is not None:
            if cache.get("gp") is not gp:
                cache.clear()
                cache["gp"], cache["sd"] = gp, SignedDistanceGrid.from_gp(gp)
            sd = cache["sd"]
        kw = {k: v for k, v in options.items() if k != "signed_distance"}
        kw.setdefault("degenerate", "skip")
        (r,) = configure_grasps(
            [grasp], hand, gp, signed_distance=sd, table_z_obj=context.get("table_z_obj"), **kw
        )
        return [c for c in r.configurations if not c.collision]

    provider.label = "gpgrasp.ik.configure_grasps (virtual-frame GMM, LM refinement, planned approach)"
    return provider


def _with_approach(kept, hand, grasp, sd, table_z_obj, options) -> list:
    """Plan pre-grasps in rank order until one is clear; that configuration goes first."""
    from dataclasses import replace

    out = list(kept)
    for i, c in enumerate(out):
        if c.collision:
            break
        pre = plan_approach(hand, c.joints, c.hand2obj, c.fingers, grasp.normals, sd, table_z_obj, **options)
        out[i] = replace(c, approach=pre)
        if pre.clear:
            out.insert(0, out.pop(i))
            break
    return out


def _pad_angles(hand, fingers, joints, hand2obj, normals) -> np.ndarray:
    """Angles (k,) between the pads of ``fingers`` and the contacts' inward normals (degrees)."""
    _, pads = hand.fk(joints, fingers)
    cos = -np.einsum("ij,kj,ki->k", hand2obj[:3, :3], pads[0], normals)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def _rank(c: HandConfiguration) -> float:
    """The order of kept configurations: the refinement's fingertip and alignment cost."""
    cost = float(np.sum(c.error_after_m**2))
    if c.pad_angle_deg is not None:
        cost += float(np.sum((ALIGN_WEIGHT_M * 2.0 * np.sin(np.radians(c.pad_angle_deg) / 2.0)) ** 2))
    return cost


def _same(c: HandConfiguration, fingers, joints, hand2obj, tol=1e-2) -> bool:
    return (
        c.fingers == tuple(fingers)
        and np.allclose(c.joints, joints, atol=tol)
        and np.allclose(c.hand2obj, hand2obj, atol=tol)
    )


def _candidates(model, hand, grasp, results, samples, rng, sd, table_z_obj) -> list:
    """Start configurations of the refinement, best first: ``(score, result, joints, hand2obj,
    fingertip errors)``.

    Per feasible assignment (a :class:`~gpgrasp.ik.query.QueryResult`): its joints from eq. (23)
    and ``samples`` draws from p(Theta | L, N), each placed by eq. (24). The score adds the
    largest fingertip error (per :data:`SCREEN_ERROR_M`), the pads' misalignment (1 - cos per
    pad, per :data:`SCREEN_ALIGN`: a pad facing away from its contact, the wrong side, costs
    most) and the deepest penetration of the hand into the object or table on a coarse set of
    surface points (per :data:`SCREEN_DEPTH_M`), plus :data:`SCREEN_SELF` for self-collision.
    """
    lo, hi = model.joint_limits[:, 0], model.joint_limits[:, 1]
    pool = []
    for r in results:
        perm = np.asarray(r.assignment)
        P, N = grasp.contacts_m[perm], grasp.normals[perm]  # in the model's finger order
        J = np.tile(r.joints, (samples + 1, 1))
        if samples:
            J[1:, model.joint_index] = np.clip(model.sample_joints(r.q, samples, rng), lo, hi)
        T, err, ang = pose_candidates(hand, model.fingers, J, P, N)
        ok = np.isfinite(T).all(axis=(1, 2))
        score = np.full(len(J), np.inf)
        cos = np.cos(np.radians(ang))
        score[ok] = err[ok].max(axis=1) / SCREEN_ERROR_M + (1.0 - cos[ok]).sum(axis=1) / SCREEN_ALIGN
        if ok.any() and (sd is not None or table_z_obj is not None):
            depth = _screen_depth(hand, model.fingers, J[ok], T[ok], sd, table_z_obj)
            score[ok] += depth / SCREEN_DEPTH_M
        if ok.any():
            score[ok] += SCREEN_SELF * hand.self_collision(J[ok])
        err_c = np.empty_like(err)
        err_c[:, perm] = err  # per contact
        for b in np.flatnonzero(ok):
            pool.append((float(score[b]), r, J[b], T[b], err_c[b]))
    pool.sort(key=lambda c: c[0])
    return pool


def _screen_depth(hand, fingers, joints, hand2obj, sd, table_z_obj) -> np.ndarray:
    """(B,) deepest penetration (metres, 0 if clear) of coarse surface points, contact pads out."""
    surf = hand.surface_points(joints, SCREEN_SPACING_M)
    pts = np.einsum("bij,bpj->bpi", hand2obj[:, :3, :3], surf.points) + hand2obj[:, None, :3, 3]
    depth = np.zeros(len(joints))
    if sd is not None:
        fidx = [hand.fingers.index(f) for f in fingers]
        other = ~(surf.on_pad & np.isin(surf.finger, fidx))
        s = sd(pts[:, other].reshape(-1, 3)).reshape(len(joints), -1)
        depth = np.maximum(depth, -s.min(axis=1))
    if table_z_obj is not None:
        depth = np.maximum(depth, table_z_obj - pts[..., 2].min(axis=1))
    return depth


def configurations_document(
    results, hand, *, model_path=None, grasps_file=None, ik_model: IKModel | None = None
) -> dict:
    """The CONFIGS.json content (see the module docstring) for ``results`` of ``hand``."""
    name = hand if isinstance(hand, str) else hand.name
    return {
        "schema": CONFIGS_SCHEMA,
        "kind": CONFIGS_KIND,
        "hand": name,
        "model": None if model_path is None else str(model_path),
        "grasps_file": None if grasps_file is None else str(grasps_file),
        "ik_model": None if ik_model is None else ik_model.summary(),
        "grasps": [r.to_dict() for r in results],
    }


def load_configurations(path: str | os.PathLike) -> tuple[dict, list[GraspConfigurations]]:
    """Read a CONFIGS.json: ``(header, results)``; the header is the document without ``grasps``."""
    doc = read_json(path, what="configurations file")
    if not isinstance(doc, dict) or doc.get("kind") != CONFIGS_KIND:
        raise ValueError(f"{path} is not a gpgrasp configurations file (kind {CONFIGS_KIND!r})")
    if doc.get("schema") != CONFIGS_SCHEMA:
        raise ValueError(
            f"{path} has configurations schema {doc.get('schema')}, this gpgrasp reads {CONFIGS_SCHEMA}"
        )
    if not isinstance(doc.get("grasps"), list) or not isinstance(doc.get("hand"), str):
        raise ValueError(f"{path} is not a valid configurations file: it needs a hand name and a grasps list")
    results = []
    for i, g in enumerate(doc["grasps"]):
        try:
            r = GraspConfigurations.from_dict(g)
            for cfg in r.configurations:
                if cfg.hand != doc["hand"]:
                    raise ValueError(f"the configuration is for hand {cfg.hand!r}, not {doc['hand']!r}")
                if len(cfg.fingers) != r.grasp.k or len(set(cfg.fingers)) != len(cfg.fingers):
                    raise ValueError(
                        f"fingers {list(cfg.fingers)} do not place {r.grasp.k} distinct contacts"
                    )
        except ValueError as exc:
            raise ValueError(f"{path}: grasp entry {i}: {exc}") from None
        results.append(r)
    header = {k: v for k, v in doc.items() if k != "grasps"}
    return header, results

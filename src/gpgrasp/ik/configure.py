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
default infeasible assignments are tried too (``ScreenOptions.infeasible="refine"``; ``"skip"`` is the
paper's), candidates are drawn from the conditional mixture, and the refinement keeps the hand
out of the object and the table. ``options=ConfigureOptions.paper()`` (COBYLA,
``infeasible="skip"``, ``samples=0``) is the paper's stage (with the alignment and collision
tests after it). The settings are the frozen dataclasses of :mod:`~gpgrasp.ik.options`, passed
whole; :func:`configure_in_groups` configures planned grasps a group at a time until enough are
realizable.

The CONFIGS.json file of these results: :mod:`gpgrasp.formats.configurations`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..hands.mj_kinematics import HandKinematics
from ..planning.planner import GraspCandidate
from .approach import plan_approach
from .collision import HandClearance, SignedDistanceGrid
from .configuration import HandConfiguration
from .learning import IKModel
from .options import DEFAULT_OPTIONS, CollisionOptions, ConfigureOptions, ScreenOptions
from .query import pose_candidates, query_hand
from .refine import ALIGN_WEIGHT_M, refine_configuration

__all__ = [
    "CONFIGURE_GROUP",
    "GraspConfigurations",
    "configuration_provider",
    "configure_grasps",
    "configure_in_groups",
    "resolve_ik_model",
]

CONFIGURE_GROUP = 8  # grasps configured at a time by configure_in_groups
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
    signed_distance=None,
    table_z_obj: float | None = None,
    options: ConfigureOptions = DEFAULT_OPTIONS,
    progress: bool = False,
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
        geometry (``CollisionOptions.geometry="gp"``). Needed unless ``surface`` or
        ``signed_distance`` is given or the collision check is off.
    ik_model : IKModel or path, optional
        Default: the built-in model of the hand for the grasps' number of contacts.
    surface : trimesh.Trimesh, optional
        The GP surface mesh (metres); the collision geometry with ``geometry="mesh"`` (or
        "auto" without a GP).
    signed_distance : callable, optional
        A prepared signed distance (``SignedDistanceGrid``) to use instead.
    table_z_obj : float, optional
        The table's height in the object frame (the built-in objects stand on z = 0): no point
        of the hand may go below it (refinement and test).
    options : ConfigureOptions
        Every setting, with their defaults (:class:`~gpgrasp.ik.options.ConfigureOptions`;
        ``ConfigureOptions.paper()`` is the paper's stage).
    progress : bool
        Show a progress bar over the grasps.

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
    if table_z_obj is not None:
        table_z_obj = float(table_z_obj)
        if not np.isfinite(table_z_obj):
            raise ValueError(f"table_z_obj must be finite, got {table_z_obj}")
    sd = None
    if options.collision.check and cands:
        sd = signed_distance
        if sd is None:
            sd = _object_geometry(options.collision, gp, surface)
    stage = _Stage(model, hand, options, sd, table_z_obj)
    from tqdm import tqdm

    it = tqdm(cands, desc="hand configurations", unit="grasp", disable=not progress)
    return [stage.grasp(gi, g) for gi, g in enumerate(it)]


def _object_geometry(opts: CollisionOptions, gp, surface):
    """The object's signed distance the options ask for: the GP's on a grid, or a mesh's."""
    use = opts.geometry if opts.geometry != "auto" else ("gp" if gp is not None else "mesh")
    if use == "gp":
        if gp is None:
            raise ValueError("collision='gp' needs the GP (gp=...)")
        return SignedDistanceGrid.from_gp(
            gp, opts.grid_spacing_m, keep_largest=opts.keep_largest, kappa=opts.kappa
        )
    if surface is None:
        if gp is None:
            raise ValueError(
                "the collision check needs the GP (gp=...), its surface mesh (surface=...) "
                "or a signed distance (signed_distance=...)"
            )
        from ..shape.meshing import surface_mesh

        surface = surface_mesh(gp, with_variance=False)
    return SignedDistanceGrid.from_mesh(surface, opts.grid_spacing_m)


class _Stage:
    """One call of :func:`configure_grasps`: its settings, geometry and prepared kinematics."""

    def __init__(self, model: IKModel, hand, options: ConfigureOptions, sd, table_z_obj):
        self.model, self.hand, self.options = model, hand, options
        self.screen, self.refine, col = options.screen, options.refine, options.collision
        self.sd, self.table_z = sd, table_z_obj
        self.checker = None
        if sd is not None or table_z_obj is not None:
            self.checker = HandClearance(
                hand,
                sd,
                table_z_obj,
                spacing_m=col.spacing_m,
                tolerance_m=col.tolerance_m,
                pad_depth_m=col.pad_depth_m,
                table_margin_m=col.table_margin_m,
                face_depth_m=col.face_depth_m,
            )
        rest = self.screen.rest
        self.base = hand.zero_pose if rest is None else hand.check_joints(rest, "rest")[0]
        lm = self.refine is not None and self.refine.method == "lm"
        self.free = model.joint_index
        if col.move_other_fingers and lm and self.checker is not None:
            self.free = np.arange(hand.dof)
        self.kin: dict = {}

    def grasp(self, gi: int, g: GraspCandidate) -> GraspConfigurations:
        """The configurations of grasp ``gi``: query, candidates, refinement, tests, approach."""
        t0 = time.perf_counter()
        screen = self.screen
        try:
            results = query_hand(
                self.model, self.hand, g.contacts_m, g.normals, rest=self.base, feasible_f=screen.feasible_f
            )
        except ValueError as exc:
            if screen.degenerate == "raise":
                raise ValueError(f"grasp {gi}: {exc}") from None
            return GraspConfigurations(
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
        feasible = [r for r in results if r.feasible]
        rng = np.random.default_rng([int(screen.seed), gi])
        tried = feasible if screen.infeasible == "skip" else results
        pool = _candidates(self.model, self.hand, g, tried, screen.samples, rng, self.sd, self.table_z)
        counts = dict.fromkeys(
            ("colliding", "self_colliding", "inaccurate", "misaligned", "duplicates", "refined"), 0
        )
        kept: list[HandConfiguration] = []
        for _score, r, q0, T0, err0 in pool:
            if (
                sum(not c.collision for c in kept) >= screen.max_configurations
                or counts["refined"] >= screen.candidates
            ):
                break
            counts["refined"] += 1
            c = self._configuration(gi, g, r, q0, T0, err0, kept, counts)
            if c is not None:
                kept.append(c)
        kept.sort(key=lambda c: (c.collision, _rank(c)))
        if self.options.approach is not None and self.checker is not None:
            kept = _with_approach(kept, self.hand, g, self.sd, self.table_z, self.options.approach)
        return GraspConfigurations(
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

    def _refined(self, g: GraspCandidate, r, q0, T0, err0):
        """``(joints, hand2obj, fingertip errors)`` of candidate ``(q0, T0)`` after refinement."""
        ro = self.refine
        if ro is None:
            return q0, T0, err0
        if ro.method == "lm":
            if r.fingers not in self.kin:
                self.kin[r.fingers] = HandKinematics(self.hand, r.fingers, ro.spacing_m)
            hand = self.kin[r.fingers]
            ref = refine_configuration(
                hand,
                q0,
                T0,
                g.contacts_m,
                r.fingers,
                normals=g.normals,
                signed_distance=self.sd,
                table_z_obj=self.table_z,
                joint_index=self.free,
                options=ro,
            )
        else:
            ref = refine_configuration(
                self.hand, q0, T0, g.contacts_m, r.fingers, joint_index=self.model.joint_index, options=ro
            )
        return ref.joints, ref.hand2obj, ref.error_after_m

    def _configuration(self, gi, g, r, q0, T0, err0, kept, counts) -> HandConfiguration | None:
        """The refined candidate if it passes the tests (else None, counted in ``counts``)."""
        hand, screen = self.hand, self.screen
        joints, hand2obj, err_after = self._refined(g, r, q0, T0, err0)
        ang = _pad_angles(hand, r.fingers, joints, hand2obj, g.normals)
        if hand.self_collision(joints)[0]:
            counts["self_colliding"] += 1
            return None
        if screen.max_error_m is not None and float(np.max(err_after)) > screen.max_error_m:
            counts["inaccurate"] += 1
            return None
        if screen.max_pad_angle_deg is not None and float(ang.max()) > screen.max_pad_angle_deg:
            counts["misaligned"] += 1
            return None
        depth = None
        collides = False
        checker = self.checker
        if checker is not None:
            other, pad, table = checker.depth(joints, hand2obj, r.fingers)
            depth = max(other, table)
            collides = bool(
                other > checker.tolerance_m or pad > checker.pad_depth_m or table > checker.tolerance_m
            )
        if any(_same(c, r.fingers, joints, hand2obj) for c in kept):
            counts["duplicates"] += 1
            return None
        if collides:
            counts["colliding"] += 1
            if not self.options.collision.keep_colliding:
                return None
        return HandConfiguration(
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


def configure_in_groups(
    grasps,
    hand,
    gp,
    order,
    wanted: int,
    *,
    signed_distance=None,
    table_z_obj: float | None = None,
    options: ConfigureOptions = DEFAULT_OPTIONS,
    group: int = CONFIGURE_GROUP,
) -> list[GraspConfigurations]:
    """Configure ``grasps`` in the ``order`` given, ``group`` at a time, until ``wanted`` have a
    collision-free configuration (the rest would not be executed).

    The pipeline's stage 3 and the reproduction's hand-selection cells. ``signed_distance``
    defaults to the GP's on a grid, built once for all groups; ``table_z_obj`` and ``options``
    go to :func:`configure_grasps`. Returns the results of every grasp tried, in ``order``,
    each ``index`` the grasp's position in ``grasps``.
    """
    from dataclasses import replace

    sd = SignedDistanceGrid.from_gp(gp) if signed_distance is None else signed_distance
    order = list(order)
    results: list[GraspConfigurations] = []
    for start in range(0, len(order), group):
        idx = order[start : start + group]
        part = configure_grasps(
            [grasps[i] for i in idx], hand, gp, signed_distance=sd, table_z_obj=table_z_obj, options=options
        )
        results += [replace(r, index=i) for i, r in zip(idx, part, strict=True)]
        if sum(r.best is not None for r in results) >= wanted:
            break
    return results


def configuration_provider(options: ConfigureOptions | None = None):
    """A configurations provider for :func:`~gpgrasp.experiments.execution_tables.run_tables`: this stage.

    ``provider(hand, grasp, context)`` runs :func:`configure_grasps` on one grasp against the
    context's ``gp`` (its signed distance on a grid, built once per GP) and ``table_z_obj`` and
    returns the collision-free configurations, best first. ``options`` default to the stage's
    with degenerate grasps skipped (``ScreenOptions(degenerate="skip")``).
    """
    if options is None:
        options = ConfigureOptions(screen=ScreenOptions(degenerate="skip"))
    cache: dict = {}

    def provider(hand, grasp, context: dict) -> list[HandConfiguration]:
        gp = context.get("gp")
        sd = None
        if gp is not None:
            if cache.get("gp") is not gp:
                cache.clear()
                cache["gp"], cache["sd"] = gp, SignedDistanceGrid.from_gp(gp)
            sd = cache["sd"]
        (r,) = configure_grasps(
            [grasp], hand, gp, signed_distance=sd, table_z_obj=context.get("table_z_obj"), options=options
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
        pre = plan_approach(hand, c.joints, c.hand2obj, c.fingers, grasp.normals, sd, table_z_obj, options)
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

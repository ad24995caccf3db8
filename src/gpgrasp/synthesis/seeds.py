"""Seeds of the synthesis: stage 3's configurations, and sampled palm poses closed onto the GP.

* :func:`stage3_seeds`: the contact planner's grasps (:func:`gpgrasp.planning.plan_grasps`)
  configured by stage 3 (:func:`gpgrasp.ik.configure_in_groups`), every configuration it kept,
  the colliding ones too (the synthesis may move them out);
* :func:`closing_seeds`: a palm approaching a seen surface point along its inward normal, the
  contact fingers closed from an open preshape until each pad reaches the surface (GraspIt's
  approach-and-close, on the GP's signed-distance grid), at the palm standoff where the hand
  ends clearest; seeds whose hand still enters the object or the table deeper than
  ``screen_depth_m`` (the stage-3 coarse screen, ``SCREEN_SPACING_M`` points) are dropped
  before any solve. Besides random rolls and preshapes, two closings from the hand's home
  preshape with its opposition axis across the seen surface's narrowest extent
  (:func:`aligned_rolls`), and approaches from the far side of the object
  (:func:`far_side_point`) for a share of the points.

The robot knows only the GP: both read the GP (and its grid), never a true mesh.
"""

from __future__ import annotations

import numpy as np

from .._validation import check_int

__all__ = ["closing_seeds", "planned_placements", "preshape_joints", "screen_seeds", "stage3_seeds"]

SCREEN_SPACING_M = 0.015  # the stage-3 screen's surface points (gpgrasp.ik.configure)
CLOSE_STEPS = 24  # steps of the closing path of the flexion joints
CLOSE_FROM, CLOSE_TO = 0.05, 0.95  # the path, as fractions of the flexion joints' ranges
#: Planned grasps stage 3 configures at most for the synthesis's seeds (:func:`stage3_seeds`):
#: two of its groups; the grasps after them give their query's placements only. Stage 3 spends
#: about 0.6 s on a grasp it cannot realize (the spray bottle's 52 grasps took 32 s, a bottle's
#: 497 in a default run 290 s). What it costs: on the jug's partial view (seed 0) the 6 colliding
#: stage-3 configurations of grasps 17-50, 2 of which synthesized a passing grasp.
STAGE3_MAX_TRIED = 16
STANDOFFS_M = np.linspace(-0.03, 0.12, 16)  # palm moved back along the approach by these


def preshape_joints(hand) -> np.ndarray:
    """Indices of the preshape joints: those shared by several fingers (the Barrett's spread) and
    the first joint of a finger with three or more (abduction, the thumb's rotation); the others
    flex the fingers and close them."""
    count = np.zeros(hand.dof, dtype=int)
    first = set()
    for f in hand.fingers:
        idx = hand.finger_joint_indices(f)
        count[idx] += 1
        if len(idx) >= 3:
            first.add(int(idx[0]))
    return np.array(sorted(set(np.flatnonzero(count > 1).tolist()) | first), dtype=np.int64)


def _approach_points(gp, n, rng, table_z_obj, sd=None, far_side=0.0):
    """``n`` seen surface points and their outward normals to approach; points whose normal
    points under the table are not taken. With ``far_side`` > 0 (and the grid ``sd``), that
    share of them also gives the far side's point of the line through the object along the
    point's inward normal, with the grid's outward normal there (:func:`far_side_point`),
    after the ``n``: the palm then comes from behind the seen side and the fingers close round
    onto it."""
    P, N = gp.surface_points_m, gp.normals_
    ok = N[:, 2] > -0.3 if table_z_obj is not None else np.ones(len(P), dtype=bool)
    if n == 0 or not ok.any():
        return np.zeros((0, 3)), np.zeros((0, 3))
    idx = np.flatnonzero(ok)[rng.integers(ok.sum(), size=n)]
    P, N = P[idx], N[idx]
    if far_side > 0 and sd is not None:
        far = [far_side_point(sd, P[i], N[i]) for i in np.flatnonzero(rng.random(n) < far_side)]
        far = [f for f in far if f is not None and (table_z_obj is None or f[1][2] > -0.3)]
        if far:
            P = np.concatenate([P, [f[0] for f in far]])
            N = np.concatenate([N, [f[1] for f in far]])
    return P, N


def far_side_point(sd, point, normal, reach_m: float = 0.3, step_m: float = 0.002):
    """Where the line from the surface ``point`` along its inward ``-normal`` leaves the grid's
    object again: ``(point, outward unit normal)`` there, or None where it does not within
    ``reach_m``."""
    t = np.arange(step_m, reach_m, step_m)
    line = np.asarray(point)[None] - t[:, None] * np.asarray(normal)[None]
    inside = sd(line) <= 0.0
    if not inside.any():
        return None
    k0 = int(np.argmax(inside))
    out = np.flatnonzero(~inside[k0:])
    if not len(out):
        return None
    q = line[k0 + int(out[0])]
    _, g = sd(q[None], grad=True)
    length = float(np.linalg.norm(g[0]))
    if length <= 0:
        return None
    return q, g[0] / length


def _approach_rotation(normal, roll):
    """The palm's rotation approaching along ``-normal`` (its z), rolled by ``roll`` about it."""
    z = -np.asarray(normal, dtype=np.float64)
    ref = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(ref, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    xr = np.cos(roll) * x + np.sin(roll) * y
    return np.column_stack([xr, np.cross(z, xr), z])


def home_preshape(hand) -> np.ndarray:
    """The hand's home pose (every joint at 0, the model's zero) clipped into the joint limits:
    the Barrett's fingers 1 and 2 side by side opposite finger 3, the Allegro's fingers straight
    and its thumb at its least rotation."""
    lo, hi = hand.joint_limits[:, 0], hand.joint_limits[:, 1]
    return np.clip(np.zeros(hand.dof), lo, hi)


def opposition_axis(hand, fingers, q_pre) -> np.ndarray:
    """The unit direction (2,) in the palm's xy plane along which the contact pads of ``fingers``
    spread most, half-closed from the preshape ``q_pre``: the axis the hand closes across (the
    Barrett's finger 3 against fingers 1 and 2, the Allegro's thumb against its fingers)."""
    J, _ = _closing_path(hand, fingers, q_pre)
    pads, _ = hand.fk(J[CLOSE_STEPS // 2][None], fingers)
    xy = pads[0, :, :2] - pads[0, :, :2].mean(axis=0)
    _, vec = np.linalg.eigh(xy.T @ xy)
    return vec[:, -1]


def narrow_direction(points, normal) -> np.ndarray:
    """The unit direction (3,) across the plane normal to ``normal`` along which ``points``
    (n, 3) are narrowest (the smallest principal axis of their projection): where a hand
    approaching along ``-normal`` can close across the object."""
    x0, y0 = _approach_rotation(normal, 0.0)[:, :2].T
    P = np.asarray(points, dtype=np.float64)
    uv = np.column_stack([P @ x0, P @ y0])
    uv -= uv.mean(axis=0)
    _, vec = np.linalg.eigh(uv.T @ uv)
    return vec[0, 0] * x0 + vec[1, 0] * y0


def aligned_rolls(hand, fingers, q_pre, points, normal, axis=None) -> np.ndarray:
    """The two rolls about the approach along ``-normal`` (:func:`_approach_rotation`) that put
    the hand's :func:`opposition_axis` (from ``q_pre``; ``axis`` if given) along the
    :func:`narrow_direction` of ``points``, in either sense."""
    a = opposition_axis(hand, fingers, q_pre) if axis is None else np.asarray(axis)
    x0, y0 = _approach_rotation(normal, 0.0)[:, :2].T
    u = narrow_direction(points, normal)
    r = float(np.arctan2(u @ y0, u @ x0) - np.arctan2(a[1], a[0]))
    return np.array([r, r + np.pi])


def _closing_path(hand, fingers, q_pre):
    """Joints (S, dof) of the closing path from the preshape ``q_pre`` and, per contact finger,
    the joints it owns (the flexion ones)."""
    lo, hi = hand.joint_limits[:, 0], hand.joint_limits[:, 1]
    pre = set(preshape_joints(hand).tolist())
    s = np.linspace(CLOSE_FROM, CLOSE_TO, CLOSE_STEPS)
    J = np.tile(q_pre, (CLOSE_STEPS, 1))
    own = {}
    for f in fingers:
        idx = [int(j) for j in hand.finger_joint_indices(f) if int(j) not in pre]
        own[f] = idx
        J[:, idx] = lo[idx] + s[:, None] * (hi[idx] - lo[idx])
    return J, own


def _close_one(hand, fingers, sd, R, p_surf, q_pre, centre):
    """The closed configurations ``(hand2obj, joints)`` of one approach at the standoffs where
    every pad reached the surface, or None."""
    J, own = _closing_path(hand, fingers, q_pre)
    pads, _ = hand.fk(J, fingers)  # (S, k, 3) palm frame
    mid = pads[CLOSE_STEPS // 2].mean(axis=0)
    z = R[:, 2]
    # palm position with the half-closed pads' centroid on the approach line level with the
    # object's centre, then backed off along the approach
    t0 = p_surf + max(float((centre - p_surf) @ z), 0.0) * z - R @ mid
    T = np.tile(np.eye(4), (len(STANDOFFS_M), 1, 1))
    T[:, :3, :3] = R
    T[:, :3, 3] = t0[None] - STANDOFFS_M[:, None] * z[None]
    pads_o = np.einsum("ij,skj->ski", R, pads)[None] + T[:, None, None, :3, 3]  # (D, S, k, 3)
    d = sd(pads_o.reshape(-1, 3)).reshape(len(T), CLOSE_STEPS, len(fingers))
    inside = d <= 0.0
    hit = inside.any(axis=1) & ~inside[:, 0]  # (D, k): the pad reaches the surface while closing
    good = np.flatnonzero(hit.all(axis=1))
    if not len(good):
        return None
    Q = np.tile(q_pre, (len(good), 1))
    for r, di in enumerate(good):
        for i, f in enumerate(fingers):
            s1 = int(np.argmax(inside[di, :, i]))
            a, b = d[di, s1 - 1, i], d[di, s1, i]
            w = a / (a - b) if a > b else 1.0  # linear crossing between the two steps
            Q[r, own[f]] = (1.0 - w) * J[s1 - 1, own[f]] + w * J[s1, own[f]]
    return T[good], Q


def screen_seeds(gp, hand, hand2obj, joints, sd, *, fingers=None, table_z_obj=None, options=None):
    """The screen before a solve, for seeds ``hand2obj`` (B, 4, 4) and ``joints`` (B, dof):
    ``(ok (B,), score (B,))``.

    ``ok``: the hand's coarse points (but the contact fingers' pad links, the solve's to move)
    enter the GP's grid or go under the table by at most ``options.screen_depth_m``, every pad is
    within ``options.screen_angle_deg`` of the grid's normal and the GP's variance at every pad
    is at most ``options.screen_variance`` (eq. 12: a pad far on the unseen side cannot end
    within the cap). ``score`` ranks them: the depth, the pads' misalignment (0.05 of 1 - cos per
    pad costs as 1 mm), the variance (0.01 as 1 mm) and self-collision (as 10 mm).
    """
    from .synthesize import SynthesisOptions

    opt = options or SynthesisOptions()
    fingers = tuple(fingers or hand.contact_fingers)
    T, Q = np.asarray(hand2obj, dtype=np.float64), np.asarray(joints, dtype=np.float64)
    depth = _screen_depth(hand, fingers, Q, T, sd, table_z_obj, 0.0)
    P, U = hand.fk(Q, fingers)
    Po = np.einsum("bij,bkj->bki", T[:, :3, :3], P) + T[:, None, :3, 3]
    Uo = np.einsum("bij,bkj->bki", T[:, :3, :3], U)
    _, gN = sd(Po.reshape(-1, 3), grad=True)
    gN = gN.reshape(Po.shape)
    gN /= np.maximum(np.linalg.norm(gN, axis=-1, keepdims=True), 1e-12)
    cos = -np.einsum("bki,bki->bk", Uo, gN)
    var = gp.predict(Po.reshape(-1, 3)).cov.reshape(len(T), -1).max(axis=1)
    ok = (depth <= opt.screen_depth_m) & (cos.min(axis=1) >= np.cos(np.radians(opt.screen_angle_deg)))
    if opt.screen_variance is not None:
        ok &= var <= opt.screen_variance
    score = depth + 0.02 * (1.0 - cos).sum(axis=1) + 0.1 * var + 1e-2 * hand.self_collision(Q)
    return ok, score


def _screen_depth(hand, fingers, joints, hand2obj, sd, table_z_obj, clearance_m) -> np.ndarray:
    """(B,) deepest entry of the hand's coarse points (but the contact pads) within ``clearance_m``
    of the object, or below the table (metres, 0 when clear)."""
    surf = hand.surface_points(joints, SCREEN_SPACING_M)
    pts = np.einsum("bij,bpj->bpi", hand2obj[:, :3, :3], surf.points) + hand2obj[:, None, :3, 3]
    pad_bodies = {hand._kin.finger_body[f] for f in fingers}
    names = np.asarray(surf.body_names)[surf.body]
    other = ~np.isin(names, [hand.model.body(b).name for b in pad_bodies])  # the pads' own links: the solve's
    s = sd(pts[:, other].reshape(-1, 3)).reshape(len(joints), -1)
    depth = np.maximum(clearance_m - s.min(axis=1), 0.0)
    if table_z_obj is not None:
        depth = np.maximum(depth, table_z_obj - hand.lowest_points(joints, hand2obj))
    return depth


def closing_seeds(
    gp, hand, n: int, rng: np.random.Generator, sd, *, fingers=None, table_z_obj=None, options=None
):
    """Up to ``n`` seeds ``(hand2obj (b, 4, 4), joints (b, dof), score (b,))`` from ``n``
    sampled approach points (see the module), and one more from each far-side point
    ``options.far_side`` adds, the best first; ``sd`` the GP's grid.

    Per point, ``options.closing_tries`` rolls about the approach and preshapes are closed
    (with ``options.aligned_tries`` two more: the home preshape at the :func:`aligned_rolls`)
    and the best kept. Preshape joints are drawn uniform in the central 60 % of their ranges; the
    flexion joints of the contact fingers close; the other fingers stay at the path's start. A
    closed seed is kept when the screen's depth is at most ``options.screen_depth_m``, every pad
    within ``options.screen_angle_deg`` of the grid's normal and the GP's variance at every pad
    at most ``options.screen_variance`` (eq. 12: a pad far on the unseen side cannot end within
    the cap). ``options`` is a :class:`~gpgrasp.synthesis.SynthesisOptions` (default its defaults).
    """
    from .synthesize import SynthesisOptions

    opt = options or SynthesisOptions()
    fingers = tuple(fingers or hand.contact_fingers)
    ps, ns = _approach_points(gp, int(n), rng, table_z_obj, sd, opt.far_side)
    lo, hi = hand.joint_limits[:, 0], hand.joint_limits[:, 1]
    pre = preshape_joints(hand)
    centre = np.asarray(gp.center_, dtype=np.float64)
    home = lo + CLOSE_FROM * (hi - lo)
    home[pre] = home_preshape(hand)[pre]
    axis = opposition_axis(hand, fingers, home) if opt.aligned_tries else None
    out = []
    for p, nrm in zip(ps, ns, strict=True):
        parts = []
        if opt.aligned_tries:  # the home preshape, closing across the object's narrow side
            for roll in aligned_rolls(hand, fingers, home, gp.surface_points_m, nrm, axis):
                r = _close_one(hand, fingers, sd, _approach_rotation(nrm, roll), p, home, centre)
                if r is not None:
                    parts.append(r)
        for _ in range(opt.closing_tries):
            R = _approach_rotation(nrm, rng.uniform(0.0, 2.0 * np.pi))
            q = lo + CLOSE_FROM * (hi - lo)
            q[pre] = lo[pre] + (hi[pre] - lo[pre]) * (0.2 + 0.6 * rng.random(len(pre)))
            r = _close_one(hand, fingers, sd, R, p, q, centre)
            if r is not None:
                parts.append(r)
        if not parts:
            continue
        T, Q = (np.concatenate(v) for v in zip(*parts, strict=True))
        ok, score = screen_seeds(gp, hand, T, Q, sd, fingers=fingers, table_z_obj=table_z_obj, options=opt)
        if ok.any():
            b = int(np.argmin(np.where(ok, score, np.inf)))
            out.append((T[b], Q[b], float(score[b])))
    out.sort(key=lambda r: r[2])
    if not out:
        return np.zeros((0, 4, 4)), np.zeros((0, hand.dof)), np.zeros(0)
    T, Q, D = zip(*out, strict=True)
    return np.stack(T), np.stack(Q), np.array(D)


def seeding_options(seed: int):
    """Stage 3's options when it seeds the synthesis: degenerate grasps skipped, colliding
    configurations kept (a seed need not be collision-free)."""
    from ..ik import CollisionOptions, ConfigureOptions, ScreenOptions

    return ConfigureOptions(
        screen=ScreenOptions(seed=seed, degenerate="skip"), collision=CollisionOptions(keep_colliding=True)
    )


def stage3_seeds(
    gp,
    hand,
    *,
    table_z_obj=None,
    grasps=None,
    wanted: int = 3,
    signed_distance=None,
    seed: int = 0,
    options=None,
    order=None,
    max_tried: int | None = STAGE3_MAX_TRIED,
):
    """Stage 3's configurations of the contact planner's grasps, colliding ones included.

    ``grasps`` are GraspCandidates, or the number of starts (default 60) of the
    :func:`~gpgrasp.planning.plan_grasps` that plans them; they are configured the smallest
    summed variance first (the pipeline's order) by
    :func:`~gpgrasp.ik.configure_in_groups` until ``wanted`` are realizable (``order``, indices
    into ``grasps``, to configure them in another order), at most ``max_tried`` of them (None:
    all; a seed needs no realizable configuration, and stage 3 costs about 1 s a grasp where
    none is); while fewer than ``wanted`` are realizable, the grasps beyond ``max_tried`` give
    their query's placements (eqs. 23-24, no refinement), screened. A grasp stage 3 kept
    no configuration for (its refinements self-collided or missed the contacts) gives its query's
    placements instead (:func:`planned_placements`), screened by :func:`screen_seeds` (with
    ``options``, a SynthesisOptions) when ``signed_distance`` is given. Returns ``(seeds,
    results)``: a list of HandConfigurations and ``(hand2obj, joints)`` pairs, and stage 3's
    GraspConfigurations.
    """
    from ..ik import configure_in_groups
    from ..planning.planner import PlannerSettings, plan_grasps

    if grasps is None or isinstance(grasps, int):
        starts = check_int("grasps (planner starts)", 60 if grasps is None else grasps, minimum=1)
        k = len(hand.contact_fingers)
        grasps = plan_grasps(gp, PlannerSettings(starts=starts, contacts=k, seed=seed), workers=1).grasps
    grasps = list(grasps)
    if not grasps:
        return [], []
    if order is None:
        order = sorted(range(len(grasps)), key=lambda i: (float(grasps[i].variances.sum()), i))
    order = list(order)
    n_tried = len(order) if max_tried is None else check_int("max_tried", max_tried, minimum=1)
    order, rest = order[:n_tried], order[n_tried:]
    results = configure_in_groups(
        grasps,
        hand,
        gp,
        order,
        wanted,
        signed_distance=signed_distance,
        table_z_obj=table_z_obj,
        options=seeding_options(seed),
    )
    seeds = seeds_from_stage3(gp, hand, results, signed_distance, table_z_obj=table_z_obj, options=options)
    if rest and sum(r.best is not None for r in results) < wanted:
        seeds += _screened_placements(
            gp, hand, [grasps[i] for i in rest], signed_distance, table_z_obj, options
        )
    return seeds, results


def _screened_placements(gp, hand, grasps, signed_distance, table_z_obj, options) -> list:
    """The query's placements (:func:`planned_placements`) of ``grasps`` stage 3 did not try,
    screened as the others (:func:`_screen_placed`)."""
    placed = [c for g in grasps for c in planned_placements(hand, g)]
    return _screen_placed(gp, hand, placed, signed_distance, table_z_obj, options)


def _screen_placed(gp, hand, seeds: list, signed_distance, table_z_obj, options) -> list:
    """``seeds`` without the ``(hand2obj, joints)`` placements :func:`screen_seeds` drops (the
    configurations stage 3 refined are kept as they are; nothing is screened without
    ``signed_distance``)."""
    placed = [i for i, c in enumerate(seeds) if isinstance(c, tuple)]
    if not placed or signed_distance is None:
        return seeds
    T = np.stack([seeds[i][0] for i in placed])
    Q = np.stack([seeds[i][1] for i in placed])
    ok, _ = screen_seeds(gp, hand, T, Q, signed_distance, table_z_obj=table_z_obj, options=options)
    drop = {i for i, keep in zip(placed, ok, strict=True) if not keep}
    return [c for i, c in enumerate(seeds) if i not in drop]


def seeds_from_stage3(gp, hand, results, signed_distance=None, *, table_z_obj=None, options=None) -> list:
    """The synthesis's seeds from stage 3's ``results`` (GraspConfigurations): every
    configuration (colliding ones too), and for a grasp stage 3 kept none for, its query's
    placements (:func:`planned_placements`) screened by :func:`screen_seeds` where
    ``signed_distance`` is given (:func:`stage3_seeds`)."""
    seeds = []
    for r in results:
        if r.configurations:
            seeds += list(r.configurations)
        elif r.degenerate is None:
            seeds += planned_placements(hand, r.grasp)
    return _screen_placed(gp, hand, seeds, signed_distance, table_z_obj, options)


def planned_placements(hand, grasp, per_grasp: int = 2) -> list:
    """The ``per_grasp`` best placements of ``hand`` on a planned grasp by the paper's query:
    every assignment's joints of eq. (23) placed by eq. (24), ranked as stage 3's screen ranks
    them (the largest fingertip error per 5 mm plus the pads' 1 - cos per 0.3)."""
    from ..ik import query_hand, resolve_ik_model
    from ..ik.query import pose_candidates

    model = resolve_ik_model(hand, None, grasp.k)
    try:
        results = query_hand(model, hand, grasp.contacts_m, grasp.normals)
    except ValueError:
        return []
    out = []
    for q in results:
        perm = np.asarray(q.assignment)
        T, err, ang = pose_candidates(
            hand, model.fingers, q.joints[None], grasp.contacts_m[perm], grasp.normals[perm]
        )
        if np.isfinite(T).all():
            score = float(err.max() / 0.005 + (1.0 - np.cos(np.radians(ang))).sum() / 0.3)
            out.append((score, T[0], np.asarray(q.joints, dtype=np.float64)))
    out.sort(key=lambda c: c[0])
    return [(T, q) for _, T, q in out[:per_grasp]]

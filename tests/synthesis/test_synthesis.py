"""Hand-aware synthesis: CasADi kinematics against the hand's FK, every gradient against finite
differences, the returned configurations against the stage-3 collision test, bad input."""

from __future__ import annotations

import copy
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from gpgrasp.execution.controller import force_distribution
from gpgrasp.execution.knowledge import ESTIMATED_MASS_REL_SIGMA, estimate_mass_kg
from gpgrasp.hands import Hand
from gpgrasp.ik.collision import HandClearance, SignedDistanceGrid
from gpgrasp.objects import load_object
from gpgrasp.sensing import sample_surface
from gpgrasp.shape.gpis import GPIS
from gpgrasp.shape.modeling import ViewSpec, model_from_mesh
from gpgrasp.synthesis import SynthesisOptions, closing_seeds, synthesize_grasps
from gpgrasp.synthesis.gp_terms import clearance_terms, normal_uncertainty_terms, pad_terms
from gpgrasp.synthesis.kinematics import HandExpressions, rotation_from_omega
from gpgrasp.synthesis.problem import ROLLING_TANGENCY_DEG, HandGraspNLP


@pytest.fixture(scope="module")
def cylinder_gp():
    obj = load_object("cylinder")
    cloud = sample_surface(obj.mesh, 60, np.random.default_rng(0))
    return GPIS().fit(cloud.points, cloud.normals), float(obj.mesh.bounds[0, 2])


@pytest.mark.parametrize("name", ["barrett", "allegro"])
def test_casadi_fk_equals_hand_fk(name):
    hand = Hand.load(name)
    hx = HandExpressions(hand)
    q = ca.SX.sym("q", hand.dof)
    fr = hx.frames(q)
    P, N = hx.pads(q, hand.fingers, fr)
    L, order = hx.link_points(q, 0.012, frames=fr)
    F = ca.Function("f", [q], [P, N, L])
    lo, hi = hand.joint_limits.T
    for qq in lo + (hi - lo) * np.random.default_rng(1).random((5, hand.dof)):
        p, n, lk = (np.asarray(a) for a in F(qq))
        p0, n0 = hand.fk(qq)
        assert np.abs(p - p0[0]).max() < 1e-9
        assert np.abs(n - n0[0]).max() < 1e-9
        assert np.abs(lk - hand.surface_points(qq, 0.012).points[0][order]).max() < 1e-9


def test_rotation_from_omega_is_a_rotation():
    for w in np.random.default_rng(2).normal(size=(5, 3)):
        R = rotation_from_omega(w)
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(R), 1.0)
    assert np.allclose(rotation_from_omega(np.zeros(3)), np.eye(3))


def test_gp_terms_match_finite_differences(cylinder_gp):
    gp, _ = cylinder_gp
    X = np.random.default_rng(3).normal(size=(4, 3)) * 0.6
    v, J = pad_terms(gp, X)
    d, g = clearance_terms(gp, X)
    h = 1e-6
    for c in range(3):
        e = np.zeros(3)
        e[c] = h
        fd = (pad_terms(gp, X + e)[0] - pad_terms(gp, X - e)[0]) / (2 * h)
        assert np.abs(fd - J[:, :, c]).max() < 1e-5 * max(1.0, np.abs(J).max())
        fdd = (clearance_terms(gp, X + e)[0] - clearance_terms(gp, X - e)[0]) / (2 * h)
        assert np.abs(fdd - g[:, c]).max() < 1e-6
    pr = gp.predict(X, normalized=True)
    assert np.allclose(v[:, 0], pr.d) and np.allclose(v[:, 4], pr.cov) and np.allclose(d, pr.d)


def test_normal_variance_is_normal_std_squared_with_its_gradient(cylinder_gp):
    gp, _ = cylinder_gp
    X = np.random.default_rng(4).normal(size=(5, 3)) * 0.6
    nu, g = normal_uncertainty_terms(gp, X)
    assert np.allclose(nu, gp.predict(X, normalized=True, w_cov=True).normal_std ** 2, rtol=1e-10)
    h = 1e-6
    for c in range(3):
        e = np.zeros(3)
        e[c] = h
        fd = (normal_uncertainty_terms(gp, X + e)[0] - normal_uncertainty_terms(gp, X - e)[0]) / (2 * h)
        assert np.abs(fd - g[:, c]).max() < 1e-5 * max(1.0, np.abs(g).max())


def test_closing_seeds_touch_the_surface_and_pass_the_screen(cylinder_gp):
    gp, table = cylinder_gp
    hand = Hand.load("barrett")
    sd = SignedDistanceGrid.from_gp(gp)
    T, Q, score = closing_seeds(
        gp, hand, 8, np.random.default_rng(0), sd, table_z_obj=table, options=SynthesisOptions()
    )
    assert len(T) >= 2 and np.all(np.diff(score) >= 0)
    checker = HandClearance(hand, sd, table)
    for T0, q0 in zip(T, Q, strict=True):
        P, U = hand.fk(q0, hand.contact_fingers)
        pads = P[0] @ T0[:3, :3].T + T0[:3, 3]
        assert np.abs(sd(pads)).max() < 0.004  # each pad closed onto the grid's surface
        _, g = sd(pads, grad=True)
        cos = -np.einsum("kc,kc->k", U[0] @ T0[:3, :3].T, g / np.linalg.norm(g, axis=1, keepdims=True))
        assert cos.min() >= np.cos(np.radians(60.0)) - 1e-9  # the screen's pad angle
        assert checker.depth(q0, T0, hand.contact_fingers)[2] <= 0.01  # nor under the table


@pytest.mark.parametrize("name", ["barrett", "allegro"])
def test_rolling_pads_roll_on_spheres_and_slide_on_faces(name):
    """At zero pad coordinates the touching point is the pad's nominal point. Elsewhere a rounded
    pad's stays on the sphere of ``pad_radius_m`` about the same centre, its normal tilted by
    atan(|ab|); a flat pad's slides |ab| metres within the face's plane, at the face's normal."""
    hand = Hand.load(name)
    hx = HandExpressions(hand)
    k = len(hand.fingers)
    q, ab = ca.SX.sym("q", hand.dof), ca.SX.sym("ab", 2 * k)
    F = ca.Function("f", [q, ab], list(hx.rolling_pads(q, hand.fingers, ab)))
    specs = [hand.spec.finger(f) for f in hand.fingers]
    r = np.array([s.pad_radius_m for s in specs])[:, None]
    flat = np.array([s.pad_shape == "flat" for s in specs])
    assert flat.all() if name == "barrett" else not flat.any()
    lo, hi = hand.joint_limits.T
    rng = np.random.default_rng(2)
    for qq in lo + (hi - lo) * rng.random((4, hand.dof)):
        p0, n0 = (a[0] for a in hand.fk(qq))
        p, n = (np.asarray(a) for a in F(qq, np.zeros(2 * k)))
        assert np.abs(p - p0).max() < 1e-9 and np.abs(n - n0).max() < 1e-9
        coords = rng.uniform(-0.8, 0.8, 2 * k) * np.where(flat, 0.01, 1.0).repeat(2)
        p, n = (np.asarray(a) for a in F(qq, coords))
        size = np.linalg.norm(coords.reshape(k, 2), axis=1)
        assert np.allclose(np.linalg.norm(n, axis=1), 1.0)
        if flat.any():
            assert np.abs(n - n0).max() < 1e-9 and np.abs(np.einsum("ij,ij->i", p - p0, n0)).max() < 1e-9
            assert np.allclose(np.linalg.norm(p - p0, axis=1), size)
        else:
            assert np.abs((p - r * n) - (p0 - r * n0)).max() < 1e-9  # the same centre
            cos = np.clip(np.einsum("ij,ij->i", n, n0), -1, 1)
            assert np.allclose(np.arccos(cos), np.arctan(size))


@pytest.mark.parametrize("name", ["barrett", "allegro"])
@pytest.mark.parametrize(("closure", "rolling"), [(True, False), (False, False), (True, True)])
def test_nlp_jacobian_matches_finite_differences(cylinder_gp, name, closure, rolling):
    """Pad points, pad normals, link clearance, table, wrench rows, normal cap: the whole chain."""
    gp, table = cylinder_gp
    hand = Hand.load(name)
    opt = SynthesisOptions(max_normal_std_deg=40.0, rolling_pads=rolling)
    nlp = HandGraspNLP(gp, hand, hand.contact_fingers, opt, table, closure=closure)
    lo, hi = hand.joint_limits.T
    T = np.eye(4)
    T[:3, :3] = np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0.0]]).T
    T[:3, 3] = gp.center_ + np.array([0.0, -0.12, 0.0])
    x0, par = nlp.seed_vector(T, (lo + hi) / 2)
    x0[3:6] = [0.1, -0.2, 0.05]
    rng = np.random.default_rng(0)
    x0[6 + hand.dof : nlp.nm] = rng.uniform(-0.5, 0.5, nlp.nab)
    x0[nlp.nm :] = rng.random(nlp.nphi) / (nlp.k * nlp.m)
    _, J = nlp.evaluate(x0[None], par[None])
    h = 1e-6
    fd = np.empty_like(J[0])
    for j in range(nlp.nx):
        e = np.zeros(nlp.nx)
        e[j] = h
        up = nlp.evaluate((x0 + e)[None], par[None], jac=False)[0][0]
        dn = nlp.evaluate((x0 - e)[None], par[None], jac=False)[0][0]
        fd[:, j] = (up - dn) / (2 * h)
    assert np.abs(fd - J[0]).max() < 1e-5 * max(1.0, np.abs(J).max())


@pytest.mark.slow
def test_synthesis_never_returns_a_colliding_configuration(cylinder_gp):
    gp, table = cylinder_gp
    hand = Hand.load("allegro")
    res = synthesize_grasps(gp, hand, table_z_obj=table, options=SynthesisOptions(seeds=3))
    assert res.started <= 3 and len(res.attempts) == res.started  # sampled seeds are screened first
    assert (res.reason is None) == bool(res.grasps)
    checker = HandClearance(hand, SignedDistanceGrid.from_gp(gp), table)
    for g in res.grasps:
        c = g.configurations[0]
        assert not checker.collides(c.joints, c.hand2obj, c.fingers)
        assert not hand.self_collision(c.joints)[0]
        assert max(c.synthesis["pad_distance_m"]) <= 0.002
        assert gp.surface_distance_m(g.grasp.contacts_m).max() <= 0.002
        # every geom's exact lowest point above the table by the solve's margin (less its tolerance)
        assert hand.lowest_points(c.joints, c.hand2obj)[0] >= table + 0.75 * SynthesisOptions().table_margin_m


@pytest.mark.slow
def test_rolling_pads_put_the_contact_where_the_rolling_pad_touches(cylinder_gp):
    """With ``rolling_pads`` the planned contact is the point the execution's rolling x_c reports
    at the configured joints (the pad's centre plus its radius along the push, -n), and the pad's
    sphere is tangent to the GP surface there: no farther apart than the 2 degree tangency allows."""
    gp, table = cylinder_gp
    hand = Hand.load("allegro")
    opt = SynthesisOptions(seeds=8, rolling_pads=True)
    res = synthesize_grasps(gp, hand, table_z_obj=table, options=opt)
    assert res.grasps, res.reason
    r = np.array([hand.spec.finger(f).pad_radius_m for f in hand.contact_fingers])[:, None]
    for g in res.grasps:
        c = g.configurations[0]
        tips, U = (a[0] for a in hand.fk(c.joints, c.fingers))
        R, t = c.hand2obj[:3, :3], c.hand2obj[:3, 3]
        x_d = (g.grasp.contacts_m - t) @ R
        push = -(g.grasp.normals @ R)
        x_c = tips - r * U + r * push
        assert np.linalg.norm(x_c - x_d, axis=1).max() <= 2 * 0.012 * np.sin(np.radians(1.0)) + 3e-4
        # the nominal pad against the surface: its tilt on the pad and the tangency's tolerance
        assert c.pad_angle_deg.max() <= opt.pad_angle_deg + ROLLING_TANGENCY_DEG + 0.5


def test_object_too_large_is_a_value_error():
    obj = load_object("sphere")
    cloud = sample_surface(obj.mesh, 60, np.random.default_rng(0))
    gp = GPIS().fit(cloud.points * 20.0, cloud.normals)  # a 2 m ball
    with pytest.raises(ValueError, match="too large"):
        synthesize_grasps(gp, "barrett", options=SynthesisOptions(seeds=1))


def test_no_seed_gives_an_empty_result_with_its_reason(cylinder_gp):
    gp, table = cylinder_gp
    res = synthesize_grasps(gp, "barrett", table_z_obj=table, options=SynthesisOptions(seeds=0))
    assert res.grasps == () and "no seed" in res.reason


def test_bad_options_are_value_errors():
    with pytest.raises(ValueError):
        SynthesisOptions(max_pad_angle_deg=95.0)
    with pytest.raises(ValueError):
        SynthesisOptions(seeds=-1)
    with pytest.raises(ValueError, match="rank"):
        SynthesisOptions(rank="best")
    with pytest.raises(ValueError, match="normal_margin_sigmas"):
        SynthesisOptions(normal_margin_sigmas=-1.0)
    with pytest.raises(ValueError, match="hold_mu"):
        SynthesisOptions(hold_mu=0.0)
    for bad in (0.0, -0.001, float("nan")):
        with pytest.raises(ValueError, match="normal_spread_m"):
            SynthesisOptions(normal_spread_m=bad)
    for bad in (0.0, 200.0, float("nan")):
        with pytest.raises(ValueError, match="max_normal_spread_deg"):
            SynthesisOptions(max_normal_spread_deg=bad)
    for bad in (-1.0, float("nan"), 40.0):  # 40 degrees: beyond the cone of mu 0.8 itself
        with pytest.raises(ValueError, match="normal_margin_deg"):
            SynthesisOptions(normal_margin_deg=bad)
    for bad in (-0.1, 1.5, float("nan")):
        with pytest.raises(ValueError, match="far_side"):
            SynthesisOptions(far_side=bad)
    with pytest.raises(ValueError, match="aligned_tries"):
        SynthesisOptions(aligned_tries=1)
    for bad in (-0.01, float("nan")):
        with pytest.raises(ValueError, match="retry_back_m"):
            SynthesisOptions(retry_back_m=bad)
    for bad in (-0.1, 1.5, float("nan")):
        with pytest.raises(ValueError, match="retry_open"):
            SynthesisOptions(retry_open=bad)
    for bad in (-0.1, float("nan")):
        with pytest.raises(ValueError, match="joint_margin_rad"):
            SynthesisOptions(joint_margin_rad=bad)
    with pytest.raises(ValueError, match="retry_nfev"):
        SynthesisOptions(retry_nfev=0)


def test_normal_margin_narrows_the_solve_cones_robustly():
    """The solve's friction with a cone margin is the narrowed cone's: every edge of its 8-edge
    cone about a normal tilted by the margin stays inside the 8-edge cone of mu about the first
    normal (any tangent bases), and no margin leaves mu as it is."""
    from gpgrasp.planning.wrenches import friction_cone_edges

    assert SynthesisOptions(normal_margin_deg=0.0).solve_mu == 0.8
    assert SynthesisOptions().solve_mu < 0.8  # the default: 3 degrees
    opt = SynthesisOptions(normal_margin_deg=3.0)
    assert opt.solve_mu < 0.8
    rng = np.random.default_rng(3)
    n = np.array([0.0, 0.0, 1.0])
    half = np.arctan(0.8 * np.cos(np.pi / 8))  # the 8-edge cone's inscribed half-angle
    for _ in range(20):
        axis = rng.normal(size=3)
        axis -= axis @ n * n
        axis /= np.linalg.norm(axis)
        a = np.radians(3.0)
        n2 = np.cos(a) * n + np.sin(a) * axis
        edges = friction_cone_edges(n2[None], opt.solve_mu, 8)[0]
        edges = edges / np.linalg.norm(edges, axis=1, keepdims=True)
        assert np.all(np.arccos(np.clip(-(edges @ n), -1, 1)) <= half + 1e-9)  # edges point in


@pytest.mark.slow
def test_narrowed_cones_and_the_hold_ranking(cylinder_gp):
    """Cones narrowed by the normals' uncertainty keep a subset of the passing solves (the same
    solves, a stricter test); the hold ranking orders the kept ones by eq. (28)'s largest force."""
    gp, table = cylinder_gp
    base = dict(seeds=3, max_configurations=10, plan_approach=False, max_normal_spread_deg=None)
    plain = synthesize_grasps(gp, "allegro", table_z_obj=table, options=SynthesisOptions(**base))
    robust = synthesize_grasps(
        gp, "allegro", table_z_obj=table, options=SynthesisOptions(normal_margin_sigmas=3.0, **base)
    )
    assert plain.started > 0 and any(a["passed"] for a in plain.attempts)
    assert [a["closure"] for a in plain.attempts] == [a["closure"] for a in robust.attempts]
    assert all(a["passed"] <= b["passed"] for a, b in zip(robust.attempts, plain.attempts, strict=True))
    assert all(len(a["normal_std_deg"]) == 3 for a in robust.attempts)
    # a cap on the normal's turn within 5 mm of each pad: a subset again, the turn recorded
    for cap in (30.0, 5.0):
        spread = synthesize_grasps(
            gp,
            "allegro",
            table_z_obj=table,
            options=SynthesisOptions(**{**base, "max_normal_spread_deg": cap}),
        )
        assert [a["closure"] for a in plain.attempts] == [a["closure"] for a in spread.attempts]
        for a, b in zip(spread.attempts, plain.attempts, strict=True):
            assert len(a["normal_spread_deg"]) == 3 and b["normal_spread_deg"] is None
            assert a["passed"] == (b["passed"] and max(a["normal_spread_deg"]) <= cap)
    held = synthesize_grasps(gp, "allegro", table_z_obj=table, options=SynthesisOptions(rank="hold", **base))
    forces = [g.configurations[0].synthesis["hold_force_n"] for g in held.grasps]
    finite = [f for f in forces if f is not None]
    assert finite == sorted(finite) and forces[: len(finite)] == finite  # those that cannot hold last
    # a held grasp's distribution is one a trial's robot would ask: at the assumed mu 0.5, else at
    # the planner's 0.8, within what each finger's actuators push at its configured joints
    hand = Hand.load("allegro")
    for g in held.grasps:
        cfg = g.configurations[0]
        mu = cfg.synthesis["hold_mu"]
        assert (mu is None) == (cfg.synthesis["hold_force_n"] is None)
        push = -(g.grasp.normals @ cfg.hand2obj[:3, :3])  # the normals into the palm frame
        limits = hand.fingertip_force_limits(cfg.joints, cfg.fingers, push)
        assert np.array_equal(
            limits, hand.contact_force_limits(cfg.joints, cfg.fingers, cfg.hand2obj, g.grasp.normals)
        )
        dists = []
        for m in (0.5, 0.8):
            try:
                f = force_distribution(
                    g.grasp.contacts_m,
                    g.grasp.normals,
                    mass_kg=estimate_mass_kg(gp),
                    mu=m,
                    com_m=gp.center_,
                    mass_rel_sigma=ESTIMATED_MASS_REL_SIGMA,
                ).f_d
            except ValueError:
                f = None
            dists.append(f if f is not None and np.all(f <= limits) else None)
        if mu is None:
            assert dists == [None, None]
        else:
            f = dists[0] if mu == 0.5 else dists[1]
            assert (mu == 0.5) == (dists[0] is not None)
            assert f is not None and np.isclose(np.max(f), cfg.synthesis["hold_force_n"])
    # held_variance: the same grasps, those that can hold first, each group by summed variance
    hv = synthesize_grasps(
        gp, "allegro", table_z_obj=table, options=SynthesisOptions(rank="held_variance", **base)
    )
    key = [
        (g.configurations[0].synthesis["hold_force_n"] is None, float(np.sum(g.grasp.variances)))
        for g in hv.grasps
    ]
    assert key == sorted(key) and len(hv.grasps) == len(held.grasps)


def test_the_normal_turn_cap_spares_flat_pads():
    """A flat pad meets a convex surface with its own face's normal, so the cap on the GP normal's
    turn near a pad leaves the Barrett's (flat pads) passing solves as they are, turn recorded;
    the Allegro's pads are rounded and capped."""
    from gpgrasp.synthesis.synthesize import _rounded_pads

    assert not _rounded_pads(Hand.load("barrett"), Hand.load("barrett").contact_fingers).any()
    assert _rounded_pads(Hand.load("allegro"), Hand.load("allegro").contact_fingers).all()
    obj = load_object("sphere")
    gp = model_from_mesh(obj.mesh, ViewSpec(view="partial"), rng=np.random.default_rng(0), evaluate=False).gp
    base = dict(seeds=6, max_configurations=10, plan_approach=False)
    plain = synthesize_grasps(
        gp, "barrett", table_z_obj=0.0, options=SynthesisOptions(**base, max_normal_spread_deg=None)
    )
    capped = synthesize_grasps(
        gp, "barrett", table_z_obj=0.0, options=SynthesisOptions(**base, max_normal_spread_deg=5.0)
    )
    assert any(a["passed"] for a in plain.attempts)
    assert [a["passed"] for a in capped.attempts] == [a["passed"] for a in plain.attempts]
    turns = [max(a["normal_spread_deg"]) for a in capped.attempts if a["passed"]]
    assert turns and max(turns) > 5.0  # passing although the surface turns beyond the cap


def test_cone_weights_of_the_projection_balance_a_balanced_set(cylinder_gp):
    """Variable projection's phi: within its bounds, and W phi = 0 where a balancing phi exists."""
    gp, table = cylinder_gp
    hand = Hand.load("allegro")
    nlp = HandGraspNLP(gp, hand, hand.contact_fingers, SynthesisOptions(), table)
    n = nlp.k * nlp.m
    rng = np.random.default_rng(5)
    W = rng.normal(size=(6, n))
    phi0 = rng.uniform(nlp.phi_min, 2.0 / n, size=n)
    phi0 /= phi0.sum()
    W[:, -1] -= W @ phi0 / phi0[-1]  # now W phi0 = 0
    phi = nlp._phi_star(W)
    assert phi.min() >= nlp.phi_min - 1e-12 and abs(phi.sum() - 1.0) < 1e-6
    assert np.linalg.norm(W @ phi) < 1e-6 * np.linalg.norm(W)


def test_pipeline_planner_is_checked():
    from gpgrasp.experiments.pipeline import Pipeline

    assert Pipeline(planner="hand").planner == "hand"
    with pytest.raises(ValueError, match="planner"):
        Pipeline(planner="synthesis")


def test_a_reused_nlp_gives_the_same_syntheses(cylinder_gp):
    """The NLP cache (same hand, options, table and normalization) changes no result; an updated
    GP (same normalization) gets the cached kinematics with its own posterior."""
    from gpgrasp.synthesis import synthesize as S

    gp, table = cylinder_gp
    hand = Hand.load("allegro")
    opts = SynthesisOptions(seeds=6, max_configurations=5, plan_approach=False, max_nfev=10)
    S._NLP_CACHE.clear()
    fresh = synthesize_grasps(gp, hand, table_z_obj=table, options=opts, seed=0)
    assert fresh.started > 0 and len(S._NLP_CACHE) == 1
    again = synthesize_grasps(gp, hand, table_z_obj=table, options=opts, seed=0)
    assert len(S._NLP_CACHE) == 1
    for a, b in zip(fresh.attempts, again.attempts, strict=True):
        assert a["pad_distance_m"] == b["pad_distance_m"] and a["passed"] == b["passed"]
    touched = copy.deepcopy(gp)
    touched.update(gp.surface_points_m[:2] + 0.002 * gp.normals_[:2], gp.normals_[:2])
    assert np.array_equal(touched.center_, gp.center_) and touched.scale_ == gp.scale_
    nlp = S._nlp_for(touched, hand, tuple(hand.contact_fingers), opts, table)
    assert nlp.gp is touched and len(S._NLP_CACHE) == 1


def test_opposition_axis_is_the_axis_the_hand_closes_across():
    """The Barrett's finger 3 closes against fingers 1 and 2 along the palm's y; the Allegro's
    thumb against its index and middle fingers, from below the index towards the middle."""
    from gpgrasp.synthesis.seeds import (
        CLOSE_FROM,
        CLOSE_STEPS,
        _closing_path,
        home_preshape,
        opposition_axis,
        preshape_joints,
    )

    for name, expected in (("barrett", [0.0, 1.0]), ("allegro", None)):
        hand = Hand.load(name)
        lo, hi = hand.joint_limits.T
        q = lo + CLOSE_FROM * (hi - lo)
        pre = preshape_joints(hand)
        q[pre] = home_preshape(hand)[pre]
        a = opposition_axis(hand, tuple(hand.contact_fingers), q)
        assert np.isclose(np.linalg.norm(a), 1.0)
        if expected is not None:
            assert abs(abs(a @ expected) - 1.0) < 1e-9
        else:  # half closed, the thumb's pad to the fingers' lies along the axis within 30 degrees
            J, _ = _closing_path(hand, tuple(hand.contact_fingers), q)
            P, _ = hand.fk(J[CLOSE_STEPS // 2], hand.contact_fingers)
            d = P[0, 1:, :2].mean(axis=0) - P[0, 0, :2]
            assert abs(a @ d) / np.linalg.norm(d) > np.cos(np.radians(30.0))
    assert np.all(home_preshape(Hand.load("allegro")) >= Hand.load("allegro").joint_limits[:, 0])


def test_aligned_rolls_put_the_opposition_across_the_narrow_side():
    """A slab 10 cm by 4 cm seen along z: the narrow direction is its 4 cm side, whatever the
    slab's turn about z, and both aligned rolls put the hand's opposition axis along it."""
    from gpgrasp.synthesis.seeds import (
        _approach_rotation,
        aligned_rolls,
        home_preshape,
        narrow_direction,
        opposition_axis,
    )

    rng = np.random.default_rng(5)
    hand = Hand.load("barrett")
    q = home_preshape(hand)
    fingers = tuple(hand.contact_fingers)
    a = opposition_axis(hand, fingers, q)
    for turn in (0.0, 0.7, 2.0):
        c, s = np.cos(turn), np.sin(turn)
        long_ax, short_ax = np.array([c, s, 0.0]), np.array([-s, c, 0.0])
        uv = rng.uniform(-1, 1, (400, 2)) * [0.05, 0.02]
        P = uv[:, :1] * long_ax + uv[:, 1:] * short_ax + rng.normal(0, 0.002, (400, 1)) * [0, 0, 1]
        normal = np.array([0.0, 0.0, 1.0])
        u = narrow_direction(P, normal)
        assert abs(abs(u @ short_ax) - 1.0) < 0.01
        for roll in aligned_rolls(hand, fingers, q, P, normal):
            R = _approach_rotation(normal, roll)
            assert abs(abs((R[:, :2] @ a) @ short_ax) - 1.0) < 0.01


def test_far_side_point_is_where_the_line_leaves_the_object(cylinder_gp):
    """Through the cylinder (radius 35 mm) from a side point along its inward normal: the line
    leaves it on the opposite side, with the outward normal there; a line that misses gives None."""
    from gpgrasp.synthesis.seeds import far_side_point

    gp, _ = cylinder_gp
    sd = SignedDistanceGrid.from_gp(gp)
    p, n = np.array([0.035, 0.0, 0.06]), np.array([1.0, 0.0, 0.0])
    q, m = far_side_point(sd, p, n)
    assert abs(q[0] + 0.035) < 0.006 and abs(q[1]) < 0.006 and abs(q[2] - 0.06) < 1e-9
    assert m @ -n > np.cos(np.radians(20.0))
    assert far_side_point(sd, np.array([0.3, 0.0, 0.06]), np.array([0.0, 1.0, 0.0])) is None


def test_aligned_tries_find_the_barretts_side_grasp_of_the_cylinder():
    """On the whole cylinder (a full view) the Barrett closes its pads round the side only with
    fingers 1 and 2 side by side and the palm's y across the axis: the aligned tries find such
    seeds from more approach points than the random ones alone (seeded; several seeds)."""
    obj = load_object("cylinder")
    cloud = sample_surface(obj.mesh, 200, np.random.default_rng(0))
    gp = GPIS().fit(cloud.points, cloud.normals)
    sd = SignedDistanceGrid.from_gp(gp)
    hand = Hand.load("barrett")
    counts = {}
    for aligned in (False, True):
        opt = SynthesisOptions(aligned_tries=aligned)
        counts[aligned] = sum(
            len(closing_seeds(gp, hand, 12, np.random.default_rng(s), sd, table_z_obj=0.0, options=opt)[0])
            for s in range(3)
        )
    assert counts[True] >= counts[False] + 2, counts


def test_far_side_approaches_come_after_the_seen_ones(cylinder_gp):
    """``far_side`` 1: every sampled seen point also gives its far side's point, after the seen
    ones, facing away from it; 0 draws exactly the seen points (and the same random stream)."""
    from gpgrasp.synthesis.seeds import _approach_points

    gp, table = cylinder_gp
    sd = SignedDistanceGrid.from_gp(gp)
    P0, N0 = _approach_points(gp, 10, np.random.default_rng(3), table, sd, 0.0)
    P1, N1 = _approach_points(gp, 10, np.random.default_rng(3), table, sd, 1.0)
    assert len(P0) == 10 and np.array_equal(P1[:10], P0) and np.array_equal(N1[:10], N0)
    assert len(P1) > 10 and np.all(N1[10:, 2] > -0.3)  # none facing under the table
    side = np.abs(N0[:, 2]) < 0.5  # the cylinder's side: its far point lies across the axis
    assert side.any()
    for p, n in zip(P0[side], N0[side], strict=True):
        d = np.linalg.norm(P1[10:] - (p - 0.07 * n), axis=1).min()
        assert d < 0.01  # across the 7 cm cylinder along the inward normal


@pytest.mark.parametrize("name", ["barrett", "allegro"])
def test_backed_off_moves_the_palm_back_and_opens_the_flexion_joints(cylinder_gp, name):
    """The retry's start: the palm ``back_m`` back along its approach axis (metres, whatever the
    GP's normalization), the preshape joints kept, every other joint the given fraction of the
    way to its lower limit; the cone weights unchanged."""
    from gpgrasp.synthesis.seeds import preshape_joints

    gp, table = cylinder_gp
    hand = Hand.load(name)
    nlp = HandGraspNLP(gp, hand, tuple(hand.contact_fingers), SynthesisOptions(), table)
    lo, hi = hand.joint_limits[:, 0], hand.joint_limits[:, 1]
    q = lo + 0.6 * (hi - lo)
    T = np.eye(4)
    T[:3, :3] = rotation_from_omega(np.array([0.3, -0.2, 0.1]), np.eye(3))
    T[:3, 3] = np.asarray(gp.center_) + np.array([0.0, 0.0, 0.15])
    x, par = nlp.seed_vector(T, q)
    keep = preshape_joints(hand)
    y = nlp.backed_off(x, par, 0.02, 0.3, keep)
    T0, T1 = nlp.pose(x, par), nlp.pose(y, par)
    np.testing.assert_allclose(T1[:3, 3], T0[:3, 3] - 0.02 * T0[:3, 2], atol=1e-12)
    np.testing.assert_allclose(T1[:3, :3], T0[:3, :3], atol=1e-12)
    q1 = y[6 : 6 + hand.dof]
    flex = np.setdiff1d(np.arange(hand.dof), keep)
    np.testing.assert_allclose(q1[keep], q[keep], atol=1e-12)
    np.testing.assert_allclose(q1[flex], q[flex] - 0.3 * (q[flex] - lo[flex]), atol=1e-12)
    np.testing.assert_array_equal(y[6 + hand.dof :], x[6 + hand.dof :])
    assert np.array_equal(nlp.backed_off(x, par, 0.0, 0.0, keep), np.clip(x, nlp.lbx, nlp.ubx))


def test_a_retry_runs_only_after_a_solve_short_of_the_surface_or_in_it(cylinder_gp):
    """``retry_back_m`` (2 cm, the default; off for the first run here): a solve that ends
    colliding or with a pad off the surface is solved once more from its end backed off, and the
    better of the two kept (its seconds and evaluations count both); a solve that reached the
    surface is never retried, and off nothing is."""
    from gpgrasp.synthesis.synthesize import _reached

    gp, table = cylinder_gp
    hand = Hand.load("barrett")
    base = SynthesisOptions(
        seeds=10, max_configurations=10, plan_approach=False, max_nfev=3, retry_back_m=0.0
    )
    off = synthesize_grasps(gp, hand, table_z_obj=table, options=base, seed=3)
    on = synthesize_grasps(gp, hand, table_z_obj=table, options=replace(base, retry_back_m=0.02), seed=3)
    assert off.started == on.started > 0
    assert not any(a["retried"] for a in off.attempts)
    first_short = [not _reached(a, base) for a in off.attempts]
    assert any(first_short), "the test needs a first solve short of the surface (max_nfev 3)"
    for a, b, short in zip(off.attempts, on.attempts, first_short, strict=True):
        assert b["retried"] == short
        if not short:  # the same solve, untouched
            assert b["pad_distance_m"] == a["pad_distance_m"] and b["evaluations"] == a["evaluations"]
        else:  # the kept one: the first, or a retry that passed or reached the surface
            assert b["evaluations"] > a["evaluations"]
            assert b["passed"] >= a["passed"] and _reached(b, base) >= _reached(a, base)
    assert sum(_reached(b, base) for b in on.attempts) >= sum(_reached(a, base) for a in off.attempts)


@pytest.mark.parametrize("name", ["allegro", "barrett"])
def test_the_joint_margin_narrows_only_the_contact_fingers_own_joints(cylinder_gp, name):
    """``joint_margin_rad``: the bounds of each contact finger's exclusive joints (those the
    execution closes it with) lie that far inside the hand's limits, to the range's middle where
    it is narrower; every other joint (the Barrett's spread, the Allegro's ring) keeps its limits;
    0 is the hand's limits; seeds start inside the narrowed bounds."""
    from gpgrasp.ik.approach import exclusive_joints

    gp, table = cylinder_gp
    hand = Hand.load(name)
    fingers = tuple(hand.contact_fingers)
    lo, hi = hand.joint_limits[:, 0], hand.joint_limits[:, 1]
    plain = HandGraspNLP(gp, hand, fingers, SynthesisOptions(), table)
    np.testing.assert_array_equal(plain.q_lo, lo)
    np.testing.assert_array_equal(plain.q_hi, hi)
    nlp = HandGraspNLP(gp, hand, fingers, SynthesisOptions(joint_margin_rad=0.15), table)
    own = np.concatenate(exclusive_joints(hand, fingers)).astype(int)
    rest = np.setdiff1d(np.arange(hand.dof), own)
    assert len(own) and (name == "allegro" or len(rest))
    mid = 0.5 * (lo + hi)
    np.testing.assert_allclose(nlp.q_lo[own], np.minimum(lo[own] + 0.15, mid[own]), atol=1e-15)
    np.testing.assert_allclose(nlp.q_hi[own], np.maximum(hi[own] - 0.15, mid[own]), atol=1e-15)
    np.testing.assert_array_equal(nlp.q_lo[rest], lo[rest])
    np.testing.assert_array_equal(nlp.q_hi[rest], hi[rest])
    np.testing.assert_array_equal(nlp.lbx[6 : 6 + hand.dof], nlp.q_lo)
    np.testing.assert_array_equal(nlp.ubx[6 : 6 + hand.dof], nlp.q_hi)
    x, _ = nlp.seed_vector(np.eye(4), hi)  # a seed on the upper limits starts inside
    np.testing.assert_array_equal(x[6 : 6 + hand.dof], nlp.q_hi)
    wide = HandGraspNLP(gp, hand, fingers, SynthesisOptions(joint_margin_rad=10.0), table)
    np.testing.assert_array_equal(wide.q_lo[own], mid[own])
    np.testing.assert_array_equal(wide.q_hi[own], mid[own])


def test_synthesized_joints_keep_the_margin(cylinder_gp):
    """Every attempt's joints, passed or not, lie within the narrowed bounds."""
    from gpgrasp.ik.approach import exclusive_joints

    gp, table = cylinder_gp
    hand = Hand.load("allegro")
    opts = SynthesisOptions(seeds=6, max_configurations=10, plan_approach=False, joint_margin_rad=0.12)
    res = synthesize_grasps(gp, hand, table_z_obj=table, options=opts, seed=1)
    assert res.started > 0 and res.grasps
    lo, hi = hand.joint_limits[:, 0], hand.joint_limits[:, 1]
    for g in res.grasps:
        cfg = g.configurations[0]
        own = np.concatenate(exclusive_joints(hand, cfg.fingers)).astype(int)
        q = np.asarray(cfg.joints)[own]
        assert np.all(q >= lo[own] + 0.12 - 1e-9) and np.all(q <= hi[own] - 0.12 + 1e-9)

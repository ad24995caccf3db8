"""Refinement (Sec. 6.3): the fast kinematics, the LM Jacobian, both methods, limits."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from gpgrasp.hands.mj_kinematics import HandKinematics
from gpgrasp.ik.refine import (
    POSITION_SCALE_M,
    RefineOptions,
    _pose,
    refine_configuration,
    residual_jacobian,
)


@pytest.fixture(params=["barrett", "allegro", "leap"])
def hand(request, barrett, allegro, leap):
    return {"barrett": barrett, "allegro": allegro, "leap": leap}[request.param]


def test_fast_kinematics_equals_fk(hand, rng):
    fingers = hand.contact_fingers
    kin = HandKinematics(hand, fingers)
    lo, hi = hand.joint_limits.T
    q = lo + (hi - lo) * rng.random((20, hand.dof))
    tips, _ = hand.fk(q, fingers)
    for b in range(20):
        np.testing.assert_allclose(kin.tips(q[b]), tips[b], atol=1e-12)


def test_residual_jacobian_against_finite_differences(hand, rng, random_transform):
    fingers = hand.contact_fingers
    idx = np.array(sorted({int(i) for f in fingers for i in hand.finger_joint_indices(f)}))
    kin = HandKinematics(hand, fingers)
    lo, hi = hand.joint_limits.T
    q = lo + (hi - lo) * (0.2 + 0.6 * rng.random(hand.dof))
    T = random_transform(rng)
    P = rng.normal(scale=0.05, size=(len(fingers), 3))
    c = P.mean(0)
    r0, J = residual_jacobian(hand, kin, q, T, P, c, idx, fingers)

    def res(dx):
        qq = q.copy()
        qq[idx] += dx[6:]
        TT = _pose(T, c, POSITION_SCALE_M * dx[:3], dx[3:6])
        return (kin.tips(qq) @ TT[:3, :3].T + TT[:3, 3] - P).reshape(-1)

    np.testing.assert_allclose(res(np.zeros(J.shape[1])), r0, atol=1e-15)
    eps = 1e-6
    J_fd = np.column_stack([(res(eps * e) - res(-eps * e)) / (2 * eps) for e in np.eye(J.shape[1])])
    np.testing.assert_allclose(J, J_fd, atol=1e-8)


def _perturbed_problem(hand, rng, random_transform, joint_noise=0.15, shift_m=0.01):
    fingers = hand.contact_fingers
    lo, hi = hand.joint_limits.T
    q_true = lo + (hi - lo) * (0.1 + 0.8 * rng.random(hand.dof))
    tips, _ = hand.fk(q_true, fingers)
    T = random_transform(rng)
    P = tips[0] @ T[:3, :3].T + T[:3, 3]
    q0 = hand.clip(q_true + rng.normal(scale=joint_noise, size=hand.dof))[0]
    T0 = T.copy()
    T0[:3, 3] += rng.normal(scale=shift_m, size=3)
    return fingers, P, q0, T0


def test_lm_reaches_reachable_contacts(hand, rng, random_transform):
    kin = HandKinematics(hand, hand.contact_fingers)
    for _ in range(5):
        fingers, P, q0, T0 = _perturbed_problem(hand, rng, random_transform)
        r = refine_configuration(kin, q0, T0, P, fingers, options=RefineOptions(method="lm"))
        assert r.error_before_m.max() > 1e-3
        assert r.error_after_m.max() < 1e-5  # the contacts are exactly reachable
        assert r.improved and r.method == "lm"
        hand.check_joints(r.joints)  # within the limits
        R = r.hand2obj[:3, :3]
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)


def test_cobyla_improves_and_keeps_limits(barrett, rng, random_transform):
    fingers, P, q0, T0 = _perturbed_problem(barrett, rng, random_transform)
    r = refine_configuration(barrett, q0, T0, P, fingers, options=RefineOptions(method="cobyla", maxiter=400))
    assert r.error_after_m.sum() < 0.5 * r.error_before_m.sum()
    barrett.check_joints(r.joints)
    assert r.evaluations <= 400


def test_refinement_never_increases_the_error(allegro, rng, random_transform):
    """Unreachable contacts (too far apart): whatever the optimizer does, the error does not grow."""
    fingers, P, q0, T0 = _perturbed_problem(allegro, rng, random_transform)
    P = (P - P.mean(0)) * 3.0 + P.mean(0)
    for method in ("lm", "cobyla"):
        r = refine_configuration(
            allegro, q0, T0, P, fingers, options=RefineOptions(method=method, maxiter=60)
        )
        assert r.error_after_m.sum() <= r.error_before_m.sum()
        if not r.improved:
            np.testing.assert_array_equal(r.joints, q0)
            np.testing.assert_array_equal(r.hand2obj, T0)


def test_only_the_given_joints_move(allegro, rng, random_transform):
    fingers, P, q0, T0 = _perturbed_problem(allegro, rng, random_transform)
    r = refine_configuration(allegro, q0, T0, P, fingers, joint_index=[0, 1, 4, 5])
    moved = np.flatnonzero(r.joints != q0)
    assert set(moved) <= {0, 1, 4, 5}


def test_bad_input(barrett):
    q = barrett.zero_pose
    P = np.array([[0.0, 0.0, 0.1], [0.05, 0.0, 0.1], [0.0, 0.05, 0.1]])
    f = barrett.contact_fingers
    with pytest.raises(ValueError, match="method must be one of"):
        refine_configuration(barrett, q, np.eye(4), P, f, options=RefineOptions(method="bfgs"))
    with pytest.raises(ValueError, match="outside the limits"):
        refine_configuration(barrett, q - 1.0, np.eye(4), P, f)
    with pytest.raises(ValueError, match="4x4"):
        refine_configuration(barrett, q, np.eye(3), P, f)
    with pytest.raises(ValueError, match=r"contacts_m must be finite \(3, 3\)"):
        refine_configuration(barrett, q, np.eye(4), P[:2], f)
    bad = P.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="contacts_m must be finite"):
        refine_configuration(barrett, q, np.eye(4), bad, f)


# ----------------------------------------------------------------------------- alignment, clearance
def _sphere_sd(centre, radius):
    """An analytic signed distance (the refinement's interface: grad=True gives the gradient)."""
    c = np.asarray(centre, dtype=np.float64)

    def sd(x, grad=False):
        v = np.asarray(x) - c
        n = np.linalg.norm(v, axis=1)
        return (n - radius, v / n[:, None]) if grad else n - radius

    return sd


def test_problem_jacobian_against_finite_differences(hand, rng):
    """Every residual (fingertips, alignment, object clearance, table, self-contact) at once."""
    from gpgrasp.ik.refine import RefinementProblem

    fingers = hand.contact_fingers
    kin = HandKinematics(hand, fingers, spacing_m=0.01)
    idx = np.arange(hand.dof)
    lo, hi = hand.joint_limits.T
    checked = 0
    for _ in range(20):
        q = lo + (hi - lo) * (0.2 + 0.6 * rng.random(hand.dof))
        T = np.eye(4)
        T[:3, 3] = [0.0, 0.0, 0.05]
        P = rng.normal(scale=0.03, size=(3, 3)) + np.array([0.0, 0.0, 0.1])
        N = rng.normal(size=(3, 3))
        N /= np.linalg.norm(N, axis=1, keepdims=True)
        pr = RefinementProblem(
            kin,
            P,
            idx,
            normals=N,
            signed_distance=_sphere_sd([0.0, 0.0, 0.08], 0.04),  # holds the palm
            table_z_obj=0.03,
            options=RefineOptions(
                clearance_m=0.005,
                self_margin_m=0.01 if hand.name == "barrett" else None,  # see test_mj_kinematics
            ),
        )
        r0, J = pr.residual_jacobian(q, T)
        terms = pr.terms(q, T)
        assert r0 @ r0 == pytest.approx(sum(terms.values()))

        def res(dx, q=q, T=T, pr=pr):
            qq = q.copy()
            qq[idx] += dx[6:]
            return pr.residual(qq, _pose(T, pr.c, POSITION_SCALE_M * dx[:3], dx[3:6]))

        eps = 1e-7
        cols = [(res(eps * e), res(-eps * e)) for e in np.eye(J.shape[1])]
        if any(len(a) != len(r0) or len(b) != len(r0) for a, b in cols):
            continue  # a hinge switched within eps
        J_fd = np.column_stack([(a - b) / (2 * eps) for a, b in cols])
        np.testing.assert_allclose(J, J_fd, atol=1e-6)
        assert terms["object"] > 0 and terms["table"] > 0  # the hinges are active
        checked += 1
        if checked == 3:
            break
    assert checked == 3


def test_alignment_weight_ten_degrees_weigh_a_millimetre_and_a_half(barrett):
    from gpgrasp.ik.refine import ALIGN_WEIGHT_M, RefinementProblem

    fingers = barrett.contact_fingers
    kin = HandKinematics(barrett, fingers)
    q = np.array([0.5, 1.0, 1.0, 1.0])
    st = kin.state(q, surface=False)
    N = -st.normals.copy()  # the contacts' outward normals: the pads face straight in
    axis = np.cross(N[0], [1.0, 0.0, 0.0])
    axis /= np.linalg.norm(axis)
    N[0] = Rotation.from_rotvec(np.radians(10.0) * axis).apply(N[0])  # 10 degrees off
    pr = RefinementProblem(kin, st.tips, np.arange(4), normals=N)
    terms = pr.terms(q, np.eye(4))
    assert terms["tips"] == pytest.approx(0.0, abs=1e-24)
    assert np.sqrt(terms["alignment"]) == pytest.approx(ALIGN_WEIGHT_M * 2 * np.sin(np.radians(5.0)))
    assert 0.001 <= np.sqrt(terms["alignment"]) <= 0.002


def test_lm_lifts_the_hand_above_the_table_and_keeps_the_fingertips(allegro, rng):
    """Contacts the hand reaches exactly, a table just above the palm's lowest point: LM keeps the
    fingertips on the contacts and moves the hand (and its other finger) above the table."""
    from gpgrasp.ik.collision import HandClearance

    fingers = allegro.contact_fingers
    q = allegro.zero_pose.copy()
    q[allegro.finger_joint_indices("thumb")] = [1.2, 0.4, 0.4, 0.4]
    for f in ("index", "middle"):
        q[allegro.finger_joint_indices(f)] = [0.0, 0.8, 0.8, 0.6]
    tips, pads = allegro.fk(q, fingers)
    T = np.eye(4)
    P, N = tips[0], -pads[0]
    surf = allegro.surface_points(q, 0.01).points[0]
    table = surf[:, 2].min() + 0.01  # 1 cm of the hand below the table
    assert P[:, 2].min() > table + 0.01  # the contacts themselves are above it
    chk = HandClearance(allegro, table_z_obj=table)
    assert chk.collides(q, T)
    r = refine_configuration(
        allegro, q, T, P, fingers, normals=N, table_z_obj=table, joint_index=np.arange(allegro.dof)
    )
    assert r.improved and not chk.collides(r.joints, r.hand2obj)
    assert r.error_after_m.max() < 2e-3
    allegro.check_joints(r.joints)
    # without the table term it stays where it was (the start is already optimal)
    r0 = refine_configuration(allegro, q, T, P, fingers, normals=N)
    assert chk.collides(r0.joints, r0.hand2obj)


def test_lm_pushes_the_palm_out_of_the_object(allegro):
    """A ball through the fingertips that the palm enters: LM moves the palm out, the tips stay."""
    from gpgrasp.ik.collision import HandClearance

    fingers = allegro.contact_fingers
    q = allegro.zero_pose.copy()
    q[allegro.finger_joint_indices("thumb")] = [1.2, 0.4, 0.4, 0.4]
    for f in ("index", "middle"):
        q[allegro.finger_joint_indices(f)] = [0.0, 0.8, 0.8, 0.6]
    tips, pads = allegro.fk(q, fingers)
    P, N = tips[0], -pads[0]
    # the ball through the three fingertips whose centre lies 4 cm from their circumcentre,
    # towards the palm
    ab, ac = P[1] - P[0], P[2] - P[0]
    n = np.cross(ab, ac)
    n /= np.linalg.norm(n)
    cc = np.linalg.solve(np.array([ab, ac, n]), [ab @ (P[0] + P[1]) / 2, ac @ (P[0] + P[2]) / 2, n @ P[0]])
    centre = cc - 0.04 * n * np.sign(n @ cc)
    sd = _sphere_sd(centre, np.linalg.norm(P[0] - centre))
    chk = HandClearance(allegro, sd)
    assert chk.depth(q, np.eye(4), fingers)[0] > 0.005
    r = refine_configuration(
        allegro, q, np.eye(4), P, fingers, normals=N, signed_distance=sd, joint_index=np.arange(allegro.dof)
    )
    assert not chk.collides(r.joints, r.hand2obj, fingers)
    assert r.error_after_m.max() < 0.003

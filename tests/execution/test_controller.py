"""The control law of eqs. (25)-(28) and the desired forces, on hand-made inputs (no simulator)."""

import numpy as np
import pytest

from gpgrasp.execution.controller import (
    GRAVITY_M_S2,
    ControllerParams,
    ForceDistribution,
    ForceMargins,
    PositionController,
    UncertaintyController,
    balanced_squeeze,
    blend,
    bounded_joint_velocity,
    contact_axes,
    damped_pinv,
    finger_targets,
    force_covariance,
    force_distribution,
    force_gain,
    force_term_scale,
    grip_velocity,
    position_covariance,
    position_gain,
    posture_velocity,
    tip_stiffness,
    uncertainty_velocity,
)


def rot_z(deg):
    a = np.radians(deg)
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])


# ----------------------------------------------------------------------------- eq. (26)
def test_lam_is_one_at_the_desired_position():
    s = np.array([[1e-4, 4e-6, 9e-6]])
    x = np.array([[0.01, -0.02, 0.05]])
    assert blend(x, x, s)[0] == 1.0


def test_lam_falls_with_the_uncertainty_weighted_distance():
    s = np.array([1e-4, 1e-6, 1e-6])  # uncertain along x, certain along y and z
    x_d = np.zeros(3)
    d = np.linspace(0.0, 0.03, 31)
    lam_x = blend(np.tile(x_d, (31, 1)), d[:, None] * [1, 0, 0], np.tile(s, (31, 1)))
    assert np.all(np.diff(lam_x) < 0)
    np.testing.assert_allclose(lam_x, np.exp(-0.5 * d**2 / s[0]), rtol=1e-12)
    # the same distance along a certain axis counts for much more
    lam_y = blend(x_d[None], [[0.0, 0.005, 0.0]], s[None])[0]
    assert lam_y < 1e-5 < blend(x_d[None], [[0.005, 0.0, 0.0]], s[None])[0]
    # eq. (26) with a diagonal Sigma_cov: the Mahalanobis form
    e = np.array([0.004, -0.001, 0.002])
    want = np.exp(-0.5 * e @ np.linalg.inv(np.diag(s)) @ e)
    np.testing.assert_allclose(blend(e[None], np.zeros((1, 3)), s[None])[0], want, rtol=1e-12)


# ----------------------------------------------------------------------------- eqs. (27), (28)
def test_sigma_cov_is_the_normal_variance_rotated_into_the_hand_frame():
    # the contact's outward normal is the object's +x; the hand frame is the object frame turned
    # by 90 degrees about z, so the normal is the hand's -y
    obj2hand_R = rot_z(-90.0)
    s = position_covariance([0.02], [[1.0, 0.0, 0.0]], obj2hand_R, scale_m=0.07, sigma_floor_m=0.005)
    var_m2 = 0.02 * 0.07**2
    np.testing.assert_allclose(s[0], [0.005**2, var_m2 + 0.005**2, 0.005**2], rtol=1e-12)
    # a normal between the axes shares its variance by the squared direction cosines
    n = np.array([[1.0, 1.0, 0.0]]) / np.sqrt(2)
    s2 = position_covariance([0.02], n, np.eye(3), scale_m=0.07, sigma_floor_m=0.0)
    np.testing.assert_allclose(s2[0], [var_m2 / 2, var_m2 / 2, 0.0], atol=1e-15)


def test_gains_follow_eqs_27_and_28():
    sigma_cov = np.array([[1e-4, 2.5e-5, 4e-6]])
    K_P = position_gain(sigma_cov, alpha_p=2e-4)
    np.testing.assert_allclose(K_P, [[2.0, 8.0, 50.0]])  # alpha_p |Sigma_cov|^-1
    u = np.array([[0.0, 0.6, 0.8]])
    sigma_fd = force_covariance([0.25], u, sigma_sensor_n=0.1)
    np.testing.assert_allclose(sigma_fd, [[0.01, 0.25 * 0.36 + 0.01, 0.25 * 0.64 + 0.01]])
    C_F = force_gain(sigma_fd, alpha_f=0.01)
    np.testing.assert_allclose(C_F, 0.01 / sigma_fd)  # alpha_f |diag(Sigma_fd)|^-1
    # larger uncertainty, smaller gain (the paper's intuition)
    assert position_gain([[4e-4, 1, 1]], 2e-4)[0, 0] < K_P[0, 0]
    with pytest.raises(ValueError, match="positive"):
        position_gain([[0.0, 1e-4, 1e-4]], 1e-4)


def test_eq_25_is_position_control_far_away_and_force_control_at_the_goal():
    x_d = np.array([[0.0, 0.0, 0.1]])
    K_P = np.array([[5.0, 5.0, 5.0]])
    C_F = np.array([[0.02, 0.02, 0.02]])
    s = np.full((1, 3), 1e-6)
    u = np.array([[0.0, 0.0, 1.0]])
    far = x_d - [[0.0, 0.0, 0.05]]
    v, lam = uncertainty_velocity(x_d, far, [2.0], [0.0], u, K_P, C_F, s)
    assert lam[0] < 1e-12
    np.testing.assert_allclose(v, K_P * (x_d - far))
    v, lam = uncertainty_velocity(x_d, x_d, [2.0], [0.5], u, K_P, C_F, s)
    assert lam[0] == 1.0
    np.testing.assert_allclose(v, C_F * 1.5 * u)


def test_finger_targets_put_the_contacts_in_the_hand_frame():
    hand2obj = np.eye(4)
    hand2obj[:3, :3] = rot_z(30.0)
    hand2obj[:3, 3] = [0.1, -0.05, 0.2]
    P = np.array([[0.03, 0.0, 0.06], [-0.02, 0.02, 0.06], [0.0, -0.03, 0.06]])
    N = np.array([[1.0, 0.0, 0.0], [-0.7071, 0.7071, 0.0], [0.0, -1.0, 0.0]])
    forces = force_distribution(P, N, mass_kg=0.2, mu=0.8, com_m=[0, 0, 0.06])
    on = ControllerParams(press_m=0.0)  # x_d on the planned contacts
    t = finger_targets(P, N, [1e-3, 2e-3, 3e-3], hand2obj, 0.07, forces, on)
    back = t.x_d @ hand2obj[:3, :3].T + hand2obj[:3, 3]
    np.testing.assert_allclose(back, P, atol=1e-12)
    N_unit = N / np.linalg.norm(N, axis=1, keepdims=True)
    np.testing.assert_allclose(t.push @ hand2obj[:3, :3].T, -N_unit, atol=1e-12)
    np.testing.assert_allclose(t.K_P, on.alpha_p / t.sigma_cov)
    # pressed: x_d moves press_m into the object along each push direction, nothing else changes
    deep = ControllerParams(press_m=0.003)
    pressed = finger_targets(P, N, [1e-3, 2e-3, 3e-3], hand2obj, 0.07, forces, deep)
    back = pressed.x_d @ hand2obj[:3, :3].T + hand2obj[:3, 3]
    np.testing.assert_allclose(back, P - 0.003 * N_unit, atol=1e-12)
    np.testing.assert_allclose(pressed.push, t.push)
    np.testing.assert_allclose(pressed.K_P, t.K_P)
    np.testing.assert_allclose(pressed.C_F, t.C_F)
    with pytest.raises(ValueError, match="press_m"):
        ControllerParams(press_m=-0.001)


def test_contact_axes_are_a_right_handed_frame_led_by_the_push_direction():
    rng = np.random.default_rng(3)
    u = rng.normal(size=(50, 3))
    u = np.vstack([u / np.linalg.norm(u, axis=1, keepdims=True), np.eye(3), -np.eye(3)])
    A = contact_axes(u)
    np.testing.assert_allclose(A[:, 0], u, atol=1e-12)
    np.testing.assert_allclose(A @ np.swapaxes(A, 1, 2), np.broadcast_to(np.eye(3), A.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(A), 1.0, atol=1e-12)


def _tilted_targets(gain_axes, hand2obj=None):
    """One contact whose push direction lies 30 degrees between two hand axes, f_d 2 N uncertain."""
    a = np.radians(30.0)
    N = np.array([[-np.cos(a), -np.sin(a), 0.0]])  # push u = -n, in the hand's x-y plane
    forces = ForceDistribution(np.array([2.0]), np.array([4.0]), 0.3, 0.5, 1.5, 0.3, 0.2)
    T = np.eye(4) if hand2obj is None else hand2obj
    params = ControllerParams(gain_axes=gain_axes)
    return finger_targets([[0.02, 0.0, 0.05]], N, [2e-3], T, 0.07, forces, params)


def _force_term(t):
    """The eq. (25) bracket at x_d (lam = 1, the force term alone) for f_c = 0."""
    v, _ = uncertainty_velocity(t.x_d, t.x_d, t.f_d, [0.0], t.push, t.K_P, t.C_F, t.sigma_cov, axes=t.axes)
    return v[0]


def test_contact_axes_gains_push_along_the_normal_and_do_not_depend_on_the_hand_frame():
    p = ControllerParams()
    hand, contact = _tilted_targets("hand"), _tilted_targets("contact")
    u = contact.push[0]
    v_hand, v_contact = _force_term(hand), _force_term(contact)
    # the hand-frame diagonal turns the force term away from u; the contact axes keep it on u
    assert np.degrees(np.arccos(v_hand @ u / np.linalg.norm(v_hand))) > 20.0
    np.testing.assert_allclose(np.cross(v_contact, u), 0.0, atol=1e-12)
    var = 4.0 + p.force_sigma_n**2
    np.testing.assert_allclose(v_contact @ u, p.alpha_f / var * 2.0, rtol=1e-12)
    np.testing.assert_allclose(contact.gain_along_push(), p.alpha_f / var, rtol=1e-12)
    np.testing.assert_allclose(hand.gain_along_push(), np.sum(hand.C_F * hand.push**2, axis=1), rtol=1e-12)
    # lam and the position term of the contact axes are those of the full covariance
    s_n = 2e-3 * 0.07**2 + p.position_sigma_m**2
    S = s_n * np.outer(u, u) + p.position_sigma_m**2 * (np.eye(3) - np.outer(u, u))
    e = np.array([0.004, -0.003, 0.002])
    c = contact
    x_c = c.x_d - e
    v, lam = uncertainty_velocity(c.x_d, x_c, c.f_d, c.f_d, c.push, c.K_P, c.C_F, c.sigma_cov, axes=c.axes)
    np.testing.assert_allclose(lam[0], np.exp(-0.5 * e @ np.linalg.solve(S, e)), rtol=1e-12)
    np.testing.assert_allclose(v[0], (1 - lam[0]) * p.alpha_p * np.linalg.solve(S, e), rtol=1e-10)
    # the same contact seen from a hand turned about z: the contact-axes law turns with it
    R = rot_z(50.0)
    T = np.eye(4)
    T[:3, :3] = R.T  # hand2obj; object -> hand is R
    a = np.radians(30.0)
    turned = _tilted_targets("contact", T)
    np.testing.assert_allclose(turned.push[0], R @ [np.cos(a), np.sin(a), 0.0], atol=1e-12)
    np.testing.assert_allclose(_force_term(turned), R @ v_contact, atol=1e-12)
    with pytest.raises(ValueError, match="gain_axes"):
        ControllerParams(gain_axes="world")


# ----------------------------------------------------------------------------- desired forces


def test_the_balanced_squeeze_cancels_the_normal_forces_where_the_normals_allow():
    a = np.radians(40.0)
    thumb_vs_two = np.array([[-1.0, 0.0, 0.0], [np.cos(a), np.sin(a), 0.0], [np.cos(a), -np.sin(a), 0.0]])
    f = balanced_squeeze(thumb_vs_two, 7.95, 0.3)
    assert f.sum() == pytest.approx(7.95, rel=1e-12)
    np.testing.assert_allclose(f @ thumb_vs_two, 0.0, atol=1e-9)
    assert f[0] == pytest.approx(2 * np.cos(a) * f[1], rel=1e-9) and f[1] == pytest.approx(f[2], rel=1e-9)
    # normals that cannot cancel: the least net force of every split with the same sum
    rng = np.random.default_rng(5)
    n = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-0.6, -0.2, 0.775]])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    f = balanced_squeeze(n, 6.0, 0.5)
    assert f.sum() == pytest.approx(6.0, rel=1e-12) and (f >= 0.5 - 1e-12).all()
    best = np.linalg.norm(f @ n)
    for _ in range(300):
        g = 0.5 + rng.dirichlet(np.ones(3)) * (6.0 - 1.5)
        assert best <= np.linalg.norm(g @ n) + 1e-9
    with pytest.raises(ValueError, match="below"):
        balanced_squeeze(n, 1.0, 0.5)


def _ring(angles_deg, z=0.06, r=0.035):
    a = np.radians(angles_deg)
    n = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=1)
    return r * n + [0, 0, z], n


def test_symmetric_tripod_shares_the_weight_by_friction():
    P, N = _ring([0.0, 120.0, 240.0])
    m, mu, s = 0.3, 0.8, 1.5
    fd = force_distribution(
        P, N, mass_kg=m, mu=mu, com_m=[0, 0, 0.06], margins=ForceMargins(safety=s, f_min_n=0.0)
    )
    # gravity is along every contact's tangent: the friction of the three carries s m g;
    # the linearized cone (8 edges) can carry between mu cos(pi/8) and mu per newton
    lo, hi = s * m * GRAVITY_M_S2 / (3 * mu), s * m * GRAVITY_M_S2 / (3 * mu * np.cos(np.pi / 8))
    assert np.all(fd.f_d >= lo - 1e-6) and np.all(fd.f_d <= hi + 1e-6)
    np.testing.assert_allclose(fd.f_d, fd.f_d[0], rtol=1e-6)  # the symmetric grasp shares alike
    assert np.all(fd.variance > 0)
    # the forces scale with the mass (f_min 0): twice the mass, twice the forces
    fd2 = force_distribution(
        P, N, mass_kg=2 * m, mu=mu, com_m=[0, 0, 0.06], margins=ForceMargins(safety=s, f_min_n=0.0)
    )
    np.testing.assert_allclose(fd2.f_d, 2 * fd.f_d, rtol=1e-6)
    # a stated mass uncertainty alone gives the variance (sigma_m * df/dm)^2
    fd3 = force_distribution(
        P,
        N,
        mass_kg=m,
        mu=mu,
        com_m=[0, 0, 0.06],
        margins=ForceMargins(safety=s, f_min_n=0.0),
        mass_rel_sigma=0.1,
        mu_rel_sigma=0.0,
    )
    np.testing.assert_allclose(fd3.variance, (0.1 * fd.f_d) ** 2, rtol=1e-6)


def test_the_least_force_is_kept_and_a_grasp_that_cannot_hold_is_refused():
    P, N = _ring([0.0, 120.0, 240.0])
    fd = force_distribution(
        P, N, mass_kg=0.001, mu=0.8, com_m=[0, 0, 0.06], margins=ForceMargins(f_min_n=0.3)
    )
    assert np.all(fd.f_d >= 0.3 - 1e-9)
    P2, N2 = _ring([0.0, 10.0, 20.0])  # all on one side: nothing balances the inward pushes
    with pytest.raises(ValueError, match="form closure"):
        force_distribution(P2, N2, mass_kg=0.3, mu=0.3, com_m=[0, 0, 0.06])
    for bad in (0.0, -1.0):
        with pytest.raises(ValueError, match="mass_kg"):
            force_distribution(P, N, mass_kg=bad, mu=0.8, com_m=[0, 0, 0.06])


# ----------------------------------------------------------------------------- controllers
def test_damped_pinv_approaches_the_pseudo_inverse():
    J = np.random.default_rng(0).normal(size=(3, 4))
    np.testing.assert_allclose(damped_pinv(J, 1e-8), np.linalg.pinv(J), atol=1e-6)


def _targets(k=2):
    P = np.array([[0.03, 0.0, 0.06], [-0.03, 0.0, 0.06]])[:k]
    N = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])[:k]
    forces = force_distribution(
        P, N, mass_kg=0.1, mu=0.8, com_m=[0, 0, 0.06], margins=ForceMargins(f_min_n=0.5)
    )
    return finger_targets(P, N, [1e-3, 1e-3][:k], np.eye(4), 0.07, forces, ControllerParams())


def test_joint_step_realizes_the_fingertip_velocity():
    t = _targets()
    J = np.random.default_rng(1).normal(size=(2, 3, 8)) * 0.05
    ctl = UncertaintyController(t, ControllerParams(damping=1e-6), [np.arange(4), np.arange(4, 8)])
    v = np.array([[0.01, -0.02, 0.005], [0.0, 0.01, 0.0]])
    dq = ctl.joint_step(v, J, 8, 0.01)
    for i, cols in enumerate(ctl.finger_joints):
        np.testing.assert_allclose(J[i][:, cols] @ dq[cols], v[i] * 0.01, atol=1e-9)


def _bvls(J, v, damping, lo, hi):
    """The same bounded problem by scipy's bounded-variable least squares (the reference)."""
    from scipy.optimize import lsq_linear

    n = J.shape[1]
    A = np.vstack([J, damping * np.eye(n)])
    b = np.concatenate([v, np.zeros(n)])
    lb = np.where(lo, 0.0, -np.inf)
    ub = np.where(hi, 0.0, np.inf)
    return lsq_linear(A, b, bounds=(lb, ub), method="bvls", tol=1e-14).x


def test_bounded_joint_velocity_is_the_bounded_least_squares_optimum():
    rng = np.random.default_rng(7)
    for trial in range(200):
        n = int(rng.integers(3, 6))
        J = rng.normal(size=(3, n)) * 0.05
        v = rng.normal(size=3) * 0.02
        at = rng.random(n) < 0.6
        lo = at & (rng.random(n) < 0.5)
        hi = at & ~lo
        d = 10 ** rng.uniform(-3, -1)
        w = bounded_joint_velocity(J, v, d, lo, hi)
        assert np.all(w[lo] >= -1e-12) and np.all(w[hi] <= 1e-12), trial
        ref = _bvls(J, v, d, lo, hi)
        np.testing.assert_allclose(w, ref, atol=1e-8, err_msg=str(trial))


def test_bounded_joint_velocity_is_the_damped_pinv_where_that_keeps_to_the_limits():
    rng = np.random.default_rng(8)
    J, v = rng.normal(size=(3, 4)) * 0.05, rng.normal(size=3) * 0.02
    free = damped_pinv(J, 0.01) @ v
    lo = free > 0  # every joint "at a limit" the free solution moves away from
    np.testing.assert_allclose(bounded_joint_velocity(J, v, 0.01, lo, ~lo), free, atol=1e-15)
    none = np.zeros(4, dtype=bool)
    np.testing.assert_allclose(bounded_joint_velocity(J, v, 0.01, none, none), free, atol=1e-15)


def test_a_finger_whose_way_on_needs_a_joint_to_give_back_still_moves():
    """A planar three-joint finger, its proximal joint on its upper limit and its two distal
    joints on their lower ones: dropping the joints the free solution drives in and solving
    again leaves it still; the bounded solution moves the tip toward the target."""
    lengths = np.array([0.05, 0.04, 0.03])
    q = np.array([1.6, -0.2, -0.2])

    def jac(q):
        a = np.cumsum(q)
        J = np.zeros((3, 3))
        for j in range(3):
            J[0, j] = -np.sum(lengths[j:] * np.sin(a[j:]))
            J[2, j] = np.sum(lengths[j:] * np.cos(a[j:]))
        return J

    J = jac(q)
    v = np.array([-0.02, 0.0, 0.0])  # the least-motion way there drives every joint in
    lower, upper = np.array([False, True, True]), np.array([True, False, False])
    free = damped_pinv(J, 1e-3) @ v
    blocked = (lower & (free < 0)) | (upper & (free > 0))
    assert blocked.all()  # the free solution drives every joint into its limit
    one_step = damped_pinv(np.where(blocked[None], 0.0, J), 1e-3) @ v
    assert np.abs(J @ one_step).max() < 1e-9  # nothing left to move: the finger stalls
    w = bounded_joint_velocity(J, v, 1e-3, lower, upper)
    assert np.all(w[lower] >= 0) and np.all(w[upper] <= 0)
    assert (J @ w) @ v > 0.5 * (v @ v)  # the proximal joint gives back, the tip goes on
    # in the controller's step: the joints on their limits never driven further in
    t = _targets()
    bounded = ControllerParams(damping=1e-3, bounded_step=True)
    ctl = UncertaintyController(t, bounded, [np.arange(3), np.arange(3, 6)])
    J2 = np.zeros((2, 3, 6))
    J2[0, :, :3], J2[1, :, 3:] = J, jac(np.array([0.5, 0.5, 0.5]))
    lim_lo, lim_hi = np.tile(lower, 2), np.tile(upper, 2)
    free, _ = ctl.step(t.x_d - 0.01 * t.push, [0.0, 0.0], J2, 6, 0.01)
    assert np.any((lim_lo & (free < 0)) | (lim_hi & (free > 0)))
    dq, info = ctl.step(t.x_d - 0.01 * t.push, [0.0, 0.0], J2, 6, 0.01, at_limits=(lim_lo, lim_hi))
    assert np.all(dq[lim_lo] >= 0) and np.all(dq[lim_hi] <= 0)
    assert info["blocked_joints"].any()
    # off (the default): the joints driven in are left out and the rest solve again
    plain = UncertaintyController(t, ControllerParams(damping=1e-3), ctl.finger_joints)
    dq0, info0 = plain.step(t.x_d - 0.01 * t.push, [0.0, 0.0], J2, 6, 0.01, at_limits=(lim_lo, lim_hi))
    np.testing.assert_array_equal(info0["blocked_joints"], info["blocked_joints"])
    assert np.all(dq0[info0["blocked_joints"]] == 0.0)
    with pytest.raises(ValueError, match="bounded_step"):
        ControllerParams(bounded_step=1)


def test_the_posture_term_moves_the_joints_toward_the_plan_without_moving_the_tip():
    rng = np.random.default_rng(2)
    J = rng.normal(size=(3, 4)) * 0.05
    q, q_star = rng.normal(size=4), rng.normal(size=4)
    w = posture_velocity(J, q, q_star, 2.0, 1e-6)
    np.testing.assert_allclose(J @ w, 0.0, atol=1e-9)  # the tip does not feel it
    null = np.linalg.svd(J)[2][-1]  # the one joint direction the tip leaves free
    np.testing.assert_allclose(w, 2.0 * (null @ (q_star - q)) * null, atol=1e-9)
    np.testing.assert_allclose(posture_velocity(J, q_star, q_star, 2.0, 1e-6), 0.0, atol=1e-15)
    # integrated, it brings the free direction to the plan's and leaves the tip where it was
    x = q.copy()
    for _ in range(2000):
        x += posture_velocity(J, x, q_star, 2.0, 1e-6) * 0.005
    assert abs(null @ (q_star - x)) < 1e-6
    np.testing.assert_allclose(J @ x, J @ q, atol=1e-9)


def test_joint_step_with_the_posture_term_keeps_the_fingertip_velocity():
    t = _targets()
    J = np.random.default_rng(1).normal(size=(2, 3, 8)) * 0.05
    params = ControllerParams(damping=1e-6, posture_gain=2.0)
    ctl = UncertaintyController(t, params, [np.arange(4), np.arange(4, 8)])
    ctl.q_posture = np.linspace(-0.5, 0.5, 8)
    v = np.array([[0.01, -0.02, 0.005], [0.0, 0.01, 0.0]])
    plain = ctl.joint_step(v, J, 8, 0.01)  # no joints given: no posture term
    dq = ctl.joint_step(v, J, 8, 0.01, q=np.zeros(8))
    assert np.abs(dq - plain).max() > 1e-4  # it moves the joints ...
    for i, cols in enumerate(ctl.finger_joints):  # ... and not the tips
        np.testing.assert_allclose(J[i][:, cols] @ dq[cols], v[i] * 0.01, atol=1e-9)
    held = ctl.joint_step(v, J, 8, 0.01, q=np.zeros(8), moving=np.array([True, False]))
    np.testing.assert_allclose(held[4:], plain[4:], atol=1e-15)  # a finger not moving has none
    # step(): a touching finger keeps still in its null space, the other one moves in it
    J_step = np.zeros((2, 3, 8))
    J_step[0, :, :4] = J_step[1, :, 4:] = np.eye(3, 4) * 0.05
    x_c = t.x_d - 0.01 * t.push
    free, _ = ctl.step(x_c, [0.0, 0.0], J_step, 8, 0.01, q=np.zeros(8))
    touch, _ = ctl.step(x_c, [0.0, 0.0], J_step, 8, 0.01, touching=np.array([False, True]), q=np.zeros(8))
    assert free[3] != 0 and free[7] != 0  # the joints the tips leave free (the fourth of each)
    assert touch[3] == free[3] and touch[7] == 0
    off = UncertaintyController(t, ControllerParams(damping=1e-6), ctl.finger_joints)
    off.q_posture = ctl.q_posture  # posture_gain None, the default: off
    np.testing.assert_allclose(off.joint_step(v, J, 8, 0.01, q=np.zeros(8)), plain, atol=1e-15)
    with pytest.raises(ValueError, match="posture_gain"):
        ControllerParams(posture_gain=0.0)


def test_position_baseline_stops_at_the_force_or_at_the_goal():
    t = _targets()
    ctl = PositionController(t, ControllerParams(), [np.arange(4), np.arange(4, 8)])
    J = np.zeros((2, 3, 8))
    J[0, :, :4] = np.eye(3, 4) * 0.05
    J[1, :, 4:] = np.eye(3, 4) * 0.05
    x_c = t.x_d - [[0.02, 0, 0], [0.0005, 0, 0]]
    dq, info = ctl.step(x_c, [0.1, 0.0], J, 8, 0.01)
    assert info["stopped"].tolist() == [False, True]  # the second is within reach_tol of x_d
    assert np.abs(dq[:4]).max() > 0 and np.all(dq[4:] == 0)
    dq, info = ctl.step(x_c, [0.6, 0.0], J, 8, 0.01)
    assert info["stopped"].all() and np.all(dq == 0)
    dq, info = ctl.step(x_c, [0.0, 0.0], J, 8, 0.01)  # stopped for good
    assert info["stopped"].all() and np.all(dq == 0)
    iso = ControllerParams().isotropic_gain
    assert iso == pytest.approx(ControllerParams().alpha_p / ControllerParams().position_sigma_m ** 2)


def test_grip_regulator_squeezes_only_fingers_in_contact():
    u = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]])
    C = np.full((3, 3), 0.05)
    v = grip_velocity([1.0, 1.0, 1.0], [0.4, 1.5, 0.0], u, C, [True, True, False])
    np.testing.assert_allclose(v, [[0.03, 0, 0], [0, 0, 0], [0, 0, 0]])


def test_controller_params_round_trip_and_refuse_nonsense():
    p = ControllerParams(alpha_p=2e-4, k_iso=3.0)
    assert ControllerParams.from_dict(p.to_dict()) == p
    with pytest.raises(ValueError, match="alpha_f"):
        ControllerParams(alpha_f=0.0)
    with pytest.raises(ValueError, match="unknown controller parameter"):
        ControllerParams.from_dict({"gain": 1.0})


# ----------------------------------------------------------------------------- force-loop bound
def test_tip_stiffness_is_the_servos_stiffness_seen_through_the_jacobian():
    # one joint, a lever L along y: pushing along y the tip stiffness is kp / L^2
    L, kp = 0.1, 24.0
    J = np.array([[[0.0], [L], [0.0]]])
    np.testing.assert_allclose(tip_stiffness(J, [[0.0, 1.0, 0.0]], [kp]), [kp / L**2])
    # two joints in series: their compliances add; a rigid joint (inf) adds none
    J2 = np.array([[[0.0, 0.0], [0.1, 0.05], [0.0, 0.0]]])
    expect = 1.0 / (0.1**2 / 24.0 + 0.05**2 / 6.0)
    np.testing.assert_allclose(tip_stiffness(J2, [[0.0, 1.0, 0.0]], [24.0, 6.0]), [expect])
    np.testing.assert_allclose(tip_stiffness(J2, [[0.0, 1.0, 0.0]], [np.inf, 6.0]), [6.0 / 0.05**2])
    # a direction the joints cannot move the tip along: infinitely stiff there
    assert np.isinf(tip_stiffness(J, [[1.0, 0.0, 0.0]], [kp])[0])
    for bad in ([0.0], [-1.0], [np.nan]):
        with pytest.raises(ValueError, match="servo_kp"):
            tip_stiffness(J, [[0.0, 1.0, 0.0]], bad)


def test_force_term_scale_bounds_the_share_of_the_error_closed_per_period():
    c, k, dt = np.array([0.001, 0.3, 0.3]), np.array([2400.0, 2400.0, np.inf]), 0.01
    s = force_term_scale(c, k, dt, 0.5)
    assert s[0] == 1.0  # 0.001 x 2400 x 0.01 = 0.024 of the error a period: untouched
    np.testing.assert_allclose(s[1] * c[1] * k[1] * dt, 0.5)  # 7.2 -> 0.5
    assert s[2] == 0.0  # a finger that cannot move along u gets no force term
    with pytest.raises(ValueError, match="loop_gain"):
        force_term_scale(c, k, dt, 0.0)
    with pytest.raises(ValueError, match="force_loop_gain"):
        ControllerParams(force_loop_gain=-1.0)


def test_the_force_term_of_a_touching_finger_closes_at_most_the_loop_gain_per_period():
    t = _targets()
    J = np.zeros((2, 3, 8))
    J[0, 0, 1], J[1, 0, 5] = -0.08, 0.08  # each finger's second joint moves its tip along its push (x)
    kp = np.full(8, 24.0)
    ctl = UncertaintyController(t, ControllerParams(force_loop_gain=0.5), [np.arange(4), np.arange(4, 8)])
    ctl.servo_kp = kp
    k_u = tip_stiffness(J, t.push, kp)
    np.testing.assert_allclose(k_u, 24.0 / 0.08**2)
    x_c, f_c, dt = t.x_d.copy(), np.zeros(2), 0.01  # at x_d: lam = 1, the force term alone
    free, _ = ctl.velocity(x_c, f_c, dt, J=J, touching=[False, False])
    np.testing.assert_allclose(
        free, uncertainty_velocity(t.x_d, x_c, t.f_d, f_c, t.push, t.K_P, t.C_F, t.sigma_cov)[0]
    )
    pressed, info = ctl.velocity(x_c, f_c, dt, J=J, touching=[True, False])
    along = np.sum(pressed * t.push, axis=1)
    # the touching finger: its target moves so that the force changes by 0.5 of its error per period
    assert along[0] * dt * k_u[0] <= 0.5 * t.f_d[0] + 1e-12
    np.testing.assert_allclose(pressed[1], free[1])  # the other, in free space, as the law says
    assert info["force_scale"][0] < 1.0 and info["force_scale"][1] == 1.0
    # off (the default): eq. (25) as written
    off = UncertaintyController(t, ControllerParams(), [np.arange(4), np.arange(4, 8)])
    off.servo_kp = kp
    np.testing.assert_allclose(off.velocity(x_c, f_c, dt, J=J, touching=[True, True])[0], free)


def test_tip_stiffness_matches_a_simulated_servo_pressing_on_a_wall():
    # MuJoCo: a lever of 10 cm on a hinge (position servo kp = 24 N m/rad) presses its tip on a
    # fixed wall; moving the servo target by d radians raises the contact force by about
    # k_u * (L d), k_u = kp / L^2 from the Jacobian (the contact's own softness in series lowers it
    # a little)
    import mujoco

    L, kp = 0.1, 24.0
    xml = f"""<mujoco><option timestep="0.002" integrator="implicitfast"/><worldbody>
      <body><joint name="h" type="hinge" axis="0 0 1" armature="0.001" damping="0.05"/>
        <geom type="capsule" fromto="0 0 0 {L} 0 0" size="0.005" mass="0.02"/>
        <geom name="tip" type="sphere" pos="{L} 0 0" size="0.006" mass="0.001"/></body>
      <geom name="wall" type="box" pos="{L} 0.016 0" size="0.02 0.01 0.02" solref="0.004 1"/>
    </worldbody><actuator><position joint="h" kp="{kp}" kv="0.05"/></actuator></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)

    def force_at(target):
        d.ctrl[0] = target
        for _ in range(1500):
            mujoco.mj_step(m, d)
        total, f = 0.0, np.zeros(6)
        for i in range(d.ncon):
            mujoco.mj_contactForce(m, d, i, f)
            total += f[0]  # the normal force, in the contact's frame
        return total

    f1, f2 = force_at(0.1), force_at(0.12)
    J = np.array([[[0.0], [L], [0.0]]])  # the tip's velocity along +y per rad/s at q ~ 0
    k_u = tip_stiffness(J, [[0.0, 1.0, 0.0]], [kp])[0]
    measured = (f2 - f1) / (L * 0.02)
    assert f1 > 0.5  # pressed on the wall at both targets
    assert 0.8 * k_u < measured <= 1.02 * k_u, (measured, k_u)


def test_the_grip_regulator_is_bounded_by_the_same_stiffness():
    t = _targets()
    J = np.zeros((2, 3, 8))
    J[0, 0, 1], J[1, 0, 5] = -0.08, 0.08
    kp, cols = np.full(8, 24.0), [np.arange(4), np.arange(4, 8)]
    on = UncertaintyController(t, ControllerParams(force_loop_gain=0.5, damping=1e-6), cols)
    off = UncertaintyController(t, ControllerParams(damping=1e-6), cols)
    on.servo_kp = off.servo_kp = kp
    f_c, touching, dt = np.zeros(2), np.array([True, True]), 0.02
    dq_on, dq_off = on.grip_step(f_c, touching, J, 8, dt), off.grip_step(f_c, touching, J, 8, dt)
    # 0.02 m/(N s) x 3750 N/m x 0.02 s = 1.5 of the error a period, bounded to 0.5: a third
    k_u = tip_stiffness(J, t.push, kp)
    np.testing.assert_allclose(dq_on, dq_off * force_term_scale([0.02, 0.02], k_u, dt, 0.5).repeat(4))
    np.testing.assert_allclose(dq_on[[1, 5]], dq_off[[1, 5]] / 3.0)

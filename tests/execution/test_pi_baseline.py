"""The paper's baseline as a PI controller (Sec. 6.5, footnote 8), against hand computations."""

import numpy as np
import pytest

from gpgrasp.execution.controller import (
    ControllerParams,
    ForceMargins,
    PositionController,
    finger_targets,
    force_distribution,
    integrate_error,
    pi_velocity,
)


def _targets():
    """Two fingers 6 cm apart on x, pushing inwards (as test_controller's)."""
    P = np.array([[0.03, 0.0, 0.06], [-0.03, 0.0, 0.06]])
    N = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    forces = force_distribution(
        P, N, mass_kg=0.1, mu=0.8, com_m=[0, 0, 0.06], margins=ForceMargins(f_min_n=0.5)
    )
    return finger_targets(P, N, [1e-3, 1e-3], np.eye(4), 0.07, forces, ControllerParams())


def test_pi_velocity_is_the_hand_computed_sum():
    e = np.array([[0.01, 0.0, -0.02]])
    integral = np.array([[0.002, 0.001, 0.0]])
    # 6 /s x 0.01 m + 9 /s^2 x 0.002 m s = 0.06 + 0.018 = 0.078 m/s along x, etc.
    np.testing.assert_allclose(pi_velocity(e, integral, 6.0, 9.0), [[0.078, 0.009, -0.12]])


def test_the_integral_adds_e_dt_for_active_fingers_and_is_clamped():
    e = np.array([[0.02, 0.0, 0.0], [0.01, 0.0, 0.0]])
    out = integrate_error(np.zeros((2, 3)), e, 0.01, 9.0, 0.1, [True, False])
    np.testing.assert_allclose(out, [[2e-4, 0, 0], [0, 0, 0]])  # 0.02 m x 0.01 s; the second holds
    big = integrate_error(np.array([[1.0, 0, 0]]), np.zeros((1, 3)), 0.01, 10.0, 0.1, [True])
    np.testing.assert_allclose(big, [[0.01, 0, 0]])  # |k_i I| <= v_max: 0.1 / 10
    assert not integrate_error(np.ones((1, 3)), e[:1], 0.01, 0.0, 0.1, [True]).any()  # P only


def test_the_baseline_accumulates_the_error_over_periods():
    """Two periods at a fixed error 2 cm on x: v = k_p e + k_i (e dt) after the first, (2 e dt)
    after the second, by hand."""
    t = _targets()
    p = ControllerParams(k_iso=6.0, k_i=9.0)
    ctl = PositionController(t, p, [np.arange(4), np.arange(4, 8)])
    x_c = t.x_d - [[0.02, 0, 0], [0.02, 0, 0]]
    v1, _ = ctl.velocity(x_c, [0.0, 0.0], 0.01)
    v2, _ = ctl.velocity(x_c, [0.0, 0.0], 0.01)
    assert v1[0, 0] == pytest.approx(6.0 * 0.02 + 9.0 * 0.02 * 0.01)  # 0.1218 m/s
    assert v2[0, 0] == pytest.approx(6.0 * 0.02 + 9.0 * 0.02 * 0.02)  # 0.1236 m/s
    v3, info = ctl.velocity(x_c, [0.6, 0.0], 0.01)  # the first finger's force passes 0.5 N
    assert info["stopped"].tolist() == [True, False] and not v3[0].any()
    assert ctl.integral[0, 0] == pytest.approx(0.02 * 0.02)  # frozen once stopped


def test_without_the_integral_gain_the_baseline_is_the_p_controller():
    t = _targets()
    x_c = t.x_d - [[0.02, 0.01, 0], [0.01, 0, 0]]
    p_ctl = PositionController(t, ControllerParams(), [np.arange(4), np.arange(4, 8)])
    for _ in range(3):
        v, _ = p_ctl.velocity(x_c, [0.0, 0.0], 0.01)
    np.testing.assert_array_equal(v, ControllerParams().isotropic_gain * (t.x_d - x_c))
    assert ControllerParams().k_i == 0.0 and ControllerParams().stop_force_n == 0.5
    with pytest.raises(ValueError, match="k_i"):
        ControllerParams(k_i=-1.0)

"""Grasp-like sampling (paper Sec. 6.3's guided sampling): the criterion, and Hand.sample with it."""

from __future__ import annotations

import numpy as np
import pytest

from gpgrasp.hands import GraspLike, pad_opposition


def _triangle(r=0.03):
    """Three fingertips on a circle of radius r in the plane z = 0, pads facing its centre."""
    a = np.radians([90.0, 210.0, 330.0])
    tips = r * np.column_stack([np.cos(a), np.sin(a), np.zeros(3)])
    return tips, -tips / r


def _turn(n, deg):
    """n (3,) turned by ``deg`` about z."""
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([c * n[0] - s * n[1], s * n[0] + c * n[1], n[2]])


def test_pad_opposition_of_hand_made_poses():
    tips, normals = _triangle(0.03)
    cos, r = pad_opposition(tips, normals)
    assert cos[0] == pytest.approx(1.0) and r[0] == pytest.approx(0.03)
    tilted = normals.copy()
    tilted[1] = _turn(normals[1], 60.0)  # one pad 60 degrees off the centre
    cos, _ = pad_opposition(tips, tilted)
    assert cos[0] == pytest.approx(0.5)
    away = normals.copy()
    away[2] *= -1  # one pad facing away
    cos, _ = pad_opposition(np.stack([tips, tips]), np.stack([normals, away]))
    np.testing.assert_allclose(cos, [1.0, -1.0])
    # the test's thresholds: the angle (inclusive) and the fingertips' radius
    free = {"max_radius_m": None, "hold_fraction": None}
    assert GraspLike(max_pad_angle_deg=60.0, **free).accept(tips, tilted)[0]
    assert not GraspLike(max_pad_angle_deg=59.0, **free).accept(tips, tilted)[0]
    assert not GraspLike(max_pad_angle_deg=90.0, max_radius_m=None).accept(tips, away)[0]
    big, _ = _triangle(0.09)
    ok = GraspLike(max_radius_m=0.08).accept(np.stack([tips, big]), np.stack([normals, normals]))
    np.testing.assert_array_equal(ok, [True, False])
    # a fingertip at the centroid has no direction to it and counts as facing it
    flat = np.array([[0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [-0.01, 0.0, 0.0]])
    n = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    assert pad_opposition(flat, n)[0][0] == pytest.approx(1.0)


def test_bad_criteria():
    with pytest.raises(ValueError, match="max_pad_angle_deg must be in"):
        GraspLike(max_pad_angle_deg=200.0)
    with pytest.raises(ValueError, match="max_radius_m must be > 0"):
        GraspLike(max_radius_m=-0.1)
    with pytest.raises(ValueError, match="hold_fraction must be in"):
        GraspLike(hold_fraction=1.5)
    with pytest.raises(ValueError, match="tips and normals must be"):
        pad_opposition(np.zeros((2, 3, 2)), np.zeros((2, 3, 2)))
    with pytest.raises(ValueError, match="grasp_like must be a GraspLike"):
        from gpgrasp.hands import Hand

        Hand.load("barrett").sample(10, 0, progress=False, grasp_like={"max_pad_angle_deg": 90})
    assert GraspLike.from_dict(GraspLike(70.0, 0.05, ("f1", "f2", "f3"), 0.5).to_dict()) == GraspLike(
        70.0, 0.05, ("f1", "f2", "f3"), 0.5
    )


def test_room_to_hold_equals_the_direct_computation(allegro, rng):
    """The fast test (points in their bodies' frames) against Hand.surface_points, batched."""
    fingers = allegro.contact_fingers
    lo, hi = allegro.joint_limits.T
    q = lo + (hi - lo) * rng.random((40, allegro.dof))
    test = GraspLike(hold_fraction=0.8, spacing_m=0.01)
    fast = test.holds(allegro, q, chunk=16)
    tips, _ = allegro.fk(q, fingers)
    c = tips.mean(axis=1)
    r_hold = 0.8 * np.linalg.norm(tips - c[:, None], axis=2).min(axis=1)
    surf = allegro.surface_points(q, 0.01)
    fidx = [allegro.fingers.index(f) for f in fingers]
    other = ~(surf.on_pad & np.isin(surf.finger, fidx))
    d = np.linalg.norm(surf.points[:, other] - c[:, None], axis=2).min(axis=1)
    np.testing.assert_array_equal(fast, d >= r_hold)
    assert 0 < fast.sum() < len(q)  # the draw has both kinds


def test_grasp_like_samples_pass_the_test_and_are_reproducible(barrett):
    test = GraspLike(max_pad_angle_deg=90.0, max_radius_m=0.08, hold_fraction=0.8)
    s = barrett.sample(300, np.random.default_rng(5), progress=False, grasp_like=test)
    assert len(s) == 300 and not barrett.self_collision(s.joints).any()
    cols = [s.fingers.index(f) for f in barrett.contact_fingers]
    assert test.accept(s.tips[:, cols], s.normals[:, cols]).all()
    assert test.holds(barrett, s.joints).all()
    assert s.meta["grasp_like"] == {**test.to_dict(), "fingers": list(barrett.contact_fingers)}
    # the recorded fraction is what the fingertip test passes of uniform draws
    lo, hi = barrett.joint_limits.T
    q = lo + (hi - lo) * np.random.default_rng(9).random((20000, barrett.dof))
    tips, nrm = barrett.fk(q, barrett.contact_fingers)
    assert test.accept(tips, nrm).mean() == pytest.approx(s.meta["grasp_like_fraction"], abs=0.015)
    again = barrett.sample(300, np.random.default_rng(5), progress=False, grasp_like=test)
    np.testing.assert_array_equal(again.joints, s.joints)
    # uniform samples mostly fail the test
    u = barrett.sample(300, np.random.default_rng(5), progress=False)
    assert test.accept(u.tips[:, cols], u.normals[:, cols]).mean() < 0.2

"""Self-collision: built cases (fingertips pressed together, the open hand), MuJoCo contacts."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from gpgrasp.hands import Hand


def test_open_hand_is_free(hand):
    assert not hand.self_collision(hand.zero_pose)[0]
    assert hand.self_contacts(hand.zero_pose) == []


def test_adjacent_links_are_excluded(barrett):
    """At the zero pose the knuckle fork sits inside the palm: overlap, but adjacent links."""
    m = barrett.model
    d = mujoco.MjData(m)
    d.qpos[:] = barrett.qpos(barrett.zero_pose)[0]
    mujoco.mj_kinematics(m, d)
    fromto = np.zeros(6)
    dist = mujoco.mj_geomDistance(m, d, m.geom("palm_base").id, m.geom("f1_knuckle_fork").id, 0.1, fromto)
    assert dist < -0.005  # they do overlap ...
    assert not barrett.self_collision(barrett.zero_pose)[0]  # ... and do not count


def test_barrett_fingertips_pressed_together(barrett):
    # spread 90 deg puts fingers 1 and 2 face to face in one plane; close both alike
    apart = np.array([np.pi / 2, 1.6, 1.6, 0.0])
    pressed = np.array([np.pi / 2, 2.1, 2.1, 0.0])
    assert not barrett.self_collision(apart)[0]
    assert barrett.self_collision(pressed)[0]
    pairs = {tuple(sorted(p[:2])) for p in barrett.self_contacts(pressed)}
    assert pairs == {("f1_distal_link", "f2_distal_link")}
    # finger 3 closes between fingers 1 and 2 at zero spread: no collision however far
    assert not barrett.self_collision([[0.0, 2.0, 2.0, 2.0]])[0]


def _pinch(hand: Hand, separation_m: float) -> np.ndarray:
    """Thumb contact point ``separation_m`` out of the index pad (Gauss-Newton on 8 joints)."""
    q = hand.zero_pose.copy()
    q[:4] = [1.2, 0.5, 0.5, 0.5]
    q[5:8] = [0.6, 0.6, 0.4]
    cols = np.r_[hand.finger_joint_indices("thumb"), hand.finger_joint_indices("index")]
    lo, hi = hand.joint_limits.T
    for _ in range(40):
        p, n = hand.fk(q, ["thumb", "index"])
        r = p[0, 0] - p[0, 1] - separation_m * n[0, 1]
        J = hand.jacobian(q, "thumb")[0] - hand.jacobian(q, "index")[0]
        J = J - separation_m * hand.normal_jacobian(q, "index")[0]
        step = np.linalg.lstsq(J[:, cols], -r, rcond=None)[0]
        q[cols] = np.clip(q[cols] + step, lo[cols], hi[cols])
    p, n = hand.fk(q, ["thumb", "index"])
    np.testing.assert_allclose(p[0, 0], p[0, 1] + separation_m * n[0, 1], atol=1e-6)
    return q


def test_allegro_thumb_pressed_on_index(allegro):
    pressed = _pinch(allegro, 0.0)  # contact points coincide: the 12 mm fingertips overlap
    assert allegro.self_collision(pressed)[0]
    pairs = {tuple(sorted(p[:2])) for p in allegro.self_contacts(pressed)}
    assert ("index_fingertip", "thumb_fingertip") in pairs
    apart = _pinch(allegro, 0.05)  # 5 cm out of the index pad
    assert not allegro.self_collision(apart)[0]


def test_margin_counts_near_misses(barrett):
    q = np.array([np.pi / 2, 1.84, 1.84, 0.0])  # fingertips a few millimetres apart
    assert not barrett.self_collision(q)[0]
    assert barrett.self_collision(q, margin_m=0.02)[0]
    with pytest.raises(ValueError, match="margin_m"):
        barrett.self_collision(q, margin_m=-0.01)


def test_self_collision_equals_mujoco_contacts(hand, poses):
    """The checker's flags equal a plain mj_forward's contacts on random poses."""
    q = poses(hand, 300, seed=21)
    flags = hand.self_collision(q)
    m = hand.model
    d = mujoco.MjData(m)
    qpos = hand.qpos(q)
    expected = np.zeros(len(q), dtype=bool)
    for i in range(len(q)):
        d.qpos[:] = qpos[i]
        mujoco.mj_forward(m, d)
        expected[i] = any(d.contact[k].dist < 0 for k in range(d.ncon))
    np.testing.assert_array_equal(flags, expected)
    # both outcomes occur (the LEAP hand, +-60 deg abduction, collides in about 3 poses in 4)
    assert 0.05 < flags.mean() < 0.9

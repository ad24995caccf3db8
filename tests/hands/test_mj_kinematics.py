"""The one-configuration kinematics (hands/mj_kinematics.py): equal to the Hand's, Jacobians against
finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from gpgrasp.hands.mj_kinematics import HandKinematics


@pytest.fixture(params=["barrett", "allegro", "leap"])
def hand(request, barrett, allegro, leap):
    return {"barrett": barrett, "allegro": allegro, "leap": leap}[request.param]


def _poses(hand, rng, n):
    lo, hi = hand.joint_limits.T
    return lo + (hi - lo) * (0.05 + 0.9 * rng.random((n, hand.dof)))


def test_equals_the_hand(hand, rng):
    fingers = hand.contact_fingers
    kin = HandKinematics(hand, fingers, spacing_m=0.01)
    for q in _poses(hand, rng, 5):
        st = kin.state(q)
        tips, normals = hand.fk(q, fingers)
        np.testing.assert_allclose(st.tips, tips[0], atol=1e-12)
        np.testing.assert_allclose(st.normals, normals[0], atol=1e-12)
        for i, f in enumerate(fingers):
            np.testing.assert_allclose(st.J_tips[i], hand.jacobian(q, f)[0], atol=1e-12)
            np.testing.assert_allclose(st.J_normals[i], hand.normal_jacobian(q, f)[0], atol=1e-12)
        surf = hand.surface_points(q, 0.01)
        np.testing.assert_allclose(st.points, surf.points[0], atol=1e-12)
    np.testing.assert_array_equal(kin.point_on_pad, surf.on_pad)
    np.testing.assert_array_equal(kin.point_finger, surf.finger)


def test_point_jacobian_against_finite_differences(hand, rng):
    kin = HandKinematics(hand, hand.contact_fingers, spacing_m=0.015)
    q = _poses(hand, rng, 1)[0]
    which = rng.choice(kin.n_points, size=60, replace=False)
    J = kin.state(q).point_jacobian(which)
    eps = 1e-6
    J_fd = np.stack(
        [
            (kin.state(q + eps * e).points[which] - kin.state(q - eps * e).points[which]) / (2 * eps)
            for e in np.eye(hand.dof)
        ],
        axis=-1,
    )
    np.testing.assert_allclose(J, J_fd, atol=1e-8)
    # the state keeps its own frames: a later state does not change its Jacobian
    st = kin.state(q)
    kin.state(q + 0.3)
    np.testing.assert_allclose(st.point_jacobian(which), J, atol=1e-14)


def test_self_contacts_match_the_hand_and_their_jacobian(barrett, allegro, rng):
    for hand in (barrett, allegro):
        kin = HandKinematics(hand, hand.contact_fingers)
        q = _poses(hand, rng, 200)
        flagged = hand.self_collision(q)
        mine = np.array([len(kin.self_contacts(x, 0.0)[0]) > 0 for x in q])
        np.testing.assert_array_equal(mine, flagged)
        assert flagged.any()
    # d(dist)/dq where a single pair of links is near (several contact points of two boxes can
    # swap their order between nearby poses). The Barrett's links are boxes and cylinders; on
    # the Allegro's box-box pairs MuJoCo's distance is not always the Euclidean one, and its
    # Jacobian is then only the refinement's linearization (not checked here).
    _check_contact_jacobian(barrett, rng)


def _check_contact_jacobian(hand, rng):
    kin = HandKinematics(hand, hand.contact_fingers)
    checked = 0
    for x in _poses(hand, rng, 3000):
        d, J = kin.self_contacts(x, 0.01)
        if len(d) != 1:
            continue
        eps = 1e-7
        cols = []
        for e in np.eye(hand.dof):
            dp, dm = kin.self_contacts(x + eps * e, 0.01)[0], kin.self_contacts(x - eps * e, 0.01)[0]
            if len(dp) != len(d) or len(dm) != len(d):
                break
            cols.append((dp - dm) / (2 * eps))
        else:
            np.testing.assert_allclose(J, np.column_stack(cols), atol=1e-6)
            checked += 1
        if checked >= 5:
            break
    assert checked >= 5


def test_bad_fingers(barrett):
    with pytest.raises(ValueError, match="has no finger 'thumb'"):
        HandKinematics(barrett, ["thumb", "f1", "f2"])
    with pytest.raises(ValueError, match="spacing_m must be > 0"):
        HandKinematics(barrett, barrett.contact_fingers, spacing_m=0.0)
    st = HandKinematics(barrett, barrett.contact_fingers).state(barrett.zero_pose, surface=False)
    with pytest.raises(ValueError, match="without the surface points"):
        st.point_jacobian()

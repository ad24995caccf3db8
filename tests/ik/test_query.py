"""The online query (Sec. 4.2): round trips on in-distribution contacts, feasibility, eq. (24)."""

from __future__ import annotations

import numpy as np
import pytest

from gpgrasp.hands.mj_kinematics import HandKinematics
from gpgrasp.ik.query import check_contacts, hand_pose, query_hand
from gpgrasp.ik.refine import refine_configuration

N_QUERIES = 60


def held_out(hand, model, n, seed, random_transform):
    """Contacts and outward normals (object frame) of n fresh samples of the model's training
    distribution, with their joints."""
    rng = np.random.default_rng(seed)
    s = hand.sample(n, rng, progress=False, grasp_like=model.grasp_like)
    cols = [s.fingers.index(f) for f in model.fingers]
    out = []
    for b in range(n):
        T = random_transform(rng)
        P = s.tips[b, cols] @ T[:3, :3].T + T[:3, 3]
        N = -s.normals[b, cols] @ T[:3, :3].T  # the object's outward normal opposes the pad's
        out.append((P, N, s.joints[b], T))
    return out


def test_eq24_recovers_the_pose_from_true_fingertips(hand_ik, rng, random_transform):
    hand, model = hand_ik
    s = hand.sample(10, rng, progress=False)
    tips, _ = hand.fk(s.joints, model.fingers)
    for b in range(10):
        T = random_transform(rng)
        P = tips[b] @ T[:3, :3].T + T[:3, 3]
        np.testing.assert_allclose(hand_pose(tips[b], P), T, atol=1e-12)


def test_round_trip_in_distribution(hand_ik, random_transform):
    """Fingertips at the predicted joints and pose land near the contacts; refinement closes the gap.

    Bounds (checked on both shipped models): median fingertip error of regression + eq. (24)
    below 15 mm (they are about 3 mm for the Barrett, 9 mm for the Allegro), after refinement below
    1 mm, and refinement never increases the summed error.
    """
    hand, model = hand_ik
    kin = HandKinematics(hand, model.fingers)
    before, after, truth_err = [], [], []
    for P, N, q_true, _ in held_out(hand, model, N_QUERIES, 7, random_transform):
        (r,) = query_hand(model, hand, P, N, assignments="identity")
        assert r.fingers == model.fingers and r.assignment == tuple(range(model.k))
        hand.check_joints(r.joints)
        ref = refine_configuration(kin, r.joints, r.hand2obj, P, r.fingers)
        np.testing.assert_allclose(ref.error_before_m, r.error_m, atol=1e-12)
        assert ref.error_after_m.sum() <= r.error_m.sum()
        before.append(np.median(r.error_m))
        after.append(np.median(ref.error_after_m))
        truth_err.append(np.abs(r.joints - q_true)[model.joint_index].mean())
    assert np.median(before) < 0.015
    assert np.median(after) < 0.001
    # the regression is informative: better than always answering the middle of the limits
    lo, hi = model.joint_limits.T
    assert np.mean(truth_err) < 0.8 * np.mean((hi - lo) / 4)


def test_all_assignments(barrett, barrett_ik, random_transform):
    P, N, _, _ = held_out(barrett, barrett_ik, 1, 11, random_transform)[0]
    res = query_hand(barrett_ik, barrett, P, N)
    assert len(res) == 6 and res[0].assignment == (0, 1, 2)
    assert len({r.assignment for r in res}) == 6
    for r in res:
        # fingers[i] is the finger placed on contact i: the inverse of the assignment
        for j, c in enumerate(r.assignment):
            assert r.fingers[c] == barrett_ik.fingers[j]
    # permuting the contacts permutes the answers: the same six (joints, pose) pairs come back
    perm = [2, 0, 1]
    res2 = query_hand(barrett_ik, barrett, P[perm], N[perm])
    by_fingers = {tuple(np.array(r.fingers)[perm]): r for r in res}
    for r2 in res2:
        r = by_fingers[r2.fingers]
        np.testing.assert_allclose(r2.joints, r.joints, atol=1e-12)
        np.testing.assert_allclose(r2.hand2obj, r.hand2obj, atol=1e-12)
        np.testing.assert_allclose(r2.f_min, r.f_min, rtol=1e-9)


def test_feasibility_rejects_contacts_beyond_the_hand(hand_ik, random_transform):
    hand, model = hand_ik
    cases = held_out(hand, model, 40, 5, random_transform)
    feasible = [query_hand(model, hand, P, N, assignments="identity")[0].feasible for P, N, _, _ in cases]
    assert np.mean(feasible) > 0.25  # the paper's 2-sigma test passes a part of the hand's own poses
    for P, N, _, _ in cases:
        c = P.mean(0)
        wide = (P - c) * 4.0 + c  # contacts four times farther apart than the fingertips were
        assert not any(r.feasible for r in query_hand(model, hand, wide, N))
    tri = 0.4 * np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, 0.866, 0.0]])
    res = query_hand(model, hand, tri, np.array([[0, 0, 1.0]] * 3))
    assert not any(r.feasible for r in res) and min(r.f_min for r in res) > 10


def test_bad_contacts(barrett, barrett_ik):
    P = np.array([[0.0, 0.0, 0.1], [0.05, 0.0, 0.1], [0.0, 0.05, 0.1]])
    N = np.array([[0, 0, 1.0]] * 3)
    with pytest.raises(ValueError, match="contacts 0 and 2 coincide"):
        query_hand(barrett_ik, barrett, P[[0, 1, 0]] + [[0, 0, 0], [0, 0, 0], [1e-5, 0, 0]], N)
    bad = P.copy()
    bad[1, 2] = np.nan
    with pytest.raises(ValueError, match=r"contacts_m must be finite, got .*nan.* at index \(1, 2\)"):
        query_hand(barrett_ik, barrett, bad, N)
    with pytest.raises(ValueError, match=r"takes 3 contacts .* got 4"):
        query_hand(barrett_ik, barrett, np.vstack([P, [[0.1, 0.1, 0.1]]]), np.vstack([N, N[:1]]))
    with pytest.raises(ValueError, match="normals has 2 rows but 3"):
        query_hand(barrett_ik, barrett, P, N[:2])
    with pytest.raises(ValueError, match="non-zero length"):
        query_hand(barrett_ik, barrett, P, N * [[1], [0], [1]])
    with pytest.raises(ValueError, match="collinear"):
        check_contacts(np.array([[0.0, 0, 0], [0.05, 0, 0], [0.1, 0, 0]]), N)
    with pytest.raises(ValueError, match="assignments must be"):
        query_hand(barrett_ik, barrett, P, N, assignments="best")
    with pytest.raises(ValueError, match="outside the limits"):
        query_hand(barrett_ik, barrett, P, N, rest=barrett.zero_pose - 1.0)

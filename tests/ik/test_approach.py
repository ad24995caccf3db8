"""Pre-grasp planning: the opened hand's sweep stays clear of the object and table; round trips; bad input."""

import numpy as np
import pytest

from cylinder_grasps import cylinder_grasp
from gpgrasp.hands import Hand
from gpgrasp.ik import ConfigureOptions, ScreenOptions, configure_grasps
from gpgrasp.ik.approach import Approach, ApproachOptions, open_pose, plan_approach
from gpgrasp.ik.collision import HandClearance, SignedDistanceGrid
from gpgrasp.ik.configuration import HandConfiguration
from gpgrasp.objects import load_object


@pytest.fixture(scope="module")
def setup():
    hand = Hand.load("allegro")
    sd = SignedDistanceGrid.from_mesh(load_object("cylinder").mesh)
    g = cylinder_grasp([180.0, 40.0, -40.0])
    (r,) = configure_grasps([g], hand, signed_distance=sd, table_z_obj=0.0)
    return hand, sd, g, r.best


def test_the_planned_sweep_is_clear_of_the_object_and_the_table(setup):
    hand, sd, g, cfg = setup
    a = cfg.approach
    assert a is not None and a.clear
    assert np.linalg.norm(a.direction) == pytest.approx(1.0)
    check = HandClearance(hand, sd, 0.0, spacing_m=0.006)
    for s in np.linspace(0.02, a.distance_m, 6):  # the opened hand along the way in
        T = cfg.hand2obj.copy()
        T[:3, 3] += s * a.direction
        other, _pad, table = check.depth(a.open_joints, T, ())
        assert other <= 0.002 and table <= 0.002, (s, other, table)
    # the opened fingertips are off the contacts, along the normals
    tips, _ = hand.fk(a.open_joints, cfg.fingers)
    P = tips[0] @ cfg.hand2obj[:3, :3].T + cfg.hand2obj[:3, 3]
    off = np.einsum("ij,ij->i", P - g.contacts_m, g.normals)
    assert (off > 0.5 * a.open_m - 1e-3).all()


def test_an_approach_through_the_object_is_not_taken(setup):
    hand, sd, g, cfg = setup
    # forbid every direction but the one straight through the cylinder's axis: it is flagged
    into = -g.normals.mean(axis=0)
    T = cfg.hand2obj.copy()
    T[:3, :3] = cfg.hand2obj[:3, :3]
    a = plan_approach(hand, cfg.joints, T, cfg.fingers, g.normals, sd, 0.0, ApproachOptions(directions=0))
    assert a.clear  # a preferred direction is clear for this grasp
    bad = plan_approach(
        hand,
        cfg.joints,
        T,
        cfg.fingers,
        g.normals,
        sd,
        0.0,
        ApproachOptions(directions=0, backoff_m=0.1, margin_m=0.2),
    )
    assert not bad.clear  # a margin no sweep can keep: the least bad is returned, flagged
    assert into @ a.direction < 0.9


def test_round_trip_with_the_configuration(setup):
    _hand, _sd, _g, cfg = setup
    back = HandConfiguration.from_dict(cfg.to_dict())
    assert back.approach is not None
    np.testing.assert_allclose(back.approach.open_joints, cfg.approach.open_joints)
    np.testing.assert_allclose(back.approach.direction, cfg.approach.direction)
    assert back.approach.clear == cfg.approach.clear
    d = cfg.approach.to_dict()
    d["direction"] = [0.0, 0.0, 2.0]
    with pytest.raises(ValueError, match="unit vector"):
        Approach.from_dict(d)
    with pytest.raises(ValueError, match="not an approach record"):
        Approach.from_dict({"direction": [0, 0, 1]})


def test_open_pose_backs_the_tips_off_within_the_limits(setup):
    hand, _sd, g, cfg = setup
    push = -(g.normals @ cfg.hand2obj[:3, :3])  # into the object, palm frame
    q = open_pose(hand, cfg.joints, cfg.fingers, push, 0.03)
    t0, _ = hand.fk(cfg.joints, cfg.fingers)
    t1, _ = hand.fk(q, cfg.fingers)
    moved = np.einsum("ij,ij->i", t0[0] - t1[0], push)
    assert (moved <= 0.03 + 2e-3).all() and (moved >= 0.015).all()  # less only where a limit stops it
    assert np.isclose(moved, 0.03, atol=2e-3).sum() >= 2
    lo, hi = hand.joint_limits.T
    assert (q >= lo - 1e-12).all() and (q <= hi + 1e-12).all()


def test_the_opening_keeps_its_margin_off_the_limits(setup):
    """``margin_rad``: no opened joint ends nearer a limit than the margin, unless it started
    nearer (it is then not moved toward it); the tips still back off; 0 is the plain opening."""
    hand, _sd, g, cfg = setup
    push = -(g.normals @ cfg.hand2obj[:3, :3])
    lo, hi = hand.joint_limits.T
    q0 = np.array(cfg.joints, dtype=float)
    q0[1] = hi[1] - 0.05  # a contact finger's joint planned near its upper limit
    plain = open_pose(hand, q0, cfg.fingers, push, 0.05)
    q = open_pose(hand, q0, cfg.fingers, push, 0.05, margin_rad=0.2)
    assert (q >= np.minimum(lo + 0.2, q0) - 1e-12).all() and (q <= np.maximum(hi - 0.2, q0) + 1e-12).all()
    near = np.minimum(plain - lo, hi - plain) < 0.2 - 1e-9
    assert near.any(), "the test needs an opening that reaches into the margin"
    t0, _ = hand.fk(q0, cfg.fingers)
    t1, _ = hand.fk(q, cfg.fingers)
    assert (np.einsum("ij,ij->i", t0[0] - t1[0], push) > 0.01).all()
    np.testing.assert_array_equal(open_pose(hand, q0, cfg.fingers, push, 0.05, margin_rad=0.0), plain)
    with pytest.raises(ValueError, match="margin_rad"):
        open_pose(hand, q0, cfg.fingers, push, 0.05, margin_rad=-0.1)


def test_bad_input_is_refused(setup):
    hand, sd, g, cfg = setup
    with pytest.raises(ValueError, match="normals must be"):
        plan_approach(hand, cfg.joints, cfg.hand2obj, cfg.fingers, g.normals[:2], sd, 0.0)
    with pytest.raises(ValueError, match="signed distance of the object, a table height or both"):
        plan_approach(hand, cfg.joints, cfg.hand2obj, cfg.fingers, g.normals)
    with pytest.raises(ValueError, match="open_fractions"):
        plan_approach(
            hand,
            cfg.joints,
            cfg.hand2obj,
            cfg.fingers,
            g.normals,
            sd,
            options=ApproachOptions(open_fractions=(1.5,)),
        )
    with pytest.raises(ValueError, match="backoff_m"):
        plan_approach(
            hand, cfg.joints, cfg.hand2obj, cfg.fingers, g.normals, sd, options=ApproachOptions(backoff_m=0.0)
        )
    with pytest.raises(ValueError, match="open_margin_rad"):
        bad = ApproachOptions(open_margin_rad=-1.0)
        plan_approach(hand, cfg.joints, cfg.hand2obj, cfg.fingers, g.normals, sd, options=bad)
    with pytest.raises(ValueError, match="4x4"):
        plan_approach(hand, cfg.joints, np.eye(3), cfg.fingers, g.normals, sd)


@pytest.mark.slow
def test_degenerate_planned_grasps_are_skipped_with_the_reason_when_asked(setup):
    hand, sd, g, _cfg = setup
    from dataclasses import replace as dc_replace

    line = g.contacts_m.copy()
    line[:, 1:] = line[0, 1:]  # three contacts on a line parallel to x
    bad = dc_replace(g, contacts_m=line + np.array([[0.0, 0, 0], [0.02, 0, 0], [0.04, 0, 0]]))
    with pytest.raises(ValueError, match=r"grasp 1: .*collinear"):
        configure_grasps([g, bad], hand, signed_distance=sd, table_z_obj=0.0)
    ok, skipped = configure_grasps(
        [g, bad],
        hand,
        signed_distance=sd,
        table_z_obj=0.0,
        options=ConfigureOptions(screen=ScreenOptions(degenerate="skip")),
    )
    assert ok.best is not None and ok.degenerate is None
    assert skipped.best is None and not skipped.feasible and "collinear" in skipped.degenerate
    assert type(skipped).from_dict(skipped.to_dict()).degenerate == skipped.degenerate

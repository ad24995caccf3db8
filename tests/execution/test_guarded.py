"""Guarded closing: a finger that reaches its planned contact without touching searches along its
push direction (3 sigma of eq. 27's Sigma_cov, at least 1 cm), and reports a miss beyond that."""

from dataclasses import replace

import numpy as np
import pytest

from cylinder_grasps import trial_cell
from gpgrasp.execution import TrialSettings, run_trial
from gpgrasp.execution.controller import (
    ControllerParams,
    FingerTargets,
    UncertaintyController,
    guarded_velocity,
    past_contact,
    search_distance,
)

FAST = TrialSettings(disturbance=False, hold_s=0.5, guarded=True)
SEEDS = (0, 1, 2, 3)


def _cell(grasp, cfg, controller, seed, settings=FAST):
    return trial_cell(grasp, cfg, controller, seed, settings)


def test_search_distance_is_three_sigma_along_the_push_with_a_floor():
    u = np.array([[1.0, 0.0, 0.0], [0.0, 0.6, 0.8]])
    sigma = np.array([[4e-4, 1.0, 1.0], [1.0, 1e-6, 1e-6]])  # m^2 on each axis
    np.testing.assert_allclose(search_distance(sigma, u, 3.0, 0.01), [0.06, 0.01])
    np.testing.assert_allclose(past_contact([[0, 0, 0]], [[0.02, 0.5, 0]], [[1.0, 0, 0]]), [0.02])
    v = np.array([[0.0, 0.01, 0.0], [0.05, 0.0, 0.0]])
    g = guarded_velocity(v, [[1.0, 0, 0], [1.0, 0, 0]], [True, True], 0.02)
    np.testing.assert_allclose(g, [[0.02, 0.01, 0.0], [0.05, 0.0, 0.0]])  # at least 2 cm/s along u
    np.testing.assert_allclose(guarded_velocity(v, [[1.0, 0, 0]] * 2, [False, False], 0.02), v)


def _creeping_controller(approach_speed):
    """Two fingers 5 cm short of their contacts along +x on an axis of large variance: eq. (27)'s
    K_P 0.06 /s there, eq. (28)'s C_F small (a 5 N f_d of variance 25 N^2)."""
    k = 2
    t = FingerTargets(
        x_d=np.zeros((k, 3)),
        push=np.tile([1.0, 0.0, 0.0], (k, 1)),
        f_d=np.full(k, 5.0),
        sigma_cov=np.full((k, 3), 2.5e-3),
        sigma_fd=np.full((k, 3), 25.0),
        K_P=np.full((k, 3), 0.06),
        C_F=np.full((k, 3), 1e-3),
        axes=None,
    )
    params = ControllerParams(approach_speed=approach_speed)
    return UncertaintyController(t, params, [np.arange(3), np.arange(3, 6)])


def test_the_approach_floor_moves_an_untouched_finger_at_least_its_speed():
    x_c = np.array([[-0.05, 0.0, 0.0], [-0.05, 0.0, 0.0]])
    J = np.zeros((2, 3, 6))
    J[0, :, :3] = J[1, :, 3:] = np.eye(3)  # each tip moves with its own three joints
    dt = 0.01
    slow, _ = _creeping_controller(None).step(x_c, np.zeros(2), J, 6, dt, (None, [True, True]))
    assert (slow.reshape(2, 3)[:, 0] / dt < 0.01).all()  # the law alone creeps
    fast, _ = _creeping_controller(0.02).step(x_c, np.zeros(2), J, 6, dt, (None, [True, False]))
    v = fast.reshape(2, 3) / dt
    assert v[0, 0] == pytest.approx(0.02, rel=1e-3)  # the floor, through the damped J^+
    np.testing.assert_allclose(v[1], slow.reshape(2, 3)[1] / dt)  # not approaching: the law's
    with pytest.raises(ValueError, match="approach_speed"):
        ControllerParams(approach_speed=0.0)


@pytest.mark.slow
def test_the_approach_floor_brings_creeping_fingers_to_their_contacts(allegro_grasp):
    grasp, cfg = allegro_grasp
    # gains 100 times below the defaults: every finger creeps, 3 s are not enough to reach
    creep = ControllerParams(alpha_p=1.5e-6, alpha_f=3e-4)
    for speed, want in ((None, False), (0.02, True)):
        c = replace(creep, approach_speed=speed)
        s = replace(FAST, controller=c)
        rs = [run_trial(_cell(grasp, cfg, "uncertainty", seed, s)) for seed in SEEDS[:3]]
        # measured on seeds 0-3: without the floor "finger stopped short" at the 3 s timeout in
        # every one; with 2 cm/s every finger touched and every seed lifted, closing in 1.7-1.9 s
        assert all(r.success == want for r in rs), [(r.reason, r.closing_seconds) for r in rs]
        if want:
            assert all(r.closing_seconds < 2.5 for r in rs)


def test_a_finger_planned_past_its_reach_ends_at_its_joint_limits_and_says_so(allegro_grasp):
    """The middle finger's planned contact 8 cm above the real one, out of its reach: it closes
    until its joints sit on their limits and the least motion within them no longer moves it,
    and it ends the closing reporting "joint limit" (not "stopped short", as the one-step
    re-solve that dropped the joints it drove into their limits left it, measured on seeds 0 and
    1); the thumb and index lift the cylinder."""
    grasp, cfg = allegro_grasp
    P = grasp.contacts_m.copy()
    P[2] += [0.0, 0.0, 0.08]
    far = replace(grasp, contacts_m=P, contacts_n=(P - [0.0, 0.0, 0.06]) / 0.07)
    for seed in SEEDS[:2]:
        r = run_trial(_cell(far, cfg, "uncertainty", seed))
        assert r.finger_status == ("contact", "contact", "joint limit"), r.finger_status
        assert r.lifted, r.reason


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["uncertainty", "position"])
def test_guarded_closing_reaches_a_surface_1cm_beyond_the_plan(grasp_1cm_beyond, controller):
    grasp, cfg = grasp_1cm_beyond
    rs = [run_trial(_cell(grasp, cfg, controller, s)) for s in SEEDS]
    # every finger ends touching in at least 2 of 4 trials; at most one reports a miss (the surface
    # is 1 cm beyond the thumb's plan +-5 mm of pose noise and yaw, its search limit 1.5 cm); a
    # finger went 0.4-1.6 cm past its planned contact (the thumb, or a finger opposite where the
    # first touches slid the object towards the thumb). With the Allegro's stiff servos the first
    # fingers to touch push the object 1-2 cm: measured 3 of 4 (position) and 2 of 4 (uncertainty)
    touched = [r for r in rs if all(st == "contact" for st in r.finger_status)]
    assert len(touched) >= 2, [(r.reason, r.finger_status, r.searched_m) for r in rs]
    assert sum(r.reason == "finger missed" for r in rs) <= 1, [r.reason for r in rs]
    for r in touched:
        assert r.lifted
        assert 0.004 < max(r.searched_m) < 0.017, r.searched_m


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["uncertainty", "position"])
def test_guarded_closing_reports_a_miss_3cm_beyond_and_lifts_with_the_others(grasp_3cm_beyond, controller):
    grasp, cfg = grasp_3cm_beyond
    for seed in SEEDS[:3]:
        r = run_trial(_cell(grasp, cfg, controller, seed))
        # the thumb either searched its whole limit (3 sigma, >= 1 cm; one control period past at
        # most) and missed, or met the object that the other fingers pushed into it within it
        went, limit = r.searched_m[0], r.search_limit_m[0]
        assert limit >= 0.01 and went < limit + 0.003, (went, limit)
        if r.finger_status[0] != "contact":
            assert r.finger_status[0] == "finger missed" and went >= limit, (r.finger_status, went, limit)
        assert r.closing_seconds < 2.5  # it stopped on the miss, not on the timeout
        # two fingers touch (index and middle, or one of them and the thumb where they pushed the
        # object into it): the hand lifts with them (min_lift_fingers 1 or 2 alike)
        assert r.lifted and r.finger_status.count("contact") >= 2, r.finger_status
    # with three fingers needed to lift, the miss stops the trial before the lift
    three = TrialSettings(disturbance=False, hold_s=0.5, guarded=True, min_lift_fingers=3)
    r = run_trial(_cell(grasp, cfg, controller, 1, three))
    assert not r.lifted and r.reason == "finger missed" and r.hold_forces_n == (0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="min_lift_fingers"):
        TrialSettings(min_lift_fingers=0)


def test_unguarded_closing_lifts_whatever_the_fingers_found(grasp_3cm_beyond):
    grasp, cfg = grasp_3cm_beyond
    r = run_trial(
        _cell(grasp, cfg, "position", 0, TrialSettings(disturbance=False, hold_s=0.5, guarded=False))
    )
    assert r.lifted and not r.success


def test_a_finger_off_the_object_is_missed_at_a_limit_or_stopped_short():
    """The closing's end per finger, and the trial's reason for a finger off the object: a search
    that ended untouched is a miss, a finger that never came within SHORT_M of its plan stopped
    short (something stopped it on the way), one that came near and touched nothing a miss."""
    from gpgrasp.execution.trial import SHORT_M, _contact_failure, _final_status

    status = ["closing", "finger missed", "joint limit", "closing", "closing", "finger missed"]
    in_contact = [True, False, False, False, False, True]
    touching = [True, False, False, False, False, True]
    never_near = [False, False, True, True, False, False]
    final = _final_status(status, in_contact, touching, never_near)
    assert final == ("contact", "finger missed", "joint limit", "stopped short", "no contact", "contact")
    assert _contact_failure(final) == "finger missed"
    assert _contact_failure(("contact", "joint limit", "stopped short")) == "joint limit"
    assert _contact_failure(("contact", "stopped short", "no contact")) == "finger stopped short"
    assert _contact_failure(("contact", "no contact")) == "finger missed"
    assert SHORT_M > FAST.controller.reach_tol_m  # the baseline's stopped fingers are not short

"""Trials in MuJoCo: a good grasp lifts, a bad one fails, a seed is a trial; the command line; bad input."""

import json
from dataclasses import replace

import numpy as np
import pytest

from cylinder_grasps import trial_cell
from gpgrasp._io import write_json
from gpgrasp.cli import main
from gpgrasp.execution import (
    TrialResult,
    TrialSettings,
    cells_for,
    grasps_to_execute,
    realizable_grasps,
    run_trial,
    run_trials,
    simulate_grasps,
    trial_seed,
)
from gpgrasp.execution.trial import Trial, get_scene
from gpgrasp.formats import load_configurations as load_configuration_results
from gpgrasp.ik.approach import backoff_direction

FAST = TrialSettings(disturbance=False, hold_s=1.0)


def load_configurations(path):
    """CONFIGS.json as the simulate command reads it: the format's loader, then execution's checks."""
    return grasps_to_execute(*load_configuration_results(path), source=str(path))


def _cell(grasp, cfg, controller="uncertainty", seed=1, settings=FAST, **kw):
    return trial_cell(grasp, cfg, controller, seed, settings, **kw)


SEEDS = (0, 1, 2, 3, 4)  # five seeded perturbations (pose, yaw, friction, sensor noise) per claim


def test_a_well_placed_symmetric_grasp_lifts_the_cylinder(allegro_grasp):
    # Behaviour over seeds with stated margins, not one trial's exact outcome: which finger ends in
    # contact and which step closing ends on change with a physics engine's minor release.
    grasp, cfg = allegro_grasp
    # with disturbances, the forces planned with the planner's mu (0.8, the cylinder's own): with the
    # default assumed_mu = 0.5 they are 1.6 x larger and +y fails in 3 of the 5 (measured)
    at_mu = TrialSettings(assumed_mu=None)
    rs = [run_trial(_cell(grasp, cfg, seed=s, settings=at_mu)) for s in SEEDS]
    lifted = [r for r in rs if r.success]
    assert len(lifted) >= 4, [r.reason for r in rs]  # at least 4 of 5 lift and hold
    assert all(r.shift_m < 0.02 and r.turn_deg < 15.0 for r in lifted)
    assert sum(r.disturbance_success for r in rs) >= 3  # at least 3 of 5 resist all six pushes
    for r in rs:
        assert set(r.disturbance) == {"+x", "-x", "+y", "-y", "+z", "-z"}
        json.dumps(r.to_dict())  # JSON-ready
    # the grip regulator brings each finger to its desired force (eq. 28, scaled by the slip-aware
    # grip's factor) and, squeezing only, never relaxes below it: the mean held force over the lifted
    # trials at least 0.7 and at most 1.6 times it, finger by finger (the stiff servos overshoot by
    # 10-35 %, measured)
    held = np.mean([np.asarray(r.hold_forces_n) / r.grip_force_scale for r in lifted], axis=0)
    f_d = np.asarray(lifted[0].desired_forces_n)
    np.testing.assert_array_less(0.7 * f_d, held)
    np.testing.assert_array_less(held, 1.6 * f_d)
    assert all(1.0 <= r.grip_force_scale for r in rs)


def test_fingers_that_miss_the_object_fail(allegro_grasp):
    grasp, cfg = allegro_grasp
    moved = cfg.hand2obj.copy()
    moved[:3, 3] += [0.0, 0.2, 0.0]  # the whole hand 20 cm to the side: the fingers close on air
    bad = replace(cfg, hand2obj=moved)
    for controller in ("uncertainty", "position"):
        for seed in SEEDS[:3]:
            r = run_trial(_cell(grasp, bad, controller, seed=seed))
            assert not r.success
            assert r.reason == "finger missed"
            assert not any(r.fingers_in_contact)


def test_the_same_seed_gives_the_same_trial(allegro_grasp):
    grasp, cfg = allegro_grasp
    a = run_trial(_cell(grasp, cfg, "position", seed=7))
    b = run_trial(_cell(grasp, cfg, "position", seed=7))
    c = run_trial(_cell(grasp, cfg, "position", seed=8))
    da, db = a.to_dict(), b.to_dict()
    for d in (da, db):
        d.pop("wall_seconds")
    assert da == db
    assert c.perturbation != a.perturbation


def test_results_do_not_depend_on_the_number_of_workers(allegro_grasp):
    grasp, cfg = allegro_grasp
    cells = cells_for(
        "allegro", "cylinder", [(3, grasp, cfg)], controllers=["position"], trials=2, settings=FAST
    )
    assert [c["seed"] for c in cells] == [trial_seed(0, 3, t) for t in range(2)]
    one = run_trials(cells, workers=1)
    two = run_trials(cells, workers=2)
    strip = [{k: v for k, v in r.to_dict().items() if k != "wall_seconds"} for r in one]
    assert strip == [{k: v for k, v in r.to_dict().items() if k != "wall_seconds"} for r in two]
    assert all(isinstance(r, TrialResult) and r.grasp == 3 for r in one)


def test_configurations_for_another_hand_are_refused(allegro_grasp):
    grasp, cfg = allegro_grasp
    other = replace(cfg, hand="barrett")
    with pytest.raises(ValueError, match="configuration is for hand 'barrett', not 'allegro'"):
        run_trial(_cell(grasp, other))
    with pytest.raises(ValueError, match="configuration is for hand 'barrett'"):
        simulate_grasps("allegro", "cylinder", [(0, grasp, [other])], trials=1, settings=FAST, workers=1)
    with pytest.raises(ValueError, match="has 3 joints; allegro has 16"):
        run_trial(_cell(grasp, replace(cfg, joints=cfg.joints[:3], approach=None)))


def test_bad_settings_and_cells_are_refused(allegro_grasp):
    grasp, cfg = allegro_grasp
    with pytest.raises(ValueError, match="mass_kg must be > 0"):
        TrialSettings(mass_kg=0.0)
    with pytest.raises(ValueError, match="whole number of time steps"):
        TrialSettings(control_dt=0.003)
    with pytest.raises(ValueError, match="controller must be one of"):
        run_trial(_cell(grasp, cfg, "impedance"))
    cell = _cell(grasp, cfg)
    del cell["seed"]
    with pytest.raises(ValueError, match="trial cell lacks 'seed'"):
        run_trial(cell)


def test_backoff_leaves_every_contact():
    # a grasp on one side of a cylinder, approached from above at a slant into the contacts
    a = np.radians([-30.0, 25.0, 80.0])
    n = np.stack([np.cos(a), np.sin(a), np.zeros(3)], axis=1)
    approach = np.array([0.42, -0.12, -0.9])
    b = backoff_direction(approach, n)
    assert np.linalg.norm(b) == pytest.approx(1.0)
    assert (n @ b).min() >= 0.2 - 1e-9
    assert (n @ -approach / np.linalg.norm(approach)).min() < 0  # straight back would sweep through
    # an opposed grasp from above backs off straight up
    n2 = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0]])
    np.testing.assert_allclose(backoff_direction([0, 0, -1.0], n2), [0, 0, 1.0])


def _configs_file(path, grasp, cfg, hand="allegro"):
    g = grasp.to_dict()
    entries = [
        {"index": 0, "grasp": g, "feasible": True, "seconds": 0.1, "configurations": [cfg.to_dict()]},
        {"index": 1, "grasp": g, "feasible": False, "seconds": 0.1, "configurations": []},
    ]
    data = {"schema": 1, "kind": "gpgrasp-configurations", "hand": hand, "model": "allegro.npz"}
    write_json(path, {**data, "grasps_file": "grasps.json", "grasps": entries})


def test_simulate_command_json_and_animation(allegro_grasp, tmp_path, capsys):
    grasp, cfg = allegro_grasp
    path = tmp_path / "configs.json"
    _configs_file(path, grasp, cfg)
    loaded = load_configurations(path)
    assert loaded["hand"] == "allegro" and [len(c) for _, _, c in loaded["grasps"]] == [1, 0]
    html = tmp_path / "replay.html"
    argv = [
        "simulate", str(path), "--object", "cylinder", "--controller", "position", "--trials", "1",
        "--no-disturbance", "--workers", "1", "--json", "--animation", str(html),
    ]  # fmt: skip
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    (row,) = out["results"]
    assert row["grasp"] == 0 and row["controller"] == "position" and row["trials"] == 1
    for key in ("successes", "mean_contact_force_n", "closing_seconds", "seconds_per_trial"):
        assert key in row
    assert row["disturbance_successes"] is None
    assert out["skipped"] == [{"grasp": 1, "reason": "no hand configuration"}]
    text = html.read_text()
    assert "<html>" in text[:100] and "plotly" in text
    assert text.count('"name":"hand"') > 10  # the hand in frame after frame


def test_simulate_runs_realizable_grasps_whatever_their_feasible_flag(allegro_grasp, tmp_path, capsys):
    """As the pipeline does: a grasp whose assignments all failed the Mahalanobis test but whose
    refinement found a collision-free configuration is executed; one whose configurations all
    collide is not."""
    grasp, cfg = allegro_grasp
    g = grasp.to_dict()
    entries = [
        {"index": 0, "grasp": g, "feasible": False, "seconds": 0.1, "configurations": [cfg.to_dict()]},
        {
            "index": 1,
            "grasp": g,
            "feasible": True,
            "seconds": 0.1,
            "configurations": [replace(cfg, collision=True).to_dict()],
            "colliding": 1,
        },
        {"index": 2, "grasp": g, "feasible": False, "seconds": 0.1, "configurations": []},
    ]
    path = tmp_path / "configs.json"
    write_json(path, {"schema": 1, "kind": "gpgrasp-configurations", "hand": "allegro", "grasps": entries})
    _, results = load_configuration_results(path)
    assert [r.index for r in realizable_grasps(results)] == [0]
    assert [r.index for r in realizable_grasps(results, 0)] == []
    assert [len(c) for _, _, c in load_configurations(path)["grasps"]] == [1, 0, 0]
    argv = [
        "simulate", str(path), "--object", "cylinder", "--controller", "position", "--trials", "1",
        "--no-disturbance", "--workers", "1", "--json",
    ]  # fmt: skip
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert [(r["grasp"], r["trials"]) for r in out["results"]] == [(0, 1)]
    assert [s["grasp"] for s in out["skipped"]] == [1, 2]
    with pytest.raises(ValueError, match="limit"):
        realizable_grasps(results, -1)


def test_simulate_command_refuses_bad_files(allegro_grasp, tmp_path, capsys):
    grasp, cfg = allegro_grasp
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"kind": "gpgrasp-grasps", "schema": 1}))
    assert main(["simulate", str(bad), "--object", "cylinder"]) == 2
    assert "is not a gpgrasp configurations file" in capsys.readouterr().err
    other = tmp_path / "other.json"
    _configs_file(other, grasp, cfg, hand="barrett")  # the file says barrett, its records allegro
    assert main(["simulate", str(other), "--object", "cylinder", "--trials", "1"]) == 2
    assert "the configuration is for hand 'allegro', not 'barrett'" in capsys.readouterr().err
    assert (
        main(["simulate", str(bad), "--object", "cylinder", "--animation", str(tmp_path / "no" / "a.html")])
        == 2
    )
    assert "does not exist" in capsys.readouterr().err


def test_a_grasp_whose_cones_cannot_hold_the_weight_falls_back_and_says_so(allegro_grasp):
    grasp, cfg = allegro_grasp
    up = replace(grasp, normals=np.tile([0.0, 0.0, 1.0], (len(grasp.normals), 1)))  # every cone pushes down
    at_mu = replace(FAST, assumed_mu=None)
    for seed in SEEDS[:3]:
        # the planned normals are wrong, the hand's placement is not: the trial runs to its end with
        # the fallback's forces, whatever the physics then makes of them
        r = run_trial(_cell(up, cfg, "uncertainty", seed=seed, settings=at_mu))
        assert (r.reason is None) == r.success
        f = r.desired_forces_n
        assert len(set(f)) == 1 and f[0] > 0.3  # the fallback: one friction-alone force for every finger
        # ... and says so, in the trial and in the per-grasp rows of trials.json
        assert r.force_fallback.startswith("friction-only desired forces: ")
        assert "cannot hold the object's weight" in r.force_fallback
        assert r.to_dict()["force_fallback"] == r.force_fallback
    sim = simulate_grasps(
        "allegro", "cylinder", [(0, up, [cfg])], controllers=["position"], trials=1, settings=at_mu, workers=1
    )
    (row,) = sim.to_dict()["results"]
    assert row["force_fallbacks"] == {r.force_fallback: 1}


def test_forces_inside_the_cones_are_no_fallback(allegro_grasp):
    grasp, cfg = allegro_grasp
    r = run_trial(_cell(grasp, cfg, "position", seed=7))
    assert r.force_fallback is None and r.to_dict()["force_fallback"] is None
    assert len(set(r.desired_forces_n)) > 1  # the distribution's, one per contact


def test_the_forces_are_planned_with_the_assumed_friction_not_the_true_one(allegro_grasp):
    grasp, cfg = allegro_grasp
    planner = run_trial(_cell(grasp, cfg, "position", seed=7, settings=replace(FAST, assumed_mu=None)))
    low = run_trial(_cell(grasp, cfg, "position", seed=7, settings=replace(FAST, assumed_mu=0.4)))
    slippery = run_trial(
        _cell(grasp, cfg, "position", seed=7, settings=replace(FAST, assumed_mu=0.4, friction=0.3))
    )
    assert planner.assumed_mu == grasp.mu and low.assumed_mu == 0.4
    # a lower assumed mu asks for larger normal forces (about 1/mu where the weight is held by friction)
    assert np.mean(low.desired_forces_n) > 1.3 * np.mean(planner.desired_forces_n)
    # the true friction moves the physics only: the robot's plan is the same
    assert slippery.desired_forces_n == low.desired_forces_n
    assert slippery.perturbation["friction"] != low.perturbation["friction"]
    assert TrialSettings().assumed_mu == 0.5
    with pytest.raises(ValueError, match="assumed_mu"):
        TrialSettings(assumed_mu=0.0)
    with pytest.raises(ValueError, match="friction"):
        TrialSettings(friction=-0.1)


def test_a_hand_the_table_stops_short_of_its_pose_is_blocked_on_approach(allegro_grasp):
    grasp, cfg = allegro_grasp
    ok = run_trial(_cell(grasp, cfg, "position", seed=2))
    assert ok.approach_error_m < 0.005  # the weld's give: a few tenths of a millimetre to millimetres
    down = np.array([0.0, 0.0, -0.06])
    low_cfg = replace(cfg, hand2obj=cfg.hand2obj.copy())
    low_cfg.hand2obj[:3, 3] += down  # the palm planned 6 cm lower: into the table
    low = replace(grasp, contacts_m=grasp.contacts_m + down)
    # unguarded, the closing ends where the fingers reach their planned contacts, above the object
    r = run_trial(_cell(low, low_cfg, "position", seed=2, settings=replace(FAST, guarded=False)))
    assert r.approach_error_m > FAST.blocked_m and not r.success
    assert r.reason in ("hand blocked on approach", "object pushed on approach"), r.reason
    # guarded, the fingers search on past them: the error is recorded, whatever the outcome
    g = run_trial(_cell(low, low_cfg, "position", seed=2))
    assert FAST.guarded and g.approach_error_m > FAST.blocked_m
    assert g.success or g.reason in ("hand blocked on approach", "object pushed on approach"), g.reason


def _held(grasp, cfg, settings, seed):
    """A trial run to its end (the scene left at the end of the hold) and its result."""
    scene = get_scene("allegro", "cylinder", settings)
    trial = Trial(scene, grasp, cfg, "uncertainty", seed, 0, settings, False)
    return trial, trial.run(0.0)


def test_a_held_cylinders_weight_is_carried_by_friction_and_felt_at_the_wrist(allegro_grasp):
    # the grasp's normals are horizontal: friction alone carries the weight, so the magnitudes of the
    # pads' tangential forces sum to at least the weight (measured 1.02-1.14 times it with eq. 28's
    # forces; a harder grip adds internal forces, which have tangential parts on these contacts);
    # the wrist's force sensor after the hold (hold_load_n) reads the weight within 10 % (plus its
    # 0.1 N noise)
    grasp, cfg = allegro_grasp
    plain = replace(FAST, grip_slip_margin=None)
    for seed in SEEDS[:3]:
        trial, r = _held(grasp, cfg, plain, seed)
        assert r.success, r.reason
        weight = trial.scene.obj.mass_kg * 9.81
        f_t = trial.scene.finger_tangential_forces(trial.fingers)
        assert f_t.shape == (3,) and (f_t >= 0).all()
        assert 0.95 * weight < f_t.sum() < 1.3 * weight, (f_t, weight)
        assert 0.9 * weight - 0.3 < r.hold_load_n < 1.1 * weight + 0.3, (r.hold_load_n, weight)
        assert 0.9 * weight < trial.scene.wrist_load_n() < 1.1 * weight
    # a finger off the object feels no friction, the wrist its noise only
    moved = replace(cfg, hand2obj=cfg.hand2obj.copy())
    moved.hand2obj[:3, 3] += [0.0, 0.2, 0.0]
    trial, r = _held(grasp, moved, plain, 0)
    np.testing.assert_array_equal(trial.scene.finger_tangential_forces(trial.fingers), 0.0)
    assert trial.scene.wrist_load_n() == 0.0
    assert r.lifted and abs(r.hold_load_n) < 0.5 and "hold_load_n" in r.to_dict()


def test_the_slip_aware_grip_scales_eq_28s_forces_by_one_factor_where_friction_is_lower(allegro_grasp):
    grasp, cfg = allegro_grasp
    slippery = replace(FAST, friction=0.3)  # the robot assumes 0.5
    assert slippery.grip_slip_margin is None  # off by default
    pressed = []  # (on, off) mean hold forces where both held the object
    for seed in SEEDS[:3]:
        off_trial, off = _held(grasp, cfg, slippery, seed)
        on_trial, on = _held(grasp, cfg, replace(slippery, grip_slip_margin=0.7), seed)
        # the closing is the same trial (the option acts in the grip only) ...
        assert on.contact_forces_n == off.contact_forces_n
        # ... and the grip asks more, one factor above 1 for every finger, within the actuators
        f_d = np.asarray(on.desired_forces_n)
        assert on_trial._grip_scale > 1.2 and on.grip_force_scale == on_trial._grip_scale
        assert off.grip_force_scale == 1.0
        np.testing.assert_allclose(on_trial._grip_f_d, f_d)
        limits = on_trial.hand.fingertip_force_limits(cfg.joints, on_trial.fingers, on_trial.targets.push)
        assert (on_trial._grip_scale * f_d <= limits + 1e-9).all()
        if min(np.mean(on.hold_forces_n), np.mean(off.hold_forces_n)) > 0:
            pressed.append((np.mean(on.hold_forces_n), np.mean(off.hold_forces_n)))
        assert off_trial._grip_f_d is None  # off: the grip never looks
    # where both hold, the harder grip presses harder; both hold in at least 2 of the 3 seeds (all 3
    # with the lock's mujoco 4.1.0; with 4.2.0 the harder grip drops the cylinder on one)
    assert len(pressed) >= 2 and all(a > b for a, b in pressed), pressed
    for bad in (0.0, -0.5, 1.5):
        with pytest.raises(ValueError, match="grip_slip_margin"):
            TrialSettings(grip_slip_margin=bad)


def test_the_balanced_fallback_shares_the_same_total_without_pushing_the_object(allegro_grasp):
    grasp, cfg = allegro_grasp
    plans = {}
    for how in ("equal", "balanced"):
        # assumed friction so low that eq. (28) asks more than the fingers can push: the fallback
        settings = replace(FAST, assumed_mu=0.1, fallback_forces=how)
        scene = get_scene("allegro", "cylinder", settings)
        trial = Trial(scene, grasp, cfg, "uncertainty", 3, 0, settings, False)
        trial.perturb()
        trial.plan()
        assert trial.force_fallback is not None
        plans[how] = trial.forces.f_d
    equal, balanced = plans["equal"], plans["balanced"]
    assert len(set(equal)) == 1 and len(set(np.round(balanced, 9))) > 1
    assert balanced.sum() == pytest.approx(equal.sum(), rel=1e-9)
    n = grasp.normals
    assert np.linalg.norm(balanced @ n) < 1e-6 < 0.1 * np.linalg.norm(equal @ n)
    with pytest.raises(ValueError, match="fallback_forces"):
        TrialSettings(fallback_forces="uniform")


def test_the_planner_mu_fallback_is_eq_28_at_the_planners_friction(allegro_grasp):
    """Where eq. (28) finds no distribution at the assumed friction, the default fallback asks the
    distribution at the planner's mu (0.8, the grasp's), which holds the weight in balance; where
    that fails too (a grasp planned with no more friction than assumed), the equal split."""
    grasp, cfg = allegro_grasp

    def planned(settings, g=grasp):
        trial = Trial(
            get_scene("allegro", "cylinder", settings), g, cfg, "uncertainty", 3, 0, settings, False
        )
        trial.perturb()
        trial.plan()
        return trial

    assert TrialSettings().fallback_forces == "planner_mu"
    low = planned(replace(FAST, assumed_mu=0.1))  # the cones of mu 0.1 cannot hold the cylinder
    at_planner = planned(replace(FAST, assumed_mu=None))  # eq. (28) at the grasp's own mu
    assert at_planner.force_fallback is None and grasp.mu == 0.8
    assert low.force_fallback.startswith("eq. (28) at the planner's mu 0.8: ")
    np.testing.assert_allclose(low.forces.f_d, at_planner.forces.f_d, rtol=1e-12)
    assert len(set(np.round(low.forces.f_d, 9))) > 1  # not the equal split
    flat = planned(replace(FAST, assumed_mu=0.1, fallback_forces="equal"))
    assert flat.force_fallback.startswith("friction-only") and len(set(flat.forces.f_d)) == 1
    slippery = replace(grasp, mu=0.1)  # planned at the assumed friction: nothing better to ask
    assert planned(replace(FAST, assumed_mu=0.1), slippery).force_fallback.startswith("friction-only")


def test_trial_settings_are_set_by_key_from_the_command_line(allegro_grasp, tmp_path, capsys):
    pairs = ["grip_slip_margin=0.9", "controller.gain_axes=hand", "scene.weld_solref=[0.02, 1]"]
    s = TrialSettings().with_overrides([*pairs, "assumed_mu=null"])
    assert s.grip_slip_margin == 0.9 and s.controller.gain_axes == "hand"
    assert s.scene.weld_solref == (0.02, 1) and s.assumed_mu is None
    assert TrialSettings.from_dict(s.to_dict()) == s  # the round trip keeps them
    assert TrialSettings().with_overrides([]) == TrialSettings()
    for bad, match in (
        ("grip_slip_margin", "KEY=VALUE"),
        ("no_such_field=1", "unknown trial setting 'no_such_field'"),
        ("controller.no_such=1", "unknown trial setting 'controller.no_such'"),
        ("controller=1", "one by one"),
        ("grip_slip_margin=2", "grip_slip_margin must lie in"),
        ("controller.gain_axes=world", "gain_axes must be one of"),
    ):
        with pytest.raises(ValueError, match=match):
            TrialSettings().with_overrides([bad])
    grasp, cfg = allegro_grasp
    path = tmp_path / "configs.json"
    _configs_file(path, grasp, cfg)
    argv = [
        "simulate", str(path), "--object", "cylinder", "--controller", "uncertainty", "--trials", "1",
        "--no-disturbance", "--workers", "1", "--json", "--set", "grip_slip_margin=0.7",
        "--set", "controller.gain_axes=hand",
    ]  # fmt: skip
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["settings"]["grip_slip_margin"] == 0.7
    assert out["settings"]["controller"]["gain_axes"] == "hand"
    assert main([*argv[:-2], "--set", "controller.gain_axes=world"]) == 2
    assert "gain_axes must be one of" in capsys.readouterr().err

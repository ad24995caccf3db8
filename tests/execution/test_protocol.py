"""``protocol="dexgraspbench"``: DexGraspBench's judge on our trial (no table, gravity off, 0.1 kg,
friction 0.6, linear pre-grasp -> grasp -> squeeze, six 1 N pushes)."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from cylinder_grasps import trial_cell
from gpgrasp.execution import TrialSettings, run_trial
from gpgrasp.execution.trial import DISTURBANCE_DIRECTIONS

SEEDS = (0, 1, 2)


def _settings() -> TrialSettings:
    return TrialSettings.dexgraspbench()


def test_preset_and_bad_protocol():
    s = _settings()
    assert (s.protocol, s.mass_kg, s.friction, s.dgb_force_n, s.dgb_push_s) == (
        "dexgraspbench",
        0.1,
        0.6,
        1.0,
        2.0,
    )
    assert TrialSettings.from_dict(s.to_dict()) == s
    assert TrialSettings().protocol == "gpgrasp"
    # their condim-4 friction (0.6, 0.02) on the object; our own trials keep a torsional 0.005
    from gpgrasp.execution.trial import get_scene

    # and their simulation: a 4 ms step, the targets set every step, the Allegro's servos at kp 5
    for settings, torsional, step, kp in ((s, 0.02, 0.004, 5.0), (TrialSettings(), 0.005, 0.002, 24.0)):
        assert settings.scene.object_torsional_friction == torsional
        sc = get_scene("allegro", "cylinder", settings)
        gid = sc.model.geom("object_piece0").id
        assert sc.model.geom_friction[gid][1] == pytest.approx(torsional)
        assert sc.model.opt.timestep == step and np.allclose(sc.model.actuator_gainprm[:, 0], kp)
    assert s.control_dt == s.scene.timestep
    with pytest.raises(ValueError, match="protocol"):
        TrialSettings(protocol="dgb")


@pytest.mark.parametrize("seed", SEEDS)
def test_well_placed_grasp_passes(allegro_grasp, seed):
    g, cfg = allegro_grasp
    r = run_trial(trial_cell(g, cfg, controller="position", seed=seed, settings=_settings()))
    assert set(r.disturbance) == set(DISTURBANCE_DIRECTIONS)
    assert r.perturbation["pregrasp_penetration_m"] <= 0.01
    assert r.success and r.disturbance_success, r.to_dict()


@pytest.mark.parametrize("seed", SEEDS)
def test_hand_aside_fails(allegro_grasp, seed):
    g, cfg = allegro_grasp
    T = cfg.hand2obj.copy()
    T[1, 3] += 0.20
    r = run_trial(
        trial_cell(g, replace(cfg, hand2obj=T), controller="position", seed=seed, settings=_settings())
    )
    assert set(r.disturbance) == set(DISTURBANCE_DIRECTIONS)
    assert not r.success and not any(r.disturbance.values())
    assert r.reason == "object moved under push"
    assert not any(r.fingers_in_contact)
    assert np.isfinite(r.wall_seconds)
    json.dumps(r.to_dict())


def test_simulate_protocol_flag(allegro_grasp, tmp_path, capsys):
    from test_trials import _configs_file

    from gpgrasp.cli import main

    grasp, cfg = allegro_grasp
    path = tmp_path / "configs.json"
    _configs_file(path, grasp, cfg)
    argv = [
        "simulate", str(path), "--object", "cylinder", "--controller", "position", "--trials", "2",
        "--workers", "1", "--json", "--protocol", "dexgraspbench",
    ]  # fmt: skip
    assert main(argv) == 0
    (row,) = json.loads(capsys.readouterr().out)["results"]
    assert row["trials"] == 2 and row["successes"] == 2 and row["disturbance_successes"] == 2
    with pytest.raises(SystemExit) as exc:
        main([*argv[:-1], "dgb"])
    assert exc.value.code == 2

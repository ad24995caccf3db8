"""The LEAP hand end to end below planning: its shipped IK model, a configuration, a MuJoCo trial."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cylinder_grasps import cylinder_grasp
from gpgrasp.execution import TrialSettings, run_trial
from gpgrasp.execution.scene import Scene, prepare_object
from gpgrasp.ik import configure_grasps
from gpgrasp.ik.collision import SignedDistanceGrid
from gpgrasp.ik.learning import IKModel, training_data
from gpgrasp.objects import load_object


def test_shipped_ik_model_round_trips(leap, tmp_path):
    model = IKModel.for_hand(leap)
    assert model.hand == "leap" and model.fingers == ("thumb", "index", "middle")
    assert model.meta["sampling"]["kind"] == "grasp-like"
    path = tmp_path / "leap.npz"
    model.save(path)
    again = IKModel.load(path)
    again.check_hand(leap)
    for f in ("weights", "means", "covariances", "joint_index", "joint_limits"):
        np.testing.assert_array_equal(getattr(again, f), getattr(model, f))
    # the same mixture: the same joints for the (L, N) of sampled grasp-like configurations, and
    # near them (the held-out error the model records)
    s = leap.sample(200, np.random.default_rng(3), progress=False, grasp_like=model.grasp_like)
    G = training_data(leap, s)
    n = len(model.joint_index)
    np.testing.assert_array_equal(again.predict(G[:, n:]), model.predict(G[:, n:]))
    mae = np.abs(model.predict(G[:, n:]) - G[:, :n]).mean()
    assert mae < 1.5 * model.meta["mae_mean_rad"]


@pytest.fixture(scope="module")
def leap_grasp(leap):
    """A cylinder grasp (thumb opposite index and middle at +-30 degrees, mid-height) configured
    for the LEAP hand by its shipped inverse kinematics; at +-40 degrees, the execution tests'
    Allegro grasp, the LEAP's configuration has no clear approach."""
    g = cylinder_grasp([180.0, 30.0, -30.0])
    sd = SignedDistanceGrid.from_mesh(load_object("cylinder").mesh)
    (r,) = configure_grasps([g], leap, signed_distance=sd, table_z_obj=0.0)
    assert r.best is not None and not r.best.collision, "no LEAP configuration for the test grasp"
    assert r.best.approach is not None and r.best.approach.clear
    return g, r.best


def test_scene_builds_with_the_leap_hand(leap):
    scene = Scene(leap, prepare_object(load_object("cylinder")))
    assert set(scene.touch_adr) == set(leap.fingers)  # every pad's touch sensor is in the scene
    assert scene.model.nu == leap.dof


@pytest.mark.slow
def test_a_short_trial_runs(leap_grasp):
    grasp, cfg = leap_grasp
    assert cfg.error_after_m.max() < 0.005
    cell = {
        "hand": "leap",
        "object": "cylinder",
        "grasp_index": 0,
        "grasp": grasp.to_dict(),
        "configuration": cfg.to_dict(),
        "controller": "position",
        "seed": 1,
        "settings": TrialSettings(disturbance=False, hold_s=0.5).to_dict(),
    }
    r = run_trial(cell)
    json.dumps(r.to_dict())
    # approached without pushing the object, closed onto it (with the pad of at least one distal
    # link; the others may hold with their middle links) and went on to the lift
    assert r.reason not in ("object pushed on approach", "finger missed"), r.reason
    assert any(r.fingers_in_contact) and r.closing_seconds > 0 and sum(r.contact_forces_n) > 0

"""Touch observations (issue 14): the pads' touches in the robot's (nominal) object frame, and the
free-space paths of fingers that touched nothing."""

import math

import numpy as np
import pytest
import trimesh

from cylinder_grasps import trial_cell
from gpgrasp.execution import TrialSettings, run_trial
from gpgrasp.execution.touch import (
    TouchObservation,
    TouchSensing,
    noisy_touch,
    to_object_frame,
    update_inputs,
)
from gpgrasp.execution.trial import _rot_z
from gpgrasp.objects import load_object

FAST = TrialSettings(disturbance=False, hold_s=0.5)
EXACT = {"noise_m": 0.0, "normal_noise_deg": 0.0}  # noise-free pads: the frames alone are tested


def _nominal(seed: int, settings=FAST) -> np.ndarray:
    """obj2world as the robot believes it (the trial's nominal pose: no offset, no yaw)."""
    from gpgrasp.execution.trial import get_scene

    T = np.eye(4)
    T[2, 3] = get_scene("allegro", "cylinder", settings).obj.rest_z_m + settings.rest_clearance_m
    return T


def _true_pose(result, nominal) -> np.ndarray:
    p = result.perturbation
    T = nominal.copy()
    T[:3, :3] = _rot_z(math.radians(p["yaw_deg"]))
    T[:2, 3] += [p["dx_m"], p["dy_m"]]
    return T


def test_frames_and_noise_are_pure_functions():
    T = np.eye(4)
    T[:3, :3] = _rot_z(0.3)
    T[:3, 3] = [0.1, -0.2, 0.05]
    p_obj = np.array([[0.03, 0.01, 0.02]])
    p_world = p_obj @ T[:3, :3].T + T[:3, 3]
    np.testing.assert_allclose(to_object_frame(p_world, T), p_obj, atol=1e-15)
    np.testing.assert_allclose(
        to_object_frame(T[:3, :3] @ [1.0, 0, 0], T, directions=True), [[1.0, 0, 0]], atol=1e-15
    )
    rng = np.random.default_rng(0)
    p, n = noisy_touch([0.0, 0, 0], [0.0, 0, 1], rng, TouchSensing(noise_m=0.001, normal_noise_deg=5.0))
    assert np.linalg.norm(n) == pytest.approx(1.0) and 0 < np.degrees(np.arccos(n[2])) < 20
    assert 0 < np.linalg.norm(p) < 0.006
    with pytest.raises(ValueError, match="free_points"):
        TouchSensing(free_points=0)
    with pytest.raises(ValueError, match="unknown touch sensing"):
        TouchSensing.from_dict({"noise": 1})


def test_a_trial_without_touch_sensing_is_unchanged_by_it(allegro_grasp):
    grasp, cfg = allegro_grasp
    plain = run_trial(trial_cell(grasp, cfg, "uncertainty", 1, FAST))
    touched = run_trial(trial_cell(grasp, cfg, "uncertainty", 1, FAST, touch={}))
    a, b = plain.to_dict(), touched.to_dict()
    assert "touches" not in a and len(b.pop("touches")) == 3
    assert "hold_drift_m" not in a and len(b.pop("hold_drift_m")) == 3  # what the pads felt on the lift
    a.pop("wall_seconds"), b.pop("wall_seconds")
    assert a == b  # the touch noise has a stream of its own


def test_touches_are_the_true_contacts_mapped_by_the_nominal_pose(allegro_grasp):
    grasp, cfg = allegro_grasp
    mesh = load_object("cylinder").mesh
    for seed in (1, 2):
        r = run_trial(trial_cell(grasp, cfg, "uncertainty", seed, FAST, touch=EXACT))
        nominal = _nominal(seed)
        true = _true_pose(r, nominal)
        contacts = [t for t in r.touches if t.kind == "contact"]
        assert len(contacts) == 3, [t.kind for t in r.touches]
        for t in contacts:
            world = t.points_m @ nominal[:3, :3].T + nominal[:3, 3]  # what the robot measured
            in_true = to_object_frame(world, true)
            # on the true surface at the true pose (MuJoCo's contact point: within its penetration,
            # and the object settled and pushed a little since its placement)
            assert abs(trimesh.proximity.signed_distance(mesh, in_true)[0]) < 0.004
            # and NOT in the true frame: the recorded point differs from it by the pose offset
            # (2-5 mm of shift and a few degrees of yaw in these seeds: over 1 mm at every contact)
            assert np.linalg.norm(t.points_m[0] - in_true[0]) > 0.001
            assert t.force_n >= FAST.contact_n and 0 < t.t_s
            assert abs(np.linalg.norm(t.normals[0]) - 1) < 1e-9
            assert TouchObservation.from_dict(t.to_dict()).to_dict() == t.to_dict()


def test_the_recorded_touch_depends_on_the_nominal_pose_not_on_the_true_one(allegro_grasp):
    """Two trials whose worlds differ only in the true pose offset (the seed's) see the object in
    the same nominal frame: a touch's point is the world point mapped by the same nominal pose."""
    grasp, cfg = allegro_grasp
    exact = TrialSettings(disturbance=False, hold_s=0.5, pose_noise_m=0.0, yaw_noise_deg=0.0)
    r0 = run_trial(trial_cell(grasp, cfg, "uncertainty", 1, exact, touch=EXACT))
    r1 = run_trial(trial_cell(grasp, cfg, "uncertainty", 1, FAST, touch=EXACT))
    p0 = {t.finger: t.points_m[0] for t in r0.touches if t.kind == "contact"}
    p1 = {t.finger: t.points_m[0] for t in r1.touches if t.kind == "contact"}
    shift = np.array([r1.perturbation["dx_m"], r1.perturbation["dy_m"], 0.0])
    assert set(p0) == set(p1) == set(cfg.fingers)
    # without an offset the nominal frame is the true one: the touches lie on the true surface there
    mesh = load_object("cylinder").mesh
    for p in p0.values():
        assert abs(trimesh.proximity.signed_distance(mesh, p[None])[0]) < 0.004
    # with the offset the robot's points moved with the object (the robot does not undo it)
    moved = np.mean([p1[f] - p0[f] for f in p0], axis=0)
    assert np.linalg.norm(moved[:2] - shift[:2]) < 0.006, (moved, shift)


def test_a_free_space_observation_raises_f_d_along_the_finger_path(grasp_3cm_beyond):
    from gpgrasp.shape.gpis import GPIS
    from gpgrasp.shape.modeling import ViewSpec, model_from_mesh

    grasp, cfg = grasp_3cm_beyond
    # the thumb's surface 3 cm beyond its plan: it searches its whole limit and misses; with three
    # fingers needed to lift, the miss ends the closing (no later push of the object into it)
    guarded = TrialSettings(disturbance=False, hold_s=0.5, guarded=True, min_lift_fingers=3)
    r = run_trial(trial_cell(grasp, cfg, "uncertainty", 1, guarded, touch={}))
    free = [t for t in r.touches if t.kind == "free"]
    assert [t.finger for t in free] == ["thumb"], [(t.finger, t.kind) for t in r.touches]
    path = free[0].points_m
    assert len(path) == TouchSensing().free_points
    # the path's last 3 cm of arc (a curved fingertip path: its chord is shorter), ending 1-1.6 cm
    # past its planned contact, which lies 3 cm off the surface
    assert 0.015 < np.linalg.norm(path[-1] - path[0]) <= 0.0301
    mesh = load_object("cylinder").mesh
    gp = model_from_mesh(mesh, ViewSpec(view="full"), points=300, gp=GPIS(), rng=np.random.default_rng(0))
    gp = gp.gp
    before = gp.predict(path).d
    inputs = update_inputs(r.touches, gp)
    assert inputs["dropped"] == 0 and len(inputs["outside"]) == len(path)
    gp.update(inputs["points"], inputs["normals"], outside=inputs["outside"])
    after = gp.predict(path).d
    assert np.all(after > before), (before, after)
    assert np.all(after > 0)

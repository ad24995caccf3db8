"""The built-in MuJoCo models: geometry, masses, actuators under implicitfast, couplings, touch."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from gpgrasp.hands import Hand

PRIMITIVES = {int(mujoco.mjtGeom.mjGEOM_BOX), int(mujoco.mjtGeom.mjGEOM_CAPSULE)}
PRIMITIVES |= {int(mujoco.mjtGeom.mjGEOM_SPHERE), int(mujoco.mjtGeom.mjGEOM_CYLINDER)}


def test_geometry_masses_materials(hand):
    m = hand.model
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert m.nmesh == 0 and set(m.geom_type.tolist()) <= PRIMITIVES
    assert np.all(m.geom_matid >= 0)  # a plain material on every link
    total = m.body_subtreemass[m.body("palm").id]
    expected = {"barrett": 0.98, "allegro": 1.03, "leap": 0.746}[hand.name]  # kg
    assert total == pytest.approx(expected, abs=0.02)
    for b in range(1, m.nbody):  # every link has a positive, physical inertia
        assert m.body_mass[b] > 0.0025  # the LEAP thumb's bracket: 3 g, published
        I = m.body_inertia[b]
        assert np.all(I > 0) and I.max() <= I.min() + I[np.argsort(I)[1]] + 1e-12
    assert m.nsensor == len(hand.fingers)
    assert all(m.sensor_type[s] == mujoco.mjtSensor.mjSENS_TOUCH for s in range(m.nsensor))


def _simulate(hand: Hand, q_target, seconds: float = 1.5):
    m = hand.model
    d = mujoco.MjData(m)
    d.qpos[:] = hand.qpos(hand.zero_pose)[0]
    d.ctrl[:] = hand.actuator_targets(q_target)[0]
    for _ in range(int(seconds / m.opt.timestep)):
        mujoco.mj_step(m, d)
    return d


def test_position_actuators_reach_targets_stably(hand, poses):
    """implicitfast at the default 2 ms step: targets reached, motion settled, nothing blows up."""
    targets = poses(hand, 8, seed=41)
    targets = targets[~hand.self_collision(targets)][:4]
    full_names = hand.full_joint_names
    adr = hand.model.jnt_qposadr[[hand.model.joint(n).id for n in full_names]]
    for q in targets:
        d = _simulate(hand, q)
        assert np.all(np.isfinite(d.qpos)) and np.all(np.abs(d.qvel) < 0.05)
        reached = d.qpos[adr]
        want = hand.full_joints(q)[0]
        # links are gravity-compensated; the equality constraints' softness leaves small errors
        # (only collision-free targets: fingers in contact would block each other)
        np.testing.assert_allclose(reached[: hand.dof], q, atol=0.005)
        np.testing.assert_allclose(reached, want, atol=0.005)


def test_barrett_couplings_hold_in_simulation(barrett):
    q = np.array([1.0, 2.0, 1.2, 0.6])
    d = _simulate(barrett, q, seconds=2.0)
    qp = {barrett.model.joint(j).name: d.qpos[barrett.model.jnt_qposadr[j]] for j in range(8)}
    assert qp["f2_spread"] == pytest.approx(qp["spread"], abs=2e-3)
    for f in ("f1", "f2", "f3"):
        assert qp[f"{f}_dist"] == pytest.approx(qp[f"{f}_prox"] / 3, abs=2e-3)
    # and the simulated fingertips are where the kinematics put them
    sim = np.array([d.site_xpos[barrett.model.site(f"{f}_tip").id] for f in barrett.fingers])
    kin, _ = barrett.fk([qp["spread"], qp["f1_prox"], qp["f2_prox"], qp["f3_prox"]])
    np.testing.assert_allclose(sim, kin[0], atol=2e-4)


def test_actuator_targets_apply_couplings(barrett, allegro, poses):
    q = poses(barrett, 5, seed=42)
    ctrl = barrett.actuator_targets(q)
    names = [barrett.model.actuator(a).name for a in range(barrett.model.nu)]
    assert names == ["spread", "f1_prox", "f2_prox", "f3_prox"]
    np.testing.assert_allclose(ctrl, q)
    qa = poses(allegro, 3, seed=43)
    np.testing.assert_allclose(allegro.actuator_targets(qa), qa)


def test_touch_sensor_feels_an_object_in_a_scene(barrett):
    """The hand attached under a mocap body (the execution stage's set-up) closes on a box."""
    scene = mujoco.MjSpec()
    scene.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    mount = scene.worldbody.add_body(name="mount", mocap=True, pos=[0, 0, 0.3])
    scene.attach(barrett.mjspec(), prefix="bh/", frame=mount.add_frame())
    # a fixed block where finger 3's pad passes at about 0.8 rad of flexion (kinematics: tip at
    # y = 80 mm, z = 84 mm, pad facing -y)
    scene.worldbody.add_geom(
        type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.03, 0.01, 0.015], pos=[0, 0.065, 0.3 + 0.088]
    )
    m = scene.compile()
    d = mujoco.MjData(m)
    touch = m.sensor("bh/f3_touch").id
    mujoco.mj_forward(m, d)
    assert d.sensordata[touch] == 0
    d.ctrl[m.actuator("bh/f3_prox").id] = 2.0
    for _ in range(1000):
        mujoco.mj_step(m, d)
    assert d.sensordata[touch] > 0.1  # newtons
    assert d.sensordata[m.sensor("bh/f1_touch").id] == 0

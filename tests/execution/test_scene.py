"""The simulated object (closed mesh, mass, convex pieces, cache) and the scene's kinematics."""

import warnings

import mujoco
import numpy as np
import pytest
import trimesh

from gpgrasp.execution import scene as scene_mod
from gpgrasp.execution.scene import Scene, SceneOptions, prepare_object
from gpgrasp.objects import GraspObject, load_object


def test_builtin_cylinder_is_one_convex_piece_with_its_stated_mass():
    sim = prepare_object(load_object("cylinder"))
    assert len(sim.pieces) == 1 and sim.mass_kg == 0.25 and sim.mass_source == "object"
    assert sim.friction == 0.8
    np.testing.assert_allclose(sim.com_m, [0, 0, 0.06], atol=1e-4)
    # a solid cylinder's inertia about its axis, m r^2 / 2 (96-sided prism: within 0.2 %)
    assert sim.inertia_kg_m2[2, 2] == pytest.approx(0.25 * 0.035**2 / 2, rel=2e-3)


def test_mass_from_density_where_the_mesh_has_none():
    box = trimesh.creation.box(extents=[0.1, 0.1, 0.1])
    sim = prepare_object(GraspObject("box", box), density_kg_m3=800.0)
    assert sim.mass_kg == pytest.approx(0.8) and "density" in sim.mass_source
    assert prepare_object(GraspObject("box", box)).mass_kg == pytest.approx(
        scene_mod.DEFAULT_DENSITY_KG_M3 * 1e-3
    )


@pytest.mark.parametrize("mass", [0.0, -0.1, float("nan")])
def test_zero_or_negative_mass_is_refused(mass):
    box = trimesh.creation.box(extents=[0.05, 0.05, 0.05])
    with pytest.raises(ValueError, match="mass of object 'box' must be > 0"):
        prepare_object(GraspObject("box", box, mass_kg=mass))
    with pytest.raises(ValueError, match="must be > 0"):
        prepare_object(GraspObject("box", box), mass_kg=mass)


def test_a_small_hole_is_filled_with_a_warning():
    box = trimesh.creation.box(extents=[0.05, 0.05, 0.05])
    keep = np.ones(len(box.faces), dtype=bool)
    keep[0] = False
    holed = trimesh.Trimesh(box.vertices, box.faces[keep], process=False)
    assert not holed.is_watertight
    with pytest.warns(UserWarning, match="holes were filled"):
        sim = prepare_object(GraspObject("holed", holed, mass_kg=0.1))
    assert sim.repaired and sim.mesh.is_watertight
    assert sim.mesh.volume == pytest.approx(0.05**3, rel=1e-6)


def test_an_open_surface_is_refused_clearly():
    tube = trimesh.creation.cylinder(radius=0.03, height=0.1, sections=32)
    side = np.abs(tube.face_normals[:, 2]) < 0.5
    open_tube = trimesh.Trimesh(tube.vertices, tube.faces[side], process=False)
    with pytest.raises(ValueError, match=r"is not a closed surface \(\d+ open edges"):
        prepare_object(GraspObject("tube", open_tube, mass_kg=0.1))


def test_convex_pieces_are_cached_by_the_mesh_hash(tmp_path, monkeypatch):
    monkeypatch.setenv("GPGRASP_CACHE_DIR", str(tmp_path))
    a = trimesh.creation.box(extents=[0.08, 0.02, 0.02])
    b = trimesh.creation.box(extents=[0.02, 0.02, 0.08])
    b.apply_translation([-0.03, 0.0, 0.03])
    ell = trimesh.boolean.union([a, b], engine="manifold")
    obj = GraspObject("ell", ell, mass_kg=0.1)
    first = prepare_object(obj)
    assert len(first.pieces) >= 2
    files = list((tmp_path / "coacd").glob(f"{obj.mesh_hash[:32]}-*.npz"))
    assert len(files) == 1
    import coacd

    def refuse(*args, **kwargs):
        raise AssertionError("CoACD ran although the pieces were cached")

    monkeypatch.setattr(coacd, "run_coacd", refuse)
    second = prepare_object(obj)
    assert len(second.pieces) == len(first.pieces)
    for (v1, f1), (v2, f2) in zip(first.pieces, second.pieces, strict=True):
        np.testing.assert_array_equal(v1, v2)
        np.testing.assert_array_equal(f1, f2)


def test_scene_kinematics_and_servo_targets_agree_with_the_hand(barrett):
    sc = Scene(barrett, prepare_object(load_object("cylinder")), SceneOptions())
    q = np.array([0.4, 0.9, 1.1, 0.7])
    hand2world = np.eye(4)
    c, s = np.cos(0.3), np.sin(0.3)
    hand2world[:3, :3] = np.array([[1, 0, 0], [0, c, -s], [0, s, c]]) @ np.diag([1.0, -1.0, -1.0])
    hand2world[:3, 3] = [0.02, -0.01, 0.3]
    sc.reset(np.eye(4), hand2world, q, friction=0.8)
    tips, J = sc.finger_kinematics(barrett.fingers)
    fk_tips, _ = barrett.fk(q)
    np.testing.assert_allclose(tips, fk_tips[0], atol=1e-6)
    for i, f in enumerate(barrett.fingers):
        np.testing.assert_allclose(J[i], barrett.jacobian(q, f)[0], atol=1e-6)
    np.testing.assert_allclose(sc.data.ctrl, barrett.actuator_targets(q)[0], atol=1e-12)
    np.testing.assert_allclose(sc.palm_pose(), hand2world, atol=1e-9)
    np.testing.assert_allclose(sc.joints(), q, atol=1e-12)


def test_scene_options_are_checked_and_round_trip():
    o = SceneOptions(timestep=0.001, cone="pyramidal")
    assert SceneOptions.from_dict(o.to_dict()) == o
    with pytest.raises(ValueError, match="cone must be"):
        SceneOptions(cone="square")
    with pytest.raises(ValueError, match="unknown scene option"):
        SceneOptions.from_dict({"gravity": 0})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        SceneOptions()


@pytest.mark.parametrize("hand_name", ["allegro", "barrett"])
def test_servo_kp_sets_every_joint_servos_stiffness(hand_name, allegro, barrett):
    """``SceneOptions.servo_kp`` (DexGraspBench's Allegro runs at kp 5): a joint held 0.05 rad from
    its target, at rest, feels kp times that from its servo (the Barrett's gear included); the
    damping and the force range stay the model's."""
    hand = {"allegro": allegro, "barrett": barrett}[hand_name]
    obj = prepare_object(load_object("cylinder"))
    base, soft = Scene(hand, obj, SceneOptions()), Scene(hand, obj, SceneOptions(servo_kp=5.0))
    lo, hi = hand.joint_limits[:, 0], hand.joint_limits[:, 1]
    q = lo + 0.4 * (hi - lo)
    away = np.eye(4)
    away[2, 3] = 0.5  # the hand half a metre above the object: no contact
    for sc in (base, soft):
        sc.reset(np.eye(4), away, q, friction=0.8)
        sc.data.ctrl[:] = hand.actuator_targets(q + 0.05)[0]
        sc.data.qvel[:] = 0.0
        mujoco.mj_forward(sc.model, sc.data)
    m = soft.model
    gear = m.actuator_gear[:, 0]
    np.testing.assert_allclose(m.actuator_gainprm[:, 0] * gear**2, 5.0)
    np.testing.assert_allclose(m.actuator_biasprm[:, 1], -m.actuator_gainprm[:, 0])
    np.testing.assert_array_equal(m.actuator_biasprm[:, 2], base.model.actuator_biasprm[:, 2])
    np.testing.assert_array_equal(m.actuator_forcerange, base.model.actuator_forcerange)
    torque = soft.data.actuator_force * gear  # on the joint, before the force range clips it
    assert np.all(np.abs(torque) <= np.abs(base.data.actuator_force * gear) + 1e-12)
    np.testing.assert_allclose(torque, np.clip(5.0 * 0.05, *m.actuator_forcerange.T * gear), rtol=1e-6)
    with pytest.raises(ValueError, match="servo_kp"):
        SceneOptions(servo_kp=0.0)


def test_pieces_warmed_in_the_background_are_the_trials_pieces(tmp_path, monkeypatch):
    """The pipeline decomposes the simulated object in a background process while it plans
    (``warm_pieces``): the cache it fills is the one ``prepare_object`` reads, so the trial
    runs no CoACD; a convex mesh needs no decomposition at all."""
    from gpgrasp._pool import Background
    from gpgrasp.execution.scene import pieces_cached, warm_pieces

    monkeypatch.setenv("GPGRASP_CACHE_DIR", str(tmp_path))
    a = trimesh.creation.box(extents=[0.08, 0.02, 0.02])
    b = trimesh.creation.box(extents=[0.02, 0.02, 0.08])
    b.apply_translation([-0.03, 0.0, 0.03])
    path = tmp_path / "ell.stl"
    trimesh.boolean.union([a, b], engine="manifold").export(path)
    obj = load_object(str(path))
    assert not pieces_cached(obj, SceneOptions())
    with Background(warm_pieces, str(path), SceneOptions().to_dict()) as job:
        assert job.wait(timeout=120)
    assert pieces_cached(obj, SceneOptions())
    assert not pieces_cached(obj, SceneOptions(coacd_max_hulls=5))  # another decomposition
    import coacd

    def refuse(*args, **kwargs):
        raise AssertionError("CoACD ran although the pieces were warmed")

    monkeypatch.setattr(coacd, "run_coacd", refuse)
    assert len(prepare_object(obj).pieces) >= 2
    assert pieces_cached(load_object("sphere"), SceneOptions())  # convex: nothing to decompose

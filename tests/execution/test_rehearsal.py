"""Rehearsal on the believed object: its mesh stands on the table, the rehearsal reads only what the
robot knows, the ranking is stable, bad input is refused."""

from __future__ import annotations

import numpy as np
import pytest

from gpgrasp.execution import TrialSettings
from gpgrasp.execution.rehearsal import believed_mesh, believed_object_path, rehearsal_order, rehearse
from gpgrasp.objects import load_object
from gpgrasp.shape.modeling import ViewSpec, model_from_mesh


@pytest.fixture(scope="module")
def sphere_gp():
    obj = load_object("sphere")
    gp = model_from_mesh(obj.mesh, ViewSpec(view="partial"), rng=np.random.default_rng(2), evaluate=False).gp
    return gp, float(obj.mesh.bounds[0, 2])


@pytest.fixture(scope="module")
def sphere_synthesis(sphere_gp):
    from gpgrasp.synthesis import SynthesisOptions, synthesize_grasps

    gp, table = sphere_gp
    res = synthesize_grasps(
        gp, "allegro", table_z_obj=table, options=SynthesisOptions(seeds=6, max_configurations=3), seed=2
    )
    assert res.grasps
    return res


def test_the_believed_mesh_stands_on_the_table(sphere_gp):
    """The GP's bottom is unseen: the believed mesh gets a foot down to the table, nothing below
    it, closed; without a table the GP's surface as it is."""
    from gpgrasp.shape.meshing import surface_mesh

    gp, table = sphere_gp
    raw = surface_mesh(gp, resolution=48, with_variance=False, with_normal_std=False)
    mesh = believed_mesh(gp, table)
    assert mesh.is_watertight and mesh.volume > 0
    assert mesh.bounds[0, 2] == pytest.approx(table, abs=1e-9)
    assert raw.bounds[0, 2] > table + 1e-3  # the GP's own surface floats above the table here
    assert mesh.volume > raw.volume  # the foot adds; the top is the GP's
    assert mesh.bounds[1, 2] == pytest.approx(raw.bounds[1, 2], abs=1e-6)
    # the foot's footprint holds the believed centre of mass: the believed ball does not tip over
    com = mesh.center_mass
    base = mesh.vertices[mesh.vertices[:, 2] < table + 1e-6][:, :2]
    assert base[:, 0].min() < com[0] < base[:, 0].max() and base[:, 1].min() < com[1] < base[:, 1].max()
    # cut at a table through the object: nothing below it
    cut = believed_mesh(gp, 0.03)
    assert cut.is_watertight and cut.bounds[0, 2] == pytest.approx(0.03, abs=1e-9)
    none = believed_mesh(gp, None)
    assert np.allclose(none.bounds, raw.bounds)


def test_the_believed_object_file_is_cached_by_its_shape(sphere_gp, tmp_path, monkeypatch):
    monkeypatch.setenv("GPGRASP_CACHE_DIR", str(tmp_path))
    gp, table = sphere_gp
    a = believed_object_path(gp, table)
    b = believed_object_path(gp, table)
    assert a == b and a.is_file() and a.parent == tmp_path / "rehearsal"
    assert believed_object_path(gp, table + 0.01) != a
    assert load_object(str(a)).mesh.bounds[0, 2] == pytest.approx(table, abs=1e-6)


def test_rehearsal_order_is_by_rate_ties_as_given():
    out = [
        {"grasp": 0, "successes": 1, "trials": 2, "failures": {}},
        {"grasp": 1, "successes": 2, "trials": 2, "failures": {}},
        {"grasp": 2, "successes": 0, "trials": 0, "failures": {}},
        {"grasp": 3, "successes": 1, "trials": 2, "failures": {}},
        {"grasp": 4, "successes": 0, "trials": 2, "failures": {}},
    ]
    assert rehearsal_order(out) == [1, 0, 3, 4, 2]
    assert rehearsal_order([]) == []


def test_bad_rehearsal_input_is_a_value_error(sphere_gp):
    gp, table = sphere_gp
    with pytest.raises(ValueError, match="trials"):
        rehearse("allegro", gp, [(0, None, [])], table_z_obj=table, trials=0)
    with pytest.raises(ValueError, match="mu"):
        rehearse("allegro", gp, [(0, None, [])], table_z_obj=table, mu=0.0)
    with pytest.raises(ValueError, match="foot_m"):
        believed_mesh(gp, table, foot_m=-0.01)
    assert rehearse("allegro", gp, [], table_z_obj=table) == []


@pytest.mark.slow
def test_a_rehearsal_reads_only_what_the_robot_knows(sphere_gp, sphere_synthesis, tmp_path, monkeypatch):
    """The true object's mass, density and friction in the settings do not reach a rehearsal: it
    runs on the GP's shape with the mass the robot assumes and the planner's friction; the same
    seed gives the same rehearsal, and a synthesized grasp holds the believed ball in some."""
    monkeypatch.setenv("GPGRASP_CACHE_DIR", str(tmp_path))
    gp, table = sphere_gp
    res = sphere_synthesis
    items = [(i, g.grasp, list(g.configurations)) for i, g in enumerate(res.grasps)]
    robot = TrialSettings().knowing(gp=gp)
    truth = robot.with_overrides(["mass_kg=2.5", "friction=0.2", "density_kg_m3=3000"])
    a = rehearse("allegro", gp, items, table_z_obj=table, trials=2, seed=5, settings=robot, workers=1)
    b = rehearse("allegro", gp, items, table_z_obj=table, trials=2, seed=5, settings=truth, workers=1)
    assert a == b
    assert [o["grasp"] for o in a] == list(range(len(items))) and all(o["trials"] == 2 for o in a)
    assert sum(o["successes"] for o in a) >= 1


@pytest.mark.slow
def test_dexgraspbench_rehearsal_is_their_judge_on_the_gp_shape(
    sphere_gp, sphere_synthesis, tmp_path, monkeypatch
):
    """DexGraspBench's rehearsal is their judge (placed exactly, 0.1 kg, friction 0.6, no table)
    on the GP's own surface, once per grasp: the same outcomes as that judge run by hand on the
    believed file, and deterministic."""
    from gpgrasp.execution import simulate_grasps
    from gpgrasp.execution.rehearsal import rehearse_dexgraspbench

    monkeypatch.setenv("GPGRASP_CACHE_DIR", str(tmp_path))
    gp, _ = sphere_gp
    items = [(i, g.grasp, list(g.configurations)) for i, g in enumerate(sphere_synthesis.grasps)]
    a = rehearse_dexgraspbench("allegro", gp, items, workers=1)
    assert a == rehearse_dexgraspbench("allegro", gp, items, workers=1)
    assert [o["trials"] for o in a] == [1] * len(items)
    path = believed_object_path(gp, None)  # no table in their judge
    judge = TrialSettings.dexgraspbench().knowing(mass_kg=0.1)
    by_hand = simulate_grasps("allegro", str(path), items, controllers=("uncertainty",), trials=1,
                              settings=judge, workers=1)  # fmt: skip
    assert [o["successes"] for o in a] == [r["successes"] for r in by_hand.results()]
    with pytest.raises(ValueError, match="squeeze_m"):
        rehearse_dexgraspbench("allegro", gp, items, squeeze_m=0.0)

"""DexGraspBench export: the file round trip, the mapping against the reference MJCF, bad input."""

from __future__ import annotations

import os
from pathlib import Path

import mujoco
import numpy as np
import pytest

from gpgrasp.formats.dexgraspbench import (
    PALM2ROOT,
    grasp_record,
    load_grasp,
    save_grasp,
    save_grasps,
    save_object,
)
from gpgrasp.hands import Hand
from random_configs import random_configuration, random_rotation

_HERE = Path(__file__).resolve()
REFERENCE_HANDS = Path(
    os.environ.get(
        "GPGRASP_REFERENCE_HANDS",
        next(
            (
                p / "shared" / "reference-hands"
                for p in _HERE.parents
                if (p / "shared" / "reference-hands").is_dir()
            ),
            _HERE.parents[3] / "shared" / "reference-hands",
        ),
    )
)
TOL_M = 0.001  # the number


@pytest.fixture(scope="module")
def allegro():
    return Hand.load("allegro")


def test_round_trip(allegro, tmp_path):
    rng = np.random.default_rng(0)
    recs = [grasp_record(allegro, random_configuration(allegro, rng), tmp_path / "obj") for _ in range(3)]
    paths = save_grasps(tmp_path, recs)
    assert len(paths) == 3
    for p, r in zip(paths, recs, strict=True):
        back = load_grasp(p)
        assert back["obj_path"] == str((tmp_path / "obj").absolute())
        assert back["obj_scale"] == 1.0
        for k in ("obj_pose", "pregrasp_qpos", "grasp_qpos", "squeeze_qpos"):
            np.testing.assert_array_equal(back[k], r[k])
        # the plain reader DexGraspBench uses
        raw = np.load(p, allow_pickle=True).item()
        assert set(raw) >= {"obj_path", "obj_scale", "obj_pose", "grasp_qpos"}
        assert raw["grasp_qpos"].shape == (23,)
        np.testing.assert_allclose(raw["obj_pose"], [0, 0, 0, 1, 0, 0, 0])


def test_pregrasp_opens_and_squeeze_presses(allegro, tmp_path):
    rng = np.random.default_rng(1)
    cfg = random_configuration(allegro, rng)
    rec = grasp_record(allegro, cfg, tmp_path)
    np.testing.assert_array_equal(rec["pregrasp_qpos"][:7], rec["grasp_qpos"][:7])
    perm = [
        allegro.joint_names.index(f"{f}_j{j}") for f in ("index", "middle", "ring", "thumb") for j in range(4)
    ]
    inv = np.argsort(perm)
    tips, normals = allegro.fk(cfg.joints, cfg.fingers)
    from gpgrasp.execution.settings import TrialSettings
    from gpgrasp.formats.dexgraspbench import OPEN_M, SQUEEZE_M

    # the export's squeeze is what the dexgraspbench protocol presses (2 cm), its pre-grasp 1 cm open
    dgb = TrialSettings.dexgraspbench()
    assert SQUEEZE_M == dgb.dgb_squeeze_m == 0.02 and OPEN_M == dgb.dgb_open_m == 0.01
    for key, sign, dist in (("pregrasp_qpos", -1, OPEN_M), ("squeeze_qpos", 1, SQUEEZE_M)):
        q = rec[key][7:][inv]
        moved, _ = allegro.fk(q, cfg.fingers)
        along = np.einsum("fk,fk->f", moved[0] - tips[0], normals[0])
        assert np.all(sign * along > 0.6 * dist), (key, along)  # first-order step
        assert np.all(np.abs(along) < 1.4 * dist)
    # fingers off the grasp do not move
    ring = allegro.finger_joint_indices("ring")
    np.testing.assert_allclose(rec["squeeze_qpos"][7:][inv][ring], cfg.joints[ring])


def _ref_hand():
    path = REFERENCE_HANDS / "allegro" / "right_hand.xml"
    if not path.is_file():
        pytest.skip(f"reference Allegro not found at {path}")
    spec = mujoco.MjSpec.from_file(str(path))
    spec.compiler.fusestatic = False
    palm = spec.body("palm")
    palm.quat = np.array([0.0, 1.0, 0.0, 1.0]) / np.sqrt(2)  # DexGraspBench's change
    # the published model frees the palm itself; the root frame is the palm's parent here, so
    # drop that joint and place the palm body at root @ quat below (as a free root body would)
    for j in list(palm.joints):
        spec.delete(j)
    return spec.compile()


def test_fk_matches_reference_in_dexgraspbench_frame(allegro, tmp_path):
    """DexGraspBench's qpos set on their model puts the fingertips where gpgrasp's FK does."""
    ref = _ref_hand()
    d = mujoco.MjData(ref)
    palm = ref.body("palm").id
    q_palm = ref.body_quat[palm].copy()  # the palm in the root frame (at the root's origin)
    names = {"thumb": "th", "index": "ff", "middle": "mf", "ring": "rf"}
    ref_joints = [f"{names[f]}j{j}" for f in ("index", "middle", "ring", "thumb") for j in range(4)]
    tip_local = {f: np.array([0.012, 0.0, 0.0423 if f == "thumb" else 0.0267]) for f in allegro.fingers}
    rng = np.random.default_rng(2)
    worst = 0.0
    for _ in range(20):
        cfg = random_configuration(allegro, rng)
        obj2world = np.eye(4)
        obj2world[:3, :3], obj2world[:3, 3] = random_rotation(rng), rng.uniform(-0.5, 0.5, 3)
        rec = grasp_record(allegro, cfg, tmp_path, obj2world=obj2world)
        qpos = rec["grasp_qpos"]
        # the root pose, as a free joint would set it: the palm body sits at root @ q_palm
        ref.body_pos[palm] = qpos[:3]
        quat = np.empty(4)
        mujoco.mju_mulQuat(quat, qpos[3:7], q_palm)
        ref.body_quat[palm] = quat
        d.qpos[:] = ref.qpos0
        for name, v in zip(ref_joints, qpos[7:], strict=True):
            d.qpos[ref.jnt_qposadr[ref.joint(name).id]] = v
        mujoco.mj_kinematics(ref, d)
        tips, _ = allegro.fk(cfg.joints)
        hand2world = obj2world @ cfg.hand2obj
        for f, tip in zip(allegro.fingers, tips[0], strict=True):
            mine = hand2world[:3, :3] @ tip + hand2world[:3, 3]
            b = ref.body(f"{names[f]}_distal").id
            theirs = d.xpos[b] + d.xmat[b].reshape(3, 3) @ tip_local[f]
            worst = max(worst, float(np.linalg.norm(mine - theirs)))
    assert worst < TOL_M, f"fingertips differ by up to {worst * 1e3:.3f} mm"


def test_palm2root_is_a_translation():
    np.testing.assert_array_equal(PALM2ROOT[:3, :3], np.eye(3))


def test_not_allegro(tmp_path):
    barrett = Hand.load("barrett")
    rng = np.random.default_rng(3)
    with pytest.raises(ValueError, match="Allegro"):
        grasp_record(barrett, random_configuration(barrett, rng, ("f1", "f2", "f3")), tmp_path)


def test_missing_keys_name_the_file(allegro, tmp_path):
    rec = grasp_record(allegro, random_configuration(allegro, np.random.default_rng(4)), tmp_path)
    del rec["squeeze_qpos"]
    bad = tmp_path / "bad.npy"
    np.save(bad, rec, allow_pickle=True)
    with pytest.raises(ValueError, match=r"bad\.npy.*squeeze_qpos"):
        load_grasp(bad)
    with pytest.raises(ValueError, match="squeeze_qpos"):
        save_grasp(tmp_path / "out.npy", rec)
    assert not (tmp_path / "out.npy").exists()
    short = tmp_path / "short.npy"
    rec["squeeze_qpos"] = np.zeros(22)
    np.save(short, rec, allow_pickle=True)
    with pytest.raises(ValueError, match=r"short\.npy.*\(23,\)"):
        load_grasp(short)
    arr = tmp_path / "arr.npy"
    np.save(arr, np.zeros(3))
    with pytest.raises(ValueError, match=r"arr\.npy"):
        load_grasp(arr)


def test_save_object(tmp_path):
    trimesh = pytest.importorskip("trimesh")
    box = trimesh.creation.box((0.1, 0.05, 0.02))
    folder = save_object(tmp_path / "obj", [(box.vertices, box.faces)], float(box.volume))
    import json

    info = json.loads((folder / "info" / "simplified.json").read_text())
    assert info["mass"] / (info["density"] * info["scale"] ** 3) == pytest.approx(box.volume)
    objs = sorted((folder / "urdf" / "meshes").glob("*.obj"))
    assert len(objs) == 1
    back = trimesh.load(objs[0], force="mesh")
    assert back.volume == pytest.approx(box.volume)

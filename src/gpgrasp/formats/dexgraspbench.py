"""DexGraspBench grasp files, for its evaluator (``gpgrasp export --format dexgraspbench``).

One grasp is one ``.npy`` file holding a pickled dict (``np.save(path, dict)``)::

    {"obj_path": ABS_OBJECT_FOLDER, "obj_scale": s, "obj_pose": [x, y, z, qw, qx, qy, qz],
     "pregrasp_qpos": (23,), "grasp_qpos": (23,), "squeeze_qpos": (23,)}

``obj_scale`` turns mesh units into metres (gpgrasp's meshes are in metres: 1.0); ``obj_pose`` is
the object in the world (scalar-first quaternion). A qpos is the pose of the hand model's root
frame in the world, ``[x, y, z, qw, qx, qy, qz]``, then the 16 joints in DexGraspBench's order:
index j0-j3, middle j0-j3, ring j0-j3, thumb j0-j3 (gpgrasp's order is thumb, index, middle,
ring; the joint angles themselves are the same, see :data:`PALM2ROOT`). The object folder
(:func:`save_object`) holds ``info/simplified.json`` (mass, density, scale) and
``urdf/meshes/*.obj``, one convex piece each.

Only the Allegro hand is written. The pre-grasp and squeeze poses (:func:`grasp_record`): the
pre-grasp is the grasp pose with each contact finger opened 1 cm back against its pad normal,
the squeeze the grasp pose with each contact finger pressed 2 cm further along it (chosen for
their judge on the tuning set, :data:`SQUEEZE_M`), both through
the finger's Jacobian (one least-squares step) and clipped into the joint limits. gpgrasp's
planned approach (10 cm back) is not used: in DexGraspBench's judge it knocks objects away,
while a pre-grasp 1 cm open at the grasp pose does better (issue 16).

Reading (:func:`load_grasp`) unpickles the file: read only files you trust.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import mujoco
import numpy as np

from .._io import atomic_write

__all__ = [
    "DGB_FINGER_ORDER",
    "DGB_FRICTION",
    "DGB_KEYS",
    "PALM2ROOT",
    "grasp_record",
    "load_grasp",
    "open_and_squeezed",
    "root_pose",
    "save_grasp",
    "save_grasps",
    "save_object",
]

DGB_FINGER_ORDER = ("index", "middle", "ring", "thumb")
DGB_KEYS = ("obj_path", "obj_scale", "obj_pose", "pregrasp_qpos", "grasp_qpos", "squeeze_qpos")
QPOS_LEN = 23
#: Their judge's friction (sliding; the object's and the hand's geoms): grasps exported for it are
#: best planned at it (``gpgrasp run --mu 0.6``): a grasp in closure only at the planner's default
#: 0.8 cannot hold against their pushes.
DGB_FRICTION = 0.6
OPEN_M = 0.01
# chosen for their judge (the dexgraspbench protocol: 4 ms, kp 5) on the tuning set (the built-in
# objects' quick runs, seed 1, both routes, every realizable Allegro grasp, 2026-12-21): 16, 22,
# 22, 17 and 18 of 43 grasps passed at 1, 2, 3, 4 and 5 cm; 2 cm, the smaller of the two best
SQUEEZE_M = 0.02

# gpgrasp's Allegro palm frame in DexGraspBench's root frame. Their model is the published MuJoCo
# Allegro (mujoco_menagerie wonik_allegro right_hand.xml) with the palm body's quat set to
# (0, 1, 0, 1)/sqrt(2), i.e. R = [[0, 0, 1], [0, -1, 0], [1, 0, 0]], palm at the root's origin.
# Comparing the two models body for body (every finger base and distal link, at the zero pose)
# puts gpgrasp's palm frame in the reference palm frame at that same R and p = (0.0113, 0,
# -0.0475) m, with the same joint axes and signs (joint angles carry over unchanged). Composed:
# rotation R @ R = I and translation R @ p = (-0.0475, 0, 0.0113): the axes agree (fingers +x,
# closing side +z, index at -y), the palm centre sits 47.5 mm towards the wrist and 11.3 mm
# towards the closing side of their root. Checked in tests/formats/test_dexgraspbench.py.
PALM2ROOT = np.eye(4)
PALM2ROOT[:3, 3] = (-0.0475, 0.0, 0.0113)
PALM2ROOT.setflags(write=False)


def _pose7(T: np.ndarray) -> np.ndarray:
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(T[:3, :3], dtype=np.float64).ravel())
    if q[0] < 0:
        q = -q
    return np.concatenate([T[:3, 3], q])


def _check_allegro(hand) -> None:
    if getattr(hand, "name", None) != "allegro" or tuple(hand.fingers) != (
        "thumb",
        "index",
        "middle",
        "ring",
    ):
        raise ValueError(
            f"DexGraspBench export supports the Allegro hand only, got {getattr(hand, 'name', hand)!r}"
        )


def root_pose(hand2world: np.ndarray) -> np.ndarray:
    """DexGraspBench root pose ``[x, y, z, qw, qx, qy, qz]`` of gpgrasp's palm frame ``hand2world``."""
    T = np.asarray(hand2world, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"hand2world must be (4, 4), got {T.shape}")
    return _pose7(T @ np.linalg.inv(PALM2ROOT))


def dgb_joints(hand, q) -> np.ndarray:
    """gpgrasp's actuated Allegro joints ``q`` (16,) in DexGraspBench's order (16,)."""
    q = np.asarray(q, dtype=np.float64).reshape(-1)
    idx = [hand.joint_names.index(f"{f}_j{j}") for f in DGB_FINGER_ORDER for j in range(4)]
    return q[idx]


def open_and_squeezed(
    hand, q, fingers, open_m: float = OPEN_M, squeeze_m: float = SQUEEZE_M
) -> tuple[np.ndarray, np.ndarray]:
    """The pre-grasp and squeeze joints (gpgrasp's order) of the grasp joints ``q``: each of
    ``fingers`` opened ``open_m`` back against its pad normal, and pressed ``squeeze_m`` further
    along it (any hand; the export's and ``simulate --protocol dexgraspbench``'s definition)."""
    q = np.asarray(q, dtype=np.float64).reshape(-1)
    fingers = tuple(fingers)
    return _moved(hand, q, fingers, -open_m), _moved(hand, q, fingers, squeeze_m)


def _moved(hand, q: np.ndarray, fingers, dist_m: float) -> np.ndarray:
    """``q`` with each of ``fingers`` moved so its tip goes ``dist_m`` along its pad normal."""
    out = q.copy()
    _, normals = hand.fk(q, fingers)
    for f, n in zip(fingers, normals[0], strict=True):
        J = hand.jacobian(q, f)[0]
        idx = hand.finger_joint_indices(f)
        out[idx] += np.linalg.lstsq(J[:, idx], dist_m * n, rcond=None)[0]
    return hand.clip(out)[0]


def grasp_record(
    hand,
    cfg,
    obj_path: str | os.PathLike,
    *,
    obj_scale: float = 1.0,
    obj2world: np.ndarray | None = None,
    open_m: float = OPEN_M,
    squeeze_m: float = SQUEEZE_M,
) -> dict:
    """The DexGraspBench dict of the Allegro configuration ``cfg`` (a ``HandConfiguration``).

    The object sits at ``obj2world`` (default: the world origin); the hand at ``obj2world @
    cfg.hand2obj``. The pre-grasp opens each contact finger ``open_m`` back against its pad
    normal, the squeeze presses it ``squeeze_m`` further along it (see the module docstring);
    the root pose is the same in all three.
    """
    _check_allegro(hand)
    if cfg.hand != hand.name:
        raise ValueError(f"configuration is for hand {cfg.hand!r}, not {hand.name!r}")
    q = hand.check_joints(cfg.joints, "joints")[0]
    obj2world = np.eye(4) if obj2world is None else np.asarray(obj2world, dtype=np.float64)
    root = root_pose(obj2world @ cfg.hand2obj)
    q_open, q_squeeze = open_and_squeezed(hand, q, cfg.fingers, open_m, squeeze_m)
    poses = {"pregrasp_qpos": q_open, "grasp_qpos": q, "squeeze_qpos": q_squeeze}
    rec = {
        "obj_path": str(Path(obj_path).absolute()),
        "obj_scale": float(obj_scale),
        "obj_pose": _pose7(obj2world),
    }
    for key, qq in poses.items():
        rec[key] = np.concatenate([root, dgb_joints(hand, qq)])
    return rec


def _check_record(rec, where) -> dict:
    if not isinstance(rec, dict):
        raise ValueError(f"{where}: a DexGraspBench grasp is a dict, got {type(rec).__name__}")
    missing = [k for k in DGB_KEYS if k not in rec]
    if missing:
        raise ValueError(f"{where}: DexGraspBench grasp lacks keys {missing}")
    if not isinstance(rec["obj_path"], str) or not os.path.isabs(rec["obj_path"]):
        raise ValueError(f"{where}: obj_path must be an absolute path, got {rec['obj_path']!r}")
    out = {"obj_path": rec["obj_path"]}
    try:
        out["obj_scale"] = float(rec["obj_scale"])
    except (TypeError, ValueError):
        raise ValueError(f"{where}: obj_scale must be a number, got {rec['obj_scale']!r}") from None
    if not (np.isfinite(out["obj_scale"]) and out["obj_scale"] > 0):
        raise ValueError(f"{where}: obj_scale must be > 0, got {out['obj_scale']!r}")
    for key, n in (
        ("obj_pose", 7),
        ("pregrasp_qpos", QPOS_LEN),
        ("grasp_qpos", QPOS_LEN),
        ("squeeze_qpos", QPOS_LEN),
    ):
        try:
            a = np.asarray(rec[key], dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"{where}: {key} must be a numeric array ({n},)") from None
        if a.shape != (n,) or not np.isfinite(a).all():
            raise ValueError(f"{where}: {key} must be a finite array ({n},), got shape {a.shape}")
        out[key] = a
    return out


def save_grasp(path: str | os.PathLike, record: dict) -> Path:
    """Write one DexGraspBench grasp ``record`` to ``path`` (``.npy``, atomically)."""
    path = Path(path)
    rec = _check_record(record, path)
    with atomic_write(path, suffix=".npy") as fh:
        np.save(fh, rec, allow_pickle=True)
    return path


def save_grasps(folder: str | os.PathLike, records, prefix: str = "grasp") -> list[Path]:
    """Write ``records`` as ``folder/<prefix>_<i>.npy`` (the folder must exist); their paths."""
    folder = Path(folder)
    return [save_grasp(folder / f"{prefix}_{i:04d}.npy", r) for i, r in enumerate(records)]


def load_grasp(path: str | os.PathLike) -> dict:
    """One DexGraspBench grasp file, keys and shapes checked; ``ValueError`` names the file."""
    try:
        obj = np.load(path, allow_pickle=True)
    except (OSError, ValueError, EOFError) as exc:
        raise ValueError(f"{path}: not a readable .npy file: {exc}") from None
    if not (isinstance(obj, np.ndarray) and obj.dtype == object and obj.shape == ()):
        raise ValueError(f"{path}: a DexGraspBench grasp holds one pickled dict, got an array {obj.shape}")
    return _check_record(obj.item(), path)


def save_object(
    folder: str | os.PathLike, pieces, volume_m3: float, *, mass_kg: float = 0.1, scale: float = 1.0
) -> Path:
    """Write DexGraspBench's object folder; its absolute path.

    ``pieces``: convex parts ((V, F), ...) in mesh units (e.g. from
    :func:`gpgrasp.execution.scene.convex_pieces`), written as ``urdf/meshes/piece_<i>.obj``;
    ``volume_m3`` the object's volume in metres^3. ``info/simplified.json`` holds ``mass``,
    ``scale`` and the ``density`` for which DexGraspBench's ``mass / (density * scale^3)`` is
    the mesh volume in mesh units, so the object weighs ``mass_kg``.
    """
    if not (np.isfinite(volume_m3) and volume_m3 > 0):
        raise ValueError(f"object volume must be > 0 m^3, got {volume_m3!r}")
    if not pieces:
        raise ValueError("no convex pieces to write")
    folder = Path(folder)
    (folder / "info").mkdir(parents=True, exist_ok=True)
    meshes = folder / "urdf" / "meshes"
    meshes.mkdir(parents=True, exist_ok=True)
    for i, (V, F) in enumerate(pieces):
        lines = [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in np.asarray(V, dtype=np.float64)]
        lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in np.asarray(F, dtype=np.int64)]
        with atomic_write(meshes / f"piece_{i:03d}.obj", "w", suffix=".obj") as fh:
            fh.write("\n".join(lines) + "\n")
    volume_units = volume_m3 / scale**3
    info = {
        "mass": float(mass_kg),
        "density": float(mass_kg / (volume_units * scale**3)),
        "scale": float(scale),
    }
    with atomic_write(folder / "info" / "simplified.json", "w", suffix=".json") as fh:
        json.dump(info, fh, indent=2)
    return folder.absolute()

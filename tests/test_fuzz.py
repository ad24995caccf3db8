"""Fuzzing (issue 11): generated bad inputs at every loader and every command of the CLI.

The property, for each loader: a ``ValueError`` whose message names the input (its path). For
each command: exit status 2, one line ``gpgrasp: error: ...`` on stderr naming the file or the
flag, no traceback, and nothing left at ``--out``. Where a generated input may be valid (a
non-manifold mesh, a cloud with some duplicated points) the test accepts success too, and then
checks that the command really wrote its model.

Every example is counted; ``test_fuzz_case_count`` checks the module ran at least 500 of them.
Hypothesis runs derandomized (a fixed sequence of examples), so CI sees the same cases each time.
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import math
import shutil
import signal
import tempfile
import zipfile
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cylinder_grasps import cylinder_grasp
from gpgrasp._io import save_versioned_npz
from gpgrasp.cli import main
from gpgrasp.depth import load_depth, load_depth_views, load_intrinsics, load_mask, load_poses
from gpgrasp.execution import grasps_to_execute
from gpgrasp.formats import load_configurations as load_configurations_ik
from gpgrasp.formats import load_grasps
from gpgrasp.hands import Hand
from gpgrasp.ik import HandConfiguration, IKModel
from gpgrasp.objects import load_object
from gpgrasp.sensing import load_cloud
from gpgrasp.shape.gpis import GPIS


def load_configurations_exec(path):
    """CONFIGS.json as the simulate command reads it: the format's loader, then execution's checks."""
    return grasps_to_execute(*load_configurations_ik(path), source=str(path))


IK_NPZ = Path(__file__).resolve().parents[1] / "src" / "gpgrasp" / "ik" / "models" / "allegro.npz"
CLI_SECONDS = 15  # a command that runs longer than this on a bad input did real work: a failure

CASES: Counter = Counter()


def fuzz(n: int):
    """Hypothesis settings of this module: ``n`` examples, derandomized, no deadline."""
    return settings(
        max_examples=n,
        deadline=None,
        derandomize=True,
        database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )


def count(name: str) -> None:
    CASES[name] += 1


# ------------------------------------------------------------------------------------ helpers
class _Overrun(Exception):
    pass


def _alarm(signum, frame):
    raise _Overrun(f"the command ran more than {CLI_SECONDS} s: a bad input was not rejected first")


def cli(argv: list[str]) -> tuple[int, str, str]:
    """Run ``gpgrasp argv`` in this process: (exit status, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(CLI_SECONDS)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                rc = main([str(a) for a in argv])
            except SystemExit as exc:  # argparse's own errors
                rc = exc.code
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    return rc, out.getvalue(), err.getvalue()


def _no_output(out: Path | None) -> None:
    if out is None:
        return
    assert not out.exists(), f"{out} was written although the input was rejected"
    left = [p.name for p in out.parent.iterdir() if p.name.startswith(f".{out.name}.")]
    assert not left, f"temporary files left beside {out}: {left}"


def _model_command_result(argv, path: Path, out: Path) -> None:
    """``gpgrasp model`` on an input that may be valid: a model with training points, or one line
    naming ``path``, exit 2 and nothing written."""
    rc, _, err = cli(argv)
    if rc == 0:
        assert GPIS.load(out).n_train >= 3
    else:
        assert rc == 2 and str(path) in err and len(err.strip().splitlines()) == 1, err
        _no_output(out)


def assert_rejected(argv, names, out: Path | None = None) -> str:
    """``gpgrasp argv`` exits 2 with one error line naming one of ``names``; nothing at ``out``."""
    rc, _, err = cli(argv)
    lines = err.strip().splitlines()
    assert rc == 2, f"exit status {rc} for {argv}; stderr: {err[-2000:]}"
    assert len(lines) == 1 and lines[0].startswith("gpgrasp: error: "), f"stderr is not one line: {err!r}"
    assert any(str(n) in lines[0] for n in names), f"the error does not name {names}: {lines[0]}"
    _no_output(out)
    return lines[0]


def assert_value_error(fn, path, *args) -> str:
    """``fn(path, *args)`` raises a ``ValueError`` that names ``path``."""
    with pytest.raises(ValueError) as info:
        fn(path, *args)
    msg = str(info.value)
    assert str(path) in msg, f"the error does not name {path}: {msg}"
    return msg


@pytest.fixture(scope="module")
def workdir():
    d = Path(tempfile.mkdtemp(prefix="gpgrasp-fuzz-"))
    yield d
    shutil.rmtree(d, ignore_errors=True)


def fresh(workdir: Path) -> Path:
    """A new empty folder for one example."""
    return Path(tempfile.mkdtemp(dir=workdir))


# ---------------------------------------------------------------------------- valid artifacts
@pytest.fixture(scope="module")
def gp_file(workdir) -> Path:
    """A small valid GP model of a sphere (the base the model-file mutations start from)."""
    rng = np.random.default_rng(7)
    n = rng.normal(size=(80, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    path = workdir / "sphere-gp.npz"
    GPIS().fit(0.05 * n, n).save(path, meta={"object": "sphere"})
    return path


@pytest.fixture(scope="module")
def allegro_hand() -> Hand:
    return Hand.load("allegro")


def grasps_doc() -> dict:
    g = cylinder_grasp([180.0, 40.0, -40.0])
    return {"schema": 1, "kind": "gpgrasp-grasps", "settings": {}, "grasps": [g.to_dict()]}


def configs_doc(hand: Hand) -> dict:
    """A CONFIGS.json of one Allegro configuration: mid-range joints, the palm beside the cylinder."""
    g = cylinder_grasp([180.0, 40.0, -40.0])
    fingers = tuple(hand.contact_fingers)
    cfg = HandConfiguration(
        hand=hand.name,
        joints=hand.joint_limits.mean(axis=1),
        hand2obj=np.eye(4) + np.pad(np.array([[0.0], [0.0], [0.15]]), ((0, 1), (3, 0))),
        fingers=fingers,
        likelihood=1.0,
        min_mahalanobis=1.0,
        error_before_m=np.full(len(fingers), 0.001),
        error_after_m=np.full(len(fingers), 0.0005),
        collision=False,
        grasp_index=0,
    )
    entry = {"index": 0, "grasp": g.to_dict(), "feasible": True, "seconds": 0.1}
    return {
        "schema": 1,
        "kind": "gpgrasp-configurations",
        "hand": hand.name,
        "model": "model.npz",
        "grasps_file": "grasps.json",
        "grasps": [{**entry, "configurations": [cfg.to_dict()]}],
    }


def write_json_text(path: Path, doc) -> Path:
    path.write_text(json.dumps(doc))  # allow_nan: NaN and Infinity are what a broken writer leaves
    return path


def test_the_valid_bases_load(gp_file, allegro_hand, workdir):
    """The files the mutations start from are valid: a rejection is the mutation's doing."""
    d = fresh(workdir)
    assert GPIS.load(gp_file).n_train == 80
    (g,) = load_grasps(write_json_text(d / "g.json", grasps_doc()))
    assert g.k == 3
    path = write_json_text(d / "c.json", configs_doc(allegro_hand))
    data = load_configurations_exec(path)
    assert data["hand"] == "allegro" and len(data["grasps"][0][2]) == 1
    header, results = load_configurations_ik(path)
    assert header["hand"] == "allegro" and results[0].best is not None
    count("bases")


# ------------------------------------------------------------------------------------- meshes
def _box() -> trimesh.Trimesh:
    m = trimesh.creation.box(extents=(0.06, 0.08, 0.1))
    m.apply_translation([0, 0, 0.05])
    return m


def _obj_text(vertices, faces) -> str:
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in np.asarray(vertices, dtype=float).tolist()]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in np.asarray(faces, dtype=int).tolist()]
    return "\n".join(lines) + "\n"


# each maker returns (file bytes, suffix, must the mesh be rejected)
@st.composite
def bad_meshes(draw):
    kind = draw(
        st.sampled_from(
            [
                "empty",
                "random",
                "nan",
                "one_triangle",
                "flat",
                "collinear",
                "huge",
                "tiny",
                "nonmanifold",
                "no_faces",
                "bad_index",
            ]
        )
    )
    suffix = draw(st.sampled_from([".obj", ".stl", ".ply"]))
    if kind == "empty":
        return b"", suffix, True, kind
    if kind == "random":
        return draw(st.binary(min_size=1, max_size=400)), suffix, True, kind
    box = _box()
    if kind == "nan":
        V = box.vertices.copy()
        i, j = draw(st.integers(0, len(V) - 1)), draw(st.integers(0, 2))
        V[i, j] = draw(st.sampled_from([math.nan, math.inf, -math.inf]))
        return _obj_text(V, box.faces).encode(), ".obj", True, kind
    if kind == "no_faces":
        return "".join(f"v {x} {y} {z}\n" for x, y, z in box.vertices).encode(), ".obj", True, kind
    if kind == "bad_index":
        text = _obj_text(box.vertices, box.faces) + f"f 1 2 {draw(st.integers(50, 10**6))}\n"
        return text.encode(), ".obj", True, kind
    if kind == "one_triangle":
        V = draw(st.lists(st.tuples(*[st.floats(-0.1, 0.1, allow_nan=False)] * 3), min_size=3, max_size=3))
        mesh = trimesh.Trimesh(np.array(V), [[0, 1, 2]], process=False)
    elif kind == "flat":
        n = draw(st.integers(2, 6))
        xy = np.stack(np.meshgrid(np.linspace(0, 0.1, n), np.linspace(0, 0.1, n)), -1).reshape(-1, 2)
        V = np.column_stack([xy, np.full(len(xy), draw(st.floats(-1, 1)))])
        F = [[r * n + c, r * n + c + 1, (r + 1) * n + c] for r in range(n - 1) for c in range(n - 1)]
        mesh = trimesh.Trimesh(V, F, process=False)
    elif kind == "collinear":
        t = np.linspace(0, 0.1, 6)
        mesh = trimesh.Trimesh(np.outer(t, [1.0, 2.0, 3.0]), [[0, 1, 2], [2, 3, 4], [3, 4, 5]], process=False)
    elif kind == "huge":
        mesh = box.copy()
        mesh.apply_scale(10.0 ** draw(st.integers(3, 9)))
    elif kind == "tiny":
        mesh = box.copy()
        mesh.apply_scale(10.0 ** -draw(st.integers(3, 9)))
    else:  # a closed box with a fin on one edge: three faces on that edge (may be accepted)
        mesh = box.copy()
        e = mesh.edges_unique[draw(st.integers(0, len(mesh.edges_unique) - 1))]
        V = np.vstack([mesh.vertices, mesh.vertices[e].mean(0) + 0.03])
        F = np.vstack([mesh.faces, [[e[0], e[1], len(V) - 1]]])
        mesh = trimesh.Trimesh(V, F, process=False)
        data = mesh.export(file_type=suffix[1:]) if suffix != ".obj" else _obj_text(V, F)
        return (data.encode() if isinstance(data, str) else data), suffix, False, kind
    data = mesh.export(file_type=suffix[1:])
    return (data.encode() if isinstance(data, str) else data), suffix, True, kind


@pytest.mark.slow
@fuzz(40)
@given(case=bad_meshes())
def test_bad_meshes(workdir, case):
    data, suffix, must_reject, _kind = case
    d = fresh(workdir)
    path = d / f"object{suffix}"
    path.write_bytes(data)
    out = d / "model.npz"
    argv = ["model", path, "--view", "full", "--points", "60", "--out", out]
    if must_reject:
        assert_value_error(load_object, path)
        assert_rejected(argv, [path], out)
    else:
        try:
            load_object(path)
        except ValueError as exc:
            assert str(path) in str(exc)
        _model_command_result(argv, path, out)
    count("meshes")


# -------------------------------------------------------------------------------- point clouds
def _sphere_cloud(n: int, rng) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    return 0.05 * v / np.linalg.norm(v, axis=1, keepdims=True)


@st.composite
def bad_clouds(draw):
    """(array, must it be rejected, kind): the array has 3 columns, 6 with normals, or is malformed."""
    kind = draw(
        st.sampled_from(
            [
                "empty",
                "one",
                "two",
                "duplicates",
                "collinear",
                "nan",
                "nan_normal",
                "zero_normal",
                "columns",
                "some_duplicates",
            ]
        )
    )
    rng = np.random.default_rng(draw(st.integers(0, 2**16)))
    if kind == "empty":
        return np.zeros((0, 3)), True, kind
    if kind == "one":
        return rng.normal(size=(1, 3)), True, kind
    if kind == "two":
        return rng.normal(size=(2, 3)), True, kind
    if kind == "duplicates":
        return np.repeat(rng.normal(size=(1, 3)), draw(st.integers(3, 40)), axis=0), True, kind
    if kind == "collinear":
        t = rng.uniform(-0.1, 0.1, draw(st.integers(3, 40)))
        return np.outer(t, rng.normal(size=3)) + rng.normal(size=3), True, kind
    P = _sphere_cloud(draw(st.integers(20, 60)), rng)
    N = P / np.linalg.norm(P, axis=1, keepdims=True)
    if kind in ("nan", "nan_normal", "zero_normal"):
        A = P if kind == "nan" and draw(st.booleans()) else np.hstack([P, N])
        i = draw(st.integers(0, len(A) - 1))
        if kind == "zero_normal":
            A[i, 3:6] = 0.0
        else:
            j = draw(st.integers(0, A.shape[1] - 1)) if kind == "nan" else draw(st.integers(3, 5))
            A[i, j] = draw(st.sampled_from([math.nan, math.inf, -math.inf]))
        return A, True, kind
    if kind == "columns":
        return rng.normal(size=(draw(st.integers(3, 20)), draw(st.sampled_from([1, 2, 4, 5, 7])))), True, kind
    # some duplicated points of a good cloud: valid, may be accepted
    idx = rng.integers(0, len(P), size=draw(st.integers(1, 10)))
    return np.vstack([P, P[idx]]), False, kind


def _write_cloud(path: Path, A: np.ndarray) -> None:
    suffix = path.suffix
    if suffix == ".npy":
        np.save(path, A)
    elif suffix == ".ply":
        props = ["x", "y", "z", "nx", "ny", "nz", "a", "b"][: A.shape[1]] if A.ndim == 2 else []
        header = ["ply", "format ascii 1.0", f"element vertex {len(A)}"]
        header += [f"property double {q}" for q in props] + ["end_header"]
        body = "\n".join(" ".join(repr(float(v)) for v in row) for row in A)
        path.write_text("\n".join(header) + "\n" + body + ("\n" if len(A) else ""))
    else:
        np.savetxt(path, A, delimiter="," if suffix == ".csv" else " ")


@fuzz(60)
@given(case=bad_clouds(), suffix=st.sampled_from([".xyz", ".txt", ".csv", ".npy", ".ply"]))
def test_bad_point_clouds(workdir, case, suffix):
    A, must_reject, _kind = case
    if suffix == ".ply" and A.shape[1] not in (3, 6):
        suffix = ".xyz"  # a PLY names its columns: x y z [nx ny nz]
    d = fresh(workdir)
    path = d / f"cloud{suffix}"
    _write_cloud(path, A)
    out = d / "model.npz"
    argv = ["model", path, "--points", "60", "--out", out]
    if must_reject:
        assert_value_error(load_cloud, path)
        assert_rejected(argv, [path], out)
    else:
        assert len(load_cloud(path)) == len(A)
        _model_command_result(argv, path, out)
    count("clouds")


# -------------------------------------------------------------------------------- depth images
DEPTH_HW = (24, 32)
DEPTH_K = {"fx": 40.0, "fy": 40.0, "cx": 15.5, "cy": 11.5, "width": 32, "height": 24}


def _valid_depth() -> np.ndarray:
    """A plane 0.5 m away with a bump in the middle (metres)."""
    v, u = np.mgrid[: DEPTH_HW[0], : DEPTH_HW[1]]
    return 0.5 - 0.03 * np.exp(-((u - 16.0) ** 2 + (v - 12.0) ** 2) / 30.0)


def _png(path: Path, a: np.ndarray) -> Path:
    import imageio.v3 as iio

    iio.imwrite(path, a, extension=".png", plugin="pillow")
    return path


@st.composite
def bad_depth_inputs(draw, d: Path):
    """(which file is bad, its path, the valid others): intrinsics, depth image, pose or mask."""
    which = draw(st.sampled_from(["intrinsics", "depth", "pose", "mask"]))
    files = {
        "depth": d / "depth.npy",
        "intrinsics": d / "K.json",
        "pose": None,
        "mask": None,
    }
    np.save(files["depth"], _valid_depth())
    write_json_text(files["intrinsics"], DEPTH_K)
    if which == "intrinsics":
        doc: object = dict(DEPTH_K)
        kind = draw(st.sampled_from(["missing", "focal", "size", "mismatch", "type", "not_object", "text"]))
        key = draw(st.sampled_from(sorted(DEPTH_K)))
        if kind == "missing":
            del doc[key]
        elif kind == "focal":
            doc[draw(st.sampled_from(["fx", "fy"]))] = draw(st.sampled_from([0.0, -1.0, -577.3, -1e-9]))
        elif kind == "size":
            doc[draw(st.sampled_from(["width", "height"]))] = draw(st.sampled_from([0, -32, 31.5, 1e9 + 0.5]))
        elif kind == "mismatch":
            w = draw(st.sampled_from(["width", "height"]))
            doc[w] = DEPTH_K[w] + draw(st.sampled_from([-1, 1, 8, -20]))
        elif kind == "type":
            doc[key] = draw(st.sampled_from(["40", None, True, [40], {"v": 1}]))
        elif kind == "not_object":
            doc = draw(st.sampled_from([[], [1, 2, 3], "K", 3.5, None]))
        if kind == "text":
            files["intrinsics"].write_text(draw(st.sampled_from(["", "{", "fx: 40", "\x00\x01"])))
        else:
            write_json_text(files["intrinsics"], doc)
        return which, files
    if which == "depth":
        kind = draw(st.sampled_from(["zero_png", "zero", "nan", "negative", "ndim", "u8", "junk", "empty"]))
        z = _valid_depth()
        if kind == "zero_png":
            files["depth"] = _png(d / "depth.png", np.zeros(DEPTH_HW, dtype=np.uint16))
        elif kind == "u8":
            files["depth"] = _png(d / "depth.png", np.full(DEPTH_HW, 200, dtype=np.uint8))
        elif kind in ("junk", "empty"):
            files["depth"] = d / draw(st.sampled_from(["depth.png", "depth.npy"]))
            files["depth"].write_bytes(b"" if kind == "empty" else draw(st.binary(min_size=1, max_size=64)))
        else:
            if kind == "zero":
                z = np.zeros(DEPTH_HW)
            elif kind == "nan":
                z = np.full(DEPTH_HW, draw(st.sampled_from([math.nan, math.inf])))
            elif kind == "negative":
                z[draw(st.integers(0, DEPTH_HW[0] - 1)), draw(st.integers(0, DEPTH_HW[1] - 1))] = draw(
                    st.sampled_from([-1e-3, -0.5, -math.inf])
                )
            else:
                z = np.stack([z, z], axis=-1)
            files["depth"] = d / "depth.npy"
            np.save(files["depth"], z)
        return which, files
    if which == "pose":
        T = np.eye(4)
        kind = draw(st.sampled_from(["shape", "scale", "reflect", "row", "nan", "text", "key"]))
        doc = T.tolist()
        if kind == "shape":
            doc = np.eye(draw(st.sampled_from([3, 5])))[: draw(st.integers(1, 3))].tolist()
        elif kind == "scale":
            doc = np.diag([draw(st.sampled_from([2.0, 0.5, 0.0])), 1.0, 1.0, 1.0]).tolist()
        elif kind == "reflect":
            doc = np.diag([1.0, 1.0, -1.0, 1.0]).tolist()
        elif kind == "row":
            T[3, draw(st.integers(0, 2))] = 1.0
            doc = T.tolist()
        elif kind == "nan":
            doc = [[float("nan")] * 4] * 4
        elif kind == "key":
            doc = {"pose": T.tolist()}
        files["pose"] = d / "T.json"
        if kind == "nan":
            files["pose"].write_text(json.dumps(doc))  # NaN as JSON's NaN literal
        elif kind == "text":
            files["pose"].write_text(draw(st.sampled_from(["", "[[1, 0]", "identity"])))
        else:
            write_json_text(files["pose"], doc)
        return which, files
    kind = draw(st.sampled_from(["zero", "size", "ndim", "junk"]))
    files["mask"] = d / draw(st.sampled_from(["mask.png", "mask.npy"]))
    if kind == "junk":
        files["mask"].write_bytes(draw(st.binary(min_size=0, max_size=64)))
        return which, files
    shape = {"zero": DEPTH_HW, "size": (DEPTH_HW[0] + 1, DEPTH_HW[1]), "ndim": (*DEPTH_HW, 2)}[kind]
    a = np.zeros(shape, dtype=np.uint8)
    if kind != "zero":
        a[...] = 255
    if files["mask"].suffix == ".png" and kind != "ndim":
        _png(files["mask"], a)
    else:
        files["mask"] = d / "mask.npy"
        np.save(files["mask"], a)
    return which, files


def _load_views(files: dict):
    return load_depth_views(
        [files["depth"]],
        [files["intrinsics"]],
        None if files["pose"] is None else [files["pose"]],
        None if files["mask"] is None else [files["mask"]],
    )


def test_the_valid_depth_base_loads(workdir):
    d = fresh(workdir)
    np.save(d / "depth.npy", _valid_depth())
    write_json_text(d / "K.json", DEPTH_K)
    (view,) = _load_views({"depth": d / "depth.npy", "intrinsics": d / "K.json", "pose": None, "mask": None})
    assert view.depth.shape == DEPTH_HW and np.isfinite(view.depth).all()
    out = d / "m.npz"
    rc, _, err = cli(["model", d / "depth.npy", "--intrinsics", d / "K.json", "--points", "60", "--out", out])
    assert rc == 0, err
    count("depth")


@fuzz(80)
@given(data=st.data())
def test_bad_depth_inputs(workdir, data):
    d = fresh(workdir)
    which, files = data.draw(bad_depth_inputs(d))
    bad = files[which]
    loader = {
        "intrinsics": load_intrinsics,
        "depth": load_depth,
        "pose": load_poses,
        "mask": lambda p: load_mask(p, DEPTH_HW),
    }[which]
    if not (which == "intrinsics" and _intrinsics_load(bad)):  # else: only its size is off the image's
        assert_value_error(loader, bad)
    assert_value_error(lambda p: _load_views(files), bad)
    out = d / "model.npz"
    argv = ["model", files["depth"], "--intrinsics", files["intrinsics"], "--points", "60", "--out", out]
    if files["pose"] is not None:
        argv += ["--cam2world", files["pose"]]
    if files["mask"] is not None:
        argv += ["--mask", files["mask"]]
    assert_rejected(argv, [bad], out)
    count("depth")


def _intrinsics_load(path: Path) -> bool:
    """Whether the intrinsics file is valid on its own (a width or height off the image's only)."""
    try:
        load_intrinsics(path)
    except ValueError:
        return False
    return True


# --------------------------------------------------------------------------------- model files
def _npz_arrays(path: Path) -> dict:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def _save_raw(path: Path, arrays: dict) -> None:
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)


@st.composite
def bad_models(draw, base: dict, raw: bytes):
    """(file bytes or arrays dict, kind) of a broken GP model file."""
    kind = draw(
        st.sampled_from(
            [
                "truncated",
                "random",
                "schema",
                "kind",
                "ik",
                "missing",
                "shape",
                "nan",
                "meta",
                "params",
                "param_value",
                "tag_shape",
                "zip_junk",
                "n_surface",
                "scale",
            ]
        )
    )
    a = copy.deepcopy(base)
    if kind == "truncated":
        return raw[: draw(st.integers(0, len(raw) - 1))], kind
    if kind == "random":
        return draw(st.binary(min_size=0, max_size=600)), kind
    if kind == "ik":
        return IK_NPZ.read_bytes(), kind
    if kind == "zip_junk":
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w") as z:
            z.writestr(
                draw(st.sampled_from(["X_n.npy", "__kind__.npy", "a.txt"])), draw(st.binary(max_size=64))
            )
        return buf.getvalue(), kind
    if kind == "schema":
        a["__schema__"] = np.array(draw(st.integers(-5, 50).filter(lambda s: s != 1)))
    elif kind == "kind":
        a["__kind__"] = np.array(draw(st.sampled_from(["gp", "ik-gmm", "", "GPIS", "hand-samples"])))
    elif kind == "tag_shape":
        key = draw(st.sampled_from(["__kind__", "__schema__", "__meta__"]))
        a[key] = draw(st.sampled_from([np.array([1, 2]), np.zeros((2, 2)), np.array([b"x"]), np.array(1.5)]))
    elif kind == "missing":
        del a[
            draw(
                st.sampled_from(["X_n", "y", "n_surface", "psi", "L", "alpha", "center", "scale", "normals"])
            )
        ]
    elif kind == "shape":
        key = draw(st.sampled_from(["X_n", "y", "L", "alpha", "center", "normals"]))
        a[key] = np.zeros(draw(st.sampled_from([(0,), (2,), (3, 2), (5, 5, 5), (1,)])))
    elif kind == "nan":
        key = draw(st.sampled_from(["X_n", "y", "L", "alpha", "center", "normals", "psi", "scale"]))
        v = np.array(a[key], dtype=np.float64)
        v.flat[draw(st.integers(0, v.size - 1))] = draw(st.sampled_from([math.nan, math.inf]))
        a[key] = v
    elif kind == "n_surface":
        a["n_surface"] = draw(
            st.sampled_from(
                [np.array(0), np.array(-3), np.array(10**6), np.array([1, 2]), np.array(2.5), np.array("x")]
            )
        )
    elif kind == "scale":
        a["scale"] = np.array(draw(st.sampled_from([0.0, -1.0, 1e-300])))
    elif kind == "meta":
        a["__meta__"] = np.array(draw(st.sampled_from(["", "{", "[1, 2]", "null", '"params"', "{}"])))
    else:
        meta = json.loads(str(a["__meta__"]))
        if kind == "params":
            del meta["params"][draw(st.sampled_from(sorted(meta["params"])))]
        else:
            key = draw(
                st.sampled_from(["sigma", "psi_factor", "n_outer", "outer_radius", "jitter", "max_jitter"])
            )
            bad = [-1.0, "x", None, [1.0], float("nan"), float("inf")]
            bad += {
                "sigma": [0.0],
                "psi_factor": [0.0],
                "outer_radius": [1.0, 0.5],
                "n_outer": [0, 3, 2.5],
            }.get(key, [])
            meta["params"][key] = draw(st.sampled_from(bad))
        a["__meta__"] = np.array(json.dumps(meta))
    return a, kind


@pytest.fixture(scope="module")
def gp_base(gp_file):
    return _npz_arrays(gp_file), gp_file.read_bytes()


def test_bad_model_files(workdir, gp_base):
    base, raw = gp_base

    @fuzz(90)
    @given(case=bad_models(base, raw))
    def run(case):
        content, _kind = case
        d = fresh(workdir)
        path = d / "model.npz"
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            _save_raw(path, content)
        assert_value_error(GPIS.load, path)
        out = d / "grasps.json"
        assert_rejected(["plan", path, "--starts", "4", "--workers", "1", "--out", out], [path], out)
        count("models")

    run()


# ----------------------------------------------------------------------------- JSON documents
BAD_SCALARS = [math.nan, math.inf, -math.inf, "x", None, [1.0, 2.0], {"a": 1}]
BAD_ARRAYS = [
    math.nan,
    None,
    "x",
    [],
    [[1.0, 2.0]],
    [[1.0, math.nan, 0.0]] * 3,
    [[1.0, 2.0, 3.0], [1.0]],
    {"a": 1},
    [[[1.0]]],
]
GRASP_ARRAYS = ("contacts_m", "normals", "contacts_n", "variances", "phi")
GRASP_SCALARS = ("Q_cm", "epsilon", "s_thresh", "mu", "start", "iterations", "seconds", "violation")


def _grasp_mutation(draw, g: dict) -> str:
    """Break one grasp record in place; return what was done."""
    how = draw(st.sampled_from(["drop", "array", "scalar", "not_dict", "count"]))
    if how == "drop":
        key = draw(st.sampled_from((*GRASP_ARRAYS, *GRASP_SCALARS, "status")))
        del g[key]
    elif how == "array":
        key = draw(st.sampled_from(GRASP_ARRAYS))
        g[key] = draw(st.sampled_from(BAD_ARRAYS))
    elif how == "scalar":
        key = draw(st.sampled_from(GRASP_SCALARS))
        g[key] = draw(st.sampled_from(BAD_SCALARS))
    elif how == "not_dict":
        return "not_dict"
    else:  # contacts and normals disagree in count
        g["normals"] = g["normals"][:2]
        key = "normals"
    return f"{how} {key}"


@st.composite
def bad_grasp_docs(draw, configs: dict):
    doc = grasps_doc()
    what = draw(
        st.sampled_from(
            ["grasp", "grasp", "grasp", "kind", "schema", "grasps", "configs", "not_json", "mixed"]
        )
    )
    if what == "grasp":
        done = _grasp_mutation(draw, doc["grasps"][0])
        if done == "not_dict":
            doc["grasps"][0] = draw(st.sampled_from([None, 3, "grasp", [1, 2]]))
        return doc, done
    if what == "kind":
        doc["kind"] = draw(st.sampled_from([None, "gpgrasp-configurations", "grasps", 1]))
        if draw(st.booleans()):
            del doc["kind"]
    elif what == "schema":
        doc["schema"] = draw(st.sampled_from([0, 2, None, "1", 99]))
    elif what == "grasps":
        doc["grasps"] = draw(st.sampled_from([None, {}, "x", 3]))
    elif what == "configs":
        return configs, "configs"
    elif what == "mixed":
        g4 = cylinder_grasp([0.0, 90.0, 180.0, 270.0]).to_dict()
        doc["grasps"].append(g4)
    else:
        return draw(st.sampled_from(["", "{", "[1, 2]", "null", "\x00\x01", "NaN"])), "not_json"
    return doc, what


def _write_doc(path: Path, doc) -> None:
    if isinstance(doc, str):
        path.write_text(doc)
    else:
        write_json_text(path, doc)


def test_bad_grasps_files(workdir, gp_file, allegro_hand):
    configs = configs_doc(allegro_hand)

    @fuzz(80)
    @given(case=bad_grasp_docs(configs))
    def run(case):
        doc, _what = case
        d = fresh(workdir)
        path = d / "grasps.json"
        _write_doc(path, doc)
        assert_value_error(load_grasps, path)
        out = d / "configs.json"
        argv = ["ik", path, "--hand", "allegro", "--model", gp_file, "--out", out]
        assert_rejected(argv, [path], out)
        count("grasps")

    run()


CONFIG_KEYS = (
    "hand",
    "joints",
    "hand2obj",
    "fingers",
    "likelihood",
    "min_mahalanobis",
    "error_before_m",
    "error_after_m",
    "collision",
)


@st.composite
def bad_config_docs(draw, base: dict, grasps: dict):
    doc = copy.deepcopy(base)
    entry = doc["grasps"][0]
    cfg = entry["configurations"][0]
    what = draw(
        st.sampled_from(
            ["cfg", "cfg", "cfg", "grasp", "entry", "hand", "kind", "schema", "grasps", "not_json"]
        )
    )
    if what == "cfg":
        how = draw(st.sampled_from(["drop", "value", "joints", "transform", "fingers", "other_hand"]))
        base_joints = list(cfg["joints"])
        n = len(base_joints)
        if how == "drop":
            del cfg[draw(st.sampled_from(CONFIG_KEYS))]
        elif how == "value":
            key = draw(st.sampled_from(("likelihood", "min_mahalanobis", "error_before_m", "error_after_m")))
            cfg[key] = draw(st.sampled_from(BAD_SCALARS))
        elif how == "joints":
            cfg["joints"] = draw(
                st.sampled_from(
                    [
                        cfg["joints"][:-1],
                        cfg["joints"] + [0.0],
                        [math.nan] * n,
                        [10.0] * n,
                        None,
                        "x",
                        [[0.0] * n],
                    ]
                )
            )
        elif how == "transform":
            cfg["hand2obj"] = draw(
                st.sampled_from(
                    [np.eye(3).tolist(), (2 * np.eye(4)).tolist(), [[math.nan] * 4] * 4, None, "x", [[1.0]]]
                )
            )
        elif how == "fingers":
            cfg["fingers"] = draw(st.sampled_from([["thumb", "index"], ["a", "b", "c"], [], None, 3]))
        else:  # another hand's configuration in this hand's file
            cfg["hand"] = "barrett"
            cfg["joints"] = cfg["joints"][:4]
        # joint counts, limits and finger names are the hand's: only the loader of the execution
        # stage (which loads the hand) can tell them wrong
        joints, fingers = cfg.get("joints"), cfg.get("fingers")
        needs_hand = (
            how == "joints"
            and isinstance(joints, list)
            and joints in (base_joints[:-1], [*base_joints, 0.0], [10.0] * n)
        ) or (how == "fingers" and fingers == ["a", "b", "c"])
        return doc, f"cfg {how}" + (" (hand)" if needs_hand else "")
    if what == "grasp":
        done = _grasp_mutation(draw, entry["grasp"])
        if done == "not_dict":
            entry["grasp"] = draw(st.sampled_from([None, 3, "grasp"]))
        return doc, done
    if what == "entry":
        key = draw(st.sampled_from(["index", "grasp", "configurations", "not_dict"]))
        if key == "not_dict":
            doc["grasps"][0] = draw(st.sampled_from([None, 3, "x", [1]]))
        elif draw(st.booleans()):
            del entry[key]
        else:
            entry[key] = draw(st.sampled_from([None, "x", math.nan, {"a": 1}]))
        return doc, f"entry {key}"
    if what == "hand":  # the file names another hand than its configurations'
        doc["hand"] = draw(st.sampled_from(["barrett", "shadow", None, 3]))
    elif what == "kind":
        doc["kind"] = draw(st.sampled_from([None, "gpgrasp-grasps", "configs"]))
        if draw(st.booleans()):
            return grasps, "a grasps file"
    elif what == "schema":
        doc["schema"] = draw(st.sampled_from([0, 2, None, "1"]))
    elif what == "grasps":
        doc["grasps"] = draw(st.sampled_from([None, {}, "x", 3, [None]]))
    else:
        return draw(st.sampled_from(["", "{", "[]", "null", "\x00\x01"])), "not_json"
    return doc, what


def test_bad_configurations_files(workdir, allegro_hand):
    base, grasps = configs_doc(allegro_hand), grasps_doc()

    @fuzz(90)
    @given(case=bad_config_docs(base, grasps))
    def run(case):
        doc, what = case
        d = fresh(workdir)
        path = d / "configs.json"
        _write_doc(path, doc)
        assert_value_error(load_configurations_exec, path)
        if what.endswith("(hand)"):
            try:
                load_configurations_ik(path)
            except ValueError as exc:
                assert str(path) in str(exc)
        else:
            assert_value_error(load_configurations_ik, path)
        anim = d / "replay.html"
        argv = [
            "simulate",
            path,
            "--object",
            "cylinder",
            "--trials",
            "1",
            "--workers",
            "1",
            "--no-disturbance",
            "--animation",
            anim,
        ]
        assert_rejected(argv, [path], anim)
        count("configs")

    run()


@fuzz(25)
@given(
    content=st.one_of(
        st.binary(max_size=200),
        st.sampled_from(["ik", "gp", "grasps", "configs"]),
    )
)
def test_other_kinds_as_ik_model(workdir, gp_file, allegro_hand, content):
    """``--ik`` given a GP model, a JSON file, random bytes: rejected naming the file."""
    d = fresh(workdir)
    path = d / "ik.npz"
    if content == "gp":
        shutil.copy(gp_file, path)
    elif content == "grasps":
        write_json_text(path, grasps_doc())
    elif content == "configs":
        write_json_text(path, configs_doc(allegro_hand))
    elif content == "ik":  # an IK model of another hand given for allegro
        arrays = _npz_arrays(IK_NPZ)
        meta = json.loads(str(arrays.pop("__meta__")))
        meta["hand"] = "barrett"
        kind, schema = str(arrays.pop("__kind__")), int(arrays.pop("__schema__"))
        save_versioned_npz(path, kind, schema, arrays, meta)
    else:
        path.write_bytes(content)
    if content != "ik":
        assert_value_error(IKModel.load, path)
    grasps = write_json_text(d / "grasps.json", grasps_doc())
    out = d / "configs.json"
    argv = ["ik", grasps, "--hand", "allegro", "--ik", path, "--model", gp_file, "--out", out]
    assert_rejected(argv, [path], out)
    count("ik-models")


# ------------------------------------------------------------------------------- numeric flags
INF, NAN = math.inf, math.nan
POSITIVE = [0.0, -1.0, -1e-9, NAN, INF, -INF]  # floats that must be > 0 and finite
NONNEGATIVE = [-1.0, -1e-12, NAN, INF, -INF]
FINITE = [NAN, INF, -INF]


def _ints_below(minimum: int):
    return st.integers(-(10**6), minimum - 1)


@pytest.fixture(scope="module")
def valid_inputs(workdir, gp_file, allegro_hand):
    d = workdir / "valid"
    d.mkdir(exist_ok=True)
    meshes = d / "meshes"
    meshes.mkdir(exist_ok=True)
    _box().export(meshes / "box.stl")
    np.save(d / "depth.npy", _valid_depth())
    return {
        "depth": str(d / "depth.npy"),
        "intrinsics": str(write_json_text(d / "K.json", DEPTH_K)),
        "model": str(gp_file),
        "grasps": str(write_json_text(d / "grasps.json", grasps_doc())),
        "configs": str(write_json_text(d / "configs.json", configs_doc(allegro_hand))),
        "meshes": str(meshes),
    }


# (command line before the flag, where it writes, flag, bad values: a list of floats or an int strategy)
def flag_cases(v: dict, out: str):
    model = ["model", "cylinder", "--out", f"{out}/m.npz"]
    depth = ["model", v["depth"], "--intrinsics", v["intrinsics"], "--out", f"{out}/m.npz"]
    plan = ["plan", v["model"], "--out", f"{out}/g.json"]
    run = ["run", "cylinder", "--quick", "--out", f"{out}/run"]
    demo = ["demo", "--out", f"{out}/demo"]
    sim = ["simulate", v["configs"], "--object", "cylinder", "--animation", f"{out}/a.html"]
    rep = ["reproduce", "--quick", "--out", f"{out}/rep"]
    tune = ["tune-controllers", "--out", f"{out}/tune"]
    batch = ["batch", v["meshes"], "--out", f"{out}/batch"]
    hand = ["hand", "allegro", "--out", f"{out}/s.npz"]
    train = ["train-ik", "--hand", "allegro", "--out", f"{out}/ik.npz"]
    ik = ["ik", v["grasps"], "--hand", "allegro", "--model", v["model"], "--out", f"{out}/c.json"]
    cases = []
    for base in (model, run, demo):
        cases += [
            (base, "--azimuth", FINITE),
            (base, "--elevation", FINITE),
            (base, "--distance", POSITIVE),
            (base, "--noise", NONNEGATIVE),
            (base, "--seed", _ints_below(0)),
        ]
    cases += [
        (model, "--points", _ints_below(3)),
        (model, "--psi-factor", POSITIVE),
        (model, "--sigma", POSITIVE),
        (model, "--resolution", _ints_below(8)),
        (depth, "--depth-scale", POSITIVE),
        (depth, "--points", _ints_below(3)),
    ]
    for base in (run, demo):
        cases += [
            (base, "--s-thresh", POSITIVE),
            (base, "--mu", POSITIVE),
            (base, "--starts", _ints_below(1)),
            (base, "--grasps", _ints_below(1)),
            (base, "--trials", _ints_below(1)),
            (base, "--workers", _ints_below(1)),
            (base, "--touch", _ints_below(0)),
            (base, "--explore", _ints_below(0)),
        ]
    cases += [
        (plan, "--starts", _ints_below(1)),
        (plan, "--s-thresh", POSITIVE),
        (plan, "--mu", POSITIVE),
        (plan, "--contacts", _ints_below(2)),
        (plan, "--seed", _ints_below(0)),
        (plan, "--workers", _ints_below(1)),
    ]
    cases += [
        (sim, "--trials", _ints_below(1)),
        (sim, "--seed", _ints_below(0)),
        (sim, "--workers", _ints_below(1)),
    ]
    cases += [(rep, "--workers", _ints_below(1)), (rep, "--seed", _ints_below(0))]
    cases += [
        (tune, "--candidates", _ints_below(1)),
        (tune, "--trials", _ints_below(1)),
        (tune, "--grasps", _ints_below(1)),
        (tune, "--workers", _ints_below(1)),
        (tune, "--seed", _ints_below(0)),
    ]
    cases += [
        (batch, "--s-thresh", POSITIVE),
        (batch, "--workers", _ints_below(1)),
        (batch, "--seed", _ints_below(0)),
    ]
    cases += [
        (hand, "--sample", _ints_below(1)),
        (["hand", "allegro", "--sample", "5", "--out", f"{out}/s.npz"], "--seed", _ints_below(0)),
    ]
    cases += [
        (train, "--samples", _ints_below(1)),
        (train, "--train-fraction", [0.0, 1.0, 1.5, -0.2, NAN, INF]),
        (train, "--bic-samples", _ints_below(1)),
        (train, "--fit-samples", _ints_below(1)),
        (train, "--cv", st.one_of(_ints_below(0), st.just(1))),
        (train, "--seed", _ints_below(0)),
        ([*train, "--grasp-like"], "--pad-angle", [0.0, -5.0, 180.5, NAN, INF]),
        ([*train, "--grasp-like"], "--max-radius", NONNEGATIVE),
        ([*train, "--grasp-like"], "--hold-fraction", NONNEGATIVE),
    ]
    cases += [
        (ik, "--table-z", FINITE),
        (ik, "--samples", _ints_below(0)),
        (ik, "--candidates", _ints_below(1)),
    ]
    return cases


def _flag_case_ids():
    return [
        f"{b[0]}{' depth' if '--intrinsics' in b else ''} {f}"
        for b, f, _ in flag_cases(
            {"model": "", "grasps": "", "configs": "", "meshes": "", "depth": "", "intrinsics": ""}, ""
        )
    ]


@pytest.mark.parametrize("case", range(len(_flag_case_ids())), ids=_flag_case_ids())
def test_bad_numeric_flags(workdir, valid_inputs, case):
    base, flag, values = flag_cases(valid_inputs, "{out}")[case]
    strategy = st.sampled_from(values) if isinstance(values, list) else values

    @fuzz(6)
    @given(value=strategy)
    def run(value):
        d = fresh(workdir)
        argv = [a.replace("{out}", str(d)) for a in base]
        text = repr(value) if isinstance(value, float) else str(value)  # nan, inf, -inf, -1e-09, ...
        assert_rejected([*argv, f"{flag}={text}"], [flag])
        assert list(d.iterdir()) == [], f"{flag}={text} left {list(d.iterdir())}"
        count("flags")

    run()


# ----------------------------------------------------------------------------------- the count
def test_fuzz_case_count():
    """At least 500 generated cases ran (only meaningful when the whole module ran)."""
    ran = sum(CASES.values())
    expected = {"bases", "meshes", "clouds", "depth", "models", "grasps", "configs", "ik-models", "flags"}
    if not expected <= set(CASES):
        pytest.skip(f"only part of the module ran: {dict(CASES)}")
    print(f"fuzz: {ran} generated cases: {dict(CASES)}")
    assert ran >= 500, dict(CASES)

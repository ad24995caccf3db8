"""The hand spec file: what gpgrasp needs to know about a hand beyond its MuJoCo model.

A spec is a TOML file beside (or pointing at) an MJCF or URDF model. It names the actuated joints
and their limits, the joint couplings, the palm frame, and per finger the distal body, the
fingertip contact point and pad normal in that body's frame and the touch sensor. See the
built-in ``models/barrett.toml``, ``models/allegro.toml`` and ``models/leap.toml``, and the README
section "Add your own hand". This module only reads and checks the file; checking it against the model is
:class:`gpgrasp.hands.Hand`'s job.

Keys (metres, radians)::

    name = "myhand"                   # optional, defaults to the file's stem
    model = "myhand.xml"              # MJCF or URDF, relative to the spec file
    palm = "palm"                     # body or site whose frame is the palm frame
    contact_fingers = ["a", "b", "c"] # optional, defaults to the first three fingers
    exclude = [["palm", "a_link"]]    # optional extra body pairs left out of self-collision
    [joints]                          # actuated joints in order: [lower, upper] or "model"
    [[couplings]]                     # joint = offset + ratio * follows (MuJoCo's polycoef)
    [fingers.NAME]                    # body, tip_m, pad_normal, pad_radius_m, touch_sensor,
                                      # pad_shape ("sphere" or "flat": pad_axis, pad_extent_m)
    [actuators]                       # optional kp, kv for actuators gpgrasp adds
"""

from __future__ import annotations

import math
import os
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["CouplingSpec", "FingerSpec", "HandSpec", "load_spec"]

_TOP_KEYS = {
    "name",
    "model",
    "palm",
    "contact_fingers",
    "exclude",
    "joints",
    "couplings",
    "fingers",
    "actuators",
}
_FINGER_KEYS = {
    "body",
    "tip_m",
    "pad_normal",
    "pad_radius_m",
    "touch_sensor",
    "pad_shape",
    "pad_axis",
    "pad_extent_m",
}
PAD_SHAPES = ("sphere", "flat")
_COUPLING_KEYS = {"joint", "follows", "ratio", "offset"}
_ACTUATOR_KEYS = {"kp", "kv"}


@dataclass(frozen=True)
class CouplingSpec:
    """``joint - ref(joint) = offset + ratio * (follows - ref(follows))``, as MuJoCo's equality."""

    joint: str
    follows: str
    ratio: float
    offset: float = 0.0


@dataclass(frozen=True)
class FingerSpec:
    """A finger's contact: point ``tip_m`` and unit outward ``pad_normal`` in ``body``'s frame.

    ``pad_shape`` is the pad's form about that point: ``"sphere"`` (a rounded tip of
    ``pad_radius_m``, its centre ``tip_m - pad_radius_m pad_normal``) or ``"flat"`` (a face of
    normal ``pad_normal`` through ``tip_m``, usable from ``pad_extent_m[0]`` to ``[1]`` along the
    unit ``pad_axis`` and from ``[2]`` to ``[3]`` along ``pad_normal x pad_axis``, metres).
    """

    name: str
    body: str
    tip_m: tuple[float, float, float]
    pad_normal: tuple[float, float, float]
    pad_radius_m: float = 0.012
    touch_sensor: str | None = None
    pad_shape: str = "sphere"
    pad_axis: tuple[float, float, float] | None = None
    pad_extent_m: tuple[float, float, float, float] | None = None

    @property
    def pad_centre_m(self) -> np.ndarray:
        """The rounded pad's centre in ``body``'s frame: ``tip_m - pad_radius_m pad_normal``."""
        u = np.asarray(self.pad_normal, dtype=np.float64)
        return np.asarray(self.tip_m, dtype=np.float64) - self.pad_radius_m * u / np.linalg.norm(u)


@dataclass(frozen=True)
class HandSpec:
    """A parsed spec file. ``joint_limits`` holds ``None`` where the model's range is to be used."""

    name: str
    path: Path | None
    model: Path | None
    palm: str
    joints: tuple[str, ...]
    joint_limits: tuple[tuple[float, float] | None, ...]
    couplings: tuple[CouplingSpec, ...]
    fingers: tuple[FingerSpec, ...]
    contact_fingers: tuple[str, ...]
    exclude: tuple[tuple[str, str], ...] = ()
    actuator_kp: float = 1.0
    actuator_kv: float = 0.05

    def finger(self, name: str) -> FingerSpec:
        """The finger called ``name``."""
        for f in self.fingers:
            if f.name == name:
                return f
        raise ValueError(f"hand {self.name!r} has no finger {name!r}; it has {self.finger_names}")

    @property
    def finger_names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.fingers)

    def to_dict(self) -> dict:
        """The spec as plain JSON-ready data."""
        return {
            "name": self.name,
            "path": str(self.path) if self.path else None,
            "model": str(self.model) if self.model else None,
            "palm": self.palm,
            "joints": list(self.joints),
            "joint_limits": [list(x) if x else None for x in self.joint_limits],
            "couplings": [vars(c) for c in self.couplings],
            "fingers": {
                f.name: {
                    "body": f.body,
                    "tip_m": list(f.tip_m),
                    "pad_normal": list(f.pad_normal),
                    "pad_radius_m": f.pad_radius_m,
                    "touch_sensor": f.touch_sensor,
                    "pad_shape": f.pad_shape,
                    **(
                        {"pad_axis": list(f.pad_axis), "pad_extent_m": list(f.pad_extent_m)}
                        if f.pad_shape == "flat"
                        else {}
                    ),
                }
                for f in self.fingers
            },
            "contact_fingers": list(self.contact_fingers),
            "exclude": [list(p) for p in self.exclude],
        }


def load_spec(path: str | os.PathLike) -> HandSpec:
    """Read and check a spec file (types, shapes, unique names); ``ValueError`` if it is bad."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"hand spec {path} does not exist")
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"hand spec {path} cannot be read: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"hand spec {path} is not valid TOML: {exc}") from None
    return parse_spec(data, path=path)


def parse_spec(data: dict, *, path: Path | None = None) -> HandSpec:
    """Build a :class:`HandSpec` from the TOML tables ``data`` (``path`` for messages and files)."""
    where = f"hand spec {path}" if path else "hand spec"

    def fail(msg: str):
        raise ValueError(f"{where}: {msg}")

    unknown = set(data) - _TOP_KEYS
    if unknown:
        fail(f"unknown keys {sorted(unknown)}; known: {sorted(_TOP_KEYS)}")

    name = data.get("name", path.stem if path else "hand")
    if not isinstance(name, str) or not name:
        fail(f"'name' must be a non-empty string, got {name!r}")

    model = data.get("model")
    if model is not None:
        if not isinstance(model, str) or not model:
            fail(f"'model' must be a file name, got {model!r}")
        model = Path(model)
        if not model.is_absolute() and path is not None:
            model = path.parent / model

    palm = data.get("palm")
    if not isinstance(palm, str) or not palm:
        fail(f"'palm' must name the body or site of the palm frame, got {palm!r}")

    joints, limits = _joints(data.get("joints"), fail)
    couplings = _couplings(data.get("couplings", []), joints, fail)
    fingers = _fingers(data.get("fingers"), fail)

    names = [f.name for f in fingers]
    contact = data.get("contact_fingers", names[:3])
    if not isinstance(contact, list) or not all(isinstance(c, str) for c in contact) or not contact:
        fail(f"'contact_fingers' must be a list of finger names, got {contact!r}")
    for c in contact:
        if c not in names:
            fail(f"contact finger {c!r} is not one of the fingers {names}")
    if len(set(contact)) != len(contact):
        fail(f"'contact_fingers' names a finger twice: {contact}")

    exclude = data.get("exclude", [])
    if not isinstance(exclude, list) or not all(
        isinstance(p, list) and len(p) == 2 and all(isinstance(b, str) for b in p) for p in exclude
    ):
        fail(f"'exclude' must be a list of [body, body] pairs, got {exclude!r}")

    act = data.get("actuators", {})
    if not isinstance(act, dict) or set(act) - _ACTUATOR_KEYS:
        fail(f"'[actuators]' may hold only {sorted(_ACTUATOR_KEYS)}, got {act!r}")
    kp, kv = act.get("kp", 1.0), act.get("kv", 0.05)
    for key, v in (("kp", kp), ("kv", kv)):
        if not isinstance(v, int | float) or not math.isfinite(v) or v < 0 or (key == "kp" and v == 0):
            fail(f"actuators.{key} must be a positive number, got {v!r}")

    return HandSpec(
        name=name,
        path=path,
        model=model,
        palm=palm,
        joints=tuple(joints),
        joint_limits=tuple(limits),
        couplings=tuple(couplings),
        fingers=tuple(fingers),
        contact_fingers=tuple(contact),
        exclude=tuple((p[0], p[1]) for p in exclude),
        actuator_kp=float(kp),
        actuator_kv=float(kv),
    )


def _joints(joints_tab, fail) -> tuple[list[str], list]:
    """The ``[joints]`` table: actuated joint names and their limits (None: the model's)."""
    if not isinstance(joints_tab, dict) or not joints_tab:
        fail("'[joints]' must list the actuated joints, e.g. 'j1 = [0.0, 1.57]'")
    joints, limits = [], []
    for jname, lim in joints_tab.items():
        joints.append(jname)
        if isinstance(lim, str) and lim == "model":
            limits.append(None)
            continue
        if (
            not isinstance(lim, list)
            or len(lim) != 2
            or not all(isinstance(v, int | float) and math.isfinite(v) for v in lim)
        ):
            fail(f'joint {jname!r}: limits must be [lower, upper] in radians or "model", got {lim!r}')
        lo, hi = float(lim[0]), float(lim[1])
        if not lo < hi:
            fail(f"joint {jname!r}: lower limit {lo} must be below upper limit {hi}")
        limits.append((lo, hi))
    return joints, limits


def _couplings(raw_c, joints: list[str], fail) -> list[CouplingSpec]:
    """The ``[[couplings]]`` tables, checked against the actuated ``joints``."""
    couplings = []
    if not isinstance(raw_c, list):
        fail("'couplings' must be an array of tables ([[couplings]])")
    for i, c in enumerate(raw_c):
        if not isinstance(c, dict):
            fail(f"coupling {i} must be a table")
        unknown = set(c) - _COUPLING_KEYS
        if unknown:
            fail(f"coupling {i}: unknown keys {sorted(unknown)}; known: {sorted(_COUPLING_KEYS)}")
        for key in ("joint", "follows"):
            if not isinstance(c.get(key), str):
                fail(f"coupling {i}: '{key}' must be a joint name, got {c.get(key)!r}")
        ratio, offset = c.get("ratio", 1.0), c.get("offset", 0.0)
        for key, v in (("ratio", ratio), ("offset", offset)):
            if not isinstance(v, int | float) or not math.isfinite(v):
                fail(f"coupling {i} ({c['joint']}): '{key}' must be a number, got {v!r}")
        couplings.append(CouplingSpec(c["joint"], c["follows"], float(ratio), float(offset)))
    coupled = [c.joint for c in couplings]
    for jn in coupled:
        if coupled.count(jn) > 1:
            fail(f"joint {jn!r} is coupled more than once")
        if jn in joints:
            fail(f"joint {jn!r} is both actuated and coupled")
    for c in couplings:
        if c.follows not in joints:
            fail(
                f"coupling of {c.joint!r} follows {c.follows!r}, which is not an actuated joint "
                f"(actuated: {joints})"
            )
    return couplings


def _fingers(fingers_tab, fail) -> list[FingerSpec]:
    """The ``[fingers.NAME]`` tables, in order."""
    if not isinstance(fingers_tab, dict) or not fingers_tab:
        fail("'[fingers.NAME]' tables are missing: at least one finger is needed")
    fingers = []
    for fname, f in fingers_tab.items():
        if not isinstance(f, dict):
            fail(f"finger {fname!r} must be a table")
        unknown = set(f) - _FINGER_KEYS
        if unknown:
            fail(f"finger {fname!r}: unknown keys {sorted(unknown)}; known: {sorted(_FINGER_KEYS)}")
        if not isinstance(f.get("body"), str):
            fail(f"finger {fname!r}: 'body' must name its distal body, got {f.get('body')!r}")
        tip = _vec3(f.get("tip_m"), f"finger {fname!r}: 'tip_m'", fail)
        normal = np.array(_vec3(f.get("pad_normal"), f"finger {fname!r}: 'pad_normal'", fail))
        norm = float(np.linalg.norm(normal))
        if norm < 1e-9:
            fail(f"finger {fname!r}: 'pad_normal' must have non-zero length")
        radius = f.get("pad_radius_m", 0.012)
        if not isinstance(radius, int | float) or not radius > 0 or not math.isfinite(radius):
            fail(f"finger {fname!r}: 'pad_radius_m' must be > 0, got {radius!r}")
        touch = f.get("touch_sensor")
        if touch is not None and not isinstance(touch, str):
            fail(f"finger {fname!r}: 'touch_sensor' must be a sensor name, got {touch!r}")
        normal = normal / norm
        shape, axis, extent = _pad_shape(fname, f, normal, fail)
        fingers.append(
            FingerSpec(
                fname,
                f["body"],
                tip,
                tuple(float(v) for v in normal),
                float(radius),
                touch,
                shape,
                axis,
                extent,
            )
        )
    return fingers


def _pad_shape(fname: str, f: dict, normal: np.ndarray, fail):
    """``(pad_shape, pad_axis, pad_extent_m)`` of a finger table: the axis made perpendicular to
    the pad normal and unit, the extent four numbers ``lo <= 0 <= hi`` twice (flat pads only)."""
    shape = f.get("pad_shape", "sphere")
    if shape not in PAD_SHAPES:
        fail(f"finger {fname!r}: 'pad_shape' must be one of {list(PAD_SHAPES)}, got {shape!r}")
    if shape == "sphere":
        if "pad_axis" in f or "pad_extent_m" in f:
            fail(f"finger {fname!r}: 'pad_axis' and 'pad_extent_m' belong to a flat pad")
        return shape, None, None
    axis = np.array(_vec3(f.get("pad_axis"), f"finger {fname!r}: 'pad_axis'", fail))
    axis = axis - (axis @ normal) * normal
    if np.linalg.norm(axis) < 1e-6:
        fail(f"finger {fname!r}: 'pad_axis' must not be parallel to 'pad_normal'")
    axis /= np.linalg.norm(axis)
    ext = f.get("pad_extent_m")
    if (
        not isinstance(ext, list)
        or len(ext) != 4
        or not all(isinstance(x, int | float) and math.isfinite(x) for x in ext)
        or not (ext[0] <= 0.0 <= ext[1] and ext[2] <= 0.0 <= ext[3])
    ):
        fail(
            f"finger {fname!r}: 'pad_extent_m' must be [lo1, hi1, lo2, hi2] with lo <= 0 <= hi "
            f"(metres about tip_m), got {ext!r}"
        )
    return shape, tuple(float(v) for v in axis), tuple(float(v) for v in ext)


def _vec3(v, what: str, fail) -> tuple[float, float, float]:
    if (
        not isinstance(v, list)
        or len(v) != 3
        or not all(isinstance(x, int | float) and math.isfinite(x) for x in v)
    ):
        fail(f"{what} must be three numbers, got {v!r}")
    return (float(v[0]), float(v[1]), float(v[2]))

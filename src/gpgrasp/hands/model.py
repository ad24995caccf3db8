"""Building a hand's MuJoCo model from its spec: reading the model, checking it, adding what is missing.

The room between a spec (:mod:`~gpgrasp.hands.spec`) and a compiled ``MjModel``: where the
built-in hands live (:data:`BUILTIN_HANDS`, :data:`MODELS_DIR`), how a name or a spec file
becomes a model file, the palm frame (:func:`palm_frame`), the checks of a spec against its
model (:func:`validate_model`: every joint below the palm actuated or coupled, limits within the
model's, fingers and touch sensors present, couplings and servo ranges consistent), and the
additions gpgrasp makes (:func:`build_mjspec`: excluded parent-child pairs, missing coupling
equalities, missing position servos). Every failure is a ``ValueError`` that names the spec.
"""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np

from .._geometry import quat_to_mat
from .spec import HandSpec

__all__ = [
    "BUILTIN_HANDS",
    "LIMIT_TOL",
    "MODELS_DIR",
    "build_mjspec",
    "builtin_spec_path",
    "palm_frame",
    "validate_model",
    "with_contact_fingers",
]

BUILTIN_HANDS = ("barrett", "allegro", "leap")
MODELS_DIR = Path(__file__).with_name("models")
LIMIT_TOL = 1e-9  # radians (or metres) a joint may sit outside its limits before it is an error

_OBJ = mujoco.mjtObj


def builtin_spec_path(name_or_spec: str | os.PathLike) -> Path:
    """The spec file of a built-in hand name, or ``name_or_spec`` itself once checked to be a spec."""
    if isinstance(name_or_spec, str) and name_or_spec in BUILTIN_HANDS:
        return MODELS_DIR / f"{name_or_spec}.toml"
    path = Path(name_or_spec)
    if path.suffix.lower() in (".xml", ".urdf"):
        raise ValueError(
            f"{path} is a model, not a spec: give the spec .toml that names it, or use "
            "Hand.from_files(model, spec)"
        )
    if not path.is_file():
        raise ValueError(
            f"{str(name_or_spec)!r} is neither a built-in hand {list(BUILTIN_HANDS)} "
            "nor an existing spec file"
        )
    return path


def with_contact_fingers(spec: HandSpec, fingers) -> HandSpec:
    """``spec`` with another 3-contact default ``fingers`` (names of its fingers, distinct)."""
    if isinstance(fingers, str):
        fingers = [fingers]
    fingers = tuple(fingers)
    for f in fingers:
        if f not in spec.finger_names:
            raise ValueError(f"contact finger {f!r} is not one of {list(spec.finger_names)}")
    if not fingers or len(set(fingers)) != len(fingers):
        raise ValueError(f"contact_fingers must name distinct fingers, got {list(fingers)}")
    return replace(spec, contact_fingers=fingers)


def palm_frame(model, name: str):
    """``(root, (pos, R))``: the hand's root body and the palm frame in it; None if no such name.

    The palm is a body or a site; the root is the palm's body, or, when that body is welded to
    its parent (no joints), the highest link of that rigid group below the world, so that a
    fixed "palm" or "grasp frame" link of a URDF works as well as the hand's base itself.
    """
    body = mujoco.mj_name2id(model, _OBJ.mjOBJ_BODY, name)
    pos, R = np.zeros(3), np.eye(3)
    if body < 0:
        site = mujoco.mj_name2id(model, _OBJ.mjOBJ_SITE, name)
        if site < 0:
            return None
        body = int(model.site_bodyid[site])
        pos, R = model.site_pos[site].astype(np.float64), quat_to_mat(model.site_quat[site])
    while model.body_jntnum[body] == 0 and model.body_parentid[body] != 0:
        # express the palm in the parent's frame and climb
        Rb = quat_to_mat(model.body_quat[body])
        pos, R = model.body_pos[body] + Rb @ pos, Rb @ R
        body = int(model.body_parentid[body])
    return body, (pos, R)


def _load_mjspec(path: Path, where: str):
    if not path.is_file():
        raise ValueError(f"{where}: model file {path} does not exist")
    try:
        mjs = mujoco.MjSpec.from_file(str(path))
    except Exception as exc:  # MuJoCo raises ValueError or its own errors
        raise ValueError(f"{where}: model {path} cannot be read: {exc}") from None
    if path.suffix.lower() == ".urdf":
        mjs.compiler.fusestatic = False  # keep every link a body, as the spec names them
    return mjs


def build_mjspec(spec: HandSpec, model_path: Path, where: str, additions: dict | None = None):
    """``(MjSpec, additions)``: the model with what gpgrasp adds (excluded pairs, couplings,
    actuators). Without ``additions`` the model is compiled and checked first
    (:func:`validate_model`), which says what to add."""
    mjs = _load_mjspec(model_path, where)
    if additions is None:
        try:
            base = mjs.compile()
        except Exception as exc:
            raise ValueError(f"{where}: model {model_path} does not compile: {exc}") from None
        additions = validate_model(base, spec, model_path, where)
        mjs = _load_mjspec(model_path, where)  # compile() may have resolved defaults in place
    for b1, b2 in additions["exclude"]:
        mjs.add_exclude(bodyname1=b1, bodyname2=b2)
    for c in additions["equality"]:
        data = np.zeros(mujoco.mjNEQDATA)
        data[:2] = c.offset, c.ratio  # polycoef: joint = offset + ratio * follows
        mjs.add_equality(
            type=mujoco.mjtEq.mjEQ_JOINT,
            objtype=_OBJ.mjOBJ_JOINT,
            name1=c.joint,
            name2=c.follows,
            data=data,
        )
    for jname, (lo, hi) in additions["actuator"]:
        act = mjs.add_actuator(name=f"{jname}_gpgrasp", target=jname)
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.set_to_position(kp=spec.actuator_kp, kv=spec.actuator_kv)
        act.ctrllimited = True
        act.ctrlrange = [lo, hi]
    return mjs, additions


class _Check:
    """The checks of :func:`validate_model`, sharing the model, the spec and the error prefix."""

    def __init__(self, m, spec: HandSpec, model_path: Path, where: str):
        self.m, self.spec, self.file = m, spec, Path(model_path).name
        self.where = f"hand spec {spec.path}" if spec.path else where

    def fail(self, msg: str):
        raise ValueError(f"{self.where}: {msg}")

    def body_id(self, name: str, what: str) -> int:
        m = self.m
        i = mujoco.mj_name2id(m, _OBJ.mjOBJ_BODY, name)
        if i < 0:
            names = [m.body(k).name for k in range(1, m.nbody)]
            self.fail(f"{what} {name!r} is not a body of model {self.file} (bodies: {names})")
        return i

    def joint_id(self, name: str, what: str) -> int:
        m = self.m
        i = mujoco.mj_name2id(m, _OBJ.mjOBJ_JOINT, name)
        if i < 0:
            names = [m.joint(k).name for k in range(m.njnt)]
            self.fail(f"{what} {name!r} is not a joint of model {self.file} (joints: {names})")
        return i

    def tree(self):
        """The palm's root body, the bodies of its subtree, and the actuated and coupled joints."""
        m, spec = self.m, self.spec
        # the palm: a body, or a site on one; the hand's root is the link it is fixed to
        if palm_frame(m, spec.palm) is None:
            self.fail(f"palm {spec.palm!r} is neither a body nor a site of model {self.file}")
        root, _ = palm_frame(m, spec.palm)
        in_tree = np.zeros(m.nbody, dtype=bool)
        in_tree[root] = True
        for b in range(root + 1, m.nbody):
            in_tree[b] = in_tree[m.body_parentid[b]]
        below = in_tree.copy()
        below[root] = False  # the root's own joints move the whole hand, not its links
        act = [self.joint_id(j, "actuated joint") for j in spec.joints]
        coupled = [self.joint_id(c.joint, "coupled joint") for c in spec.couplings]
        names = spec.joints + tuple(c.joint for c in spec.couplings)
        for name, j in zip(names, act + coupled, strict=True):
            if not below[m.jnt_bodyid[j]]:
                self.fail(f"joint {name!r} does not move a link below the palm {spec.palm!r}")
        hand_joints = set(act + coupled)
        for j in range(m.njnt):
            if below[m.jnt_bodyid[j]] and j not in hand_joints:
                self.fail(
                    f"joint {m.joint(j).name!r} of the hand is neither actuated nor coupled; "
                    "list it under [joints], or fix it with a coupling of ratio 0"
                )
        return root, in_tree, act, coupled

    def limits(self, act) -> list:
        """The actuated joints' limits in use: the spec's, within the model's, or the model's."""
        m, limits = self.m, []
        for name, j, lim in zip(self.spec.joints, act, self.spec.joint_limits, strict=True):
            model_lim = tuple(float(x) for x in m.jnt_range[j]) if m.jnt_limited[j] else None
            if lim is None:
                if model_lim is None:
                    self.fail(f"joint {name!r} has no limits in the model; give them in [joints]")
                lim = model_lim
            elif model_lim is not None and (
                lim[0] < model_lim[0] - LIMIT_TOL or lim[1] > model_lim[1] + LIMIT_TOL
            ):
                self.fail(
                    f"joint {name!r}: limits {list(lim)} reach outside the model's range {list(model_lim)}"
                )
            limits.append(lim)
        return limits

    def fingers(self, root, in_tree) -> None:
        m, spec = self.m, self.spec
        for f in spec.fingers:
            b = self.body_id(f.body, f"body of finger {f.name!r}")
            if not in_tree[b] or b == root:
                self.fail(f"finger {f.name!r}: body {f.body!r} is not a link below the palm")
            if f.touch_sensor is not None:
                s = mujoco.mj_name2id(m, _OBJ.mjOBJ_SENSOR, f.touch_sensor)
                if s < 0:
                    self.fail(f"finger {f.name!r}: touch sensor {f.touch_sensor!r} is not in the model")
                if m.sensor_type[s] != mujoco.mjtSensor.mjSENS_TOUCH:
                    self.fail(f"finger {f.name!r}: sensor {f.touch_sensor!r} is not a touch sensor")
        for b1, b2 in spec.exclude:
            self.body_id(b1, "excluded body")
            self.body_id(b2, "excluded body")

    def equalities(self, hand_joints: set) -> set:
        """The coupled joints whose equality the model has (checked against the spec's couplings)."""
        m = self.m
        by_joint = {c.joint: c for c in self.spec.couplings}
        present = set()
        for e in range(m.neq):
            if m.eq_type[e] != mujoco.mjtEq.mjEQ_JOINT:
                continue
            j1, j2 = int(m.eq_obj1id[e]), int(m.eq_obj2id[e])
            if j1 not in hand_joints and j2 not in hand_joints:
                continue
            n1 = m.joint(j1).name
            n2 = m.joint(j2).name if j2 >= 0 else None
            c = by_joint.get(n1)
            if c is None:
                self.fail(
                    f"the model couples joint {n1!r} to {n2!r} (equality {m.equality(e).name!r}), "
                    "which the spec's [[couplings]] do not describe"
                )
            poly = m.eq_data[e, :5]
            want = np.array([c.offset, c.ratio, 0.0, 0.0, 0.0])
            if n2 != c.follows or not np.allclose(poly, want, atol=1e-6):
                self.fail(
                    f"coupling of {c.joint!r}: the model has {n1} = poly({n2}) with "
                    f"coefficients {poly.tolist()}, the spec says offset {c.offset} + ratio "
                    f"{c.ratio} * {c.follows}"
                )
            present.add(n1)
        return present

    def servo_ranges(self, act, coupled, limits) -> None:
        """Coupled joints and position servos must reach every pose within the limits."""
        m, spec = self.m, self.spec
        range_of = {j: lim for j, lim in zip(act, limits, strict=True)}
        for c, j in zip(spec.couplings, coupled, strict=True):
            a = act[spec.joints.index(c.follows)]
            q0c, q0a = m.qpos0[m.jnt_qposadr[j]], m.qpos0[m.jnt_qposadr[a]]
            ends = [q0c + c.offset + c.ratio * (v - q0a) for v in range_of[a]]
            range_of[j] = (min(ends), max(ends))
            if m.jnt_limited[j] and (
                range_of[j][0] < m.jnt_range[j, 0] - 1e-6 or range_of[j][1] > m.jnt_range[j, 1] + 1e-6
            ):
                self.fail(
                    f"coupled joint {c.joint!r} would reach [{range_of[j][0]:g}, "
                    f"{range_of[j][1]:g}] over the limits of {c.follows!r}, outside its range "
                    f"{m.jnt_range[j].tolist()} in the model"
                )
        for a in range(m.nu):
            j = int(m.actuator_trnid[a, 0])
            if (
                m.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_JOINT
                or j not in range_of
                or not m.actuator_ctrllimited[a]
                or m.actuator_biastype[a] != mujoco.mjtBias.mjBIAS_AFFINE
            ):
                continue
            need = sorted(m.actuator_gear[a, 0] * np.array(range_of[j]))
            lo, hi = m.actuator_ctrlrange[a]
            if need[0] < lo - 1e-6 or need[1] > hi + 1e-6:
                self.fail(
                    f"actuator {m.actuator(a).name or a!r} of joint {m.joint(j).name!r} has "
                    f"ctrlrange [{lo:g}, {hi:g}], which does not cover the joint's range in use "
                    f"[{need[0]:g}, {need[1]:g}]"
                )

    def exclusions(self, root, in_tree) -> list:
        """Adjacent links (parent and child) and the spec's pairs leave self-collision."""
        m = self.m
        have = {int(s) for s in m.exclude_signature}
        add_ex = []
        pairs = [(int(m.body_parentid[b]), b) for b in np.flatnonzero(in_tree) if b != root]
        pairs += [(self.body_id(a, ""), self.body_id(b, "")) for a, b in self.spec.exclude]
        for b1, b2 in pairs:
            lo, hi = min(b1, b2), max(b1, b2)
            if ((lo << 16) + hi) in have or not (m.body(lo).name and m.body(hi).name):
                continue
            have.add((lo << 16) + hi)
            add_ex.append((m.body(lo).name, m.body(hi).name))
        return add_ex


def validate_model(m, spec: HandSpec, model_path: Path, where: str) -> dict:
    """Check ``spec`` against the compiled model ``m``; what to add to the model.

    Returns ``{"exclude": [(body1, body2)], "equality": [CouplingSpec], "actuator": [(joint,
    (lo, hi))]}``: the pairs to leave out of self-collision, the couplings the model lacks and
    the actuated joints no actuator drives.
    """
    check = _Check(m, spec, model_path, where)
    root, in_tree, act, coupled = check.tree()
    limits = check.limits(act)
    check.fingers(root, in_tree)
    present = check.equalities(set(act + coupled))
    actuated_by = {}
    for a in range(m.nu):
        if m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT:
            actuated_by.setdefault(int(m.actuator_trnid[a, 0]), a)
    check.servo_ranges(act, coupled, limits)
    add_eq = [
        c
        for c, j in zip(spec.couplings, coupled, strict=True)
        if c.joint not in present and j not in actuated_by
    ]
    add_act = [(n, lim) for n, j, lim in zip(spec.joints, act, limits, strict=True) if j not in actuated_by]
    return {"exclude": check.exclusions(root, in_tree), "equality": add_eq, "actuator": add_act}

"""The :class:`Hand`: a MuJoCo hand model plus its spec, with batched kinematics and sampling.

Frames and units. Everything a hand returns is in its **palm frame**, the hand frame of the
paper (``hand2obj`` later maps it into the object frame): origin at the palm centre, z out of
the palm towards where the fingers close (the approach direction); each spec fixes x and y.
Metres and radians; arrays float64, batch first. A single joint vector ``(dof,)`` is a batch of
one, so results always carry the batch axis.

Joints. ``q`` holds the *actuated* joints (``hand.joint_names``, 4 for the Barrett, 16 for the
Allegro). Coupled joints follow them linearly, ``joint - ref = offset + ratio * (follows -
ref)``, exactly as MuJoCo's joint equality constraints in the model do (gpgrasp adds the
constraint where a model lacks it). Limits are enforced where a configuration is to be
realised (:meth:`Hand.self_collision`, :meth:`Hand.actuator_targets`, :meth:`Hand.check_joints`)
and not by :meth:`Hand.fk` and :meth:`Hand.jacobian`, which optimizers may probe just outside.

>>> hand = Hand.load("barrett")
>>> pos, normals = hand.fk(hand.zero_pose)
>>> pos.shape, hand.dof
((1, 3, 3), 4)
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import mujoco
import numpy as np

from .._io import load_versioned_npz, save_versioned_npz
from .._validation import check_finite_array, check_int, check_nonnegative, check_positive
from .collision import SelfCollisionChecker
from .kinematics import KinematicTree, quat_to_mat
from .spec import HandSpec, load_spec
from .surface import geom_surface

__all__ = ["BUILTIN_HANDS", "SAMPLES_SCHEMA", "Hand", "HandSamples", "HandSurface"]

BUILTIN_HANDS = ("barrett", "allegro")
MODELS_DIR = Path(__file__).with_name("models")
SAMPLES_KIND = "hand_samples"
SAMPLES_SCHEMA = 1
LIMIT_TOL = 1e-9  # radians (or metres) a joint may sit outside its limits before it is an error

_OBJ = mujoco.mjtObj
_FLAT_GEOMS = (int(mujoco.mjtGeom.mjGEOM_PLANE), int(mujoco.mjtGeom.mjGEOM_HFIELD))


@dataclass(frozen=True, eq=False)  # arrays: compare fields, not objects
class HandSamples:
    """Self-collision-free configurations of a hand with their fingertips (paper Sec. 6.3).

    ``joints`` (n, dof) actuated joints; ``tips`` (n, F, 3) fingertip contact points and
    ``normals`` (n, F, 3) unit pad normals in the palm frame, for ``fingers`` in order.
    ``meta`` holds the provenance: the generator's starting state, the attempts made, the
    fraction rejected, the seconds taken.
    """

    hand: str
    joint_names: tuple[str, ...]
    fingers: tuple[str, ...]
    joints: np.ndarray
    tips: np.ndarray
    normals: np.ndarray
    seed: int | None = None
    meta: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.joints.shape[0])

    @property
    def rejected_fraction(self) -> float:
        return float(self.meta.get("rejected_fraction", float("nan")))

    def save(self, path: str | os.PathLike) -> None:
        """Write a versioned ``.npz`` (atomically; plain arrays, no pickles)."""
        meta = dict(self.meta)
        meta.update(
            hand=self.hand,
            joint_names=list(self.joint_names),
            fingers=list(self.fingers),
            seed=self.seed,
        )
        arrays = {"joints": self.joints, "tips": self.tips, "normals": self.normals}
        save_versioned_npz(path, SAMPLES_KIND, SAMPLES_SCHEMA, arrays, meta)

    @classmethod
    def load(cls, path: str | os.PathLike) -> HandSamples:
        """Read a file written by :meth:`save`; a clear ``ValueError`` if it is not one."""
        arrays, meta = load_versioned_npz(path, SAMPLES_KIND, SAMPLES_SCHEMA)
        try:
            joints = np.asarray(arrays["joints"], dtype=np.float64)
            tips = np.asarray(arrays["tips"], dtype=np.float64)
            normals = np.asarray(arrays["normals"], dtype=np.float64)
            hand, names, fingers = meta.pop("hand"), meta.pop("joint_names"), meta.pop("fingers")
            seed = meta.pop("seed", None)
        except KeyError as exc:
            raise ValueError(f"{path} lacks {exc} of a hand samples file") from None
        n, F = joints.shape[0], len(fingers)
        if joints.shape != (n, len(names)) or tips.shape != (n, F, 3) or normals.shape != tips.shape:
            raise ValueError(
                f"{path} holds inconsistent shapes: joints {joints.shape}, tips {tips.shape}, "
                f"normals {normals.shape} for {len(names)} joints and {F} fingers"
            )
        return cls(hand, tuple(names), tuple(fingers), joints, tips, normals, seed, meta)

    def to_dict(self) -> dict:
        """A JSON-ready summary (no arrays)."""
        return {
            "hand": self.hand,
            "samples": len(self),
            "joint_names": list(self.joint_names),
            "fingers": list(self.fingers),
            "seed": self.seed,
            **{k: v for k, v in self.meta.items() if k != "rng_state"},
        }


@dataclass(frozen=True, eq=False)
class HandSurface:
    """Points on a hand's collision geometry, in the palm frame.

    ``points`` and ``normals`` (outward, unit) are (B, P, 3). Per point: ``geom`` is the model's
    geom id, ``body`` indexes ``body_names``, ``finger`` indexes ``finger_names`` (-1 for the palm
    and links that carry no fingertip), ``on_pad`` is True within ``pad_radius_m`` of a fingertip
    contact point, on the side its pad normal faces.
    """

    points: np.ndarray
    normals: np.ndarray
    geom: np.ndarray
    body: np.ndarray
    finger: np.ndarray
    on_pad: np.ndarray
    body_names: tuple[str, ...]
    finger_names: tuple[str, ...]


def _with_contact_fingers(spec: HandSpec, fingers) -> HandSpec:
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


class Hand:
    """A robot hand: MuJoCo model, spec, batched kinematics, self-collision, sampling.

    Build one with :meth:`load` (a built-in name or a spec file) or :meth:`from_files`.
    Attributes: ``name``, ``dof``, ``joint_names`` (actuated, the order of ``q``),
    ``joint_limits`` (dof, 2), ``fingers``, ``contact_fingers`` (the 3-contact default),
    ``model`` (compiled ``MjModel`` with gpgrasp's additions), ``model_path``, ``spec``
    (:class:`~gpgrasp.hands.HandSpec`), ``root_body`` and ``palm2root`` (4x4, the palm frame
    in the root body's frame).
    """

    def __init__(self, spec: HandSpec, model_path: str | os.PathLike, contact_fingers=None):
        if contact_fingers is not None:
            spec = _with_contact_fingers(spec, contact_fingers)
        self.spec = spec
        self.model_path = Path(model_path)
        self._where = f"hand {spec.name!r}"
        mjs, self._additions = self._build_mjspec(check=True)
        try:
            self.model = mjs.compile()
        except ValueError as exc:  # additions refused by the compiler
            msg = f"{self._where}: model {self.model_path} does not compile: {exc}"
            raise ValueError(msg) from None
        self._setup()

    # -- construction ---------------------------------------------------------------------

    @classmethod
    def load(cls, name_or_spec: str | os.PathLike, contact_fingers=None) -> Hand:
        """A built-in hand (``"barrett"``, ``"allegro"``) or one from a spec ``.toml`` file.

        A spec names its model file relative to itself. ``contact_fingers`` overrides the spec's
        3-contact default (e.g. ``["thumb", "index", "ring"]``).
        """
        if isinstance(name_or_spec, str) and name_or_spec in BUILTIN_HANDS:
            path = MODELS_DIR / f"{name_or_spec}.toml"
        else:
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
        spec = load_spec(path)
        if spec.model is None:
            raise ValueError(
                f'hand spec {path} names no model: add model = "file.xml" or use Hand.from_files(model, spec)'
            )
        return cls(spec, spec.model, contact_fingers)

    @classmethod
    def from_files(
        cls, model_path: str | os.PathLike, spec_path: str | os.PathLike, contact_fingers=None
    ) -> Hand:
        """A hand from an MJCF or URDF model and a spec file (whose own ``model`` is ignored)."""
        return cls(load_spec(spec_path), model_path, contact_fingers)

    def _fail(self, msg: str):
        where = f"hand spec {self.spec.path}" if self.spec.path else self._where
        raise ValueError(f"{where}: {msg}")

    def _load_mjspec(self):
        path = self.model_path
        if not path.is_file():
            raise ValueError(f"{self._where}: model file {path} does not exist")
        try:
            mjs = mujoco.MjSpec.from_file(str(path))
        except Exception as exc:  # MuJoCo raises ValueError or its own errors
            raise ValueError(f"{self._where}: model {path} cannot be read: {exc}") from None
        if path.suffix.lower() == ".urdf":
            mjs.compiler.fusestatic = False  # keep every link a body, as the spec names them
        return mjs

    def _build_mjspec(self, check: bool):
        """The model's MjSpec with what gpgrasp adds: excluded pairs, couplings, actuators."""
        mjs = self._load_mjspec()
        if not check:
            additions = self._additions
        else:
            try:
                base = mjs.compile()
            except Exception as exc:
                raise ValueError(f"{self._where}: model {self.model_path} does not compile: {exc}") from None
            additions = self._validate(base)
            mjs = self._load_mjspec()  # compile() may have resolved defaults in place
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
            act.set_to_position(kp=self.spec.actuator_kp, kv=self.spec.actuator_kv)
            act.ctrllimited = True
            act.ctrlrange = [lo, hi]
        return mjs, additions

    def _validate(self, m) -> dict:
        """Check the spec against the compiled model ``m``; what to add to the model."""
        spec, fail = self.spec, self._fail

        def body_id(name: str, what: str) -> int:
            i = mujoco.mj_name2id(m, _OBJ.mjOBJ_BODY, name)
            if i < 0:
                names = [m.body(k).name for k in range(1, m.nbody)]
                fail(f"{what} {name!r} is not a body of model {self.model_path.name} (bodies: {names})")
            return i

        def joint_id(name: str, what: str) -> int:
            i = mujoco.mj_name2id(m, _OBJ.mjOBJ_JOINT, name)
            if i < 0:
                names = [m.joint(k).name for k in range(m.njnt)]
                fail(f"{what} {name!r} is not a joint of model {self.model_path.name} (joints: {names})")
            return i

        # the palm: a body, or a site on one; the hand's root is the link it is fixed to
        if palm_frame(m, spec.palm) is None:
            fail(f"palm {spec.palm!r} is neither a body nor a site of model {self.model_path.name}")
        root, _ = palm_frame(m, spec.palm)
        in_tree = np.zeros(m.nbody, dtype=bool)
        in_tree[root] = True
        for b in range(root + 1, m.nbody):
            in_tree[b] = in_tree[m.body_parentid[b]]

        below = in_tree.copy()
        below[root] = False  # the root's own joints move the whole hand, not its links
        act = [joint_id(j, "actuated joint") for j in spec.joints]
        coupled = [joint_id(c.joint, "coupled joint") for c in spec.couplings]
        names = spec.joints + tuple(c.joint for c in spec.couplings)
        for name, j in zip(names, act + coupled, strict=True):
            if not below[m.jnt_bodyid[j]]:
                fail(f"joint {name!r} does not move a link below the palm {spec.palm!r}")
        hand_joints = set(act + coupled)
        for j in range(m.njnt):
            if below[m.jnt_bodyid[j]] and j not in hand_joints:
                fail(
                    f"joint {m.joint(j).name!r} of the hand is neither actuated nor coupled; "
                    "list it under [joints], or fix it with a coupling of ratio 0"
                )

        limits = []
        for name, j, lim in zip(spec.joints, act, spec.joint_limits, strict=True):
            model_lim = tuple(float(x) for x in m.jnt_range[j]) if m.jnt_limited[j] else None
            if lim is None:
                if model_lim is None:
                    fail(f"joint {name!r} has no limits in the model; give them in [joints]")
                lim = model_lim
            elif model_lim is not None and (
                lim[0] < model_lim[0] - LIMIT_TOL or lim[1] > model_lim[1] + LIMIT_TOL
            ):
                fail(f"joint {name!r}: limits {list(lim)} reach outside the model's range {list(model_lim)}")
            limits.append(lim)

        for f in spec.fingers:
            b = body_id(f.body, f"body of finger {f.name!r}")
            if not in_tree[b] or b == root:
                fail(f"finger {f.name!r}: body {f.body!r} is not a link below the palm")
            if f.touch_sensor is not None:
                s = mujoco.mj_name2id(m, _OBJ.mjOBJ_SENSOR, f.touch_sensor)
                if s < 0:
                    fail(f"finger {f.name!r}: touch sensor {f.touch_sensor!r} is not in the model")
                if m.sensor_type[s] != mujoco.mjtSensor.mjSENS_TOUCH:
                    fail(f"finger {f.name!r}: sensor {f.touch_sensor!r} is not a touch sensor")
        for b1, b2 in spec.exclude:
            body_id(b1, "excluded body")
            body_id(b2, "excluded body")

        # couplings against the model's joint equalities
        by_joint = {c.joint: c for c in spec.couplings}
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
                fail(
                    f"the model couples joint {n1!r} to {n2!r} (equality {m.equality(e).name!r}), "
                    "which the spec's [[couplings]] do not describe"
                )
            poly = m.eq_data[e, :5]
            want = np.array([c.offset, c.ratio, 0.0, 0.0, 0.0])
            if n2 != c.follows or not np.allclose(poly, want, atol=1e-6):
                fail(
                    f"coupling of {c.joint!r}: the model has {n1} = poly({n2}) with "
                    f"coefficients {poly.tolist()}, the spec says offset {c.offset} + ratio "
                    f"{c.ratio} * {c.follows}"
                )
            present.add(n1)
        actuated_by = {}
        for a in range(m.nu):
            if m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT:
                actuated_by.setdefault(int(m.actuator_trnid[a, 0]), a)
        # position servos must be able to reach every pose in the limits
        range_of = {j: lim for j, lim in zip(act, limits, strict=True)}
        for c, j in zip(spec.couplings, coupled, strict=True):
            a = act[spec.joints.index(c.follows)]
            q0c, q0a = m.qpos0[m.jnt_qposadr[j]], m.qpos0[m.jnt_qposadr[a]]
            ends = [q0c + c.offset + c.ratio * (v - q0a) for v in range_of[a]]
            range_of[j] = (min(ends), max(ends))
            if m.jnt_limited[j] and (
                range_of[j][0] < m.jnt_range[j, 0] - 1e-6 or range_of[j][1] > m.jnt_range[j, 1] + 1e-6
            ):
                fail(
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
                fail(
                    f"actuator {m.actuator(a).name or a!r} of joint {m.joint(j).name!r} has "
                    f"ctrlrange [{lo:g}, {hi:g}], which does not cover the joint's range in use "
                    f"[{need[0]:g}, {need[1]:g}]"
                )
        add_eq = [
            c
            for c, j in zip(spec.couplings, coupled, strict=True)
            if c.joint not in present and j not in actuated_by
        ]
        add_act = [
            (n, lim) for n, j, lim in zip(spec.joints, act, limits, strict=True) if j not in actuated_by
        ]

        # adjacent links (parent and child) and the spec's pairs leave self-collision
        have = {int(s) for s in m.exclude_signature}
        add_ex = []
        pairs = [(int(m.body_parentid[b]), b) for b in np.flatnonzero(in_tree) if b != root]
        pairs += [(body_id(a, ""), body_id(b, "")) for a, b in spec.exclude]
        for b1, b2 in pairs:
            lo, hi = min(b1, b2), max(b1, b2)
            if ((lo << 16) + hi) in have or not (m.body(lo).name and m.body(hi).name):
                continue
            have.add((lo << 16) + hi)
            add_ex.append((m.body(lo).name, m.body(hi).name))
        return {"exclude": add_ex, "equality": add_eq, "actuator": add_act}

    def _setup(self) -> None:
        m, spec = self.model, self.spec
        name2id = mujoco.mj_name2id
        self.name = spec.name
        self.joint_names = tuple(spec.joints)
        self.dof = len(self.joint_names)
        act = [name2id(m, _OBJ.mjOBJ_JOINT, j) for j in spec.joints]
        cpl = [name2id(m, _OBJ.mjOBJ_JOINT, c.joint) for c in spec.couplings]
        self._joint_ids = np.array(act + cpl, dtype=int)  # columns of q_full
        nj = len(self._joint_ids)
        qpos0 = m.qpos0[m.jnt_qposadr[self._joint_ids]]
        # q_full = q @ A.T + b: coupled joint c = qpos0_c + offset + ratio (q_a - qpos0_a)
        A = np.zeros((nj, self.dof))
        b = np.zeros(nj)
        A[: self.dof] = np.eye(self.dof)
        for k, c in enumerate(spec.couplings):
            a = self.joint_names.index(c.follows)
            A[self.dof + k, a] = c.ratio
            b[self.dof + k] = qpos0[self.dof + k] + c.offset - c.ratio * qpos0[a]
        self._A, self._b = A, b
        self._qpos_adr = m.jnt_qposadr[self._joint_ids]

        lim = []
        for j, lm in zip(act, spec.joint_limits, strict=True):
            lim.append(lm if lm is not None else tuple(m.jnt_range[j]))
        self.joint_limits = np.array(lim, dtype=np.float64).reshape(self.dof, 2)
        self.joint_limits.setflags(write=False)

        pb, palm_in_root = palm_frame(m, spec.palm)
        self._palm_body = pb  # the hand's root link
        self._tree = KinematicTree(m, pb, self._joint_ids, palm_in_root)
        self.root_body = m.body(pb).name
        self.palm2root = np.eye(4)
        self.palm2root[:3, :3], self.palm2root[:3, 3] = palm_in_root[1], palm_in_root[0]
        self.palm2root.setflags(write=False)

        self.fingers = spec.finger_names
        self.contact_fingers = tuple(spec.contact_fingers)
        self._finger_body = {f.name: name2id(m, _OBJ.mjOBJ_BODY, f.body) for f in spec.fingers}
        self._finger_tip = {f.name: np.array(f.tip_m) for f in spec.fingers}
        self._finger_normal = {f.name: np.array(f.pad_normal) for f in spec.fingers}
        self._finger_joints = {}
        for f in self.fingers:
            moving = set()
            bb = self._finger_body[f]
            while bb != pb:
                for j in range(m.body_jntadr[bb], m.body_jntadr[bb] + m.body_jntnum[bb]):
                    moving.add(int(np.flatnonzero(self._joint_ids == j)[0]))
                bb = int(m.body_parentid[bb])
            cols = sorted(moving)
            idx = np.flatnonzero(np.any(A[cols] != 0, axis=0)) if cols else np.zeros(0, int)
            self._finger_joints[f] = idx
        geoms = [
            g
            for g in range(m.ngeom)
            if m.geom_bodyid[g] in set(self._tree.body_ids)
            and (m.geom_contype[g] or m.geom_conaffinity[g])
            and int(m.geom_type[g]) not in _FLAT_GEOMS
        ]
        self._collision_geoms = np.array(geoms, dtype=int)
        self._checkers: dict[float, SelfCollisionChecker] = {}
        self._surface_cache: dict[float, tuple] = {}

    @property
    def collision_geoms(self) -> np.ndarray:
        """Ids of the model's geoms that make up the hand's collision geometry."""
        return self._collision_geoms.copy()

    def mjspec(self) -> mujoco.MjSpec:
        """A fresh ``MjSpec`` of the model with gpgrasp's additions, e.g. to attach in a scene.

        The additions are the excluded parent-child pairs, missing coupling equalities and
        missing position servos. Attached under a body at ``hand2world``, the hand's root body
        :attr:`root_body` must sit at ``hand2world @ inv(palm2root)``; for the built-in hands
        the root is the palm and ``palm2root`` the identity.
        """
        return self._build_mjspec(check=False)[0]

    def __repr__(self) -> str:
        return f"Hand({self.name!r}, dof={self.dof}, fingers={self.fingers})"

    # -- joints ---------------------------------------------------------------------------

    @property
    def zero_pose(self) -> np.ndarray:
        """All actuated joints at 0, clipped into their limits (the open hand), shape (dof,)."""
        return np.clip(np.zeros(self.dof), self.joint_limits[:, 0], self.joint_limits[:, 1])

    def _as_q(self, q, name: str = "q") -> np.ndarray:
        try:
            a = np.asarray(q, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{name} must be a numeric array of shape (n, {self.dof}): {exc}") from None
        if a.ndim == 1:
            a = a[None, :]
        if a.ndim != 2 or a.shape[1] != self.dof:
            raise ValueError(
                f"{name} must be ({self.dof},) or (n, {self.dof}) for the {self.dof} actuated "
                f"joints of {self.name} {list(self.joint_names)}, got shape {np.shape(q)}"
            )
        if a.shape[0] == 0:
            raise ValueError(f"{name} is empty; at least one configuration is needed")
        return check_finite_array(name, a)

    def check_joints(self, q, name: str = "q") -> np.ndarray:
        """``q`` as (n, dof); ``ValueError`` naming the first joint outside its limits."""
        a = self._as_q(q, name)
        lo, hi = self.joint_limits[:, 0], self.joint_limits[:, 1]
        bad = (a < lo - LIMIT_TOL) | (a > hi + LIMIT_TOL)
        if bad.any():
            r, c = (int(i) for i in np.argwhere(bad)[0])
            raise ValueError(
                f"{name}[{r}, {c}] = {a[r, c]:.6g} is outside the limits [{lo[c]:.6g}, "
                f"{hi[c]:.6g}] of joint {self.joint_names[c]!r} of {self.name}"
            )
        return a

    def clip(self, q) -> np.ndarray:
        """``q`` (n, dof) clipped into the joint limits."""
        return np.clip(self._as_q(q), self.joint_limits[:, 0], self.joint_limits[:, 1])

    def full_joints(self, q) -> np.ndarray:
        """Every hand joint (actuated, then coupled in spec order) for actuated ``q``: (n, nj)."""
        return self._as_q(q) @ self._A.T + self._b

    @property
    def full_joint_names(self) -> tuple[str, ...]:
        return self.joint_names + tuple(c.joint for c in self.spec.couplings)

    def qpos(self, q) -> np.ndarray:
        """MuJoCo ``qpos`` rows (n, nq) for actuated ``q``; joints outside the hand at qpos0."""
        qf = self.full_joints(q)
        out = np.tile(self.model.qpos0, (qf.shape[0], 1))
        out[:, self._qpos_adr] = qf
        return out

    def finger_joint_indices(self, finger: str) -> np.ndarray:
        """Indices into the actuated vector of the joints that move ``finger``'s tip."""
        self._check_finger(finger)
        return self._finger_joints[finger].copy()

    def _check_finger(self, finger) -> str:
        if finger not in self._finger_body:
            raise ValueError(f"{self.name} has no finger {finger!r}; its fingers are {list(self.fingers)}")
        return finger

    # -- kinematics -----------------------------------------------------------------------

    def fk(self, q, fingers=None) -> tuple[np.ndarray, np.ndarray]:
        """Fingertip contact points (B, F, 3) and unit pad normals (B, F, 3), palm frame.

        ``fingers`` defaults to all of :attr:`fingers`, in that order. The normal points out of
        the pad, at what the pad touches.
        """
        names = self.fingers if fingers is None else tuple(fingers)
        if isinstance(fingers, str):
            names = (fingers,)
        for f in names:
            self._check_finger(f)
        qf = self.full_joints(q)
        return self._tree.points(
            qf,
            [self._finger_body[f] for f in names],
            [self._finger_tip[f] for f in names],
            [self._finger_normal[f] for f in names],
        )

    def jacobian(self, q, finger: str) -> np.ndarray:
        """d(tip position)/d(actuated q) (B, 3, dof), palm frame; 0 for joints of other fingers."""
        self._check_finger(finger)
        J = self._tree.point_jacobian(
            self.full_joints(q), self._finger_body[finger], self._finger_tip[finger]
        )
        return J @ self._A

    def normal_jacobian(self, q, finger: str) -> np.ndarray:
        """d(pad normal)/d(actuated joints) (B, 3, dof), palm frame."""
        self._check_finger(finger)
        _, Jn = self._tree.point_jacobian(
            self.full_joints(q),
            self._finger_body[finger],
            self._finger_tip[finger],
            self._finger_normal[finger],
        )
        return Jn @ self._A

    def body_frames(self, q, bodies=None):
        """Frames of ``bodies`` (names; default every hand body) in the palm frame.

        Returns ``(names, R (B, k, 3, 3), p (B, k, 3))``.
        """
        if bodies is None:
            ids = list(self._tree.body_ids)
        else:
            ids = []
            for b in bodies:
                i = mujoco.mj_name2id(self.model, _OBJ.mjOBJ_BODY, b)
                if i < 0 or i not in self._tree.body_ids:
                    raise ValueError(f"{b!r} is not a body of hand {self.name}")
                ids.append(i)
        R, p = self._tree.body_frames(self.full_joints(q), ids)
        return tuple(self.model.body(i).name for i in ids), R, p

    # -- collision and sampling -----------------------------------------------------------

    def _checker(self, margin_m: float) -> SelfCollisionChecker:
        if margin_m not in self._checkers:
            self._checkers[margin_m] = SelfCollisionChecker(self.model, self._collision_geoms, margin_m)
        return self._checkers[margin_m]

    def self_collision(self, q, margin_m: float = 0.0) -> np.ndarray:
        """(B,) True where two links of the hand touch or overlap (closer than ``margin_m``).

        Finger against finger and against the palm; adjacent links (parent and child bodies)
        and the spec's ``exclude`` pairs are left out. MuJoCo's own collision detection.
        """
        margin_m = check_nonnegative("margin_m", margin_m)
        q = self.check_joints(q)
        return self._checker(margin_m).check(self.qpos(q))

    def self_contacts(self, q) -> list[tuple[str, str, float]]:
        """The touching geom pairs ``(geom1, geom2, distance_m)`` of one configuration."""
        q = self.check_joints(q)
        if q.shape[0] != 1:
            raise ValueError(f"self_contacts takes one configuration, got {q.shape[0]}")
        m = self.model
        pairs = self._checker(0.0).contacts(self.qpos(q)[0])
        return [(m.geom(a).name or str(a), m.geom(b).name or str(b), d) for a, b, d in pairs]

    def sample(self, n: int, rng, progress: bool = True, grasp_like=None) -> HandSamples:
        """``n`` configurations uniform in the actuated joint space, self-colliding ones rejected.

        ``rng`` is a ``numpy.random.Generator`` (or an int seed, recorded as ``seed``). The
        paper samples 10^6 per hand (Sec. 6.3). Rejection sampling: draws continue until ``n``
        are kept; ``meta["rejected_fraction"]`` is rejected / drawn up to the n-th kept one.

        ``grasp_like`` (a :class:`~gpgrasp.hands.grasp_like.GraspLike`) also rejects the draws
        that are not grasp-like (the fingertip test before self-collision, it is cheaper; the
        room-to-hold test after); the samples are then uniform over the joint-space region that
        passes all tests, ``meta["grasp_like"]`` records the test and
        ``meta["grasp_like_fraction"]`` the fraction of draws that passed its fingertip part.
        """
        n = check_int("n", n, minimum=1)
        test_fingers = None
        if grasp_like is not None:
            from .grasp_like import GraspLike

            if not isinstance(grasp_like, GraspLike):
                raise ValueError(f"grasp_like must be a GraspLike, got {grasp_like!r}")
            test_fingers = grasp_like.fingers or self.contact_fingers
            for f in test_fingers:
                self._check_finger(f)
        seed = None
        if isinstance(rng, int | np.integer) and not isinstance(rng, bool):
            seed = int(rng)
            rng = np.random.default_rng(seed)
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng must be a numpy.random.Generator or an int seed, got {rng!r}")
        state = rng.bit_generator.state
        from tqdm import tqdm

        lo, hi = self.joint_limits[:, 0], self.joint_limits[:, 1]
        checker = self._checker(0.0)
        kept, count, drawn, accept = [], 0, 0, 0.7
        passed_test, tested = 0, 0
        t0 = time.perf_counter()
        desc = f"sampling {self.name}" + (" (grasp-like)" if grasp_like is not None else "")
        with tqdm(total=n, desc=desc, unit="cfg", disable=not progress) as bar:

            def tick(_start, flags):
                bar.update(min(int(np.count_nonzero(~flags)), n - bar.n))

            while count < n:
                m = int(min(max((n - count) / accept * 1.05, 1024), 262_144))
                q = lo + (hi - lo) * rng.random((m, self.dof))
                if grasp_like is None:
                    ok = np.flatnonzero(~checker.check(self.qpos(q), callback=tick))
                else:
                    tips_t, nrm_t = self.fk(q, test_fingers)
                    cand = np.flatnonzero(grasp_like.accept(tips_t, nrm_t))
                    tested += m
                    passed_test += len(cand)
                    free = np.ones(len(cand), dtype=bool)
                    if len(cand):
                        free = ~checker.check(self.qpos(q[cand]))
                    ok = cand[free]
                    if grasp_like.hold_fraction is not None and len(ok):
                        ok = ok[grasp_like.holds(self, q[ok], test_fingers)]
                    bar.update(min(len(ok), n - bar.n))
                need = n - count
                if len(ok) >= need:
                    drawn += int(ok[need - 1]) + 1
                    ok = ok[:need]
                else:
                    drawn += m
                kept.append(q[ok])
                count += len(ok)
                accept = max(count / drawn, 1e-3)
                if count == 0 and drawn >= 100_000 and grasp_like is None:
                    raise ValueError(
                        f"all of the first {drawn} samples of {self.name} self-collide: check the "
                        "collision geometry and the excluded pairs of the model"
                    )
                if count == 0 and drawn >= 1_000_000:
                    raise ValueError(
                        f"none of the first {drawn} samples of {self.name} is both grasp-like "
                        f"({grasp_like.to_dict()}; {passed_test} passed that test) and free of "
                        "self-collision: loosen the test"
                    )
        joints = np.vstack(kept)
        tips, normals = self.fk(joints)
        seconds = time.perf_counter() - t0
        meta = {
            "drawn": drawn,
            "rejected_fraction": 1.0 - n / drawn,
            "seconds": seconds,
            "rng_state": state,
            "joint_limits": self.joint_limits.tolist(),
            "spec": str(self.spec.path) if self.spec.path else None,
        }
        if grasp_like is not None:
            meta["grasp_like"] = {**grasp_like.to_dict(), "fingers": list(test_fingers)}
            meta["grasp_like_fraction"] = passed_test / max(tested, 1)
        return HandSamples(self.name, self.joint_names, self.fingers, joints, tips, normals, seed, meta)

    # -- surfaces, actuators, summary -----------------------------------------------------

    def _surface_template(self, spacing: float):
        if spacing in self._surface_cache:
            return self._surface_cache[spacing]
        m = self.model
        bodies = sorted({int(m.geom_bodyid[g]) for g in self._collision_geoms})

        def chain(b: int) -> set[int]:  # b and its ancestors below the palm
            out = set()
            while b != self._palm_body and b > 0:
                out.add(b)
                b = int(m.body_parentid[b])
            return out

        # a link belongs to a finger if it carries that finger's tip body or hangs below it;
        # links shared by several fingers (and the palm) belong to none
        owner = {}
        for b in bodies:
            hits = [
                fi
                for fi, f in enumerate(self.fingers)
                if b in chain(self._finger_body[f]) or self._finger_body[f] in chain(b)
            ]
            owner[b] = hits[0] if len(hits) == 1 else -1
        pts, nrm, gidx, bidx, fidx, pad = [], [], [], [], [], []
        for g in self._collision_geoms:
            p, nv = geom_surface(m, int(g), spacing)
            Rg = quat_to_mat(m.geom_quat[g])
            p = p @ Rg.T + m.geom_pos[g]
            nv = nv @ Rg.T
            b = int(m.geom_bodyid[g])
            fi = owner[b]
            on = np.zeros(len(p), dtype=bool)
            if fi >= 0 and b == self._finger_body[self.fingers[fi]]:
                f = self.spec.fingers[fi]
                near = np.linalg.norm(p - self._finger_tip[f.name], axis=1) <= f.pad_radius_m
                on = near & (nv @ self._finger_normal[f.name] > 0.5)
            pts.append(p)
            nrm.append(nv)
            gidx.append(np.full(len(p), int(g)))
            bidx.append(np.full(len(p), bodies.index(b)))
            fidx.append(np.full(len(p), fi))
            pad.append(on)
        tmpl = (
            bodies,
            np.vstack(pts),
            np.vstack(nrm),
            np.concatenate(gidx),
            np.concatenate(bidx),
            np.concatenate(fidx),
            np.concatenate(pad),
        )
        self._surface_cache[spacing] = tmpl
        return tmpl

    def surface_points(self, q, spacing: float = 0.005) -> HandSurface:
        """Points about ``spacing`` metres apart on the hand's collision geometry, palm frame."""
        spacing = check_positive("spacing", spacing)
        if spacing < 1e-4:
            raise ValueError(f"spacing must be at least 1e-4 m, got {spacing}")
        bodies, lp, ln, gidx, bidx, fidx, pad = self._surface_template(spacing)
        R, p = self._tree.body_frames(self.full_joints(q), bodies)
        B = R.shape[0]
        pts = np.empty((B, len(lp), 3))
        nrm = np.empty((B, len(lp), 3))
        for k in range(len(bodies)):
            sel = bidx == k
            pts[:, sel] = np.einsum("bij,pj->bpi", R[:, k], lp[sel]) + p[:, k, None, :]
            nrm[:, sel] = np.einsum("bij,pj->bpi", R[:, k], ln[sel])
        names = tuple(self.model.body(b).name for b in bodies)
        return HandSurface(pts, nrm, gidx.copy(), bidx.copy(), fidx.copy(), pad.copy(), names, self.fingers)

    def actuator_targets(self, q) -> np.ndarray:
        """MuJoCo ``ctrl`` rows (B, nu) that hold the hand at actuated ``q`` (couplings applied).

        Every actuator must be a position servo on a hand joint (the built-in hands' are).
        """
        qf = self.full_joints(self.check_joints(q))
        m = self.model
        col = {int(j): k for k, j in enumerate(self._joint_ids)}
        ctrl = np.empty((qf.shape[0], m.nu))
        for a in range(m.nu):
            name = m.actuator(a).name or str(a)
            j = int(m.actuator_trnid[a, 0])
            if m.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_JOINT or j not in col:
                raise ValueError(f"actuator {name!r} does not drive a joint of the hand")
            kp, bias = m.actuator_gainprm[a, 0], m.actuator_biasprm[a, :2]
            if (
                m.actuator_gaintype[a] != mujoco.mjtGain.mjGAIN_FIXED
                or m.actuator_biastype[a] != mujoco.mjtBias.mjBIAS_AFFINE
                or not np.isclose(bias[1], -kp)
                or bias[0] != 0
            ):
                raise ValueError(f"actuator {name!r} is not a position servo; its ctrl is not a joint target")
            ctrl[:, a] = m.actuator_gear[a, 0] * qf[:, col[j]]
        lo, hi = m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1]
        limited = m.actuator_ctrllimited.astype(bool)
        ctrl[:, limited] = np.clip(ctrl[:, limited], lo[limited], hi[limited])
        return ctrl

    def info(self) -> dict:
        """DOF, limits, fingers and the fingertips at the zero pose (JSON-ready)."""
        pos, nrm = self.fk(self.zero_pose)
        return {
            "hand": self.name,
            "dof": self.dof,
            "joint_names": list(self.joint_names),
            "joint_limits": self.joint_limits.tolist(),
            "couplings": [vars(c) for c in self.spec.couplings],
            "fingers": list(self.fingers),
            "contact_fingers": list(self.contact_fingers),
            "zero_pose": self.zero_pose.tolist(),
            "fingertips_zero_pose_m": {f: pos[0, i].tolist() for i, f in enumerate(self.fingers)},
            "pad_normals_zero_pose": {f: nrm[0, i].tolist() for i, f in enumerate(self.fingers)},
            "palm": self.spec.palm,
            "model": str(self.model_path),
            "added_to_model": {
                "excluded_pairs": [list(p) for p in self._additions["exclude"]],
                "couplings": [c.joint for c in self._additions["equality"]],
                "actuators": [a for a, _ in self._additions["actuator"]],
            },
        }

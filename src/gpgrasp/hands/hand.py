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
from pathlib import Path

import mujoco
import numpy as np

from .._validation import check_finite_array, check_nonnegative, check_positive
from .collision import SelfCollisionChecker
from .kinematics import PalmKinematics
from .model import BUILTIN_HANDS, LIMIT_TOL, MODELS_DIR, build_mjspec, builtin_spec_path, palm_frame
from .model import with_contact_fingers as _with_contact_fingers
from .samples import SAMPLES_SCHEMA, HandSamples, sample_hand
from .spec import HandSpec, load_spec
from .surface import HandSurface, SupportTemplate, SurfaceTemplate

__all__ = [
    "BUILTIN_HANDS",
    "MODELS_DIR",
    "SAMPLES_SCHEMA",
    "Hand",
    "HandSamples",
    "HandSurface",
    "palm_frame",
]

_OBJ = mujoco.mjtObj
_FLAT_GEOMS = (int(mujoco.mjtGeom.mjGEOM_PLANE), int(mujoco.mjtGeom.mjGEOM_HFIELD))


class Hand:
    """A robot hand: MuJoCo model, spec, batched kinematics, self-collision, sampling.

    Build one with :meth:`load` (a built-in name or a spec file) or :meth:`from_files`.
    Attributes: ``name``, ``dof``, ``joint_names`` (actuated, the order of ``q``),
    ``joint_limits`` (dof, 2), ``fingers``, ``contact_fingers`` (the 3-contact default),
    ``model`` (compiled ``MjModel`` with gpgrasp's additions), ``model_path``, ``spec``
    (:class:`~gpgrasp.hands.HandSpec`), ``root_body`` and ``palm2root`` (4x4, the palm frame
    in the root body's frame). The model is built and checked by :mod:`~gpgrasp.hands.model`,
    the kinematics run in :class:`~gpgrasp.hands.kinematics.PalmKinematics`, the sampler is
    :func:`~gpgrasp.hands.samples.sample_hand`; this class checks input and names.
    """

    def __init__(self, spec: HandSpec, model_path: str | os.PathLike, contact_fingers=None):
        if contact_fingers is not None:
            spec = _with_contact_fingers(spec, contact_fingers)
        self.spec = spec
        self.model_path = Path(model_path)
        self._where = f"hand {spec.name!r}"
        mjs, self._additions = build_mjspec(spec, self.model_path, self._where)
        try:
            self.model = mjs.compile()
        except ValueError as exc:  # additions refused by the compiler
            msg = f"{self._where}: model {self.model_path} does not compile: {exc}"
            raise ValueError(msg) from None
        self._setup()

    # -- construction ---------------------------------------------------------------------

    @classmethod
    def load(cls, name_or_spec: str | os.PathLike, contact_fingers=None) -> Hand:
        """A built-in hand (``"barrett"``, ``"allegro"``, ``"leap"``) or one from a spec ``.toml`` file.

        A spec names its model file relative to itself. ``contact_fingers`` overrides the spec's
        3-contact default (e.g. ``["thumb", "index", "ring"]``).
        """
        path = builtin_spec_path(name_or_spec)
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

    def _setup(self) -> None:
        m, spec = self.model, self.spec
        self.name = spec.name
        self.joint_names = tuple(spec.joints)
        self.dof = len(self.joint_names)
        lim = []
        for j, lm in zip(spec.joints, spec.joint_limits, strict=True):
            jid = mujoco.mj_name2id(m, _OBJ.mjOBJ_JOINT, j)
            lim.append(lm if lm is not None else tuple(m.jnt_range[jid]))
        self.joint_limits = np.array(lim, dtype=np.float64).reshape(self.dof, 2)
        self.joint_limits.setflags(write=False)

        pb, palm_in_root = palm_frame(m, spec.palm)
        self._kin = PalmKinematics(m, spec, pb, palm_in_root)
        self._tree = self._kin.tree
        self.root_body = m.body(pb).name
        self.palm2root = np.eye(4)
        self.palm2root[:3, :3], self.palm2root[:3, 3] = palm_in_root[1], palm_in_root[0]
        self.palm2root.setflags(write=False)

        self.fingers = spec.finger_names
        self.contact_fingers = tuple(spec.contact_fingers)
        tree_bodies = set(self._tree.body_ids)
        geoms = [
            g
            for g in range(m.ngeom)
            if m.geom_bodyid[g] in tree_bodies
            and (m.geom_contype[g] or m.geom_conaffinity[g])
            and int(m.geom_type[g]) not in _FLAT_GEOMS
        ]
        self._collision_geoms = np.array(geoms, dtype=int)
        self._checkers: dict[float, SelfCollisionChecker] = {}
        self._surface_cache: dict[float, SurfaceTemplate] = {}
        self._support: SupportTemplate | None = None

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
        return build_mjspec(self.spec, self.model_path, self._where, self._additions)[0]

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
        return self._kin.full(self._as_q(q))

    @property
    def full_joint_names(self) -> tuple[str, ...]:
        return self.joint_names + tuple(c.joint for c in self.spec.couplings)

    def qpos(self, q) -> np.ndarray:
        """MuJoCo ``qpos`` rows (n, nq) for actuated ``q``; joints outside the hand at qpos0."""
        return self._kin.qpos(self._as_q(q))

    def finger_joint_indices(self, finger: str) -> np.ndarray:
        """Indices into the actuated vector of the joints that move ``finger``'s tip."""
        self.check_finger(finger)
        return self._kin.finger_joints[finger].copy()

    def check_finger(self, finger) -> str:
        """``finger`` if the hand has it, else a ValueError listing the hand's fingers."""
        if finger not in self._kin.finger_body:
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
            self.check_finger(f)
        return self._kin.fk(self._as_q(q), names)

    def jacobian(self, q, finger: str) -> np.ndarray:
        """d(tip position)/d(actuated q) (B, 3, dof), palm frame; 0 for joints of other fingers."""
        self.check_finger(finger)
        return self._kin.jacobian(self._as_q(q), finger)

    @property
    def joint_torque_limits(self) -> np.ndarray:
        """(dof,) the largest torque (N m; N on a slide) the actuators can put on each actuated
        joint: ``|forcerange| x gear`` of the force-limited actuators driving it, inf where none."""
        m = self.model
        out = np.full(self.dof, np.inf)
        for a in range(m.nu):
            j = int(m.actuator_trnid[a, 0])
            if m.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_JOINT or not m.actuator_forcelimited[a]:
                continue
            name = mujoco.mj_id2name(m, _OBJ.mjOBJ_JOINT, j)
            if name in self.joint_names:
                k = self.joint_names.index(name)
                tau = float(np.max(np.abs(m.actuator_forcerange[a])) * abs(m.actuator_gear[a, 0]))
                out[k] = tau if not np.isfinite(out[k]) else out[k] + tau
        return out

    @property
    def servo_stiffness(self) -> np.ndarray:
        """(dof,) the position servos' stiffness on each actuated joint (N m/rad; N/m on a slide):
        ``kp gear^2`` of the position actuators driving it (the torque ``gear kp (ctrl - gear q)``),
        inf where none does."""
        m = self.model
        out = np.full(self.dof, np.inf)
        for a in range(m.nu):
            kp = float(m.actuator_gainprm[a, 0])
            if m.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_JOINT or kp <= 0:
                continue
            name = mujoco.mj_id2name(m, _OBJ.mjOBJ_JOINT, int(m.actuator_trnid[a, 0]))
            if name in self.joint_names:
                k = self.joint_names.index(name)
                stiff = kp * float(m.actuator_gear[a, 0]) ** 2
                out[k] = stiff if not np.isfinite(out[k]) else out[k] + stiff
        return out

    def fingertip_force_limits(self, q, fingers, directions) -> np.ndarray:
        """(k,) the largest static force each finger's tip can push along its unit ``directions``
        (k, 3, palm frame) at the joints ``q`` (dof,): with ``tau = J^T f`` (:meth:`jacobian`),
        ``min_j tau_max_j / |J_j . u|`` over the joints that bear on that direction (inf where the
        hand's actuators are not force-limited)."""
        q = self.check_joints(q)
        if q.ndim != 1 and q.shape[0] != 1:
            raise ValueError(f"fingertip_force_limits takes one joint vector, got shape {q.shape}")
        U = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
        names = (fingers,) if isinstance(fingers, str) else tuple(fingers)
        if len(names) != len(U):
            raise ValueError(f"{len(names)} fingers for {len(U)} directions")
        tau = self.joint_torque_limits
        out = np.empty(len(names))
        for i, f in enumerate(names):
            moment = np.abs(self.jacobian(q, f)[0].T @ U[i])  # (dof,) N m per N along u
            bear = moment > 1e-9
            out[i] = float(np.min(tau[bear] / moment[bear])) if bear.any() else np.inf
        return out

    def contact_force_limits(self, q, fingers, hand2obj, normals) -> np.ndarray:
        """(k,) :meth:`fingertip_force_limits` along each contact's inward normal: ``normals``
        (k, 3) outward, in the object frame of the configuration ``hand2obj`` (4x4)."""
        R = np.asarray(hand2obj, dtype=np.float64)[:3, :3]
        return self.fingertip_force_limits(q, fingers, -(np.asarray(normals, dtype=np.float64) @ R))

    def normal_jacobian(self, q, finger: str) -> np.ndarray:
        """d(pad normal)/d(actuated joints) (B, 3, dof), palm frame."""
        self.check_finger(finger)
        return self._kin.normal_jacobian(self._as_q(q), finger)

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
        R, p = self._kin.body_frames(self._as_q(q), ids)
        return tuple(self.model.body(i).name for i in ids), R, p

    # -- collision and sampling -----------------------------------------------------------

    def collision_checker(self, margin_m: float) -> SelfCollisionChecker:
        """The self-collision checker keeping links ``margin_m`` apart (one per margin, cached)."""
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
        return self.collision_checker(margin_m).check(self.qpos(q))

    def self_contacts(self, q) -> list[tuple[str, str, float]]:
        """The touching geom pairs ``(geom1, geom2, distance_m)`` of one configuration."""
        q = self.check_joints(q)
        if q.shape[0] != 1:
            raise ValueError(f"self_contacts takes one configuration, got {q.shape[0]}")
        m = self.model
        pairs = self.collision_checker(0.0).contacts(self.qpos(q)[0])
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
        return sample_hand(self, n, rng, progress, grasp_like)

    # -- surfaces, actuators, summary -----------------------------------------------------

    def surface_points(self, q, spacing: float = 0.005) -> HandSurface:
        """Points about ``spacing`` metres apart on the hand's collision geometry, palm frame."""
        spacing = check_positive("spacing", spacing)
        if spacing < 1e-4:
            raise ValueError(f"spacing must be at least 1e-4 m, got {spacing}")
        if spacing not in self._surface_cache:
            self._surface_cache[spacing] = SurfaceTemplate(self, self._kin, spacing)
        tmpl = self._surface_cache[spacing]
        R, p = self._kin.body_frames(self._as_q(q), tmpl.bodies)
        return tmpl.pose(R, p)

    @property
    def support_template(self) -> SupportTemplate:
        """The support points of the hand's collision geoms (built once)."""
        if self._support is None:
            self._support = SupportTemplate(self)
        return self._support

    def lowest_points(self, q, hand2obj, up=(0.0, 0.0, 1.0)) -> np.ndarray:
        """The height (B,) along the unit ``up`` of the lowest point of the hand's collision
        geometry at joints ``q`` (B, dof) and palm poses ``hand2obj`` (4, 4) or (B, 4, 4): exact
        for boxes, spheres and capsules (:func:`~gpgrasp.hands.surface.geom_support`), where the
        surface points' minimum misses a tilted box's edge between two of them."""
        q = self._as_q(q)
        T = np.asarray(hand2obj, dtype=np.float64)
        if T.shape == (4, 4):
            T = np.broadcast_to(T, (q.shape[0], 4, 4))
        if T.shape != (q.shape[0], 4, 4):
            raise ValueError(f"hand2obj must be (4, 4) or ({q.shape[0]}, 4, 4), got {T.shape}")
        u = np.asarray(up, dtype=np.float64)
        if u.shape != (3,) or not np.isclose(np.linalg.norm(u), 1.0):
            raise ValueError(f"up must be a unit 3-vector, got {up!r}")
        tmpl = self.support_template
        R, p = self._kin.body_frames(q, tmpl.bodies)
        pts = tmpl.pose(R, p)  # palm frame
        w = np.einsum("bij,i->bj", T[:, :3, :3], u)  # up in each palm frame
        return (np.einsum("bpj,bj->bp", pts, w) - tmpl.radii).min(axis=1) + T[:, :3, 3] @ u

    def actuator_targets(self, q) -> np.ndarray:
        """MuJoCo ``ctrl`` rows (B, nu) that hold the hand at actuated ``q`` (couplings applied).

        Every actuator must be a position servo on a hand joint (the built-in hands' are).
        """
        qf = self.full_joints(self.check_joints(q))
        m = self.model
        col = {int(j): k for k, j in enumerate(self._kin.joint_ids)}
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

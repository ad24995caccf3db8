"""The MuJoCo scene of a grasp trial: a table, the true object as a free body, a hand held by a mocap body.

World frame: z up, the table's top is the plane z = 0. The object is the *true* mesh (the shape the
planner only saw part of) as a free body with its mass, centre of mass and inertia computed from
the closed mesh at uniform density; its collision shape is the mesh itself when it is convex, and
otherwise a convex decomposition by CoACD, cached on disk by the mesh's hash. The hand's root link
hangs from a free joint welded to a mocap body, so moving the mocap body drives the hand like a
stiff arm would (the weld is a soft constraint: a few tenths of a millimetre of give under the
grip's reactions). The palm and base are gravity-compensated, as an arm's controller would do.

MuJoCo options (:class:`SceneOptions`): 2 ms step, the ``implicitfast`` integrator (stable with the
hands' position servos and damping), elliptic friction cones with ``impratio`` 10 (stiff friction,
so a grasp below its friction limit does not creep), the Newton solver with up to 100 iterations
and 50 line-search iterations; the object's geoms have priority over the others, so that its
friction coefficient, sliding 0.8 by default (the planner's assumption), governs every contact it
takes part in.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path

import mujoco
import numpy as np
import trimesh

from .._io import load_versioned_npz, save_versioned_npz
from .._validation import check_int, check_positive
from ..hands import Hand
from ..objects import GraspObject

__all__ = [
    "DEFAULT_DENSITY_KG_M3",
    "DEFAULT_FRICTION",
    "Scene",
    "SceneOptions",
    "SimObject",
    "cache_dir",
    "convex_pieces",
    "prepare_object",
]

DEFAULT_DENSITY_KG_M3 = 500.0  # for meshes of unknown mass: a household object, about half water
DEFAULT_FRICTION = 0.8  # the planner's assumption (paper Sec. 6.2)
COACD_KIND = "coacd_pieces"
COACD_SCHEMA = 1
_OBJ = mujoco.mjtObj


def cache_dir() -> Path:
    """Where derived data is cached: ``$GPGRASP_CACHE_DIR``, else ``$XDG_CACHE_HOME/gpgrasp``."""
    env = os.environ.get("GPGRASP_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "gpgrasp"


@dataclass(frozen=True)
class SceneOptions:
    """MuJoCo options and physical constants of the scene (see the module docstring).

    ``servo_kp`` (None: the hand model's own) sets every position servo's joint stiffness in
    N m/rad, e.g. the 5 of DexGraspBench's Allegro (``TrialSettings.dexgraspbench``)."""

    timestep: float = 0.002
    integrator: str = "implicitfast"
    cone: str = "elliptic"
    impratio: float = 10.0
    solver: str = "newton"
    iterations: int = 100
    ls_iterations: int = 50
    noslip_iterations: int = 0
    table_friction: float = 0.8
    object_torsional_friction: float = 0.005
    weld_solref: tuple = (0.01, 1.0)
    contact_solref: tuple = (0.004, 1.0)
    coacd_threshold: float = 0.05
    coacd_max_hulls: int = 24
    servo_kp: float | None = None

    def __post_init__(self):
        check_positive("timestep", self.timestep)
        if self.integrator not in ("implicitfast", "implicit", "euler", "rk4"):
            raise ValueError(
                f"integrator must be implicitfast, implicit, euler or rk4, got {self.integrator!r}"
            )
        if self.cone not in ("elliptic", "pyramidal"):
            raise ValueError(f"cone must be elliptic or pyramidal, got {self.cone!r}")
        if self.solver not in ("newton", "cg", "pgs"):
            raise ValueError(f"solver must be newton, cg or pgs, got {self.solver!r}")
        check_positive("impratio", self.impratio)
        check_int("iterations", self.iterations, minimum=1)
        check_int("ls_iterations", self.ls_iterations, minimum=1)
        check_int("noslip_iterations", self.noslip_iterations, minimum=0)
        check_positive("coacd_threshold", self.coacd_threshold)
        check_positive("object_torsional_friction", self.object_torsional_friction)
        if self.servo_kp is not None:
            check_positive("servo_kp", self.servo_kp)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["weld_solref"] = list(self.weld_solref)
        d["contact_solref"] = list(self.contact_solref)
        return d

    @classmethod
    def from_dict(cls, d: dict | None) -> SceneOptions:
        d = dict(d or {})
        for key in ("weld_solref", "contact_solref"):
            if key in d:
                d[key] = tuple(d[key])
        try:
            return cls(**d)
        except TypeError as exc:
            raise ValueError(f"unknown scene option: {exc}") from None


# ----------------------------------------------------------------------------- the object
@dataclass(frozen=True, eq=False)
class SimObject:
    """An object ready for simulation: closed mesh, mass properties, convex collision pieces.

    ``mesh`` is in the object's own frame (that of the planned contacts); ``com_m`` and
    ``inertia_kg_m2`` (3x3, about the centre of mass, object axes) assume uniform density;
    ``pieces`` are (vertices, faces) of convex parts; ``rest_z_m`` lifts the object frame so that
    its lowest point touches the table.
    """

    name: str
    mesh: trimesh.Trimesh = field(repr=False)
    mesh_hash: str
    mass_kg: float
    mass_source: str
    friction: float
    com_m: np.ndarray
    inertia_kg_m2: np.ndarray
    pieces: tuple = field(repr=False)
    repaired: bool = False

    @property
    def rest_z_m(self) -> float:
        return float(-self.mesh.bounds[0, 2])

    def summary(self) -> dict:
        return {
            "name": self.name,
            "mass_kg": self.mass_kg,
            "mass_source": self.mass_source,
            "friction": self.friction,
            "convex_pieces": len(self.pieces),
            "volume_m3": float(self.mesh.volume),
            "repaired": self.repaired,
        }


def _closed_mesh(obj: GraspObject) -> tuple[trimesh.Trimesh, bool]:
    mesh = obj.mesh
    if mesh.is_watertight and mesh.is_winding_consistent:
        if mesh.volume < 0:
            mesh = mesh.copy()
            mesh.invert()
        return mesh, False
    fixed = mesh.copy()
    fixed.merge_vertices()
    trimesh.repair.fill_holes(fixed)
    trimesh.repair.fix_normals(fixed)
    if fixed.is_watertight and fixed.volume > 0:
        warnings.warn(
            f"object {obj.name!r}: the mesh was not a closed surface; its holes were filled "
            "(trimesh.repair.fill_holes) so that it has a volume, mass and inertia",
            stacklevel=3,
        )
        return fixed, True
    edges = trimesh.grouping.group_rows(fixed.edges_sorted, require_count=1)
    raise ValueError(
        f"object {obj.name!r} is not a closed surface ({len(edges)} open edges remain after filling "
        "holes): the simulator needs a closed mesh for the object's volume, mass and inertia; "
        "close it first (e.g. with a watertight remesh) or give a closed mesh"
    )


def convex_pieces(mesh: trimesh.Trimesh, mesh_hash: str, threshold: float = 0.05, max_hulls: int = 24):
    """Convex parts of ``mesh`` as ((V, F), ...): the mesh itself if convex, else CoACD's (cached).

    The cache file is ``cache_dir()/coacd/<hash>-<threshold>-<max_hulls>.npz``; a corrupt or stale
    file is recomputed.
    """
    if mesh.is_convex:
        return ((np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)),)
    path = _pieces_path(mesh_hash, threshold, max_hulls)
    if path.is_file():
        try:
            arrays, meta = load_versioned_npz(path, COACD_KIND, COACD_SCHEMA)
            n = int(meta["pieces"])
            return tuple((arrays[f"v{i}"], arrays[f"f{i}"]) for i in range(n))
        except (ValueError, KeyError):
            pass  # recompute below
    import coacd

    coacd.set_log_level("error")
    parts = coacd.run_coacd(
        coacd.Mesh(np.asarray(mesh.vertices), np.asarray(mesh.faces)),
        threshold=threshold,
        max_convex_hull=max_hulls,
        seed=0,
    )
    pieces = tuple((np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int64)) for v, f in parts)
    if not pieces:
        raise ValueError("CoACD returned no convex pieces for the object mesh")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays = {}
        for i, (v, f) in enumerate(pieces):
            arrays[f"v{i}"], arrays[f"f{i}"] = v, f
        save_versioned_npz(path, COACD_KIND, COACD_SCHEMA, arrays, {"pieces": len(pieces), "hash": mesh_hash})
    except (OSError, ValueError):
        pass  # an unwritable cache only costs time
    return pieces


def _pieces_path(mesh_hash: str, threshold: float, max_hulls: int) -> Path:
    """The cache file of a mesh's CoACD pieces (:func:`convex_pieces`)."""
    return cache_dir() / "coacd" / f"{mesh_hash[:32]}-{threshold:g}-{max_hulls}.npz"


def pieces_cached(obj: GraspObject, options: SceneOptions | None = None) -> bool:
    """Whether :func:`prepare_object` finds ``obj``'s convex pieces without a decomposition: the
    mesh is convex, or CoACD's pieces for it are in the cache (an unclosed mesh: False)."""
    options = options or SceneOptions()
    mesh = obj.mesh
    if not (mesh.is_watertight and mesh.is_winding_consistent):
        return False
    if mesh.is_convex:
        return True
    return _pieces_path(obj.mesh_hash, options.coacd_threshold, options.coacd_max_hulls).is_file()


def warm_pieces(source: str, options: dict | None = None) -> None:
    """Decompose the object ``source`` (a built-in name or a mesh path) into the cache, as the
    trials will need it (:func:`prepare_object` with the scene options ``options``, a
    :meth:`SceneOptions.to_dict`): run in a background process while the pipeline plans, so
    that the first run on a new mesh does not wait for CoACD after planning. Errors are left to
    the trial that needs the pieces, which raises them where they belong, and so are warnings
    (a repaired mesh)."""
    from ..objects import load_object

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            prepare_object(load_object(source), options=SceneOptions.from_dict(options))
        except Exception:  # the execution stage repeats it and reports the error
            pass


def prepare_object(
    obj: GraspObject,
    *,
    mass_kg: float | None = None,
    density_kg_m3: float | None = None,
    friction: float | None = None,
    options: SceneOptions | None = None,
) -> SimObject:
    """Mass properties and collision pieces of ``obj`` for the simulator.

    The mass is ``mass_kg`` if given, else the object's own (YCB's from ``model.urdf``, the
    built-ins' stated masses), else ``density_kg_m3`` (default :data:`DEFAULT_DENSITY_KG_M3`) times
    the volume. The friction is ``friction``, else the object's, else :data:`DEFAULT_FRICTION`. A
    mesh that is not closed is repaired by filling holes (with a warning) or refused; a mass that
    is not positive is refused.
    """
    options = options or SceneOptions()
    mesh, repaired = _closed_mesh(obj)
    volume = float(mesh.volume)
    if not volume > 0:
        raise ValueError(f"object {obj.name!r} encloses no volume ({volume:g} m^3)")
    if mass_kg is not None:
        mass, source = mass_kg, "given"
    elif obj.mass_kg is not None:
        mass, source = obj.mass_kg, "object"
    else:
        rho = DEFAULT_DENSITY_KG_M3 if density_kg_m3 is None else density_kg_m3
        rho = check_positive("density_kg_m3", rho)
        mass, source = rho * volume, f"density {rho:g} kg/m^3"
    try:
        mass = float(mass)
    except (TypeError, ValueError):
        raise ValueError(f"mass of object {obj.name!r} must be a number, got {mass!r}") from None
    if not (np.isfinite(mass) and mass > 0):
        raise ValueError(f"mass of object {obj.name!r} must be > 0 kg, got {mass!r} ({source})")
    mu = (
        friction if friction is not None else (obj.friction if obj.friction is not None else DEFAULT_FRICTION)
    )
    mu = check_positive("friction", mu)
    props = mesh.copy()
    props.density = mass / volume
    com = np.asarray(props.center_mass, dtype=np.float64)
    inertia = np.asarray(props.moment_inertia, dtype=np.float64)  # about the centre of mass
    h = obj.mesh_hash if not repaired else GraspObject(obj.name, mesh).mesh_hash
    pieces = convex_pieces(mesh, h, options.coacd_threshold, options.coacd_max_hulls)
    return SimObject(
        name=obj.name,
        mesh=mesh,
        mesh_hash=h,
        mass_kg=mass,
        mass_source=source,
        friction=mu,
        com_m=com,
        inertia_kg_m2=inertia,
        pieces=pieces,
        repaired=repaired,
    )


# ----------------------------------------------------------------------------- the scene
def _mat_to_quat(R: np.ndarray) -> np.ndarray:
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=np.float64).reshape(9))
    return q


class Scene:
    """A compiled scene for one hand and one object, reused trial after trial.

    Per trial, :meth:`reset` restores the initial state and sets the trial's friction; everything a
    trial changes in the model (friction, gravity, table contacts) is set there again, so a trial's
    outcome does not depend on the trials run before it in the same process.
    """

    PREFIX = "hand/"

    def __init__(self, hand: Hand, obj: SimObject, options: SceneOptions | None = None):
        self.hand = hand
        self.obj = obj
        self.options = options or SceneOptions()
        self.model = self._build().compile()
        if self.options.servo_kp is not None:
            self._set_servo_kp(float(self.options.servo_kp))
        self.data = mujoco.MjData(self.model)
        self._index()

    # -- construction ---------------------------------------------------------------------
    def _build(self) -> mujoco.MjSpec:
        o, hand, obj = self.options, self.hand, self.obj
        s = mujoco.MjSpec()
        s.modelname = f"gpgrasp-{hand.name}-{obj.name}"
        s.option.timestep = o.timestep
        s.option.integrator = {
            "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
            "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
            "euler": mujoco.mjtIntegrator.mjINT_EULER,
            "rk4": mujoco.mjtIntegrator.mjINT_RK4,
        }[o.integrator]
        s.option.cone = (
            mujoco.mjtCone.mjCONE_ELLIPTIC if o.cone == "elliptic" else mujoco.mjtCone.mjCONE_PYRAMIDAL
        )
        s.option.impratio = o.impratio
        s.option.solver = {
            "newton": mujoco.mjtSolver.mjSOL_NEWTON,
            "cg": mujoco.mjtSolver.mjSOL_CG,
            "pgs": mujoco.mjtSolver.mjSOL_PGS,
        }[o.solver]
        s.option.iterations = o.iterations
        s.option.ls_iterations = o.ls_iterations
        s.option.noslip_iterations = o.noslip_iterations
        w = s.worldbody
        w.add_geom(
            name="table",
            type=mujoco.mjtGeom.mjGEOM_PLANE,
            size=[1.0, 1.0, 0.05],
            friction=[o.table_friction, 0.005, 0.0001],
            rgba=[0.75, 0.7, 0.62, 1.0],
        )
        # the object: a free body whose frame is the object frame of the mesh and the contacts
        ob = w.add_body(name="object", pos=[0.0, 0.0, obj.rest_z_m])
        ob.add_freejoint(name="object_free")
        ob.explicitinertial = True
        ob.mass = obj.mass_kg
        ob.ipos = obj.com_m
        I = obj.inertia_kg_m2
        ob.fullinertia = [I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]
        for i, (V, F) in enumerate(obj.pieces):
            s.add_mesh(
                name=f"object_piece{i}",
                uservert=np.asarray(V).reshape(-1),
                userface=np.asarray(F).reshape(-1),
            )
            ob.add_geom(
                name=f"object_piece{i}",
                type=mujoco.mjtGeom.mjGEOM_MESH,
                meshname=f"object_piece{i}",
                friction=[obj.friction, o.object_torsional_friction, 0.0001],
                condim=4,
                priority=1,
                solref=list(o.contact_solref),
                density=0.0,
                rgba=[0.25, 0.55, 0.85, 1.0],
            )
        # the hand: mocap target, welded free base, the hand's root link at the palm pose
        w.add_body(name="hand_target", mocap=True, pos=[0.0, 0.0, 1.0])
        base = w.add_body(name="hand_base", pos=[0.0, 0.0, 1.0], gravcomp=1.0)
        base.add_freejoint(name="hand_free")
        root2palm = np.linalg.inv(hand.palm2root)
        frame = base.add_frame(pos=root2palm[:3, 3], quat=_mat_to_quat(root2palm[:3, :3]))
        hs = hand.mjspec()
        hs.body(hand.root_body).gravcomp = 1.0
        frame.attach_body(hs.body(hand.root_body), self.PREFIX, "")
        data = np.zeros(mujoco.mjNEQDATA)
        data[6], data[10] = 1.0, 1.0  # relpose: identity quaternion; torquescale 1
        s.add_equality(
            name="hand_weld",
            type=mujoco.mjtEq.mjEQ_WELD,
            objtype=_OBJ.mjOBJ_BODY,
            name1="hand_target",
            name2="hand_base",
            data=data,
            solref=list(o.weld_solref),
        )
        return s

    def _set_servo_kp(self, kp: float) -> None:
        """Every position servo of the hand at joint stiffness ``kp`` (N m/rad): the gain and the
        bias's position term of MuJoCo's affine position actuator (``force = g (ctrl - g q)``
        through its gear ``g``, so the joint sees ``g^2`` times the gain); its damping and force
        range stay the model's."""
        m = self.model
        for a in range(m.nu):
            if m.actuator_biastype[a] == mujoco.mjtBias.mjBIAS_AFFINE and m.actuator_gainprm[a, 0] > 0:
                gain = kp / float(m.actuator_gear[a, 0]) ** 2
                m.actuator_gainprm[a, 0] = gain
                m.actuator_biasprm[a, 1] = -gain

    def _index(self) -> None:
        m, hand, P = self.model, self.hand, self.PREFIX
        name2id = mujoco.mj_name2id
        self.object_body = name2id(m, _OBJ.mjOBJ_BODY, "object")
        self.object_qadr = int(m.jnt_qposadr[name2id(m, _OBJ.mjOBJ_JOINT, "object_free")])
        self.object_vadr = int(m.jnt_dofadr[name2id(m, _OBJ.mjOBJ_JOINT, "object_free")])
        self.hand_qadr = int(m.jnt_qposadr[name2id(m, _OBJ.mjOBJ_JOINT, "hand_free")])
        self.mocap = int(m.body_mocapid[name2id(m, _OBJ.mjOBJ_BODY, "hand_target")])
        self.base_body = name2id(m, _OBJ.mjOBJ_BODY, "hand_base")
        self.table_geom = name2id(m, _OBJ.mjOBJ_GEOM, "table")
        self.object_geoms = np.flatnonzero(m.geom_bodyid == self.object_body)
        hm = hand.model
        hand_bodies = {name2id(m, _OBJ.mjOBJ_BODY, P + hm.body(b).name) for b in range(1, hm.nbody)}
        hand_bodies.discard(-1)
        self.hand_geom_mask = np.isin(m.geom_bodyid, sorted(hand_bodies))
        # actuated joints, in the hand's order
        self.joint_qadr = np.array(
            [m.jnt_qposadr[name2id(m, _OBJ.mjOBJ_JOINT, P + j)] for j in hand.joint_names], dtype=int
        )
        self.full_joint_qadr = np.array(
            [m.jnt_qposadr[name2id(m, _OBJ.mjOBJ_JOINT, P + j)] for j in hand.full_joint_names], dtype=int
        )
        self.full_joint_vadr = np.array(
            [m.jnt_dofadr[name2id(m, _OBJ.mjOBJ_JOINT, P + j)] for j in hand.full_joint_names], dtype=int
        )
        names = [hm.actuator(a).name for a in range(hm.nu)]
        got = [m.actuator(a).name for a in range(m.nu)]
        if got != [P + n for n in names]:
            raise ValueError(f"the scene's actuators {got} are not the hand's {names}")
        # per finger: distal body, touch sensor address (or None)
        self.finger_body = {}
        self.touch_adr = {}
        for f in hand.spec.fingers:
            self.finger_body[f.name] = name2id(m, _OBJ.mjOBJ_BODY, P + f.body)
            if f.touch_sensor is not None:
                sid = name2id(m, _OBJ.mjOBJ_SENSOR, P + f.touch_sensor)
                self.touch_adr[f.name] = int(m.sensor_adr[sid])
        self._hand_body_set = np.zeros(m.nbody, dtype=bool)
        self._hand_body_set[sorted(hand_bodies)] = True
        self._finger_of_body = np.full(m.nbody, -1)
        for fi, f in enumerate(hand.fingers):
            self._finger_of_body[self.finger_body[f]] = fi
        # tips on the distal bodies, and d(full joints)/d(actuated joints) for the Jacobians
        self._tip_local = {f.name: np.asarray(f.tip_m, dtype=np.float64) for f in hand.spec.fingers}
        # the centre of the fingertip's rounded pad: pad_radius_m behind the contact point
        self._pad_centre_local = {f.name: f.pad_centre_m for f in hand.spec.fingers}
        self._pad_radius = {f.name: float(f.pad_radius_m) for f in hand.spec.fingers}
        b = hand.full_joints(np.zeros(hand.dof))[0]
        self._coupling = (hand.full_joints(np.eye(hand.dof)) - b).T  # (n_full, dof)
        self._jacp = np.zeros((3, m.nv))
        # ctrl = gear * (full joint) for every position servo: one affine map, checked against the hand's
        col = {name2id(hm, _OBJ.mjOBJ_JOINT, n): k for k, n in enumerate(hand.full_joint_names)}
        C = np.zeros((m.nu, hand.dof))
        c0 = np.zeros(m.nu)
        for a in range(hm.nu):
            j = int(hm.actuator_trnid[a, 0])
            k = col.get(j)
            if k is None:
                continue
            C[a] = hm.actuator_gear[a, 0] * self._coupling[k]
            c0[a] = hm.actuator_gear[a, 0] * b[k]
        q0 = hand.zero_pose
        if not np.allclose(C @ q0 + c0, hand.actuator_targets(q0)[0], atol=1e-9):
            C, c0 = None, None  # not plain position servos: go through Hand.actuator_targets
        self._ctrl_map = (C, c0)
        self._ctrl_lo = m.actuator_ctrlrange[:, 0].copy()
        self._ctrl_hi = m.actuator_ctrlrange[:, 1].copy()
        self._ctrl_limited = m.actuator_ctrllimited.astype(bool)
        self.joint_lo = hand.joint_limits[:, 0].copy()
        self.joint_hi = hand.joint_limits[:, 1].copy()
        # how far a servo target may lead its joint: where the servo's force saturates (else 0.5 rad)
        lead = np.full(hand.dof, 0.5)
        for a in range(hm.nu):
            j = int(hm.actuator_trnid[a, 0])
            k = col.get(j)
            if k is None or k >= hand.dof or not hm.actuator_forcelimited[a]:
                continue
            kp = float(hm.actuator_gainprm[a, 0] * hm.actuator_gear[a, 0])
            if kp > 0:
                lead[k] = min(lead[k], float(np.max(np.abs(hm.actuator_forcerange[a]))) / kp)
        self.max_lead = lead
        self._gravity = m.opt.gravity.copy()
        self._geom_contype = m.geom_contype.copy()
        self._geom_conaffinity = m.geom_conaffinity.copy()
        self._object_friction0 = m.geom_friction[self.object_geoms, 0].copy()

    # -- state ----------------------------------------------------------------------------
    @property
    def mass_kg(self) -> float:
        return float(self.model.body_subtreemass[self.object_body])

    def reset(self, obj2world: np.ndarray, hand2world: np.ndarray, q: np.ndarray, friction: float) -> None:
        """Start a trial: object at ``obj2world``, hand (palm) at ``hand2world`` with joints ``q``."""
        m, d = self.model, self.data
        m.opt.gravity[:] = self._gravity
        m.geom_contype[:] = self._geom_contype
        m.geom_conaffinity[:] = self._geom_conaffinity
        m.geom_friction[self.object_geoms, 0] = friction
        mujoco.mj_resetData(m, d)
        d.qpos[self.object_qadr : self.object_qadr + 3] = obj2world[:3, 3]
        d.qpos[self.object_qadr + 3 : self.object_qadr + 7] = _quat_to_unit(_mat_to_quat(obj2world[:3, :3]))
        self.set_hand_target(hand2world)
        d.qpos[self.hand_qadr : self.hand_qadr + 3] = d.mocap_pos[self.mocap]
        d.qpos[self.hand_qadr + 3 : self.hand_qadr + 7] = d.mocap_quat[self.mocap]
        d.qpos[self.full_joint_qadr] = self.hand.full_joints(q)[0]
        self.set_ctrl(q)
        mujoco.mj_forward(m, d)

    def set_hand_target(self, hand2world: np.ndarray) -> None:
        """Move the mocap body so that the palm frame goes to ``hand2world``."""
        base2world = hand2world  # the base frame is the palm frame (the root hangs at inv(palm2root))
        self.data.mocap_pos[self.mocap] = base2world[:3, 3]
        self.data.mocap_quat[self.mocap] = _mat_to_quat(base2world[:3, :3])

    def set_ctrl(self, q_target: np.ndarray) -> None:
        """Servo targets for actuated joints ``q_target`` (clipped into the limits; couplings applied)."""
        q = np.clip(q_target, self.joint_lo, self.joint_hi)
        C, c0 = self._ctrl_map
        if C is None:
            self.data.ctrl[:] = self.hand.actuator_targets(q)[0]
            return
        ctrl = C @ q + c0
        lim = self._ctrl_limited
        ctrl[lim] = np.clip(ctrl[lim], self._ctrl_lo[lim], self._ctrl_hi[lim])
        self.data.ctrl[:] = ctrl

    def step(self, n: int = 1) -> None:
        mujoco.mj_step(self.model, self.data, nstep=n)

    def joints(self) -> np.ndarray:
        """The actuated joints as the encoders read them, (dof,)."""
        return self.data.qpos[self.joint_qadr].copy()

    def finger_kinematics(self, fingers, push_dirs=None) -> tuple[np.ndarray, np.ndarray]:
        """Fingertip contact points (k, 3) and their Jacobians (k, 3, dof) in the palm frame.

        The same quantities as ``Hand.fk`` and ``Hand.jacobian`` at the simulated joints, read
        from MuJoCo's kinematics (much faster than the batched NumPy path for one pose).

        With ``push_dirs`` (k, 3), unit directions into the object in the palm frame, the point
        of each rounded pad that touches a surface met along that direction: the pad's centre
        plus ``pad_radius_m`` along it (the contact point itself where the pad faces that way),
        with the Jacobian of the pad's centre. A pad tilted against its contact then still
        reports the point that touches, not a point beside it.
        """
        m, d = self.model, self.data
        R_base = d.xmat[self.base_body].reshape(3, 3)
        p_base = d.xpos[self.base_body]
        tips = np.empty((len(fingers), 3))
        J = np.empty((len(fingers), 3, self.hand.dof))
        for i, f in enumerate(fingers):
            b = self.finger_body[f]
            local = self._tip_local[f] if push_dirs is None else self._pad_centre_local[f]
            p = d.xpos[b] + d.xmat[b].reshape(3, 3) @ local
            mujoco.mj_jac(m, d, self._jacp, None, p, b)
            tips[i] = R_base.T @ (p - p_base)
            if push_dirs is not None:
                tips[i] += self._pad_radius[f] * np.asarray(push_dirs[i], dtype=np.float64)
            J[i] = R_base.T @ self._jacp[:, self.full_joint_vadr] @ self._coupling
        return tips, J

    def object_pose(self) -> np.ndarray:
        """obj2world (4x4)."""
        d = self.data
        T = np.eye(4)
        T[:3, :3] = d.xmat[self.object_body].reshape(3, 3)
        T[:3, 3] = d.xpos[self.object_body]
        return T

    def palm_pose(self) -> np.ndarray:
        """hand2world (4x4) of the simulated palm (the base frame, after the weld's give)."""
        d = self.data
        T = np.eye(4)
        T[:3, :3] = d.xmat[self.base_body].reshape(3, 3)
        T[:3, 3] = d.xpos[self.base_body]
        return T

    def object_com(self) -> np.ndarray:
        return self.data.xipos[self.object_body].copy()

    def touch(self, fingers) -> np.ndarray:
        """Normal force (N) on each finger's pad: its touch sensor, else its contacts with the object."""
        out = np.zeros(len(fingers))
        contact_forces = None
        for i, f in enumerate(fingers):
            adr = self.touch_adr.get(f)
            if adr is not None:
                out[i] = self.data.sensordata[adr]
            else:
                if contact_forces is None:
                    contact_forces = self.finger_object_forces()
                out[i] = contact_forces[self.hand.fingers.index(f)]
        return out

    def _finger_contacts(self, index):
        """Each contact of the object with a body that ``index`` (body id -> slot, < 0: none; a
        finger's, or 0 for every hand link) maps to a slot: ``(slot, contact, object is geom 1,
        force (6,) in the contact frame)``; the force array is reused, valid until the next item."""
        m, d = self.model, self.data
        f6 = np.zeros(6)
        for c in range(d.ncon):
            con = d.contact[c]
            b1, b2 = m.geom_bodyid[con.geom1], m.geom_bodyid[con.geom2]
            if self.object_body not in (b1, b2):
                continue
            slot = index[b2 if b1 == self.object_body else b1]
            if slot < 0:
                continue
            mujoco.mj_contactForce(m, d, c, f6)
            yield slot, con, b1 == self.object_body, f6

    def finger_object_forces(self) -> np.ndarray:
        """Sum of contact normal forces between each finger's distal link and the object, (F,)."""
        out = np.zeros(len(self.hand.fingers))
        for fi, _con, _first, f6 in self._finger_contacts(self._finger_of_body):
            out[fi] += f6[0]
        return out

    def wrist_load_n(self) -> float:
        """The weight the hand carries (N): the upward (world +z) component of the total contact
        force every hand link exerts on the object, what a wrist force sensor reads of the object
        while it hangs in the hand (the hand's own weight is compensated); 0 without a contact.
        MuJoCo's contact force acts on the contact's second geom along its frame."""
        total = 0.0
        for _, con, first, f6 in self._finger_contacts(np.where(self._hand_body_set, 0, -1)):
            frame = np.asarray(con.frame, dtype=np.float64).reshape(3, 3)
            total += (-1.0 if first else 1.0) * float(f6[:3] @ frame[:, 2])
        return total

    def finger_tangential_forces(self, fingers) -> np.ndarray:
        """(k,) N: the magnitude of the tangential (friction) force between each of ``fingers``'
        distal link and the object, summed as vectors over its contacts (the pad's 3-axis force
        sensing); 0 without a contact."""
        index = np.full(self.model.nbody, -1)
        index[[self.finger_body[f] for f in fingers]] = np.arange(len(fingers))
        total = np.zeros((len(fingers), 3))
        for i, con, first, f6 in self._finger_contacts(index):
            frame = np.asarray(con.frame, dtype=np.float64).reshape(3, 3)  # rows: normal, tangents
            sign = 1.0 if first else -1.0  # one sense for every contact of a finger
            total[i] += sign * (f6[1] * frame[1] + f6[2] * frame[2])
        return np.linalg.norm(total, axis=1)

    def pad_contact(self, finger: str) -> tuple[np.ndarray, np.ndarray, float] | None:
        """Where ``finger``'s distal link touches the object, as its tactile pad senses it: the
        force-weighted mean of MuJoCo's contact points (world frame, metres), the mean outward
        normal of the object there (unit, world frame) and the summed normal force (N); None
        without a contact."""
        m, d = self.model, self.data
        body = self.finger_body[finger]
        f6 = np.zeros(6)
        points, normals, forces = [], [], []
        for c in range(d.ncon):
            con = d.contact[c]
            b1, b2 = m.geom_bodyid[con.geom1], m.geom_bodyid[con.geom2]
            if {b1, b2} != {self.object_body, body}:
                continue
            mujoco.mj_contactForce(m, d, c, f6)
            n = np.asarray(con.frame[:3], dtype=np.float64)  # from geom 1 towards geom 2
            normals.append(n if b1 == self.object_body else -n)
            points.append(np.asarray(con.pos, dtype=np.float64))
            forces.append(max(float(f6[0]), 0.0))
        if not points:
            return None
        w = np.asarray(forces)
        w = w / w.sum() if w.sum() > 0 else np.full(len(w), 1.0 / len(w))
        normal = w @ np.asarray(normals)
        length = np.linalg.norm(normal)
        normal = normal / length if length > 0 else np.asarray(normals[0])
        return w @ np.asarray(points), normal, float(np.sum(forces))

    def ray_to_object(self, start_w, direction_w, length_m: float):
        """The first point of the object's collision geoms on the segment from ``start_w`` along
        the unit ``direction_w`` (world frame) within ``length_m``: ``(point, outward normal)``,
        or None where the segment meets none of them (other geoms are ignored)."""
        m, d = self.model, self.data
        best, best_normal = None, None
        start = np.asarray(start_w, dtype=np.float64)
        u = np.asarray(direction_w, dtype=np.float64)
        normal = np.zeros(3)
        for g in self.object_geoms:
            if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
                dist = mujoco.mj_rayMesh(m, d, int(g), start, u, normal)
            else:
                dist = mujoco.mju_rayGeom(
                    d.geom_xpos[g], d.geom_xmat[g], m.geom_size[g], start, u, int(m.geom_type[g]), normal
                )
            if 0 <= dist <= length_m and (best is None or dist < best):
                best, best_normal = float(dist), normal.copy()
        if best is None:
            return None
        n = best_normal / np.linalg.norm(best_normal)
        return start + best * u, n

    def contact_summary(self) -> dict:
        """Which bodies touch: hand-object (per finger and any link), hand-table, object-table."""
        m, d = self.model, self.data
        fingers = np.zeros(len(self.hand.fingers), dtype=bool)
        hand_obj = hand_table = obj_table = False
        table_force = 0.0
        f6 = np.zeros(6)
        for c in range(d.ncon):
            con = d.contact[c]
            g1, g2 = con.geom1, con.geom2
            b1, b2 = m.geom_bodyid[g1], m.geom_bodyid[g2]
            is_obj = self.object_body in (b1, b2)
            is_table = self.table_geom in (g1, g2)
            hand_b = b1 if self._hand_body_set[b1] else (b2 if self._hand_body_set[b2] else -1)
            if is_obj and hand_b >= 0:
                hand_obj = True
                fi = self._finger_of_body[hand_b]
                if fi >= 0:
                    fingers[fi] = True
            elif is_obj and is_table:
                obj_table = True
            elif is_table and hand_b >= 0:
                hand_table = True
                mujoco.mj_contactForce(m, d, c, f6)
                table_force += f6[0]
        return {
            "fingers": fingers,
            "hand_object": hand_obj,
            "hand_table": hand_table,
            "hand_table_force_n": table_force,
            "object_table": obj_table,
        }

    def hand_object_penetration_m(self) -> float:
        """The deepest penetration (m, >= 0) of any hand link into the object, from MuJoCo's
        contacts at the current state (their ``dist`` < 0), 0 without any."""
        m, d = self.model, self.data
        deepest = 0.0
        for c in range(d.ncon):
            con = d.contact[c]
            b1, b2 = m.geom_bodyid[con.geom1], m.geom_bodyid[con.geom2]
            if self.object_body in (b1, b2) and (self._hand_body_set[b1] or self._hand_body_set[b2]):
                deepest = max(deepest, -float(con.dist))
        return deepest

    # -- what a trial changes ---------------------------------------------------------------
    def set_gravity(self, on: bool) -> None:
        self.model.opt.gravity[:] = self._gravity if on else 0.0

    def set_table_contacts(self, on: bool) -> None:
        g = self.table_geom
        self.model.geom_contype[g] = self._geom_contype[g] if on else 0
        self.model.geom_conaffinity[g] = self._geom_conaffinity[g] if on else 0

    def push_object(self, force_n: np.ndarray) -> None:
        """An external force (N, world frame) at the object's centre of mass (zero to stop)."""
        self.data.xfrc_applied[self.object_body, :3] = force_n
        self.data.xfrc_applied[self.object_body, 3:] = 0.0

    _STATE = int(mujoco.mjtState.mjSTATE_INTEGRATION) | int(mujoco.mjtState.mjSTATE_WARMSTART)

    def get_state(self) -> np.ndarray:
        """Everything the integration needs (and the solver's warm start), for :meth:`set_state`."""
        st = np.empty(mujoco.mj_stateSize(self.model, self._STATE))
        mujoco.mj_getState(self.model, self.data, st, self._STATE)
        return st

    def set_state(self, st: np.ndarray) -> None:
        mujoco.mj_setState(self.model, self.data, st, self._STATE)
        mujoco.mj_forward(self.model, self.data)


def _quat_to_unit(q: np.ndarray) -> np.ndarray:
    return q / np.linalg.norm(q)

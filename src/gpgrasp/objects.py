"""Objects to grasp: built-in shapes in metres, and meshes loaded from OBJ/STL/PLY files.

Every built-in object stands upright in its own frame: z up, the base centred on the origin and
resting on the plane z = 0, so it can be placed on a table as it is. A mesh loaded from a file keeps
its own frame and units (gpgrasp assumes metres).

>>> from gpgrasp.objects import load_object
>>> obj = load_object("jug")
>>> obj.mesh.is_watertight
True
"""

from __future__ import annotations

import hashlib
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

__all__ = [
    "BUILTIN_OBJECTS",
    "GraspObject",
    "load_mesh",
    "load_object",
    "make_box",
    "make_cylinder",
    "make_jug",
    "make_sphere",
    "make_spray_bottle",
]

MESH_SUFFIXES = (".obj", ".stl", ".ply", ".off", ".glb", ".gltf")
# a mesh file is read in metres: an object to grasp spans between these (a mesh in millimetres or
# one of a building is a wrong unit or a wrong file, said so before any work)
MIN_EXTENT_M, MAX_EXTENT_M = 1e-3, 5.0
FLAT_RATIO = 1e-6  # thinnest extent / largest below this: a flat (or collinear) mesh, no volume


@dataclass(frozen=True)
class GraspObject:
    """A named object: its true surface mesh (metres) and what is known of its physics.

    ``mass_kg`` is ``None`` where nothing is known; the simulator then uses a stated density.
    """

    name: str
    mesh: trimesh.Trimesh = field(repr=False)
    mass_kg: float | None = None
    friction: float | None = None
    source: str = "builtin"

    @property
    def mesh_hash(self) -> str:
        """SHA-256 of the vertex and face arrays (used to cache derived data)."""
        h = hashlib.sha256()
        h.update(np.ascontiguousarray(self.mesh.vertices, dtype=np.float64).tobytes())
        h.update(np.ascontiguousarray(self.mesh.faces, dtype=np.int64).tobytes())
        return h.hexdigest()


def _revolve(profile_rz: np.ndarray, sections: int = 64) -> trimesh.Trimesh:
    """Revolve a closed (r, z) profile about the z axis; the profile starts and ends on the axis."""
    prof = np.asarray(profile_rz, dtype=np.float64)
    mesh = trimesh.creation.revolve(prof, sections=sections)
    mesh.merge_vertices()
    mesh.fix_normals()
    return mesh


def make_cylinder(radius: float = 0.035, height: float = 0.12, sections: int = 96) -> trimesh.Trimesh:
    """The paper's cylinder: 7 cm across and 12 cm tall by default."""
    mesh = trimesh.creation.cylinder(radius=radius, height=height, sections=sections)
    mesh.apply_translation([0.0, 0.0, height / 2.0])
    return mesh


def make_sphere(radius: float = 0.05, subdivisions: int = 4) -> trimesh.Trimesh:
    """A sphere resting on z = 0."""
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    mesh.apply_translation([0.0, 0.0, radius])
    return mesh


def make_box(extents=(0.06, 0.08, 0.12)) -> trimesh.Trimesh:
    """A box standing on z = 0."""
    ext = np.asarray(extents, dtype=np.float64)
    mesh = trimesh.creation.box(extents=ext)
    mesh.apply_translation([0.0, 0.0, ext[2] / 2.0])
    return mesh


def _smooth_profile(knots_rz, samples: int = 48) -> np.ndarray:
    """A smooth (r, z) outline through ``knots_rz`` (monotone cubic in z), closed on the axis."""
    from scipy.interpolate import PchipInterpolator

    knots = np.asarray(knots_rz, dtype=np.float64)
    z = np.linspace(knots[0, 1], knots[-1, 1], samples)
    r = PchipInterpolator(knots[:, 1], knots[:, 0])(z)
    outline = np.column_stack([r, z])
    return np.vstack([[0.0, knots[0, 1]], outline, [0.0, knots[-1, 1]]])


def make_spray_bottle() -> trimesh.Trimesh:
    """A spray bottle: round body, shoulder, neck and a wider spray head (about 22 cm tall)."""
    body = _smooth_profile(
        [
            [0.033, 0.000],
            [0.035, 0.010],
            [0.035, 0.120],
            [0.031, 0.140],
            [0.016, 0.160],
            [0.013, 0.170],
            [0.013, 0.180],
        ]
    )
    head = np.array(
        [
            [0.019, 0.180],
            [0.020, 0.190],
            [0.020, 0.208],
            [0.016, 0.218],
            [0.0, 0.220],
        ]
    )
    profile = np.vstack([body[:-1], head])
    return _revolve(profile)


def make_jug() -> trimesh.Trimesh:
    """A jug: a bellied body with a neck and a loop handle on +x (watertight, about 20 cm tall)."""
    body = _revolve(
        _smooth_profile(
            [
                [0.045, 0.000],
                [0.050, 0.010],
                [0.055, 0.060],
                [0.052, 0.110],
                [0.035, 0.150],
                [0.024, 0.175],
                [0.027, 0.195],
            ]
        )
    )
    # handle: the outer part of a torus in the xz-plane, its cut ends buried in the body
    handle = trimesh.creation.torus(
        major_radius=0.042, minor_radius=0.008, major_sections=64, minor_sections=24
    )
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    handle.apply_translation([0.040, 0.0, 0.095])
    keep = trimesh.creation.box(bounds=[[0.045, -0.02, 0.0], [0.2, 0.02, 0.2]])
    handle = trimesh.boolean.intersection([handle, keep], engine="manifold")
    jug = trimesh.boolean.union([body, handle], engine="manifold")
    jug.merge_vertices()
    jug.fix_normals()
    return jug


_BUILDERS = {
    "cylinder": (make_cylinder, 0.25),
    "spray_bottle": (make_spray_bottle, 0.30),
    "jug": (make_jug, 0.35),
    "sphere": (make_sphere, 0.20),
    "box": (make_box, 0.25),
}

BUILTIN_OBJECTS: tuple[str, ...] = tuple(_BUILDERS)

_MESH_CACHE: dict[str, trimesh.Trimesh] = {}


def load_mesh(path: str | os.PathLike) -> trimesh.Trimesh:
    """Load a triangle mesh from OBJ/STL/PLY (and other formats trimesh reads), in its own frame.

    Vertices duplicated along texture or normal seams are merged, so scanned meshes such as the YCB
    models come out watertight. A missing file, an unreadable one, a file without triangles, with
    non-finite vertices or faces that index missing ones, a flat mesh (no volume) or one whose
    size is not that of a graspable object in metres (``MIN_EXTENT_M`` to ``MAX_EXTENT_M``) is a
    ``ValueError`` naming the path.
    """
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"mesh file {p} does not exist")
    try:
        loaded = trimesh.load(str(p), force="mesh", process=False)
    except Exception as exc:  # trimesh raises many kinds of errors on bad files
        raise ValueError(f"mesh file {p} cannot be read: {exc}") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise ValueError(f"mesh file {p} holds no triangles")
    if not np.isfinite(loaded.vertices).all():
        raise ValueError(f"mesh file {p} has non-finite vertex coordinates")
    loaded.merge_vertices(merge_tex=True, merge_norm=True)
    loaded.remove_unreferenced_vertices()
    _check_geometry(p, loaded)
    if loaded.is_watertight:
        loaded.fix_normals()
    return loaded


def _check_geometry(p: Path, mesh: trimesh.Trimesh) -> None:
    """Raise unless ``mesh`` has a volume's extent (not flat, not a point) in a graspable size."""
    V = np.asarray(mesh.vertices, dtype=np.float64)
    F = np.asarray(mesh.faces)
    if F.min() < 0 or F.max() >= len(V):
        raise ValueError(f"mesh file {p} has faces that index missing vertices")
    extent = float(np.ptp(V, axis=0).max()) if len(V) else 0.0
    if not extent > 0 or float(mesh.area) <= 0:
        raise ValueError(f"mesh file {p} has only degenerate triangles (no area)")
    if not MIN_EXTENT_M <= extent <= MAX_EXTENT_M:
        raise ValueError(
            f"mesh file {p} spans {extent:.3g} m; gpgrasp reads meshes in metres and grasps objects of "
            f"{MIN_EXTENT_M:g} to {MAX_EXTENT_M:g} m (is the file in other units? scale it first)"
        )
    thickness = np.linalg.svd(V - V.mean(axis=0), compute_uv=False)
    if len(thickness) < 3 or thickness[2] <= FLAT_RATIO * thickness[0]:
        raise ValueError(
            f"mesh file {p} is flat: all its vertices lie in one plane, an object needs a volume"
        )


def _ycb_mass(mesh_path: Path) -> tuple[float | None, float | None]:
    """Mass and lateral friction from a YCB-style ``model.urdf`` beside the mesh, if present."""
    urdf = mesh_path.parent / "model.urdf"
    if not urdf.is_file():
        return None, None
    text = urdf.read_text(errors="replace")
    mass = re.search(r'<mass\s+value="([0-9.eE+-]+)"', text)
    fric = re.search(r'<lateral_friction\s+value="([0-9.eE+-]+)"', text)
    return (float(mass.group(1)) if mass else None, float(fric.group(1)) if fric else None)


def load_object(name_or_path: str | os.PathLike) -> GraspObject:
    """A built-in object by name (see ``BUILTIN_OBJECTS``) or a mesh file by path."""
    key = str(name_or_path)
    if key in _BUILDERS:
        builder, mass = _BUILDERS[key]
        if key not in _MESH_CACHE:
            _MESH_CACHE[key] = builder()
        return GraspObject(name=key, mesh=_MESH_CACHE[key].copy(), mass_kg=mass, source="builtin")
    p = Path(key)
    if p.suffix.lower() not in MESH_SUFFIXES and not p.exists():
        raise ValueError(
            f"unknown object {key!r}: not a built-in ({', '.join(BUILTIN_OBJECTS)}) "
            f"and not a mesh file ({', '.join(MESH_SUFFIXES)})"
        )
    mesh = load_mesh(p)
    mass, friction = _ycb_mass(p)
    name = p.parent.name if p.stem.startswith("textured") else p.stem
    return GraspObject(name=name, mesh=mesh, mass_kg=mass, friction=friction, source=str(p))

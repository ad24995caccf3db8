"""Triangle meshes of a hand's collision geometry, for figures, the report and animations."""

from __future__ import annotations

import mujoco
import numpy as np
import trimesh

from .._geometry import quat_to_mat

__all__ = ["geom_mesh", "hand_link_meshes"]

_G = mujoco.mjtGeom


def geom_mesh(model: mujoco.MjModel, g: int, coarse: bool = False) -> trimesh.Trimesh | None:
    """Geom ``g``'s surface in the geom's own frame, from trimesh primitives (None for planes and
    other unbounded geoms). ``coarse`` uses fewer triangles (animations)."""
    t, size = int(model.geom_type[g]), model.geom_size[g]
    if t == _G.mjGEOM_BOX:
        return trimesh.creation.box(extents=2 * size)
    if t == _G.mjGEOM_SPHERE:
        return trimesh.creation.icosphere(subdivisions=1 if coarse else 2, radius=size[0])
    if t == _G.mjGEOM_CAPSULE:
        return trimesh.creation.capsule(
            height=2 * size[1], radius=size[0], count=[8, 8] if coarse else [16, 8]
        )
    if t == _G.mjGEOM_CYLINDER:
        return trimesh.creation.cylinder(radius=size[0], height=2 * size[1], sections=16 if coarse else 24)
    if t == _G.mjGEOM_ELLIPSOID:
        m = trimesh.creation.icosphere(subdivisions=1 if coarse else 2, radius=1.0)
        m.apply_scale(size)
        return m
    if t == _G.mjGEOM_MESH:
        mid = int(model.geom_dataid[g])
        va, vn = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
        fa, fn = model.mesh_faceadr[mid], model.mesh_facenum[mid]
        V = model.mesh_vert[va : va + vn].astype(np.float64)
        F = model.mesh_face[fa : fa + fn].astype(np.int64)
        return trimesh.Trimesh(V, F, process=False)
    return None


def hand_link_meshes(
    hand, q, hand2obj: np.ndarray | None = None
) -> list[tuple[str, trimesh.Trimesh, np.ndarray]]:
    """``(body name, mesh, rgba)`` of every collision geom of ``hand`` at joints ``q`` (dof,), in the
    palm frame, or in the object frame when ``hand2obj`` (4x4) is given."""
    m = hand.model
    names, R, p = hand.body_frames(hand.check_joints(q))
    if R.shape[0] != 1:
        raise ValueError(f"hand_link_meshes takes one configuration, got {R.shape[0]}")
    frame = {n: (R[0, k], p[0, k]) for k, n in enumerate(names)}
    out = []
    for g in hand.collision_geoms:
        mesh = geom_mesh(m, int(g))
        if mesh is None:
            continue
        body = m.body(int(m.geom_bodyid[g])).name
        Rb, pb = frame[body]
        V = (mesh.vertices @ quat_to_mat(m.geom_quat[g]).T + m.geom_pos[g]) @ Rb.T + pb
        if hand2obj is not None:
            V = V @ hand2obj[:3, :3].T + hand2obj[:3, 3]
        mat = int(m.geom_matid[g])
        rgba = np.asarray(m.mat_rgba[mat] if mat >= 0 else m.geom_rgba[g], dtype=np.float64)
        out.append((body, trimesh.Trimesh(V, mesh.faces, process=False), rgba))
    return out

"""Points on a hand's collision geometry: per geom (:func:`geom_surface`) and on the posed hand.

Deterministic, about one point per ``spacing**2`` of area (cell centres of a grid on flat and
cylindrical parts, a Fibonacci lattice on spherical ones), each with its outward unit normal.
:class:`SurfaceTemplate` labels the points of a hand by link, finger and pad in the links'
frames, once per spacing; :meth:`SurfaceTemplate.pose` moves them with the links
(:meth:`gpgrasp.hands.Hand.surface_points`) into a :class:`HandSurface`.

:func:`geom_support` gives each geom's *support points*: a few points and radii whose extreme
along any direction is the geom's own (a box's corners, a capsule's axis ends with its radius, a
cylinder's rims as circumscribed polygons, a mesh's vertices), so a plane test on them is exact
where surface samples leave the gaps between them: a box's edge dips between two samples by up to
half the spacing times its tilt. :class:`SupportTemplate` holds them for a hand.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from .._geometry import quat_to_mat

__all__ = ["HandSurface", "SupportTemplate", "SurfaceTemplate", "geom_support", "geom_surface"]

#: sides of the polygon circumscribing a cylinder's rim in :func:`geom_support`
RIM_SIDES = 16

_G = mujoco.mjtGeom


def _fibonacci(n: int) -> np.ndarray:
    i = np.arange(n, dtype=np.float64) + 0.5
    polar = np.arccos(1.0 - 2.0 * i / n)
    azim = np.pi * (1.0 + 5.0**0.5) * i
    return np.column_stack([np.cos(azim) * np.sin(polar), np.sin(azim) * np.sin(polar), np.cos(polar)])


def _cells(length: float, spacing: float) -> np.ndarray:
    """Cell centres of a grid over [-length/2, length/2]."""
    k = max(1, math.ceil(length / spacing - 1e-9))
    return (np.arange(k) + 0.5) / k * length - length / 2


def _box(half: np.ndarray, spacing: float):
    pts, nrm = [], []
    for axis in range(3):
        u, v = [a for a in range(3) if a != axis]
        gu, gv = np.meshgrid(_cells(2 * half[u], spacing), _cells(2 * half[v], spacing))
        for sign in (-1.0, 1.0):
            p = np.zeros((gu.size, 3))
            p[:, u], p[:, v], p[:, axis] = gu.ravel(), gv.ravel(), sign * half[axis]
            n = np.zeros_like(p)
            n[:, axis] = sign
            pts.append(p)
            nrm.append(n)
    return np.vstack(pts), np.vstack(nrm)


def _tube(radius: float, half_len: float, spacing: float):
    k = max(6, math.ceil(2 * np.pi * radius / spacing))
    ang = (np.arange(k) + 0.5) / k * 2 * np.pi
    z = _cells(2 * half_len, spacing) if half_len > 0 else np.zeros(0)
    A, Z = np.meshgrid(ang, z)
    n = np.column_stack([np.cos(A.ravel()), np.sin(A.ravel()), np.zeros(A.size)])
    p = n * radius
    p[:, 2] = Z.ravel()
    return p, n


def _disc(radius: float, spacing: float):
    rings = max(1, math.ceil(radius / spacing - 1e-9))
    pts = []
    for i in range(rings):
        r = (i + 0.5) / rings * radius
        k = max(1, math.ceil(2 * np.pi * r / spacing))
        a = (np.arange(k) + 0.5) / k * 2 * np.pi
        pts.append(np.column_stack([r * np.cos(a), r * np.sin(a), np.zeros(k)]))
    return np.vstack(pts)


def geom_surface(model, geom: int, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Surface points (k, 3) and outward unit normals (k, 3) of ``geom``, in its frame (metres)."""
    gtype = int(model.geom_type[geom])
    size = model.geom_size[geom].astype(np.float64)
    if gtype == _G.mjGEOM_BOX:
        return _box(size, spacing)
    if gtype == _G.mjGEOM_SPHERE:
        r = size[0]
        n = _fibonacci(max(8, math.ceil(4 * np.pi * r * r / spacing**2)))
        return n * r, n
    if gtype == _G.mjGEOM_CAPSULE:
        r, h = size[0], size[1]
        tp, tn = _tube(r, h, spacing)
        s = _fibonacci(max(8, math.ceil(4 * np.pi * r * r / spacing**2)))
        top, bot = s[s[:, 2] >= 0], s[s[:, 2] < 0]
        caps_p = np.vstack([top * r + [0, 0, h], bot * r - [0, 0, h]])
        return np.vstack([tp, caps_p]), np.vstack([tn, top, bot])
    if gtype == _G.mjGEOM_CYLINDER:
        r, h = size[0], size[1]
        tp, tn = _tube(r, h, spacing)
        d = _disc(r, spacing)
        lift = np.array([0.0, 0.0, h])
        up, down = d + lift, d - lift
        nu = np.tile([0.0, 0.0, 1.0], (len(d), 1))
        return np.vstack([tp, up, down]), np.vstack([tn, nu, -nu])
    if gtype == _G.mjGEOM_ELLIPSOID:
        area = 4 * np.pi * (np.prod(size) ** (2 / 3))
        u = _fibonacci(max(8, math.ceil(area / spacing**2)))
        p = u * size
        n = u / size
        return p, n / np.linalg.norm(n, axis=1, keepdims=True)
    if gtype == _G.mjGEOM_MESH:
        mid = int(model.geom_dataid[geom])
        va, vn = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
        fa, fn = model.mesh_faceadr[mid], model.mesh_facenum[mid]
        verts = model.mesh_vert[va : va + vn].astype(np.float64)
        faces = model.mesh_face[fa : fa + fn]
        tri = verts[faces]
        cen = tri.mean(axis=1)
        nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        keep = np.linalg.norm(nrm, axis=1) > 1e-18
        cen, nrm = cen[keep], nrm[keep]
        nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
        # one point per cell of a spacing-sized voxel grid
        _, first = np.unique(np.floor(cen / spacing).astype(np.int64), axis=0, return_index=True)
        first.sort()
        return cen[first], nrm[first]
    raise ValueError(
        f"geom {model.geom(geom).name or geom} has type {_G(gtype).name}, which has no surface "
        "sampler (box, sphere, capsule, cylinder, ellipsoid and mesh do)"
    )


_CORNERS = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64)


def geom_support(model, geom: int) -> tuple[np.ndarray, np.ndarray]:
    """Support points (k, 3) in ``geom``'s frame and radii (k,) such that for every unit ``u``
    ``min over the geom of u . x >= min_i (u . p_i - r_i)``: equal for boxes, spheres, capsules
    and meshes (the extreme of a linear function over a convex set is at a vertex, or a
    sphere's centre less its radius), and within ``r (1 / cos(pi / RIM_SIDES) - 1)`` (2 % of
    the radius) for cylinders and ellipsoids, whose rims or bounding boxes are taken
    circumscribed: never an underestimate of the clearance."""
    gtype = int(model.geom_type[geom])
    size = model.geom_size[geom].astype(np.float64)
    if gtype == _G.mjGEOM_BOX:
        return _CORNERS * size, np.zeros(8)
    if gtype == _G.mjGEOM_SPHERE:
        return np.zeros((1, 3)), np.array([size[0]])
    if gtype == _G.mjGEOM_CAPSULE:
        return np.array([[0.0, 0.0, -size[1]], [0.0, 0.0, size[1]]]), np.full(2, size[0])
    if gtype == _G.mjGEOM_CYLINDER:
        a = 2.0 * np.pi * np.arange(RIM_SIDES) / RIM_SIDES
        rim = size[0] / math.cos(math.pi / RIM_SIDES) * np.column_stack([np.cos(a), np.sin(a)])
        pts = [np.column_stack([rim, np.full(RIM_SIDES, z)]) for z in (-size[1], size[1])]
        return np.vstack(pts), np.zeros(2 * RIM_SIDES)
    if gtype == _G.mjGEOM_ELLIPSOID:  # its bounding box's corners
        return _CORNERS * size, np.zeros(8)
    if gtype == _G.mjGEOM_MESH:
        mid = int(model.geom_dataid[geom])
        va, vn = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
        verts = model.mesh_vert[va : va + vn].astype(np.float64)
        return verts, np.zeros(len(verts))
    raise ValueError(
        f"geom {model.geom(geom).name or geom} has type {_G(gtype).name}, which has no support "
        "points (box, sphere, capsule, cylinder, ellipsoid and mesh do)"
    )


@dataclass(frozen=True, eq=False)
class HandSurface:
    """Points on a hand's collision geometry, in the palm frame.

    ``points`` and ``normals`` (outward, unit) are (B, P, 3). Per point: ``geom`` is the model's
    geom id, ``body`` indexes ``body_names``, ``finger`` indexes ``finger_names`` (-1 for the palm
    and links that carry no fingertip), ``on_pad`` is True within ``pad_radius_m`` of a fingertip
    contact point, on the side its pad normal faces; ``on_face`` is True on the rest of a flat
    pad's face (:func:`_on_flat_pad`: its usable extent grown by one spacing and the link's rim
    within one spacing under it), which may meet the surface but not sink into it as a pad does
    (:data:`gpgrasp.ik.collision.CLEARANCE_FACE_DEPTH_M`).
    """

    points: np.ndarray
    normals: np.ndarray
    geom: np.ndarray
    body: np.ndarray
    finger: np.ndarray
    on_pad: np.ndarray
    on_face: np.ndarray
    body_names: tuple[str, ...]
    finger_names: tuple[str, ...]


class SurfaceTemplate:
    """The points of a hand's collision geoms ``spacing`` apart, in their bodies' frames, labelled.

    ``bodies`` (model ids of the bodies that carry collision geoms), ``points`` / ``normals``
    (P, 3) in those bodies' frames, and per point ``geom``, ``body`` (index into ``bodies``),
    ``finger``, ``on_pad`` and ``on_face`` (see :class:`HandSurface`).
    """

    def __init__(self, hand, kin, spacing: float):
        m = hand.model
        bodies = sorted({int(m.geom_bodyid[g]) for g in hand.collision_geoms})

        def chain(b: int) -> set[int]:  # b and its ancestors below the palm
            out = set()
            while b != kin.palm_body and b > 0:
                out.add(b)
                b = int(m.body_parentid[b])
            return out

        # a link belongs to a finger if it carries that finger's tip body or hangs below it;
        # links shared by several fingers (and the palm) belong to none
        owner = {}
        for b in bodies:
            hits = [
                fi
                for fi, f in enumerate(hand.fingers)
                if b in chain(kin.finger_body[f]) or kin.finger_body[f] in chain(b)
            ]
            owner[b] = hits[0] if len(hits) == 1 else -1
        pts, nrm, gidx, bidx, fidx, pad, face = [], [], [], [], [], [], []
        for g in hand.collision_geoms:
            p, nv = geom_surface(m, int(g), spacing)
            Rg = quat_to_mat(m.geom_quat[g])
            p = p @ Rg.T + m.geom_pos[g]
            nv = nv @ Rg.T
            b = int(m.geom_bodyid[g])
            fi = owner[b]
            on = np.zeros(len(p), dtype=bool)
            on_face = np.zeros(len(p), dtype=bool)
            if fi >= 0 and b == kin.finger_body[hand.fingers[fi]]:
                f = hand.spec.fingers[fi]
                near = np.linalg.norm(p - kin.finger_tip[f.name], axis=1) <= f.pad_radius_m
                on = near & (nv @ kin.finger_normal[f.name] > 0.5)
                if f.pad_shape == "flat":
                    on_face = _on_flat_pad(p, f, kin.finger_normal[f.name], spacing) & ~on
            pts.append(p)
            nrm.append(nv)
            gidx.append(np.full(len(p), int(g)))
            bidx.append(np.full(len(p), bodies.index(b)))
            fidx.append(np.full(len(p), fi))
            pad.append(on)
            face.append(on_face)
        self.bodies = bodies
        self.points, self.normals = np.vstack(pts), np.vstack(nrm)
        self.geom, self.body = np.concatenate(gidx), np.concatenate(bidx)
        self.finger, self.on_pad = np.concatenate(fidx), np.concatenate(pad)
        self.on_face = np.concatenate(face)
        self.body_names = tuple(m.body(b).name for b in bodies)
        self.finger_names = tuple(hand.fingers)

    def pose(self, R: np.ndarray, p: np.ndarray) -> HandSurface:
        """The points moved by the frames ``R`` (B, k, 3, 3), ``p`` (B, k, 3) of :attr:`bodies`."""
        bidx = self.body
        return HandSurface(
            _moved(self.points, bidx, R, p),
            _moved(self.normals, bidx, R, None),
            self.geom.copy(),
            bidx.copy(),
            self.finger.copy(),
            self.on_pad.copy(),
            self.on_face.copy(),
            self.body_names,
            self.finger_names,
        )


class SupportTemplate:
    """The support points of a hand's collision geoms (:func:`geom_support`) in their bodies'
    frames: ``bodies`` (model ids), ``points`` (P, 3), ``radii`` (P,) and ``body`` (P,) indexing
    ``bodies``; :meth:`pose` moves them into the palm frame."""

    def __init__(self, hand):
        m = hand.model
        self.bodies = sorted({int(m.geom_bodyid[g]) for g in hand.collision_geoms})
        pts, rad, bidx = [], [], []
        for g in hand.collision_geoms:
            p, r = geom_support(m, int(g))
            pts.append(p @ quat_to_mat(m.geom_quat[g]).T + m.geom_pos[g])
            rad.append(r)
            bidx.append(np.full(len(p), self.bodies.index(int(m.geom_bodyid[g]))))
        self.points, self.radii = np.vstack(pts), np.concatenate(rad)
        self.body = np.concatenate(bidx)

    def pose(self, R: np.ndarray, p: np.ndarray) -> np.ndarray:
        """The points (B, P, 3) moved by the frames ``R`` (B, k, 3, 3), ``p`` (B, k, 3) of :attr:`bodies`."""
        return _moved(self.points, self.body, R, p)


def _moved(local: np.ndarray, body: np.ndarray, R: np.ndarray, p: np.ndarray | None) -> np.ndarray:
    """Rows of ``local`` (P, 3), each in the frame of body ``body[i]``, moved by those frames
    ``R`` (B, k, 3, 3) and ``p`` (B, k, 3) into (B, P, 3); ``p`` None rotates only (directions)."""
    out = np.empty((R.shape[0], len(local), 3))
    for k in range(R.shape[1]):
        sel = body == k
        out[:, sel] = np.einsum("bij,pj->bpi", R[:, k], local[sel])
        if p is not None:
            out[:, sel] += p[:, k, None, :]
    return out


def _on_flat_pad(p: np.ndarray, f, normal: np.ndarray, spacing: float) -> np.ndarray:
    """Whether the points ``p`` (body frame) lie on a flat pad's face: its usable extent
    (``pad_extent_m``) grown by one ``spacing``, and the link's rim within ``spacing`` under it.

    The disc of ``pad_radius_m`` about the contact point is the pad; the rest of the face (the
    Barrett's is 38 mm long, its disc 15 mm in radius) was a link that must clear the surface
    by the collision tolerance, and 15 of the 25 Barrett syntheses started on a tuning view
    (built-in objects, seed 0) failed with face points 1-4 mm inside the GP. The face may come
    as close as the pad's own distance to the surface allows
    (:data:`gpgrasp.ik.collision.CLEARANCE_FACE_DEPTH_M`); let it sink as a pad does (up to 1 cm)
    and the finger meets the surface with the face's far end, centimetres from the planned
    contact. Tuning set (built-in objects, seeds 0 and 1): realizable 34 of 62 started syntheses
    before, 38 of 60 with the face to 2 mm, 46 of 67 with it sinking as a pad; on the evaluation
    the last lifted 41.2 % of the trials against 55.4 % before and 50.8 % to 2 mm (see the
    README). For the Barrett the region is the face and the top 4 mm of the link's sides, what
    its touch sensor's site covers.
    """
    a = np.asarray(f.pad_axis, dtype=np.float64)
    side = np.cross(normal, a)
    d = p - np.asarray(f.tip_m, dtype=np.float64)
    u, v, h = d @ a, d @ side, d @ normal
    e = f.pad_extent_m
    return (
        (u >= e[0] - spacing)
        & (u <= e[1] + spacing)
        & (v >= e[2] - spacing)
        & (v <= e[3] + spacing)
        & (h >= -spacing)
    )

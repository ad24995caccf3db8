"""Point clouds of an object: uniform surface samples and partial views from a virtual depth camera.

The camera follows the OpenCV convention: in the camera frame x points right, y down and z along
the optical axis. Its pose is ``cam2world`` (4x4), built from azimuth / elevation / distance around a
target by :func:`look_at_pose`, or given directly. Depth images are ray-cast with trimesh (Embree when
present); normals come from the hit triangle. Raw clouds without normals get PCA normals on k
nearest neighbours (:func:`estimate_normals`).
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import trimesh

from ._validation import (
    as_points,
    as_transform,
    as_unit_vectors,
    check_int,
    check_nonnegative,
    check_positive,
)

__all__ = [
    "CameraIntrinsics",
    "DepthImage",
    "NoiseEstimate",
    "PointCloud",
    "estimate_noise",
    "estimate_normals",
    "full_view",
    "load_cloud",
    "look_at_pose",
    "partial_view",
    "render_depth",
    "sample_surface",
    "save_cloud",
    "visible_mask",
]


@dataclass(frozen=True)
class PointCloud:
    """Points (n, 3) in metres, outward unit normals (n, 3) or ``None``, and the camera centres
    (v, 3) that saw them (empty for samples taken from the whole surface)."""

    points: np.ndarray
    normals: np.ndarray | None = None
    viewpoints: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    def __post_init__(self):
        pts = as_points("points", self.points, min_count=0)
        object.__setattr__(self, "points", pts)
        if self.normals is not None:
            nrm = as_unit_vectors("normals", self.normals) if len(self.normals) else np.zeros((0, 3))
            if len(nrm) != len(pts):
                raise ValueError(f"points and normals differ in length: {len(pts)} and {len(nrm)}")
            object.__setattr__(self, "normals", nrm)
        vp = np.asarray(self.viewpoints, dtype=np.float64).reshape(-1, 3)
        object.__setattr__(self, "viewpoints", vp)

    def __len__(self) -> int:
        return len(self.points)

    def subsample(self, n: int, rng: np.random.Generator) -> PointCloud:
        """A uniform random subset of at most ``n`` points (all of them if there are fewer)."""
        n = check_int("n", n, minimum=1)
        if len(self) <= n:
            return self
        idx = np.sort(rng.choice(len(self), size=n, replace=False))
        return replace(
            self,
            points=self.points[idx],
            normals=None if self.normals is None else self.normals[idx],
        )


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics in pixels. The default is a 640x480 camera with a 58 degree horizontal
    field of view (a Kinect-like depth sensor)."""

    width: int = 640
    height: int = 480
    fx: float = 577.3
    fy: float = 577.3
    cx: float | None = None
    cy: float | None = None

    def __post_init__(self):
        check_int("width", self.width, minimum=1)
        check_int("height", self.height, minimum=1)
        check_positive("fx", self.fx)
        check_positive("fy", self.fy)
        if self.cx is None:
            object.__setattr__(self, "cx", (self.width - 1) / 2.0)
        if self.cy is None:
            object.__setattr__(self, "cy", (self.height - 1) / 2.0)

    @classmethod
    def from_fov(cls, width: int = 640, height: int = 480, hfov_deg: float = 58.0) -> CameraIntrinsics:
        """Square pixels with the given horizontal field of view."""
        f = (width / 2.0) / np.tan(np.radians(check_positive("hfov_deg", hfov_deg)) / 2.0)
        return cls(width=width, height=height, fx=f, fy=f)

    def pixel_rays(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Unit ray directions in the camera frame through pixel centres (u, v)."""
        d = np.column_stack([(u - self.cx) / self.fx, (v - self.cy) / self.fy, np.ones(len(u))])
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    def project(self, pts_cam: np.ndarray) -> np.ndarray:
        """Pixel coordinates (n, 2) of camera-frame points (z > 0)."""
        z = pts_cam[:, 2]
        return np.column_stack([self.fx * pts_cam[:, 0] / z + self.cx, self.fy * pts_cam[:, 1] / z + self.cy])


def look_at_pose(
    target,
    azimuth_deg: float = 30.0,
    elevation_deg: float = 20.0,
    distance: float = 0.6,
) -> np.ndarray:
    """``cam2world`` for a camera on a sphere around ``target`` looking at it, z of the world up.

    Azimuth turns about the world z axis from +x; elevation lifts the camera above the xy-plane.
    """
    t = np.asarray(target, dtype=np.float64).reshape(3)
    distance = check_positive("distance", distance)
    az, el = np.radians(float(azimuth_deg)), np.radians(float(elevation_deg))
    if abs(abs(el) - np.pi / 2) < 1e-6:
        raise ValueError("elevation of +-90 degrees leaves the camera's roll undefined")
    eye = t + distance * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    z = (t - eye) / np.linalg.norm(t - eye)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


@dataclass(frozen=True)
class DepthImage:
    """A rendered view: depth (H, W) in metres (NaN where nothing is hit), the hit points and
    their normals in the world frame, and the pose they were taken from."""

    depth: np.ndarray
    points: np.ndarray
    normals: np.ndarray
    cam2world: np.ndarray
    intrinsics: CameraIntrinsics

    @property
    def camera_position(self) -> np.ndarray:
        return self.cam2world[:3, 3].copy()


def _intersector(mesh: trimesh.Trimesh):
    try:
        from trimesh.ray.ray_pyembree import RayMeshIntersector

        return RayMeshIntersector(mesh)
    except Exception:  # Embree missing: trimesh's pure-Python intersector (slower, same result)
        from trimesh.ray.ray_triangle import RayMeshIntersector

        return RayMeshIntersector(mesh)


def render_depth(
    mesh: trimesh.Trimesh,
    cam2world,
    intrinsics: CameraIntrinsics | None = None,
    *,
    noise: float = 0.0,
    rng: np.random.Generator | None = None,
) -> DepthImage:
    """Ray-cast a depth image of ``mesh`` seen from ``cam2world``.

    ``noise`` is the standard deviation (metres) of Gaussian depth noise, applied along each ray;
    it needs ``rng``. Only pixels inside the projection of the mesh's bounding box are cast.
    """
    K = intrinsics or CameraIntrinsics()
    T = as_transform("cam2world", cam2world)
    noise = check_nonnegative("noise", noise)
    if noise > 0 and rng is None:
        raise ValueError("depth noise needs a numpy.random.Generator (rng)")
    world2cam = np.linalg.inv(T)
    corners = trimesh.bounds.corners(mesh.bounds)
    cc = corners @ world2cam[:3, :3].T + world2cam[:3, 3]
    depth = np.full((K.height, K.width), np.nan)
    if (cc[:, 2] <= 1e-6).any():
        raise ValueError("the camera is inside or beside the object's bounding box; move it back")
    uv = K.project(cc)
    u0, v0 = np.clip(np.floor(uv.min(0)).astype(int), 0, [K.width - 1, K.height - 1])
    u1, v1 = np.clip(np.ceil(uv.max(0)).astype(int), 0, [K.width - 1, K.height - 1])
    uu, vv = np.meshgrid(np.arange(u0, u1 + 1), np.arange(v0, v1 + 1))
    uu, vv = uu.ravel(), vv.ravel()
    dirs_cam = K.pixel_rays(uu.astype(float), vv.astype(float))
    dirs = dirs_cam @ T[:3, :3].T
    origins = np.broadcast_to(T[:3, 3], dirs.shape).copy()
    locs, ray_idx, tri_idx = _intersector(mesh).intersects_location(origins, dirs, multiple_hits=False)
    rng_dist = np.linalg.norm(locs - T[:3, 3], axis=1)
    z = rng_dist * dirs_cam[ray_idx, 2]  # depth along the optical axis
    if noise > 0:
        z = z + rng.normal(0.0, noise, size=z.shape)
        locs = T[:3, 3] + dirs[ray_idx] * (z / dirs_cam[ray_idx, 2])[:, None]
    depth[vv[ray_idx], uu[ray_idx]] = z
    normals = mesh.face_normals[tri_idx]
    # a closed mesh shows its outside; flip any face seen from behind (open or inverted meshes)
    back = np.einsum("ij,ij->i", normals, dirs[ray_idx]) > 0
    normals = np.where(back[:, None], -normals, normals)
    order = np.argsort(ray_idx)
    return DepthImage(depth=depth, points=locs[order], normals=normals[order], cam2world=T, intrinsics=K)


def sample_surface(mesh: trimesh.Trimesh, n: int, rng: np.random.Generator) -> PointCloud:
    """``n`` points uniformly distributed over the surface (area-weighted), with face normals."""
    n = check_int("n", n, minimum=1)
    area = mesh.area_faces
    faces = rng.choice(len(area), size=n, p=area / area.sum())
    uv = rng.random((n, 2))
    flip = uv.sum(1) > 1.0
    uv[flip] = 1.0 - uv[flip]
    tri = mesh.triangles[faces]
    pts = tri[:, 0] + uv[:, :1] * (tri[:, 1] - tri[:, 0]) + uv[:, 1:] * (tri[:, 2] - tri[:, 0])
    return PointCloud(points=pts, normals=mesh.face_normals[faces])


def full_view(mesh: trimesh.Trimesh, n: int, rng: np.random.Generator) -> PointCloud:
    """The whole surface seen (the paper's laser-scanned full cloud): same as :func:`sample_surface`."""
    return sample_surface(mesh, n, rng)


def partial_view(
    mesh: trimesh.Trimesh,
    n: int,
    rng: np.random.Generator,
    *,
    poses: Sequence[np.ndarray] | None = None,
    azimuth_deg: float = 30.0,
    elevation_deg: float = 20.0,
    distance: float = 0.6,
    intrinsics: CameraIntrinsics | None = None,
    noise: float = 0.0,
) -> PointCloud:
    """What one or more depth cameras see of ``mesh``, merged and subsampled to ``n`` points.

    Without ``poses`` a single camera at azimuth / elevation / distance looks at the mesh's
    bounding-box centre. Fewer hits than ``n`` keep every hit.
    """
    n = check_int("n", n, minimum=1)
    if poses is None:
        poses = [look_at_pose(mesh.bounds.mean(0), azimuth_deg, elevation_deg, distance)]
    pts, nrm, eyes = [], [], []
    for T in poses:
        img = render_depth(mesh, T, intrinsics, noise=noise, rng=rng)
        pts.append(img.points)
        nrm.append(img.normals)
        eyes.append(img.camera_position)
    P = np.vstack(pts)
    if len(P) < 3:
        raise ValueError(f"the camera sees only {len(P)} points of the object; aim it at the object")
    cloud = PointCloud(points=P, normals=np.vstack(nrm), viewpoints=np.array(eyes))
    return cloud.subsample(n, rng)


def estimate_normals(points, k: int = 16, viewpoints=None) -> np.ndarray:
    """PCA normals on the ``k`` nearest neighbours, oriented towards the nearest viewpoint when
    ``viewpoints`` are given, else away from the cloud's centroid."""
    from scipy.spatial import cKDTree

    P = as_points("points", points, min_count=3)
    k = min(check_int("k", k, minimum=3), len(P))
    _, nbr = cKDTree(P).query(P, k=k)
    Q = P[nbr] - P[nbr].mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", Q, Q)
    _, vecs = np.linalg.eigh(cov)
    normals = vecs[:, :, 0]
    if viewpoints is not None and len(np.atleast_2d(viewpoints)):
        V = as_points("viewpoints", viewpoints)
        nearest = V[np.argmin(((P[:, None] - V[None]) ** 2).sum(-1), axis=1)]
        towards = nearest - P
    else:
        towards = P - P.mean(axis=0)
    flip = np.einsum("ij,ij->i", normals, towards) < 0
    normals[flip] *= -1.0
    return normals


@dataclass(frozen=True)
class NoiseEstimate:
    """How noisy a cloud is, from quadric fits on each point's ``k`` nearest neighbours.

    ``noise_m`` is the robust (median) RMS residual of those fits, corrected for the 6 degrees of
    freedom a quadric takes: the noise *normal to the surface* in metres (depth noise along rays
    shows as its normal component, about 0.8 of it on a cylinder's seen half). Where the noise
    nears the point spacing it reads low (the nearest neighbours are then picked partly by the
    noise): 4 mm on a plane of 3.7 mm spacing reads 2.8 mm. ``radius_m`` is the median
    neighbourhood radius, and ``normal_error_deg`` the error that noise puts in a PCA normal on
    such a neighbourhood, ``2 sqrt(2) noise / (radius sqrt(k))`` (the slope error of a
    least-squares plane through k points spread evenly over a disc).
    """

    noise_m: float
    radius_m: float
    k: int
    normal_error_deg: float

    def to_dict(self) -> dict:
        return {
            "noise_m": round(self.noise_m, 7),
            "radius_m": round(self.radius_m, 6),
            "k": self.k,
            "normal_error_deg": round(self.normal_error_deg, 3),
        }


def estimate_noise(points, k: int = 16) -> NoiseEstimate:
    """The cloud's noise normal to its surface (:class:`NoiseEstimate`).

    Each neighbourhood is put in its PCA frame and the height fitted by a quadric in the two
    tangent coordinates, so that the surface's curvature does not count as noise (a plane fit
    reads 0.47 mm on 1,000 clean points of a 5 cm sphere, the quadric 0.01 mm).
    """
    from scipy.spatial import cKDTree

    P = as_points("points", points, min_count=8)
    k = min(check_int("k", k, minimum=8), len(P))
    dist, nbr = cKDTree(P).query(P, k=k)
    Q = P[nbr] - P[nbr].mean(axis=1, keepdims=True)
    _, vecs = np.linalg.eigh(np.einsum("nki,nkj->nij", Q, Q))
    L = np.einsum("nki,nij->nkj", Q, vecs)  # (height, tangent, tangent) per neighbour
    h, a, b = L[..., 0], L[..., 1], L[..., 2]
    A = np.stack([np.ones_like(a), a, b, a * a, a * b, b * b], axis=-1)
    AtA = np.einsum("nki,nkj->nij", A, A) + 1e-30 * np.eye(6)
    coef = np.linalg.solve(AtA, np.einsum("nki,nk->ni", A, h)[..., None])[..., 0]
    resid = h - np.einsum("nki,ni->nk", A, coef)
    noise = float(np.median(np.sqrt((resid**2).sum(axis=1) / (k - 6))))
    radius = float(np.median(dist[:, -1]))
    err = np.degrees(2.0 * np.sqrt(2.0) * noise / (max(radius, 1e-12) * np.sqrt(k)))
    return NoiseEstimate(noise_m=noise, radius_m=radius, k=k, normal_error_deg=float(min(err, 90.0)))


def visible_mask(
    mesh: trimesh.Trimesh,
    points,
    cam2world_list: Sequence[np.ndarray],
    intrinsics: CameraIntrinsics | None = None,
    tol: float = 1e-3,
) -> np.ndarray:
    """Which surface ``points`` some camera sees: inside its image and first along its ray."""
    K = intrinsics or CameraIntrinsics()
    P = as_points("points", points, min_count=0)
    seen = np.zeros(len(P), dtype=bool)
    inter = _intersector(mesh)
    for T in cam2world_list:
        T = as_transform("cam2world", T)
        world2cam = np.linalg.inv(T)
        pc = P @ world2cam[:3, :3].T + world2cam[:3, 3]
        front = pc[:, 2] > 1e-6
        uv = np.full((len(P), 2), -1.0)
        uv[front] = K.project(pc[front])
        inside = front & (uv[:, 0] >= -0.5) & (uv[:, 0] <= K.width - 0.5)
        inside &= (uv[:, 1] >= -0.5) & (uv[:, 1] <= K.height - 0.5)
        idx = np.flatnonzero(inside & ~seen)
        if len(idx) == 0:
            continue
        eye = T[:3, 3]
        dirs = P[idx] - eye
        dist = np.linalg.norm(dirs, axis=1)
        dirs /= dist[:, None]
        locs, ray_idx, _ = inter.intersects_location(
            np.broadcast_to(eye, dirs.shape).copy(), dirs, multiple_hits=False
        )
        first = np.full(len(idx), np.inf)
        first[ray_idx] = np.linalg.norm(locs - eye, axis=1)
        seen[idx] = first >= dist - tol
    return seen


def load_cloud(path: str | os.PathLike) -> PointCloud:
    """Read a point cloud from PLY (with or without normals), XYZ/TXT (x y z [nx ny nz]) or NPY.

    A cloud without normals gets PCA normals (:func:`estimate_normals`). A file with fewer than
    3 points, non-finite values, zero normals, or points all equal or on one line is a
    ``ValueError`` naming the path.
    """
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"point cloud file {p} does not exist")
    suffix = p.suffix.lower()
    if suffix not in (".npy", ".xyz", ".txt", ".csv", ".pts", ".ply"):
        raise ValueError(f"point cloud file {p}: unsupported format {suffix!r} (use .ply, .xyz, .txt, .npy)")
    try:
        if suffix == ".npy":
            data = np.load(p, allow_pickle=False)
        elif suffix == ".ply":
            data = _read_ply_vertices(p)
        else:
            with warnings.catch_warnings():  # an empty file: the error below says so
                warnings.simplefilter("ignore", UserWarning)
                data = np.loadtxt(p, delimiter="," if suffix == ".csv" else None, ndmin=2)
    except Exception as exc:  # NumPy and trimesh raise many kinds of errors on bad files
        raise ValueError(f"point cloud file {p} cannot be read: {exc}") from None
    try:
        data = np.asarray(data, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"point cloud file {p} does not hold numbers: {exc}") from None
    if data.ndim != 2 or data.shape[1] not in (3, 6):
        raise ValueError(f"point cloud {p} must have 3 (x y z) or 6 (with normals) columns, got {data.shape}")
    pts = as_points(f"points in {p}", data[:, :3], min_count=3)
    spread = np.linalg.svd(pts - pts.mean(axis=0), compute_uv=False)
    if spread[0] <= 1e-9 or spread[1] <= 1e-9 * spread[0]:
        what = "all its points are the same" if spread[0] <= 1e-9 else "its points lie on one line"
        raise ValueError(f"point cloud {p} has no surface to fit: {what}")
    if data.shape[1] == 6:
        normals = as_unit_vectors(f"normals in {p}", data[:, 3:6])
    else:
        normals = estimate_normals(pts)
    return PointCloud(points=pts, normals=normals)


def _read_ply_vertices(path: Path) -> np.ndarray:
    loaded = trimesh.load(str(path), process=False)
    verts = np.asarray(loaded.vertices, dtype=np.float64)
    raw = getattr(loaded, "metadata", {}).get("_ply_raw", {}) or {}
    data = raw.get("vertex", {}).get("data")
    if isinstance(data, np.ndarray) and data.dtype.names:
        data = {k: data[k] for k in data.dtype.names}
    if isinstance(data, dict) and {"nx", "ny", "nz"} <= set(data):
        return np.column_stack(
            [verts, *(np.asarray(data[k], dtype=np.float64).ravel() for k in ("nx", "ny", "nz"))]
        )
    if isinstance(loaded, trimesh.Trimesh) and len(loaded.faces):
        return np.column_stack([verts, loaded.vertex_normals])
    return verts


def save_cloud(path: str | os.PathLike, cloud: PointCloud) -> None:
    """Write ``cloud`` as ASCII PLY (with normals when it has them) or NPY, atomically."""
    from ._io import atomic_write

    p = Path(path)
    data = cloud.points if cloud.normals is None else np.hstack([cloud.points, cloud.normals])
    if p.suffix.lower() == ".npy":
        with atomic_write(p, "wb", suffix=".npy") as fh:
            np.save(fh, data)
        return
    if p.suffix.lower() != ".ply":
        raise ValueError(f"save_cloud writes .ply or .npy, not {p.suffix!r}")
    props = ["x", "y", "z"] + ([] if cloud.normals is None else ["nx", "ny", "nz"])
    header = ["ply", "format ascii 1.0", f"element vertex {len(data)}"]
    header += [f"property double {q}" for q in props] + ["end_header"]
    with atomic_write(p, "w") as fh:
        fh.write("\n".join(header) + "\n")
        np.savetxt(fh, data, fmt="%.9g")

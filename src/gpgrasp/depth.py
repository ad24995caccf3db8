"""Depth images in: read them, back-project them, remove the table, keep the object, fuse views.

A depth image is a 16-bit PNG in depth units (``depth_scale`` metres per unit, 0.001 for the
millimetres most sensors write) or a ``.npy`` (float: metres; integer: depth units). A pixel of
depth 0, NaN or +inf has no reading. Depth is along the optical axis of a pinhole camera with
OpenCV axes (x right, y down, z forward), so pixel (u, v) of depth z is the camera-frame point
``((u - cx) z / fx, (v - cy) z / fy, z)``, and ``cam2world`` (4x4) takes it to the world frame.

:func:`cloud_from_depth` turns one or more such views into an object's cloud: the pixels of the
optional mask, back-projected and fused in the world frame; the table plane found by a seeded
RANSAC and removed with everything beyond it (:func:`find_table`); the largest DBSCAN cluster
kept (:func:`largest_cluster`); a seeded subsample of ``n`` points with PCA normals oriented
toward the camera that saw each point.

File formats: intrinsics JSON ``{"fx", "fy", "cx", "cy", "width", "height"}`` (pixels); a pose
JSON holds one 4x4 ``cam2world`` (a list of 4 rows, or ``{"cam2world": ...}``) or a list of them,
one per image. :func:`save_intrinsics`, :func:`save_pose` and :func:`save_depth_png` write them.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._validation import as_points, as_transform, check_choice, check_int, check_positive
from .sensing import CameraIntrinsics, PointCloud, estimate_normals

__all__ = [
    "DEPTH_SUFFIXES",
    "INTRINSICS_KEYS",
    "DepthCloud",
    "DepthOptions",
    "DepthView",
    "TablePlane",
    "backproject",
    "cloud_from_depth",
    "find_table",
    "largest_cluster",
    "load_depth",
    "load_depth_views",
    "load_intrinsics",
    "load_mask",
    "load_poses",
    "save_depth_png",
    "save_intrinsics",
    "save_pose",
]

DEPTH_SUFFIXES = (".png", ".npy")
INTRINSICS_KEYS = ("fx", "fy", "cx", "cy", "width", "height")
UINT16_MAX = 65535


# ------------------------------------------------------------------------------------ files
def _read_json(path: Path, what: str):
    from ._io import read_json

    return read_json(path, what=what)


def load_intrinsics(path: str | os.PathLike) -> CameraIntrinsics:
    """Pinhole intrinsics from a JSON object with ``fx fy cx cy width height`` (pixels).

    A missing file, a key missing or not a number, a focal length <= 0 or a size that is not a
    positive integer is a ``ValueError`` naming the file.
    """
    p = Path(path)
    doc = _read_json(p, "intrinsics file")
    if not isinstance(doc, dict):
        raise ValueError(
            f"intrinsics file {p} must hold a JSON object with keys {', '.join(INTRINSICS_KEYS)}"
        )
    missing = [k for k in INTRINSICS_KEYS if k not in doc]
    if missing:
        raise ValueError(
            f"intrinsics file {p} lacks {', '.join(missing)} (it needs {', '.join(INTRINSICS_KEYS)})"
        )
    for k in INTRINSICS_KEYS:
        v = doc[k]
        if isinstance(v, bool) or not isinstance(v, int | float) or not np.isfinite(v):
            raise ValueError(f"intrinsics file {p}: {k} must be a finite number, got {v!r}")
    try:
        return CameraIntrinsics(
            width=doc["width"],
            height=doc["height"],
            fx=float(doc["fx"]),
            fy=float(doc["fy"]),
            cx=float(doc["cx"]),
            cy=float(doc["cy"]),
        )
    except ValueError as exc:
        raise ValueError(f"intrinsics file {p}: {exc}") from None


def save_intrinsics(path: str | os.PathLike, K: CameraIntrinsics) -> None:
    """Write ``K`` as the intrinsics JSON that :func:`load_intrinsics` reads."""
    from ._io import write_json

    write_json(path, {k: getattr(K, k) for k in INTRINSICS_KEYS})


def load_poses(path: str | os.PathLike) -> list[np.ndarray]:
    """The ``cam2world`` transforms in a pose JSON: one 4x4 (rows, or ``{"cam2world": rows}``)
    or a list of them. Anything else, or a matrix that is not a rigid transform, is a
    ``ValueError`` naming the file."""
    p = Path(path)
    doc = _read_json(p, "pose file")
    if isinstance(doc, dict):
        if "cam2world" not in doc:
            raise ValueError(f"pose file {p} must hold a 4x4 matrix, a list of them, or {{'cam2world': ...}}")
        doc = doc["cam2world"]
    try:
        a = np.asarray(doc, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"pose file {p} does not hold a 4x4 matrix of numbers") from None
    if a.shape == (4, 4):
        a = a[None]
    if a.ndim != 3 or a.shape[1:] != (4, 4) or len(a) == 0:
        raise ValueError(f"pose file {p} must hold a 4x4 matrix or a list of them, got shape {a.shape}")
    out = []
    for i, T in enumerate(a):
        try:
            out.append(as_transform("cam2world", T))
        except ValueError as exc:
            where = "" if len(a) == 1 else f" (matrix {i})"
            raise ValueError(f"pose file {p}{where}: {exc}") from None
    return out


def save_pose(path: str | os.PathLike, cam2world) -> None:
    """Write one 4x4 ``cam2world`` as the pose JSON that :func:`load_poses` reads."""
    from ._io import write_json

    write_json(path, {"cam2world": as_transform("cam2world", cam2world).tolist()})


def _read_image(p: Path, what: str) -> np.ndarray:
    if not p.is_file():
        raise ValueError(f"{what} {p} does not exist")
    suffix = p.suffix.lower()
    if suffix not in DEPTH_SUFFIXES:
        raise ValueError(f"{what} {p}: unsupported format {suffix!r} (use .png or .npy)")
    try:
        if suffix == ".npy":
            return np.load(p, allow_pickle=False)
        import imageio.v3 as iio

        return iio.imread(
            p.read_bytes(), extension=".png", plugin="pillow"
        )  # bytes: no handle left open on a bad file
    except Exception as exc:  # imageio and NumPy raise many kinds of errors on bad files
        first = (str(exc).splitlines() or [type(exc).__name__])[0]
        raise ValueError(f"{what} {p} cannot be read: {first}") from None


def load_depth(path: str | os.PathLike, depth_scale: float = 0.001) -> np.ndarray:
    """A depth image (H, W) in metres, NaN where there is no reading (0, NaN or +inf).

    A 16-bit PNG (or an integer ``.npy``) is in depth units of ``depth_scale`` metres; a float
    ``.npy`` is in metres. A colour or 8-bit PNG, a negative depth or an image without a single
    reading is a ``ValueError`` naming the file.
    """
    p = Path(path)
    depth_scale = check_positive("depth_scale", depth_scale)
    a = _read_image(p, "depth image")
    if a.ndim != 2:
        raise ValueError(f"depth image {p} must have one channel (H, W), got shape {a.shape}")
    if a.dtype.kind == "f":
        z = a.astype(np.float64)
    elif a.dtype.kind in "iu" and (p.suffix.lower() == ".npy" or a.dtype == np.uint16):
        z = a.astype(np.float64) * depth_scale
    else:
        raise ValueError(
            f"depth image {p} must be a 16-bit PNG or a .npy of numbers, got {a.dtype} "
            "(an 8-bit PNG holds no usable depth)"
        )
    bad = np.isneginf(z) | (z < 0)
    if bad.any():
        v, u = np.argwhere(bad)[0]
        raise ValueError(f"depth image {p} has a negative depth {z[v, u]!r} at pixel (u={u}, v={v})")
    z[(z == 0) | ~np.isfinite(z)] = np.nan
    if not np.isfinite(z).any():
        raise ValueError(f"depth image {p} has no reading: every pixel is 0 or NaN")
    return z


def save_depth_png(path: str | os.PathLike, depth_m, depth_scale: float = 0.001) -> None:
    """Write a depth image in metres (NaN: no reading) as a 16-bit PNG of ``depth_scale`` units."""
    import imageio.v3 as iio

    from ._io import atomic_write

    depth_scale = check_positive("depth_scale", depth_scale)
    z = np.asarray(depth_m, dtype=np.float64)
    units = np.where(np.isfinite(z), np.round(z / depth_scale), 0.0)
    if (units < 0).any() or (units > UINT16_MAX).any():
        raise ValueError(
            f"depth must be within 0 and {UINT16_MAX * depth_scale:g} m at depth_scale {depth_scale:g}"
        )
    with atomic_write(path, "wb", suffix=".png") as fh:
        iio.imwrite(fh, units.astype(np.uint16), extension=".png", plugin="pillow")


def load_mask(path: str | os.PathLike, shape: tuple[int, int]) -> np.ndarray:
    """An object mask (PNG or ``.npy``; nonzero = object) of the image size ``shape`` (H, W)."""
    p = Path(path)
    a = _read_image(p, "mask")
    if a.ndim == 3 and a.shape[2] in (3, 4):  # RGB(A): any colour channel lit
        a = a[:, :, :3].max(axis=2)
    if a.ndim != 2:
        raise ValueError(f"mask {p} must have one channel (H, W), got shape {a.shape}")
    if a.shape != tuple(shape):
        raise ValueError(
            f"mask {p} is {a.shape[1]}x{a.shape[0]} pixels, the depth image {shape[1]}x{shape[0]}"
        )
    if a.dtype.kind not in "biuf":
        raise ValueError(f"mask {p} must hold numbers, got {a.dtype}")
    m = np.nan_to_num(a.astype(np.float64)) != 0
    if not m.any():
        raise ValueError(f"mask {p} marks no pixel (all zero)")
    return m


# ------------------------------------------------------------------------------ geometry
def backproject(depth, K: CameraIntrinsics, cam2world=None, mask=None) -> tuple[np.ndarray, np.ndarray]:
    """The points (n, 3) of the valid (and masked) pixels, in the world frame (the camera frame
    without ``cam2world``), and their pixel indices (n, 2) as (v, u)."""
    z = np.asarray(depth, dtype=np.float64)
    if z.shape != (K.height, K.width):
        raise ValueError(
            f"depth image is {z.shape[1]}x{z.shape[0]} pixels, the intrinsics {K.width}x{K.height}"
        )
    ok = np.isfinite(z) & (z > 0)
    if mask is not None:
        ok &= np.asarray(mask, dtype=bool)
    v, u = np.nonzero(ok)
    zz = z[v, u]
    pts = np.column_stack([(u - K.cx) * zz / K.fx, (v - K.cy) * zz / K.fy, zz])
    if cam2world is not None:
        T = as_transform("cam2world", cam2world)
        pts = pts @ T[:3, :3].T + T[:3, 3]
    return pts, np.column_stack([v, u])


@dataclass(frozen=True)
class DepthOptions:
    """How depth views become an object's cloud (:func:`cloud_from_depth`).

    ``table``: ``auto`` finds the dominant plane by RANSAC (``ransac_iterations`` hypotheses
    scored on ``ransac_points`` points) and removes it and everything beyond it, if it is a table:
    it holds at least ``min_table_fraction`` of the points, every camera is above it and so are
    some points (a face of the object itself has the object behind it); ``none`` keeps all.
    Inliers lie within ``table_tol_m`` of the plane, widened to ``table_sigmas`` times the
    plane's own measured noise. The largest DBSCAN cluster (``cluster_eps_m``, default 4 times
    the median nearest-neighbour spacing; ``cluster_min_points``) of at most ``cluster_points``
    points is the object. Normals: PCA on ``normal_k`` neighbours.
    """

    table: str = "auto"
    table_tol_m: float = 0.004
    table_sigmas: float = 3.0
    min_table_fraction: float = 0.1
    ransac_iterations: int = 256
    ransac_points: int = 4000
    cluster: bool = True
    cluster_eps_m: float | None = None
    cluster_min_points: int = 8
    cluster_points: int = 20000
    normal_k: int = 16

    def __post_init__(self):
        check_choice("table", self.table, ("auto", "none"))
        check_positive("table_tol_m", self.table_tol_m)
        check_positive("table_sigmas", self.table_sigmas)
        if not 0 < self.min_table_fraction < 1:
            raise ValueError(f"min_table_fraction must be in (0, 1), got {self.min_table_fraction}")
        check_int("ransac_iterations", self.ransac_iterations, minimum=1)
        check_int("ransac_points", self.ransac_points, minimum=3)
        if self.cluster_eps_m is not None:
            check_positive("cluster_eps_m", self.cluster_eps_m)
        check_int("cluster_min_points", self.cluster_min_points, minimum=1)
        check_int("cluster_points", self.cluster_points, minimum=10)
        check_int("normal_k", self.normal_k, minimum=3)


@dataclass(frozen=True)
class TablePlane:
    """The table found (or why none was): unit ``normal`` toward the cameras and ``offset``
    (``normal . x = offset`` on the plane), its inlier count, tolerance and measured noise."""

    found: bool
    normal: np.ndarray = field(default_factory=lambda: np.zeros(3))
    offset: float = 0.0
    inliers: int = 0
    tol_m: float = 0.0
    noise_m: float = 0.0
    reason: str = ""

    def to_dict(self) -> dict:
        if not self.found:
            return {"found": False, "reason": self.reason}
        return {
            "found": True,
            "normal": np.round(self.normal, 6).tolist(),
            "offset_m": round(self.offset, 6),
            "inliers": self.inliers,
            "tol_m": round(self.tol_m, 6),
            "noise_m": round(self.noise_m, 7),
        }


def _plane_fit(P: np.ndarray) -> tuple[np.ndarray, float]:
    c = P.mean(axis=0)
    n = np.linalg.svd(P - c, full_matrices=False)[2][-1]
    return n, float(n @ c)


def find_table(points, eyes, rng: np.random.Generator, options: DepthOptions | None = None) -> TablePlane:
    """The table under the object: a seeded RANSAC plane, refined by least squares (see
    :class:`DepthOptions`); ``found=False`` with the reason when the best plane is no table."""
    opt = options or DepthOptions()
    P = as_points("points", points, min_count=3)
    E = as_points("camera centres", eyes)
    S = P[rng.choice(len(P), size=min(len(P), opt.ransac_points), replace=False)]
    tri = S[rng.integers(0, len(S), size=(opt.ransac_iterations, 3))]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(n, axis=1)
    good = norm > 1e-12
    if not good.any():
        return TablePlane(found=False, reason="no three points span a plane")
    n = n[good] / norm[good, None]
    d = np.einsum("ij,ij->i", n, tri[good, 0])
    counts = (np.abs(S @ n.T - d) <= opt.table_tol_m).sum(axis=0)
    best = int(np.argmax(counts))
    normal, offset, tol = n[best], float(d[best]), opt.table_tol_m
    noise = 0.0
    for _ in range(3):  # refine on the inliers, widen the tolerance to the plane's own noise
        inl = np.abs(P @ normal - offset) <= tol
        if inl.sum() < 3:
            break
        normal, offset = _plane_fit(P[inl])
        r = P[inl] @ normal - offset
        noise = float(1.4826 * np.median(np.abs(r - np.median(r))))
        tol = max(opt.table_tol_m, opt.table_sigmas * noise)
    if np.mean(E @ normal - offset) < 0:
        normal, offset = -normal, -offset
    dist = P @ normal - offset
    inliers = int((np.abs(dist) <= tol).sum())
    above = int((dist > tol).sum())
    if inliers < opt.min_table_fraction * len(P):
        why = f"the largest plane holds {inliers} of {len(P)} points, under {opt.min_table_fraction:.0%}"
        return TablePlane(found=False, reason=why)
    if (E @ normal - offset <= tol).any():
        return TablePlane(found=False, reason="the largest plane does not have every camera above it")
    if above < max(opt.cluster_min_points, 0.01 * len(P)):
        why = f"only {above} points lie above the largest plane: it is a face of the object, not a table"
        return TablePlane(found=False, reason=why)
    return TablePlane(found=True, normal=normal, offset=offset, inliers=inliers, tol_m=tol, noise_m=noise)


def largest_cluster(points, eps_m: float | None = None, min_points: int = 8) -> tuple[np.ndarray, float]:
    """Mask of the largest DBSCAN cluster of ``points`` and the ``eps`` used (default: 4 times
    the median nearest-neighbour spacing)."""
    from scipy.spatial import cKDTree
    from sklearn.cluster import DBSCAN

    P = as_points("points", points, min_count=1)
    if eps_m is None:
        if len(P) < 2:
            return np.ones(len(P), dtype=bool), 0.0
        eps_m = 4.0 * float(np.median(cKDTree(P).query(P, k=2)[0][:, 1]))
        eps_m = max(eps_m, 1e-6)
    labels = DBSCAN(eps=eps_m, min_samples=min_points).fit_predict(P)
    if (labels < 0).all():
        raise ValueError(
            f"no cluster of {min_points} points within {eps_m * 1000:.3g} mm of each other: "
            "the object's cloud is too sparse"
        )
    sizes = np.bincount(labels[labels >= 0])
    return labels == int(np.argmax(sizes)), float(eps_m)


# -------------------------------------------------------------------------------- views
@dataclass(frozen=True)
class DepthView:
    """One depth image (metres, NaN: no reading), its intrinsics, its ``cam2world`` (None: the
    camera frame is the world), an optional mask, and the files it came from (for the record)."""

    depth: np.ndarray
    intrinsics: CameraIntrinsics
    cam2world: np.ndarray | None = None
    mask: np.ndarray | None = None
    files: dict = field(default_factory=dict)

    def __post_init__(self):
        z = np.asarray(self.depth, dtype=np.float64)
        K = self.intrinsics
        if z.shape != (K.height, K.width):
            where = self.files.get("depth", "the depth image")
            kf = self.files.get("intrinsics", "the intrinsics")
            raise ValueError(
                f"depth image {where} is {z.shape[1]}x{z.shape[0]} pixels but intrinsics file {kf} says "
                f"width {K.width}, height {K.height}"
            )
        object.__setattr__(self, "depth", z)
        if self.cam2world is not None:
            object.__setattr__(self, "cam2world", as_transform("cam2world", self.cam2world))
        if self.mask is not None:
            m = np.asarray(self.mask, dtype=bool)
            if m.shape != z.shape:
                raise ValueError(
                    f"mask is {m.shape[1]}x{m.shape[0]} pixels, the depth image {z.shape[1]}x{z.shape[0]}"
                )
            object.__setattr__(self, "mask", m)

    @property
    def camera_position(self) -> np.ndarray:
        return np.zeros(3) if self.cam2world is None else self.cam2world[:3, 3].copy()


def _per_image(name: str, paths: Sequence | None, n: int, *, allow_none: bool = True) -> list:
    """``paths`` given once (for every image) or once per image."""
    paths = list(paths or [])
    if not paths:
        if not allow_none:
            raise ValueError(f"{name} is needed")
        return [None] * n
    if len(paths) == 1:
        return paths * n
    if len(paths) != n:
        raise ValueError(f"{len(paths)} {name} files for {n} depth images: give one, or one per image")
    return paths


def load_depth_views(
    depths: Sequence[str | os.PathLike],
    intrinsics: Sequence[str | os.PathLike],
    poses: Sequence[str | os.PathLike] | None = None,
    masks: Sequence[str | os.PathLike] | None = None,
    depth_scale: float = 0.001,
) -> list[DepthView]:
    """Read depth images with their intrinsics (one file, or one per image), poses (none, one
    file per image, or one file holding a list of one pose per image) and masks (one per image).

    Several images need their poses (they are fused in the world frame). Every bad file is a
    ``ValueError`` naming it; nothing is fitted before all of them are read.
    """
    depths = [Path(d) for d in depths]
    n = len(depths)
    if n == 0:
        raise ValueError("no depth image given")
    Ks = [load_intrinsics(k) for k in _per_image("--intrinsics", intrinsics, n, allow_none=False)]
    kfiles = _per_image("--intrinsics", intrinsics, n)
    pose_files = list(poses or [])
    Ts: list = [None] * n
    tfiles: list = [None] * n
    if len(pose_files) == 1 and n > 1:
        loaded = load_poses(pose_files[0])
        if len(loaded) != n:
            raise ValueError(f"pose file {pose_files[0]} holds {len(loaded)} poses for {n} depth images")
        Ts, tfiles = loaded, [str(pose_files[0])] * n
    elif pose_files:
        if len(pose_files) != n:
            raise ValueError(f"{len(pose_files)} --cam2world files for {n} depth images: give one per image")
        for i, f in enumerate(pose_files):
            loaded = load_poses(f)
            if len(loaded) != 1:
                raise ValueError(
                    f"pose file {f} holds {len(loaded)} poses; one is needed for depth image {depths[i]}"
                )
            Ts[i], tfiles[i] = loaded[0], str(f)
    elif n > 1:
        raise ValueError(f"fusing {n} depth images needs their poses: give --cam2world per image (or a list)")
    mask_files = list(masks or [])
    if mask_files and len(mask_files) != n:
        raise ValueError(f"{len(mask_files)} --mask files for {n} depth images: give one per image")
    views = []
    for i, d in enumerate(depths):
        z = load_depth(d, depth_scale)
        K = Ks[i]
        if z.shape != (K.height, K.width):
            raise ValueError(
                f"depth image {d} is {z.shape[1]}x{z.shape[0]} pixels but intrinsics file {kfiles[i]} says "
                f"width {K.width}, height {K.height}"
            )
        m = load_mask(mask_files[i], z.shape) if mask_files else None
        if m is not None and not (m & np.isfinite(z)).any():
            raise ValueError(f"mask {mask_files[i]} marks no pixel with a depth reading in {d}")
        files = {"depth": str(d), "intrinsics": str(kfiles[i])}
        if tfiles[i] is not None:
            files["cam2world"] = tfiles[i]
        if m is not None:
            files["mask"] = str(mask_files[i])
        views.append(DepthView(depth=z, intrinsics=K, cam2world=Ts[i], mask=m, files=files))
    return views


@dataclass(frozen=True)
class DepthCloud:
    """The object's cloud from depth views, and what was done to get it (``record()``)."""

    cloud: PointCloud
    table: TablePlane
    counts: dict
    frame: str
    cluster_eps_m: float | None

    def record(self) -> dict:
        return {
            "frame": self.frame,
            "table": self.table.to_dict(),
            "counts": dict(self.counts),
            "cluster_eps_m": None if self.cluster_eps_m is None else round(self.cluster_eps_m, 6),
        }


def cloud_from_depth(
    views: Sequence[DepthView], n: int, rng: np.random.Generator, options: DepthOptions | None = None
) -> DepthCloud:
    """The object's cloud of at most ``n`` points from ``views`` (see the module docstring)."""
    opt = options or DepthOptions()
    n = check_int("n", n, minimum=3)
    if not views:
        raise ValueError("no depth view given")
    if len(views) > 1 and any(v.cam2world is None for v in views):
        raise ValueError(f"fusing {len(views)} depth views needs the cam2world of each")
    pts, owner = [], []
    for i, v in enumerate(views):
        P, _ = backproject(v.depth, v.intrinsics, v.cam2world, v.mask)
        pts.append(P)
        owner.append(np.full(len(P), i))
    P, owner = np.vstack(pts), np.concatenate(owner)
    eyes = np.array([v.camera_position for v in views])
    counts = {"pixels": len(P)}
    if len(P) < 3:
        raise ValueError(f"the depth views hold only {len(P)} readings (inside the masks)")
    table = TablePlane(found=False, reason="--table none")
    if opt.table == "auto":
        table = find_table(P, eyes, rng, opt)
        if table.found:
            keep = P @ table.normal - table.offset > table.tol_m
            P, owner = P[keep], owner[keep]
    counts["after_table"] = len(P)
    if len(P) < 3:
        raise ValueError("nothing is left above the table: is the object in view (and in the mask)?")
    eps = None
    if opt.cluster:
        if len(P) > opt.cluster_points:
            idx = np.sort(rng.choice(len(P), size=opt.cluster_points, replace=False))
            P, owner = P[idx], owner[idx]
        inside, eps = largest_cluster(P, opt.cluster_eps_m, opt.cluster_min_points)
        P, owner = P[inside], owner[inside]
    counts["object"] = len(P)
    if len(P) < 3:
        raise ValueError(f"the object's cluster has only {len(P)} points")
    if len(P) > n:
        idx = np.sort(rng.choice(len(P), size=n, replace=False))
        P, owner = P[idx], owner[idx]
    normals = estimate_normals(P, k=opt.normal_k)
    flip = np.einsum("ij,ij->i", normals, eyes[owner] - P) < 0  # toward the camera that saw it
    normals[flip] *= -1.0
    frame = "camera" if views[0].cam2world is None else "world"
    cloud = PointCloud(points=P, normals=normals, viewpoints=eyes)
    return DepthCloud(cloud=cloud, table=table, counts=counts, frame=frame, cluster_eps_m=eps)

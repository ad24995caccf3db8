"""From an object to a fitted shape model: view it, filter the cloud, fit the GPIS, judge it.

This is the shape stage as one call, used by the ``gpgrasp model`` command, the demo and the
benchmarks. Judging needs the true mesh: the figures of the issue and of Table 3 are

* ``surface_error_mm``: mean first-order distance |f_d| / ||f_w|| (converted to mm) from true
  surface points not used in training to the GP surface;
* ``normal_error_deg``: mean angle between f_w and the true normal there;
* ``surface_error_seen_mm``: the same on the true surface points the camera sees (all of them for
  a full view);
* ``var_seen`` / ``var_unseen``: mean f_cov at true surface points that the camera sees / does not
  see (equal for a full view).

Noise: with ``noise_m="auto"`` the cloud's noise is estimated (:func:`~gpgrasp.sensing.estimate_noise`)
or, with a number, taken as given; it raises the GP's sigma to the noise in normalized units and
widens the filter's tolerances to 3 times it (:meth:`~gpgrasp.shape.selection.Tolerances.for_noise`).
``noise_m=None`` keeps the paper's fixed sigma and tolerances (the library's default; the CLI
uses ``auto``).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import trimesh

from .._validation import check_choice, check_int, check_nonnegative
from ..sensing import (
    CameraIntrinsics,
    PointCloud,
    estimate_noise,
    estimate_normals,
    look_at_pose,
    partial_view,
    sample_surface,
    visible_mask,
)
from .gpis import GPIS
from .selection import FilterResult, Tolerances

__all__ = [
    "CLOUD_SUFFIXES",
    "ModelResult",
    "ViewSpec",
    "evaluate_model",
    "fit_cloud",
    "is_cloud_file",
    "model_depth",
    "model_from_mesh",
    "model_meta",
    "model_source",
    "noise_settings",
    "view_cloud",
]

CLOUD_SUFFIXES = (".xyz", ".txt", ".npy", ".csv", ".pts")


@dataclass(frozen=True)
class ViewSpec:
    """How the object is seen: ``full`` (uniform samples of the whole surface) or ``partial``
    (one depth camera at azimuth / elevation / distance, or the explicit ``poses``).

    ``noise`` is the simulated sensor's Gaussian noise (metres, along rays for a partial view);
    ``normals`` says where the cloud's normals come from: ``true`` (the mesh's) or ``pca`` (PCA on
    16 nearest neighbours, oriented toward the camera, as a real depth sensor's cloud gets them).
    """

    view: str = "partial"
    azimuth_deg: float = 30.0
    elevation_deg: float = 20.0
    distance: float = 0.6
    noise: float = 0.0
    poses: tuple = ()
    intrinsics: CameraIntrinsics = field(default_factory=CameraIntrinsics)
    normals: str = "true"

    def __post_init__(self):
        check_choice("view", self.view, ("full", "partial"))
        check_nonnegative("noise", self.noise)
        check_choice("normals", self.normals, ("true", "pca"))

    def camera_poses(self, mesh: trimesh.Trimesh) -> list[np.ndarray]:
        if self.view == "full":
            return []
        if self.poses:
            return [np.asarray(T, dtype=np.float64) for T in self.poses]
        return [look_at_pose(mesh.bounds.mean(0), self.azimuth_deg, self.elevation_deg, self.distance)]


def view_cloud(mesh: trimesh.Trimesh, view: ViewSpec, n: int, rng: np.random.Generator) -> PointCloud:
    """The raw cloud of ``n`` points that ``view`` gives of ``mesh``."""
    if view.view == "full":
        cloud = sample_surface(mesh, n, rng)
        if view.noise > 0:
            pts = cloud.points + rng.normal(0.0, view.noise, cloud.points.shape)
            cloud = PointCloud(points=pts, normals=cloud.normals)
    else:
        cloud = partial_view(
            mesh, n, rng, poses=view.camera_poses(mesh), intrinsics=view.intrinsics, noise=view.noise
        )
    if view.normals == "pca":
        eyes = cloud.viewpoints if len(cloud.viewpoints) else None
        cloud = PointCloud(cloud.points, estimate_normals(cloud.points, viewpoints=eyes), cloud.viewpoints)
    return cloud


@dataclass(frozen=True, eq=False)
class ModelResult:
    """A fitted model with what it was made from and how long each part took.

    ``obj`` is the object whose mesh was viewed (:func:`model_source` sets it; None for a point
    cloud or depth images, which have no true shape to judge against). A value: extend it with
    :func:`dataclasses.replace`.
    """

    gp: GPIS
    cloud: PointCloud
    filter: FilterResult | None
    view: ViewSpec
    poses: list
    filter_seconds: float
    fit_seconds: float
    metrics: dict = field(default_factory=dict)
    noise: dict = field(default_factory=dict)
    provenance: dict = field(default_factory=dict)
    obj: object | None = None

    @property
    def view_name(self) -> str:
        """``full`` or ``partial`` for a simulated view; a given cloud's or depth image's own."""
        return self.provenance.get("view", self.view.view)

    def summary(self) -> dict:
        out = {
            "n_raw": len(self.cloud),
            "n_train": int(self.gp.n_train),
            "filter_seconds": round(self.filter_seconds, 4),
            "fit_seconds": round(self.fit_seconds, 4),
            "view": self.view_name,
        }
        if self.filter is not None:  # points the filter skipped or padded are reported, not hidden
            out.update(self.filter.summary())
        out.update(self.noise)
        out.update(self.metrics)
        return out


def model_from_mesh(
    mesh: trimesh.Trimesh,
    view: ViewSpec | None = None,
    *,
    points: int = 1000,
    filter: bool = True,
    gp: GPIS | None = None,
    rng: np.random.Generator,
    evaluate: bool = True,
    eval_points: int = 2000,
    filter_options: dict | None = None,
    noise_m: float | str | None = None,
) -> ModelResult:
    """View ``mesh``, filter the cloud (unless ``filter=False``), fit a GPIS and judge it.

    ``noise_m``: None (the paper's fixed sigma and tolerances), ``"auto"`` or metres (see the
    module docstring); ``filter_options`` override the filter's tolerances and cap.
    """
    view = view or ViewSpec()
    points = check_int("points", points, minimum=3)
    cloud = view_cloud(mesh, view, points, rng)
    poses = view.camera_poses(mesh)
    result = fit_cloud(cloud, gp, filter=filter, noise_m=noise_m, filter_options=filter_options)
    metrics = evaluate_model(result.gp, mesh, poses, view.intrinsics, eval_points, rng) if evaluate else {}
    return replace(result, view=view, poses=poses, metrics=metrics)


def noise_settings(gp: GPIS, points: np.ndarray, noise_m: float | str | None) -> tuple[Tolerances, dict]:
    """Set ``gp.sigma`` from the cloud's noise and return the filter's tolerances and a record.

    The GP's sigma becomes ``max(sigma, noise / scale)`` (the noise in the normalized frame) and
    the tolerances widen to 3 noise standard deviations (:meth:`Tolerances.for_noise`).
    ``noise_m=None`` changes nothing. The record (``noise_*``, ``sigma``, ``tol_*`` keys) goes into
    the model's summary.
    """
    if noise_m is None:
        tol = Tolerances()
        return tol, {"noise_source": "off", "sigma": float(gp.sigma), **tol.to_dict()}
    est = estimate_noise(points)
    if isinstance(noise_m, str):
        check_choice("noise_m", noise_m, ("auto",))
        noise, source = est.noise_m, "estimated"
    else:
        noise, source = check_nonnegative("noise_m", noise_m), "given"
    _, scale = GPIS.normalization(np.asarray(points, dtype=np.float64))
    noise_n = noise / max(scale, 1e-12)
    normal_err = est.normal_error_deg * (noise / est.noise_m if est.noise_m > 0 else 0.0)
    gp.sigma = max(float(gp.sigma), noise_n)
    tol = Tolerances().for_noise(noise_n, normal_err)
    record = {
        "noise_source": source,
        "noise_m": round(noise, 7),
        "noise_normal_error_deg": round(normal_err, 3),
        "sigma": round(float(gp.sigma), 6),
        **tol.to_dict(),
    }
    if source == "given":
        record["noise_m_estimated"] = round(est.noise_m, 7)
    return tol, record


def fit_cloud(
    cloud: PointCloud,
    gp: GPIS | None = None,
    *,
    filter: bool = True,
    noise_m: float | str | None = None,
    filter_options: dict | None = None,
) -> ModelResult:
    """Filter ``cloud`` (unless ``filter=False``) and fit a GPIS to it, its noise handled by
    ``noise_m`` (None, ``"auto"`` or metres). The result's view is the default ViewSpec and its
    provenance empty: callers that know where the cloud came from set them."""
    gp = gp or GPIS()
    gp.check_params()
    t0 = time.perf_counter()
    tol, noise = noise_settings(gp, cloud.points, noise_m)
    noise["noise_seconds"] = round(time.perf_counter() - t0, 4)
    fres = None
    t0 = time.perf_counter()
    if filter:
        opts = {**tol.to_dict(), **(filter_options or {})}
        fres = gp.fit_informative(cloud.points, cloud.normals, **opts)
        total = time.perf_counter() - t0
        # the filter ends with a fit of the kept points: time that fit on its own
        t1 = time.perf_counter()
        gp.fit(cloud.points[fres.indices], cloud.normals[fres.indices], center=gp.center_, scale=gp.scale_)
        fit_s = time.perf_counter() - t1
        filt_s = max(total - fit_s, 0.0)
    else:
        gp.fit(cloud.points, cloud.normals)
        filt_s, fit_s = 0.0, time.perf_counter() - t0
    return ModelResult(
        gp=gp,
        cloud=cloud,
        filter=fres,
        view=ViewSpec(),
        poses=[],
        filter_seconds=filt_s,
        fit_seconds=fit_s,
        noise=noise,
    )


def evaluate_model(
    gp: GPIS,
    mesh: trimesh.Trimesh,
    poses: list,
    intrinsics: CameraIntrinsics | None,
    n: int,
    rng: np.random.Generator,
) -> dict:
    """Surface and normal error on ``n`` fresh true surface points, and the variance seen/unseen."""
    test = sample_surface(mesh, n, rng)
    pred = gp.predict(test.points)
    wn = np.linalg.norm(pred.w, axis=1)
    err_mm = np.abs(pred.d) / np.maximum(wn, 1e-12) * gp.scale_ * 1000.0
    cosang = np.einsum("ij,ij->i", pred.w, test.normals) / np.maximum(wn, 1e-12)
    ang = np.degrees(np.arccos(np.clip(cosang, -1.0, 1.0)))
    if poses:
        seen = visible_mask(mesh, test.points, poses, intrinsics)
    else:
        seen = np.ones(len(test.points), dtype=bool)
    err_seen = float(err_mm[seen].mean()) if seen.any() else float("nan")
    var_seen = float(pred.cov[seen].mean()) if seen.any() else float("nan")
    var_unseen = float(pred.cov[~seen].mean()) if (~seen).any() else var_seen
    return {
        "surface_error_mm": round(float(err_mm.mean()), 4),
        "surface_error_mm_median": round(float(np.median(err_mm)), 4),
        "surface_error_seen_mm": round(err_seen, 4),
        "normal_error_deg": round(float(ang.mean()), 3),
        "var_seen": round(var_seen, 6),
        "var_unseen": round(var_unseen, 6),
        "seen_fraction": round(float(seen.mean()), 4),
    }


def is_cloud_file(path: str | os.PathLike) -> bool:
    """Whether ``path`` names a point cloud (XYZ/TXT/NPY/CSV, or a PLY without faces)."""
    p = Path(path)
    if p.suffix.lower() in CLOUD_SUFFIXES:
        return True
    if p.suffix.lower() != ".ply" or not p.is_file():
        return False
    with open(p, "rb") as fh:
        head = fh.read(4096).decode("latin-1")
    return "element face 0" in head or "element face" not in head


def model_source(
    source: str | os.PathLike,
    view: ViewSpec | None = None,
    *,
    points: int = 1000,
    filter: bool = True,
    gp: GPIS | None = None,
    rng: np.random.Generator,
    noise_m: float | str | None = None,
) -> ModelResult:
    """The shape stage for any source: a built-in name or mesh file (viewed by ``view``, judged
    against the true mesh) or a point cloud file (used as it is; its view is unknown). The
    result's ``obj`` is the object viewed (None for a cloud)."""
    from ..objects import load_object
    from ..sensing import load_cloud

    gp = gp or GPIS()
    gp.check_params()
    points = check_int("points", points, minimum=3)
    if is_cloud_file(source):
        cloud = load_cloud(source).subsample(points, rng)
        result = fit_cloud(cloud, gp, filter=filter, noise_m=noise_m)
        return replace(result, provenance={"source": "cloud", "files": [str(source)], "view": "unknown"})
    obj = load_object(source)
    view = view or ViewSpec()
    result = model_from_mesh(obj.mesh, view, points=points, filter=filter, gp=gp, rng=rng, noise_m=noise_m)
    kind = "builtin" if obj.source == "builtin" else "mesh"
    provenance = {"source": kind, "view": view.view, "normals": view.normals, "sensor_noise_m": view.noise}
    return replace(result, provenance=provenance, obj=obj)


def model_depth(
    views,
    *,
    points: int = 1000,
    filter: bool = True,
    gp: GPIS | None = None,
    rng: np.random.Generator,
    noise_m: float | str | None = "auto",
    options=None,
    depth_scale: float | None = None,
) -> ModelResult:
    """The shape stage from depth views (:class:`~gpgrasp.depth.DepthView`): the object's
    cloud (:func:`~gpgrasp.depth.cloud_from_depth`), then :func:`fit_cloud`. The model is in the
    world frame of the views' ``cam2world`` (the camera's frame without one)."""
    from ..depth import cloud_from_depth

    gp = gp or GPIS()
    gp.check_params()
    points = check_int("points", points, minimum=3)
    dc = cloud_from_depth(views, points, rng, options)
    result = fit_cloud(dc.cloud, gp, filter=filter, noise_m=noise_m)
    provenance = {
        "source": "depth",
        "view": "partial",
        "files": [dict(v.files) for v in views],
        **({} if depth_scale is None else {"depth_scale": depth_scale}),
        **dc.record(),
    }
    return replace(
        result, poses=[v.cam2world for v in views if v.cam2world is not None], provenance=provenance
    )


def model_meta(obj, result: ModelResult, source, seed) -> dict:
    """What a saved model records of where it came from: the source (``builtin``, ``mesh``,
    ``cloud`` or ``depth``, with its files), the view, the camera poses, the noise handling and
    the summary."""
    prov = {k: v for k, v in result.provenance.items() if k != "view"}
    return {
        "object": None if obj is None else (obj.name if obj.source == "builtin" else obj.source),
        "object_source": str(source),
        **prov,
        "view": result.view_name,
        "camera_poses": [np.asarray(T).tolist() for T in result.poses],
        "seed": seed,
        "summary": result.summary(),
    }

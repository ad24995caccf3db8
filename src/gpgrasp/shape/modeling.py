"""From an object to a fitted shape model: view it, filter the cloud, fit the GPIS, judge it.

This is the shape stage as one call, used by the ``gpgrasp model`` command, the demo and the
benchmarks. Judging needs the true mesh: the figures of the issue and of Table 3 are

* ``surface_error_mm``: mean first-order distance |f_d| / ||f_w|| (converted to mm) from true
  surface points not used in training to the GP surface;
* ``normal_error_deg``: mean angle between f_w and the true normal there;
* ``var_seen`` / ``var_unseen``: mean f_cov at true surface points that the camera sees / does not
  see (equal for a full view).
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
    look_at_pose,
    partial_view,
    sample_surface,
    visible_mask,
)
from .gpis import GPIS
from .selection import FilterResult

__all__ = [
    "CLOUD_SUFFIXES",
    "ModelResult",
    "ViewSpec",
    "evaluate_model",
    "is_cloud_file",
    "model_from_mesh",
    "model_meta",
    "model_source",
    "view_cloud",
]

CLOUD_SUFFIXES = (".xyz", ".txt", ".npy", ".csv", ".pts")


@dataclass(frozen=True)
class ViewSpec:
    """How the object is seen: ``full`` (uniform samples of the whole surface) or ``partial``
    (one depth camera at azimuth / elevation / distance, or the explicit ``poses``)."""

    view: str = "partial"
    azimuth_deg: float = 30.0
    elevation_deg: float = 20.0
    distance: float = 0.6
    noise: float = 0.0
    poses: tuple = ()
    intrinsics: CameraIntrinsics = field(default_factory=CameraIntrinsics)

    def __post_init__(self):
        check_choice("view", self.view, ("full", "partial"))
        check_nonnegative("noise", self.noise)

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
        return cloud
    return partial_view(
        mesh, n, rng, poses=view.camera_poses(mesh), intrinsics=view.intrinsics, noise=view.noise
    )


@dataclass(frozen=True, eq=False)
class ModelResult:
    """A fitted model with what it was made from and how long each part took.

    ``obj`` is the object whose mesh was viewed (:func:`model_source` sets it; None for a point
    cloud, which has no true shape to judge against). A value: extend it with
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
    obj: object | None = None

    def summary(self) -> dict:
        out = {
            "n_raw": len(self.cloud),
            "n_train": int(self.gp.n_train),
            "filter_seconds": round(self.filter_seconds, 4),
            "fit_seconds": round(self.fit_seconds, 4),
            "view": self.view.view,
        }
        if self.filter is not None:  # points the filter skipped or padded are reported, not hidden
            out.update(self.filter.summary())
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
) -> ModelResult:
    """View ``mesh``, filter the cloud (unless ``filter=False``), fit a GPIS and judge it."""
    view = view or ViewSpec()
    points = check_int("points", points, minimum=3)
    cloud = view_cloud(mesh, view, points, rng)
    gp = gp or GPIS()
    t0 = time.perf_counter()
    fres = None
    if filter:
        fres = gp.fit_informative(cloud.points, cloud.normals, **(filter_options or {}))
        total = time.perf_counter() - t0
        # the filter ends with a fit of the kept points: time that fit on its own
        t1 = time.perf_counter()
        gp.fit(cloud.points[fres.indices], cloud.normals[fres.indices], center=gp.center_, scale=gp.scale_)
        fit_s = time.perf_counter() - t1
        filt_s = max(total - fit_s, 0.0)
    else:
        gp.fit(cloud.points, cloud.normals)
        filt_s, fit_s = 0.0, time.perf_counter() - t0
    poses = view.camera_poses(mesh)
    metrics = evaluate_model(gp, mesh, poses, view.intrinsics, eval_points, rng) if evaluate else {}
    return ModelResult(
        gp=gp,
        cloud=cloud,
        filter=fres,
        view=view,
        poses=poses,
        filter_seconds=filt_s,
        fit_seconds=fit_s,
        metrics=metrics,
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
    var_seen = float(pred.cov[seen].mean()) if seen.any() else float("nan")
    var_unseen = float(pred.cov[~seen].mean()) if (~seen).any() else var_seen
    return {
        "surface_error_mm": round(float(err_mm.mean()), 4),
        "surface_error_mm_median": round(float(np.median(err_mm)), 4),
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
) -> ModelResult:
    """The shape stage for any source: a built-in name or mesh file (viewed by ``view``, judged
    against the true mesh) or a point cloud file (used as it is). The result's ``obj`` is the
    object viewed (None for a cloud)."""
    from ..objects import load_object
    from ..sensing import load_cloud

    gp = gp or GPIS()
    gp.check_params()
    points = check_int("points", points, minimum=3)
    if is_cloud_file(source):
        cloud = load_cloud(source).subsample(points, rng)
        t0 = time.perf_counter()
        fres = gp.fit_informative(cloud.points, cloud.normals) if filter else None
        if fres is None:
            gp.fit(cloud.points, cloud.normals)
        secs = time.perf_counter() - t0
        result = ModelResult(
            gp=gp,
            cloud=cloud,
            filter=fres,
            view=ViewSpec(view="full"),
            poses=[],
            filter_seconds=secs if fres else 0.0,
            fit_seconds=0.0 if fres else secs,
        )
        return result
    obj = load_object(source)
    res = model_from_mesh(obj.mesh, view or ViewSpec(), points=points, filter=filter, gp=gp, rng=rng)
    return replace(res, obj=obj)


def model_meta(obj, result: ModelResult, source, seed) -> dict:
    """What a saved model records of where it came from."""
    return {
        "object": None if obj is None else (obj.name if obj.source == "builtin" else obj.source),
        "object_source": str(source),
        "view": result.view.view,
        "camera_poses": [np.asarray(T).tolist() for T in result.poses],
        "seed": seed,
        "summary": result.summary(),
    }

"""The GP surface f_d = 0 as a triangle mesh (marching cubes), coloured by f_cov, and Fig. 4.

The mesh is extracted on a grid in the GP's normalized frame and returned in the input's own frame
and units (metres), so it can be laid over the true mesh. Each vertex carries its shape variance
f_cov as a ``variance`` attribute and the angular standard deviation of its normal (radians, see
:func:`gpgrasp.shape.gpis.normal_std`) as a ``normal_std`` attribute, both written as PLY vertex
properties, and a colour (by variance) from a colormap.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import trimesh

from .._io import atomic_write
from .._validation import check_int
from .gpis import GPIS

__all__ = ["export_surface", "plot_gpis", "surface_mesh", "variance_colors"]


def variance_colors(variance: np.ndarray, vmax: float | None = None, cmap: str = "viridis") -> np.ndarray:
    """RGBA uint8 colours for variances (0 .. ``vmax``, default the largest value)."""
    import matplotlib

    v = np.asarray(variance, dtype=np.float64)
    top = float(vmax) if vmax is not None else float(max(v.max(initial=0.0), 1e-12))
    rgba = matplotlib.colormaps[cmap](np.clip(v / top, 0.0, 1.0))
    return (rgba * 255).round().astype(np.uint8)


def surface_mesh(
    gp: GPIS,
    resolution: int = 64,
    extent: float = 1.25,
    *,
    with_variance: bool = True,
    with_normal_std: bool = True,
    newton_steps: int = 2,
    keep_largest: bool = True,
) -> trimesh.Trimesh:
    """Marching cubes on f_d = 0 over the cube [-extent, extent]^3 of the normalized frame.

    The vertices are then moved onto f_d = 0 by ``newton_steps`` Newton steps along f_w (each
    at most half a grid cell). With ``keep_largest`` only the largest connected piece is kept (a GP
    fitted to sparse points can hold small spurious bubbles of f_d = 0). Returns a mesh in metres
    (input frame) with outward faces; ``mesh.vertex_attributes["variance"]`` holds f_cov at each
    vertex when ``with_variance``, and ``mesh.vertex_attributes["normal_std"]`` the normal's
    angular standard deviation (radians) when also ``with_normal_std``.
    """
    from skimage.measure import marching_cubes

    gp.check_fitted()
    res = check_int("resolution", resolution, minimum=8)
    axis = np.linspace(-extent, extent, res)
    grid = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), axis=-1).reshape(-1, 3)
    d = gp.predict(grid, normalized=True, cov=False).d.reshape(res, res, res)
    if not (d.min() < 0.0 < d.max()):
        raise ValueError("the GP's zero level set does not cross the grid: no surface to mesh")
    step = axis[1] - axis[0]
    verts, faces, _, _ = marching_cubes(d, level=0.0, spacing=(step, step, step), gradient_direction="ascent")
    verts_n = verts - extent
    for _ in range(newton_steps):  # project the interpolated vertices onto f_d = 0
        p = gp.predict(verts_n, normalized=True, cov=False)
        dx = p.d / np.maximum((p.w * p.w).sum(1), 1e-12)
        verts_n = verts_n - np.clip(dx, -0.5 * (axis[1] - axis[0]), 0.5 * (axis[1] - axis[0]))[:, None] * p.w
    mesh = trimesh.Trimesh(vertices=gp.to_metric(verts_n), faces=faces, process=True)
    if keep_largest:
        parts = mesh.split(only_watertight=False)
        if len(parts) > 1:
            mesh = max(parts, key=lambda part: part.area)
    if mesh.volume < 0:
        mesh.invert()
    if with_variance:
        pred = gp.predict(mesh.vertices, cov=True, w_cov=with_normal_std)
        var = pred.cov
        mesh.vertex_attributes["variance"] = var
        if with_normal_std:
            mesh.vertex_attributes["normal_std"] = pred.normal_std
        mesh.visual.vertex_colors = variance_colors(var)
    return mesh


def export_surface(mesh: trimesh.Trimesh, path: str | os.PathLike) -> None:
    """Write the surface as PLY (vertex colours and the ``variance`` and ``normal_std`` vertex
    properties, where the mesh has them) or OBJ, atomically."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix == ".ply":
        data = trimesh.exchange.ply.export_ply(mesh, encoding="binary", include_attributes=True)
    elif suffix == ".obj":
        data = trimesh.exchange.obj.export_obj(mesh, include_color=True).encode()
    elif suffix == ".stl":
        data = trimesh.exchange.stl.export_stl(mesh)
    else:
        raise ValueError(f"surface meshes are written as .ply, .obj or .stl, not {suffix!r}")
    with atomic_write(p, "wb", suffix=suffix) as fh:
        fh.write(data)


def plot_gpis(
    gp: GPIS,
    mesh: trimesh.Trimesh,
    path: str | os.PathLike | None = None,
    *,
    arrows: int = 40,
    title: str | None = None,
    true_mesh: trimesh.Trimesh | None = None,
):
    """A figure like the paper's Fig. 4: the GP surface coloured by variance, the training points,
    and predicted normals at some of them. Saved as PNG when ``path`` is given; returns the figure.
    """
    import matplotlib
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from .._plotting import new_figure, save_png

    var = mesh.vertex_attributes.get("variance")
    if var is None:
        var = gp.predict(mesh.vertices).cov
    vmax = float(max(var.max(), 1e-12))
    face_var = np.asarray(var)[mesh.faces].mean(axis=1)
    cmap = matplotlib.colormaps["viridis"]
    fig = new_figure(figsize=(6.4, 5.6))
    ax = fig.add_subplot(111, projection="3d")
    coll = Poly3DCollection(mesh.triangles, facecolors=cmap(face_var / vmax), edgecolors="none", alpha=0.85)
    ax.add_collection3d(coll)
    pts = gp.surface_points_m
    ax.scatter(*pts.T, s=10, c="red", depthshade=False, label=f"training points ({len(pts)})")
    if arrows:
        idx = np.linspace(0, len(pts) - 1, min(arrows, len(pts))).astype(int)
        pred = gp.predict(pts[idx], cov=False)
        nrm = pred.w / np.linalg.norm(pred.w, axis=1, keepdims=True)
        length = 0.15 * float(np.ptp(mesh.vertices, axis=0).max())
        ax.quiver(*pts[idx].T, *nrm.T, length=length, color="black", linewidth=0.7)
    if true_mesh is not None:
        ax.plot_trisurf(
            *true_mesh.vertices.T, triangles=true_mesh.faces, color=(0.6, 0.6, 0.6, 0.08), edgecolor="none"
        )
    lo, hi = mesh.bounds
    c, r = (lo + hi) / 2, float((hi - lo).max()) / 2
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    sm = matplotlib.cm.ScalarMappable(cmap=cmap, norm=matplotlib.colors.Normalize(0, vmax))
    fig.colorbar(sm, ax=ax, shrink=0.6, label="shape variance f_cov")
    ax.legend(loc="upper left", fontsize=8)
    if title:
        ax.set_title(title)
    if path is not None:
        save_png(fig, path)
    return fig

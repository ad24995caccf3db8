"""A figure like the paper's Fig. 5: planned contacts (red) and normals on the GP surface."""

from __future__ import annotations

import os

import numpy as np
import trimesh

from .planner import GraspCandidate

__all__ = ["plot_grasps"]


def plot_grasps(
    surface: trimesh.Trimesh,
    grasps: list[GraspCandidate],
    path: str | os.PathLike | None = None,
    *,
    panels: int = 4,
    title: str | None = None,
):
    """Draw up to ``panels`` grasps, one per panel, on ``surface`` coloured by its ``variance``
    vertex attribute. Saved as PNG when ``path`` is given; returns the figure."""
    import matplotlib
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from .._plotting import new_figure, save_png

    shown = grasps[:panels]
    cols = max(1, min(len(shown), 2))
    rows = max(1, int(np.ceil(len(shown) / cols)))
    fig = new_figure(figsize=(4.2 * cols, 3.8 * rows))
    var = np.asarray(surface.vertex_attributes.get("variance", np.zeros(len(surface.vertices))))
    vmax = float(max(var.max(initial=0.0), 1e-12))
    cmap = matplotlib.colormaps["viridis"]
    face_colors = cmap(var[surface.faces].mean(axis=1) / vmax)
    lo, hi = surface.bounds
    centre, radius = (lo + hi) / 2.0, float((hi - lo).max()) / 2.0
    for i, g in enumerate(shown or [None]):
        ax = fig.add_subplot(rows, cols, i + 1, projection="3d")
        ax.add_collection3d(
            Poly3DCollection(surface.triangles, facecolors=face_colors, edgecolors="none", alpha=0.55)
        )
        if g is not None:
            ax.scatter(*g.contacts_m.T, s=60, c="red", depthshade=False)
            ax.quiver(*g.contacts_m.T, *(-g.normals).T, length=0.35 * radius, color="red", linewidth=1.5)
            ax.set_title(
                f"grasp {g.start}: Q = {g.Q_cm:.3f} cm, max f_cov = {g.variances.max():.3f}", fontsize=8
            )
        for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre, strict=True):
            setter(c - radius, c + radius)
        ax.set_box_aspect((1, 1, 1))
        ax.set_axis_off()
    sm = matplotlib.cm.ScalarMappable(cmap=cmap, norm=matplotlib.colors.Normalize(0, vmax))
    fig.colorbar(sm, ax=fig.axes, shrink=0.6, label="shape variance f_cov")
    if title:
        fig.suptitle(title)
    if path is not None:
        save_png(fig, path)
    return fig

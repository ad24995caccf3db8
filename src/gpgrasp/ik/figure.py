"""Figures of the stage: the BIC curve (Fig. 6 b/d) and the hand on the GP surface (Figs. 11-12).

Matplotlib only (imported when a figure is asked for), so no OpenGL is needed.
"""

from __future__ import annotations

import os

import numpy as np

from ..hands.geometry import hand_link_meshes

__all__ = ["plot_bic", "plot_configurations"]


def _hand_polys(hand, joints, hand2obj):
    """(vertices (n, 3, 3) triangles in the object frame, rgba) per collision geom."""
    return [(mesh.triangles, rgba) for _, mesh, rgba in hand_link_meshes(hand, joints, hand2obj)]


def plot_configurations(
    hand, results, path: str | os.PathLike, *, surface, max_panels: int = 4, title=None
) -> None:
    """Save a PNG of up to ``max_panels`` grasps of ``results`` (``GraspConfigurations``).

    Each panel shows the GP ``surface`` (metres, object frame, coloured by variance when the mesh
    has it), the contacts (red) with their normals, and the hand at the grasp's best configuration
    with its fingertips (blue). Grasps with a configuration come first; without any, the panel
    shows the contacts alone.
    """
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from .._plotting import new_figure, save_png
    from ..shape.meshing import variance_colors

    ordered = sorted(results, key=lambda r: (r.best is None, r.index))[: max(1, int(max_panels))]
    n = max(1, len(ordered))
    cols = min(n, 2)
    rows = (n + cols - 1) // cols
    fig = new_figure(figsize=(6 * cols, 5.2 * rows))
    V, F = np.asarray(surface.vertices), np.asarray(surface.faces)
    var = surface.vertex_attributes.get("variance") if hasattr(surface, "vertex_attributes") else None
    if var is not None and len(var) == len(V):
        face_rgba = variance_colors(np.asarray(var)[F].mean(axis=1)) / 255.0
        face_rgba[:, 3] = 0.35
    else:
        face_rgba = np.tile([0.7, 0.7, 0.75, 0.35], (len(F), 1))
    span = float(np.ptp(V, axis=0).max())
    for pi, res in enumerate(ordered or [None]):
        ax = fig.add_subplot(rows, cols, pi + 1, projection="3d")
        ax.add_collection3d(Poly3DCollection(V[F], facecolors=face_rgba, edgecolor=(0, 0, 0, 0.03)))
        allv = [V]
        label = "no grasp"
        if res is not None:
            P, Nrm = res.grasp.contacts_m, res.grasp.normals
            ax.scatter(*P.T, color="crimson", s=30, depthshade=False, zorder=10)
            ax.quiver(*P.T, *(Nrm * 0.15 * span).T, color="crimson", zorder=10)
            best = res.best
            if best is not None:
                for tri, rgba in _hand_polys(hand, best.joints, best.hand2obj):
                    ax.add_collection3d(
                        Poly3DCollection(tri, facecolor=rgba[:3], alpha=0.75, edgecolor=(0, 0, 0, 0.05))
                    )
                    allv.append(tri.reshape(-1, 3))
                tips, _ = hand.fk(best.joints, best.fingers)
                tips_obj = tips[0] @ best.hand2obj[:3, :3].T + best.hand2obj[:3, 3]
                ax.scatter(*tips_obj.T, color="royalblue", marker="x", s=40, depthshade=False, zorder=11)
                for f, x in zip(best.fingers, P, strict=True):
                    ax.text(*x, f" {f}", color="crimson", fontsize=8, zorder=12)
                label = (
                    f"grasp {res.index}: {sum(not c.collision for c in res.configurations)} "
                    "configuration(s), fingertip error "
                    f"{1e3 * best.error_before_m.mean():.1f} -> {1e3 * best.error_after_m.mean():.2f} mm"
                )
            else:
                why = "infeasible" if not res.feasible else f"{res.colliding + res.self_colliding} colliding"
                label = f"grasp {res.index}: no configuration ({why})"
        pts = np.vstack(allv)
        centre = (pts.max(0) + pts.min(0)) / 2
        half = float(np.ptp(pts, axis=0).max()) / 2
        for setlim, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre, strict=True):
            setlim(c - half, c + half)
        ax.set_box_aspect((1, 1, 1))
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        ax.set_title(label, fontsize=9)
    fig.suptitle(title or f"{hand.name} on the GP surface (object frame)", fontsize=11)
    save_png(fig, path)


def plot_bic(model, path: str | os.PathLike) -> None:
    """Save the BIC over the number of Gaussians recorded in ``model.meta`` (Fig. 6 b/d) as PNG.

    The chosen m is marked; a model trained with a fixed m (no BIC curve) gets a one-point plot.
    """
    from .._plotting import new_figure, save_png

    bic = {int(m): float(v) for m, v in model.meta.get("bic", {}).items()}
    fig = new_figure(figsize=(5.5, 3.8))
    ax = fig.subplots()
    if bic:
        ms = sorted(bic)
        ax.plot(ms, [bic[m] for m in ms], "o-", color="tab:blue", label="BIC")
        m = model.n_components
        if m in bic:
            ax.plot(
                [m], [bic[m]], "o", color="crimson", markersize=10, fillstyle="none", label=f"chosen m = {m}"
            )
        cv = {int(k): float(v) for k, v in model.meta.get("cv_mae_rad", {}).items()}
        if cv:
            ax2 = ax.twinx()
            ax2.plot(sorted(cv), [cv[k] for k in sorted(cv)], "s--", color="tab:green", label="CV joint MAE")
            ax2.set_ylabel("cross-validated MAE (rad)")
        ax.legend(loc="upper right", fontsize=8)
        n = model.meta.get("bic_samples")
        ax.set_title(f"{model.hand}: BIC of the mixture over G ({n} training samples)", fontsize=9)
    else:
        ax.text(
            0.5, 0.5, f"m = {model.n_components} fixed (no BIC sweep)", ha="center", transform=ax.transAxes
        )
        ax.set_title(f"{model.hand}: number of Gaussians", fontsize=9)
    ax.set_xlabel("number of Gaussians m")
    ax.set_ylabel("BIC (standardized data)")
    fig.tight_layout()
    save_png(fig, path, tight=False)

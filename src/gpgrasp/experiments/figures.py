"""The paper's figures from a reproduction run: Fig. 4 (GP models), Fig. 5 (planned grasps) and
Figs. 11-12 (hand configurations on the GP surfaces), as PNG."""

from __future__ import annotations

import os

import numpy as np

from .._plotting import new_figure, save_png

__all__ = ["figure4", "figure5", "figure_hand_grasps"]


def _colormap(name: str):
    import matplotlib

    return matplotlib.colormaps[name]


def _surface(ax, surface, alpha: float = 0.6):
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    var = surface.vertex_attributes.get("variance")
    if var is None:
        colors = np.tile([0.7, 0.7, 0.75, alpha], (len(surface.faces), 1))
    else:
        v = np.asarray(var)[surface.faces].mean(axis=1)
        colors = _colormap("viridis")(np.clip(v / max(float(np.max(var)), 1e-12), 0, 1))
        colors[:, 3] = alpha
    ax.add_collection3d(Poly3DCollection(surface.triangles, facecolors=colors, edgecolors="none"))


def _frame(ax, points: np.ndarray, title: str):
    lo, hi = points.min(0), points.max(0)
    c, r = (lo + hi) / 2, float((hi - lo).max()) / 2
    for setter, ci in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), c, strict=True):
        setter(ci - r, ci + r)
    ax.set_box_aspect((1, 1, 1))
    ax.set_axis_off()
    ax.set_title(title, fontsize=9)


def _save(fig, path):
    save_png(fig, path)


def figure4(models: list[tuple[str, str, object]], path: str | os.PathLike) -> None:
    """``models``: (object, view, GPIS) in rows of objects; each panel the GP surface coloured by
    variance with the training points (the paper's Fig. 4, rows 2 and 4)."""
    from ..shape.meshing import surface_mesh

    objects = list(dict.fromkeys(m[0] for m in models))
    views = list(dict.fromkeys(m[1] for m in models))
    fig = new_figure(figsize=(3.4 * len(objects), 3.2 * len(views)))
    for obj, view, gp in models:
        ax = fig.add_subplot(
            len(views),
            len(objects),
            views.index(view) * len(objects) + objects.index(obj) + 1,
            projection="3d",
        )
        surf = surface_mesh(gp, resolution=40)
        _surface(ax, surf)
        pts = gp.surface_points_m
        ax.scatter(*pts.T, s=4, c="red", depthshade=False)
        _frame(ax, surf.vertices, f"{obj}, {view} view ({gp.n_train} points)")
    fig.suptitle("Fig. 4: GP models, coloured by shape variance f_cov (red: training points)")
    _save(fig, path)


def figure5(plans: list[tuple[str, object, list]], path: str | os.PathLike, per_object: int = 2) -> None:
    """``plans``: (object, GPIS, grasps); the best grasps (smallest Q) of each object on its GP
    surface (the paper's Fig. 5)."""
    from ..shape.meshing import surface_mesh

    fig = new_figure(figsize=(3.4 * len(plans), 3.2 * per_object))
    for j, (obj, gp, grasps) in enumerate(plans):
        surf = surface_mesh(gp, resolution=40)
        best = sorted(grasps, key=lambda g: g.Q_cm)[:per_object]
        for i in range(per_object):
            ax = fig.add_subplot(per_object, len(plans), i * len(plans) + j + 1, projection="3d")
            _surface(ax, surf, alpha=0.45)
            if i < len(best):
                g = best[i]
                ax.scatter(*g.contacts_m.T, s=50, c="red", depthshade=False)
                L = 0.3 * float(np.ptp(surf.vertices, axis=0).max())
                ax.quiver(*g.contacts_m.T, *g.normals.T, length=L, color="red")
                title = f"{obj}: Q {g.Q_cm:.3f} cm"
            else:
                title = f"{obj}: no grasp"
            _frame(ax, surf.vertices, title)
    fig.suptitle("Fig. 5: planned contacts (red) with their normals, outside the uncertain regions")
    _save(fig, path)


def figure_hand_grasps(
    hand, items: list[tuple[str, object, object]], path: str | os.PathLike, title: str
) -> None:
    """``items``: (object, GPIS, GraspConfigurations) drawn with the hand at its best configuration
    (the paper's Figs. 11-12)."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from ..hands.geometry import hand_link_meshes
    from ..shape.meshing import surface_mesh

    n = max(1, len(items))
    fig = new_figure(figsize=(3.8 * n, 3.6))
    if not items:
        fig.text(0.5, 0.5, f"no planned grasp got a collision-free {hand.name} configuration", ha="center")
    for i, (obj, gp, res) in enumerate(items):
        ax = fig.add_subplot(1, n, i + 1, projection="3d")
        surf = surface_mesh(gp, resolution=40)
        _surface(ax, surf, alpha=0.4)
        pts = [surf.vertices]
        cfg = res.best
        if cfg is not None:
            for _, mesh, rgba in hand_link_meshes(hand, cfg.joints, cfg.hand2obj):
                ax.add_collection3d(
                    Poly3DCollection(mesh.triangles, facecolor=rgba[:3], alpha=0.8, edgecolor="none")
                )
                pts.append(mesh.vertices)
            colors = ["red", "green", "blue", "orange"]
            for k, c in enumerate(res.grasp.contacts_m):
                ax.scatter(*c, s=40, c=colors[k % 4], depthshade=False)
        _frame(ax, np.vstack(pts), f"{obj}: grasp {res.index}")
    fig.suptitle(title)
    _save(fig, path)


def figure6(models: list[tuple[str, object]], path: str | os.PathLike) -> None:
    """Fig. 6 b/d: the BIC over the number of Gaussians of each hand's model, m chosen marked."""
    fig = new_figure(figsize=(5.0 * len(models), 3.6))
    axes = fig.subplots(1, len(models), squeeze=False)
    for ax, (name, model) in zip(axes[0], models, strict=True):
        bic = {int(m): float(v) for m, v in model.meta.get("bic", {}).items()}
        if bic:
            ms = sorted(bic)
            ax.plot(ms, [bic[m] for m in ms], "o-", color="tab:blue")
            m = model.n_components
            if m in bic:
                ax.plot([m], [bic[m]], "o", color="crimson", ms=11, fillstyle="none", label=f"m = {m}")
                ax.legend(fontsize=8)
        else:
            ax.text(0.5, 0.5, f"m = {model.n_components} (fixed)", ha="center", transform=ax.transAxes)
        ax.set_title(f"{name}: BIC ({model.meta.get('bic_samples', '?')} samples)", fontsize=9)
        ax.set_xlabel("number of Gaussians m")
        ax.set_ylabel("BIC")
    fig.suptitle("Fig. 6: choosing the number of Gaussians by BIC")
    _save(fig, path)


def figure7(hand, result: dict, path: str | os.PathLike) -> None:
    """Fig. 7: four Barrett test cases, the true joints (solid) against the predicted (faint)."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from ..hands.geometry import hand_link_meshes

    cases = len(result["cases_truth"])
    fig = new_figure(figsize=(3.6 * cases, 3.6))
    idx = np.asarray(result["joint_index"], dtype=int)
    for c in range(cases):
        ax = fig.add_subplot(1, cases, c + 1, projection="3d")
        pts = []
        for key, alpha, color in (
            ("cases_truth", 0.85, "steelblue"),
            ("cases_predicted", 0.25, "darkorange"),
        ):
            q = hand.zero_pose.copy()
            q[idx] = result[key][c]
            for _, mesh, _rgba in hand_link_meshes(hand, q, np.eye(4)):
                ax.add_collection3d(
                    Poly3DCollection(mesh.triangles, facecolor=color, alpha=alpha, edgecolor="none")
                )
                pts.append(mesh.vertices)
        mae = float(np.mean(result["cases_mae_rad"][c]))
        _frame(ax, np.vstack(pts), f"case {c + 1}: MAE {mae:.2f} rad")
    fig.suptitle("Fig. 7: Barrett test cases, true joints (blue) and predicted (orange)")
    _save(fig, path)


def figure8(result: dict, path: str | os.PathLike) -> None:
    """Fig. 8: the joint MAE (with its spread) of the Allegro model, per joint."""
    fig = new_figure(figsize=(7.5, 3.6))
    ax = fig.subplots()
    names = result["joints"]
    x = np.arange(len(names))
    ax.bar(x, result["mae_rad"], yerr=result["mae_spread_rad"], color="tab:blue", capsize=3)
    ax.set_xticks(x, names, rotation=60, ha="right", fontsize=7)
    ax.set_ylabel("MAE (rad)")
    ax.set_title(f"Fig. 8: Allegro joint prediction error ({result['test_samples']} test configurations)")
    fig.tight_layout()
    _save(fig, path)

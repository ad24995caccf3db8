"""A picture of a hand at one pose: its collision geometry, fingertips and pad normals, palm frame.

Drawn with matplotlib (imported here, when a figure is asked for), so it needs no OpenGL.
"""

from __future__ import annotations

import os

import numpy as np

from .geometry import hand_link_meshes

__all__ = ["draw_hand"]


def draw_hand(hand, q, path: str | os.PathLike, *, title: str | None = None) -> None:
    """Save a PNG of ``hand`` at actuated joints ``q`` (dof,): links, tips, normals, palm axes."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from .._plotting import new_figure, save_png

    q = hand.check_joints(q)
    if q.shape[0] != 1:
        raise ValueError(f"draw_hand takes one configuration, got {q.shape[0]}")
    pos, nrm = hand.fk(q)

    fig = new_figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    allv = []
    for _, mesh, rgba in hand_link_meshes(hand, q[0]):
        allv.append(mesh.vertices)
        poly = Poly3DCollection(mesh.triangles, facecolor=rgba[:3], edgecolor=(0, 0, 0, 0.08), alpha=0.9)
        ax.add_collection3d(poly)
    allv = np.vstack(allv) if allv else pos[0]
    scale = float(np.ptp(allv, axis=0).max())
    ax.scatter(*pos[0].T, color="crimson", s=25, depthshade=False, zorder=10)
    ax.quiver(*pos[0].T, *(nrm[0] * 0.1 * scale).T, color="crimson", zorder=10)
    for f, x in zip(hand.fingers, pos[0], strict=True):
        ax.text(*x, f" {f}", color="crimson", fontsize=8, zorder=11)
    for k, c in enumerate(("r", "g", "b")):
        ax.quiver(0, 0, 0, *(np.eye(3)[k] * 0.25 * scale), color=c, linewidth=1.5)
    centre = (allv.max(0) + allv.min(0)) / 2
    for setlim, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre, strict=True):
        setlim(c - scale / 2, c + scale / 2)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    joints = ", ".join(f"{v:.2f}" for v in q[0])
    ax.set_title(title or f"{hand.name}: q = [{joints}] rad\npalm frame (x red, y green, z blue)", fontsize=9)
    save_png(fig, path)

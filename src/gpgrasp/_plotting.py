"""Figures without pyplot: a Figure on a non-interactive canvas, and an atomic PNG save at one DPI.

Every stage that writes a PNG (hand drawings, configuration panels, BIC curves, the paper's
figures) builds its figure here, so that drawing never switches the caller's matplotlib backend
and no figure is left registered with pyplot. Imported only when a figure is asked for.
"""

from __future__ import annotations

import os

__all__ = ["FIGURE_DPI", "new_figure", "save_png"]

FIGURE_DPI = 110  # dots per inch of every PNG gpgrasp writes


def new_figure(**kwargs):
    """A ``matplotlib.figure.Figure`` (``kwargs`` to its constructor, e.g. ``figsize``) on an Agg
    canvas: drawable and savable whatever backend the caller uses, never shown."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(**kwargs)
    FigureCanvasAgg(fig)
    return fig


def save_png(fig, path: str | os.PathLike, *, tight: bool = True) -> None:
    """Write ``fig`` to ``path`` as a PNG at :data:`FIGURE_DPI`, atomically (``tight``: cropped to
    what is drawn)."""
    from ._io import atomic_write

    with atomic_write(path, "wb", suffix=".png") as fh:
        fig.savefig(fh, format="png", dpi=FIGURE_DPI, **({"bbox_inches": "tight"} if tight else {}))

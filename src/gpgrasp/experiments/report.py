"""The run report: one self-contained HTML file (no network) with an interactive 3D view.

The 3D view (plotly, its JavaScript inlined) shows the GP surface coloured by shape variance (and,
as a second trace to switch on in the legend, by the angular standard deviation of its normal), the
training points, the planned contacts with their normals and the hand at its configuration;
below it come the stage tables and the PNG figures, embedded as data URIs. The page records any
script error on ``<html data-errors=...>`` so a headless browser can check it.
"""

from __future__ import annotations

import base64
import html
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import trimesh

from .._io import atomic_write

__all__ = [
    "contact_traces",
    "mesh_trace",
    "normal_std_trace",
    "points_trace",
    "render_report",
    "scene_figure",
    "surface_trace",
    "table_html",
]

_ERROR_HOOK = (
    "<script>window.__gpgraspErrors=[];function __gpgraspErr(m){window.__gpgraspErrors.push(String(m));"
    "document.documentElement.setAttribute('data-errors',window.__gpgraspErrors.join(' | '));}"
    "window.addEventListener('error',function(e){__gpgraspErr(e.message)});"
    "window.addEventListener('unhandledrejection',function(e){__gpgraspErr(e.reason)});</script>"
)


def _mesh_arrays(mesh: trimesh.Trimesh) -> dict:
    """A mesh's vertices and faces as plotly's Mesh3d arguments."""
    v, f = mesh.vertices, mesh.faces
    return {"x": v[:, 0], "y": v[:, 1], "z": v[:, 2], "i": f[:, 0], "j": f[:, 1], "k": f[:, 2]}


def surface_trace(surface: trimesh.Trimesh, name: str = "GP surface"):
    """The GP surface as a plotly mesh, coloured by its per-vertex ``variance``."""
    import plotly.graph_objects as go

    var = surface.vertex_attributes.get("variance")
    return go.Mesh3d(
        **_mesh_arrays(surface),
        intensity=None if var is None else np.asarray(var),
        colorscale="Viridis",
        colorbar={"title": "f_cov", "len": 0.6},
        opacity=0.75,
        name=name,
        showscale=var is not None,
        hovertemplate="f_cov %{intensity:.4f}<extra></extra>" if var is not None else None,
    )


def normal_std_trace(surface: trimesh.Trimesh, name: str = "GP surface: normal std (deg)"):
    """The GP surface coloured by the angular standard deviation of its normal (degrees), hidden
    until switched on in the legend; None where the mesh has no ``normal_std``."""
    import plotly.graph_objects as go

    std = surface.vertex_attributes.get("normal_std")
    if std is None:
        return None
    deg = np.degrees(np.asarray(std, dtype=np.float64))
    return go.Mesh3d(
        **_mesh_arrays(surface),
        intensity=deg,
        colorscale="Magma",
        colorbar={"title": "normal std (deg)", "len": 0.6, "x": 1.12},
        opacity=0.75,
        name=name,
        showlegend=True,
        visible="legendonly",
        hovertemplate="normal std %{intensity:.2f} deg<extra></extra>",
    )


def mesh_trace(mesh: trimesh.Trimesh, name: str, color: str = "lightgray", opacity: float = 0.35):
    """Any mesh (the true object, a hand link) in one colour."""
    import plotly.graph_objects as go

    return go.Mesh3d(
        **_mesh_arrays(mesh),
        color=color,
        opacity=opacity,
        name=name,
        showlegend=True,
        hoverinfo="name",
    )


def points_trace(points: np.ndarray, name: str, color: str = "red", size: float = 3.0):
    import plotly.graph_objects as go

    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    return go.Scatter3d(
        x=p[:, 0], y=p[:, 1], z=p[:, 2], mode="markers", name=name, marker={"size": size, "color": color}
    )


def contact_traces(contacts_m: np.ndarray, normals: np.ndarray, length_m: float, name: str = "contacts"):
    """Planned contacts as large markers and their normals as line segments."""
    import plotly.graph_objects as go

    c = np.asarray(contacts_m, dtype=np.float64)
    n = np.asarray(normals, dtype=np.float64)
    seg = np.full((3 * len(c), 3), np.nan)
    seg[0::3] = c
    seg[1::3] = c + length_m * n
    return [
        go.Scatter3d(
            x=c[:, 0],
            y=c[:, 1],
            z=c[:, 2],
            mode="markers",
            name=name,
            marker={"size": 7, "color": "crimson", "line": {"color": "black", "width": 1}},
        ),
        go.Scatter3d(
            x=seg[:, 0],
            y=seg[:, 1],
            z=seg[:, 2],
            mode="lines",
            name=f"{name}: normals",
            line={"color": "crimson", "width": 5},
        ),
    ]


def scene_figure(traces: Sequence, title: str = ""):
    """A plotly figure of ``traces`` with equal axes."""
    import plotly.graph_objects as go

    fig = go.Figure(data=list(traces))
    fig.update_layout(
        title=title,
        scene={"aspectmode": "data", "xaxis_title": "x (m)", "yaxis_title": "y (m)", "zaxis_title": "z (m)"},
        margin={"l": 0, "r": 0, "t": 40, "b": 0},
        height=640,
        legend={"itemsizing": "constant"},
    )
    return fig


def table_html(rows: Sequence[Mapping], title: str | None = None) -> str:
    """An HTML table of dict rows (columns in the first row's order)."""
    if not rows:
        return ""
    cols = list(rows[0])
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in cols)
    body = "".join(
        "<tr>" + "".join(f"<td>{html.escape(_fmt(r.get(c)))}</td>" for c in cols) + "</tr>" for r in rows
    )
    cap = f"<h3>{html.escape(title)}</h3>" if title else ""
    return f"{cap}<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if v is None:
        return "-"
    return str(v)


def render_report(
    path: str | os.PathLike,
    *,
    title: str,
    figure=None,
    sections: Sequence[tuple[str, str]] = (),
    images: Mapping[str, str | os.PathLike] | None = None,
) -> None:
    """Write the self-contained report: ``figure`` (plotly, interactive), ``sections`` (heading,
    HTML) and ``images`` (caption -> PNG path, embedded)."""
    from plotly.offline import get_plotlyjs

    parts = [
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
        _ERROR_HOOK,
        f"<title>{html.escape(title)}</title>",
        "<style>body{font-family:sans-serif;margin:1.5em;max-width:1200px}"
        "table{border-collapse:collapse;margin:0.5em 0 1.5em}td,th{border:1px solid #bbb;padding:3px 8px;"
        "font-size:13px;text-align:right}th{background:#eee}img{max-width:100%;border:1px solid #ddd}"
        "figure{display:inline-block;margin:0.5em;vertical-align:top;max-width:48%}</style>",
        f"<script type='text/javascript'>{get_plotlyjs()}</script>",
        "</head><body>",
        f"<h1>{html.escape(title)}</h1>",
    ]
    if figure is not None:
        parts.append("<h2>3D view</h2>")
        parts.append(figure.to_html(full_html=False, include_plotlyjs=False, div_id="scene3d"))
    for heading, body in sections:
        parts.append(f"<h2>{html.escape(heading)}</h2>{body}")
    if images:
        parts.append("<h2>Figures</h2>")
        for caption, img in images.items():
            data = base64.b64encode(Path(img).read_bytes()).decode("ascii")
            parts.append(
                f"<figure><img alt='{html.escape(caption)}' src='data:image/png;base64,{data}'>"
                f"<figcaption>{html.escape(caption)}</figcaption></figure>"
            )
    parts.append("</body></html>")
    with atomic_write(path, "w", suffix=".html") as fh:
        fh.write("".join(parts))

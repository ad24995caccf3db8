import re

import numpy as np
import pytest

from gpgrasp.experiments.report import (
    contact_traces,
    normal_std_trace,
    points_trace,
    render_report,
    scene_figure,
    surface_trace,
    table_html,
)
from gpgrasp.objects import load_object
from gpgrasp.sensing import sample_surface
from gpgrasp.shape.gpis import GPIS
from gpgrasp.shape.meshing import plot_gpis, surface_mesh

from .browser import dump_dom, screenshot


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("report")
    cloud = sample_surface(load_object("sphere").mesh, 80, np.random.default_rng(0))
    gp = GPIS().fit(cloud.points, cloud.normals)
    surf = surface_mesh(gp, resolution=24)
    fig = scene_figure(
        [
            surface_trace(surf),
            normal_std_trace(surf),
            points_trace(gp.surface_points_m, "training points"),
            *contact_traces(cloud.points[:3], cloud.normals[:3], 0.02),
        ],
        title="sphere",
    )
    png = tmp / "shape.png"
    plot_gpis(gp, surf, png)
    page = tmp / "report.html"
    render_report(
        page,
        title="test report",
        figure=fig,
        sections=[("Shape", table_html([{"n_train": gp.n_train, "scale_m": gp.scale_}]))],
        images={"shape": png},
    )
    return page


def test_report_is_self_contained(report):
    text = report.read_text()
    assert "data:image/png;base64," in text
    assert not re.search(r"<script[^>]+src=['\"]https?:", text)  # no scripts from the network
    assert "<table>" in text and "n_train" in text


def test_report_loads_without_script_errors_and_draws_the_3d_view(report, tmp_path):
    dom = dump_dom(report)
    html_tag = re.search(r"<html[^>]*>", dom).group(0)
    assert "data-errors" not in html_tag, html_tag
    assert 'id="scene3d"' in dom and "gl-container" in dom  # plotly made its WebGL scene
    shot = screenshot(report, tmp_path / "shot.png")
    from PIL import Image

    img = np.asarray(Image.open(shot).convert("RGB")).astype(float)
    top = img[: img.shape[0] * 3 // 4]  # the 3D view sits in the upper part of the window
    assert top.std() > 10  # not a blank page
    colours = np.unique((top // 16).reshape(-1, 3), axis=0)
    assert len(colours) > 30  # a rendered surface has many shades


def test_the_browser_check_sees_a_script_error(tmp_path):
    page = tmp_path / "broken.html"
    render_report(page, title="broken", sections=[("bad", "<script>noSuchFunction();</script>")])
    html_tag = re.search(r"<html[^>]*>", dump_dom(page)).group(0)
    assert "noSuchFunction" in html_tag


def test_normal_std_trace_is_in_degrees_and_hidden_until_chosen():
    cloud = sample_surface(load_object("sphere").mesh, 60, np.random.default_rng(1))
    surf = surface_mesh(GPIS().fit(cloud.points, cloud.normals), resolution=20)
    tr = normal_std_trace(surf)
    np.testing.assert_allclose(tr.intensity, np.degrees(surf.vertex_attributes["normal_std"]))
    assert tr.visible == "legendonly"
    assert (
        normal_std_trace(surface_mesh(GPIS().fit(cloud.points, cloud.normals), 20, with_normal_std=False))
        is None
    )

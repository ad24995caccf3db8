import numpy as np
import pytest
import trimesh

from gpgrasp.objects import load_object
from gpgrasp.sensing import sample_surface
from gpgrasp.shape.gpis import GPIS
from gpgrasp.shape.meshing import export_surface, plot_gpis, surface_mesh


@pytest.fixture(scope="module")
def sphere_fit():
    mesh = load_object("sphere").mesh
    cloud = sample_surface(mesh, 150, np.random.default_rng(1))
    return GPIS().fit(cloud.points, cloud.normals), mesh


def test_surface_lies_on_the_true_sphere_with_outward_faces(sphere_fit):
    gp, true = sphere_fit
    surf = surface_mesh(gp, resolution=48)
    r = np.linalg.norm(surf.vertices - [0, 0, 0.05], axis=1)
    assert np.abs(r - 0.05).mean() < 1e-3
    assert surf.volume > 0 and surf.volume == pytest.approx(true.volume, rel=0.08)
    var = surf.vertex_attributes["variance"]
    assert var.shape == (len(surf.vertices),) and (var > 0).all()
    std = surf.vertex_attributes["normal_std"]
    np.testing.assert_allclose(std, gp.predict(surf.vertices, w_cov=True).normal_std)
    # the thin-plate gradient field is rough: its std grows like the square root of the distance
    # from the nearest observed normal, so only vertices next to a training point are sure
    assert std.shape == var.shape and np.isfinite(std).all() and (std > 0).all()
    assert std.min() < np.radians(25) < std.max()


def test_ply_export_keeps_variance_and_colours(sphere_fit, tmp_path):
    gp, _ = sphere_fit
    surf = surface_mesh(gp, resolution=32)
    path = tmp_path / "s.ply"
    export_surface(surf, path)
    back = trimesh.load(path, process=False)
    np.testing.assert_allclose(back.vertices, surf.vertices, atol=1e-6)
    raw = back.metadata["_ply_raw"]["vertex"]["data"]
    for prop in ("variance", "normal_std"):
        np.testing.assert_allclose(np.asarray(raw[prop]).ravel(), surf.vertex_attributes[prop], rtol=1e-6)
    assert back.visual.vertex_colors.shape == (len(surf.vertices), 4)
    export_surface(surf, tmp_path / "s.obj")
    assert (tmp_path / "s.obj").stat().st_size > 0
    with pytest.raises(ValueError, match=r"not '\.xyz'"):
        export_surface(surf, tmp_path / "s.xyz")


def test_figure_is_written(sphere_fit, tmp_path):
    gp, true = sphere_fit
    surf = surface_mesh(gp, resolution=24)
    path = tmp_path / "fig.png"
    plot_gpis(gp, surf, path, true_mesh=true)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

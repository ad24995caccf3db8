"""Depth images in: files, back-projection, the table, fusion, and the ``gpgrasp model`` command on
depth images rendered by gpgrasp's own virtual camera (:func:`gpgrasp.sensing.render_depth`)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from gpgrasp.cli import main
from gpgrasp.depth import (
    DepthOptions,
    DepthView,
    backproject,
    cloud_from_depth,
    find_table,
    load_depth,
    load_depth_views,
    load_intrinsics,
    load_mask,
    load_poses,
    save_depth_png,
    save_intrinsics,
    save_pose,
)
from gpgrasp.objects import load_object
from gpgrasp.sensing import CameraIntrinsics, look_at_pose, render_depth
from gpgrasp.shape.gpis import GPIS

K = CameraIntrinsics.from_fov(320, 240, 58.0)
TARGET = [0.0, 0.0, 0.06]


@pytest.fixture(scope="module")
def cylinder():
    return load_object("cylinder").mesh


@pytest.fixture(scope="module")
def on_table(cylinder):
    """The cylinder standing on a 40 x 40 cm table top (its top face at z = 0)."""
    table = trimesh.creation.box(extents=[0.4, 0.4, 0.02])
    table.apply_translation([0.0, 0.0, -0.01])
    return trimesh.util.concatenate([cylinder, table])


def pose(azimuth: float, elevation: float = 35.0) -> np.ndarray:
    return look_at_pose(TARGET, azimuth, elevation, 0.6)


def distance_to(mesh, points) -> np.ndarray:
    return np.abs(trimesh.proximity.signed_distance(mesh, points))


# ----------------------------------------------------------------------------------- files
def test_png_round_trip_back_projects_onto_the_cameras_points(tmp_path, cylinder):
    """Millimetre PNG, then back-projection: every point within 1 mm of the ray-cast one."""
    T = pose(30.0)
    img = render_depth(cylinder, T, K)
    save_depth_png(tmp_path / "d.png", img.depth)
    save_intrinsics(tmp_path / "K.json", K)
    save_pose(tmp_path / "T.json", T)
    z = load_depth(tmp_path / "d.png")
    K2, (T2,) = load_intrinsics(tmp_path / "K.json"), load_poses(tmp_path / "T.json")
    assert K2 == K
    np.testing.assert_allclose(T2, T)
    P, _ = backproject(z, K2, T2)
    assert len(P) == len(img.points) > 500
    err = np.linalg.norm(P - img.points, axis=1)  # the same pixels in the same (row-major) order
    assert err.max() < 1e-3 and err.mean() < 4e-4
    # the float .npy in metres is exact, and without a pose the points are in the camera frame
    np.save(tmp_path / "d.npy", img.depth)
    P_cam, _ = backproject(load_depth(tmp_path / "d.npy"), K)
    world2cam = np.linalg.inv(T)
    np.testing.assert_allclose(P_cam, img.points @ world2cam[:3, :3].T + world2cam[:3, 3], atol=1e-9)
    # a depth scale other than millimetres
    save_depth_png(tmp_path / "d4.png", img.depth, depth_scale=0.00025)
    P4, _ = backproject(load_depth(tmp_path / "d4.png", depth_scale=0.00025), K, T)
    assert np.linalg.norm(P4 - img.points, axis=1).max() < 2.5e-4


def test_intrinsics_and_pose_files_accept_their_documented_forms(tmp_path):
    (tmp_path / "K.json").write_text(
        json.dumps({"fx": 600, "fy": 610.5, "cx": 319.5, "cy": 239.5, "width": 640, "height": 480})
    )
    k = load_intrinsics(tmp_path / "K.json")
    assert (k.fx, k.fy, k.cx, k.cy, k.width, k.height) == (600.0, 610.5, 319.5, 239.5, 640, 480)
    Ts = [pose(0.0), pose(90.0)]
    (tmp_path / "rows.json").write_text(json.dumps(Ts[0].tolist()))
    (tmp_path / "list.json").write_text(json.dumps([T.tolist() for T in Ts]))
    np.testing.assert_allclose(load_poses(tmp_path / "rows.json")[0], Ts[0])
    np.testing.assert_allclose(np.array(load_poses(tmp_path / "list.json")), np.array(Ts))


@pytest.mark.parametrize(
    "doc, match",
    [
        ({"fx": 500, "fy": 500, "cx": 160, "width": 320, "height": 240}, "lacks cy"),
        ({"fx": -500, "fy": 500, "cx": 160, "cy": 120, "width": 320, "height": 240}, "fx must be > 0"),
        ({"fx": 500, "fy": 0, "cx": 160, "cy": 120, "width": 320, "height": 240}, "fy must be > 0"),
        ({"fx": 500, "fy": 500, "cx": 160, "cy": 120, "width": 320.5, "height": 240}, "width"),
        ({"fx": 500, "fy": 500, "cx": 160, "cy": 120, "width": 0, "height": 240}, "width"),
        ({"fx": "500", "fy": 500, "cx": 160, "cy": 120, "width": 320, "height": 240}, "fx must be"),
        ({"fx": 500, "fy": 500, "cx": 160, "cy": True, "width": 320, "height": 240}, "cy must be"),
        ([500, 500, 160, 120, 320, 240], "JSON object"),
    ],
)
def test_bad_intrinsics_name_the_file(tmp_path, doc, match):
    path = tmp_path / "K.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(ValueError, match=match) as info:
        load_intrinsics(path)
    assert str(path) in str(info.value)


def test_bad_depth_images_name_the_file(tmp_path):
    zero = tmp_path / "zero.png"
    save_depth_png(zero, np.zeros((240, 320)))
    with pytest.raises(ValueError, match="no reading") as info:
        load_depth(zero)
    assert str(zero) in str(info.value)
    np.save(tmp_path / "nan.npy", np.full((24, 32), np.nan))
    with pytest.raises(ValueError, match="no reading"):
        load_depth(tmp_path / "nan.npy")
    neg = np.full((24, 32), 0.5)
    neg[3, 7] = -0.1
    np.save(tmp_path / "neg.npy", neg)
    with pytest.raises(ValueError, match=r"negative depth .* \(u=7, v=3\)"):
        load_depth(tmp_path / "neg.npy")
    import imageio.v3 as iio

    iio.imwrite(tmp_path / "rgb.png", np.full((24, 32, 3), 9, dtype=np.uint8))
    with pytest.raises(ValueError, match="one channel"):
        load_depth(tmp_path / "rgb.png")
    iio.imwrite(tmp_path / "u8.png", np.full((24, 32), 9, dtype=np.uint8))
    with pytest.raises(ValueError, match="16-bit"):
        load_depth(tmp_path / "u8.png")
    (tmp_path / "junk.png").write_bytes(b"not a png")
    with pytest.raises(ValueError, match=r"junk\.png cannot be read"):
        load_depth(tmp_path / "junk.png")
    with pytest.raises(ValueError, match="does not exist"):
        load_depth(tmp_path / "none.png")


def test_size_mismatch_between_image_and_intrinsics_names_both(tmp_path, cylinder):
    save_depth_png(tmp_path / "d.png", render_depth(cylinder, pose(0.0), K).depth)
    small = CameraIntrinsics(width=160, height=120, fx=200.0, fy=200.0)
    save_intrinsics(tmp_path / "K.json", small)
    with pytest.raises(ValueError, match="320x240 pixels but intrinsics file") as info:
        load_depth_views([tmp_path / "d.png"], [tmp_path / "K.json"])
    assert str(tmp_path / "K.json") in str(info.value) and str(tmp_path / "d.png") in str(info.value)


def test_masks_and_pose_counts_are_checked(tmp_path, cylinder):
    save_depth_png(tmp_path / "d.png", render_depth(cylinder, pose(0.0), K).depth)
    save_intrinsics(tmp_path / "K.json", K)
    with pytest.raises(ValueError, match="needs their poses"):
        load_depth_views([tmp_path / "d.png"] * 2, [tmp_path / "K.json"])
    save_pose(tmp_path / "T.json", pose(0.0))
    with pytest.raises(ValueError, match="2 --cam2world files for 3"):
        load_depth_views([tmp_path / "d.png"] * 3, [tmp_path / "K.json"], [tmp_path / "T.json"] * 2)
    np.save(tmp_path / "m.npy", np.zeros((240, 320)))
    with pytest.raises(ValueError, match="marks no pixel"):
        load_mask(tmp_path / "m.npy", (240, 320))
    with pytest.raises(ValueError, match="is 320x240 pixels, the depth image 32x24"):
        load_mask(tmp_path / "m.npy", (24, 32))
    (tmp_path / "T.json").write_text(json.dumps(np.diag([1.0, 1.0, -1.0, 1.0]).tolist()))
    with pytest.raises(ValueError, match="proper rotation") as info:
        load_poses(tmp_path / "T.json")
    assert str(tmp_path / "T.json") in str(info.value)


# ----------------------------------------------------------------------------------- scenes
def test_the_table_is_found_and_removed(on_table, cylinder):
    T = pose(30.0)
    img = render_depth(on_table, T, K, noise=0.001, rng=np.random.default_rng(0))
    view = DepthView(depth=img.depth, intrinsics=K, cam2world=T)
    dc = cloud_from_depth([view], 1000, np.random.default_rng(1))
    assert dc.table.found
    assert abs(dc.table.normal @ [0, 0, 1]) > 0.9999 and abs(dc.table.offset) < 1e-3
    assert dc.counts["pixels"] > 5 * dc.counts["after_table"]  # most of the image was table
    assert len(dc.cloud) == 1000
    assert distance_to(cylinder, dc.cloud.points).max() < 5e-3  # 1 mm noise: 5 sigma
    assert dc.cloud.points[:, 2].min() > 1e-3
    # the normals face the camera and agree with the cylinder's
    eye = T[:3, 3]
    assert (np.einsum("ij,ij->i", dc.cloud.normals, eye - dc.cloud.points) > 0).all()
    # without table removal the table stays (it is the largest cluster)
    kept = cloud_from_depth([view], 1000, np.random.default_rng(1), DepthOptions(table="none"))
    assert not kept.table.found and (np.abs(kept.cloud.points[:, 2]) < 3e-3).mean() > 0.5


def test_a_mask_alone_cuts_the_object_out_and_no_table_is_claimed(on_table, cylinder):
    T = pose(30.0)
    img = render_depth(on_table, T, K)
    alone = render_depth(cylinder, T, K)
    mask = np.isfinite(alone.depth) & (np.abs(alone.depth - img.depth) < 1e-6)
    dc = cloud_from_depth([DepthView(img.depth, K, T, mask=mask)], 800, np.random.default_rng(0))
    assert not dc.table.found and "face of the object" in dc.table.reason  # the top disc, seen from above
    assert dc.counts["after_table"] == dc.counts["pixels"]
    assert distance_to(cylinder, dc.cloud.points).max() < 1e-3


def test_find_table_rejects_a_face_of_the_object(tmp_path):
    """A box seen alone: its largest face has the box behind it, so it is no table."""
    box = load_object("box").mesh
    T = look_at_pose([0, 0, 0.06], 10.0, 10.0, 0.5)
    img = render_depth(box, T, K)
    P, _ = backproject(img.depth, K, T)
    table = find_table(P, T[:3, 3][None], np.random.default_rng(0))
    assert not table.found and "face of the object" in table.reason


def test_two_views_fuse_into_one_cloud_of_both_sides(on_table, cylinder, tmp_path):
    Ts = [pose(0.0), pose(180.0)]
    views = []
    for i, T in enumerate(Ts):
        img = render_depth(on_table, T, K, noise=0.001, rng=np.random.default_rng(i))
        views.append(DepthView(img.depth, K, T))
    one = cloud_from_depth(views[:1], 1500, np.random.default_rng(0))
    both = cloud_from_depth(views, 1500, np.random.default_rng(0))
    assert both.table.found and distance_to(cylinder, both.cloud.points).max() < 5e-3
    wall1 = one.cloud.points[one.cloud.points[:, 2] < 0.115]  # the side wall, not the top disc
    x1, x2 = wall1[:, 0], both.cloud.points[:, 0]
    assert (x1 < -0.02).mean() < 0.01  # camera 1 at +x sees only its side of the wall
    assert 0.3 < (x2 < -0.02).mean() < 0.7 and 0.3 < (x2 > 0.02).mean() < 0.7
    # each normal faces the camera that saw it: outward on both sides
    radial = both.cloud.points[:, :2] / np.linalg.norm(both.cloud.points[:, :2], axis=1, keepdims=True)
    side = np.abs(both.cloud.points[:, 2] - 0.06) < 0.04
    assert np.median(np.einsum("ij,ij->i", both.cloud.normals[side, :2], radial[side])) > 0.95
    # a list of poses in one file fuses the same way
    for i, view in enumerate(views):
        save_depth_png(tmp_path / f"d{i}.png", view.depth)
    (tmp_path / "T.json").write_text(json.dumps([T.tolist() for T in Ts]))
    save_intrinsics(tmp_path / "K.json", K)
    loaded = load_depth_views(
        [tmp_path / "d0.png", tmp_path / "d1.png"], [tmp_path / "K.json"], [tmp_path / "T.json"]
    )
    assert [v.files["cam2world"] for v in loaded] == [str(tmp_path / "T.json")] * 2
    np.testing.assert_allclose(loaded[1].cam2world, Ts[1])


# ------------------------------------------------------------------------------------ the CLI
@pytest.fixture(scope="module")
def depth_files(tmp_path_factory, on_table):
    d = tmp_path_factory.mktemp("depth")
    save_intrinsics(d / "K.json", K)
    for i, az in enumerate((20.0, 200.0)):
        T = pose(az)
        img = render_depth(on_table, T, K, noise=0.002, rng=np.random.default_rng(10 + i))
        save_depth_png(d / f"d{i}.png", img.depth)
        save_pose(d / f"T{i}.json", T)
    return d


def test_model_command_on_a_depth_image(depth_files, cylinder, tmp_path, capsys):
    d = depth_files
    out = tmp_path / "m.npz"
    argv = ["model", d / "d0.png", "--intrinsics", d / "K.json", "--cam2world", d / "T0.json"]
    assert main([*map(str, argv), "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["view"] == "partial" and summary["noise_source"] == "estimated"
    assert 0.0008 < summary["noise_m"] < 0.0025  # 2 mm along the rays, seen along the normals
    assert summary["n_train"] <= 150
    gp = GPIS.load(out)
    meta = gp.meta_
    assert meta["source"] == "depth" and meta["view"] == "partial" and meta["frame"] == "world"
    assert meta["files"] == [
        {"depth": str(d / "d0.png"), "intrinsics": str(d / "K.json"), "cam2world": str(d / "T0.json")}
    ]
    assert meta["table"]["found"] and meta["depth_scale"] == 0.001
    assert gp.sigma == pytest.approx(summary["sigma"], rel=1e-4) and gp.sigma > 0.01
    # the model's surface passes through the seen side of the true cylinder (world frame)
    seen = render_depth(cylinder, pose(20.0), K).points
    seen = seen[seen[:, 2] > 0.01]
    assert np.median(np.abs(gp.surface_distance_m(seen))) < 2e-3


def test_model_command_fuses_two_depth_images(depth_files, tmp_path, capsys):
    d = depth_files
    argv = ["model", d / "d0.png", d / "d1.png", "--intrinsics", d / "K.json"]
    argv += ["--cam2world", d / "T0.json", "--cam2world", d / "T1.json", "--points", "600"]
    out = tmp_path / "m.npz"
    assert main([*map(str, argv), "--out", str(out), "--json"]) == 0
    meta = GPIS.load(out).meta_
    assert [f["depth"] for f in meta["files"]] == [str(d / "d0.png"), str(d / "d1.png")]
    assert len(meta["camera_poses"]) == 2 and meta["summary"]["n_raw"] == 600


@pytest.mark.parametrize(
    "extra, match",
    [
        (["--cam2world", "T0.json", "--cam2world", "T1.json"], "2 --cam2world files for 1"),
        (["--depth-scale", "0"], "--depth-scale"),
        (["--noise-m", "-1"], "--noise-m"),
        (["--mask", "K.json"], "unsupported format"),
    ],
)
def test_model_command_rejects_bad_depth_input(depth_files, tmp_path, capsys, extra, match):
    d = depth_files
    extra = [str(d / a) if a.endswith(".json") else a for a in extra]
    out = tmp_path / "m.npz"
    rc = main(["model", str(d / "d0.png"), "--intrinsics", str(d / "K.json"), *extra, "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and match in err and err.count("\n") == 1, err
    assert list(tmp_path.iterdir()) == []


def test_a_png_without_intrinsics_is_an_error(depth_files, tmp_path, capsys):
    rc = main(["model", str(depth_files / "d0.png"), "--out", str(tmp_path / "m.npz")])
    err = capsys.readouterr().err
    assert rc == 2 and "needs --intrinsics" in err and str(depth_files / "d0.png") in err

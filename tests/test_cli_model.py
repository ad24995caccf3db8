import json

import numpy as np
import pytest

from gpgrasp.cli import main
from gpgrasp.shape.gpis import GPIS


def test_model_command_writes_model_mesh_and_figure(tmp_path, capsys):
    out, mesh, fig = tmp_path / "m.npz", tmp_path / "s.ply", tmp_path / "f.png"
    rc = main(
        [
            "model",
            "cylinder",
            "--view",
            "partial",
            "--out",
            str(out),
            "--mesh",
            str(mesh),
            "--figure",
            str(fig),
            "--resolution",
            "32",
            "--json",
        ]
    )
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    for key in (
        "n_raw",
        "n_train",
        "filter_seconds",
        "fit_seconds",
        "surface_error_mm",
        "normal_error_deg",
        "var_seen",
        "var_unseen",
    ):
        assert key in summary
    assert summary["n_raw"] == 1000 and summary["n_train"] < 200
    assert summary["var_unseen"] > summary["var_seen"]
    gp = GPIS.load(out)
    assert gp.meta_["object"] == "cylinder" and len(gp.meta_["camera_poses"]) == 1
    assert mesh.stat().st_size > 0 and fig.stat().st_size > 0


def test_model_command_is_deterministic(tmp_path, capsys):
    for i in range(2):
        main(
            [
                "model",
                "sphere",
                "--view",
                "full",
                "--points",
                "300",
                "--seed",
                "4",
                "--out",
                str(tmp_path / f"m{i}.npz"),
                "--json",
            ]
        )
    a, b = GPIS.load(tmp_path / "m0.npz"), GPIS.load(tmp_path / "m1.npz")
    np.testing.assert_array_equal(a.X_, b.X_)


def test_model_command_reads_a_point_cloud(tmp_path, capsys):
    from gpgrasp.objects import load_object
    from gpgrasp.sensing import sample_surface, save_cloud

    cloud = sample_surface(load_object("box").mesh, 400, np.random.default_rng(0))
    save_cloud(tmp_path / "c.ply", cloud)
    assert main(["model", str(tmp_path / "c.ply"), "--out", str(tmp_path / "m.npz"), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["n_raw"] == 400 and "surface_error_mm" not in summary


@pytest.mark.parametrize(
    "argv, match",
    [
        (["model", "teapot"], "unknown object"),
        (["model", "missing.obj"], "does not exist"),
        (["model", "jug", "--noise", "-0.1"], "noise"),
        (["model", "jug", "--points", "2"], "points"),
        (["model", "jug", "--sigma", "-1"], "sigma"),
    ],
)
def test_bad_input_exits_2_and_writes_nothing(tmp_path, capsys, argv, match):
    out = tmp_path / "m.npz"
    rc = main([*argv, "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and match in err and err.count("\n") == 1
    assert list(tmp_path.iterdir()) == []


def test_unwritable_output_folder(tmp_path, capsys):
    rc = main(["model", "jug", "--out", str(tmp_path / "no" / "such" / "m.npz")])
    assert rc == 2 and "does not exist" in capsys.readouterr().err


def test_model_command_reports_skipped_filter_points(tmp_path, capsys):
    """Points the informative-point filter could not add are counted, with the reason, in the
    printed summary and in the saved model."""
    from gpgrasp.shape.selection import SKIP_REASON
    from twin_cloud import twin_cloud

    P, N, idx = twin_cloud()
    cloud, out = tmp_path / "twins.xyz", tmp_path / "m.npz"
    np.savetxt(cloud, np.hstack([P, N]))
    fixed = ["--sigma", "1e-8", "--noise-m", "none"]  # the noise estimate would raise sigma
    assert main(["model", str(cloud), *fixed, "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["filter_skipped"] == len(idx) and summary["filter_skip_reason"] == SKIP_REASON
    assert summary["filter_padded"] == 0
    recorded = GPIS.load(out).meta_["summary"]
    assert recorded["filter_skipped"] == len(idx) and recorded["filter_skip_reason"] == SKIP_REASON
    assert main(["model", str(cloud), *fixed, "--out", str(out)]) == 0
    assert f"filter_skip_reason: {SKIP_REASON}" in capsys.readouterr().out

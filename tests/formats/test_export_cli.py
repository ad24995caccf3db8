"""``gpgrasp export --format dexgraspbench``: the files it writes, and refusals that write nothing."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
import trimesh

from cylinder_grasps import cylinder_grasp
from gpgrasp._io import write_json
from gpgrasp.cli import main
from gpgrasp.formats.dexgraspbench import load_grasp
from gpgrasp.hands import Hand
from random_configs import random_configuration


@pytest.fixture(scope="module")
def allegro():
    return Hand.load("allegro")


def _configs(path, allegro, hand="allegro"):
    g = cylinder_grasp([180.0, 40.0, -40.0]).to_dict()
    rng = np.random.default_rng(0)
    cfg = replace(random_configuration(allegro, rng), hand=hand)
    entries = [
        {"index": 0, "grasp": g, "feasible": True, "seconds": 0.1, "configurations": [cfg.to_dict()]},
        {
            "index": 1,
            "grasp": g,
            "feasible": True,
            "seconds": 0.1,
            "configurations": [replace(cfg, collision=True).to_dict()],
        },
        {"index": 2, "grasp": g, "feasible": False, "seconds": 0.1, "configurations": []},
    ]
    write_json(path, {"schema": 1, "kind": "gpgrasp-configurations", "hand": hand, "grasps": entries})
    return cfg


def test_export_writes_grasps_and_object(allegro, tmp_path, capsys):
    configs = tmp_path / "configs.json"
    _configs(configs, allegro)
    box = tmp_path / "box.stl"
    trimesh.creation.box(extents=(0.05, 0.05, 0.1)).export(box)
    out = tmp_path / "dgb"
    argv = [
        "export",
        str(configs),
        "--format",
        "dexgraspbench",
        "--object",
        str(box),
        "--out",
        str(out),
        "--json",
    ]
    assert main(argv) == 0
    printed = capsys.readouterr()
    summary = json.loads(printed.out)
    assert summary["grasp_indices"] == [0] and summary["skipped"] == 2
    # planned at the default mu 0.8, above their judge's 0.6: said, and recorded
    assert summary["planned_mu"] == [0.8] and summary["judge_mu"] == 0.6
    assert "above DexGraspBench's 0.6" in printed.err and "--mu 0.6" in printed.err
    (npy,) = sorted((out / "grasps").glob("*.npy"))
    rec = load_grasp(npy)
    assert rec["obj_path"] == str((out / "object").absolute())
    info = json.loads((out / "object" / "info" / "simplified.json").read_text())
    assert info["mass"] == pytest.approx(0.1)
    assert info["mass"] / (info["density"] * info["scale"] ** 3) == pytest.approx(0.05 * 0.05 * 0.1)
    assert len(list((out / "object" / "urdf" / "meshes").glob("*.obj"))) == summary["pieces"] >= 1
    assert sorted(p.name for p in out.iterdir()) == ["grasps", "object"]  # no staging left
    # a second export into the same folder is refused, the first left as it was
    assert main(argv) == 2
    assert "exists" in capsys.readouterr().err
    # planned at their judge's friction: nothing to say
    doc = json.loads(configs.read_text())
    for e in doc["grasps"]:
        e["grasp"]["mu"] = 0.6
    configs.write_text(json.dumps(doc))
    assert main([*argv[:-2], str(tmp_path / "dgb06"), "--json"]) == 0
    printed = capsys.readouterr()
    assert json.loads(printed.out)["planned_mu"] == [0.6] and "note" not in printed.err


@pytest.mark.parametrize("case", ["barrett", "no-free", "missing"])
def test_export_refusals_write_nothing(allegro, tmp_path, capsys, case):
    configs = tmp_path / "configs.json"
    if case == "barrett":
        barrett = Hand.load("barrett")
        g = cylinder_grasp([180.0, 40.0, -40.0]).to_dict()
        cfg = random_configuration(barrett, np.random.default_rng(0), ("f1", "f2", "f3"))
        entries = [
            {"index": 0, "grasp": g, "feasible": True, "seconds": 0.1, "configurations": [cfg.to_dict()]}
        ]
        write_json(
            configs, {"schema": 1, "kind": "gpgrasp-configurations", "hand": "barrett", "grasps": entries}
        )
    elif case == "no-free":
        cfg = _configs(configs, allegro)
        doc = json.loads(configs.read_text())
        doc["grasps"] = doc["grasps"][1:]
        configs.write_text(json.dumps(doc))
    out = tmp_path / "dgb"
    argv = ["export", str(configs), "--format", "dexgraspbench", "--object", "cylinder", "--out", str(out)]
    before = sorted(tmp_path.rglob("*"))
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("gpgrasp: error:")
    assert {"barrett": "Allegro", "no-free": "collision-free", "missing": "configs.json"}[case] in err
    assert sorted(tmp_path.rglob("*")) == before


@pytest.mark.parametrize("case", ["model-alone", "no-model", "missing-model"])
def test_export_rehearsal_refusals_write_nothing(allegro, tmp_path, capsys, case):
    """``--model`` only with ``--rehearse``; ``--rehearse`` needs a GP model that exists."""
    configs = tmp_path / "configs.json"
    _configs(configs, allegro)  # names no model
    out = tmp_path / "dgb"
    argv = ["export", str(configs), "--format", "dexgraspbench", "--object", "cylinder", "--out", str(out)]
    argv += {
        "model-alone": ["--model", str(tmp_path / "model.npz")],
        "no-model": ["--rehearse"],
        "missing-model": ["--rehearse", "--model", str(tmp_path / "absent.npz")],
    }[case]
    before = sorted(tmp_path.rglob("*"))
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("gpgrasp: error:")
    assert {
        "model-alone": "only with --rehearse",
        "no-model": "names none",
        "missing-model": "does not exist",
    }[case] in err
    assert sorted(tmp_path.rglob("*")) == before


@pytest.mark.slow
def test_export_with_rehearsal_ranks_by_their_judge_on_the_gp(allegro, tmp_path, capsys, monkeypatch):
    """``--rehearse`` orders the grasps by their judge on the believed object (the model CONFIGS.json
    names, relative to it): those that pass first, ties as given; ``--grasps K`` exports the first
    K; every outcome is recorded."""
    from gpgrasp.execution.rehearsal import rehearse_dexgraspbench
    from gpgrasp.formats.configurations import save_configurations
    from gpgrasp.objects import load_object
    from gpgrasp.shape.modeling import ViewSpec, model_from_mesh
    from gpgrasp.synthesis import SynthesisOptions, synthesize_grasps

    monkeypatch.setenv("GPGRASP_CACHE_DIR", str(tmp_path / "cache"))
    obj = load_object("sphere")
    gp = model_from_mesh(obj.mesh, ViewSpec(view="partial"), rng=np.random.default_rng(2), evaluate=False).gp
    res = synthesize_grasps(
        gp,
        "allegro",
        table_z_obj=float(obj.mesh.bounds[0, 2]),
        options=SynthesisOptions(seeds=6, max_configurations=3),
        seed=2,
    )
    run = tmp_path / "run"
    run.mkdir()
    gp.save(run / "model.npz")
    save_configurations(run / "configs.json", res.grasps, allegro, model_path="model.npz")
    items = [(g.index, g.grasp, [next(c for c in g.configurations if not c.collision)]) for g in res.grasps]
    outcomes = rehearse_dexgraspbench("allegro", gp, items, workers=1)
    passed = [o["grasp"] for o in outcomes if o["successes"]]
    failed = [o["grasp"] for o in outcomes if not o["successes"]]
    assert passed, "no synthesized grasp passes on the believed sphere: the test says nothing"
    argv = ["export", str(run / "configs.json"), "--format", "dexgraspbench", "--object", "sphere", "--json"]
    assert main([*argv, "--out", str(tmp_path / "all"), "--rehearse"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["grasp_indices"] == passed + failed
    assert summary["rehearsal"]["passed"] == passed and summary["rehearsal"]["outcomes"] == outcomes
    assert main([*argv, "--out", str(tmp_path / "one"), "--rehearse", "--grasps", "1"]) == 0
    assert json.loads(capsys.readouterr().out)["grasp_indices"] == passed[:1]
    assert len(list((tmp_path / "one" / "grasps").glob("*.npy"))) == 1
    # without the rehearsal: the file's order
    assert main([*argv, "--out", str(tmp_path / "plain"), "--grasps", "1"]) == 0
    assert json.loads(capsys.readouterr().out)["grasp_indices"] == [g.index for g in res.grasps][:1]

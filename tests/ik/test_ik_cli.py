"""The stage end to end: configure_grasps, CONFIGS.json, ``gpgrasp ik`` and ``gpgrasp train-ik``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gpgrasp._io import read_json, write_json
from gpgrasp.cli import main
from gpgrasp.formats import CONFIGS_KIND, load_configurations, save_grasps
from gpgrasp.ik import (
    CollisionOptions,
    ConfigureOptions,
    HandConfiguration,
    IKModel,
    ScreenOptions,
    configure_grasps,
)


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    """The cylinder seen from one side, its GP model and planned grasps (files and objects)."""
    from gpgrasp.objects import load_object
    from gpgrasp.planning.planner import PlannerSettings, plan_grasps
    from gpgrasp.shape.modeling import ViewSpec, model_from_mesh

    folder = tmp_path_factory.mktemp("planned")
    res = model_from_mesh(
        load_object("cylinder").mesh, ViewSpec(view="partial"), rng=np.random.default_rng(0)
    )
    plan = plan_grasps(res.gp, PlannerSettings(starts=40), workers=1)
    assert plan.grasps, plan.reason
    res.gp.save(folder / "model.npz")
    save_grasps(folder / "grasps.json", plan)
    return folder, res.gp, plan


def _far_grasps(hand, fingers, synthetic_grasp, n=3):
    """Grasps the hand can realise exactly (its own grasp-like fingertips), 1 m away from the
    cylinder."""
    from gpgrasp.hands import GraspLike

    test = GraspLike(fingers=tuple(fingers))
    far = (1.0, 0.0, 0.5)
    return [synthetic_grasp(hand, fingers, seed, offset_m=far, grasp_like=test)[0] for seed in range(n)]


def _counts_add_up(r) -> bool:
    """Every refined candidate is kept or dropped for one reason (see GraspConfigurations)."""
    kept = sum(not c.collision for c in r.configurations)
    dropped = r.colliding + r.self_colliding + r.inaccurate + r.misaligned + r.duplicates
    return r.refined == kept + dropped


@pytest.mark.slow
def test_configure_grasps_finds_and_sorts_configurations(allegro, planned, synthetic_grasp):
    _, gp, _ = planned
    grasps = _far_grasps(allegro, allegro.contact_fingers, synthetic_grasp, n=6)
    for infeasible in ("skip", "refine"):
        screen = ScreenOptions(infeasible=infeasible, candidates=4)
        results = configure_grasps(grasps, allegro, gp, options=ConfigureOptions(screen=screen))
        found = [r for r in results if r.configurations]
        # the paper's test (f < 2) passes about half of the hand's own configurations
        assert len(found) >= (5 if infeasible == "refine" else 2)
        for r in results:
            assert r.assignments == 6 and _counts_add_up(r) and r.refined <= 4
            assert r.feasible == (r.feasible_assignments > 0)
            if infeasible == "skip" and not r.feasible:
                assert r.refined == 0
            ranks = [float(np.sum(c.error_after_m**2)) for c in r.configurations]
            assert len(ranks) <= 3  # max_configurations
            for c in r.configurations:
                assert isinstance(c, HandConfiguration) and not c.collision and c.grasp_index == r.index
                assert c.likelihood > 0 and c.depth_m == 0.0
                if infeasible == "skip":
                    assert c.min_mahalanobis < 2.0
                assert c.error_after_m.max() <= 0.005 and c.pad_angle_deg.max() <= 60.0
                allegro.check_joints(c.joints)
                tips, pads = allegro.fk(c.joints, c.fingers)
                tips_obj = tips[0] @ c.hand2obj[:3, :3].T + c.hand2obj[:3, 3]
                np.testing.assert_allclose(
                    np.linalg.norm(tips_obj - r.grasp.contacts_m, axis=1), c.error_after_m, atol=1e-9
                )
                cos = -np.sum((pads[0] @ c.hand2obj[:3, :3].T) * r.grasp.normals, axis=1)
                np.testing.assert_allclose(np.cos(np.radians(c.pad_angle_deg)), cos, atol=1e-9)
        assert np.median([r.best.error_after_m.max() for r in found]) < 1e-3


@pytest.mark.slow
def test_colliding_configurations_are_dropped_or_kept_flagged(allegro, planned):
    """On the planner's grasps of the cylinder the poses of eq. (24), unrefined, mostly hit the
    GP's object."""
    _, gp, plan = planned
    grasps = plan.grasps[:6]
    screen = ScreenOptions(candidates=4, samples=16, max_error_m=None, max_pad_angle_deg=None)
    opts = ConfigureOptions(screen=screen, refine=None)
    dropped = configure_grasps(grasps, allegro, gp, options=opts)
    flagged = ConfigureOptions(screen=screen, refine=None, collision=CollisionOptions(keep_colliding=True))
    kept = configure_grasps(grasps, allegro, gp, options=flagged)
    assert sum(r.colliding for r in dropped) > 0
    for a, b in zip(dropped, kept, strict=True):
        assert a.colliding == b.colliding and a.refined == b.refined
        assert _counts_add_up(a) and _counts_add_up(b)
        assert all(not c.collision for c in a.configurations)
        assert sum(c.collision for c in b.configurations) == b.colliding
        assert all(c.depth_m > 0 for c in b.configurations if c.collision)
        flags = [c.collision for c in b.configurations]
        assert flags == sorted(flags)  # the colliding ones come last
        assert (a.best is None) == (b.best is None)
        assert a.collision == (a.best is None and a.colliding > 0)
    unchecked = configure_grasps(
        grasps[:2],
        allegro,
        options=ConfigureOptions(screen=screen, refine=None, collision=CollisionOptions(check=False)),
    )
    assert all(r.colliding == 0 for r in unchecked)
    assert all(c.depth_m is None for r in unchecked for c in r.configurations)


@pytest.mark.slow
def test_table_plane_rejects_configurations_below_it(allegro, synthetic_grasp):
    """Exactly reachable grasps: found with the table below them, none with it above the contacts."""
    grasps = _far_grasps(allegro, allegro.contact_fingers, synthetic_grasp, n=4)
    top = max(float(g.contacts_m[:, 2].max()) for g in grasps)
    low = min(float(g.contacts_m[:, 2].min()) for g in grasps)
    screen = ScreenOptions(candidates=4, samples=16)
    opts = ConfigureOptions(screen=screen, collision=CollisionOptions(check=False))
    flagged = ConfigureOptions(screen=screen, collision=CollisionOptions(check=False, keep_colliding=True))
    below = configure_grasps(grasps, allegro, table_z_obj=low - 0.3, options=opts)
    above = configure_grasps(grasps, allegro, table_z_obj=top + 0.01, options=flagged)
    assert sum(r.best is not None for r in below) >= 3
    for r in above:
        assert r.best is None
        assert all(c.collision and c.depth_m > 0.01 for c in r.configurations)
    with pytest.raises(ValueError, match="table_z_obj must be finite"):
        configure_grasps(grasps, allegro, table_z_obj=float("inf"), options=opts)


@pytest.mark.slow
def test_a_planned_cylinder_grasp_gets_a_collision_free_allegro_configuration(allegro, planned):
    """End to end on the planner's grasps of the cylinder (partial view), checked independently:
    the fingertips on the contacts, the pads facing into the surface, the hand out of the GP's
    object (its signed distance) and above the table the cylinder stands on."""
    from gpgrasp.ik.collision import HandClearance, SignedDistanceGrid

    _, gp, plan = planned
    results = configure_grasps(
        plan.grasps[:10],
        allegro,
        gp,
        table_z_obj=0.0,
        options=ConfigureOptions(screen=ScreenOptions(max_configurations=1)),
    )
    found = [r for r in results if r.best is not None]
    assert found
    check = HandClearance(allegro, SignedDistanceGrid.from_gp(gp), 0.0, spacing_m=0.003)
    for r in found:
        c = r.best
        assert c.error_after_m.max() <= 0.005 and c.pad_angle_deg.max() <= 60.0
        other, pad, table = check.depth(c.joints, c.hand2obj, c.fingers)
        assert other <= 0.0015 and pad <= 0.01 and table <= 0.0015
        assert not allegro.self_collision(c.joints)[0]


@pytest.mark.slow
def test_cli_ik_writes_the_contract(tmp_path, capsys, planned, allegro, synthetic_grasp):
    folder, _, _ = planned
    doc = read_json(folder / "grasps.json")
    doc["grasps"] = doc["grasps"][:4]
    doc["grasps"] += [g.to_dict() for g in _far_grasps(allegro, allegro.contact_fingers, synthetic_grasp)]
    write_json(tmp_path / "grasps.json", doc)
    out, fig = tmp_path / "configs.json", tmp_path / "f.png"
    argv = ["ik", str(tmp_path / "grasps.json"), "--hand", "allegro", "--model", str(folder / "model.npz")]
    argv += ["--samples", "8", "--candidates", "2", "--table-z", "0.0"]
    rc = main([*argv, "--out", str(out), "--figure", str(fig), "--json"])
    printed = json.loads(capsys.readouterr().out)
    assert rc == 0 and fig.stat().st_size > 10_000
    assert len(printed["grasps"]) == len(doc["grasps"])
    for g in printed["grasps"]:
        assert {
            "feasible",
            "configurations",
            "fingertip_error_mm_before",
            "fingertip_error_mm_after",
            "collision",
            "seconds",
        } <= set(g)
    saved = read_json(out)
    assert saved["schema"] == 1 and saved["kind"] == CONFIGS_KIND and saved["hand"] == "allegro"
    assert saved["model"] == str(folder / "model.npz") and saved["grasps_file"] == str(
        tmp_path / "grasps.json"
    )
    for i, (entry, g_in) in enumerate(zip(saved["grasps"], doc["grasps"], strict=True)):
        assert entry["index"] == i and entry["grasp"] == g_in  # copied from GRASPS.json
        assert {"feasible", "seconds", "configurations"} <= set(entry)
        assert printed["grasps"][i]["configurations"] == len(entry["configurations"])
    last = printed["grasps"][-1]
    assert last["configurations"] > 0 and last["fingertip_error_mm_after"] < 1.0
    header, results = load_configurations(out)
    assert header["hand"] == "allegro" and len(results) == len(doc["grasps"])
    best = results[-1].best
    assert best.to_dict() == saved["grasps"][-1]["configurations"][0]
    # the text output
    rc = main([*argv, "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 0 and "allegro:" in text and "with collision-free configurations" in text


def test_cli_ik_errors(tmp_path, capsys, planned, synthetic_grasp, barrett, allegro):
    folder, _, _ = planned
    grasps, model = str(folder / "grasps.json"), str(folder / "model.npz")
    out = tmp_path / "c.json"

    def fails(*argv, match):
        rc = main(["ik", *argv, "--out", str(out)])
        err = capsys.readouterr().err
        assert rc == 2 and match in err, err
        assert not out.exists()

    from gpgrasp.ik.learning import MODELS_DIR

    fails(
        grasps,
        "--hand",
        "barrett",
        "--model",
        model,
        "--ik",
        str(MODELS_DIR / "allegro.npz"),
        match="is for hand 'allegro', not 'barrett'",
    )
    samples = tmp_path / "s.npz"
    barrett.sample(10, 0, progress=False).save(samples)
    fails(
        grasps,
        "--hand",
        "barrett",
        "--model",
        model,
        "--ik",
        str(samples),
        match="holds a gpgrasp 'hand_samples'",
    )
    fails(
        grasps,
        "--hand",
        "barrett",
        "--model",
        str(samples),
        match="holds a gpgrasp 'hand_samples', not a 'gpis'",
    )
    four = tmp_path / "four.json"
    write_json(
        four,
        {"kind": "gpgrasp-grasps", "grasps": [synthetic_grasp(allegro, allegro.fingers, 0)[0].to_dict()]},
    )
    fails(str(four), "--hand", "barrett", "--model", model, match="4 contacts do not fit hand 'barrett'")
    fails(
        str(four),
        "--hand",
        "allegro",
        "--model",
        model,
        match="no built-in IK model for hand 'allegro' with fingers",
    )
    g, _, _ = synthetic_grasp(barrett, barrett.contact_fingers, 0)
    d = g.to_dict()
    d["contacts_m"][2] = d["contacts_m"][0]
    bad = tmp_path / "same.json"
    write_json(bad, {"kind": "gpgrasp-grasps", "grasps": [d]})
    fails(str(bad), "--hand", "barrett", "--model", model, match="grasp 0: contacts 0 and 2 coincide")
    wrong = tmp_path / "wrong.json"
    write_json(wrong, {"kind": "gpgrasp-configurations", "grasps": []})
    fails(str(wrong), "--hand", "barrett", "--model", model, match="is not a gpgrasp grasps file")
    d_nan = g.to_dict()
    d_nan["contacts_m"][1][0] = float("nan")
    (tmp_path / "nan.json").write_text(json.dumps({"kind": "gpgrasp-grasps", "grasps": [d_nan]}))
    fails(
        str(tmp_path / "nan.json"), "--hand", "barrett", "--model", model, match="contacts_m must be finite"
    )


def test_four_fingers(allegro, synthetic_grasp):
    """k = 4 (Allegro, every finger): 24 assignments; a small model trained here.

    In the 10-D query space of four contacts the paper's f_i < 2 passes few of the hand's own
    configurations; f_i < 4 passes about as many as f_i < 2 does in the 6-D space of three."""
    from gpgrasp.ik.learning import TrainRecipe, train_ik

    model = train_ik(
        allegro, TrainRecipe(samples=6000, components=6, fingers=allegro.fingers, seed=1), progress=False
    )
    assert model.k == 4 and len(model.joint_index) == 16 and model.means.shape[1] == 16 + 4 + 6
    grasps = [synthetic_grasp(allegro, allegro.fingers, s)[0] for s in range(6)]
    options = ConfigureOptions(screen=ScreenOptions(feasible_f=4.0), collision=CollisionOptions(check=False))
    results = configure_grasps(grasps, allegro, ik_model=model, options=options)
    assert all(r.assignments == 24 for r in results)
    found = [r.best for r in results if r.best is not None]
    assert found and max(c.error_after_m.max() for c in found) < 1e-3


def test_cli_train_ik(tmp_path, capsys):
    out = tmp_path / "tiny.npz"
    argv = [
        "train-ik",
        "--hand",
        "barrett",
        "--samples",
        "3000",
        "--m-grid",
        "2:6:2",
        "--bic-samples",
        "1000",
    ]
    rc = main([*argv, "--seed", "3", "--out", str(out), "--json"])
    res = json.loads(capsys.readouterr().out)
    assert rc == 0 and out.is_file() and (tmp_path / "tiny-bic.png").stat().st_size > 5000
    m = IKModel.load(out)
    assert res["n_components"] == m.n_components and set(res["bic"]) == {"2", "4", "6"}
    assert m.meta["command"].startswith("gpgrasp train-ik --hand barrett --samples 3000 --components auto")
    assert m.meta["seed"] == 3 and m.meta["n_train"] == 1200 and m.meta["n_test"] == 1800
    rc = main(["train-ik", "--hand", "barrett", "--components", "few", "--out", str(out)])
    assert rc == 2 and "--components must be 'auto' or an integer" in capsys.readouterr().err
    rc = main(["train-ik", "--hand", "barrett", "--m-grid", "9:3:1", "--out", str(out)])
    assert rc == 2 and "--m-grid must be" in capsys.readouterr().err
    rc = main(["train-ik", "--hand", "barrett", "--out", str(tmp_path / "no" / "m.npz")])
    assert rc == 2 and "does not exist" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("flags", "expected"),
    [
        (["--pad-angle", "60"], {"max_pad_angle_deg": 60.0}),
        (["--max-radius", "0.1"], {"max_radius_m": 0.1}),
        (["--max-radius", "0"], {"max_radius_m": None}),
        (["--hold-fraction", "0.5"], {"hold_fraction": 0.5}),
        (["--hold-fraction", "0"], {"hold_fraction": None}),
        (["--fingers", "thumb,index,ring"], {"fingers": ["thumb", "index", "ring"]}),
    ],
)
def test_train_ik_records_every_grasp_like_flag_as_given(tmp_path, capsys, flags, expected):
    """Tiny training sizes: what is checked is the recipe, not the model."""
    import shlex

    from gpgrasp.cli import build_parser
    from gpgrasp.hands.grasp_like import GraspLike

    out = tmp_path / "gl.npz"
    hand = "allegro" if "--fingers" in flags else "barrett"
    argv = ["train-ik", "--hand", hand, "--samples", "100", "--components", "2", "--bic-samples", "40"]
    assert main([*argv, "--grasp-like", *flags, "--out", str(out), "--json"]) == 0
    capsys.readouterr()
    meta = IKModel.load(out).meta
    default = ["thumb", "index", "middle"] if hand == "allegro" else ["f1", "f2", "f3"]
    want = {**GraspLike().to_dict(), "fingers": default, **expected}
    assert meta["recipe"]["grasp_like"] == want
    assert meta["sampling"]["test"] == want  # the test the samples passed is the one asked for
    # the recorded command line, parsed again, asks for the same test
    args = build_parser().parse_args(shlex.split(meta["command"])[1:])
    assert (args.pad_angle, args.max_radius or None, args.hold_fraction or None) == (
        want["max_pad_angle_deg"],
        want["max_radius_m"],
        want["hold_fraction"],
    )

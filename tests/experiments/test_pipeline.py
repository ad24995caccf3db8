"""`gpgrasp run`: quick defaults lift the cylinder and write every file; a seed is a result; bad input."""

import json
from types import SimpleNamespace

import pytest

from gpgrasp.cli import main

pytestmark = pytest.mark.slow  # a module fixture runs a whole pipeline (make test-fast skips it)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("run")
    out = []
    for name in ("a", "b"):
        folder = base / name
        # capsys is function-scoped: read the printed summary from summary.json instead
        assert main(["run", "cylinder", "--quick", "--out", str(folder), "--json"]) == 0
        out.append((folder, json.loads((folder / "summary.json").read_text())))
    return out


def test_quick_run_lifts_the_cylinder_and_writes_every_file(runs):
    folder, summary = runs[0]
    assert summary["best_success_rate"] == pytest.approx(summary["best_grasp"]["success_rate"])
    assert summary["best_success_rate"] > 0  # at least one trial lifted the object
    listed = set(summary["files"])
    expected = {
        "model.npz", "surface.ply", "shape.png", "grasps.json", "grasps.png", "configs.json",
        "hand.png", "trials.json", "animation.html", "report.html", "summary.json",
    }  # fmt: skip
    assert expected <= listed
    assert listed == {p.name for p in folder.iterdir()}
    for name in listed:
        assert (folder / name).stat().st_size > 0, name
    for stage in ("model", "plan", "configure", "execute"):
        assert summary["stages"][stage]["seconds"] > 0
    assert summary["stages"]["configure"]["realizable"] >= 1
    trials = json.loads((folder / "trials.json").read_text())
    assert {r["controller"] for r in trials["results"]} == {"uncertainty", "position"}
    assert not list(folder.parent.glob(".*.tmp"))  # the temporary folder was renamed into place


def _without_times(summary: dict) -> dict:
    s = {k: v for k, v in summary.items() if k not in ("out", "stages")}
    stages = summary["stages"].items()
    s["stages"] = {name: {k: v for k, v in st.items() if "second" not in k} for name, st in stages}
    return s


def test_the_same_seed_gives_the_same_summary(runs):
    (_, a), (_, b) = runs
    assert _without_times(a) == _without_times(b)


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["run", "no-such-object"], "no-such-object"),
        (["run", "cylinder", "--s-thresh", "-1"], "--s-thresh"),
        (["run", "cylinder", "--hand", "no-hand"], "no-hand"),
        (["run", "cylinder", "--starts", "0"], "--starts"),
        (["run", "cylinder", "--distance", "-1"], "--distance"),
        (["demo", "--noise", "-0.01"], "--noise"),
        (["run", "cylinder", "--mu", "0"], "--mu"),
        (["run", "cylinder", "--normal-turn", "200"], "--normal-turn"),
        (["run", "cylinder", "--rehearse", "-1"], "--rehearse"),
    ],
)
def test_bad_input_exits_2_with_one_line_and_writes_nothing(tmp_path, capsys, argv, match):
    out = tmp_path / "result"
    assert main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert match in err and len(err.splitlines()) == 1
    assert not out.exists() and not list(tmp_path.iterdir())


def test_an_unwritable_result_folder_is_refused(tmp_path, capsys):
    assert main(["run", "cylinder", "--out", str(tmp_path / "missing" / "out")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_the_runs_friction_reaches_the_hand_routes_synthesis():
    """``gpgrasp run --mu`` plans the contacts and synthesizes the hand route at that friction."""
    from gpgrasp.cli import _pipeline_from_args, build_parser
    from gpgrasp.experiments.pipeline import _Stages, synthesis_options
    from gpgrasp.synthesis import SynthesisOptions

    assert synthesis_options(mu=0.6).mu == 0.6
    assert synthesis_options(s_thresh=0.05).mu == SynthesisOptions().mu
    with pytest.raises(ValueError, match="mu"):
        synthesis_options(mu=-0.1)
    # from the command line: --mu and --normal-turn reach the hand route's options
    args = build_parser().parse_args(["run", "cylinder", "--mu", "0.6", "--normal-turn", "25"])
    cfg = _pipeline_from_args(args)
    assert (cfg.mu, cfg.normal_turn_deg) == (0.6, 25.0)
    opts = _Stages._synthesis_options(SimpleNamespace(cfg=cfg, s_thresh=cfg.s_thresh))
    assert (opts.mu, opts.max_normal_spread_deg) == (0.6, 25.0)
    plain = _pipeline_from_args(build_parser().parse_args(["run", "cylinder"]))
    opts = _Stages._synthesis_options(SimpleNamespace(cfg=plain, s_thresh=plain.s_thresh))
    assert (opts.mu, opts.max_normal_spread_deg) == (0.8, SynthesisOptions().max_normal_spread_deg)


def test_a_rehearsed_run_executes_its_best_rehearsed_grasps(tmp_path, monkeypatch):
    """``--rehearse N``: the first realizable grasps (more than --grasps kept) are rehearsed N times
    on the believed object, and the executed ones are the best rehearsed, in that order."""
    monkeypatch.setenv("GPGRASP_CACHE_DIR", str(tmp_path / "cache"))
    folder = tmp_path / "reh"
    # seed 1: 23 syntheses pass on its view; seed 0's passed 2-3 by the machine's floating point,
    # too few to leave anything to rehearse beyond --grasps 2
    argv = ["run", "cylinder", "--quick", "--seed", "1", "--rehearse", "1", "--grasps", "2"]
    argv += ["--controller", "uncertainty"]
    assert main([*argv, "--out", str(folder), "--json"]) == 0
    summary = json.loads((folder / "summary.json").read_text())
    reh = summary["stages"]["rehearse"]
    assert reh["seconds"] > 0 and reh["trials"] == 1 and 2 < reh["grasps"] <= 12
    rates = {o["grasp"]: o["successes"] / o["trials"] for o in reh["outcomes"]}
    assert sorted(rates) == sorted(reh["order"])
    assert [rates[g] for g in reh["order"]] == sorted(rates.values(), reverse=True)
    trials = json.loads((folder / "trials.json").read_text())
    assert sorted({r["grasp"] for r in trials["results"]}) == sorted(reh["order"][:2])

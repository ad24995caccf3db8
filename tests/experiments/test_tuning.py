"""`gpgrasp tune-controllers` (issue 13): the same budget for both controllers, seeded candidates,
a resumable run that gives the same gains, and bad input refused before anything is written."""

import contextlib
import io
import json
import shutil

import pytest

from gpgrasp.cli import main
from gpgrasp.execution.controller import ControllerParams
from gpgrasp.experiments.executor import LocalPool
from gpgrasp.experiments.reproduce import ExperimentGrid, Profile, _check_not_tuned_on
from gpgrasp.experiments.tuning import (
    SEARCH_SPACE,
    TuneProfile,
    candidate_params,
    score_candidates,
    tune_controllers,
    tune_profile,
)
from gpgrasp.formats.gains import load_gains, save_gains

TINY = TuneProfile(candidates=2, trials=1, grasps=1, starts=24, max_tried=8)
CYLINDER = [("cylinder", "cylinder")]


def cli(argv) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = main([str(a) for a in argv])
        except SystemExit as exc:
            rc = exc.code
    return rc, out.getvalue(), err.getvalue()


# ----------------------------------------------------------------------------- the candidates
def test_both_controllers_get_the_same_number_of_seeded_candidates_in_their_ranges():
    for ctl, space in SEARCH_SPACE.items():
        a, b = candidate_params(ctl, 9, seed=4), candidate_params(ctl, 9, seed=4)
        assert a == b and len(a) == 9  # the same seed, the same candidates
        assert candidate_params(ctl, 9, seed=5)[1:] != a[1:]
        for cand in a[1:]:
            assert set(cand) == set(space)
            assert all(lo <= cand[k] <= hi for k, (lo, hi) in space.items()), cand
            ControllerParams.from_dict(cand)  # every candidate is a valid parameter set
    d = ControllerParams()
    (pos,) = candidate_params("position", 1, 0)
    assert pos == {"k_iso": d.isotropic_gain, "k_i": 0.0, "stop_force_n": 0.5, "grip_gain": 0.02}
    assert pos["k_iso"] == pytest.approx(6.0)  # the defaults' gain exactly: their results again
    assert candidate_params("uncertainty", 1, 0) == [
        {"alpha_p": d.alpha_p, "alpha_f": d.alpha_f, "grip_gain": d.grip_gain}
    ]


def _rec(ctl, i, success, disturbance=False, label="cylinder"):
    return {
        "cell": {"controller": ctl, "candidate": i, "label": label},
        "result": {
            "success": success,
            "disturbance_success": disturbance,
            "reason": None if success else "x",
        },
    }


def test_the_winner_has_most_successes_then_most_disturbance_successes_then_the_lower_index():
    cands = {"uncertainty": [{"alpha_p": 1e-4}, {"alpha_p": 2e-4}, {"alpha_p": 3e-4}]}
    recs = [_rec("uncertainty", 0, True), _rec("uncertainty", 0, False)]
    recs += [_rec("uncertainty", 1, True, True), _rec("uncertainty", 1, False)]
    recs += [_rec("uncertainty", 2, True, True), _rec("uncertainty", 2, False)]
    scored, winners = score_candidates(recs, cands)
    assert winners["uncertainty"]["index"] == 1  # ties with 2 on both counts: the lower index
    row = scored["uncertainty"][0]
    assert (row["successes"], row["trials"], row["failures"]) == (1, 2, {"x": 1})
    lo, hi = row["wilson95_percent"]
    assert lo == pytest.approx(9.45, abs=0.01) and hi == pytest.approx(90.55, abs=0.01)  # Wilson, 1 of 2


# ----------------------------------------------------------------------------- bad input
def test_unknown_profile_and_bad_budgets_are_value_errors():
    with pytest.raises(ValueError, match="unknown tuning profile 'fast'"):
        tune_profile("fast")
    with pytest.raises(ValueError, match="candidates"):
        tune_profile("quick", candidates=0)
    with pytest.raises(ValueError, match="trials"):
        TuneProfile(candidates=2, trials=-1, grasps=1)
    assert tune_profile("quick", candidates=3).candidates == 3


@pytest.mark.parametrize(
    "argv, names",
    [
        (["--profile", "fast"], ["fast"]),
        (["--candidates", "-2"], ["--candidates"]),
        (["--trials", "0"], ["--trials"]),
        (["--grasps", "-1"], ["--grasps"]),
    ],
)
def test_tune_command_refuses_bad_input_in_one_line_and_writes_nothing(tmp_path, argv, names):
    out = tmp_path / "tuned"
    rc, _, err = cli(["tune-controllers", *argv, "--out", out])
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and lines[0].startswith("gpgrasp: error: "), err
    assert any(n in lines[0] for n in names), lines[0]
    assert not out.exists()


def _gains_doc(**tuning_set):
    return {
        "controllers": {"uncertainty": {"alpha_f": 0.05}, "position": {"k_iso": 4.0, "k_i": 2.0}},
        "tuning_set": {"sources": ["cylinder"], "azimuths_deg": [30.0], **tuning_set},
    }


@pytest.mark.parametrize(
    "text, says",
    [
        (None, "does not exist"),
        ("{not json", "gains file"),
        (json.dumps({"kind": "gpgrasp-grasps", "schema": 1}), "not a gpgrasp gains file"),
        (json.dumps({"kind": "gpgrasp-controller-gains", "schema": 7, "controllers": {}}), "schema 7"),
        (
            json.dumps({"kind": "gpgrasp-controller-gains", "schema": 1, "controllers": {"pid": {}}}),
            "unknown controller 'pid'",
        ),
        (
            json.dumps(
                {"kind": "gpgrasp-controller-gains", "schema": 1, "controllers": {"position": {"k_i": -1}}}
            ),
            "k_i",
        ),
        (
            json.dumps(
                {"kind": "gpgrasp-controller-gains", "schema": 1, "controllers": {"position": {"kp": 1}}}
            ),
            "unknown controller parameter",
        ),
    ],
)
def test_reproduce_refuses_a_bad_gains_file_in_one_line_and_writes_nothing(tmp_path, text, says):
    path = tmp_path / "gains.json"
    if text is not None:
        path.write_text(text)
    out = tmp_path / "rep"
    rc, _, err = cli(["reproduce", "--quick", "--gains", path, "--out", out])
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and str(path) in lines[0] and says in lines[0], err
    assert not out.exists()


def test_gains_round_trip_and_evaluation_on_the_tuning_set_is_refused(tmp_path):
    save_gains(tmp_path / "g.json", _gains_doc())
    doc = load_gains(tmp_path / "g.json")
    assert doc["controllers"]["position"] == {"k_iso": 4.0, "k_i": 2.0}
    with pytest.raises(ValueError, match="tuned on cylinder"):
        _check_not_tuned_on(doc, [("cylinder", "cylinder")], {"cylinder": 120.0})
    with pytest.raises(ValueError, match="azimuths"):
        _check_not_tuned_on(doc, [("box", "box")], {"box": 30.0})
    _check_not_tuned_on(doc, [("box", "box")], {"box": 120.0})


def test_a_work_folder_of_other_settings_is_refused(tmp_path):
    grid = ExperimentGrid(CYLINDER, Profile(starts=4, trials=1), tmp_path / "work", executor=LocalPool(1))
    grid.bind({"seed": 0, "params": {}})
    grid.bind({"seed": 0, "params": {}})  # the same: fine
    with pytest.raises(ValueError, match="other settings \\(params\\)"):
        grid.bind({"seed": 0, "params": {"position": {"k_i": 1.0}}})


# ----------------------------------------------------------------------------- a tiny run
@pytest.mark.slow
def test_a_tuning_run_resumes_to_the_same_gains_and_the_same_seed_gives_the_same_gains(tmp_path):
    first = tune_controllers(tmp_path / "a", profile=TINY, seed=3, objects=CYLINDER, executor=LocalPool(2))
    trials = 2 * TINY.candidates * TINY.trials * first["tuning_set"]["grasps"]["cylinder/allegro"]
    assert first["trials"] == trials >= 4
    for ctl in SEARCH_SPACE:
        assert len(first["candidates"][ctl]) == TINY.candidates  # the same budget for both
        assert {c["trials"] for c in first["candidates"][ctl]} == {trials // 4}
    # kill part-way: drop the last two tuning trials and leave a line cut short
    shutil.copytree(tmp_path / "a", tmp_path / "b")
    cells = tmp_path / "b" / "work" / "cells.jsonl"
    lines = cells.read_text().splitlines(keepends=True)
    assert sum(ln.startswith('{"key": "tune/') for ln in lines) == trials
    cells.write_text("".join(lines[:-2]) + lines[-2][:40])
    (tmp_path / "b" / "gains.json").unlink()
    resumed = tune_controllers(tmp_path / "b", profile=TINY, seed=3, objects=CYLINDER, executor=LocalPool(2))
    assert len(cells.read_text().splitlines()) == len(lines)  # the two trials again, nothing twice
    fresh = tune_controllers(tmp_path / "c", profile=TINY, seed=3, objects=CYLINDER, executor=LocalPool(2))
    for doc in (resumed, fresh):
        assert doc["controllers"] == first["controllers"]
        assert doc["candidates"] == first["candidates"]
    assert load_gains(tmp_path / "b" / "gains.json")["controllers"] == first["controllers"]
    with pytest.raises(ValueError, match="other settings"):  # another seed into the same folder
        tune_controllers(tmp_path / "a", profile=TINY, seed=4, objects=CYLINDER, executor=LocalPool(1))

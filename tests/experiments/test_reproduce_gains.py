"""`reproduce --gains` on a small profile: the tuned values reach the trials and the output, and
Tables 6 and 7 and the failure table are filled, every rate with its Wilson interval."""

import csv
import json

import pytest

from gpgrasp.experiments.executor import LocalPool
from gpgrasp.experiments.reproduce import Profile, reproduce

pytestmark = pytest.mark.slow  # a whole (tiny) pipeline

TINY = Profile(starts=24, trials=1, hands=("allegro",), s_thresholds=(0.03,), ik_test=400, shared=False)
GAINS = {
    "schema": 1,
    "kind": "gpgrasp-controller-gains",
    "controllers": {"uncertainty": {"alpha_f": 0.05}, "position": {"k_iso": 4.0, "k_i": 2.0}},
    "procedure": {"search": "by hand, for this test"},
    "tuning_set": {"objects": ["jug"], "sources": ["jug"], "azimuths_deg": [30.0], "seed": 1},
}


def test_a_small_reproduction_with_gains_fills_every_table_with_intervals(tmp_path):
    summary = reproduce(
        tmp_path, profile=TINY, objects=[("cylinder", "cylinder")], gains=GAINS, executor=LocalPool(2)
    )
    assert summary["tuning"] == GAINS and summary["azimuths_deg"] == {"cylinder": 120.0}
    assert summary["controller_params"]["position"]["k_i"] == 2.0
    assert summary["controller_params"]["uncertainty"]["alpha_f"] == 0.05
    for name in ("table6", "table7", "failures"):
        assert summary["tables"][name]["filled"], name
    with open(tmp_path / "table7.csv", newline="") as fh:
        rows = {r["object"]: r for r in csv.DictReader(fh)}
    assert set(rows) == {"cylinder", "all objects"}
    for r in rows.values():
        for ctl in ("unc.", "pos."):
            assert r[f"allegro {ctl} 95% CI"].startswith("["), r
    assert rows["all objects"]["paper unc. %"] == "40-63" and rows["all objects"]["paper pos. %"] == "10-17"
    with open(tmp_path / "table6.csv", newline="") as fh:
        assert all(r["allegro 95% CI"].startswith("[") for r in csv.DictReader(fh))
    protocol = summary["protocol"]
    assert protocol["trials"] >= 2 and set(protocol["per_object_stable_percent"]) == {"cylinder"}
    cells = [json.loads(ln) for ln in (tmp_path / "work" / "cells.jsonl").read_text().splitlines()]
    trials = [c["cell"] for c in cells if c["key"].startswith("trial/")]
    assert trials and all(
        c["settings"]["controller"]["k_i"] == (2.0 if c["controller"] == "position" else 0.0) for c in trials
    )
    with pytest.raises(ValueError, match="other settings"):  # untuned into the tuned run's folder
        reproduce(tmp_path, profile=TINY, objects=[("cylinder", "cylinder")], executor=LocalPool(1))


def test_the_hand_route_synthesizes_the_grasps_and_follows_the_gains(tmp_path):
    """Gains tuned on the hand-aware route make the reproduction synthesize its grasps (the cell's
    variance bound on every pad), record the route, and refuse another one."""
    hand_gains = {**GAINS, "procedure": {**GAINS["procedure"], "planner": "hand"}}
    with pytest.raises(ValueError, match="tuned on the hand route"):
        reproduce(tmp_path / "x", profile=TINY, objects=[("cylinder", "cylinder")], gains=hand_gains,
                  planner="contact", executor=LocalPool(1))  # fmt: skip
    assert not (tmp_path / "x").exists()
    summary = reproduce(
        tmp_path / "hand",
        profile=TINY,
        objects=[("cylinder", "cylinder")],
        gains=hand_gains,
        executor=LocalPool(2),
    )
    assert summary["profile"]["planner"] == "hand" and summary["tables"]["table7"]["filled"]
    cells = [json.loads(ln) for ln in (tmp_path / "hand" / "work" / "cells.jsonl").read_text().splitlines()]
    (select,) = [c for c in cells if c["key"].startswith("select/")]
    assert select["cell"]["planner"] == "hand" and select["result"]["synthesis"]["passed"] >= 1, select
    from gpgrasp.formats.configurations import load_configurations

    _, results = load_configurations(select["cell"]["configs"])
    chosen = [r for r in results if r.best is not None]
    assert chosen and all(float(r.grasp.variances.max()) <= 0.03 + 1e-6 for r in chosen)
    with pytest.raises(ValueError, match="planner"):
        Profile(starts=4, trials=1, planner="paper")

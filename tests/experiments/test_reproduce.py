"""`reproduce` on a small profile: every table has every row and column, every figure is written."""

import csv
import json

import pytest

from gpgrasp.experiments.executor import LocalPool
from gpgrasp.experiments.reproduce import Profile, reproduce

pytestmark = pytest.mark.slow  # a module fixture runs a whole pipeline (make test-fast skips it)

TINY = Profile(starts=24, trials=1, hands=("allegro",), s_thresholds=(0.03,), ik_test=400, shared=False)


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    out = tmp_path_factory.mktemp("repro")
    summary = reproduce(out, profile=TINY, objects=[("cylinder", "cylinder")], executor=LocalPool(2))
    return out, summary


def test_every_table_is_filled_and_written(reproduced):
    out, summary = reproduced
    assert set(summary["tables"]) == {"table3", "table4", "table5", "table6", "table7", "failures"}
    for name, info in summary["tables"].items():
        assert info["rows"] >= 1 and info["filled"], name
        text = (out / f"{name}.md").read_text()
        assert "machine" in text.lower() and "seed" in text.lower()
        with open(out / f"{name}.csv", newline="") as fh:
            rows = list(csv.DictReader(fh))
        assert len(rows) == info["rows"]
        assert all(v not in (None, "") for r in rows for v in r.values()), name


def test_every_figure_is_written(reproduced):
    out, _summary = reproduced
    for fig in ("fig4", "fig5", "fig6", "fig7", "fig8", "fig12"):
        path = out / f"{fig}.png"
        assert path.stat().st_size > 5000, fig
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_rerun_skips_every_finished_cell(reproduced):
    out, summary = reproduced
    lines = (out / "work" / "cells.jsonl").read_text().splitlines()
    again = reproduce(out, profile=TINY, objects=[("cylinder", "cylinder")], executor=LocalPool(2))
    assert (out / "work" / "cells.jsonl").read_text().splitlines() == lines  # nothing run twice
    assert again["tables"] == summary["tables"]


def test_the_summary_counts_misses_and_fingers_stopped_short_apart(reproduced):
    out, summary = reproduced
    p = summary["protocol"]
    n = p["trials"]
    assert n >= 1
    causes: dict = {}
    for rec in map(json.loads, (out / "work" / "cells.jsonl").read_text().splitlines()):
        if rec["key"].startswith("trial/") and not rec["result"]["success"]:
            causes[rec["result"]["reason"]] = causes.get(rec["result"]["reason"], 0) + 1
    assert p["finger_missed_percent"] == pytest.approx(100.0 * causes.get("finger missed", 0) / n)
    assert p["finger_stopped_short_percent"] == pytest.approx(
        100.0 * causes.get("finger stopped short", 0) / n
    )

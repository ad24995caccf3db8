"""The executor: resumable JSON lines, a killed run completes without duplicates; pool and Ray agree."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gpgrasp.experiments.executor import LocalPool, read_results, run_cells

HERE = Path(__file__).parent


def _cells(n, sleep=0.0):
    return [{"key": f"c{i}", "x": i, "seed": 100 + i, "sleep": sleep} for i in range(n)]


def test_results_are_written_one_cell_at_a_time_and_rerun_skips_them(tmp_path):
    sys.path.insert(0, str(HERE))
    from cellfns import slow_square

    path = tmp_path / "results.jsonl"
    recs = run_cells(slow_square, _cells(5), path, LocalPool(2))
    assert [r["key"] for r in recs] == [f"c{i}" for i in range(5)]
    assert [r["result"]["value"] for r in recs] == [float(i * i) for i in range(5)]
    lines = path.read_text().splitlines()
    assert len(lines) == 5
    again = run_cells(slow_square, _cells(5), path, LocalPool(2))  # nothing left to do
    assert again == recs and len(path.read_text().splitlines()) == 5
    with pytest.raises(ValueError, match="unique"):
        run_cells(slow_square, _cells(2) + _cells(1), tmp_path / "dup.jsonl")


@pytest.mark.slow
def test_a_killed_run_rerun_completes_with_no_duplicate_and_no_missing_cell(tmp_path):
    path = tmp_path / "results.jsonl"
    script = (
        "import sys; sys.path.insert(0, sys.argv[1]);"
        "from cellfns import slow_square;"
        "from gpgrasp.experiments.executor import LocalPool, run_cells;"
        "cells = [{'key': f'c{i}', 'x': i, 'seed': 100 + i, 'sleep': 0.3} for i in range(12)];"
        "run_cells(slow_square, cells, sys.argv[2], LocalPool(2))"
    )
    proc = subprocess.Popen([sys.executable, "-c", script, str(HERE), str(path)], start_new_session=True)
    try:
        t0 = time.time()
        while time.time() - t0 < 60:
            if path.exists() and len(path.read_text().splitlines()) >= 3:
                break
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGKILL)  # the run and its workers, part-way
    finally:
        proc.wait(timeout=30)
    done_before = len(read_results(path))
    assert 3 <= done_before < 12
    sys.path.insert(0, str(HERE))
    from cellfns import slow_square

    recs = run_cells(slow_square, _cells(12, 0.3), path, LocalPool(2))
    keys = [json.loads(line)["key"] for line in path.read_text().splitlines() if line.strip()]
    assert sorted(keys) == sorted(f"c{i}" for i in range(12))  # each once: no duplicate, none missing
    assert [r["result"] for r in recs] == [slow_square({**c, "sleep": 0}) for c in _cells(12)]


@pytest.mark.slow
def test_pool_and_ray_give_the_same_results(tmp_path):
    pytest.importorskip("ray")
    # in a process of its own: a process that has run Ray must not fork afterwards, and the rest
    # of the suite forks worker pools
    script = (
        "import json, sys; sys.path.insert(0, sys.argv[1]);"
        "from test_executor import _trial_cells;"
        "from gpgrasp.experiments.executor import LocalPool, RayPool, run_cells;"
        "from gpgrasp.experiments.reproduce import trial_cell;"
        "cells = _trial_cells();"
        "pa = run_cells(trial_cell, cells, sys.argv[2] + '/pool.jsonl', LocalPool(2));"
        "ray = RayPool(num_cpus=2);"
        "pb = run_cells(trial_cell, cells, sys.argv[2] + '/ray.jsonl', ray);"
        "ray.close();"
        "strip = lambda rs: [{k: v for k, v in r['result'].items() if k != 'wall_seconds'} for r in rs];"
        "print(json.dumps([strip(pa), strip(pb)]))"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(HERE.parent), os.environ.get("PYTHONPATH", "")])}
    out = subprocess.run(
        [sys.executable, "-c", script, str(HERE), str(tmp_path)],
        capture_output=True, text=True, timeout=600, env=env, check=True,
    ).stdout  # fmt: skip
    pool, ray = json.loads(out.strip().splitlines()[-1])
    assert pool == ray
    assert len(pool) == 4 and {r["controller"] for r in pool} == {"uncertainty", "position"}


def _trial_cells():
    from cylinder_grasps import cylinder_grasp
    from gpgrasp.execution import TrialSettings, cells_for
    from gpgrasp.ik import configure_grasps
    from gpgrasp.ik.collision import SignedDistanceGrid
    from gpgrasp.objects import load_object

    g = cylinder_grasp([180.0, 40.0, -40.0])
    sd = SignedDistanceGrid.from_mesh(load_object("cylinder").mesh)
    (r,) = configure_grasps([g], "allegro", signed_distance=sd, table_z_obj=0.0)
    fast = TrialSettings(disturbance=False, hold_s=0.5)
    cells = cells_for("allegro", "cylinder", [(0, g, r.best)], trials=2, settings=fast)
    return [{**c, "key": f"t{i}"} for i, c in enumerate(cells)]

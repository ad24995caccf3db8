"""The one worker pool: results in item order whatever the workers, one BLAS thread per worker,
spawn once Ray is loaded, a progress bar that counts what it is told."""

import os
import subprocess
import sys

import numpy as np
import pytest

from gpgrasp._pool import THREAD_ENV, Background, Progress, imap, start_method, worker_count


def seeded_draw(seed: int) -> dict:
    """A top-level item function (importable by a spawned worker)."""
    return {"seed": seed, "draw": float(np.random.default_rng(seed).normal()), "pid": os.getpid()}


def thread_state(_item) -> dict:
    from threadpoolctl import threadpool_info

    return {
        "threads": max((lib["num_threads"] for lib in threadpool_info()), default=1),
        "env": {name: os.environ.get(name) for name in THREAD_ENV},
    }


def write_after(path: str, delay_s: float) -> None:
    """A top-level background function: ``path`` written after ``delay_s`` seconds, with the
    worker's thread environment in it."""
    import time

    time.sleep(delay_s)
    with open(path, "w") as fh:
        fh.write(repr({name: os.environ.get(name) for name in THREAD_ENV}))


def test_background_work_lands_and_a_stopped_one_leaves_nothing(tmp_path):
    done = tmp_path / "done.txt"
    with Background(write_after, str(done), 0.0) as job:
        assert job.wait(timeout=60)
    assert eval(done.read_text()) == {name: "1" for name in THREAD_ENV}  # one BLAS thread
    late = tmp_path / "late.txt"
    job = Background(write_after, str(late), 30.0)
    job.stop()  # an interrupted run: the process ends now, before it writes
    assert job.wait(timeout=0) and not late.exists()


def test_results_come_in_item_order_and_do_not_depend_on_the_workers():
    seeds = list(range(10, 22))
    one = list(imap(seeded_draw, seeds, workers=1))
    three = list(imap(seeded_draw, seeds, workers=3))
    assert [s for s, _ in three] == seeds
    assert [r["draw"] for _, r in one] == [r["draw"] for _, r in three]
    assert {r["pid"] for _, r in one} == {os.getpid()}
    assert os.getpid() not in {r["pid"] for _, r in three}
    finished = list(imap(seeded_draw, seeds, workers=3, ordered=False))  # as they finish
    assert sorted((s, r["draw"]) for s, r in finished) == [(s, r["draw"]) for s, r in one]


def test_every_worker_and_the_in_process_run_use_one_blas_thread():
    saved = {name: os.environ.get(name) for name in THREAD_ENV}
    for _, r in imap(thread_state, range(4), workers=2):
        assert r["threads"] == 1 and set(r["env"].values()) == {"1"}
    (_, here), *_ = imap(thread_state, [0], workers=1)
    assert here["threads"] == 1
    assert {name: os.environ.get(name) for name in THREAD_ENV} == saved  # this process's env restored


def test_the_start_method_is_spawn_once_ray_is_loaded():
    pytest.importorskip("ray")
    script = (
        "import math, multiprocessing as mp;"
        "from gpgrasp._pool import imap, start_method;"
        "before = start_method();"
        "import ray;"
        "print(before, start_method(), [r for _, r in imap(math.sqrt, [1.0, 4.0, 9.0], workers=2)])"
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    before, after, results = out.stdout.split(maxsplit=2)
    import multiprocessing as mp

    assert before == ("fork" if "fork" in mp.get_all_start_methods() else "spawn")
    assert after == "spawn" and results.strip() == "[1.0, 2.0, 3.0]"
    assert start_method() in ("fork", "spawn")


def test_the_progress_bar_counts_the_weights(capsys):
    items = [[1, 2], [3], [4, 5, 6]]
    bar = Progress(desc="parts", total=6, weight=lambda n: n)
    out = [r for _, r in imap(len, items, workers=1, progress=bar)]
    assert out == [2, 1, 3]
    err = capsys.readouterr().err
    assert "parts" in err and "6/6" in err


@pytest.mark.parametrize("workers", [0, -2, 1.5])
def test_a_bad_worker_count_is_named(workers):
    with pytest.raises(ValueError, match="workers"):
        worker_count(workers, 5)
    assert worker_count(None, 1) == 1 and worker_count(8, 3) == 3

"""Running many independent experiment cells: a local process pool or Ray, resumable.

An experiment (the paper's tables, a batch over a user's objects) is a list of *cells*: plain
dicts with a unique ``"key"`` and the cell's parameters, each run by a top-level function
``fn(cell) -> dict`` (so that it can be pickled to another process or node). :func:`run_cells`
sends the cells that are not done yet to an executor and appends each result, as soon as it
arrives, as one JSON line to a results file. An interrupted run, rerun with the same arguments,
reads that file, skips what is done and loses nothing; a line cut short by the interruption is
dropped.

Executors: :class:`LocalPool` (worker processes on this machine, the default) and
:class:`RayPool` (a local Ray started on demand, or an existing cluster), with the same
``imap(fn, cells)`` interface yielding ``(cell, result)`` as cells finish.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

from .._io import to_json
from .._pool import imap

__all__ = ["LocalPool", "RayPool", "make_executor", "read_results", "run_cells"]


class LocalPool:
    """Worker processes on this machine (:func:`gpgrasp._pool.imap`: ``fork`` where available,
    ``spawn`` once Ray is loaded in this process, one BLAS thread per worker); ``workers=1`` runs
    in-process."""

    def __init__(self, workers: int | None = None):
        self.workers = max(1, int(workers or os.cpu_count() or 1))

    def imap(self, fn: Callable[[dict], dict], cells: Iterable[dict]) -> Iterator[tuple[dict, dict]]:
        yield from imap(fn, cells, workers=self.workers, ordered=False)

    def close(self) -> None:
        pass

    def describe(self) -> str:
        return f"local pool of {self.workers} process(es)"


class RayPool:
    """Cells as Ray tasks. ``address=None`` starts a local Ray (``num_cpus`` CPUs); otherwise
    ``address`` is passed to ``ray.init`` to join an existing cluster (e.g. ``"ray://head:10001"``
    or ``"auto"`` for the cluster this machine belongs to)."""

    def __init__(self, address: str | None = None, num_cpus: int | None = None):
        try:
            import ray
        except ImportError:
            raise ValueError("Ray is not installed: pip install 'gpgrasp[ray]'") from None
        self._ray = ray
        self._started = False
        if not ray.is_initialized():
            kwargs = {"include_dashboard": False, "log_to_driver": False}
            if address is None:
                kwargs["num_cpus"] = num_cpus or os.cpu_count()
            else:
                kwargs["address"] = address
            try:
                ray.init(**kwargs)
            except Exception as exc:  # ray raises ConnectionError, RuntimeError, ... for a bad address
                raise ValueError(f"cannot start or join Ray ({address or 'local'}): {exc}") from None
            self._started = True
        self.address = address

    def imap(self, fn: Callable[[dict], dict], cells: Iterable[dict]) -> Iterator[tuple[dict, dict]]:
        ray = self._ray
        remote = ray.remote(fn)
        pending = {remote.remote(cell): cell for cell in cells}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                cell = pending.pop(ref)
                yield cell, ray.get(ref)

    def close(self) -> None:
        if self._started:
            self._ray.shutdown()
            self._started = False

    def describe(self) -> str:
        return f"Ray ({self.address or 'local'})"


def make_executor(ray: str | None = None, workers: int | None = None):
    """``ray=None``: a :class:`LocalPool`; ``"auto"``: a local Ray; anything else: a Ray address."""
    if ray is None:
        return LocalPool(workers)
    if ray == "auto":
        return RayPool(None, workers)
    return RayPool(ray)


def read_results(path: str | os.PathLike) -> dict[str, dict]:
    """Finished cells in a results file, by key (the first record of a key wins). A last line cut
    short by an interruption is ignored."""
    p = Path(path)
    out: dict[str, dict] = {}
    if not p.is_file():
        return out
    with open(p, encoding="utf-8") as fh:
        for line in fh:
            if not line.endswith("\n"):
                break  # written in part when the run was stopped
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue
            if isinstance(rec, dict) and "key" in rec:
                out.setdefault(str(rec["key"]), rec)
    return out


def _drop_partial_tail(path: Path) -> None:
    """Cut a results file back to its last complete line."""
    if not path.is_file():
        return
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        path.write_bytes(data[: data.rfind(b"\n") + 1])


def run_cells(
    fn: Callable[[dict], dict],
    cells: list[dict],
    results_path: str | os.PathLike,
    executor=None,
    *,
    progress: bool = False,
    desc: str = "cells",
) -> list[dict]:
    """Run the cells not yet in ``results_path``; return every cell's record in cell order.

    Each record is ``{"key", "cell", "result"}``. Keys must be unique.
    """
    keys = [str(c["key"]) for c in cells]
    if len(set(keys)) != len(keys):
        raise ValueError("cell keys must be unique")
    path = Path(results_path)
    if not path.parent.is_dir():
        raise ValueError(f"cannot write results into {path.parent}: it does not exist")
    _drop_partial_tail(path)
    done = read_results(path)
    todo = [c for c in cells if str(c["key"]) not in done]
    executor = executor or LocalPool()
    bar = None
    if progress and todo:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(cells), initial=len(cells) - len(todo), desc=desc, unit="cell")
    with open(path, "a", encoding="utf-8") as fh:
        for cell, result in executor.imap(fn, todo):
            rec = {"key": str(cell["key"]), "cell": cell, "result": result}
            fh.write(to_json(rec, indent=None) + "\n")
            fh.flush()
            os.fsync(fh.fileno())
            done[rec["key"]] = rec
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    return [done[k] for k in keys]

"""Worker processes, the same for every pool in gpgrasp: the planner's starts, the trials and the
experiment cells (:func:`imap`).

* The start method is chosen in one place (:func:`start_method`): ``spawn`` once Ray is loaded in
  this process (its threads do not survive a fork), else ``fork`` where the platform has it (no
  main-module guard needed in users' scripts), else ``spawn``.
* One BLAS / OpenMP thread per worker (:func:`limit_threads`): the work items are small and the
  workers already use every core. threadpoolctl where it is installed; the ``*_NUM_THREADS``
  variables of :data:`THREAD_ENV` besides, in the environment the workers start with, so that a
  spawned worker's libraries load single-threaded.
* A tqdm progress bar over the items when asked.

Each item's result depends only on the item, so the results are the same for any number of
workers; :func:`imap` yields them in item order unless ``ordered=False``.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass

from ._validation import check_int

__all__ = [
    "THREAD_ENV",
    "Background",
    "Progress",
    "imap",
    "limit_threads",
    "one_thread",
    "start_method",
    "worker_count",
]

#: The variables that set the thread count of the BLAS and OpenMP libraries as they load.
THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def start_method() -> str:
    """``"spawn"`` once Ray is loaded in this process, else ``"fork"`` where available, else ``"spawn"``."""
    import multiprocessing as mp

    if "ray" in sys.modules:
        return "spawn"
    return "fork" if "fork" in mp.get_all_start_methods() else "spawn"


def worker_count(workers: int | None, items: int) -> int:
    """Processes for ``items`` items: ``workers`` (default: the machine's cores), at most one per item."""
    n = workers if workers is not None else (os.cpu_count() or 1)
    return max(1, min(check_int("workers", n, minimum=1), items))


def one_thread() -> contextlib.AbstractContextManager:
    """A context in which this process's BLAS and OpenMP libraries use one thread (threadpoolctl;
    without it, a no-op: the libraries of a running process have read their variables already)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return contextlib.nullcontext()
    return threadpool_limits(1)


def limit_threads() -> None:
    """One BLAS / OpenMP thread in this process from now on (a worker's first step)."""
    for name in THREAD_ENV:
        os.environ[name] = "1"
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return
    threadpool_limits(1)


class Background:
    """``fn(*args)`` in one background process (the pool's start method, one BLAS thread), for
    work whose result lands on disk (a cache): :meth:`wait` joins it, :meth:`stop` ends it
    early (an interrupted run leaves no process behind). Use it as a context manager."""

    def __init__(self, fn: Callable, *args):
        import multiprocessing as mp

        ctx = mp.get_context(start_method())
        with _thread_env():
            self._proc = ctx.Process(target=_background_start, args=(fn, args), daemon=True)
            self._proc.start()

    def wait(self, timeout: float | None = None) -> bool:
        """Wait for the work to end (at most ``timeout`` seconds): whether it has."""
        self._proc.join(timeout)
        return not self._proc.is_alive()

    def stop(self) -> None:
        if self._proc.is_alive():
            self._proc.terminate()
        self._proc.join()

    def __enter__(self) -> Background:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def _background_start(fn, args) -> None:
    limit_threads()
    fn(*args)


def _worker_start(initializer, initargs) -> None:
    limit_threads()
    if initializer is not None:
        initializer(*initargs)


@contextlib.contextmanager
def _thread_env() -> Iterator[None]:
    """The workers' environment: one thread per library (restored afterwards)."""
    saved = {name: os.environ.get(name) for name in THREAD_ENV}
    os.environ.update({name: "1" for name in THREAD_ENV})
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


@dataclass(frozen=True)
class Progress:
    """A tqdm bar over a pool's items: its label ``desc`` and ``unit``, its ``total`` (default: the
    number of items) and ``weight``, what a result adds to it (default 1)."""

    desc: str = "items"
    unit: str = "item"
    total: int | None = None
    weight: Callable | None = None


def imap(
    fn: Callable,
    items: Iterable,
    *,
    workers: int | None = None,
    initializer: Callable | None = None,
    initargs: Sequence = (),
    local: Callable | None = None,
    ordered: bool = True,
    progress: Progress | bool = False,
) -> Iterator[tuple]:
    """Yield ``(item, fn(item))`` for every item, over worker processes.

    Parameters
    ----------
    fn : callable
        A top-level function (it is pickled to the workers with each item).
    items : iterable
        The work; each item is pickled to a worker.
    workers : int, optional
        Processes (default: the machine's cores; see :func:`worker_count`). One, or a single
        item, runs in this process with one BLAS thread.
    initializer, initargs : callable, sequence
        Run once in each worker, after its thread limit; not in this process.
    local : callable, optional
        What runs an item in this process (default ``fn``), for an ``fn`` that needs the
        workers' initializer.
    ordered : bool
        Results in item order (default), or as they finish.
    progress : Progress or bool
        A tqdm bar over the items (``True``: the default :class:`Progress`).
    """
    items = list(items)
    n = worker_count(workers, len(items))
    bar, weight = None, None
    if progress:
        from tqdm.auto import tqdm

        bar_s = progress if isinstance(progress, Progress) else Progress()
        total = len(items) if bar_s.total is None else bar_s.total
        bar, weight = tqdm(total=total, desc=bar_s.desc, unit=bar_s.unit), bar_s.weight
    try:
        for item, result in _results(fn, items, n, initializer, initargs, local, ordered):
            if bar is not None:
                bar.update(1 if weight is None else weight(result))
            yield item, result
    finally:
        if bar is not None:
            bar.close()


def _results(fn, items, n, initializer, initargs, local, ordered) -> Iterator[tuple]:
    if n == 1:
        run = local or fn
        with one_thread():
            for item in items:
                yield item, run(item)
        return
    import multiprocessing as mp

    ctx = mp.get_context(start_method())
    with (
        _thread_env(),
        ProcessPoolExecutor(
            n, mp_context=ctx, initializer=_worker_start, initargs=(initializer, tuple(initargs))
        ) as pool,
    ):
        futures = [pool.submit(fn, item) for item in items]
        if ordered:
            for item, fut in zip(items, futures, strict=True):
                yield item, fut.result()
            return
        pending = dict(zip(futures, items, strict=True))
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                yield pending.pop(fut), fut.result()

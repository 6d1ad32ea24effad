"""Independent configurations of a study, several at once.

A study is a list of configurations (healthy, each fault, each disturbance
model), each seeded by its own key (:func:`fdsim.simulation.engine.config_seed`),
so that its counts do not depend on what else runs, or when.
:func:`run_configs` runs up to ``jobs`` of them at once, each on one thread with
its blocks one after another, and returns their results in the order given:
the same numbers as one configuration after another with ``jobs`` threads per
configuration.  On two cores this is the faster layout: a configuration of
20000 runs is one block of 16384 runs and one of 3616
(:data:`~fdsim.simulation.engine.BLOCK_RUNS`), which two threads cannot share
evenly, while two configurations keep both cores busy
(``python benchmarks/bench_study.py`` measures both).
"""
from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_EXCEPTION, ThreadPoolExecutor, wait
from typing import Any

from threadpoolctl import threadpool_limits

__all__ = ["run_configs", "split_evenly"]


def split_evenly(items: Sequence, parts: int) -> list[list]:
    """``items`` in at most ``parts`` consecutive runs of nearly equal length (none empty;
    no run at all for no items).

    >>> split_evenly(list("abcdefg"), 2)
    [['a', 'b', 'c', 'd'], ['e', 'f', 'g']]
    >>> split_evenly([], 2)
    []
    """
    items = list(items)
    if not items:
        return []
    k = max(1, min(int(parts), len(items)))
    q, r = divmod(len(items), k)
    cuts = [i * q + min(i, r) for i in range(k + 1)]
    return [items[a:b] for a, b in zip(cuts, cuts[1:])]


class _Stopped(Exception):
    """Raised in a configuration's thread when another one failed or was interrupted."""


def run_configs(tasks: Sequence[Callable[..., Any]], jobs: int, progress: Callable | None = None,
                concurrent: bool = True) -> list:
    """Run ``task(jobs=..., progress=...)`` for every task and return the results in order.

    Parameters
    ----------
    tasks : sequence of callables
        Each simulates one configuration with the threads and the
        ``progress(label, done, total)`` callback it is given (``None``: none).
    jobs : int
        Threads in all.  With two tasks or more (and ``concurrent``), up to
        ``jobs`` tasks run at once with ``jobs // running`` threads each; else
        one after another with ``jobs`` threads each.
    progress : callable, optional
        Called under a lock, so a callback need not be thread-safe.
    concurrent : bool
        ``False`` runs one after another (a Dask client spreads the blocks
        itself; a time budget needs the configurations in their order).

    The first failure (or Ctrl-C) stops the others at their next block and is
    raised; nothing is returned.
    """
    if not concurrent or jobs < 2 or len(tasks) < 2:
        return [task(jobs=jobs, progress=progress) for task in tasks]
    lock = threading.Lock()
    stop = threading.Event()

    def guarded(label, done, total):
        if stop.is_set():
            raise _Stopped(label)
        if progress is not None:
            with lock:
                progress(label, done, total)

    running = min(jobs, len(tasks))
    # BLAS on one thread for the whole pool: the engine limits it around each
    # configuration, and limits entered and left by several threads at once would
    # not restore it in order.
    with threadpool_limits(limits=1, user_api="blas"), ThreadPoolExecutor(max_workers=running) as ex:
        futs = [ex.submit(task, jobs=max(1, jobs // running), progress=guarded) for task in tasks]
        try:
            done, _ = wait(futs, return_when=FIRST_EXCEPTION)
            failed = [f for f in futs if f in done and f.exception() is not None]
            if failed:
                raise failed[0].exception()
            return [f.result() for f in futs]
        except BaseException:
            stop.set()
            for f in futs:
                f.cancel()
            raise

"""Independent checks on worker processes: the same verdicts, in the same order.

The robust check judges ~1000 members (500 random models continuous and again as
flown, plus the corners, coalesced members and scenarios), each independent of
the others.  :func:`fork_map` splits such a list into contiguous chunks, one
per worker process, and concatenates the results in order, so the verdicts are
exactly those of the sequential loop (each member is judged by the same code on
the same inputs; tested).

Workers are forked (POSIX): they inherit the job, nothing is pickled on the way
in, only the results on the way back.  They ignore SIGINT (the parent owns the
interrupt: a Ctrl-C stops the tune at its next solver iteration, and a pool
broken by a signal falls back to the sequential loop for what is left).

``HSTTUNE_WORKERS`` sets the number of workers (``1``: sequential); the default
is the CPUs this process may use, at most :data:`MAX_WORKERS`.  Lists shorter
than :data:`MIN_PER_WORKER` per worker are judged in this process.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any

MAX_WORKERS = 4
MIN_PER_WORKER = 24

_JOB: tuple[Callable[..., Any], Sequence[Any], tuple] | None = None


def workers() -> int:
    """Worker processes for a long list: ``HSTTUNE_WORKERS`` or the usable CPUs."""
    env = os.environ.get("HSTTUNE_WORKERS", "").strip()
    if env:
        try:
            return max(1, int(env))
        except ValueError:
            return 1
    try:
        n = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        n = os.cpu_count() or 1
    return max(1, min(n, MAX_WORKERS))


def _quiet() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _chunk(bounds: tuple[int, int]) -> list:
    fn, items, args = _JOB  # type: ignore[misc]
    return [fn(*args, x) for x in items[bounds[0]:bounds[1]]]


def fork_map(fn: Callable[..., Any], args: tuple, items: Sequence[Any],
             min_per_worker: int = MIN_PER_WORKER) -> list:
    """``[fn(*args, x) for x in items]``, on worker processes when the list is long
    (at least ``min_per_worker`` items per worker; ``fn`` need not pickle, its
    results must)."""
    global _JOB
    n = min(workers(), len(items) // max(1, min_per_worker))
    if n <= 1 or "fork" not in mp.get_all_start_methods():
        return [fn(*args, x) for x in items]
    edges = [round(i * len(items) / n) for i in range(n + 1)]
    _JOB = (fn, items, args)
    try:
        with ProcessPoolExecutor(n, mp_context=mp.get_context("fork"),
                                 initializer=_quiet) as ex:
            parts = list(ex.map(_chunk, list(zip(edges[:-1], edges[1:]))))
    except (BrokenProcessPool, OSError):
        return [fn(*args, x) for x in items]
    finally:
        _JOB = None
    return [r for p in parts for r in p]

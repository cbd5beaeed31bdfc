"""Independent checks on worker processes: the same verdicts, in the same order.

The robust check judges ~1000 members (500 random models continuous and again as
flown, plus the corners, coalesced members and scenarios), each independent of
the others.  :func:`fork_map` splits such a list into contiguous chunks, one
per worker process, and concatenates the results in order, so the verdicts are
exactly those of the sequential loop (each member is judged by the same code on
the same inputs; tested).

Workers are forked (POSIX): they inherit the job, nothing is pickled on the way
in, only the results on the way back.  They ignore SIGINT (the parent owns the
interrupt: a Ctrl-C ends the workers at once and is raised here; a pool that
cannot start, or breaks because a worker was killed, leaves the whole list to
this process).  Inside a worker ``fork_map`` runs in process (no nested pools).

``HSTTUNE_WORKERS`` sets the number of workers (``1``: sequential); the default
is the CPUs this process may use, at most :data:`MAX_WORKERS`.  Lists shorter
than :data:`MIN_PER_WORKER` per worker are judged in this process.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import pickle
import signal
import struct
import sys
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any

MAX_WORKERS = 4
MIN_PER_WORKER = 24

_JOB: tuple[Callable[..., Any], Sequence[Any], tuple] | None = None
_IN_WORKER = False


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


def can_fork() -> bool:
    """Whether :class:`Forked` forks here: more than one worker, not inside a worker (no
    nested pools), and ``fork`` available."""
    return workers() > 1 and not _IN_WORKER and hasattr(os, "fork")


def _quiet() -> None:
    global _IN_WORKER
    _IN_WORKER = True  # a worker judges its chunk itself: no pools inside pools
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # the parent ends a worker with SIGTERM (_stop): the CLI's handler, inherited, caught
    # it, so the worker went on and then waited forever on the pool's queue, holding the
    # terminal's pipes (an interrupted `hsttune pareto | cat` never ended)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    _one_blas_thread()


_POOLS: tuple[int, Any] | None = None  # (len(sys.modules) at the scan, its controller)


def _scan_pools() -> None:
    """Find the loaded BLAS/OpenMP thread pools here, before forking: threadpoolctl's scan
    of the loaded libraries takes ~6 ms, and done in each child it delayed every forked
    start by that much (the classical tune's second start began 11 ms after the first,
    10.6 ms of it this scan).  Kept until a module is imported (a new module may load a
    new library); a child then only sets the threads (~0.5 ms)."""
    global _POOLS
    if _POOLS is not None and _POOLS[0] == len(sys.modules):
        return
    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:  # a declared dependency; without it the workers are only slower
        _POOLS = (len(sys.modules), None)
        return
    ctl = ThreadpoolController()
    _POOLS = (len(sys.modules), ctl)


def _one_blas_thread() -> None:
    """One BLAS thread per worker: the workers are the parallelism.  A forked worker's
    BLAS (OpenBLAS: one pool per library, numpy's and scipy's) otherwise starts a thread
    per CPU, and those spin beside the other workers' on the same cores: the robust
    check's 509 members continuous took 22-28 s on 2 workers, 8-9 s with one thread
    each, 13 s in one process (2 CPUs, verdicts identical).  The pools are those the
    parent found before forking (:func:`_scan_pools`), else found here."""
    if _POOLS is not None and _POOLS[1] is not None:
        _POOLS[1].limit(limits=1)
        return
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # a declared dependency; without it the workers are only slower
        return
    threadpool_limits(1)


def _chunk(bounds: tuple[int, int]) -> list:
    fn, items, args = _JOB  # type: ignore[misc]
    return [fn(*args, x) for x in items[bounds[0]:bounds[1]]]


def _stop(ex: ProcessPoolExecutor) -> None:
    """Cancel what has not started and end the workers now (an interrupt or an error
    must not wait for the other chunks)."""
    procs = list((getattr(ex, "_processes", None) or {}).values())
    ex.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()


def fork_map(fn: Callable[..., Any], args: tuple, items: Sequence[Any],
             min_per_worker: int = MIN_PER_WORKER, each: bool = False) -> list:
    """``[fn(*args, x) for x in items]``, on worker processes when the list is long
    (at least ``min_per_worker`` items per worker; ``fn`` need not pickle, its
    results must).  An exception in ``fn`` is raised here, as in the loop; an
    interrupt ends the workers at once; a pool that cannot start or breaks (a worker
    killed) leaves the list to this process.  The items go to the workers in equal
    contiguous chunks, or with ``each`` one at a time, in order, to whichever worker
    is free (items of unequal cost, largest first: the longest-processing-time rule)."""
    global _JOB
    n = min(workers(), len(items) // max(1, min_per_worker))
    if n <= 1 or _IN_WORKER or "fork" not in mp.get_all_start_methods():
        return [fn(*args, x) for x in items]
    edges = (list(range(len(items) + 1)) if each else
             [round(i * len(items) / n) for i in range(n + 1)])
    prev, _JOB = _JOB, (fn, items, args)
    ex = None
    try:
        try:
            _scan_pools()
            ex = ProcessPoolExecutor(n, mp_context=mp.get_context("fork"), initializer=_quiet)
            futs = [ex.submit(_chunk, b) for b in zip(edges[:-1], edges[1:])]
        except OSError:  # no fork here (limits): judged in this process
            if ex is not None:
                _stop(ex)
            return [fn(*args, x) for x in items]
        try:
            parts = [f.result() for f in futs]
        except BrokenProcessPool:
            _stop(ex)
            return [fn(*args, x) for x in items]
        except BaseException:
            _stop(ex)
            raise
        ex.shutdown(wait=True)
    finally:
        _JOB = prev
    return [r for p in parts for r in p]


def send_obj(fd: int, obj: Any) -> None:
    """Write ``obj`` to the pipe ``fd``: its pickle, after its length (8 bytes)."""
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    with open(fd, "wb", closefd=False) as f:
        f.write(struct.pack("<Q", len(data)) + data)


def recv_obj(fd: int) -> Any:
    """The next object :func:`send_obj` wrote to ``fd``; None at a clean end of file."""
    with open(fd, "rb", closefd=False) as f:
        head = f.read(8)
        if not head:
            return None
        if len(head) < 8:
            raise EOFError("short message")
        n = struct.unpack("<Q", head)[0]
        data = f.read(n)
    if len(data) < n:
        raise EOFError("short message")
    return pickle.loads(data)


def _die_with(parent: int) -> None:
    """End this (forked) process when ``parent`` ends, however it ends (Linux:
    ``PR_SET_PDEATHSIG``; elsewhere the parent's cancel or its closed pipe ends it)."""
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # 1: PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return
    if os.getppid() != parent:  # the parent ended before the request took effect
        os._exit(1)


_EXITING: set[int] = set()  # children that answered and were still ending


def _reap_exited() -> None:
    """Reap the children of :data:`_EXITING` that have ended (none is waited for)."""
    for pid in list(_EXITING):
        try:
            done = os.waitpid(pid, os.WNOHANG)[0]
        except OSError:
            done = pid
        if done:
            _EXITING.discard(pid)


def _reap_later(pid: int) -> None:
    """Reap ``pid``, a child that answered and is ending, as soon as it has ended: a daemon
    thread waits for it (``waitpid`` releases the GIL), so no zombie is left until the
    next fork (a tune's children stayed defunct until the next tune forked)."""
    _EXITING.add(pid)

    def wait() -> None:
        try:
            os.waitpid(pid, 0)
        except OSError:  # reaped already (by _reap_exited)
            pass
        _EXITING.discard(pid)

    try:
        threading.Thread(target=wait, name=f"hsttune-reap-{pid}", daemon=True).start()
    except RuntimeError:  # no thread to be had: reaped at the next fork (_reap_exited)
        pass


class Forked:
    """``fn(*args)`` computed on a forked child while this process goes on.

    :meth:`result` waits for it: ``("ok", value)``, ``("raised", message)`` when ``fn``
    raised (the caller decides whether to compute it again itself, which raises the
    same error here), or None when no child ran (one worker, inside a worker, no
    ``fork``, a fork refused) or it died.  :meth:`cancel` ends it at once.  The child
    ignores SIGINT (this process owns the interrupt), is killed when this process ends
    (even by SIGKILL, on Linux), runs with one BLAS thread, and exits without running
    this process's exit handlers; nothing is pickled on the way in.  Use it in a
    ``try``/``finally`` that cancels.
    """

    def __init__(self, fn: Callable[..., Any], *args: Any):
        self.pid: int | None = None
        self._fd: int | None = None
        if not can_fork():
            return
        _scan_pools()
        _reap_exited()
        r, w = os.pipe()
        parent = os.getpid()
        try:
            pid = os.fork()
        except OSError:
            os.close(r)
            os.close(w)
            return
        if pid == 0:  # the child: never returns into the caller's code
            code = 1
            try:
                os.close(r)
                signal.signal(signal.SIGTERM, signal.SIG_DFL)
                _die_with(parent)
                _quiet()
                try:
                    out: tuple = ("ok", fn(*args))
                except Exception as e:  # noqa: BLE001 - reported to the parent
                    out = ("raised", f"{type(e).__name__}: {e}")
                try:
                    send_obj(w, out)
                except Exception as e:  # noqa: BLE001 - an unpicklable result
                    send_obj(w, ("raised", f"unpicklable result: {e}"))
                code = 0
            finally:
                os._exit(code)
        os.close(w)
        self.pid, self._fd = pid, r

    def result(self) -> tuple | None:
        """The child's answer (waits for it); None when there is none."""
        if self.pid is None:
            return None
        try:
            got = recv_obj(self._fd)
        except Exception:  # noqa: BLE001 - no usable answer: the caller computes it
            got = None
        except BaseException:
            self.cancel()
            raise
        answered = isinstance(got, tuple)
        # a child that answered is exiting (unmapping its copy of this process's memory:
        # ~3-4 ms): reaped when it has ended, not waited for here
        self._reap(wait=not answered)
        return got if answered else None

    def cancel(self) -> None:
        """End the child now (if it runs) and reap it."""
        if self.pid is not None:
            try:
                os.kill(self.pid, signal.SIGKILL)
            except OSError:
                pass
        self._reap()

    def _reap(self, wait: bool = True) -> None:
        """Close the pipe and reap the child; ``wait`` False: if it has not ended yet, a
        thread reaps it when it has (:func:`_reap_later`)."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
        if self.pid is not None:
            try:
                done = os.waitpid(self.pid, 0 if wait else os.WNOHANG)[0]
            except OSError:
                done = self.pid
            if not done:
                _reap_later(self.pid)
            self.pid = None

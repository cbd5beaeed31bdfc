"""Figures drawn by a helper process, started while the command still computes.

A ``hsttune tune`` process spent about 0.3 s importing matplotlib and 0.75 s of CPU
drawing its four figures, after the tune.  :func:`start` forks a helper (``hsttune
tune`` forks it before importing the judge and the solver: the helper imports
matplotlib and the figure module, with the judge's records but not scipy, on the other
core, while this process imports the judge and scipy, tunes, and computes the
published designs' part of the report).
:func:`drawing` then hands it the figures' data; it draws about half of them itself
and half on a fork of itself (one per worker, :func:`~hsttune.judge.parallel.workers`,
dealt by each figure's measured cost), and says which it drew, while this process
writes the other files.  The figures are the same bytes as drawn here (tested).

The published designs' part used to be computed on the helper, before it imported
matplotlib: the helper then imported the judge and scipy too (0.4 s of CPU, which this
process spends anyway), and the ``hsttune tune`` process took 1.50 s against 1.33 s
with it computed here and scipy imported on first use (:mod:`hsttune.model.linalg`;
median of 8 each, alternating, on a quiet machine; CPU 2.50 against 2.26 s).

Without a helper (none started, ``HSTTUNE_WORKERS=1``, no ``fork``, the helper
gone), the figures are drawn as before: one per forked worker
(:func:`~hsttune.judge.parallel.fork_map`), or here.  A figure the helper or a
worker could not draw is drawn here, so that its error is raised here.

The helper writes only the files it is given, inside the command's temporary
results folder, and only while :func:`drawing` waits for it: an exception or an
interrupt there kills the helper's process group before it propagates, so nothing
is written into a folder that is being removed.  The helper ignores SIGINT (this
process owns the interrupt), leads its own process group (:func:`stop` kills it
with its forks), and exits when this process closes its pipe or exits.
"""

from __future__ import annotations

import atexit
import os
import pickle
import signal
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

from hsttune.judge.parallel import Forked, fork_map, workers
from hsttune.judge.parallel import recv_obj as _recv, send_obj as _send

Job = tuple[str, tuple, dict]  # (name of a function of hsttune.show.plots, args, kwargs)

_HELPER: dict[str, Any] = {}  # the running helper: pid, its pipes, its owner


def plots():
    """:mod:`hsttune.show.plots`, imported on first use (it imports matplotlib)."""
    from hsttune.show import plots as p

    return p


def start(close_fds: Sequence[int | None] = ()) -> bool:
    """Fork the helper (once per process); False when figures are drawn without it.

    ``close_fds``: descriptors the helper must not hold (a results folder's lock).
    """
    if _HELPER:
        return True
    if workers() <= 1 or not hasattr(os, "fork"):
        return False
    job_r, job_w = os.pipe()
    res_r, res_w = os.pipe()
    try:
        pid = os.fork()
    except OSError:
        for fd in (job_r, job_w, res_r, res_w):
            os.close(fd)
        return False
    if pid == 0:  # the helper: never returns into the caller's code
        code = 1
        try:
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            os.setpgid(0, 0)
            for fd in (job_w, res_r, *(d for d in close_fds if d is not None)):
                os.close(fd)
            _serve(job_r, res_w)
            code = 0
        finally:
            os._exit(code)
    os.close(job_r)
    os.close(res_w)
    try:
        os.setpgid(pid, pid)  # also here: stop() may come before the helper's own call
    except OSError:
        pass
    _HELPER.update(pid=pid, job=job_w, res=res_r, owner=os.getpid())
    return True


def helper_pid() -> int | None:
    """The running helper's process id (None: no helper)."""
    return _HELPER.get("pid")


def stop() -> None:
    """End the helper and its fork now (idle or not) and reap it."""
    if not _HELPER:
        return
    h = dict(_HELPER)
    _HELPER.clear()
    if h["owner"] != os.getpid():  # a fork of this process (a worker): not its helper
        return
    for fd in (h["job"], h["res"]):
        try:
            os.close(fd)
        except OSError:
            pass
    try:
        os.killpg(h["pid"], signal.SIGKILL)
    except OSError:
        pass
    try:
        os.waitpid(h["pid"], 0)
    except OSError:
        pass


atexit.register(stop)


def draw_figures(jobs: Sequence[Job]) -> None:
    """Draw every job (``plots.<name>(*args, **kwargs)``): on the helper if one runs, else
    one per forked worker; what neither drew is drawn here (its error raised here)."""
    with drawing(jobs):
        pass


@contextmanager
def drawing(jobs: Sequence[Job]) -> Iterator[None]:
    """Draw ``jobs`` while the block runs (on the helper), or at its end (without one).

    Every figure is written when the block ends without an exception; when it raises
    (an interrupt), the helper is killed before the exception leaves: nothing is
    written after that.
    """
    jobs = list(jobs)
    sent = _submit(jobs)
    try:
        yield
        done = _collect(len(jobs)) if sent else None
    except BaseException:
        if sent:
            stop()
        raise
    if done is None:
        plots()  # imported before the fork: the workers inherit it
        done = fork_map(_draw_one, (), jobs, min_per_worker=1)
    for job, ok in zip(jobs, done):
        if not ok:
            _call(job)


def _call(job: Job) -> None:
    name, args, kw = job
    getattr(plots(), name)(*args, **kw)


def _draw_one(job: Job) -> bool:
    try:
        _call(job)
    except Exception:  # noqa: BLE001 (drawn again by the caller, which raises it)
        return False
    return True


def _submit(jobs: list[Job]) -> bool:
    """Hand ``jobs`` to the helper; False when there is none (or it is gone)."""
    if not _HELPER:
        return False
    try:
        _send(_HELPER["job"], ("draw", jobs))
    except (OSError, pickle.PickleError):
        stop()
        return False
    except BaseException:
        stop()
        raise
    return True


def _collect(n: int) -> list[bool] | None:
    """The helper's verdict per job; None (the helper stopped) when it has none."""
    try:
        done = _recv(_HELPER["res"])
    except (OSError, EOFError, pickle.PickleError):
        done = None
    if not isinstance(done, list) or len(done) != n:
        stop()  # gone or confused: everything is drawn without it
        return None
    return done


def _warm() -> None:
    """Build matplotlib's mathtext parser (log-axis labels are mathtext) before the forks
    that draw: 0.03 s, paid once instead of once per fork.  (Drawing a throw-away figure
    instead cost 0.24 s of CPU and saved 0.05 s.)"""
    try:
        from matplotlib.mathtext import MathTextParser

        MathTextParser("agg").parse(r"$\mathdefault{10^{0}}$", dpi=100)
    except Exception:  # noqa: BLE001 (only a warm-up: a figure that needs it says why)
        return


def _serve(job_r: int, res_w: int) -> None:
    """The helper's loop: import matplotlib, then draw each ``("draw", jobs)`` request
    until the pipe ends."""
    plots()
    _warm()
    while True:
        msg = _recv(job_r)
        if msg is None:
            return
        _send(res_w, _draw_split(msg[1]))


# Seconds to draw each figure here, measured (the HST tune's, one process, after the first
# figure): what the figures are dealt by.  Dealt in snake order instead, the tune's four
# took 0.45 s on the helper (Bode, Nichols) and 0.72 s on its fork.
DRAW_S = {"bode_loop": 0.28, "disturbance_response": 0.29, "time_responses": 0.42,
          "nichols": 0.17}


def _draw_split(jobs: list[Job]) -> list[bool]:
    """Draw ``jobs`` on one process per worker (this one and forks of it), dealt by their
    :data:`DRAW_S` (longest first, each to the least loaded; 0.3 s when not listed):
    which were drawn."""
    n = max(1, min(workers(), len(jobs)))
    share: list[list[int]] = [[] for _ in range(n)]
    load = [0.0] * n
    for i in sorted(range(len(jobs)), key=lambda i: -DRAW_S.get(jobs[i][0], 0.3)):
        k = load.index(min(load))
        share[k].append(i)
        load[k] += DRAW_S.get(jobs[i][0], 0.3)
    kids = [(Forked(_draw_part, jobs, part), part) for part in share[1:]]  # forks of this one
    done = [False] * len(jobs)
    for i in share[0]:
        done[i] = _draw_one(jobs[i])
    for kid, part in kids:  # a part no fork drew stays False: the caller draws it
        got = kid.result()
        if got is not None and got[0] == "ok" and len(got[1]) == len(part):
            for i, ok in zip(part, got[1]):
                done[i] = ok
    return done


def _draw_part(jobs: list[Job], part: list[int]) -> list[bool]:
    return [_draw_one(jobs[i]) for i in part]

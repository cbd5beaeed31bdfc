"""The multi-start's starts computed on forked children, as many at once as there are
workers: the same result as one start after the other.

A start of :func:`~hsttune.solve.tuner.tune` inherits nothing from the start before
it.  Its refinement points (``extra``) and its flown tightening (``Problem.tighten``)
are its own, cleared when it begins, and its SQP instances are new.  So start ``i``
and the next ones go to children together, and this process takes their outcomes in
order: the outcomes, their order, the stopping rule and every event are those of the
sequential loop (tested).  A start the stopping rule makes unnecessary is cancelled,
costing only another core's time.  A start whose child raised, died or could not be
forked is run here.  A child hands back its start's refinement points and tightening,
which the tune reports for its winner.

The solver instances' own state is the same too.  A child's start runs on its copy of an
SQP instance this process has built once and never called
(:class:`~hsttune.solve.session.Built`'s spare), and a start run here on instances
never called either (:meth:`~hsttune.solve.session.Problem.new_start`): qpOASES
hot-starts each QP from the last one its instance solved, and on the instance the start
before had used a start's outcome depended on it (the classical 20 dB dipole point's
start 2: 3.2087 dB here, 3.4356 dB on a child).  So one worker and two give the same
tune bit for bit (tested), and a second tune in the process is the first bit for bit,
without building an SQP (it took 0.02 s of a second classical tune's 0.2 s).

Until the fifteenth session a start inherited its predecessor's refinement points and
tightening, and a child's outcome counted only when the state it had started from was
still the state there was; a stale one was discarded and sent again.  Nothing is
inherited now, so that rule could never fire and was removed.  Should a start ever
read state another start leaves behind, the two-worker tests (tests/test_ahead.py) fail.

Not used for robust tunes (their starts grow the scenario models that the next start
solves with), with ``verbose`` (Ipopt's own log), inside a worker, or with one worker
(:func:`~hsttune.judge.parallel.workers`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from hsttune.judge.parallel import Forked, can_fork, workers
from hsttune.solve.session import Problem


@dataclass(frozen=True)
class ChildStart:
    """A child's start: its outcome, its seconds by key, and what it left behind."""

    outcome: Any
    times: dict
    extra: dict
    tighten: dict
    build_s: float = 0.0  # what the child spent building solvers (Problem.t_build)


class Ahead:
    """Starts run on children.  ``run(i, here)`` runs start ``i`` and returns
    ``(outcome, times)`` or raises; it may change ``extra`` and ``problem.tighten``
    (its own: it clears both first).  ``here``: in this process, adding its seconds to
    the tune's own (``times`` empty); else on a child, returning the seconds it spent by
    key (added here)."""

    def __init__(self, problem: Problem, extra: dict[str, list[float]], n_starts: int,
                 run: Callable[[int, bool], tuple[Any, dict]], enabled: bool = True):
        self.problem, self.extra, self.n, self.run = problem, extra, n_starts, run
        # starts in flight at once: one per worker, this process waiting for them
        self.width = workers() if enabled and problem.uset is None and can_fork() else 0
        self._kids: dict[int, Forked] = {}
        self.taken = 0  # starts whose child's outcome counted (for the tests and the bench)

    def _child(self, i: int) -> ChildStart:
        self.problem.forked()
        t0 = self.problem.t_build
        out, times = self.run(i, False)
        return ChildStart(out, times, dict(self.extra), dict(self.problem.tighten),
                          self.problem.t_build - t0)

    def start(self, i: int) -> tuple[Any, dict]:
        """Start ``i``'s ``(outcome, times)``, as running it here would give: its child's
        (start ``i`` and the next ones are sent to children together when no child has
        it), else run here (a child that raised, died or could not be forked)."""
        kid = self._kids.pop(i, None)
        # a tune of one start forks only when the spare SQP is there already (built by an
        # earlier multi-start): a fork costs ~10 ms, and building the spare to fork one
        # start would cost a first such tune both (0.38 -> 0.40 s)
        if kid is None and self.width and (self.n > 1 or self.problem.has_spare()):
            self.cancel()
            self.problem.ready_to_fork()
            for j in range(i, min(self.n, i + self.width)):
                self._kids[j] = Forked(self._child, j)
            kid = self._kids.pop(i)
        if kid is not None:
            got = kid.result()
            if got is not None and got[0] == "ok":
                c = got[1]
                self.extra.clear()
                self.extra.update(c.extra)
                self.problem.tighten.clear()
                self.problem.tighten.update(c.tighten)
                self.problem.t_build += c.build_s  # the tune's build time counts it
                self.taken += 1
                return c.outcome, c.times
        self.cancel()
        return self.run(i, True)

    def cancel(self) -> None:
        """End every child (the stopping rule was met, or an error or interrupt here)."""
        for forked in self._kids.values():
            forked.cancel()
        self._kids.clear()

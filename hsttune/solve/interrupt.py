"""Ctrl-C and SIGTERM that survive CasADi.

CasADi catches a KeyboardInterrupt raised inside Ipopt's callbacks, prints a
warning and returns a half-solved iterate.  So while a solve runs the signal
handler only records the request; :func:`solving` raises KeyboardInterrupt
as soon as the solve returns, and the solvers' per-iteration callback
(:class:`StopAtNextIteration`) ends a long solve at its next iteration, so a
signal is honoured within one iteration.  Outside a solve the handler raises at once.
"""

from __future__ import annotations

from contextlib import contextmanager
from typing import Iterator

import casadi as ca

# raised: an interrupt is under way (its KeyboardInterrupt raised): a second Ctrl-C must
# not interrupt the cleanup that follows (three Ctrl-C 10 ms apart during the final write
# printed a traceback after the "interrupted" line, and once left a half-removed
# temporary folder)
_STATE = {"in_solve": False, "stop": False, "raised": False}


def on_signal(signum, frame) -> None:
    if _STATE["raised"]:
        return
    if _STATE["in_solve"]:
        _STATE["stop"] = True
    else:
        _STATE["raised"] = True
        raise KeyboardInterrupt


def reset() -> None:
    """A new command: no interrupt under way (:func:`hsttune.show.cli.main`)."""
    _STATE.update(in_solve=False, stop=False, raised=False)


@contextmanager
def solving() -> Iterator[None]:
    """Mark a solver call; an interrupt requested during it is raised after it."""
    _STATE["in_solve"] = True
    try:
        yield
    finally:
        _STATE["in_solve"] = False
    if _STATE["stop"]:
        _STATE["stop"] = False
        _STATE["raised"] = True
        raise KeyboardInterrupt


def stop_requested() -> bool:
    """A signal arrived during the current solve."""
    return bool(_STATE["stop"])


class StopAtNextIteration(ca.Callback):
    """An ``iteration_callback`` for ``nlpsol``: asks the solver to stop (returns 1)
    once a signal has been requested; keep a reference while the solver lives.

    It reads none of the iterate: every input is declared empty, which ``nlpsol``
    accepts for an iteration callback, so no vector is copied into Python at each
    iteration (the classical SQP's 70 calls took 4.4 ms with x, g and the multipliers
    passed, 2.8 ms without)."""

    def __init__(self, name: str):
        ca.Callback.__init__(self)
        self.construct(name, {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        return ca.Sparsity(0, 0)

    def eval(self, arg):
        return [1 if stop_requested() else 0]

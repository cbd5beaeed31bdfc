"""Progress events: what a solver reports while it works, instead of printing.

A solver takes ``on_event`` (a callable of one :class:`Event`, or None) and
calls it at each step it completes; the command line renders the events
(:mod:`hsttune.show.progress`), a library user may log or ignore them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional


@dataclass(frozen=True)
class Event:
    """One step of a solve.

    Attributes
    ----------
    scope : what is being solved, e.g. ``"tune classical"`` or ``"sweep rolloff"``.
    message : what just happened, one line.
    done, total : steps completed and planned in this scope (starts, sweep points).
    final : the scope is finished.
    """

    scope: str
    message: str
    done: int = 0
    total: int = 0
    final: bool = False


OnEvent = Optional[Callable[[Event], None]]


def emit(on_event: OnEvent, scope: str, message: str, done: int = 0, total: int = 0,
         final: bool = False) -> None:
    """Send an :class:`Event` to ``on_event`` when there is one."""
    if on_event is not None:
        on_event(Event(scope, message, done, total, final))

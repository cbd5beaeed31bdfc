"""Ctrl-C and SIGTERM that survive CasADi.

CasADi catches a KeyboardInterrupt raised inside Ipopt's callbacks, prints a
warning and returns a half-solved iterate.  So while a solve runs the signal
handler only records the request; :func:`solving` raises KeyboardInterrupt
as soon as the solve returns.  Outside a solve the handler raises at once.
"""

from __future__ import annotations

from contextlib import contextmanager
from typing import Iterator

_STATE = {"in_solve": False, "stop": False}


def on_signal(signum, frame) -> None:
    if _STATE["in_solve"]:
        _STATE["stop"] = True
    else:
        raise KeyboardInterrupt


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
        raise KeyboardInterrupt

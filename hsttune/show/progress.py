"""Render solver events (:mod:`hsttune.solve.events`) on stderr.

On a terminal one line is rewritten in place; elsewhere (CI, a pipe, a log
file) a line is printed when a scope starts or finishes and otherwise at most
every ``interval_s`` seconds, so a long ``pareto`` run is never silent for
minutes.  Sweeps show an ETA from the mean time per completed point.
"""

from __future__ import annotations

import shutil
import sys
import time
from typing import TextIO

from hsttune.solve.events import Event


class Progress:
    """A callable event sink: ``tune(spec, on_event=Progress())``."""

    def __init__(self, stream: TextIO | None = None, interval_s: float = 5.0,
                 tty: bool | None = None):
        self.stream = stream if stream is not None else sys.stderr
        self.interval_s = interval_s
        self.tty = _isatty(self.stream) if tty is None else tty
        self._last = -float("inf")
        self._t0: dict[str, float] = {}
        self._open = False  # a terminal line is waiting for its newline

    def __call__(self, ev: Event) -> None:
        now = time.monotonic()
        first = ev.scope not in self._t0
        t0 = self._t0.setdefault(ev.scope, now)
        line = f"{ev.scope}: " + (f"[{ev.done}/{ev.total}] " if ev.total else "") + ev.message
        if ev.total and 0 < ev.done < ev.total:
            eta = (now - t0) / ev.done * (ev.total - ev.done)
            line += f" (ETA {eta:.0f} s)"
        try:
            if self.tty:
                width = shutil.get_terminal_size((100, 20)).columns - 1
                self.stream.write("\r" + line[:width].ljust(width) + ("\n" if ev.final else ""))
                self._open = not ev.final
            elif first or ev.final or now - self._last >= self.interval_s:
                self.stream.write(line + "\n")
                self._last = now
            self.stream.flush()
        except (OSError, ValueError):  # a closed or full stderr never stops a solve
            pass
        if ev.final:
            self._t0.pop(ev.scope, None)

    def end_line(self) -> None:
        """End a terminal line left open, so that a message after it starts afresh."""
        if self._open:
            try:
                self.stream.write("\n")
                self.stream.flush()
            except (OSError, ValueError):
                pass
            self._open = False


def _isatty(stream: TextIO) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False

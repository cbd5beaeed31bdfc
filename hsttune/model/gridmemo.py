"""Memos of the model layer: design-independent responses kept for the last few dense
grids they were asked for (:func:`on_grid`), and bounded process-wide memos (:class:`Kept`).

A plant's and a delay model's frequency responses do not depend on the controller, and
one validation asks for them on the same dense grid more than once: the loop on its
union grid, the closed-loop responses and a requirement's constants on the analysis
grid (three 7,942-point plant evaluations of ~2 ms each for the classical spec).
:func:`on_grid` returns the value computed before for a grid of the same bytes (read-
only, so bit for bit what computing it again gives), for grids of :data:`MIN_POINTS`
points or more; smaller arrays (a root search's steps) are computed each time.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable

import numpy as np

MIN_POINTS = 128  # smaller arrays (a root search's steps): computing costs less than the key
SIZE = 4  # grids kept per owner (a validation's and a flown check's: 3 at most)
KEY = "_grid_memo"  # the owner's __dict__ entry (left out of its pickle: see state_of)


def on_grid(owner: object, s: np.ndarray, compute: Callable[[np.ndarray], np.ndarray]
            ) -> np.ndarray:
    """``compute(s)``, kept on ``owner`` (a frozen dataclass) by the bytes of ``s``."""
    if s.size < MIN_POINTS:
        return compute(s)
    memo = owner.__dict__.get(KEY)
    if memo is None:
        memo = owner.__dict__.setdefault(KEY, OrderedDict())
    key = (s.shape, s.dtype.str, s.tobytes())
    out = memo.get(key)
    if out is None:
        out = compute(s)
        out.setflags(write=False)
        memo[key] = out
        if len(memo) > SIZE:
            memo.popitem(last=False)
    else:
        memo.move_to_end(key)
    return out


def state_of(owner: object) -> dict:
    """``owner``'s pickled state: its fields, not the memo."""
    return {k: v for k, v in owner.__dict__.items() if k != KEY}


class Kept:
    """A process-wide memo of at most ``size`` values by key, the oldest dropped first."""

    def __init__(self, size: int):
        self.size, self._values = size, {}

    def get(self, key, make: Callable[[], object]):
        """The value kept for ``key``, made by ``make()`` when there is none."""
        v = self._values.get(key)
        if v is None:
            v = self._values[key] = make()
            if len(self._values) > self.size:
                self._values.pop(next(iter(self._values)))
        return v

    def clear(self) -> None:
        self._values.clear()

    def __len__(self) -> int:
        return len(self._values)

"""The model layer's process-wide memos, cleared together.

What a process computed once for every later design (a plant's zeros, a compensator's
realization, a block's roots, a delay model's Pade roots) is kept by the modules that
compute it.  :func:`clear` forgets all of it, so that the next tune computes as a new
process would (the bench's first-tune measurements, :func:`hsttune.solve.nlpcache.clear`).
The values are the same either way: only when they are computed changes.
"""

from __future__ import annotations

from hsttune.model import blocks, loop, plant


def clear() -> None:
    """Forget every memo of the model layer."""
    for module in (blocks, loop, plant):
        module.clear_memos()


def sizes() -> dict[str, int]:
    """How many entries each memo holds, by name (what :func:`clear` empties)."""
    return {k: v for m in (blocks, loop, plant) for k, v in m.memo_sizes().items()}

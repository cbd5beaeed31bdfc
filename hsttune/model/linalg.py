"""scipy.linalg's matrix exponential and eigenvalues, imported on first use.

Importing :mod:`scipy.linalg` costs a process 0.13-0.19 s (scipy 1.17, most of it its
array-API layer).  The modules that call these import them from here, so importing
them does not cost that: the figure helper of ``hsttune tune``
(:mod:`hsttune.show.figserver`) imports the judge's records to draw them, and never
calls either.  The same functions, the same results.
"""

from __future__ import annotations

import numpy as np


def expm(a: np.ndarray) -> np.ndarray:
    """:func:`scipy.linalg.expm`."""
    from scipy.linalg import expm as _expm

    return _expm(a)


def eigvals(a: np.ndarray, b: np.ndarray | None = None) -> np.ndarray:
    """:func:`scipy.linalg.eigvals` (generalized when ``b`` is given)."""
    from scipy.linalg import eigvals as _eigvals

    return _eigvals(a, b)

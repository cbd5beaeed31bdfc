"""The math a formula needs, as a record: one for numpy, one for CasADi.

A formula written once (a block's response, a requirement's slack) takes its
elementary functions from the :class:`Ops` its operands carry
(:class:`hsttune.model.cplx.Cplx.ops`), so it runs unchanged on numpy arrays
(the judge) and on CasADi expressions (the solver): no type sniffing, and
the model layer never imports casadi.  :data:`NUMPY` is here; the CasADi
record is built by :mod:`hsttune.solve.transcription`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np


@dataclass(frozen=True)
class Ops:
    """Elementwise functions and reductions of one numeric back-end."""

    name: str
    exp: Callable[[Any], Any]
    log: Callable[[Any], Any]
    log10: Callable[[Any], Any]
    sqrt: Callable[[Any], Any]
    cos: Callable[[Any], Any]
    sin: Callable[[Any], Any]
    sum: Callable[[Any], Any]  # sum of a column
    dot: Callable[[np.ndarray, Any], Any]  # numeric weights . column


NUMPY = Ops("numpy", np.exp, np.log, np.log10, np.sqrt, np.cos, np.sin, np.sum,
            lambda w, x: float(np.dot(w, x)))

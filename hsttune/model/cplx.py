"""A complex number carried as a (re, im) pair, for symbolic back-ends.

CasADi has no complex type.  Every block formula in :mod:`hsttune.model.blocks` is
written once as a function of ``s`` using only ``+ - * /`` and integer powers,
so it runs unchanged on a complex numpy array (the analysis) and on a
:class:`Cplx` whose parts are CasADi expressions (the optimizer).

The parts may be floats, numpy arrays, or CasADi ``SX``/``DM``/``MX`` objects;
``*`` must be elementwise for them, which it is for all of these.  A value
carries the :class:`~hsttune.model.ops.Ops` of its back-end (numpy unless
built by the solver), which formulas use for ``exp``, ``log`` and the like.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hsttune.model.ops import NUMPY, Ops


@dataclass(frozen=True)
class Cplx:
    """Complex value ``re + 1j*im`` with elementwise arithmetic."""

    re: Any
    im: Any
    ops: Ops = field(default=NUMPY, compare=False)

    # numpy must not try to broadcast an ndarray over a Cplx operand
    __array_ufunc__ = None

    @staticmethod
    def lift(x: Any) -> "Cplx":
        """Return ``x`` as a :class:`Cplx` (real scalars/expressions get im = 0)."""
        if isinstance(x, Cplx):
            return x
        if isinstance(x, (complex, np.complexfloating)) or (
            isinstance(x, np.ndarray) and np.iscomplexobj(x)
        ):
            return Cplx(np.real(x), np.imag(x))
        return Cplx(x, 0.0)

    def _with(self, other: Any) -> Ops:
        """The back-end of a result: a symbolic operand's wins over numpy."""
        if isinstance(other, Cplx) and other.ops is not NUMPY:
            return other.ops
        return self.ops

    def __add__(self, other: Any) -> "Cplx":
        o = Cplx.lift(other)
        return Cplx(self.re + o.re, self.im + o.im, self._with(o))

    __radd__ = __add__

    def __neg__(self) -> "Cplx":
        return Cplx(-self.re, -self.im, self.ops)

    def __sub__(self, other: Any) -> "Cplx":
        o = Cplx.lift(other)
        return Cplx(self.re - o.re, self.im - o.im, self._with(o))

    def __rsub__(self, other: Any) -> "Cplx":
        return Cplx.lift(other) - self

    def __mul__(self, other: Any) -> "Cplx":
        if _is_real(other):
            return Cplx(self.re * other, self.im * other, self.ops)
        o = Cplx.lift(other)
        return Cplx(self.re * o.re - self.im * o.im, self.re * o.im + self.im * o.re,
                    self._with(o))

    __rmul__ = __mul__

    def __truediv__(self, other: Any) -> "Cplx":
        if _is_real(other):
            return Cplx(self.re / other, self.im / other, self.ops)
        o = Cplx.lift(other)
        den = o.re * o.re + o.im * o.im
        return Cplx(
            (self.re * o.re + self.im * o.im) / den,
            (self.im * o.re - self.re * o.im) / den,
            self._with(o),
        )

    def __rtruediv__(self, other: Any) -> "Cplx":
        return Cplx.lift(other) / self

    def __pow__(self, n: int) -> "Cplx":
        if not isinstance(n, (int, np.integer)) or n < 0:
            raise TypeError("Cplx supports non-negative integer powers only")
        out: Cplx = Cplx(1.0, 0.0, self.ops)
        for _ in range(int(n)):
            out = out * self
        return out

    def abs2(self) -> Any:
        """Squared magnitude ``re**2 + im**2`` (smooth, unlike ``abs``)."""
        return self.re * self.re + self.im * self.im

    def to_complex(self) -> np.ndarray:
        """Numeric value as a complex numpy array (parts must be numeric)."""
        return np.asarray(self.re, dtype=float) + 1j * np.asarray(self.im, dtype=float)


def _is_real(x: Any) -> bool:
    """True for a real scalar, real array or (real) symbolic expression."""
    if isinstance(x, Cplx):
        return False
    if isinstance(x, (complex, np.complexfloating)):
        return False
    if isinstance(x, np.ndarray) and np.iscomplexobj(x):
        return False
    return True

"""Brent's bounded scalar minimization: scipy's ``minimize_scalar(method="bounded")``,
the same arithmetic step for step, without importing :mod:`scipy.optimize`.

The judge refines peaks with it (``analysis._peak_db``, ``SampledLoop.peak_db``).
Importing :mod:`scipy.optimize` for that one function cost a ``hsttune tune`` process
about 0.4 s of its start (scipy 1.17: ``import scipy.linalg`` 0.57 s, with
``scipy.optimize`` 0.95 s, medians of 3).  This is a transcription of scipy's
``_minimize_scalar_bounded`` (scipy/optimize/_optimize.py, BSD-3-Clause): the same
operations in the same order, so the same iterates bit for bit and every verdict as
before (``tests/test_brent.py`` compares the two on the judge's own peaks).
"""

from __future__ import annotations

from collections.abc import Callable, Generator, Sequence
from math import sqrt

import numpy as np

_SQRT_EPS = sqrt(2.2e-16)  # scipy's constants, as scipy spells them
_GOLDEN = 0.5 * (3.0 - sqrt(5.0))


def hypot_abs(z: np.ndarray) -> np.ndarray:
    """``|z|`` elementwise as Python's ``abs(complex)`` computes it (libm's hypot), for a
    vectorized function to give a scalar one's values bit for bit: numpy's ``np.abs`` of
    a complex array differs from it in the last bit for about a third of values."""
    z = np.asarray(z)
    return np.hypot(z.real, z.imag)


def bounded_min(func: Callable[[float], float], lo: float, hi: float,
                xatol: float = 1e-5, maxiter: int = 500) -> tuple[float, float, int]:
    """Minimize ``func`` over ``[lo, hi]``: ``(x, func(x), evaluations)``, the ``x``,
    ``fun`` and ``nfev`` that ``scipy.optimize.minimize_scalar(func, bounds=(lo, hi),
    method="bounded", options={"xatol": xatol, "maxiter": maxiter})`` returns."""
    steps = _steps(lo, hi, xatol, maxiter)
    x = next(steps)
    while True:
        try:
            x = steps.send(func(x))
        except StopIteration as done:
            return done.value


def bounded_mins(func: Callable[[np.ndarray], np.ndarray],
                 brackets: Sequence[tuple[float, float, float]], maxiter: int = 500
                 ) -> list[tuple[float, float, int]]:
    """:func:`bounded_min` of ``func`` over each ``(lo, hi, xatol)`` bracket, the brackets
    stepped together: each round evaluates ``func`` once, vectorized, at every unfinished
    bracket's next point (a validation refines 4 peaks on one loop: ~12 rounds instead of
    ~50 single-point evaluations of ~70 us).  Each bracket takes the same steps as alone,
    so its result is :func:`bounded_min`'s wherever ``func`` is elementwise (tested)."""
    out: list = [None] * len(brackets)
    live = {}
    for k, (lo, hi, xatol) in enumerate(brackets):
        steps = _steps(lo, hi, xatol, maxiter)
        live[k] = (steps, next(steps))
    while live:
        keys = list(live)
        fx = func(np.array([live[k][1] for k in keys], dtype=float))
        for k, v in zip(keys, fx):
            steps = live[k][0]
            try:
                live[k] = (steps, steps.send(float(v)))
            except StopIteration as done:
                out[k] = done.value
                del live[k]
    return out


def _steps(lo: float, hi: float, xatol: float, maxiter: int
           ) -> Generator[float, float, tuple[float, float, int]]:
    """Brent's steps: yields each point to evaluate, is sent its value, and returns
    ``(x, fun, nfev)``."""
    if not (np.isfinite(lo) and np.isfinite(hi)):
        raise ValueError("bounded_min: the bounds must be finite")
    if lo > hi:
        raise ValueError("bounded_min: the lower bound exceeds the upper bound")
    a, b = lo, hi
    fulc = a + _GOLDEN * (b - a)
    nfc, xf = fulc, fulc
    rat = e = 0.0
    x = xf
    fx = yield x
    num = 1
    ffulc = fnfc = fx
    xm = 0.5 * (a + b)
    tol1 = _SQRT_EPS * np.abs(xf) + xatol / 3.0
    tol2 = 2.0 * tol1
    while np.abs(xf - xm) > (tol2 - 0.5 * (b - a)):
        golden = 1
        if np.abs(e) > tol1:  # a parabolic fit?
            golden = 0
            r = (xf - nfc) * (fx - ffulc)
            q = (xf - fulc) * (fx - fnfc)
            p = (xf - fulc) * q - (xf - nfc) * r
            q = 2.0 * (q - r)
            if q > 0.0:
                p = -p
            q = np.abs(q)
            r = e
            e = rat
            if (np.abs(p) < np.abs(0.5 * q * r)) and (p > q * (a - xf)) and (p < q * (b - xf)):
                rat = (p + 0.0) / q
                x = xf + rat
                if ((x - a) < tol2) or ((b - x) < tol2):
                    si = np.sign(xm - xf) + ((xm - xf) == 0)
                    rat = tol1 * si
            else:
                golden = 1
        if golden:  # a golden-section step
            e = a - xf if xf >= xm else b - xf
            rat = _GOLDEN * e
        si = np.sign(rat) + (rat == 0)
        x = xf + si * np.maximum(np.abs(rat), tol1)
        fu = yield x
        num += 1
        if fu <= fx:
            if x >= xf:
                a = xf
            else:
                b = xf
            fulc, ffulc = nfc, fnfc
            nfc, fnfc = xf, fx
            xf, fx = x, fu
        else:
            if x < xf:
                a = x
            else:
                b = x
            if (fu <= fnfc) or (nfc == xf):
                fulc, ffulc = nfc, fnfc
                nfc, fnfc = x, fu
            elif (fu <= ffulc) or (fulc == xf) or (fulc == nfc):
                fulc, ffulc = x, fu
        xm = 0.5 * (a + b)
        tol1 = _SQRT_EPS * np.abs(xf) + xatol / 3.0
        tol2 = 2.0 * tol1
        if num >= maxiter:
            break
    return xf, fx, num

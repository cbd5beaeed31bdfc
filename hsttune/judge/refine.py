"""Crossings refined all at once: bracketed roots of a real function of frequency.

The judge finds every gain crossing (|L| = 1) and phase crossing (Im L = 0) as a
sign change between grid points and refines each one.  One root at a time
(``scipy.optimize.brentq``) costs ~10 single-point loop evaluations per crossing;
:func:`bracketed_roots` refines every bracket together, one vectorized
evaluation per step, by the Illinois variant of regula falsi with a bisection
step every fourth iteration (guaranteed convergence, superlinear in practice),
to the same tolerance as before: the bracket narrower than
``xtol + 4 eps |x|`` (tested against brentq).  A bracket where the function is
not finite at a trial point gives NaN (no crossing claimed; the callers drop it).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

XTOL_HZ = 1e-12
MAX_ITER = 200


def bracketed_roots(fun: Callable[[np.ndarray], np.ndarray], lo: np.ndarray,
                    hi: np.ndarray, xtol: float = XTOL_HZ) -> np.ndarray:
    """Roots of ``fun`` (vectorized, real) in each ``[lo_i, hi_i]`` where it changes sign."""
    a = np.array(lo, dtype=float)
    b = np.array(hi, dtype=float)
    if a.size == 0:
        return a
    fa, fb = np.asarray(fun(a), dtype=float), np.asarray(fun(b), dtype=float)
    x = np.where(np.abs(fa) <= np.abs(fb), a, b)
    done = (fa == 0) | (fb == 0)
    x = np.where(fa == 0, a, np.where(fb == 0, b, x))
    last = np.zeros(a.size, dtype=int)  # which end was kept last: -1 a, +1 b, 0 none
    for it in range(MAX_ITER):
        act = ~done & (np.abs(b - a) > xtol + 4 * np.finfo(float).eps * np.abs(b))
        if not act.any():
            break
        with np.errstate(all="ignore"):
            c = (a * fb - b * fa) / (fb - fa)
        bis = (it % 4 == 3) | ~np.isfinite(c) | (c <= np.minimum(a, b)) | (c >= np.maximum(a, b))
        c = np.where(bis, 0.5 * (a + b), c)
        idx = np.nonzero(act)[0]
        fc = np.asarray(fun(c[idx]), dtype=float)
        x[idx] = c[idx]
        lost = ~np.isfinite(fc)  # no sign to go by inside the bracket: no root found
        x[idx[lost]] = np.nan
        zero = (fc == 0) | lost
        done[idx[zero]] = True
        left = np.sign(fc) == np.sign(fa[idx])  # the root lies in [c, b]: c replaces a
        ia, ib = idx[left & ~zero], idx[~left & ~zero]
        # Illinois: the end kept twice in a row has its value halved
        fb[ia] = np.where(last[ia] == 1, 0.5 * fb[ia], fb[ia])
        a[ia], fa[ia], last[ia] = c[ia], fc[left & ~zero], 1
        fa[ib] = np.where(last[ib] == -1, 0.5 * fa[ib], fa[ib])
        b[ib], fb[ib], last[ib] = c[ib], fc[~left & ~zero], -1
    return np.where(done, x, 0.5 * (a + b))

"""Frequency grids that follow the physics.

A log grid misses a zeta = 0.005 peak (0.14 Hz wide at 14 Hz), so grids are
a log-spaced base plus points clustered within a few ``zeta*wn`` of every
lightly damped resonance.  Pure numpy: used by the optimizer (coarse) and by
the validation (dense).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable

import numpy as np


@dataclass(frozen=True)
class Resonance:
    """A lightly damped pole or zero pair: natural frequency (Hz) and damping."""

    f_hz: float
    zeta: float


def cluster(res: Resonance, n: int, halfwidth: float = 6.0, min_rel: float = 0.004) -> np.ndarray:
    """``n`` points within ``f (1 +- halfwidth*zeta)`` of a resonance, uniform in its phase.

    ``f = f0 (1 + zeta tan(phi))`` with ``phi`` uniform: a second-order peak
    changes phase by equal steps between neighbours, so its magnitude is
    never missed by more than ``1 - cos(dphi/2)``.  The relative half-width
    never falls below ``min_rel`` so that undamped pairs (the dipole poles)
    still get a neighbourhood; the centre itself is skipped when ``n`` is
    even (it may be a pole on the imaginary axis).
    """
    if res.zeta == 0.0:
        return axis_cluster(res.f_hz, n)
    zeta = max(res.zeta, min_rel / halfwidth)
    phi = np.linspace(-1.0, 1.0, n) * np.arctan(halfwidth)
    return res.f_hz * (1.0 + zeta * np.tan(phi))


def axis_cluster(f_hz: float, n: int, rel_min: float = 1e-4, rel_max: float = 0.3) -> np.ndarray:
    """Geometric cluster around an undamped pole (a dipole pole, |L| infinite there).

    Offsets ``f * 10^u`` on both sides, ``u`` uniform from ``log10 rel_min`` to
    ``log10 rel_max``: resolves the logarithmic singularity of ``ln|S|``.
    """
    off = np.geomspace(rel_min, rel_max, max(n // 2, 2))
    return f_hz * np.concatenate([1.0 - off[::-1], 1.0 + off])


def frequency_grid_hz(
    f_min_hz: float,
    f_max_hz: float,
    n_log: int,
    resonances: Iterable[Resonance] = (),
    n_per_resonance: int = 41,
    extra_hz: Iterable[float] = (),
    halfwidth: float = 6.0,
) -> np.ndarray:
    """Sorted unique grid: ``n_log`` log-spaced points plus resonance clusters."""
    parts = [np.geomspace(f_min_hz, f_max_hz, n_log)]
    for r in resonances:
        pts = cluster(r, n_per_resonance, halfwidth)
        parts.append(pts[(pts > f_min_hz) & (pts < f_max_hz)])
    parts.append(np.asarray(list(extra_hz), dtype=float))
    f = np.unique(np.concatenate(parts))
    return f[(f >= f_min_hz) & (f <= f_max_hz)]


def band_grid_hz(f_center_hz: float, rel_halfwidth: float, n: int = 41) -> np.ndarray:
    """``n`` points across ``f_center*(1 +- rel_halfwidth)``, centre included."""
    return f_center_hz * (1.0 + rel_halfwidth * np.linspace(-1.0, 1.0, n))


def drop_axis_poles(controller: Any, f_hz: np.ndarray, rel: float = 1e-9) -> np.ndarray:
    """Remove grid points on a pole of ``controller`` (anything with ``zpk()``) on the
    imaginary axis, where |K| is infinite."""
    _, p, _ = controller.zpk()
    axis = np.abs(p[(np.abs(p.real) <= 1e-12 * np.abs(p)) & (np.abs(p) > 0)]) / (2 * np.pi)
    keep = np.ones(len(f_hz), dtype=bool)
    for fa in axis:
        keep &= np.abs(f_hz - fa) > rel * fa
    return f_hz[keep]

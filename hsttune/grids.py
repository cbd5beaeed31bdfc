"""Frequency grids that follow the physics.

A log grid misses a zeta = 0.005 peak (0.14 Hz wide at 14 Hz), so grids are
a log-spaced base plus points clustered within a few ``zeta*wn`` of every
lightly damped resonance.  Pure numpy: used by the optimizer (coarse) and by
the validation (dense).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable

import numpy as np


@dataclass(frozen=True)
class Resonance:
    """A lightly damped pole or zero pair: natural frequency (Hz) and damping."""

    f_hz: float
    zeta: float


def cluster(res: Resonance, n: int, halfwidth: float = 6.0, min_rel: float = 0.004) -> np.ndarray:
    """``n`` points within ``+-halfwidth*zeta*f`` of a resonance, densest at it.

    The relative half-width never falls below ``min_rel`` so that undamped
    pairs (the dipole poles) still get a finite neighbourhood; the resonance
    frequency itself is excluded (it may be a pole on the imaginary axis).
    """
    rel = max(halfwidth * res.zeta, min_rel)
    u = np.linspace(-1.0, 1.0, n)
    # cubic spacing: dense at the centre, but the centre itself is skipped
    u = np.sign(u) * np.abs(u) ** 3
    u = u[np.abs(u) > 1e-9]
    return res.f_hz * (1.0 + rel * u)


def frequency_grid_hz(
    f_min_hz: float,
    f_max_hz: float,
    n_log: int,
    resonances: Iterable[Resonance] = (),
    n_per_resonance: int = 41,
    extra_hz: Iterable[float] = (),
) -> np.ndarray:
    """Sorted unique grid: ``n_log`` log-spaced points plus resonance clusters."""
    parts = [np.geomspace(f_min_hz, f_max_hz, n_log)]
    for r in resonances:
        pts = cluster(r, n_per_resonance)
        parts.append(pts[(pts > f_min_hz) & (pts < f_max_hz)])
    parts.append(np.asarray(list(extra_hz), dtype=float))
    f = np.unique(np.concatenate(parts))
    return f[(f >= f_min_hz) & (f <= f_max_hz)]


def band_grid_hz(f_center_hz: float, rel_halfwidth: float, n: int = 41) -> np.ndarray:
    """``n`` points across ``f_center*(1 +- rel_halfwidth)``, centre included."""
    return f_center_hz * (1.0 + rel_halfwidth * np.linspace(-1.0, 1.0, n))

"""One number format for every table and sentence the tool writes."""

from __future__ import annotations

import numpy as np


def fmt(x: float | str) -> str:
    """4 significant digits (exponent form from 1e4), ``inf``/``-inf``/``nan`` spelled out."""
    if isinstance(x, str):
        return x
    if np.isinf(x):
        return "inf" if x > 0 else "-inf"
    return f"{x:.4g}" if abs(x) < 1e4 or not np.isfinite(x) else f"{x:.3e}"

"""One number format for every table and sentence the tool writes."""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

import numpy as np


def fmt(x: float | str) -> str:
    """4 significant digits (exponent form from 1e4), ``inf``/``-inf``/``nan`` spelled out."""
    if isinstance(x, str):
        return x
    if np.isinf(x):
        return "inf" if x > 0 else "-inf"
    return f"{x:.4g}" if abs(x) < 1e4 or not np.isfinite(x) else f"{x:.3e}"


def jsonable(x: Any) -> Any:
    """``x`` for strict JSON: numpy scalars as Python numbers, inf as ``"inf"``/``"-inf"``,
    nan as None, containers recursively."""
    if isinstance(x, dict):
        return {k: jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (float, np.floating)):
        x = float(x)
        if np.isinf(x):
            return "inf" if x > 0 else "-inf"
        return None if np.isnan(x) else x
    if isinstance(x, np.integer):
        return int(x)
    return x


def metrics_json(m: Any) -> dict:
    """A metrics record (a dataclass with ``gain_crossings``/``phase_crossings`` lists of
    crossings) as design.json stores it: crossings as ``[f_hz, value]`` pairs."""
    d = asdict(m)
    for k in ("gain_crossings", "phase_crossings"):
        d[k] = [[c["f_hz"], c["value"]] for c in d[k]]
    return jsonable(d)

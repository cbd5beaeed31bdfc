"""The multi-start's start values: start 0 the spec's initial values, the others a seeded
spread around them; and draws uniform inside the bounds (the bench's and the tests'
random starts)."""

from __future__ import annotations

import numpy as np

from hsttune.spec.specfile import Spec


def start_values(spec: Spec, index: int, rng: np.random.Generator) -> dict[str, float]:
    """Start 0: the spec's initial values; others: log-normal spread, clipped to bounds."""
    vals = {p.name: p.init for p in spec.params}
    if index == 0:
        return vals
    for p in spec.free:
        if p.scale == "log":
            v = p.init * np.exp(rng.normal(0.0, spec.solver.perturb))
        else:
            v = p.init + rng.normal(0.0, spec.solver.perturb) * (p.upper - p.lower) / 4
        vals[p.name] = float(np.clip(v, p.lower, p.upper))
    return vals


def uniform_starts(spec: Spec, n: int, seed: int) -> list[dict[str, float]]:
    """``n`` start values drawn uniformly inside the free parameters' bounds
    (log-uniform for log-scaled ones); draw ``i`` is the same for every ``n > i``."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        v = {}
        for p in spec.free:
            if p.scale == "log":
                v[p.name] = float(np.exp(rng.uniform(np.log(p.lower), np.log(p.upper))))
            else:
                v[p.name] = float(rng.uniform(p.lower, p.upper))
        out.append(v)
    return out

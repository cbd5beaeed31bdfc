"""The judge: a spec's requirements checked on a design by the independent analysis.

numpy/scipy/python-control only; never imports casadi (a test asserts it).
Each requirement is judged twice: by its exact definition on the analysis
(crossings refined by root finding, dense-grid peaks, closed-loop poles, the
eq. (9) simulation), and by its own slack formula on the dense grid, whose
worst frequencies the tuner adds to its grid when a requirement fails
between its grid points.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hsttune.judge.analysis import Metrics, analysis_grid_hz, analyze
from hsttune.model.blocks import Controller
from hsttune.model.cplx import Cplx
from hsttune.model.loop import Context, Loop
from hsttune.judge.verdicts import Verdict, verdict
from hsttune.spec.requirements import Requirement, Sites
from hsttune.spec.specfile import Spec

SLACK_TOL = 1e-6


@dataclass(frozen=True)
class Validation:
    """A design judged against a spec."""

    metrics: Metrics
    verdicts: tuple[Verdict, ...]
    grid_worst: dict[str, tuple[float, float]]  # requirement -> (min grid slack, f_hz)
    worst_hz: dict[str, np.ndarray]  # failing requirement -> frequencies to add
    objective_db: float
    hard: frozenset[str]  # names of the hard requirements

    @property
    def stable(self) -> bool:
        return bool(self.metrics.stable)

    @property
    def ok(self) -> bool:
        """Closed-loop stable and every hard requirement met."""
        return self.stable and all(v.met for v in self.verdicts if v.name in self.hard)


def loop_of(spec: Spec, controller: Controller) -> Loop:
    return Loop.of(controller, spec.delay, spec.plant, spec.scenario)


def grid_slack(req: Requirement, loop: Loop, f_hz: np.ndarray, ctx: Context,
               l_at: Callable[[np.ndarray], np.ndarray] | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
    """The requirement's slack formula evaluated numerically: (slack, f_hz) at its sites.
    ``l_at``: L at given frequencies (Hz), default ``loop.L`` evaluated there."""
    idx = np.nonzero(req.site_mask(f_hz))[0]
    f = f_hz[idx]
    lval = l_at(f) if l_at is not None else loop.L(2j * np.pi * f)
    sites = Sites(idx, Cplx(lval.real, lval.imag), req.constants(f, ctx))
    return np.asarray(req.slack(sites), dtype=float).ravel(), f


def _l_on(loop: Loop, f_dense: np.ndarray, extra_hz: np.ndarray
          ) -> Callable[[np.ndarray], np.ndarray]:
    """L at frequencies of ``f_all``, the dense grid ``f_dense`` (sorted, read-only) and
    ``extra_hz`` merged: every requirement's sites are points of it (the
    validation evaluated L there once per requirement: ~1.2 ms each, 9 per classical
    validation).  On ``f_dense`` it is the analysis's L (``Loop.responses``, computed once),
    at the other points evaluated here.  Elementwise, so each value is the one evaluating
    at that frequency alone gives (tested)."""
    f_all = np.unique(np.concatenate([f_dense, extra_hz]))
    on_dense = np.isin(f_all, f_dense)
    if int(on_dense.sum()) == len(f_dense):  # f_dense: sorted and without repeats
        l_all = np.empty(len(f_all), dtype=complex)
        l_all[on_dense] = loop.responses(f_dense)["L"]
        l_all[~on_dense] = loop.L(2j * np.pi * f_all[~on_dense])
    else:
        l_all = loop.L(2j * np.pi * f_all)

    def at(f: np.ndarray) -> np.ndarray:
        i = np.minimum(np.searchsorted(f_all, f), len(f_all) - 1)
        if not np.array_equal(f_all[i], f):
            return loop.L(2j * np.pi * f)
        return l_all[i]
    return at


def _local_minima(sl: np.ndarray, f: np.ndarray, n: int = 4) -> np.ndarray:
    neg = np.nonzero(sl < -SLACK_TOL)[0]
    if len(neg) == 0:
        return np.array([])
    is_min = np.ones(len(sl), dtype=bool)
    is_min[1:] &= sl[1:] <= sl[:-1]
    is_min[:-1] &= sl[:-1] <= sl[1:]
    cand = neg[is_min[neg]]
    cand = cand[np.argsort(sl[cand])][:n]
    return f[cand]


def validate(spec: Spec, controller: Controller) -> Validation:
    """Judge ``controller`` against every requirement of ``spec``."""
    loop = loop_of(spec, controller)
    ctx = Context(loop.plant, spec.delay, spec.scenario)
    ref = ctx.reference_loop("original" if spec.is_hst else "open_loop")
    metrics = analyze(loop, ref, spec_hz=spec.disturbance_hz)
    f_dense = analysis_grid_hz(loop, spec_hz=spec.disturbance_hz)
    verdicts, grid_worst, worst_hz = [], {}, {}
    in_nlp = [r for r in spec.requirements if r.in_nlp]
    l_at = _l_on(loop, f_dense, np.concatenate([r.required_hz() for r in in_nlp] or [[]]))
    for r in spec.requirements:
        v = verdict(r, metrics, loop)
        if r.in_nlp:
            f_r = np.unique(np.concatenate([f_dense, r.required_hz()]))
            sl, f = grid_slack(r, loop, f_r, ctx, l_at)
            if not r.pointwise:
                grid_worst[r.name] = (float(sl[0]), float("nan"))
            elif len(sl):
                i = int(np.argmin(sl))
                grid_worst[r.name] = (float(sl[i]), float(f[i]))
                adds = _local_minima(sl, f)
                if len(adds) and not v.met:
                    worst_hz[r.name] = adds
                elif not v.met and np.isfinite(v.f_hz):
                    worst_hz[r.name] = np.array([v.f_hz])
        verdicts.append(v)
    hard = frozenset(r.name for r in spec.requirements if r.hard)
    return Validation(metrics, tuple(verdicts), grid_worst, worst_hz,
                      spec.objective.value(metrics), hard)

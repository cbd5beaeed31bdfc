"""The NLP's vectors by name: the decision vector's parts, its bounds, and the
requirement thresholds that enter as parameters.

What is passed at solve time rather than built into the graph lives here: the
free parameters' bounds (``lbx``/``ubx``, :func:`x_bounds`) and the NLP
requirements' thresholds (:class:`Thresholds`, e.g. ``rolloff.min_db``), so that
specs that differ only in them share one built NLP (:mod:`hsttune.solve.nlpcache`):
every point of a Pareto sweep of a threshold, for one.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from hsttune.spec.specfile import Spec


@dataclass(frozen=True)
class XLayout:
    """Named parts of the decision vector ``x``: no hand indexing.

    ``free``: the free parameters (in their scale, spec order); ``t``: the
    objective's epigraph variable (dB); ``soft``: each soft requirement's
    elastic slack, by name.
    """

    free: slice
    t: int
    soft: dict[str, int]
    size: int
    # robust tuning: one elastic variable per requirement imposed on the scenario
    # models, after the soft slacks (hsttune.solve.transcription.ELASTIC_WEIGHT)
    elastic: dict[str, int] = dataclasses.field(default_factory=dict)

    @staticmethod
    def of(n_free: int, soft_names: list[str], elastic_names: tuple[str, ...] = ()
           ) -> XLayout:
        n0 = n_free + 1 + len(soft_names)
        return XLayout(slice(0, n_free), n_free,
                       {n: n_free + 1 + i for i, n in enumerate(soft_names)},
                       n0 + len(elastic_names),
                       {n: n0 + i for i, n in enumerate(elastic_names)})

    @property
    def n_slack(self) -> int:
        """The soft slacks and the elastics: each in [0, 1e3]."""
        return len(self.soft) + len(self.elastic)


def x_bounds(spec: Spec, n_soft: int) -> tuple[np.ndarray, np.ndarray]:
    """``lbx``, ``ubx``: the free parameters' bounds in their scale, ``t``'s box, the
    ``n_soft`` soft slacks' and elastics' range.  Passed at solve time, never part of
    the graph."""
    lo = [np.log(p.lower) if p.scale == "log" else p.lower for p in spec.free]
    hi = [np.log(p.upper) if p.scale == "log" else p.upper for p in spec.free]
    t_box = 1e3 if spec.objective.kind != "none" else 0.0  # t is unused without an objective
    return np.array(lo + [-t_box] + [0.0] * n_soft), np.array(hi + [t_box] + [1e3] * n_soft)


@dataclass(frozen=True)
class Thresholds:
    """The NLP requirements' thresholds (each type's ``Requirement.thresholds``) as one
    parameter vector of the NLP.

    ``reqs``: each requirement as its ``slack`` sees it, the attributes its thresholds
    are read through being entries of ``sym``, so that its own formula (the judge's,
    unchanged) builds rows that take them as parameters; ``fields``: (requirement
    index, attribute) of each entry, in ``sym`` order.  The values passed are those
    attributes as numpy computes them (e.g. ``sin^2(PM/2)``): the rows are the ones a
    graph with the numbers built in evaluates, to the last bit.
    """

    reqs: tuple
    sym: Any
    fields: tuple[tuple[int, str], ...]

    @staticmethod
    def of(reqs: list, sym_type: Any) -> Thresholds:
        """``sym_type``: the graph's symbol type (``casadi.MX`` or ``SX``)."""
        fields = tuple((k, a) for k, r in enumerate(reqs) for a in r.thresholds.values())
        sym = sym_type.sym("thresholds", len(fields))
        subs: list[dict] = [{} for _ in reqs]
        for i, (k, a) in enumerate(fields):
            subs[k][a] = sym[i]
        return Thresholds(tuple(_Symbolic(r, s) if s else r for r, s in zip(reqs, subs)), sym,
                          fields)

    def values(self, reqs: list) -> np.ndarray:
        """The threshold attributes of ``reqs`` (the NLP requirements of the spec being
        solved, in the order the NLP was built for), in ``sym`` order."""
        return np.array([float(getattr(reqs[k], a)) for k, a in self.fields])


class _Symbolic:
    """A requirement whose threshold attributes read as symbols, for its ``slack``."""

    def __init__(self, req: Any, subs: dict):
        self.req, self.subs = req, subs

    def __getattr__(self, name: str) -> Any:
        return self.subs[name] if name in self.subs else getattr(self.req, name)

    def slack(self, sites: Any) -> Any:
        return type(self.req).slack(self, sites)


def without_thresholds(r: Any) -> Any:
    """``r`` with its threshold fields blanked: what of it the graph depends on."""
    return dataclasses.replace(r, **dict.fromkeys(r.thresholds)) if r.thresholds else r

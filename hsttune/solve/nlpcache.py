"""Built NLPs kept across ``tune()`` calls in one process, keyed by what defines them.

Building an NLP (the CasADi graph of a :class:`~hsttune.solve.transcription.Transcription`
and its ``nlpsol`` instances) costs about as much as a classical solve (0.14 s of a
0.5 s tune, ``results/bench.md``).  A second tune of the same spec, a sweep's fallback
multi-start or repair, and the stages of a robust homotopy build the same NLPs again;
:data:`CACHE` serves them from memory instead.

The key (:func:`nlp_key`) holds everything that enters the graph or the solvers'
options, and nothing else:

- the controller's structure: block kinds and labels, each parameter's name, whether
  it is free, its scale, and its initial value (a fixed one is a constant of the graph;
  a free one's sets the grid's and the scenario slots' sizes through the controller's
  poles at the initial values);
- the NLP requirements (``in_nlp``) as declared objects: every field of each but its
  thresholds (``Requirement.thresholds``: ``rolloff.min_db`` and the like, parameters of
  the NLP, :class:`~hsttune.solve.layout.Thresholds`), back-offs included (a class
  constant: the class is part of a requirement's equality); time-domain requirements
  never enter the graph;
- the objective, the plant, the delay model, the sampling period, mapping and word (the
  scenario rows' filters as flown, :mod:`hsttune.model.flownfilter`, and whether they
  are built at all), the ``[scenario]``, the ``[grid]`` and the
  ``[uncertainty]`` section (the envelope bounds and the scenario back-off);
- the frequency grid itself (its bytes), the number of scenario slots, and the
  transcription's module constants (symbol type, refinement slots, guard tolerances);
- the Ipopt options.

What is cached: the transcription, its ``(x, p) -> (f, g)`` function, the Ipopt
instances (cold, and warm once built) and the constraint function.  The SQP instance
a start here runs on is built per tune from the cached function
(:class:`hsttune.solve.session.Built` says why: qpOASES hot-starts from its last QP, so
a shared one would carry one tune's state into the next); the cache holds one more,
never called in this process, whose copies forked children run their starts on.

The free parameters' bounds are not in it: they enter only ``lbx``/``ubx``, passed at
solve time, and the clip of :meth:`~hsttune.solve.transcription.Transcription.decode`;
nor are the thresholds, passed in ``p``.  A cached transcription is handed out re-bound
to the asking spec (:func:`rebind`), so its bounds and thresholds are the ones solved
for: the points of a threshold's Pareto sweep share one NLP.

:data:`CACHE` is a least-recently-used store of :data:`DEFAULT_SIZE` NLPs; a built NLP
held costs memory (the process grew by 20 MB building the classical one, 2,112 rows, and
by 80 MB for the robust one, 15,360 rows: cold Ipopt instance only), so six robust NLPs
are about half a gigabyte.  ``HSTTUNE_NLP_CACHE=N`` sets the size (0 turns it off) and
:func:`clear` empties it.
"""

from __future__ import annotations

import copy
import os
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from hsttune.model import memos
from hsttune.solve import transcription
from hsttune.solve.layout import without_thresholds, x_bounds
from hsttune.spec.specfile import Spec

DEFAULT_SIZE = 6
# transcription constants that shape the graph (read at key time: a patched value counts)
GRAPH_CONSTANTS = ("SYM", "SLOTS", "SLOT_OFF", "GUARD_TOL", "SCENARIO_SUB",
                   "SCENARIO_HEADROOM", "SCENARIO_GUARD_TOL", "FULL_GRID_KINDS", "ELASTIC_WEIGHT")


def frozen(d: Any) -> Any:
    """A dict of options as a hashable, order-free tuple (nested dicts too)."""
    if isinstance(d, dict):
        return tuple(sorted((k, frozen(v)) for k, v in d.items()))
    return d


@dataclass(frozen=True)
class NlpKey:
    """What defines a built NLP, by part (see the module docstring); hashable."""

    graph: tuple  # the transcription's module constants
    blocks: tuple  # (kind, label, ((name, free, scale, init), ...)) per block
    requirements: tuple  # the NLP requirements, thresholds blanked
    objective: Any
    loop: tuple  # plant, delay model, sample period, mapping, word, [scenario]
    grid: tuple  # [grid], and the NLP grid's size and bytes
    uncertainty: tuple  # [uncertainty], scenario slots
    options: tuple  # Ipopt's


def nlp_key(spec: Spec, f_hz: np.ndarray, n_scenarios: int, opts: dict) -> NlpKey:
    """What defines a built NLP (see the module docstring): equal keys, the same NLP.

    ``opts``: the Ipopt options (an ``iteration_callback`` excluded: one is made per
    build).  The SQP solver is not cached (:class:`hsttune.solve.session.Built`).
    """
    f = np.ascontiguousarray(f_hz, dtype=float)
    blocks = tuple((b.kind, b.label, tuple((p.name, p.free, p.scale, p.init) for p in b.params))
                   for b in spec.blocks)
    return NlpKey(
        graph=tuple((c, getattr(transcription, c)) for c in GRAPH_CONSTANTS),
        blocks=blocks,
        requirements=tuple(without_thresholds(r) for r in spec.requirements if r.in_nlp),
        objective=spec.objective,
        loop=(spec.plant, spec.delay, spec.implementation.sample_s, spec.implementation.method,
              spec.implementation.word, spec.scenario),
        grid=(spec.grid, len(f), f.tobytes()),
        uncertainty=(spec.uncertainty, n_scenarios),
        options=frozen({k: v for k, v in opts.items() if k != "iteration_callback"}),
    )


def rebind(tr: transcription.Transcription, spec: Spec) -> transcription.Transcription:
    """``tr`` (built for a spec with the same :func:`nlp_key`) as ``spec``'s: the same
    graph and symbols, with ``spec``'s own parameter bounds and requirement records
    (whose thresholds :meth:`~hsttune.solve.transcription.Transcription.param_values`
    passes).

    A shallow copy: the graph is shared, nothing of ``tr`` is changed.
    """
    out = copy.copy(tr)
    out.spec = spec
    out.nlp_reqs = [r for r in spec.requirements if r.in_nlp]
    assert [r.name for r in out.nlp_reqs] == [r.name for r in tr.nlp_reqs]
    out.lbx, out.ubx = x_bounds(spec, tr.layout.n_slack)
    return out


class NlpCache:
    """Least-recently-used built NLPs by :func:`nlp_key`; ``size`` 0 keeps none.

    ``hits`` and ``misses`` count the look-ups since the last :meth:`clear`.
    """

    def __init__(self, size: int = DEFAULT_SIZE):
        self.size = size
        self._store: OrderedDict = OrderedDict()
        self.hits = self.misses = 0

    def get(self, key: NlpKey, build: Callable[[], Any]) -> Any:
        """The entry under ``key``; built by ``build()`` (and kept) on a miss."""
        if key in self._store:
            self._store.move_to_end(key)
            self.hits += 1
            return self._store[key]
        self.misses += 1
        entry = build()
        if self.size > 0:
            self._store[key] = entry
            while len(self._store) > self.size:
                self._store.popitem(last=False)
        return entry

    def clear(self) -> None:
        """Forget every NLP (and the counts)."""
        self._store.clear()
        self.hits = self.misses = 0

    def __len__(self) -> int:
        return len(self._store)


def _size_from_env() -> int:
    try:
        return max(0, int(os.environ.get("HSTTUNE_NLP_CACHE", DEFAULT_SIZE)))
    except ValueError:
        return DEFAULT_SIZE


CACHE = NlpCache(_size_from_env())


def clear() -> None:
    """Empty the process's NLP cache and the model layer's memos
    (:mod:`hsttune.model.memos`): the next tune builds its NLPs and computes as a new
    process would."""
    CACHE.clear()
    memos.clear()

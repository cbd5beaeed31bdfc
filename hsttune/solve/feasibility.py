"""The least relaxation of hard requirements that makes a built NLP feasible.

After Ipopt reports a Pareto point's NLP infeasible, :func:`min_relaxation` asks
how far the swept bound alone must give, from a design that meets every other
requirement (the neighbour's): a positive minimum means refinement, which only
adds rows, cannot help (:mod:`hsttune.solve.tuner`, :mod:`hsttune.solve.sweeps`).
The problem is the NLP's own function composed with a shift of its relaxation
parameters, solved by the tuner's SQP.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from hsttune.solve.interrupt import solving
from hsttune.solve.session import (RELAXED_STATUS, Built, Problem, SolveOutcome, guard_bias,
                                   ipopt_options, silenced, sqp_options, start_point)
from hsttune.spec.specfile import Spec


# A proof of infeasibility is a minimal relaxation above this (summed over the hard
# requirements, in their own units: dB, deg, Hz, ...); below it the NLP is feasible
FEAS_TOL = 1e-3


@dataclass(frozen=True)
class Relaxation:
    """What the NLP on its grid needs relaxed to be feasible, by hard requirement, in the
    requirement's own units, measured from the requirement as the judge states it (the
    NLP back-off not counted): the minimum of their sum that the SQP found from a start
    (a local certificate, as Ipopt's ``Infeasible_Problem_Detected`` is).  ``ok``: the
    SQP converged; ``proven``: it converged above :data:`FEAS_TOL`; ``values``: the
    design it ended at (with ``ok`` and not ``proven``, one the NLP accepts)."""

    by_req: dict[str, float]
    iterations: int
    ok: bool
    values: dict = dataclasses.field(default_factory=dict)  # the design it ended at

    @property
    def total(self) -> float:
        return float(sum(self.by_req.values()))

    @property
    def proven(self) -> bool:
        return self.ok and self.total > FEAS_TOL

    def text(self) -> str:
        return describe(self.by_req)


def describe(by_req: dict[str, float]) -> str:
    """e.g. ``'margins' by 0.318``: the requirements a relaxation relaxes, largest first."""
    parts = sorted(((v, k) for k, v in by_req.items() if v > FEAS_TOL / 10), reverse=True)
    return ", ".join(f"'{k}' by {v:.3g}" for v, k in parts) or "none"


def _feasibility_solver(b: Built, hard: list[int]):
    """``min sum(r)`` over (x, r >= 0), the NLP's rows with ``r_k`` added to hard
    requirement ``k``'s relaxation: the composed NLP function, solved by the SQP."""
    nx, npar = int(b.tr.x.numel()), int(b.tr.p.numel())
    X, P = ca.MX.sym("x", nx + len(hard)), ca.MX.sym("p", npar)
    r = X[nx:]
    shift = ca.DM.zeros(npar, len(hard))
    for j, k in enumerate(hard):
        shift[1 + k, j] = 1.0  # p[1 + k]: requirement k's relaxation (Transcription)
    g = b.nlp(x=X[:nx], p=P + ca.mtimes(shift, r))["g"]
    return silenced(ca.nlpsol, "hsttune_feasibility", "sqpmethod",
                    {"x": X, "p": P, "f": ca.sum1(r), "g": g},
                    {**sqp_options(b.tr.spec), "max_iter": 200})


def min_relaxation(problem: Problem, b: Built, values: dict[str, float], p: np.ndarray,
                   times: dict, names: tuple[str, ...] | None = None) -> Relaxation:
    """The least relaxation of the hard requirements ``names`` (default: every hard one)
    that makes ``b``'s NLP (parameters ``p``) feasible, searched from ``values`` by the
    SQP.  From a design that meets every other requirement (a Pareto neighbour's, whose
    swept bound moved) it is the local answer to how far that bound can go: a
    positive minimum means refinement (which only adds rows) cannot make the NLP
    feasible; zero means the NLP is feasible, and its solution a start that is."""
    tr = b.tr
    hard = [k for k, q in enumerate(tr.nlp_reqs)
            if q.hard and (names is None or q.name in names)]
    pf = np.array(p, dtype=float)
    for k in hard:  # the requirement as the judge states it: the back-off undone
        pf[1 + k] += tr.nlp_reqs[k].backoff
    return _least(problem, b, start_point(tr, b.gfun, values, pf), pf, times, hard)


def relaxed_candidate(problem: Problem, b: Built, x0: np.ndarray, p: np.ndarray,
                      times: dict) -> SolveOutcome | None:
    """A Pareto point's candidate where neither the SQP nor the warm Ipopt converged from
    ``x0`` and the NLP has no feasible point near it: the design at the least relaxation
    of every hard requirement (their rows as the NLP states them: back-offs and flown
    tightening kept), for the judge to decide.  None when that least relaxation is zero
    (the NLP is feasible there: the cold Ipopt runs) or did not converge.

    At the edge of a front the NLP's rows are stricter than the judge: the margins' oval
    excludes more of the Nichols plane than the gain and phase margins do, and the
    back-offs add to it.  The cold Ipopt there spends hundreds of iterations (~9 ms each)
    before ``Infeasible_Problem_Detected`` or its iteration limit; this SQP takes ~10.
    The roll-off sweep's 29 dB point (25 points from 6 to 30 dB): 9.9 -> 2.5 s, and
    validated at Ms 7.727 dB instead of 7.812 (the oval relaxed by 0.03; the judge's
    PM 33 deg, GM 5.2 dB).  Only the points of a sweep use it (``tune(bound=...)``).
    """
    tr = b.tr
    hard = [k for k, q in enumerate(tr.nlp_reqs) if q.hard]
    rel = _least(problem, b, x0, np.asarray(p, dtype=float), times, hard)
    if not rel.ok or rel.total <= FEAS_TOL:
        return None
    return SolveOutcome(rel.values, None, RELAXED_STATUS, rel.iterations, "sqp",
                        relaxation={k: v for k, v in rel.by_req.items() if v > FEAS_TOL / 10})


def _least(problem: Problem, b: Built, x: np.ndarray, pf: np.ndarray, times: dict,
           hard: list[int]) -> Relaxation:
    """``min sum(r)`` for the hard requirements ``hard`` from the scaled point ``x``
    (parameters ``pf``), by the SQP."""
    tr = b.tr
    key = (id(b), tuple(hard))
    if key not in problem._feasibility:
        problem._feasibility[key] = _feasibility_solver(b, hard)
    solver = problem._feasibility[key]
    g = np.asarray(b.gfun(x, pf)).ravel()
    r0 = [max(0.0, -float(np.nanmin(g[tr.rows_of(tr.nlp_reqs[k].name)], initial=0.0))) + 1e-3
          for k in hard]
    lbx = np.concatenate([tr.lbx, np.zeros(len(hard))])
    ubx = np.concatenate([tr.ubx, np.full(len(hard), np.inf)])
    t0 = time.perf_counter()
    try:
        with solving():
            sol = silenced(solver, x0=np.concatenate([x, r0]), p=pf, lbx=lbx, ubx=ubx,
                           lbg=0.0, ubg=np.inf)
    finally:
        times["feasibility"] = times.get("feasibility", 0.0) + time.perf_counter() - t0
    st = solver.stats()
    xs = np.asarray(sol["x"]).ravel()
    r = xs[len(tr.lbx):]
    ok = bool(st.get("success")) and bool(np.all(np.isfinite(xs)))
    return Relaxation({tr.nlp_reqs[k].name: float(v) for k, v in zip(hard, r)},
                      int(st["iter_count"]), ok, tr.decode(xs[:len(tr.lbx)]) if ok else {})


def least_relaxation(spec: Spec, values: dict[str, float], names: tuple[str, ...]
                     ) -> Relaxation:
    """The least relaxation of the hard requirements ``names`` that makes ``spec``'s NLP
    feasible, searched from the design ``values``
    (:func:`~hsttune.solve.feasibility.min_relaxation`; the NLP from the process's cache)."""
    problem = Problem(spec, ipopt_options(spec))
    b = problem.get()
    p = b.tr.param_values(guard_bias(b.tr, values), {}, problem.tighten)
    with np.errstate(all="ignore"):
        return min_relaxation(problem, b, values, p, {}, names)

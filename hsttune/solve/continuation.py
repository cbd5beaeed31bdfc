"""The relax-and-tighten continuation of a start (:func:`relax_and_tighten`), and the
scenario slots filled for a solve (:func:`with_scenarios`), as
:mod:`hsttune.solve.tuner` uses them."""

from __future__ import annotations

import numpy as np

from hsttune.solve.scenarios import fold_flown, folded
from hsttune.solve.session import (Problem, SolveOutcome, guard_bias, rebias, solve_nlp,
                                   start_point)


def with_scenarios(problem: Problem, tr, p: np.ndarray, values: dict[str, float]) -> np.ndarray:
    """``p`` with the scenario slots filled, each model's guard bias made exact at
    ``values`` on its NLP grid (kept in ``problem.scenarios``)."""
    if problem.fold:
        fold_flown(problem, values)
    problem.scenarios[:] = [rebias(problem.spec, sc, values, tr.scenario_n)
                            for sc in problem.scenarios]
    return tr.scenario_values(p, problem.scenarios)


# Relax-and-tighten continuation: the hard requirements' relaxations, as
# fractions of what the start violates them by, solved in turn (each stage
# resumes the previous one).  On random starts inside the bounds it validates
# about three times as many as a direct solve (results/bench.md, section 2).
CONTINUATION = (1.0, 0.5, 0.2, 0.0)


def relax_and_tighten(problem: Problem, values: dict[str, float], times: dict) -> SolveOutcome:
    """Solve from ``values`` with every violated hard requirement relaxed by its
    violation there (so the start is feasible but for the stability guard),
    then tighten the relaxations to zero, resuming each stage from the last.

    A feasible path keeps the Nyquist curve off the margin region, so a design
    that became stable in the first stage stays so while the requirements
    tighten; a direct solve from a poor start instead tends to end locally
    infeasible.  Returns the last stage's solve, with the total iterations.
    """
    b = problem.get()
    tr, gfun = b.tr, b.gfun
    bias = guard_bias(tr, values)
    p = tr.param_values(bias)
    if problem.n_scenarios:
        p = with_scenarios(problem, tr, p, values)
    g = np.asarray(gfun(start_point(tr, gfun, values, p), p)).ravel()
    need = {}
    for r in tr.nlp_reqs:
        worst = float(np.nanmin(g[tr.rows_of(r.name)], initial=np.inf))
        if r.hard and worst < 0:
            need[r.name] = 1.05 * -worst + 0.05
    warm, status, iters = None, "", 0
    for stage, frac in enumerate(CONTINUATION if need else (0.0,)):
        if stage:  # the guard's quadrature bias, exact again at this stage's start
            bias = guard_bias(tr, values)
        relax = dict(problem.tighten)
        for k, v in need.items():
            relax[k] = relax.get(k, 0.0) + v * frac
        # folded scenario rows: the stage's relaxation without the nominal flown correction
        srelax = {k: v * frac for k, v in need.items()} if folded(problem) else None
        p = tr.param_values(bias, relax=relax, scenario_relax=srelax)
        if problem.n_scenarios:
            p = with_scenarios(problem, tr, p, values)
        out = solve_nlp(b, values, p, warm, times)
        values, warm, status = out.values, out.warm, out.status
        iters += out.iterations
    return SolveOutcome(values, warm, status, iters)

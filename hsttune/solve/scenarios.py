"""Robust and flown strategy of a tune: scenario models grown by the worst-case search,
and the sampled-data defect correction.

Both re-solve the one built NLP by changing its parameters: a scenario model
fills a slot (:meth:`hsttune.solve.transcription.Transcription.scenario_values`),
a correction tightens a requirement's relaxation parameter.
"""

from __future__ import annotations

import numpy as np

from hsttune.judge.robust import worst_members
from hsttune.solve.session import Problem, scenario_model

# Sampled-data defect correction: a candidate the continuous judge validates but the
# flown check (its stored 40 Hz realization in the exact sampled-data loop) does
# not is re-solved with each failing requirement tightened in the NLP by its
# shortfall as flown, mapped to the NLP's slack unit, times FLOWN_SAFETY.
FLOWN_CORRECTIONS = 3
FLOWN_SAFETY = 1.5


def tighten_for_flown(problem: Problem, flown) -> bool:
    """Tighten the failing requirements' NLP rows (``problem.tighten``); False when
    nothing can be tightened (a failure the NLP has no row for)."""
    reqs = {r.name: r for r in problem.spec.requirements if r.in_nlp}
    done = False
    for v in flown.failing():
        r = reqs.get(v.name)
        if r is None:
            continue
        short = -v.slack
        if r.kind == "margins" and v.unit == "deg":
            amount = np.radians(short) / np.tan(np.radians(r.pm_deg) / 2)
        elif r.kind == "margins":
            amount = 2 * short / r.gm_db
        elif r.kind == "bandwidth":
            amount = 30 * np.log10(1 + short / max(r.target_hz - r.tol_hz, 1e-9))
        else:  # dB slacks
            amount = short
        problem.tighten[r.name] = problem.tighten.get(r.name, 0.0) - FLOWN_SAFETY * amount - 0.01
        done = True
    return done


def scenario_members(problem: Problem) -> list:
    """The scenario models' members, for the final check (the judge re-judges them)."""
    return [sc.member for sc in problem.scenarios]


def grow_scenarios(problem: Problem, values: dict[str, float], round_: int
                    ) -> tuple[int, int]:
    """The robust search (corners, seeded sample, local search) on the candidate;
    its worst violators become scenario models of the NLP while slots are free.
    Returns (failing members found, scenarios added); (0, 0): none checked fails."""
    spec, uset = problem.spec, problem.uset
    s = spec.uncertainty.search
    with np.errstate(all="ignore"):
        bad = worst_members(spec, spec.controller(values), uset, s.samples, s.seed + round_,
                            s.local, n_add=6)
    added = 0
    for j in bad:  # distinct from every scenario so far, the ones just added included
        if len(problem.scenarios) >= problem.n_scenarios:
            break
        if not any(near(uset, j.member, sc.member) for sc in problem.scenarios):
            problem.scenarios.append(scenario_model(spec, uset, j.member, values))
            added += 1
    return len(bad), added


def near(uset, a, b, tol: float = 0.05) -> bool:
    """Two members within ``tol`` of each other in every coordinate, relative to its range."""
    return all(abs(a.values[c.name] - b.values[c.name]) <= tol * max(c.upper - c.lower, 1e-12)
               for c in uset.coordinates)

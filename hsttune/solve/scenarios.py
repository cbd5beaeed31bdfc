"""Robust and flown strategy of a tune: scenario models grown by the worst-case search,
and the sampled-data defect correction.

Both re-solve the one built NLP by changing its parameters: a scenario model
fills a slot (:meth:`hsttune.solve.transcription.Transcription.scenario_values`),
a correction tightens a requirement's relaxation parameter.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from hsttune.judge.parallel import fork_map
from hsttune.judge.robust import (member_flown, member_verdicts, peak_members, plant_verdicts,
                                  worst_members, worst_per_requirement)
from hsttune.solve.session import Problem, scenario_model
from hsttune.solve.transcription import SCENARIO_HEADROOM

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
            amount = 2 * short / min(r.up_db, r.low_db)  # the side that binds
        elif r.kind == "bandwidth":
            amount = 30 * np.log10(1 + short / max(r.target_hz - r.tol_hz, 1e-9))
        else:  # dB slacks
            amount = short
        problem.tighten[r.name] = problem.tighten.get(r.name, 0.0) - FLOWN_SAFETY * amount - 0.01
        done = True
    return done


@dataclass(frozen=True)
class FlownScenarios:
    """The scenario models judged as flown: the worst failing verdict per requirement."""

    worst: tuple

    @property
    def ok(self) -> bool:
        return not self.worst

    def failing(self) -> list:
        return list(self.worst)


def flown_scenarios(problem: Problem, realization, controller) -> FlownScenarios:
    """The design's stored realization in the exact sampled-data loop of every scenario
    model (the set's corners and worst members found) and of the coalescence members
    the judge checks (:func:`~hsttune.judge.robust.peak_members`): what the continuous
    search cannot see (the sampled loop's own phase lag), checked before the judge's
    sample.  (The coalescence members were left to the judge: a four-notch design of
    specs/robust.toml met all 500 samples as flown and failed the upper GM at one of
    them, 4.85 dB at delta +30 % and modes coalesced at 12.9 Hz.)"""
    spec, uset = problem.spec, problem.uset
    members = ([uset.clip(sc.member) for sc in problem.scenarios]
               + peak_members(spec, controller, uset))
    judged = fork_map(member_flown, (spec, realization, uset), members)
    worst, _ = worst_per_requirement(judged)
    return FlownScenarios(tuple(v for name, j in worst.items() for v in j.verdicts
                                if v.name == name and not v.met))


def scenario_members(problem: Problem) -> list:
    """The scenario models' members, for the final check (the judge re-judges them)."""
    return [sc.member for sc in problem.scenarios]


def grow_scenarios(problem: Problem, values: dict[str, float], round_: int
                    ) -> tuple[int, int]:
    """The robust search (corners, seeded sample, local search) on the candidate;
    its worst violators become scenario models of the NLP.

    While slots are free they are added; when the slots are full, a found
    scenario that the candidate meets with room to spare (its worst slack
    above ``EXCHANGE_SLACK``) is exchanged for a new violator (the exchange
    rule of semi-infinite programming); the corners stay.  At most
    ``max_scenarios`` exchanges per tune.  Returns (failing members found,
    scenarios added or exchanged); (0, 0): none of those checked fails.
    """
    spec, uset = problem.spec, problem.uset
    s = spec.uncertainty.search
    controller = spec.controller(values)
    refined = refine_scenarios(problem, controller)
    with np.errstate(all="ignore"):
        bad = worst_members(spec, controller, uset, s.samples, s.seed + round_, s.local,
                            n_add=6)
    new = []
    for j in bad:  # distinct from every scenario so far and from each other
        if not any(near(uset, j.member, m) for m in [sc.member for sc in problem.scenarios]
                   + [b.member for b in new]):
            new.append(j)
    added = 0
    for j in new:
        if len(problem.scenarios) < problem.n_scenarios:
            problem.scenarios.append(scenario_model(spec, uset, j.member, values))
            added += 1
            continue
        if problem.exchanges >= problem.n_scenarios:
            break
        slack = [(member_verdicts(spec, controller, uset, sc.member).worst, i)
                 for i, sc in enumerate(problem.scenarios) if sc.member.label != "corner"]
        loose = [(w, i) for w, i in slack if w > EXCHANGE_SLACK]
        if not loose:
            break
        _, i = max(loose)
        problem.scenarios[i] = scenario_model(spec, uset, j.member, values)
        problem.exchanges += 1
        added += 1
    return max(len(bad), refined), added + refined


# refined points kept per scenario model (its slot's grid has SCENARIO_HEADROOM spare sites),
# and refinement rounds of the scenario models per tune
REFINED_MAX = SCENARIO_HEADROOM
REFINE_ROUNDS = 6


def refine_scenarios(problem: Problem, controller) -> int:
    """Grid refinement of the scenario models, as the nominal grid is refined: a model
    in the NLP that the judge finds failing (its verdicts on its dense grid) had the
    failure between its NLP grid points, so the failing verdicts' frequencies (and,
    unstable, its unstable poles' frequencies) join its grid.  Without this a model
    already in the set fails forever: the search finds it, and it is not new.
    At most ``REFINE_ROUNDS`` rounds per tune.  Returns how many models got new points."""
    spec, uset = problem.spec, problem.uset
    n = 0
    if problem.refinements >= REFINE_ROUNDS:
        return 0
    for i, sc in enumerate(problem.scenarios):
        with np.errstate(all="ignore"):
            j = plant_verdicts(spec, controller, uset, sc.plant, sc.member)
        if j.ok:
            continue
        f = [v.f_hz for v in j.verdicts if not v.met] + list(j.unstable_pole_hz)
        grid = sc.grid()
        new = [float(x) for x in f if np.isfinite(x) and x > 0
               and not np.any(np.isclose(grid, x, rtol=1e-6, atol=0))]
        if new:
            problem.scenarios[i] = dataclasses.replace(
                sc, refined_hz=tuple(list(sc.refined_hz) + new)[-REFINED_MAX:])
            n += 1
    problem.refinements += n > 0
    return n


# a scenario the candidate meets by more than this (dB or deg) may give its slot
# to a new violator
EXCHANGE_SLACK = 0.5


def near(uset, a, b, tol: float = 0.05) -> bool:
    """Two members within ``tol`` of each other in every coordinate, relative to its range."""
    return all(abs(a.values[c.name] - b.values[c.name]) <= tol * max(c.upper - c.lower, 1e-12)
               for c in uset.coordinates)

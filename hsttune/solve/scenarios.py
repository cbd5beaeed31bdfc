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
                                  screened, search_candidates, worst_members,
                                  worst_per_requirement)
from hsttune.model.discrete import realize
from hsttune.model.grids import drop_axis_poles
from hsttune.solve.scenariomodel import REFINED_RTOL, foldable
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
    members: tuple = ()  # the members failing as flown (judge.robust.MemberResult)

    @property
    def ok(self) -> bool:  # a member unstable as flown has no failing verdict: members count
        return not self.worst and not self.members

    def failing(self) -> list:
        return list(self.worst)


# the screen of the flown check: of the search's candidates, per requirement the
# max(25, 10 %) with the smallest continuous slack, and every failing one.  Measured on
# the committed specs/robust.toml design (300 random members, seed 11): the
# 10 worst as flown of each requirement are among the 20 worst continuous (rank <= 19),
# while the flown-minus-continuous shift of the margins slack spans -6.7 ... +5.6
FLOWN_SCREEN = (25, 0.10)


def flown_scenarios(problem: Problem, realization, controller) -> FlownScenarios:
    """The design's stored realization in the exact sampled-data loop of every scenario
    model (the set's corners and worst members found) and of the search's candidates
    (the coalescence members the judge checks, :func:`~hsttune.judge.robust.peak_members`,
    and its own seeded sample): what the continuous search cannot see (the sampled loop's
    own phase lag), checked before the judge's sample.  After a search round on the same
    controller only its candidates nearest to failing are judged (``FLOWN_SCREEN``).
    (Left to the judge, a four-notch design of the first specs/robust.toml met all 500
    samples as flown and failed the upper GM at a coalescence member, 4.85 dB at delta
    +30 % and modes coalesced at 12.9 Hz; corrected for that one, 4 of the judge's 500
    samples failed the PM as flown, 19.0 deg.)"""
    spec, uset = problem.spec, problem.uset
    s = spec.uncertainty.search
    searched = problem.searched
    if searched is not None and searched[0] == controller.values():
        # the search's own candidates of this controller, judged continuous in its last
        # round: the ones nearest to failing (FLOWN_SCREEN) are judged as flown
        pool = [j.member for j in screened(searched[1], *FLOWN_SCREEN)]
    else:
        pool = peak_members(spec, controller, uset) + uset.sample(s.samples, s.seed)
    members = [uset.clip(sc.member) for sc in problem.scenarios]
    have = {m.key() for m in members}
    members += [m for m in pool if m.key() not in have]  # the corners are scenarios too
    judged = fork_map(member_flown, (spec, realization, uset), members)
    worst, _ = worst_per_requirement(judged)
    failing = sorted((j for j in judged if not j.ok), key=lambda j: j.worst)
    return FlownScenarios(tuple(v for name, j in worst.items() for v in j.verdicts
                                if v.name == name and not v.met), tuple(failing))


def folded(problem: Problem) -> bool:
    """The scenario rows are the flown loop's: a flown failure was met (``problem.fold``),
    the plant has a state space and the realization is matched (the formula's map)."""
    return bool(problem.fold and foldable(problem.spec))


def fold_flown(problem: Problem, values: dict[str, float]) -> None:
    """Each scenario model's NLP rows made the loop that is worse for it at ``values``:
    continuous, or as flown -- its filter blocks as their matched 40 Hz sections,
    exactly, in the graph (:mod:`hsttune.model.flownfilter`), below ``FLOWN_BAND`` of
    the Nyquist frequency -- by its worst slack in the judge's continuous and flown
    verdicts.  The judge asks both; the rows carry one, so each model carries its
    binding one.  (Every model folded, a design of the split-dipole structure met the
    whole set as flown and missed a coalesced member continuous by 0.06, the NLP blind
    to it.)  A plant given as data has no sampled-data loop, and a Tustin realization
    no formula yet: unchanged.  (First tried: the ratio K_z/K of the last design's
    filters multiplied into the scenario's response, and before it the whole loop's
    flown/continuous ratio.  The whole loop's was erratic next to the plant's 0.88 Hz
    zeros, where margin crossings sit; the filters' ratio, frozen within a solve, left
    the NLP's margin rows as flown 0.3 short of the set for specs/robust.toml.)"""
    if not (folded(problem) and problem.scenarios):
        return
    spec, uset = problem.spec, problem.uset
    controller = spec.controller(values)
    members = [sc.member for sc in problem.scenarios]
    with np.errstate(all="ignore"):
        cont = fork_map(member_verdicts, (spec, controller, uset), members)
        flown = fork_map(member_flown, (spec, realize(controller, spec.implementation), uset),
                         members)
    problem.scenarios[:] = [dataclasses.replace(sc, flown=bool(f.worst <= c.worst))
                            for sc, c, f in zip(problem.scenarios, cont, flown)]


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
        judged = search_candidates(spec, controller, uset, s.samples, s.seed + round_)
        problem.searched = (controller.values(), judged)
        bad = worst_members(spec, controller, uset, s.samples, s.seed + round_, s.local,
                            n_add=6, judged=judged)
    return max(len(bad), refined), admit(problem, bad, values) + refined


def admit(problem: Problem, bad: list, values: dict[str, float], limit: int | None = None
          ) -> int:
    """Members that fail (``judge.robust.MemberResult``, worst first) become scenario
    models: distinct from every scenario so far, at most ``limit`` of them, into free
    slots, then by exchange (see :func:`grow_scenarios`).  Returns how many were added
    or exchanged."""
    spec, uset = problem.spec, problem.uset
    controller = spec.controller(values)
    real = (realize(controller, spec.implementation)
            if problem.fold and spec.plant.has_ss else None)
    new = []
    for j in bad:  # distinct from every scenario so far and from each other
        if not any(near(uset, j.member, m) for m in [sc.member for sc in problem.scenarios]
                   + [b.member for b in new]):
            new.append(j)
    new = new[:limit]
    added = 0
    for j in new:
        if len(problem.scenarios) < problem.n_scenarios:
            problem.scenarios.append(scenario_model(spec, uset, j.member, values))
            added += 1
            continue
        if problem.exchanges >= problem.n_scenarios:
            break
        slack = [(_exchange_slack(problem, controller, real, sc.member), i)
                 for i, sc in enumerate(problem.scenarios) if sc.member.label != "corner"]
        loose = [(w, i) for w, i in slack if w > EXCHANGE_SLACK]
        if not loose:
            break
        _, i = max(loose)
        problem.scenarios[i] = scenario_model(spec, uset, j.member, values)
        problem.exchanges += 1
        added += 1
    return added


def _exchange_slack(problem: Problem, controller, realization, member) -> float:
    """How much room the candidate has on a scenario model: its worst slack, and with the
    design's ``realization`` (given once a member failed as flown, ``problem.fold``)
    the worse of continuous and as flown (a member admitted for a flown failure that the
    continuous judge finds loose would be handed away first)."""
    spec, uset = problem.spec, problem.uset
    w = member_verdicts(spec, controller, uset, member).worst
    if realization is not None:
        with np.errstate(all="ignore"):
            w = min(w, member_flown(spec, realization, uset, member).worst)
    return w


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
        # new unless refined already: a point of the model's own grid may not be among the
        # NLP's sites (the grid subsampled to its slot, a band's block cut to its size);
        # a refined point always is
        done = np.asarray(sc.refined_hz, dtype=float)
        new = [float(x) for x in f if np.isfinite(x) and x > 0
               and not np.any(np.isclose(done, x, rtol=REFINED_RTOL, atol=0))]
        # not at a fixed on-axis controller pole (a dipole's), as no grid point is
        new = [float(x) for x in drop_axis_poles(controller, np.array(new, dtype=float), 1e-6)]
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

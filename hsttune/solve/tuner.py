"""Solve: one Ipopt NLP per grid, seeded multi-start, grid refinement.

The optimizer is never its own judge: after every solve the candidate is
validated by :mod:`hsttune.judge.validate` (dense grid, closed-loop poles, eq. (9)
simulation).  Where a requirement fails between grid points, its worst
frequencies are added to the grid and the NLP is solved again, warm-started,
until it passes or ``refine_rounds`` is reached.  A result is a success only
when a validated design was found; otherwise it carries the best slack
reached per requirement.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from hsttune.judge.validate import Validation, validate
from hsttune.judge.verdicts import Verdict
from hsttune.solve.events import OnEvent, emit
from hsttune.judge.flown import FlownCheck, flown_check
from hsttune.judge.robust import robust_check
from hsttune.solve.result import StartRecord, TuneResult, soft_penalty
from hsttune.solve.scenarios import (FLOWN_CORRECTIONS, FlownScenarios, admit, flown_scenarios,
                                     folded, grow_scenarios, scenario_members,
                                     tighten_for_flown)
from hsttune.solve.ahead import Ahead
from hsttune.solve.continuation import relax_and_tighten, with_scenarios
from hsttune.solve.feasibility import Relaxation, min_relaxation, relaxed_candidate
from hsttune.solve.session import (INFEASIBLE_STATUS, NO_REFINE_STATUSES, RELAXED_STATUS,
                                   WALL_STATUS, Problem, SolveOutcome, WarmStart, guard_bias,
                                   ipopt_options, solve_nlp)
from hsttune.solve.stabilize import stabilize
from hsttune.solve.starts import start_values, uniform_starts  # noqa: F401 (re-exported)
from hsttune.spec.specfile import Spec


@dataclass(frozen=True)
class StartOutcome:
    """One start, refined: its last candidate, that candidate's validation (None if
    never judged), the last status, total iterations, refinement rounds, warm start."""

    values: dict[str, float]
    validation: Validation | None
    status: str
    iterations: int
    rounds: int
    warm: WarmStart | None
    robust_failures: int = 0  # members the robust search still found failing
    flown: FlownCheck | None = None  # the last candidate's check as flown (None: not judged)
    # the swept bound's least relaxation from the start design, when it proved the NLP
    # infeasible (feasibility.min_relaxation; tune's ``bound``), or None
    infeasible: Relaxation | None = None
    # the flown tightening its last candidate was solved with (Problem.tighten), by
    # requirement: a start's own (Problem.new_start)
    tighten: dict = dataclasses.field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return (self.validation is not None and self.validation.ok
                and self.robust_failures == 0)


def _short(out: SolveOutcome) -> str:
    """The scenario rows' elastic shortfall, for a progress note ('' when none)."""
    short = {k: v for k, v in out.elastic.items() if v > 1e-6}
    return (" (scenario rows short: " + ", ".join(f"{k} {v:.3g}" for k, v in short.items())
            + ")") if short else ""


def _with_unstable_hz(spec: Spec, val: Validation) -> dict[str, np.ndarray]:
    """Frequencies to add to the NLP's grid: the validation's worst points of the
    failing requirements, plus, for an unstable candidate, the frequencies of
    its unstable closed-loop poles at the margin requirements (a pole near the
    axis at w makes |1 + L(jw)| small there, which the grid missed)."""
    adds = dict(val.worst_hz)
    f_q = [f for f in val.metrics.unstable_pole_hz if f > 0]
    if not val.stable and f_q:
        for r in spec.requirements:
            if r.kind == "margins" and r.hard and r.in_nlp:
                f = np.asarray(f_q)[r.site_mask(np.asarray(f_q))]
                if len(f):
                    adds[r.name] = np.concatenate([adds.get(r.name, np.array([])), f])
    return adds


def _run_start(problem: Problem, values: dict[str, float], extra: dict[str, list[float]],
               times: dict, warm: WarmStart | None = None, continuation: bool = True,
               bound: str | None = None) -> StartOutcome:
    """One start: a direct solve with refinement; if that validates nothing and
    ``continuation`` (and ``[solver] continuation``) is on, the relax-and-tighten
    continuation from the same start values, then refinement from its result.
    With ``[solver] stabilize`` an unstable cold start is stabilized first."""
    if warm is None and problem.spec.solver.stabilize:
        t0 = time.perf_counter()
        values = stabilize(problem.spec, values).values
        times["stabilize"] = times.get("stabilize", 0.0) + time.perf_counter() - t0
    out = _refined(problem, values, extra, times, warm, bound)
    if out.ok or not (continuation and problem.spec.solver.continuation):
        return out
    if out.infeasible is not None:
        return out  # the continuation starts from the same point: see _refined
    t0 = time.perf_counter()
    cont = relax_and_tighten(problem, values, times)
    times["continuation"] += time.perf_counter() - t0
    if cont.warm is None:  # the last stage did not converge
        return dataclasses.replace(out, iterations=out.iterations + cont.iterations)
    again = _refined(problem, cont.values, extra, times, cont.warm)
    n = out.iterations + cont.iterations + again.iterations
    return dataclasses.replace(again if again.ok else out, iterations=n)


def _refined(problem: Problem, values: dict[str, float], extra: dict[str, list[float]],
             times: dict, warm: WarmStart | None = None, bound: str | None = None
             ) -> StartOutcome:
    """Solve, validate, refine (slots first, then a merged grid).

    A re-solve after refinement resumes the previous solve (``WarmStart``)
    if it converged; one from the last stable candidate (the newest was
    unstable) or after an unconverged solve starts cold.
    Refinement stops when Ipopt found the NLP locally infeasible and the
    candidate is unstable: added grid points do not repair that; with ``bound`` (a
    Pareto point), also when the least relaxation of that bound from the start design
    is positive (the outcome's ``infeasible``).
    """
    spec = problem.spec
    status, iters, rounds, val, failing, corrections = "", 0, 0, None, 0, 0
    flown = None
    stable_values = None
    infeasible = None
    start, first = values, None
    base_extra: list[float] = []
    while True:  # grid refinement rounds, scenario growth and flown corrections
        if stable_values is not None and val is not None and not val.stable:
            values, warm = stable_values, None  # re-solve from the last stable candidate
        b = problem.get(base_extra)
        tr = b.tr
        # the nominal flown correction tightens the scenario rows too, until they are the
        # flown loop's (problem.fold): then it would count the realization twice
        p = tr.param_values(guard_bias(tr, values), extra, problem.tighten,
                            {} if folded(problem) else None)
        if problem.n_scenarios:
            p = with_scenarios(problem, tr, p, values)
        # a Pareto point where the SQP and the warm Ipopt fail: in place of the cold Ipopt,
        # the design at the NLP's least relaxation, when it has no feasible point near
        # (not over an uncertainty set: the relaxation's objective leaves the scenario
        # rows' elastic shortfalls free)
        relaxed = (None if bound is None or problem.n_scenarios else
                   lambda x0, b=b, p=p: relaxed_candidate(problem, b, x0, p, times))
        out = solve_nlp(b, values, p, warm, times, relaxed)
        first = first or (b, p)  # the NLP as first posed: no refinement, no flown tightening
        values, warm, status = out.values, out.warm, out.status
        iters += out.iterations
        flown = None  # judged below for this candidate only
        t0 = time.perf_counter()
        val = validate(spec, spec.controller(values))
        times["validate"] += time.perf_counter() - t0
        if val.ok and problem.uset is not None:
            t0 = time.perf_counter()
            failing, added = grow_scenarios(problem, values, len(problem.scenarios))
            times["robust"] += time.perf_counter() - t0
            if problem.note is not None:
                problem.note(f"robust round: {status}, {out.iterations} iterations{_short(out)}; "
                             f"the search found {failing} failing member(s), {added} added or "
                             f"refined ({len(problem.scenarios)} scenario models)")
            if failing and added:
                continue  # re-solve with the new scenario models (warm)
            if failing:
                break
        elif problem.uset is not None and problem.note is not None:
            bad = [v for v in val.verdicts if not v.met]
            why = ("is unstable" if not val.stable else
                   f"fails {bad[0].name} ({bad[0].detail})" if bad else "is not validated")
            problem.note(f"robust round: {status}, {out.iterations} iterations{_short(out)}; "
                         f"the nominal model {why}")
        if val.ok and not spec.plant.has_ss:
            break  # measured data: no state space to discretize, no flown check
        if val.ok:
            t0 = time.perf_counter()
            flown = flown_check(spec, spec.controller(values))
            check = flown
            if flown.ok and problem.scenarios:  # the scenario models as flown, too
                check = flown_scenarios(problem, flown.realization, spec.controller(values))
            times["flown"] += time.perf_counter() - t0
            if check.ok:
                break
            if corrections >= FLOWN_CORRECTIONS:
                failing = max(failing, 1)
                break
            if isinstance(check, FlownScenarios):
                # members failing as flown: the scenario models' rows become the flown
                # loop's (fold_flown), and the failing members join them
                problem.fold = True
                admit(problem, list(check.members), values, limit=6)
            elif not tighten_for_flown(problem, check):
                failing = max(failing, 1)
                break
            corrections += 1
            continue  # re-solve: the nominal rows tightened or the scenarios as flown
        if (status in NO_REFINE_STATUSES | {RELAXED_STATUS} and not val.stable
                or status == WALL_STATUS):
            break
        if status == INFEASIBLE_STATUS and bound is not None:
            # a swept bound (a Pareto point started from its neighbour's design) that
            # Ipopt found infeasible: if the least relaxation of that bound alone is
            # positive from the start (a validated design, feasible for every other
            # requirement), refining adds rows to an NLP that is infeasible already
            need = min_relaxation(problem, b, start, p, times, (bound,))
            if need.proven:
                infeasible = need
                break
        adds = _with_unstable_hz(spec, val)
        if not adds:
            break
        if val.stable:
            stable_values = values
        for name, fs in adds.items():
            extra.setdefault(name, []).extend(float(v) for v in fs)
            if len(extra[name]) > tr.slots:  # slots full: merge into the grid
                base_extra += extra.pop(name)
        if rounds >= spec.solver.refine_rounds:
            break
        rounds += 1
    if status == RELAXED_STATUS and not (val.ok and failing == 0) and infeasible is None:
        # the least relaxations' designs, refined, were not validated (continuous, or as
        # flown): the swept bound's own least relaxation from the start, in the NLP as
        # first posed, decides, as after Ipopt's infeasibility
        need = min_relaxation(problem, first[0], start, first[1], times, (bound,))
        infeasible = need if need.proven else None
    return StartOutcome(values, val, status, iters, rounds, warm, failing, flown, infeasible,
                        dict(problem.tighten))


def tune(spec: Spec, seed: int | None = None, starts: int | None = None,
         init: dict[str, float] | None = None, warm: WarmStart | None = None,
         on_event: OnEvent = None, verbose: bool = False, bound: str | None = None,
         branches: tuple = ()) -> TuneResult:
    """Tune ``spec``: seeded multi-start; the best validated design wins.

    With ``[solver] agree = k`` the multi-start stops as soon as ``k`` validated starts
    have reached the best objective so far (within ``agree_tol_db``), the usual stopping
    rule of multi-start methods (a heuristic: a best reached from two different starts
    is likely the best the remaining starts reach).  The next starts run ahead on forked
    children (:mod:`hsttune.solve.ahead`), with the same outcomes as one after the other.

    Parameters
    ----------
    spec : the validated spec.
    seed : multi-start seed (default: the spec's ``solver.seed``).
    starts : number of starts (default: the spec's ``solver.starts``).
    init : free parameter values by name for start 0 (warm start, e.g. from a
        neighbouring Pareto point); default the spec's initial values.
    warm : Ipopt's primal-dual point to resume start 0 from (``TuneResult.warm``
        of a neighbouring problem); used when the NLP has the same shape.
    on_event : called with an :class:`~hsttune.solve.events.Event` after each
        start (the solver never prints).
    verbose : let Ipopt print its own iteration log.
    bound : the name of a hard requirement whose bound was moved from where ``init``
        met it (a Pareto point started from its neighbour's design): where start 0's
        SQP and warm Ipopt fail and its NLP has no feasible point near the start, the
        least relaxation of every hard requirement gives the candidate
        (:func:`~hsttune.solve.feasibility.relaxed_candidate`; not over an uncertainty
        set); when Ipopt finds the NLP infeasible, or those candidates (refined, checked
        as flown) fail, the least relaxation of that requirement alone from ``init``
        (:func:`~hsttune.solve.feasibility.min_relaxation`) decides whether refinement
        (after Ipopt) and the continuation are run; a positive one ends the start, and
        its ``StartRecord.relaxation`` says by how much the bound could not be met.
    branches : ``(values, warm)`` for starts 1, 2, ... in place of their spread draws
        (``TuneResult.branch`` of a neighbouring Pareto point: its other branch).

    Returns
    -------
    TuneResult
        ``success`` True with the validated design, or False with the best
        slack reached per requirement (inspectable, never an exception).

    Examples
    --------
    >>> from hsttune import load_spec, tune
    >>> r = tune(load_spec("specs/classical.toml"), starts=1)
    >>> r.success, round(r.validation.objective_db, 2), r.flown.ok
    (True, 4.37, True)
    """
    t_start = time.perf_counter()
    seed = spec.solver.seed if seed is None else seed
    n_starts = spec.solver.starts if starts is None else starts
    rng = np.random.default_rng(seed)
    problem = Problem(spec, ipopt_options(spec, verbose))
    declared, spec = spec, problem.spec  # with the solver's own bounds (a roll-off envelope)
    scope = f"tune {spec.name}"
    if problem.uset is not None and on_event is not None:
        problem.note = lambda msg: emit(on_event, scope, msg)
    times = {"solve": 0.0, "validate": 0.0, "continuation": 0.0, "robust": 0.0, "flown": 0.0}
    extra: dict[str, list[float]] = {}
    records, best, best_key, ranked = [], None, np.inf, []  # ranked: (key, values, warm)
    best_slack: dict[str, Verdict] = {}
    max_rounds, stable_found = 0, False
    if problem.uset is not None and len(spec.uncertainty.search.stages) > 1 and not init:
        init = _homotopy(declared, problem.opts, times, on_event, scope)
    v0s = [start_values(spec, i, rng) for i in range(n_starts)]  # the draws, in order
    for v0, given in zip(v0s, [init] + [b[0] for b in branches]):  # given starts
        v0.update({k: float(v) for k, v in (given or {}).items() if k in v0})
    warms = ([warm] + [b[1] for b in branches] + [None] * n_starts)[:n_starts]

    def run(i: int, here: bool) -> tuple[StartOutcome, dict]:
        # start 0 gets the continuation when it fails; a failed spread start, the next one
        t = times if here else dict.fromkeys(times, 0.0)
        # new SQP instances, no refinement point or flown tightening of another start's:
        # a start's outcome the same after any other start, on a child, or alone
        problem.new_start()
        extra.clear()
        return _run_start(problem, v0s[i], extra, t, warms[i], i == 0,
                          bound if i == 0 and init else None), ({} if here else t)

    ahead = Ahead(problem, extra, n_starts, run, enabled=not verbose)  # next starts forked
    try:
        for i in range(n_starts):
            try:
                out, t = ahead.start(i)
            except (RuntimeError, FloatingPointError, np.linalg.LinAlgError, ValueError) as e:
                msg = (str(e).splitlines() or [type(e).__name__])[0][:200]
                records.append(StartRecord(i, "fault", 0, 0, False, np.nan, msg))
                emit(on_event, scope, f"start {i + 1}: fault", i + 1, n_starts)
                continue
            for k, v in t.items():  # a child's start: its seconds
                times[k] = times.get(k, 0.0) + v
            values, val, status, iters, rounds = (out.values, out.validation, out.status,
                                                  out.iterations, out.rounds)
            added = sum(len(v) for v in extra.values())  # this start's refinement points
            max_rounds = max(max_rounds, rounds)
            ok = bool(val is not None and val.ok)
            stable_found |= bool(val is not None and val.stable)
            obj = val.objective_db if val is not None else np.nan
            records.append(StartRecord(i, status, iters, rounds, ok, obj,
                                       relaxation=dict(out.infeasible.by_req)
                                       if out.infeasible is not None and not out.ok else {}))
            if val is not None:
                for v in val.verdicts:
                    if v.name not in best_slack or v.slack > best_slack[v.name].slack:
                        best_slack[v.name] = v
            key = obj + soft_penalty(spec, val) if ok else np.inf
            if ok:
                ranked.append((key, values, out.warm))
            if ok and key < best_key:
                best, best_key = (values, val, out.warm, out.flown, out.tighten, added), key
            emit(on_event, scope, f"start {i + 1}: {status}, "
                 f"{'validated' if ok else 'not validated'}"
                 + (f", objective {obj:.3f} dB" if ok else "")
                 + (f", the NLP needs {out.infeasible.text()}"
                    if out.infeasible is not None and not out.ok else ""), i + 1, n_starts)
            agree = spec.solver.agree
            if agree and sum(c[0] <= best_key + spec.solver.agree_tol_db
                             for c in ranked) >= agree:
                emit(on_event, scope, f"{agree} starts agree on the best, "
                     f"{n_starts - i - 1} not run", n_starts, n_starts)
                break
    finally:
        ahead.cancel()
    emit(on_event, scope, f"{sum(r.validated for r in records)} of {len(records)} starts "
         "validated", len(records), len(records), final=True)
    timings = {
        "time_s": time.perf_counter() - t_start,
        "build_s": problem.t_build,
        "solve_s": times["solve"],
        "validate_s": times["validate"],
        "continuation_s": times["continuation"],  # its solves count in solve_s too
        "stabilize_s": times.get("stabilize", 0.0),
        # the least-relaxation SQPs' (a sweep point's candidate's in solve_s too)
        "feasibility_s": times.get("feasibility", 0.0),
        "starts_ahead": ahead.taken,  # starts whose forked child's outcome counted
    }
    stats = {
        # every NLP iteration the tune ran: its starts' (``StartRecord.iterations``; a
        # faulted start's too) and a robust tune's homotopy stages'.  Not the least-
        # relaxation SQPs' (their seconds: feasibility_s) but for a sweep point's
        # candidate, which is its solve
        "iterations": int(times.get("iterations_sqp", 0) + times.get("iterations_ipopt", 0)),
        "iterations_sqp": int(times.get("iterations_sqp", 0)),
        "iterations_ipopt": int(times.get("iterations_ipopt", 0)),
        "status": [r.status for r in records],
        "refinement_rounds": max_rounds,
        "starts_tried": len(records),
        "starts_planned": n_starts,
        "starts_validated": sum(r.validated for r in records),
        "starts_faulted": sum(r.status == "fault" for r in records),
        "grid_points": int(len(problem.base_hz)),
        "grid_points_added": sum(len(v) for v in extra.values()),  # the last start's
        "seed": seed,
        "stable_found": stable_found,
    }
    if best is None:
        return TuneResult(spec, False, {}, None, None, stats, tuple(records), best_slack,
                          timings=timings)
    values, val, wend, flown, tightened, added = best
    stats["grid_points_added"] = added  # the winner's
    t0 = time.perf_counter()
    if flown is None and spec.plant.has_ss:  # the design as it will fly (judged already, usually)
        flown = flown_check(spec, spec.controller(values))
    timings["flown_s"] = times["flown"] + time.perf_counter() - t0
    robust = None
    if problem.uset is not None:  # the judge's own sample of the set, its own seed
        t0 = time.perf_counter()
        emit(on_event, scope, f"robust check: {spec.uncertainty.check.samples} models "
             f"(seed {spec.uncertainty.check.seed}), continuous and as flown")
        with np.errstate(all="ignore"):
            robust = robust_check(spec, spec.controller(values), problem.uset,
                                  scenario_members(problem),
                                  realization=flown.realization if flown is not None else None)
        timings["robust_check_s"] = time.perf_counter() - t0
        stats["scenarios"] = [sc.label for sc in problem.scenarios]
    timings["robust_search_s"] = times["robust"]
    stats["flown_tightening"] = {k: float(v) for k, v in tightened.items()}  # the winner's
    ok = (robust is None or robust.ok) and (flown is None or flown.ok)
    other = min((c for c in ranked if c[0] > best_key + spec.solver.agree_tol_db),
                key=lambda c: c[0], default=None)
    return TuneResult(spec, ok, values, spec.controller(values), val, stats, tuple(records),
                      best_slack, wend, timings, robust, flown,
                      other[1:] if other is not None else None)


def _homotopy(spec: Spec, opts: dict, times: dict, on_event: OnEvent, scope: str
              ) -> dict[str, float] | None:
    """Start 0 grown through ``[uncertainty.search] stages``: the set at each fraction of
    its size in turn (its own Problem: scenarios, envelope), each solved from the last
    stage's design (the first structure of specs/robust.toml was validated at every
    size from 0 to 0.75 grown this way; a cold start at the full set was not).  Returns the
    last stage's values that met its set (None: none did)."""
    unc = spec.uncertainty
    values = {p.name: p.init for p in spec.params}
    found = None
    for frac in unc.search.stages[:-1]:
        sub = dataclasses.replace(spec, uncertainty=dataclasses.replace(
            unc, scale=unc.scale * frac, search=dataclasses.replace(unc.search, stages=(1.0,))))
        stage = Problem(sub, opts)
        if on_event is not None:  # its rounds take minutes, too
            stage.note = lambda msg, frac=frac: emit(on_event, scope, f"set at {frac:g}: {msg}")
        out = _run_start(stage, values, {}, times, None, False)
        emit(on_event, scope, f"set at {frac:g} of its size: "
             + ("met" if out.ok else "not met"))
        if out.ok:
            values = found = out.values
    return found

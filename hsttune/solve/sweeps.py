"""Pareto fronts by the epsilon-constraint method: warm-started sweeps of ``tune``.

A sweep of the spec's ``[pareto]`` section sets one requirement bound (e.g.
``rolloff.min_db``) to each of a list of values and, at each value, minimizes
the objective (Ms for ``specs/classical.toml``) subject to that bound, made
hard, and to every other hard requirement; soft goals are dropped, so the
front trades the objective alone against the bound (:func:`point_spec`).

Points are solved outward from the value nearest the spec's own bound; each
starts from its solved neighbour (``tune(..., starts=1, init=neighbour)``)
and falls back to the spec's seeded multi-start when that start is not
validated.  A sweep with ``starts = 2`` adds a spread start at each point, or with
``branch = true`` resumes the neighbour's other branch (``TuneResult.branch``: its
best validated start ranked worse than its winner) there instead: ~0.3 s a point
against a cold start's 2-4 s, and less exploration.  A repair pass then improves
points that are provably suboptimal: for a tightening bound, a tighter point's design
is feasible at every looser value, so a looser point with a worse objective is
re-solved from it, or takes that design itself (:func:`_repair`).

A point at the edge of the front is not searched for long.  Its warm start is tuned
with the swept requirement as ``tune``'s ``bound``: where neither the SQP nor the warm
Ipopt converges and the NLP has no feasible point near the start, the design at the
least relaxation of every hard requirement is the candidate, judged and refined like
any other, in place of a cold Ipopt
(:func:`~hsttune.solve.feasibility.relaxed_candidate`: the NLP's margin oval and
back-offs are stricter than the judge, so such a design may validate; the roll-off
sweep's 29 dB point of 25, 9.9 -> 2.5 s).  When those candidates are not validated, or
once Ipopt finds the NLP infeasible, the least relaxation of the swept bound alone,
searched from the neighbour's design (which meets every other requirement), decides;
positive, the start ends there, without refinement or continuation.  The same least
relaxation is then searched from ``PROOF_STARTS`` other validated designs of
the sweep: positive from each, the point is dropped as infeasible, naming the
least relaxation; zero from one, the point is tuned from the design where it
reached zero (:func:`_prove`).  On the rolloff sweep's 30 dB point this took
the point from 47.5 to 4.3 s with the same verdict (the old rule below needs
two fallback starts, ~12 s each).  Otherwise, when its warm start
ends with Ipopt's ``Infeasible_Problem_Detected`` short of a requirement,
the fallback runs its first ``PROOF_STARTS`` starts alone, and if every one
of them ends the same way, short of the same requirement, the point is
dropped as infeasible naming it, the other starts not run (the fallback's
first starts are exactly those of the full multi-start, so a point that
validates there is solved as before).  Of a tightening bound, the values
beyond a point proven infeasible are not solved: their feasible sets lie
inside its set (:func:`solve_sweep`).

:func:`solve_sweeps` runs a spec's sweeps on worker processes, the same problems
solved as in one process running them in order.

Only designs the independent analysis validates (what ``tune`` returns as
a success, or a design re-judged by ``validate`` against the point's own
spec) become points.  Each distinct design counts once; the front is the
non-dominated subset in the plane of the sweep's two declared metrics
``x`` and ``y``.  The time-domain figures of eq. (9) are not in the NLP: a
sweep drives them through a frequency-domain bound and plots their
validated values.

Layers: the sweep schema and point specs are :mod:`hsttune.spec.sweeps`,
dominance and placement :mod:`hsttune.judge.front`, the outputs
:mod:`hsttune.show.pareto`; this module only solves.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from hsttune.judge.front import Solve
from hsttune.judge.parallel import fork_map, workers
from hsttune.judge.validate import validate
from hsttune.solve.events import OnEvent, emit
from hsttune.solve.feasibility import FEAS_TOL, least_relaxation
from hsttune.solve.session import RELAXED_STATUS
from hsttune.solve.tuner import tune
from hsttune.spec.specfile import Spec
from hsttune.spec.sweeps import TIGHTER, Sweep, point_spec

OBJ_TOL_DB = 0.01  # objective differences below this are ties (repair pass)
# fallback starts that, with the warm start, must all end infeasible short of the same
# requirement before the rest of the fallback is skipped (3 local certificates in all)
PROOF_STARTS = 2
INFEASIBLE = "Infeasible_Problem_Detected"
PROVEN = "proven infeasible"  # in a Solve's failure: the point was dropped by that rule

def _tune(pspec: Spec, **kw):
    with np.errstate(all="ignore"):  # unstable candidates overflow the eq. (9) simulation
        return tune(pspec, **kw)


def solve_point(pspec: Spec, value: float, init: dict | None, fallback_starts: int,
                report=None, starts: int = 1, warm=None, bound: str | None = None,
                designs: tuple = (), branch: tuple | None = None) -> Solve:
    """Warm start from ``init`` (plus ``starts - 1`` spread starts); else the multi-start.

    ``warm``: the neighbour's Ipopt primal-dual point (``TuneResult.warm``),
    resumed when the point's NLP has the same shape.  ``branch``: the neighbour's other
    branch (``TuneResult.branch``), start 1 in place of its spread draw.  ``bound``: the swept
    requirement's name.  When the warm start's NLP is infeasible and the least
    relaxation of ``bound`` alone from ``init`` is positive, the same is asked from
    ``PROOF_STARTS`` of the sweep's other validated ``designs`` (parameter values,
    farthest from ``init`` first): positive from each, the point is dropped as proven
    infeasible, naming how far the bound could not be met; zero from one, the point
    is tuned from the design that minimum ended at; with fewer designs, or an
    unconverged relaxation, the rule below decides.  A warm start found
    infeasible short of a requirement first runs the multi-start's first
    ``PROOF_STARTS`` starts: if they end so too, short of the same requirement,
    the point is dropped as proven infeasible (``Solve.failure`` names it and
    says so); otherwise the whole multi-start runs (its first starts again).
    """
    t0 = time.perf_counter()
    attempts = []
    short: set[str] = set()
    if init is not None:
        given = (branch,) if branch is not None and starts > 1 else ()
        r = _tune(pspec, starts=starts, init=init, warm=warm, bound=bound, branches=given)
        more = [f" + {n} {kind}" for n, kind in ((len(given), "branch"),
                                                  (starts - 1 - len(given), "spread")) if n]
        attempts.append(f"warm{''.join(more)}: "
                        f"{'validated' if r.success else 'not validated'}")
        if r.success:
            return Solve(value, r, "warm", time.perf_counter() - t0, attempts)
        short = infeasible_short(r)
        need = r.starts[0].relaxation.get(bound, 0.0) if r.starts and bound else 0.0
        if need > FEAS_TOL and len(designs) >= PROOF_STARTS:
            unit = r.best_slack[bound].unit if bound in r.best_slack else ""
            out = _prove(pspec, value, bound, need, designs, attempts, t0, unit)
            if out is not None:
                return out
        if report:
            report(f"{value:g}: warm start not validated, multi-start ({fallback_starts})")
    if short and fallback_starts > PROOF_STARTS:
        probe = _tune(pspec, starts=PROOF_STARTS)
        same = short & infeasible_short(probe)
        if same:
            name = min(same, key=lambda n: probe.best_slack[n].slack)
            attempts.append(f"fallback, first {PROOF_STARTS} of {fallback_starts} starts: "
                            f"infeasible, {name} short in each; {fallback_starts - PROOF_STARTS}"
                            " not run")
            return Solve(value, None, "fallback", time.perf_counter() - t0, attempts,
                         f"{name}: {probe.best_slack[name].detail} ({PROVEN}: the NLP "
                         f"infeasible from the warm start and Ipopt {INFEASIBLE} from "
                         f"{PROOF_STARTS} fallback starts, each short of {name})")
        attempts.append(f"fallback, first {PROOF_STARTS} starts: "
                        f"{'validated' if probe.success else 'not proven infeasible'}")
    r = _tune(pspec, starts=fallback_starts)
    how = "anchor" if init is None else "fallback"
    attempts.append(f"{how} ({fallback_starts} starts): "
                    f"{'validated' if r.success else 'not validated'}")
    return Solve(value, r if r.success else None, how, time.perf_counter() - t0, attempts,
                 "" if r.success else _worst(r))


def _prove(pspec: Spec, value: float, bound: str, need: float, designs: tuple,
           attempts: list, t0: float, unit: str = "") -> Solve | None:
    """The least relaxation of ``bound`` from each of ``PROOF_STARTS`` validated designs
    of the sweep (the warm start's, ``need``, is positive): a dropped point if each is
    positive, the point tuned from a design it made feasible, or None (undecided)."""
    needs = [need]
    for d in designs[:PROOF_STARTS]:
        rel = least_relaxation(pspec, d, (bound,))
        if not rel.ok:
            attempts.append("least relaxation from another design: not converged")
            return None
        if not rel.proven:  # the NLP is feasible at rel.values: tune from there
            r = _tune(pspec, starts=1, init=rel.values, bound=bound)
            attempts.append(f"from another design, relaxed to feasibility: "
                            f"{'validated' if r.success else 'not validated'}")
            return Solve(value, r, "relaxed", time.perf_counter() - t0, attempts) \
                if r.success else None
        needs.append(rel.by_req[bound])
    attempts.append(f"least relaxation of {bound} from the neighbour and {PROOF_STARTS} other "
                    f"validated designs: {', '.join(f'{n:.3g}' for n in needs)}")
    return Solve(value, None, "relaxation", time.perf_counter() - t0, attempts,
                 f"{bound}: its bound must be relaxed by at least {min(needs):.3g}"
                 f"{' ' + unit if unit else ''} to be met from any of {len(needs)} validated "
                 "designs of the sweep "
                 f"({PROVEN}: no design validated from the warm start, whose NLP was "
                 "infeasible; the least relaxation of the bound alone is positive from each)")


def infeasible_short(r) -> set[str]:
    """The requirements every start of ``r`` (a failed tune) ended short of, when every
    start ended where its NLP had no feasible point (Ipopt's
    ``Infeasible_Problem_Detected``, or a sweep point's least-relaxation candidate);
    else the empty set.

    ``best_slack`` holds each requirement's best slack over the starts judged: a
    negative one was short at every start.
    """
    status = r.stats.get("status", [])
    if r.success or not status or any(st not in (INFEASIBLE, RELAXED_STATUS) for st in status):
        return set()
    return {v.name for v in r.best_slack.values() if not v.met}


def _worst(r) -> str:
    """The requirement a failed tune ``r`` fell shortest of: continuous, or as flown when
    its best design met every requirement continuous but not in the sampled-data loop."""
    bad = [v for v in r.best_slack.values() if not v.met]
    flown = getattr(r, "flown", None)
    if not bad and flown is not None and not flown.ok and flown.failing():
        v = min(flown.failing(), key=lambda v: v.slack)
        return f"{v.name}: {v.detail} (as flown)"
    if not bad:
        return "no stable candidate" if not r.stats.get("stable_found", True) else "not validated"
    v = min(bad, key=lambda v: v.slack)
    return f"{v.name}: {v.detail}"


def _key(pspec: Spec) -> tuple:
    return (pspec.requirements, pspec.objective, pspec.uncertainty)


def _anchor(spec: Spec, sweep: Sweep) -> int:
    """The index of the value a sweep solves first, by multi-start."""
    # an uncertainty-size sweep starts at its largest set (its tune grows that set in
    # stages) and shrinks it: each smaller set starts from the larger set's design, which
    # meets it already (the scaled sets are nested).  Grown from the smallest instead,
    # the met structure of specs/robust.toml reached 0.5 and its 0.75 point ran over
    # 35 min (twice) in Ipopt's fallback, whose iterations on the 15,684-row NLP took
    # tens of seconds each in MUMPS (README, "Speed").  Other sweeps start at the spec's
    # bound.
    nominal = (max(sweep.values) if sweep.bound == "uncertainty.scale" else
               getattr(next(q for q in spec.requirements if q.name == sweep.requirement),
                       sweep.field))
    return int(np.argmin(np.abs(np.array(sweep.values) - nominal)))


def solve_sweeps(spec: Spec, sweeps: list[Sweep], fallback_starts: int,
                 on_event: OnEvent = None) -> tuple[list[list[Solve]], int]:
    """Every sweep of ``sweeps`` (:func:`solve_sweep` each, in this order), on worker
    processes when there are several CPUs (:func:`~hsttune.judge.parallel.fork_map`), and
    the number of distinct problems solved.

    The sweeps' points are the same problems as in one process running them in order:
    sweeps that share a point with an earlier sweep run in its group, in order, on one
    worker, unless the point is that earlier sweep's anchor (a multi-start, whatever
    came before it): such points (the spec's own point, which the roll-off, dipole and
    bandwidth sweeps of specs/classical.toml share) are solved here first and handed
    to every group.  Groups go to the workers one at a time, to whichever is free,
    largest expected cost first (:func:`_point_cost` per point solved there).
    """
    keys = [[_key(point_spec(spec, sw, v)) for v in sw.values] for sw in sweeps]
    group = list(range(len(sweeps)))  # union-find parents
    first: dict[tuple, tuple[int, bool]] = {}  # key -> (sweep solving it first, anchor?)
    ahead: dict[tuple, int] = {}  # anchors to solve here, by the sweep that anchors them

    def root(i: int) -> int:
        while group[i] != i:
            i = group[i]
        return i

    for i, sw in enumerate(sweeps):
        a = _anchor(spec, sw)
        for j, k in enumerate(keys[i]):
            if k not in first:
                first[k] = (i, j == a)
            elif first[k][0] != i:
                if first[k][1]:
                    ahead[k] = first[k][0]
                else:
                    group[root(i)] = root(first[k][0])
    groups: dict[int, list[int]] = {}
    for i in range(len(sweeps)):
        groups.setdefault(root(i), []).append(i)
    n = min(workers(), len(groups))
    if n <= 1:
        memo: dict = {}
        out = [solve_sweep(spec, sw, fallback_starts, memo, on_event) for sw in sweeps]
        return out, len(memo)
    pre: dict[tuple, tuple[int, Solve]] = {}
    for k, i in ahead.items():  # the shared anchors, as their first sweep solves them
        sw = sweeps[i]
        a = _anchor(spec, sw)
        emit(on_event, f"sweep {sw.name}", f"{sw.bound} = {sw.values[a]:g}: multi-start "
             "(shared with a later sweep) ...")
        pre[k] = (i, solve_point(point_spec(spec, sw, sw.values[a]), float(sw.values[a]),
                                 None, fallback_starts, None, sw.starts, None,
                                 sw.requirement if sw.bound != "uncertainty.scale" else None))
    cost = {}  # each group's points solved on the workers, in warm solves
    for g, m in groups.items():
        seen, cost[g] = set(pre), 0
        for i in sorted(m):
            new = set(keys[i]) - seen
            cost[g] += _point_cost(sweeps[i]) * len(new)
            seen |= new
    parts = fork_map(_solve_lane, (spec, sweeps, fallback_starts, pre, on_event),
                     [sorted(groups[g]) for g in sorted(groups, key=lambda g: -cost[g])],
                     min_per_worker=1, each=True)
    out = dict(item for part in parts for item in part)
    solved = {k for i, sw in enumerate(sweeps) for k, s in zip(keys[i], out[i])
              if s.how != "skipped"}
    return [out[i] for i in range(len(sweeps))], len(solved)


# what a spread start costs against a warm one, measured: 2-4 s of cold Ipopt against
# ~0.3 s (its SQP fails from the spread draw); a carried branch is a warm start
SPREAD_COST = 8


def _point_cost(sweep: Sweep) -> int:
    """A point's expected cost in warm solves: its warm start(s), plus its spread starts."""
    spread = sweep.starts - 1 - int(sweep.branch and sweep.starts > 1)
    return sweep.starts - spread + SPREAD_COST * spread


def _solve_lane(spec: Spec, sweeps: list[Sweep], fallback_starts: int, pre: dict,
                on_event: OnEvent, lane: list[int]) -> list[tuple[int, list[Solve]]]:
    """One worker's sweeps, in order.  ``pre``: the shared anchors solved ahead, by key,
    with the sweep that solves each first: that sweep's own point if it runs here, else
    a point solved by an earlier sweep (as in one process)."""
    memo = {k: s for k, (i, s) in pre.items() if i not in lane}
    return [(i, solve_sweep(spec, sweeps[i], fallback_starts, memo, on_event,
                            {k: s for k, (j, s) in pre.items() if j == i})) for i in lane]


def solve_sweep(spec: Spec, sweep: Sweep, fallback_starts: int, memo: dict,
                on_event: OnEvent = None, own: dict | None = None) -> list[Solve]:
    """Solve every value of ``sweep`` (order of ``sweep.values`` in the list returned).

    ``memo`` maps a point's (requirements, objective) to its :class:`Solve`, so
    sweeps that share points (or the spec's own point) solve them once.  ``own``: this
    sweep's points solved ahead (its anchor, by :func:`solve_sweeps`), by the same key.
    """
    vals = np.array(sweep.values)
    a = _anchor(spec, sweep)
    order = list(range(a, len(vals))) + list(range(a - 1, -1, -1))
    sol: dict[int, Solve] = {}
    scope, done = f"sweep {sweep.name}", [0]
    kind = next((q.kind for q in spec.requirements if q.name == sweep.requirement), None)
    tighter = TIGHTER.get((kind, sweep.field), 0)  # +1/-1: larger/smaller values are tighter
    if sweep.bound == "uncertainty.scale":
        tighter = 0  # the judge's verdict over a set is its own sample's (see _repair)
    proven: Solve | None = None  # the loosest point proven infeasible so far

    def bar(msg: str, final: bool = False) -> None:
        emit(on_event, scope, msg, done[0], len(vals), final)

    for i in order:
        pspec = point_spec(spec, sweep, vals[i])
        step = -1 if i > a else 1
        nb = next((sol[j] for j in range(i + step, a + step, step) if j in sol and sol[j].ok),
                  None) if i != a else None
        bar(f"{sweep.bound} = {vals[i]:g}: {'warm' if nb else 'multi-start'} ...")
        if proven is not None and tighter * (vals[i] - proven.value) > 0:
            sol[i] = _beyond(proven, float(vals[i]))  # not memoized: another sweep solves it
        elif own and _key(pspec) in own:  # this sweep's own point, solved ahead
            sol[i] = memo[_key(pspec)] = own[_key(pspec)]
        elif _key(pspec) in memo:  # the same problem, solved by an earlier sweep
            sol[i] = dataclasses.replace(memo[_key(pspec)], value=float(vals[i]), shared=True)
        else:
            # the sweep's other validated designs, farthest from the neighbour first
            others = tuple(sol[j].result.values for j in sorted(
                (j for j in sol if sol[j].ok and sol[j] is not nb),
                key=lambda j: -abs(j - i)))
            sol[i] = solve_point(pspec, float(vals[i]), nb.result.values if nb else None,
                                 fallback_starts, bar, sweep.starts,
                                 nb.result.warm if nb else None,
                                 sweep.requirement if sweep.bound != "uncertainty.scale"
                                 else None, others,
                                 nb.result.branch if nb and sweep.branch else None)
            memo[_key(pspec)] = sol[i]
        done[0] += 1
        s = sol[i]
        if tighter and PROVEN in s.failure and s.how != "skipped" and (
                proven is None or tighter * (s.value - proven.value) < 0):
            proven = s
        bar(f"{sweep.bound} = {vals[i]:g}: {s.how}, "
            + (f"validated, objective {s.objective:.3f} dB" if s.ok else "DROPPED"))
    _repair(spec, sweep, sol, vals, memo, bar)
    bar(f"{sum(s.ok for s in sol.values())} of {len(vals)} points validated", final=True)
    return [sol[i] for i in range(len(vals))]


def _beyond(proven: Solve, value: float) -> Solve:
    """A value tighter than ``proven``'s, not solved: its feasible set lies inside the
    set ``proven``'s solves found infeasible."""
    name = proven.failure.split(":")[0]
    return Solve(value, None, "skipped", 0.0, [f"tighter than {proven.value:g} ({PROVEN})"],
                 f"{name}: not solved, tighter than {proven.value:g} where {name} could not "
                 f"be met ({PROVEN})")


def _repair(spec: Spec, sweep: Sweep, sol: dict[int, Solve], vals: np.ndarray, memo: dict,
            bar) -> None:
    """Improve provably suboptimal or dropped points from a better neighbour.

    Tightening bounds: a tighter point's design is feasible for every looser
    point, whose optimum is therefore no worse; a looser point with a worse
    objective (or none) is re-solved from the best tighter design, and takes
    that design itself (validated against its own point spec) if the
    re-solve does no better.  Window bounds (no such order): a dropped point,
    or one worse than both neighbours, is re-solved from each neighbour.
    """
    kind = next((q.kind for q in spec.requirements if q.name == sweep.requirement), None)
    # a design robust over a larger set is robust over a smaller one, but the judge's
    # verdict over a set is its own sample's: uncertainty sizes are re-solved, not inherited
    d = TIGHTER.get((kind, sweep.field), 0)
    if d:
        best = None
        for i in sorted(sol, key=lambda k: -d * vals[k]):  # tightest first
            if (best is not None and not sol[i].shared
                    and sol[i].objective > best.objective + OBJ_TOL_DB):
                sol[i] = _improve(spec, sweep, sol[i], best, memo, bar, inherit=True)
            if sol[i].ok and (best is None or sol[i].objective < best.objective):
                best = sol[i]
        return
    bumps = []
    for i in sorted(k for k in sol if not sol[k].shared):
        nbs = [sol[j] for j in (i - 1, i + 1) if j in sol and sol[j].ok]
        if (nbs and not sol[i].ok) or (len(nbs) == 2 and sol[i].objective
                                       > max(n.objective for n in nbs) + OBJ_TOL_DB):
            bumps.append((i, sorted(nbs, key=lambda n: n.objective)))
    for i, nbs in bumps:
        for src in nbs:
            sol[i] = _improve(spec, sweep, sol[i], src, memo, bar, inherit=False)


def _improve(spec: Spec, sweep: Sweep, cur: Solve, src: Solve, memo: dict, bar,
             inherit: bool) -> Solve:
    """The better of ``cur``, a re-solve from ``src`` and (``inherit``) ``src``'s design."""
    pspec = point_spec(spec, sweep, cur.value)
    bar(f"{sweep.bound} = {cur.value:g}: repair from {src.value:g} ...")
    t0 = time.perf_counter()
    r = _tune(pspec, starts=1, init=src.result.values, warm=src.result.warm)
    notes = [f"repair from {src.value:g}: {'validated' if r.success else 'not validated'}"]
    cands = [(r.validation.objective_db, "repair", r)] if r.success else []
    if inherit:
        with np.errstate(all="ignore"):
            val = validate(pspec, src.result.controller)
        notes.append(f"design of {src.value:g}: {'validated' if val.ok else 'not validated'}")
        if val.ok:  # same design, judged against this point's own spec
            cands.append((val.objective_db + OBJ_TOL_DB / 2, f"inherited from {src.value:g}",
                          dataclasses.replace(src.result, spec=pspec, validation=val)))
    dt = time.perf_counter() - t0
    obj, how, res = min(cands, key=lambda c: c[0]) if cands else (np.inf, "", None)
    if res is None or obj >= cur.objective - OBJ_TOL_DB:
        return dataclasses.replace(cur, time_s=cur.time_s + dt,
                                   attempts=cur.attempts + notes + ["kept"])
    new = Solve(cur.value, res, how, cur.time_s + dt, cur.attempts + notes + [f"took {how}"])
    memo[_key(pspec)] = new
    return new



"""The Ipopt session: one spec's NLP built once, solved cold or resumed warm.

:class:`Problem` holds the built NLPs of a tune (the base grid, plus one per
set of merged refinement points) and their Ipopt instances, shared with later
tunes through :mod:`hsttune.solve.nlpcache`; :func:`solve_nlp`
runs one solve and returns a :class:`SolveOutcome`.  The search strategy
(multi-start, refinement, continuation) is :mod:`hsttune.solve.tuner`.
"""

from __future__ import annotations

import itertools
import time
import dataclasses
from dataclasses import dataclass

import casadi as ca
import numpy as np

from hsttune.judge.validate import loop_of
from hsttune.model.cplx import Cplx
from hsttune.solve import nlpcache
from hsttune.solve.interrupt import StopAtNextIteration, solving
from hsttune.solve.scenariomodel import ScenarioModel
from hsttune.solve.scenariomodel import rebias, scenario_model  # noqa: F401 (re-exported)
from hsttune.solve.solveropts import (ipopt_options, silenced,  # noqa: F401 (re-exported)
                                      sqp_options, warm_options)
from hsttune.solve.transcription import Transcription, nlp_grid_hz
from hsttune.spec.requirements import RolloffEnvelope, sensitivity_integral
from hsttune.spec.specfile import Spec

# Ipopt outcomes that are faults, not candidates (counted; the run goes on)
FAULT_STATUSES = frozenset({
    "Restoration_Failed", "Error_In_Step_Computation", "Invalid_Number_Detected",
    "NonIpopt_Exception_Thrown", "Insufficient_Memory", "Internal_Error",
    "Unrecoverable_Exception", "Invalid_Problem_Definition", "Invalid_Option",
    "Not_Enough_Degrees_Of_Freedom",
})


CONVERGED_STATUSES = frozenset({"Solve_Succeeded", "Solved_To_Acceptable_Level"})
# Ipopt outcomes after which refining the grid does not help when the
# candidate is also closed-loop unstable: the NLP is locally infeasible on
# this grid already (on random starts ~24 % of the time, none validated;
# results/bench.md), or Ipopt ran out of iterations (added grid points do not make it
# converge: each round spent ``max_iter`` again, 4-5 s, before the continuation, which
# is what rescues such a start; on 100 random starts of specs/classical.toml, the same
# 98 validated in 413 s instead of 486 s).  A stable one is refined: its shortfall may
# be grid noise within the back-off (edge points of Pareto sweeps validate so).
INFEASIBLE_STATUS = "Infeasible_Problem_Detected"
NO_REFINE_STATUSES = frozenset({INFEASIBLE_STATUS, "Maximum_Iterations_Exceeded"})
# Ipopt stopped at ``[solver] ipopt_max_wall_s``: no cold retry after a warm solve, and a
# candidate that is not validated ends its start's refinement (each round would spend it
# again)
WALL_STATUS = "Maximum_WallTime_Exceeded"
# a Pareto point's candidate at the least relaxation of its NLP's hard rows, when neither
# the SQP nor the warm Ipopt converged and the NLP had no feasible point near the start
# (:func:`hsttune.solve.feasibility.relaxed_candidate`): not a solution of the NLP, a
# design for the judge
RELAXED_STATUS = "Least_Relaxation"


class SolverFault(RuntimeError):
    """Ipopt ended in an error status."""


@dataclass(frozen=True)
class WarmStart:
    """Ipopt's primal-dual point at the end of a solve, to resume from.

    ``shape`` is the NLP's (variables, constraint rows): a warm start applies
    only to an NLP of the same shape (the same spec structure on the same
    grid, e.g. the neighbouring point of a Pareto sweep).
    """

    x: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray
    shape: tuple[int, int]

    @classmethod
    def of(cls, sol: dict, tr: Transcription) -> WarmStart:
        return cls(*(np.asarray(sol[k]).ravel().copy() for k in ("x", "lam_x", "lam_g")),
                   shape=(len(tr.lbx), len(tr.g_names)))

    def fits(self, tr: Transcription) -> bool:
        return self.shape == (len(tr.lbx), len(tr.g_names))


@dataclass(frozen=True)
class SolveOutcome:
    """One NLP solve: the solution's values, its warm start (None when Ipopt did
    not converge: the next solve restarts cold from the values), status, iterations."""

    values: dict[str, float]
    warm: "WarmStart | None"
    status: str
    iterations: int
    solver: str = "ipopt"  # which solver's answer this is: "sqp" or "ipopt"
    # robust tuning: the scenario rows' elastic shortfall per requirement (0: all met)
    elastic: dict = dataclasses.field(default_factory=dict)
    # a least-relaxation candidate's relaxation by hard requirement, in its rows' units
    # (RELAXED_STATUS; empty otherwise)
    relaxation: dict = dataclasses.field(default_factory=dict)



@dataclass(frozen=True)
class Built:
    """One built NLP and its solvers: the transcription, the ``cold`` Ipopt
    instance (Ipopt's default start, barrier parameter from 0.1), the ``warm``
    one (resumes a primal-dual point with a small barrier parameter; see
    :func:`warm_options`), both built on first use, and the constraint function.

    The Ipopt instances start every solve from its arguments alone, so they are
    shared through the NLP cache.  The SQP instance is not: CasADi's qpOASES
    interface hot-starts each QP from the last one it solved, the last solve's
    included, so a shared instance would make a tune's result depend on the tunes
    before it (measured: a start the direct solve loses validated after a tune of
    the same spec).  A start run in this process runs on its :class:`Problem`'s own
    instance, built from ``nlp`` (~0.02 s) for each start that needs one
    (:meth:`Problem.new_start`).  A start run on a forked child
    (:mod:`hsttune.solve.ahead`) runs on the child's copy of ``spare``: an instance of
    the cache's that this process builds once and never calls, so every child's copy
    is as new, tune after tune, without a build (and without the iteration callback: a
    child ignores SIGINT, this process ends it).
    """

    tr: Transcription
    cold: object
    warm: object
    gfun: ca.Function
    sqp: object = None  # SQP with qpOASES and L-BFGS, tried first (built on first use)
    stop: object = None  # the solvers' iteration callback, SQP and Ipopt (kept alive here)
    nlp: ca.Function = None  # (x, p) -> (f, g): what the solvers are built from
    # SQP instances never called in this process, by their options (forked children's)
    spares: dict = dataclasses.field(default_factory=dict)
    spare: object = None  # the one for this Problem's options (a _Lazy)


def with_envelopes(spec: Spec, uset) -> Spec:
    """``spec`` plus, for each hard robust roll-off requirement, its envelope bound over
    ``uset`` (:class:`~hsttune.spec.requirements.RolloffEnvelope`, named ``NAME-envelope``)
    when the set lets modes coalesce and ``[uncertainty.search] envelope`` is on: one
    nominal row block in place of the scenario models no random sample finds."""
    if (uset is None or uset.single or not spec.uncertainty.search.envelope
            or not uset.independent_modes):
        return spec
    env = tuple(RolloffEnvelope(f"{r.name}-envelope", band_hz=uset.band_reach(r.band_hz),
                                min_db=r.min_db, uset=uset, robust=False)
                for r in spec.requirements if r.kind == "rolloff" and r.hard and r.robust)
    return dataclasses.replace(spec, requirements=spec.requirements + env) if env else spec


class Problem:
    """A spec's NLP, built once and re-solved by changing its parameters.

    The base grid (:func:`nlp_grid_hz`) is computed once.  Refinement,
    continuation and warm starts change only the NLP's parameters (guard
    bias, relaxations, refinement slots); another NLP is needed only when full
    refinement slots are merged into the grid, keyed by exactly the merged
    frequencies.  NLPs come from the process's cache (:mod:`hsttune.solve.nlpcache`):
    a tune of a spec that defines the same NLP as an earlier tune's does not build it.
    """

    def __init__(self, spec: Spec, opts: dict):
        unc = spec.uncertainty
        self.uset = unc.build(spec.plant) if unc is not None else None
        spec = with_envelopes(spec, self.uset)
        self.spec, self.opts = spec, opts
        self.base_hz = nlp_grid_hz(spec)
        # a set of one model is the nominal model: no scenario slots
        self.n_scenarios = (unc.search.max_scenarios
                            if unc is not None and not self.uset.single else 0)
        # sampled-data defect correction: requirement -> NLP tightening (negative relaxation)
        self.tighten: dict[str, float] = {}
        self.exchanges = 0  # scenario slots handed to a new violator (robust search)
        self.refinements = 0  # rounds of scenario-grid refinement (robust search)
        # the last search's candidates judged continuous, with the controller values they
        # were judged for: (values, [MemberResult]) (the flown check screens them)
        self.searched: tuple[dict, list] | None = None
        # the scenario models' rows are the flown loop's (solve.scenarios.fold_flown): set
        # once a candidate fails a member as flown, kept for the rest of the tune
        self.fold = False
        # the set's corners from the start, then grown by the robust search
        init = {q.name: q.init for q in spec.params}
        self.scenarios: list[ScenarioModel] = [
            scenario_model(spec, self.uset, m, init)
            for m in (self.uset.corners() if self.uset is not None else [])][:self.n_scenarios]
        self._built: dict[tuple[float, ...], Built] = {}
        self._feasibility: dict[tuple, object] = {}  # min_relaxation's SQPs per built NLP
        # on a forked child: the SQP of each NLP is the child's copy of the cache's spare
        self.on_child = False
        self.t_build = 0.0
        # progress inside a start (a robust tune's rounds take minutes): a callable
        # taking one line, set by the tuner (None: silent)
        self.note = None

    def get(self, merged_hz: list[float] | tuple[float, ...] = ()) -> Built:
        """The NLP on the base grid plus ``merged_hz``: from the process's NLP cache
        (:mod:`hsttune.solve.nlpcache`) when a tune built the same NLP before, else
        built (and cached).  Its SQP instance is this Problem's own (see :class:`Built`)."""
        key = tuple(float(f) for f in merged_hz)
        if key not in self._built:
            f_hz = nlp_grid_hz(self.spec, np.array(key)) if key else self.base_hz
            entry = nlpcache.CACHE.get(nlpcache.nlp_key(self.spec, f_hz, self.n_scenarios,
                                                        self.opts),
                                       lambda: self._build(f_hz))
            sqp = spare = None
            if self.spec.solver.sqp_first:
                # the same per-iteration stop as Ipopt's: a Ctrl-C ends the SQP at its
                # next iteration (without it the signal took effect only when the SQP
                # returned, after up to sqp_max_iter iterations)
                opts = {**sqp_options(self.spec), "iteration_callback": entry.stop}

                def make(opts=opts, nlp=entry.nlp):
                    return silenced(ca.nlpsol, "hsttune_sqp", "sqpmethod", nlp, opts)
                # the spare runs only on forked children, which ignore SIGINT (this
                # process owns the interrupt and ends them): no iteration callback, whose
                # 70 calls were 2-3 ms of a child's 80 ms classical solve
                plain = sqp_options(self.spec)
                spare = entry.spares.setdefault(nlpcache.frozen(plain), _Lazy(
                    lambda: silenced(ca.nlpsol, "hsttune_sqp", "sqpmethod", entry.nlp, plain)))
                sqp = _Charged(spare if self.on_child else _Lazy(make), self, make)
            self._built[key] = dataclasses.replace(
                entry, tr=nlpcache.rebind(entry.tr, self.spec),
                cold=_Charged(entry.cold, self), warm=_Charged(entry.warm, self), sqp=sqp,
                spare=spare)
        return self._built[key]

    def new_start(self) -> None:
        """Before a start run in this process: every SQP instance it will solve with is
        one never called, as a forked child's copy of the spare is (:class:`Built`).

        qpOASES hot-starts each QP from the last one its instance solved, whichever
        solve that was: on the instance the start before had used, a start's outcome
        depended on it, and so on the number of workers (the classical spec's 20 dB
        dipole point: start 2 one after the other 3.2087 dB in 49 SQP iterations, on a
        child 3.4356 dB in 44, the tune's winner 3.2084 against 3.1994 dB).  An instance
        a start has called is replaced by one built on first use (~0.02 s), and the
        least-relaxation SQPs are forgotten; a start still reuses its own instance from
        one solve to the next (refinement, continuation), as on a child.

        The flown tightening is a start's own too: it corrects the sampled-data defect
        of that start's candidates.  Carried to the next start, another branch's, it
        held that start to bounds its own design did not need (the classical dipole
        front's spread starts at 30-34 dB, attenuation 0.25 dB and bandwidth rows
        tightened by start 0: 4.98 dB at 32 dB where the start alone reaches 4.43 dB).
        """
        for k, b in self._built.items():
            if b.sqp is not None and b.sqp.called:
                self._built[k] = dataclasses.replace(b, sqp=b.sqp.renewed())
        self._feasibility.clear()
        self.tighten.clear()

    def ready_to_fork(self) -> None:
        """Build the NLP and what a forked child solves with first, before forking (built
        once here, not per child): the cache's spare SQP instance (never called here), or
        the cold Ipopt instance without the SQP."""
        b = self.get()
        if b.spare is not None:
            b.spare.get(self)  # its build time charged to this tune
        else:
            b.cold.ready()

    def has_spare(self) -> bool:
        """Whether the base NLP's spare SQP instance is built (see :class:`Built`)."""
        b = self.get()
        return b.spare is not None and b.spare.solver is not None

    def forked(self) -> None:
        """On a forked child: its SQP instances are its copies of the cache's spares
        (:class:`Built`), never called before."""
        self.on_child = True
        # the NLPs this process took from the cache stay (their keys are not computed
        # again: ~1 ms of a child's start), each on its spare's copy
        self._built = {k: dataclasses.replace(b, sqp=_Charged(b.spare, self, b.sqp._make))
                       for k, b in self._built.items() if b.spare is not None}
        # least-relaxation SQPs are kept by id of their Built, replaced just now (a new
        # one could take a freed one's id); a child builds its own (never called before)
        self._feasibility.clear()

    def _build(self, f_hz: np.ndarray) -> Built:
        """A new NLP on ``f_hz``: its transcription, its function, the cold Ipopt
        instance, and the warm one to be built on first use."""
        t0 = time.perf_counter()
        tr = Transcription(self.spec, f_hz, n_scenarios=self.n_scenarios)
        nlp = ca.Function("nlp", [tr.x, tr.p], [tr.f, tr.g], ["x", "p"], ["f", "g"])
        stop = StopAtNextIteration(f"stop{next(_BUILDS)}")
        opts = {**self.opts, "iteration_callback": stop}
        # both Ipopt instances on first use: the SQP answers most solves, and building
        # Ipopt (its exact Hessian) is what costs: 9.6 of 13.7 s for the 15,684-row NLP
        # of specs/robust.toml, 0.12-0.19 of 0.26-0.40 s for the classical one (5 builds)
        cold = _Lazy(lambda: ca.nlpsol("hsttune", "ipopt", nlp, opts))
        warm = _Lazy(lambda: ca.nlpsol("hsttune_warm", "ipopt", nlp, warm_options(opts)))
        built = Built(tr, cold, warm, tr.constraint_function(), None, stop, nlp)
        self.t_build += time.perf_counter() - t0
        return built


class _Lazy:
    """A solver built on first use (the warm instance: most single starts never
    resume, and a build costs as much as ~5 Ipopt iterations)."""

    def __init__(self, make):
        self._make, self.solver = make, None

    def get(self, owner: Problem | None = None):
        """The solver, built now if it was not; the build's time counts in ``owner``'s
        ``t_build`` (the tune that needed it)."""
        if self.solver is None:
            t0 = time.perf_counter()
            self.solver = self._make()
            if owner is not None:
                owner.t_build += time.perf_counter() - t0
        return self.solver

    def __call__(self, **kw):
        return self.get()(**kw)

    def stats(self) -> dict:
        return self.get().stats()


class _Charged:
    """A cached NLP's lazy solver as one :class:`Problem` sees it: built on first use,
    by whichever tune needs it first, its build time charged to that tune."""

    def __init__(self, lazy: _Lazy, owner: Problem, make=None):
        self._lazy, self._owner, self._make = lazy, owner, make
        self.called = False  # solved with (an SQP's qpOASES state is then not new)

    def __call__(self, **kw):
        self.called = True
        return self._lazy.get(self._owner)(**kw)

    def renewed(self) -> "_Charged":
        """The same solver as a new instance, built on first use (``make`` given)."""
        return _Charged(_Lazy(self._make), self._owner, self._make)

    def ready(self) -> "_Charged":
        """Build the solver now, if it was not (a build is not interruptible; a solve
        is, at its next iteration)."""
        self._lazy.get(self._owner)
        return self

    def stats(self) -> dict:
        return self._lazy.get(self._owner).stats()


_BUILDS = itertools.count()  # unique names for the iteration callbacks


def start_point(tr: Transcription, gfun: ca.Function, values: dict[str, float],
        p: np.ndarray) -> np.ndarray:
    """Scaled start; the epigraph t and soft slacks set so their rows start feasible."""
    lay = tr.layout
    x = np.zeros(len(tr.lbx))
    x[lay.free] = np.clip(tr.encode(values), tr.lbx[lay.free], tr.ubx[lay.free])
    g = np.asarray(gfun(x, p)).ravel()
    if tr.spec.objective.kind != "none" and np.any(tr.rows_of("objective")):
        x[lay.t] = -np.nanmin(g[tr.rows_of("objective")]) + 0.1
    for name, i in lay.soft.items():
        rows = g[tr.rows_of(name)]
        x[i] = max(0.0, -np.nanmin(rows)) + 0.1 if len(rows) else 0.0
    for name, i in lay.elastic.items():  # the scenario rows' shortfall, where they start
        rows = g[tr.rows_of(name) & tr.g_scenario]
        x[i] = max(0.0, -np.nanmin(rows)) + 0.1 if len(rows) else 0.0
    return np.clip(np.nan_to_num(x), tr.lbx, tr.ubx)


def guard_bias(tr: Transcription, values: dict[str, float]) -> float:
    """Quadrature error of the NLP grid's Bode integral at ``values``.

    The exact integral is ``-pi sum Re q`` over the unstable closed-loop
    poles ``q``, known from the poles; the bias is the grid estimate minus it.
    """
    loop = loop_of(tr.spec, tr.spec.controller(values))
    lval = loop.L(2j * np.pi * tr.f_hz)
    est = sensitivity_integral(Cplx(lval.real, lval.imag), 2 * np.pi * tr.f_hz, tr.n_low)
    return est + np.pi * loop.rhp_pole_sum()


def solve_nlp(b: Built, values: dict[str, float], p: np.ndarray, warm: WarmStart | None,
              times: dict, relaxed=None) -> SolveOutcome:
    """One NLP solve: resumed from ``warm`` when it fits this NLP (falling back
    to a cold start from ``values`` if the warm solve does not converge).

    ``relaxed``: called with the start when neither the SQP nor the warm Ipopt
    converged, in place of the cold Ipopt; an outcome it returns is the solve's (a
    Pareto point's least relaxation), None lets the cold Ipopt run.  Raises on a fault
    status or a non-finite solution.
    """
    tr, cold, warm_solver, gfun = b.tr, b.cold, b.warm, b.gfun
    bounds = {"p": p, "lbx": tr.lbx, "ubx": tr.ubx, "lbg": 0.0, "ubg": np.inf}
    n_sqp = n_ipopt = 0  # the (failed) SQP's iterations, Ipopt's
    fits = warm is not None and warm.fits(tr)
    t0 = time.perf_counter()
    if b.sqp is not None:  # SQP first: ~5x cheaper per solve when it converges
        try:
            kw = ({"x0": warm.x, "lam_x0": warm.lam_x, "lam_g0": warm.lam_g} if fits
                  else {"x0": start_point(tr, gfun, values, p)})
            with solving():
                sol = silenced(b.sqp, **kw, **bounds)
            st = b.sqp.stats()
            n_sqp = int(st["iter_count"])
            times["iterations_sqp"] = times.get("iterations_sqp", 0) + n_sqp
            x = np.asarray(sol["x"]).ravel()
            if st.get("success") and np.all(np.isfinite(x)):
                return SolveOutcome(tr.decode(x), WarmStart.of(sol, tr), "Solve_Succeeded",
                                    n_sqp, "sqp", _elastic(tr, x))
        finally:
            times["solve"] += time.perf_counter() - t0
        t0 = time.perf_counter()
    try:
        sol, st = None, None
        if fits:
            with solving():
                sol = warm_solver(x0=warm.x, lam_x0=warm.lam_x, lam_g0=warm.lam_g, **bounds)
            st = warm_solver.stats()
            n_ipopt += int(st["iter_count"])
        if st is None or st["return_status"] not in CONVERGED_STATUSES | {WALL_STATUS}:
            out = (relaxed(warm.x if fits else start_point(tr, gfun, values, p))
                   if relaxed is not None else None)
            if out is not None:
                times["iterations_sqp"] = times.get("iterations_sqp", 0) + out.iterations
                times["iterations_ipopt"] = times.get("iterations_ipopt", 0) + n_ipopt
                return dataclasses.replace(out, iterations=n_sqp + n_ipopt + out.iterations)
            with solving():
                sol = cold(x0=start_point(tr, gfun, values, p), **bounds)
            st = cold.stats()
            n_ipopt += int(st["iter_count"])
    finally:
        times["solve"] += time.perf_counter() - t0
    status = st["return_status"]
    if status in FAULT_STATUSES:
        raise SolverFault(status)
    x = np.asarray(sol["x"]).ravel()
    if not np.all(np.isfinite(x)):
        raise FloatingPointError("NaN in the solution")
    # Ipopt's own iterations (those of a failed SQP before it were counted as the SQP's)
    times["iterations_ipopt"] = times.get("iterations_ipopt", 0) + n_ipopt
    return SolveOutcome(tr.decode(x),
                        WarmStart.of(sol, tr) if status in CONVERGED_STATUSES else None,
                        status, n_sqp + n_ipopt, "ipopt", _elastic(tr, x))


def _elastic(tr: Transcription, x: np.ndarray) -> dict[str, float]:
    return {name: float(x[i]) for name, i in tr.layout.elastic.items()}

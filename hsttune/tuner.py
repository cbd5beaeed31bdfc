"""Solve: one Ipopt NLP per grid, seeded multi-start, grid refinement.

The optimizer is never its own judge: after every solve the candidate is
validated by :mod:`hsttune.validate` (dense grid, closed-loop poles, eq. (9)
simulation).  Where a requirement fails between grid points, its worst
frequencies are added to the grid and the NLP is solved again, warm-started,
until it passes or ``refine_rounds`` is reached.  A result is a success only
when a validated design was found; otherwise it carries the best slack
reached per requirement.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .blocks import Controller
from .constraints import Transcription, nlp_grid_hz
from .requirements import Verdict
from .specs import Spec
from .interrupt import solving
from .validate import Validation, validate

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
# results/bench.md).  A stable one is refined: its shortfall may be grid
# noise within the back-off (edge points of Pareto sweeps validate so).
NO_REFINE_STATUSES = frozenset({"Infeasible_Problem_Detected"})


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
class StartRecord:
    """What one start did: its end status and judgement."""

    index: int
    status: str
    iterations: int
    rounds: int
    validated: bool
    objective_db: float
    fault: str = ""


@dataclass(frozen=True)
class TuneResult:
    """The outcome of :func:`tune` (inspectable also when ``success`` is False)."""

    spec: Spec
    success: bool
    values: dict[str, float]
    controller: Controller | None
    validation: Validation | None
    stats: dict
    starts: tuple[StartRecord, ...]
    best_slack: dict[str, Verdict] = field(default_factory=dict)
    warm: WarmStart | None = None  # the winning start's last solve, to resume from

    @property
    def metrics(self):
        return self.validation.metrics if self.validation else None

    @property
    def verdicts(self) -> tuple[Verdict, ...]:
        if self.validation is not None:
            return self.validation.verdicts
        return tuple(self.best_slack.values())

    def summary(self) -> str:
        """Per-requirement table: met, worst slack, where."""
        head = (f"{self.spec.name}: {'validated design' if self.success else 'NO validated design'}"
                f" ({self.stats.get('starts_validated', 0)} of {self.stats.get('starts_tried', 0)}"
                f" starts validated, {self.stats.get('time_s', 0):.1f} s)")
        rows = [head, f"  {'requirement':<14} {'met':<4} {'worst slack':>14}  {'at':>12}  detail"]
        verdicts = self.verdicts if self.success else tuple(self.best_slack.values())
        for v in verdicts:
            at = f"{v.f_hz:.4g} Hz" if np.isfinite(v.f_hz) else "-"
            rows.append(f"  {v.name:<14} {'yes' if v.met else 'NO':<4} "
                        f"{v.slack:>10.4g} {v.unit:<4} {at:>12}  {v.detail}")
        if self.validation is not None:
            rows.append(f"  objective: {self.spec.objective.label} = {self.validation.objective_db:.3f}")
        if not self.success and self.best_slack:
            worst = min(self.best_slack.values(), key=lambda v: v.slack if not v.met else np.inf)
            if not worst.met:
                rows.append(f"  hint: '{worst.name}' binds ({worst.detail}); relax it or free "
                            "more parameters")
            elif not self.stats.get("stable_found", True):
                rows.append("  hint: every candidate was closed-loop unstable")
        if not self.success and self.starts and all(s.status == "fault" for s in self.starts):
            rows.append(f"  hint: every start faulted ({self.starts[0].fault})")
        return "\n".join(rows)


class _Solvers:
    """Cache of built NLPs by grid (the NLP is rebuilt only when the grid changes).

    Each grid has two Ipopt instances on the one NLP: ``cold`` (Ipopt's
    default start, barrier parameter from 0.1) and ``warm`` (resumes a
    primal-dual point with a small barrier parameter; see
    :func:`_warm_options`).
    """

    def __init__(self, spec: Spec, opts: dict):
        self.spec, self.opts, self.cache = spec, opts, {}
        self.t_build = 0.0

    def get(self, f_hz: np.ndarray):
        key = (len(f_hz), float(f_hz.sum()))
        if key not in self.cache:
            t0 = time.perf_counter()
            tr = Transcription(self.spec, f_hz)
            nlp = {"x": tr.x, "p": tr.p, "f": tr.f, "g": tr.g}
            cold = ca.nlpsol("hsttune", "ipopt", nlp, self.opts)
            warm = _Lazy(lambda: self._timed(ca.nlpsol, "hsttune_warm", "ipopt", nlp,
                                             _warm_options(self.opts)))
            gfun = tr.constraint_function()
            self.cache[key] = (tr, cold, warm, gfun)
            self.t_build += time.perf_counter() - t0
        return self.cache[key]

    def _timed(self, fn, *args):
        t0 = time.perf_counter()
        try:
            return fn(*args)
        finally:
            self.t_build += time.perf_counter() - t0


class _Lazy:
    """A solver built on first use (the warm instance: most single starts never
    resume, and a build costs as much as ~5 Ipopt iterations)."""

    def __init__(self, make):
        self._make, self._solver = make, None

    def _get(self):
        if self._solver is None:
            self._solver = self._make()
        return self._solver

    def __call__(self, **kw):
        return self._get()(**kw)

    def stats(self) -> dict:
        return self._get().stats()


def _ipopt_options(spec: Spec) -> dict:
    return {
        "print_time": False,
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "ipopt.max_iter": spec.solver.max_iter,
        "ipopt.tol": spec.solver.tol,
        "ipopt.constr_viol_tol": 1e-8,
        # MUMPS' work-space estimate +1000 % (Ipopt's default) costs time at
        # every factorization; +10 % suffices for these KKT systems (Ipopt
        # raises it if MUMPS runs short): one classical start's Ipopt time
        # 1.05 s -> 0.80 s, same iterates
        "ipopt.mumps_mem_percent": 10,
    }


def _warm_options(opts: dict) -> dict:
    """Resume from a primal-dual point: a re-solve after a grid refinement or
    from a neighbouring Pareto point takes 15-30 iterations instead of 70-140
    (a cold start begins at barrier parameter 0.1 and leaves the optimum
    first); barrier 1e-3 and pushes 1e-4 kept the rolloff front's optima,
    1e-4 and 1e-6 ended at worse local optima (results/bench.md, section 4)."""
    push = 1e-4
    return {**opts, "ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-3,
            "ipopt.warm_start_bound_push": push, "ipopt.warm_start_bound_frac": push,
            "ipopt.warm_start_slack_bound_push": push,
            "ipopt.warm_start_slack_bound_frac": push,
            "ipopt.warm_start_mult_bound_push": push}


def start_values(spec: Spec, index: int, rng: np.random.Generator) -> dict[str, float]:
    """Start 0: the spec's initial values; others: log-normal spread, clipped to bounds."""
    vals = {p.name: p.init for p in spec.params}
    if index == 0:
        return vals
    for p in spec.free:
        if p.scale == "log":
            v = p.init * np.exp(rng.normal(0.0, spec.solver.perturb))
        else:
            v = p.init + rng.normal(0.0, spec.solver.perturb) * (p.upper - p.lower) / 4
        vals[p.name] = float(np.clip(v, p.lower, p.upper))
    return vals


def uniform_starts(spec: Spec, n: int, seed: int) -> list[dict[str, float]]:
    """``n`` start values drawn uniformly inside the free parameters' bounds
    (log-uniform for log-scaled ones); draw ``i`` is the same for every ``n > i``."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        v = {}
        for p in spec.free:
            if p.scale == "log":
                v[p.name] = float(np.exp(rng.uniform(np.log(p.lower), np.log(p.upper))))
            else:
                v[p.name] = float(rng.uniform(p.lower, p.upper))
        out.append(v)
    return out


def _x0(tr: Transcription, gfun: ca.Function, values: dict[str, float],
        p: np.ndarray) -> np.ndarray:
    """Scaled start; the epigraph t and soft slacks set so their rows start feasible."""
    nfree = len(tr.spec.free)
    x = np.zeros(len(tr.lbx))
    x[:nfree] = np.clip(tr.encode(values), tr.lbx[:nfree], tr.ubx[:nfree])
    g = np.asarray(gfun(x, p)).ravel()
    names = np.array(tr.g_names)
    if tr.spec.objective.kind != "none" and np.any(names == "objective"):
        x[nfree] = -np.nanmin(g[names == "objective"]) + 0.1
    soft = [r for r in tr.spec.requirements if r.in_nlp and not r.hard]
    for i, r in enumerate(soft):
        rows = g[names == r.name]
        x[nfree + 1 + i] = max(0.0, -np.nanmin(rows)) + 0.1 if len(rows) else 0.0
    return np.clip(np.nan_to_num(x), tr.lbx, tr.ubx)


def guard_bias(tr: Transcription, values: dict[str, float]) -> float:
    """Quadrature error of the NLP grid's Bode integral at ``values``.

    The exact integral is ``-pi sum Re q`` over the unstable closed-loop
    poles ``q``, known from the poles; the bias is the grid estimate minus it.
    """
    from .cplx import Cplx
    from .requirements import sensitivity_integral
    from .validate import loop_of

    loop = loop_of(tr.spec, tr.spec.controller(values))
    lval = loop.L(2j * np.pi * tr.f_hz)
    est = sensitivity_integral(Cplx(lval.real, lval.imag), 2 * np.pi * tr.f_hz, tr.n_low)
    q = loop.closed_loop_poles()
    return est + np.pi * float(np.sum(q.real[q.real > 0]))


def _solve(tr: Transcription, cold, warm_solver, gfun, values: dict[str, float],
           p: np.ndarray, warm: WarmStart | None, times: dict
           ) -> tuple[dict[str, float], WarmStart | None, str, int]:
    """One NLP solve: resumed from ``warm`` when it fits this NLP (falling back
    to a cold start from ``values`` if the warm solve does not converge).

    Returns the solution's values, its warm start (None when Ipopt did not
    converge: the next solve restarts cold from the values), the status and
    the iterations; raises on a fault status or a non-finite solution.
    """
    bounds = {"p": p, "lbx": tr.lbx, "ubx": tr.ubx, "lbg": 0.0, "ubg": np.inf}
    iters = 0
    t0 = time.perf_counter()
    try:
        sol, st = None, None
        if warm is not None and warm.fits(tr):
            with solving():
                sol = warm_solver(x0=warm.x, lam_x0=warm.lam_x, lam_g0=warm.lam_g, **bounds)
            st = warm_solver.stats()
            iters += int(st["iter_count"])
        if st is None or st["return_status"] not in CONVERGED_STATUSES:
            with solving():
                sol = cold(x0=_x0(tr, gfun, values, p), **bounds)
            st = cold.stats()
            iters += int(st["iter_count"])
    finally:
        times["solve"] += time.perf_counter() - t0
    status = st["return_status"]
    if status in FAULT_STATUSES:
        raise SolverFault(status)
    x = np.asarray(sol["x"]).ravel()
    if not np.all(np.isfinite(x)):
        raise FloatingPointError("NaN in the solution")
    return (tr.decode(x), WarmStart.of(sol, tr) if status in CONVERGED_STATUSES else None,
            status, iters)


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


# Relax-and-tighten continuation: the hard requirements' relaxations, as
# fractions of what the start violates them by, solved in turn (each stage
# resumes the previous one).  On random starts inside the bounds it validates
# about three times as many as a direct solve (results/bench.md, section 2).
CONTINUATION = (1.0, 0.5, 0.2, 0.0)


def _continuation(spec: Spec, solvers: _Solvers, values: dict[str, float], times: dict
                  ) -> tuple[dict[str, float], WarmStart | None, str, int]:
    """Solve from ``values`` with every violated hard requirement relaxed by its
    violation there (so the start is feasible but for the stability guard),
    then tighten the relaxations to zero, resuming each stage from the last.

    A feasible path keeps the Nyquist curve off the margin region, so a design
    that became stable in the first stage stays so while the requirements
    tighten; a direct solve from a poor start instead tends to end locally
    infeasible.  Returns the last stage's values, its warm start (None if it
    did not converge), status and total iterations.
    """
    tr, cold, warm_solver, gfun = solvers.get(nlp_grid_hz(spec))
    bias = guard_bias(tr, values)
    p = tr.param_values(bias)
    g = np.asarray(gfun(_x0(tr, gfun, values, p), p)).ravel()
    names = np.array(tr.g_names)
    need = {}
    for r in tr.nlp_reqs:
        worst = float(np.nanmin(g[names == r.name], initial=np.inf))
        if r.hard and worst < 0:
            need[r.name] = 1.05 * -worst + 0.05
    warm, status, iters = None, "", 0
    for stage, frac in enumerate(CONTINUATION if need else (0.0,)):
        if stage:  # the guard's quadrature bias, exact again at this stage's start
            bias = guard_bias(tr, values)
        p = tr.param_values(bias, relax={k: v * frac for k, v in need.items()})
        values, warm, status, n = _solve(tr, cold, warm_solver, gfun, values, p, warm, times)
        iters += n
    return values, warm, status, iters


def _run_start(spec: Spec, solvers: _Solvers, values: dict[str, float],
               extra: dict[str, list[float]], times: dict, warm: WarmStart | None = None,
               continuation: bool = True
               ) -> tuple[dict[str, float], Validation | None, str, int, int, WarmStart | None]:
    """One start: a direct solve with refinement; if that validates nothing and
    ``continuation`` (and ``[solver] continuation``) is on, the relax-and-tighten
    continuation from the same start values, then refinement from its result."""
    out = _refined(spec, solvers, values, extra, times, warm)
    if out[1] is not None and out[1].ok or not (continuation and spec.solver.continuation):
        return out
    t0 = time.perf_counter()
    v, w, status, n = _continuation(spec, solvers, values, times)
    times["continuation"] += time.perf_counter() - t0
    if w is None:  # the last stage did not converge
        return out
    again = _refined(spec, solvers, v, extra, times, w)
    if again[1] is not None and again[1].ok:
        return (again[0], again[1], again[2], out[3] + n + again[3], again[4], again[5])
    return out[:3] + (out[3] + n + again[3],) + out[4:]


def _refined(spec: Spec, solvers: _Solvers, values: dict[str, float],
             extra: dict[str, list[float]], times: dict, warm: WarmStart | None = None
             ) -> tuple[dict[str, float], Validation | None, str, int, int, WarmStart | None]:
    """Solve, validate, refine (slots first, then a merged grid).

    A re-solve after refinement resumes the previous solve (``WarmStart``)
    if it converged; one from the last stable candidate (the newest was
    unstable) or after an unconverged solve starts cold.
    Refinement stops when Ipopt found the NLP locally infeasible and the
    candidate is unstable: added grid points do not repair that.
    """
    status, iters, rounds, val = "", 0, 0, None
    stable_values = None
    base_extra: list[float] = []
    for rounds in range(spec.solver.refine_rounds + 1):
        if stable_values is not None and val is not None and not val.stable:
            values, warm = stable_values, None  # re-solve from the last stable candidate
        tr, cold, warm_solver, gfun = solvers.get(nlp_grid_hz(spec, np.array(base_extra)))
        p = tr.param_values(guard_bias(tr, values), extra)
        values, warm, status, n = _solve(tr, cold, warm_solver, gfun, values, p, warm, times)
        iters += n
        t0 = time.perf_counter()
        val = validate(spec, spec.controller(values))
        times["validate"] += time.perf_counter() - t0
        if val.ok or (status in NO_REFINE_STATUSES and not val.stable):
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
    return values, val, status, iters, rounds, warm


def tune(spec: Spec, seed: int | None = None, progress: bool = False,
         starts: int | None = None, init: dict[str, float] | None = None,
         warm: WarmStart | None = None) -> TuneResult:
    """Tune ``spec``: seeded multi-start; the best validated design wins.

    With ``[solver] agree = k`` the multi-start stops as soon as ``k``
    validated starts have reached the best objective so far (within
    ``agree_tol_db``), the usual stopping rule of multi-start methods (a
    heuristic: a best reached from two different starts is likely the best
    the remaining starts reach; each start costs ~100 Ipopt iterations).

    Parameters
    ----------
    spec : the validated spec.
    seed : multi-start seed (default: the spec's ``solver.seed``).
    progress : print one status line per start on a terminal.
    starts : number of starts (default: the spec's ``solver.starts``).
    init : free parameter values by name for start 0 (warm start, e.g. from a
        neighbouring Pareto point); default the spec's initial values.
    warm : Ipopt's primal-dual point to resume start 0 from (``TuneResult.warm``
        of a neighbouring problem); used when the NLP has the same shape.
    """
    t_start = time.perf_counter()
    seed = spec.solver.seed if seed is None else seed
    n_starts = spec.solver.starts if starts is None else starts
    rng = np.random.default_rng(seed)
    solvers = _Solvers(spec, _ipopt_options(spec))
    times = {"solve": 0.0, "validate": 0.0, "continuation": 0.0}
    extra: dict[str, list[float]] = {}
    records, best, best_key, keys = [], None, np.inf, []
    best_slack: dict[str, Verdict] = {}
    total_iters, max_rounds, stable_found = 0, 0, False
    for i in range(n_starts):
        v0 = start_values(spec, i, rng)
        if i == 0 and init:
            v0.update({k: float(v) for k, v in init.items() if k in v0})
        try:
            # start 0 (the given values) gets the continuation when it fails; a
            # failed spread start is cheaper replaced by the next one (~13 s
            # for a continuation against ~2 s for a start, results/bench.md)
            values, val, status, iters, rounds, wend = _run_start(
                spec, solvers, v0, extra, times, warm if i == 0 else None, i == 0)
        except (RuntimeError, FloatingPointError, np.linalg.LinAlgError, ValueError) as e:
            msg = (str(e).splitlines() or [type(e).__name__])[0][:200]
            records.append(StartRecord(i, "fault", 0, 0, False, np.nan, msg))
            _progress(progress, i, n_starts, "fault")
            continue
        total_iters += iters
        max_rounds = max(max_rounds, rounds)
        ok = bool(val is not None and val.ok)
        stable_found |= bool(val is not None and val.stable)
        obj = val.objective_db if val is not None else np.nan
        records.append(StartRecord(i, status, iters, rounds, ok, obj))
        if val is not None:
            for v in val.verdicts:
                if v.name not in best_slack or v.slack > best_slack[v.name].slack:
                    best_slack[v.name] = v
        key = obj + _soft_penalty(spec, val) if ok else np.inf
        if ok:
            keys.append(key)
        if ok and key < best_key:
            best, best_key = (values, val, wend), key
        _progress(progress, i, n_starts, f"{status}, {'validated' if ok else 'not validated'}"
                  + (f", objective {obj:.3f}" if ok else ""))
        agree = spec.solver.agree
        if agree and sum(k <= best_key + spec.solver.agree_tol_db for k in keys) >= agree:
            _progress(progress, n_starts - 1, n_starts, f"{agree} starts agree on the best, "
                      f"{n_starts - i - 1} not run")
            break
    stats = {
        "time_s": time.perf_counter() - t_start,
        "build_s": solvers.t_build,
        "solve_s": times["solve"],
        "validate_s": times["validate"],
        "continuation_s": times["continuation"],  # its solves count in solve_s too
        "iterations": total_iters,
        "status": [r.status for r in records],
        "refinement_rounds": max_rounds,
        "starts_tried": len(records),
        "starts_planned": n_starts,
        "starts_validated": sum(r.validated for r in records),
        "starts_faulted": sum(r.status == "fault" for r in records),
        "grid_points": int(len(nlp_grid_hz(spec))),
        "grid_points_added": sum(len(v) for v in extra.values()),
        "seed": seed,
        "stable_found": stable_found,
    }
    if best is None:
        return TuneResult(spec, False, {}, None, None, stats, tuple(records), best_slack)
    values, val, wend = best
    return TuneResult(spec, True, values, spec.controller(values), val, stats, tuple(records),
                      best_slack, wend)


def _soft_penalty(spec: Spec, val: Validation | None) -> float:
    if val is None:
        return 0.0
    # a shortfall within the NLP back-off is grid noise: the NLP met it on its grid
    soft = {r.name: r for r in spec.requirements if not r.hard}
    return sum(soft[v.name].weight * max(0.0, -v.slack - soft[v.name].backoff)
               for v in val.verdicts if v.name in soft)


def _progress(on: bool, i: int, n: int, msg: str) -> None:
    if on and sys.stderr.isatty():
        print(f"\r  start {i + 1}/{n}: {msg}" + " " * 10, end="\n" if i + 1 == n else "",
              file=sys.stderr, flush=True)

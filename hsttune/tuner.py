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


class SolverFault(RuntimeError):
    """Ipopt ended in an error status."""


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
    """Cache of built NLPs by grid (the NLP is rebuilt only when the grid changes)."""

    def __init__(self, spec: Spec, opts: dict):
        self.spec, self.opts, self.cache = spec, opts, {}
        self.t_build = 0.0

    def get(self, f_hz: np.ndarray):
        key = (len(f_hz), float(f_hz.sum()))
        if key not in self.cache:
            t0 = time.perf_counter()
            tr = Transcription(self.spec, f_hz)
            nlp = {"x": tr.x, "p": tr.p, "f": tr.f, "g": tr.g}
            solver = ca.nlpsol("hsttune", "ipopt", nlp, self.opts)
            gfun = tr.constraint_function()
            self.cache[key] = (tr, solver, gfun)
            self.t_build += time.perf_counter() - t0
        return self.cache[key]


def _ipopt_options(spec: Spec) -> dict:
    return {
        "print_time": False,
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "ipopt.max_iter": spec.solver.max_iter,
        "ipopt.tol": spec.solver.tol,
        "ipopt.constr_viol_tol": 1e-8,
    }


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


def _run_start(spec: Spec, solvers: _Solvers, values: dict[str, float],
               extra: dict[str, list[float]], times: dict
               ) -> tuple[dict[str, float], Validation | None, str, int, int]:
    """One start: solve, validate, refine (slots first, then a merged grid)."""
    status, iters, rounds, val = "", 0, 0, None
    stable_values = None
    base_extra: list[float] = []
    for rounds in range(spec.solver.refine_rounds + 1):
        if stable_values is not None:
            values = stable_values  # re-solve from the last stable candidate
        tr, solver, gfun = solvers.get(nlp_grid_hz(spec, np.array(base_extra)))
        t0 = time.perf_counter()
        p = tr.param_values(guard_bias(tr, values), extra)
        x0 = _x0(tr, gfun, values, p)
        with solving():
            sol = solver(x0=x0, p=p, lbx=tr.lbx, ubx=tr.ubx, lbg=0.0, ubg=np.inf)
        times["solve"] += time.perf_counter() - t0
        st = solver.stats()
        status, iters = st["return_status"], iters + int(st["iter_count"])
        if status in FAULT_STATUSES:
            raise SolverFault(status)
        x = np.asarray(sol["x"]).ravel()
        if not np.all(np.isfinite(x)):
            raise FloatingPointError("NaN in the solution")
        values = tr.decode(x)
        t0 = time.perf_counter()
        val = validate(spec, spec.controller(values))
        times["validate"] += time.perf_counter() - t0
        if val.ok or not val.worst_hz:
            break
        if val.stable:
            stable_values = values
        for name, fs in val.worst_hz.items():
            extra.setdefault(name, []).extend(float(v) for v in fs)
            if len(extra[name]) > tr.slots:  # slots full: merge into the grid
                base_extra += extra.pop(name)
    return values, val, status, iters, rounds


def tune(spec: Spec, seed: int | None = None, progress: bool = False,
         starts: int | None = None, init: dict[str, float] | None = None) -> TuneResult:
    """Tune ``spec``: seeded multi-start; the best validated design wins.

    Parameters
    ----------
    spec : the validated spec.
    seed : multi-start seed (default: the spec's ``solver.seed``).
    progress : print one status line per start on a terminal.
    starts : number of starts (default: the spec's ``solver.starts``).
    init : free parameter values by name for start 0 (warm start, e.g. from a
        neighbouring Pareto point); default the spec's initial values.
    """
    t_start = time.perf_counter()
    seed = spec.solver.seed if seed is None else seed
    n_starts = spec.solver.starts if starts is None else starts
    rng = np.random.default_rng(seed)
    solvers = _Solvers(spec, _ipopt_options(spec))
    times = {"solve": 0.0, "validate": 0.0}
    extra: dict[str, list[float]] = {}
    records, best, best_key = [], None, np.inf
    best_slack: dict[str, Verdict] = {}
    total_iters, max_rounds, stable_found = 0, 0, False
    for i in range(n_starts):
        v0 = start_values(spec, i, rng)
        if i == 0 and init:
            v0.update({k: float(v) for k, v in init.items() if k in v0})
        try:
            values, val, status, iters, rounds = _run_start(spec, solvers, v0, extra, times)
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
        if ok and key < best_key:
            best, best_key = (values, val), key
        _progress(progress, i, n_starts, f"{status}, {'validated' if ok else 'not validated'}"
                  + (f", objective {obj:.3f}" if ok else ""))
    stats = {
        "time_s": time.perf_counter() - t_start,
        "build_s": solvers.t_build,
        "solve_s": times["solve"],
        "validate_s": times["validate"],
        "iterations": total_iters,
        "status": [r.status for r in records],
        "refinement_rounds": max_rounds,
        "starts_tried": n_starts,
        "starts_validated": sum(r.validated for r in records),
        "starts_faulted": sum(r.status == "fault" for r in records),
        "grid_points": int(len(nlp_grid_hz(spec))),
        "grid_points_added": sum(len(v) for v in extra.values()),
        "seed": seed,
        "stable_found": stable_found,
    }
    if best is None:
        return TuneResult(spec, False, {}, None, None, stats, tuple(records), best_slack)
    values, val = best
    return TuneResult(spec, True, values, spec.controller(values), val, stats, tuple(records),
                      best_slack)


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

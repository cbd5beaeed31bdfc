"""The benchmark's jobs.  Each job is one independent measurement that runs in a
worker process (one lane of the machine) and returns a JSON-able dict; the
driver (``run.py``) schedules them and aggregates repeats.

Timing convention: ``wall_s`` from ``time.perf_counter``, ``cpu_s`` from
``time.process_time`` (or the child's rusage for subprocesses).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import json
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
import traceback
from pathlib import Path

import numpy as np
import variants as V
from util import (ROOT, Clock, default_graph, fresh_nlp_cache, graph_transcription, quiet_numerics,
                  shared_nlp_cache)

_SPECS: dict = {}
_BUILT: dict = {}


def spec_of(path: str):
    """One Spec object per worker and path (the shared NLP cache keys on it)."""
    from hsttune.spec.specfile import load_spec

    if path not in _SPECS:
        _SPECS[path] = load_spec(str(ROOT / path))
    return _SPECS[path]


def guarded(fn):
    """A failing job returns its error instead of breaking the pool."""
    @functools.wraps(fn)
    def run(*a, **kw):
        t0 = time.perf_counter()
        try:
            out = fn(*a, **kw)
        except Exception as e:  # noqa: BLE001 - reported in the results
            out = {"error": f"{type(e).__name__}: {e}"[:300],
                   "trace": traceback.format_exc()[-800:]}
        out["job_s"] = time.perf_counter() - t0
        return out
    return run


def warm_up() -> None:
    """Worker initializer: load casadi's Ipopt plugin once (not part of any timing).
    A lane judges in its own process (``HSTTUNE_WORKERS=1``): two lanes already use
    the two cores; the CLI job's child gets the default back."""
    import casadi as ca

    os.environ["HSTTUNE_WORKERS"] = "1"

    x = ca.SX.sym("x")
    s = ca.nlpsol("w", "ipopt", {"x": x, "f": (x - 1) ** 2},
                  {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes"})
    s(x0=0)


# --------------------------------------------------------------------------
# 1. tune in process, the CLI process, imports
# --------------------------------------------------------------------------

def _tune_record(r, load_s: float, c: Clock) -> dict:
    # the tune's seconds live in TuneResult.timings (not in design.json's stats)
    st = {k: v for k, v in {**r.stats, **getattr(r, "timings", {})}.items() if k != "status"}
    return {"wall_s": c.wall + load_s, "cpu_s": c.cpu, "load_s": load_s, "stats": st,
            "success": bool(r.success),
            "objective_db": float(r.validation.objective_db) if r.success else None,
            "starts": [dataclasses.asdict(s) for s in r.starts]}


@guarded
def tune_job(spec_path: str, starts: int | None, graph: str | None = None,
             again: bool = False, n_workers: int | None = None) -> dict:
    """``load_spec`` + ``tune`` (fresh NLP cache, as a new process would have);
    ``graph`` forces SX or MX symbols (default: the source as is); ``again``: the
    record is that of a second ``load_spec`` + ``tune`` of the same file in the same
    process, after an untimed first (what the tuner's NLP cache serves, if it has one);
    ``n_workers``: ``HSTTUNE_WORKERS`` for the tune (default: the lane's 1), so that its
    next starts run ahead on forked children (solve/ahead.py) as in a user's process."""
    fresh_nlp_cache()
    with workers(n_workers or 1):
        out = _tune_job(spec_path, starts, graph, again)
    out["workers"] = n_workers or 1
    return out


def _tune_job(spec_path: str, starts: int | None, graph: str | None, again: bool) -> dict:
    from hsttune.spec.specfile import load_spec
    from hsttune.solve.tuner import tune

    for _ in range(2 if again else 1):
        with Clock() as cl:
            spec = load_spec(str(ROOT / spec_path))
        with Clock() as c, quiet_numerics(), graph_transcription(graph):
            r = tune(spec, starts=starts)
    out = _tune_record(r, cl.wall, c)
    out["graph"] = graph or default_graph()
    return out


def _child(cmd: list[str], timeout_s: float = 600.0, keep: int = 2000,
           default_workers: bool = False) -> dict:
    env = dict(os.environ, MPLBACKEND="Agg")
    if default_workers:
        env.pop("HSTTUNE_WORKERS", None)
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout_s,
                       check=False)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    return {"wall_s": wall, "cpu_s": cpu, "returncode": p.returncode, "stderr": p.stderr[-keep:],
            "stdout": p.stdout[-keep:]}


@guarded
def cli_job(spec_path: str) -> dict:
    """The whole ``hsttune tune SPEC --out TMP --quiet`` process."""
    with tempfile.TemporaryDirectory(prefix="hsttune-bench-") as tmp:
        out = _child([sys.executable, "-m", "hsttune.show.cli", "tune", spec_path, "--out",
                      os.path.join(tmp, "out"), "--quiet"], default_workers=True)
    out["stderr"] = out["stderr"][-300:]
    m = re.search(r"starts validated, ([\d.]+) s\)", out.pop("stdout"))
    out["tune_s"] = float(m.group(1)) if m else None  # the tune's own time_s, from its summary
    return out


@guarded
def pareto_cli_job(spec_path: str) -> dict:
    """The whole ``hsttune pareto SPEC --out TMP --quiet`` process (``make pareto``), with
    the default workers (its sweeps run on them); the distinct solves from its summary."""
    with tempfile.TemporaryDirectory(prefix="hsttune-bench-") as tmp:
        out = _child([sys.executable, "-m", "hsttune.show.cli", "pareto", spec_path, "--out",
                      os.path.join(tmp, "out"), "--quiet"], timeout_s=1200.0,
                     default_workers=True)
    out["stderr"] = out["stderr"][-300:]
    m = re.search(r"\(([\d.]+) s in all, (\d+) distinct solves\)", out.pop("stdout"))
    out["sweeps_s"], out["solves"] = (float(m.group(1)), int(m.group(2))) if m else (None, None)
    return out


@guarded
def import_job(what: str) -> dict:
    """A fresh interpreter: ``pass`` (start-up) or ``import hsttune.solve.tuner``."""
    code = "pass" if what == "python" else f"import {what}"
    r = _child([sys.executable, "-c", code])
    r.pop("stderr"), r.pop("stdout")
    return r


@guarded
def importtime_job() -> dict:
    """``python -X importtime`` of what ``hsttune tune`` imports: the total, and
    the self time of every module summed by top-level package (seconds)."""
    mods = "hsttune.show.cli, hsttune.spec.specfile, hsttune.solve.tuner, hsttune.show.tunereport"
    r = _child([sys.executable, "-X", "importtime", "-c", f"import {mods}"], keep=10**7)
    by_pkg: dict[str, float] = {}
    for line in r["stderr"].splitlines():
        m = re.match(r"import time:\s+(\d+) \|\s+(\d+) \|( *)(\S+)", line)
        if m:
            pkg = m.group(4).split(".")[0]
            pkg = pkg if pkg in IMPORT_PACKAGES else "other"
            by_pkg[pkg] = by_pkg.get(pkg, 0.0) + int(m.group(1)) * 1e-6
    return {"wall_s": r["wall_s"], "total_s": float(sum(by_pkg.values())),
            "packages_s": dict(sorted(by_pkg.items(), key=lambda kv: -kv[1]))}


IMPORT_PACKAGES = ("hsttune", "casadi", "numpy", "scipy", "control", "matplotlib", "PIL")


# --------------------------------------------------------------------------
# 2. random starts
# --------------------------------------------------------------------------

@guarded
def random_start_job(spec_path: str, index: int, draw: dict, continuation: bool = True) -> dict:
    """``tune(spec, starts=1, init=draw)``; NLPs shared across this worker's
    calls, so the time is the start's own (solves, refinement, continuation,
    validation).  ``continuation=False``: the same with
    ``[solver] continuation = false`` (direct solve and refinement only)."""
    from hsttune.solve.tuner import tune

    spec = spec_of(spec_path)
    if not continuation:
        key = (spec_path, "nocontinuation")
        if key not in _SPECS:
            _SPECS[key] = dataclasses.replace(
                spec, solver=dataclasses.replace(spec.solver, continuation=False))
        spec = _SPECS[key]
    with Clock() as c, quiet_numerics(), shared_nlp_cache():
        r = tune(spec, starts=1, init=draw)
    s = r.starts[0]
    return {"index": index, "validated": bool(r.success), "status": s.status,
            "iterations": s.iterations, "rounds": s.rounds,
            "objective_db": float(r.validation.objective_db) if r.success else None,
            "wall_s": c.wall, "cpu_s": c.cpu, "build_s": r.timings["build_s"],
            "solve_s": r.timings["solve_s"], "validate_s": r.timings["validate_s"],
            "fault": s.fault}


# --------------------------------------------------------------------------
# 3. baselines: one solve on the tuner's base grid, same start, same judge
# --------------------------------------------------------------------------

METHODS = {  # the tuner's own graph type for all three
    "ipopt": {"opts": {}},
    "ipopt-lbfgs": {"opts": {"ipopt.hessian_approximation": "limited-memory"}},
    "slsqp": {"opts": {}},
    # the tuner's own solve (session.solve_nlp): the SQP (qpOASES, L-BFGS) first, Ipopt
    # cold when it does not converge
    "tuner": {"opts": {}},
}


def _built(spec_path: str, method: str):
    key = (spec_path, method)
    if key not in _BUILT:
        m = METHODS[method]
        spec = spec_of(spec_path)
        if method == "tuner":  # the tuner's Problem: the SQP and both Ipopts on first use
            from hsttune.solve.session import Problem, ipopt_options

            with Clock() as c:
                problem = Problem(spec, ipopt_options(spec))
                b = problem.get()
                b.sqp.ready()
                b.cold.ready()
            _BUILT[key] = (b, c.wall)
        elif method == "slsqp":  # needs only g(x, p) and f: no nlpsol (no derivatives)
            from hsttune.solve.transcription import Transcription, nlp_grid_hz

            with Clock() as c:
                tr = Transcription(spec, nlp_grid_hz(spec))
                gfun = tr.constraint_function()
            _BUILT[key] = (V.Built(tr, None, gfun, default_graph(), c.wall, 0.0), c.wall)
        else:
            b = V.build(spec, opts=m["opts"])
            _BUILT[key] = (b, b.t_build)
        return _BUILT[key], True
    return _BUILT[key], False


@guarded
def baseline_job(spec_path: str, index: int, draw: dict | None, method: str) -> dict:
    spec = spec_of(spec_path)
    (b, t_build), fresh = _built(spec_path, method)
    if method == "tuner":
        from hsttune.solve.session import solve_nlp

        values = {q.name: q.init for q in spec.params}
        values.update(draw or {})
        times = {"solve": 0.0}
        _, p = V.start(b, values)  # the tuner's parameter vector, as the other methods'
        with Clock() as c, quiet_numerics():
            try:
                o = solve_nlp(b, values, p, None, times)
                x, status, its = b.tr.encode(o.values), f"{o.solver}: {o.status}", o.iterations
            except (RuntimeError, FloatingPointError) as e:
                x, status, its = np.full(len(b.tr.lbx), np.nan), f"fault: {e}", 0
        out = {"x": np.concatenate([x, np.zeros(len(b.tr.lbx) - len(x))]), "status": status,
               "iterations": its, "wall_s": c.wall, "cpu_s": c.cpu}
        out.update(V.judge(spec, b.tr, out.pop("x")))
        out.update({"index": index, "method": method, "build_s": t_build if fresh else None})
        return out
    x0, p = V.start(b, draw or {})
    if method == "slsqp":
        out = V.slsqp(b, x0, p, spec.solver.max_iter)
    else:
        out = V.solve(b, x0, p)
    out.update(V.judge(spec, b.tr, out.pop("x")))
    out.pop("lam", None)
    out.update({"index": index, "method": method, "build_s": t_build if fresh else None})
    return out


# --------------------------------------------------------------------------
# 4. Pareto sweep
# --------------------------------------------------------------------------

def _rolloff_sweep(spec, n_points: int):
    from hsttune.solve import sweeps as pareto
    from hsttune.spec import sweeps as schema

    ps = schema.parse_pareto(spec)
    sw = next(s for s in ps.sweeps if s.bound == "rolloff.min_db")
    lo, hi = min(sw.values), max(sw.values)
    return pareto, ps, dataclasses.replace(sw, values=tuple(np.linspace(lo, hi, n_points)))


@guarded
def pareto_job(spec_path: str, mode: str, n_points: int) -> dict:
    """``module``: hsttune.solve.sweeps.solve_sweep as is (warm, fallback, repair);
    ``cold``: tune(point, starts=1) from the spec's initial values;
    ``warm``: a chain tune(point, starts=1, init=previous validated values,
    warm=its Ipopt primal-dual point), the module's warm step without its
    fallback and repair (section "warm" compares with values alone)."""
    from hsttune.solve.tuner import tune
    from hsttune.spec import sweeps as pareto_schema

    spec = spec_of(spec_path)
    pareto, ps, sw = _rolloff_sweep(spec, n_points)
    pts = []
    fresh_nlp_cache()  # as `hsttune pareto` starts: no NLP built yet
    with Clock() as c, quiet_numerics():
        if mode == "module":
            builds = []
            real_tune = pareto.tune

            def recorded(*a, **kw):  # every tune of the sweep: its NLP build seconds
                r = real_tune(*a, **kw)
                builds.append(r.timings.get("build_s", 0.0))
                return r

            pareto.tune = recorded
            try:
                sols = pareto.solve_sweep(spec, sw, ps.fallback_starts, {})
            finally:
                pareto.tune = real_tune
            pts = [{"value": s.value, "validated": s.ok, "how": s.how, "wall_s": s.time_s,
                    "objective_db": s.objective if s.ok else None} for s in sols]
        else:
            prev, prev_warm = None, None
            for v in sw.values:
                pspec = pareto_schema.point_spec(spec, sw, v)
                init = prev if mode.startswith("warm") else None
                with Clock() as cp:
                    r = tune(pspec, starts=1, init=init, warm=prev_warm)
                if r.success:
                    prev = {p.name: r.values[p.name] for p in spec.free}
                    prev_warm = r.warm
                pts.append({"value": float(v), "validated": bool(r.success), "wall_s": cp.wall,
                            "build_s": r.timings["build_s"], "solve_s": r.timings["solve_s"],
                            "iterations": r.stats["iterations"],
                            "objective_db": float(r.validation.objective_db) if r.success
                            else None})
    out = {"mode": mode, "n_points": n_points, "wall_s": c.wall, "cpu_s": c.cpu, "points": pts,
           "values": list(map(float, sw.values))}
    if mode == "module":
        out.update(build_s=float(sum(builds)), tunes=len(builds))
    return out


# --------------------------------------------------------------------------
# 5. cost against grid size and plant size
# --------------------------------------------------------------------------

def _grid_scaled(spec, k: float):
    g = dataclasses.replace(spec.grid, n_log=round(spec.grid.n_log * k),
                            n_per_mode=max(3, round(spec.grid.n_per_mode * k)))
    return dataclasses.replace(spec, grid=g)


def _fixed_budget(spec, f_hz, graph: str, max_iter: int, x_from=None) -> dict:
    b = V.build(spec, f_hz, graph=graph, opts={"ipopt.max_iter": max_iter})
    x0, p = V.start(b, {})
    s = V.solve(b, x0, p)
    return {"grid_points": len(b.tr.f_hz), "rows": int(b.tr.g.numel()), "graph": graph,
            "transcription_s": b.t_transcription, "nlpsol_s": b.t_nlpsol,
            "solve_s": s["wall_s"], "iterations": s["iterations"], "fevals_s": s["fevals_s"],
            "total_s": b.t_build + s["wall_s"]}


@guarded
def grid_scaling_job(spec_path: str, k: float, graph: str, max_iter: int) -> dict:
    """NLP build + ``max_iter`` Ipopt iterations on the spec's grid scaled by ``k``
    (n_log and n_per_mode both times k)."""
    from hsttune.solve.transcription import nlp_grid_hz

    spec = _grid_scaled(spec_of(spec_path), k)
    out = _fixed_budget(spec, nlp_grid_hz(spec), graph, max_iter)
    out["k"] = k
    return out


@guarded
def plant_scaling_job(spec_path: str, n_modes: int, graph: str, max_iter: int,
                      grid: str) -> dict:
    """Synthetic plant with ``n_modes`` modes in the NLP; ``grid`` = "own" (the
    plant's clustered grid) or "fixed" (the HST grid, plant response changed)."""
    from hsttune.solve.transcription import nlp_grid_hz

    spec = spec_of(spec_path)
    f_fixed = nlp_grid_hz(spec)
    spec = V.with_plant(spec, V.synthetic_plant(n_modes))
    f = nlp_grid_hz(spec) if grid == "own" else f_fixed
    out = _fixed_budget(spec, f, graph, max_iter)
    out.update({"n_modes": n_modes, "grid": grid})
    return out


def scenario_problem(spec_path: str, n_models: int, max_iter: int, start: str = "spec"):
    """The robust spec's Problem with ``n_models`` scenario slots, every one filled (the
    set's corners, then members drawn with seed 7) at the start values, in a fresh NLP
    cache, its SQP stopped at ``max_iter`` iterations; and those start values.

    ``start`` ``"spec"``: the spec's initial values, all models there from the first
    iteration (there the SQP can leave the region the tuner works in: measured at
    1987536, at 8 models its 15th iterate had rows not finite, at 16 its QP was
    infeasible; bench/qp_screen_measure.py shows both).
    ``"design"``: the committed design (results/<spec>/design.json), where the tuner's
    large-set solves are: its rounds add models and resume near a design."""
    from hsttune.solve import session

    spec = spec_of(spec_path)
    unc = spec.uncertainty
    spec = dataclasses.replace(
        spec, uncertainty=dataclasses.replace(unc, search=dataclasses.replace(
            unc.search, max_scenarios=n_models)),
        solver=dataclasses.replace(spec.solver, sqp_max_iter=max_iter))
    fresh_nlp_cache()
    prob = session.Problem(spec, session.ipopt_options(spec))
    values = {q.name: q.init for q in prob.spec.params}
    if start == "design":
        got = json.loads((ROOT / "results" / Path(spec_path).stem / "design.json")
                         .read_text())["parameters"]
        values.update({k: float(v) for k, v in got.items() if k in values})
    extra = [session.scenario_model(prob.spec, prob.uset, m, values)
             for m in prob.uset.sample(max(0, n_models - len(prob.scenarios)), 7)]
    prob.scenarios[:] = (prob.scenarios + extra)[:n_models]
    return prob, values


def scenario_params(prob, tr, values: dict):
    """The NLP's parameters at ``values``: guard bias and the scenario slots filled."""
    from hsttune.solve import session, tuner

    return tuner.with_scenarios(prob, tr, tr.param_values(session.guard_bias(tr, values)),
                                values)


@guarded
def scenario_scaling_job(spec_path: str, n_models: int, max_iter: int,
                         start: str = "spec") -> dict:
    """:func:`scenario_problem`'s NLP, built as the tuner builds it (hsttune.solve.session:
    Problem, its transcription and SQP instance), then ``max_iter`` SQP iterations from
    ``start``: the cost of the NLP against the number of scenario models.
    ``rows_not_finite``: the rows not finite at the last iterate."""
    from hsttune.solve import session

    with quiet_numerics():
        prob, values = scenario_problem(spec_path, n_models, max_iter, start)
        with Clock() as c1:
            b = prob.get()
        with Clock() as c2:
            b.sqp.ready()
        tr = b.tr
        p = scenario_params(prob, tr, values)
        bounds = {"p": p, "lbx": tr.lbx, "ubx": tr.ubx, "lbg": 0.0, "ubg": np.inf}
        x0 = session.start_point(tr, b.gfun, values, p)
        with Clock() as c3:
            sol = session.silenced(b.sqp, x0=x0, **bounds)
        st = b.sqp.stats()
        it = int(st["iter_count"])
        g_end = np.asarray(b.gfun(sol["x"], p)).ravel()
    return {"n_models": n_models, "start": start, "status": st.get("return_status"),
            "rows_not_finite": int((~np.isfinite(g_end)).sum()),  # at the last iterate
            "rows": int(tr.g.numel()), "grid_points": len(tr.f_hz),
            "transcription_s": c1.wall, "sqp_build_s": c2.wall, "solve_s": c3.wall,
            "iterations": it, "per_iteration_s": c3.wall / max(it, 1),
            "qp_s": float(st.get("t_wall_QP", np.nan)),
            "jacobian_s": float(st.get("t_wall_nlp_jac_fg", np.nan)),
            "total_s": c1.wall + c2.wall + c3.wall}


# --------------------------------------------------------------------------
# 6. speed options
# --------------------------------------------------------------------------

@guarded
def graph_job(spec_path: str, graph: str, expand: bool, solves: int, draws: list) -> dict:
    """Build (transcription, nlpsol) and solve from the spec's start and ``draws``:
    SX, MX, MX with ``expand`` (MX graph, SX evaluation)."""
    spec = spec_of(spec_path)
    b = V.build(spec, graph=graph, opts={"expand": True} if expand else {})
    runs = []
    for j, d in enumerate([{}] + list(draws)):
        x0, p = V.start(b, d)
        reps = [V.solve(b, x0, p) for _ in range(solves if j == 0 else 1)]
        s = reps[0]
        runs.append({"start": j, "status": s["status"], "iterations": s["iterations"],
                     "f": s["f"], "wall_s": [r["wall_s"] for r in reps],
                     "fevals_s": [r["fevals_s"] for r in reps]})
    return {"graph": graph + (" + expand" if expand else ""), "transcription_s": b.t_transcription,
            "nlpsol_s": b.t_nlpsol, "runs": runs}


@guarded
def codegen_job(spec_path: str, graph: str, flags: str, solves: int, timeout_s: float) -> dict:
    """Generated C of the whole NLP (f, g, Jacobian, Hessian), compiled by gcc."""
    spec = spec_of(spec_path)
    b = V.build(spec, graph=graph)
    with tempfile.TemporaryDirectory(prefix="hsttune-cg-") as tmp:
        cg = V.compiled_solver(b, tmp, flags, timeout_s)
        solver = cg.pop("solver")
        x0, p = V.start(b, {})
        ref = V.solve(b, x0, p)
        reps = [V.solve(b, x0, p, solver=solver) for _ in range(solves)] if solver else []
    return {"graph": graph, **cg, "build_s": b.t_build,
            "interpreted": {"wall_s": ref["wall_s"], "fevals_s": ref["fevals_s"],
                            "iterations": ref["iterations"]},
            "compiled": {"wall_s": [r["wall_s"] for r in reps],
                         "fevals_s": [r["fevals_s"] for r in reps],
                         "iterations": reps[0]["iterations"] if reps else None,
                         "f_diff": abs(reps[0]["f"] - ref["f"]) if reps else None}}


WARM_OPTS = {"ipopt.warm_start_init_point": "yes", "ipopt.warm_start_bound_push": 1e-9,
             "ipopt.warm_start_slack_bound_push": 1e-9, "ipopt.warm_start_mult_bound_push": 1e-9,
             "ipopt.mu_init": 1e-4}


@guarded
def warm_job(spec_path: str, n_points: int) -> dict:
    """Neighbouring Pareto points (rolloff.min_db): solve point i from point
    i-1's design as the tuner does (x only; t and soft slacks reset), from
    its full x, and from its full x with multipliers and Ipopt's
    warm_start_init_point (MX graphs: same iterates, cheap builds)."""
    spec = spec_of(spec_path)
    pareto, _, sw = _rolloff_sweep(spec, n_points)
    from hsttune.spec import sweeps as schema

    rows, prev = [], None
    for v in sw.values:
        pspec = schema.point_spec(spec, sw, v)
        b = V.build(pspec, graph="MX")
        bw = V.build(pspec, graph="MX", opts=WARM_OPTS)
        if prev is None:
            x0, p = V.start(b, {})
            s = V.solve(b, x0, p)
            row = {"value": float(v), "cold": s}
        else:
            x0, p = V.start(b, b.tr.decode(prev["x"]))
            row = {"value": float(v), "x_only": V.solve(b, x0, p),
                   "full_x": V.solve(b, prev["x"], p),
                   "x_and_multipliers": V.solve(bw, prev["x"], p, lam=prev["lam"])}
            s = row["x_only"]
        for k in list(row):
            if isinstance(row[k], dict):
                r = row[k]
                row[k] = {"iterations": r["iterations"], "wall_s": r["wall_s"],
                          "status": r["status"], "f": r["f"]}
        rows.append(row)
        prev = s
    return {"points": rows}


SCALING_VARIANTS = {
    "default (gradient-based)": {},
    "nlp_scaling_method none": {"ipopt.nlp_scaling_method": "none"},
    "nlp_scaling_max_gradient 10": {"ipopt.nlp_scaling_max_gradient": 10.0},
    "mu_strategy adaptive": {"ipopt.mu_strategy": "adaptive"},
}


@guarded
def scaling_job(spec_path: str, variant: str, draws: list) -> dict:
    """Ipopt scaling options, or the free x normalized to [0, 1] over their
    bounds, from the spec's start and ``draws``: iterations, time, objective."""
    spec = spec_of(spec_path)
    b = V.build(spec, graph="MX", opts=SCALING_VARIANTS.get(variant, {}))
    norm = _normalized(b) if variant == "x normalized to bounds" else None
    runs = []
    for d in [{}] + list(draws):
        x0, p = V.start(b, d)
        if norm is None:
            s = V.solve(b, x0, p)
        else:
            solver, scale, off = norm
            s = V.solve(b, (x0 - off) / scale, p, solver=solver,
                        bounds=((b.tr.lbx - off) / scale, (b.tr.ubx - off) / scale))
            s["x"] = off + scale * s["x"]
        j = V.judge(spec, b.tr, s["x"])
        runs.append({"iterations": s["iterations"], "wall_s": s["wall_s"], "status": s["status"],
                     "validated": j["validated"], "objective_db": j["objective_db"]})
    return {"variant": variant, "runs": runs}


def _normalized(b):
    """An nlpsol in z with x = off + scale * z (free parameters to [0, 1])."""
    import casadi as ca

    from hsttune.solve import session

    tr = b.tr
    nfree = len(tr.spec.free)
    scale, off = np.ones(len(tr.lbx)), np.zeros(len(tr.lbx))
    scale[:nfree] = tr.ubx[:nfree] - tr.lbx[:nfree]
    off[:nfree] = tr.lbx[:nfree]
    z = ca.MX.sym("z", len(tr.lbx))
    f, g = ca.Function("fg", [tr.x, tr.p], [tr.f, tr.g])(off + scale * z, tr.p)
    solver = ca.nlpsol("scaled", "ipopt", {"x": z, "p": tr.p, "f": f, "g": g},
                       session.ipopt_options(tr.spec))
    return solver, scale, off


@contextlib.contextmanager
def workers(n: int):
    """``HSTTUNE_WORKERS=n`` inside (a lane's own judge runs with 1: ``warm_up``)."""
    old = os.environ.get("HSTTUNE_WORKERS")
    os.environ["HSTTUNE_WORKERS"] = str(n)
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("HSTTUNE_WORKERS", None)
        else:
            os.environ["HSTTUNE_WORKERS"] = old


# --------------------------------------------------------------------------
# 8. the robust judge's check, sequential against forked workers (run alone)
# --------------------------------------------------------------------------

@guarded
def robust_check_job(n_workers: int) -> dict:
    """The judge's whole robust check (corners, coalesced members, 500 random models;
    torque simulated; every member again as flown) of the committed largest point of
    results/robust/pareto, over that point's set, with ``HSTTUNE_WORKERS=n_workers``."""
    import json

    from hsttune.judge.robust import robust_check
    from hsttune.model.designio import controller_from_zpk_json
    from hsttune.model.discrete import Realization
    from hsttune.spec.specfile import load_spec
    from hsttune.spec.sweeps import parse_pareto, point_spec

    spec = load_spec(ROOT / "specs" / "robust.toml")
    sw = parse_pareto(spec).sweeps[0]
    d = json.loads((ROOT / "results" / "robust" / "pareto" / "uncertainty-size.json").read_text())
    p = d["points"][-1]
    pspec = point_spec(spec, sw, p["pareto"]["value"])
    uset = pspec.uncertainty.build(pspec.plant)
    ctl = controller_from_zpk_json(p["controller"]["zpk"])
    real = Realization.from_json(p["controller"]["discrete"])
    with workers(n_workers), Clock() as c, quiet_numerics():
        rv = robust_check(pspec, ctl, uset, simulate=True, realization=real)
    return {"workers": n_workers, "wall_s": c.wall, "cpu_s": c.cpu, "scale": p["pareto"]["value"],
            "checked": rv.n_checked, "met": rv.n_samples_ok, "flown_met": rv.flown.n_samples_ok,
            "ok": rv.ok, "worst_slack": {k: float(v) for k, v in rv.worst_slack.items()}}


# --------------------------------------------------------------------------
# 9. the full-set robust tune (run alone: its search and checks use the workers)
# --------------------------------------------------------------------------

@guarded
def robust_tune_job() -> dict:
    """``tune(specs/robust.toml)`` as ``make tune SPEC=robust`` runs it, in process, with
    the default workers (the usable CPUs, at most 4); its own phase timings and the
    judge's verdict."""
    from hsttune.solve.tuner import tune
    from hsttune.spec.specfile import load_spec

    spec = load_spec(ROOT / "specs" / "robust.toml")
    with workers(min(os.cpu_count() or 1, 4)), Clock() as c, quiet_numerics():
        r = tune(spec)
    rv = r.robust
    return {"wall_s": c.wall, "cpu_s": c.cpu, "ok": bool(r.success),
            "timings": {k: float(v) for k, v in r.timings.items()},
            "checked": rv.n_checked if rv else 0, "met": rv.n_samples_ok if rv else 0,
            "flown_met": rv.flown.n_samples_ok if rv and rv.flown else 0,
            "samples": rv.n_samples if rv else 0}

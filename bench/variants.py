"""One NLP, several ways: the tuner's NLP built as SX or MX, solved by Ipopt
(exact or limited-memory Hessian, warm or cold, compiled or not) or by
scipy's SLSQP with finite differences, and judged by ``hsttune.judge.validate``.

Every variant uses the tuner's own pieces (``Transcription``,
``session.ipopt_options``, ``session.start_point``, ``session.guard_bias``), so the
constraints, grid and start point are the tuner's.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import subprocess
from dataclasses import dataclass

import casadi as ca
import numpy as np
from util import Clock, default_graph, graph_transcription, quiet_numerics

from hsttune.solve import session
from hsttune.solve.transcription import Transcription, nlp_grid_hz
from hsttune.model.plant import TABLE1, Plant
from hsttune.judge.validate import validate


@dataclass
class Built:
    tr: Transcription
    solver: ca.Function
    gfun: ca.Function
    graph: str
    t_transcription: float
    t_nlpsol: float

    @property
    def t_build(self) -> float:
        return self.t_transcription + self.t_nlpsol


def build(spec, f_hz=None, graph: str | None = None, opts: dict | None = None) -> Built:
    """Transcription on ``f_hz`` (default the spec's NLP grid) plus ``nlpsol``;
    ``graph`` "SX" or "MX" (default: the tuner's own)."""
    f_hz = nlp_grid_hz(spec) if f_hz is None else f_hz
    graph = graph or default_graph()
    with Clock() as c1, graph_transcription(graph):
        tr = Transcription(spec, f_hz)
    o = session.ipopt_options(spec)
    o.update(opts or {})
    with Clock() as c2:
        solver = ca.nlpsol("bench", "ipopt", {"x": tr.x, "p": tr.p, "f": tr.f, "g": tr.g}, o)
    return Built(tr, solver, tr.constraint_function(), graph, c1.wall, c2.wall)


def start(b: Built, values: dict[str, float]) -> tuple[np.ndarray, np.ndarray]:
    """The tuner's scaled start point and parameter vector for ``values``."""
    full = {p.name: p.init for p in b.tr.spec.params}
    full.update(values)
    with quiet_numerics():
        p = b.tr.param_values(session.guard_bias(b.tr, full), {})
    return session.start_point(b.tr, b.gfun, full, p), p


def solve(b: Built, x0: np.ndarray, p: np.ndarray, solver: ca.Function | None = None,
          lam: tuple | None = None, bounds: tuple | None = None) -> dict:
    """One Ipopt solve; ``lam`` = (lam_g, lam_x) passes multipliers (warm start);
    ``solver``/``bounds`` replace the built solver and the x bounds."""
    s = solver or b.solver
    lbx, ubx = bounds or (b.tr.lbx, b.tr.ubx)
    kw = {"x0": x0, "p": p, "lbx": lbx, "ubx": ubx, "lbg": 0.0, "ubg": np.inf}
    if lam is not None:
        kw["lam_g0"], kw["lam_x0"] = lam
    with Clock() as c:
        sol = s(**kw)
    st = s.stats()
    fe = sum(v for k, v in st.items() if k.startswith("t_wall_nlp"))
    return {"x": np.asarray(sol["x"]).ravel(), "lam": (np.asarray(sol["lam_g"]).ravel(),
                                                       np.asarray(sol["lam_x"]).ravel()),
            "status": st["return_status"], "iterations": int(st["iter_count"]),
            "wall_s": c.wall, "cpu_s": c.cpu, "fevals_s": float(fe), "f": float(sol["f"])}


def judge(spec, tr: Transcription, x: np.ndarray) -> dict:
    """The tuner's judge on the decoded design: validated?, objective (dB)."""
    if not np.all(np.isfinite(x)):
        return {"validated": False, "objective_db": None, "validate_s": 0.0}
    with Clock() as c, quiet_numerics():
        try:
            v = validate(spec, spec.controller(tr.decode(x)))
            ok, obj = bool(v.ok), float(v.objective_db)
        except (ValueError, FloatingPointError, np.linalg.LinAlgError):
            ok, obj = False, None
    return {"validated": ok, "objective_db": obj if ok else None, "validate_s": c.wall}


def slsqp(b: Built, x0: np.ndarray, p: np.ndarray, maxiter: int) -> dict:
    """scipy SLSQP as a scipy user would write it: objective and constraints as
    numeric callbacks (the NLP's own ``f`` and ``g``), gradients by finite
    differences (scipy's default ``jac=None``), the NLP's bounds."""
    from scipy.optimize import minimize

    ffun = ca.Function("f", [b.tr.x, b.tr.p], [b.tr.f])
    gfun = b.gfun
    count = {"g": 0}

    def fun(x):
        return float(ffun(x, p))

    def cons(x):
        count["g"] += 1
        return np.asarray(gfun(x, p)).ravel()

    with Clock() as c, quiet_numerics():
        r = minimize(fun, x0, method="SLSQP", bounds=list(zip(b.tr.lbx, b.tr.ubx)),
                     constraints=[{"type": "ineq", "fun": cons}],
                     options={"maxiter": maxiter})
    return {"x": np.asarray(r.x), "status": str(r.message), "iterations": int(r.nit),
            "wall_s": c.wall, "cpu_s": c.cpu, "g_evals": count["g"], "f": float(r.fun)}


def compiled_solver(b: Built, workdir: str, flags: str = "-O1", timeout_s: float = 120.0,
                    opts: dict | None = None) -> dict:
    """Code generation: ``generate_dependencies`` -> gcc -> ``nlpsol`` from the .so.

    Returns the solver (None if gcc failed or timed out) and the generate and
    compile times, measured apart from the solve.
    """
    os.makedirs(workdir, exist_ok=True)
    name = f"nlp_{b.graph}_{flags.strip('-')}"
    c_file, so_file = os.path.join(workdir, name + ".c"), os.path.join(workdir, name + ".so")
    with Clock() as cg:
        cwd = os.getcwd()
        os.chdir(workdir)
        try:
            b.solver.generate_dependencies(name + ".c")
        finally:
            os.chdir(cwd)
    out = {"generate_s": cg.wall, "c_bytes": os.path.getsize(c_file), "flags": flags}
    with Clock() as cc:
        try:
            subprocess.run(["gcc", "-fPIC", "-shared", flags, c_file, "-o", so_file],
                           check=True, timeout=timeout_s, capture_output=True)
            ok = True
        except (subprocess.SubprocessError, OSError) as e:
            ok, out["error"] = False, type(e).__name__
    out["compile_s"] = cc.wall
    if ok:
        o = session.ipopt_options(b.tr.spec)
        o.update(opts or {})
        out["solver"] = ca.nlpsol("bench_compiled", "ipopt", so_file, o)
    else:
        out["solver"] = None
    with contextlib.suppress(OSError):
        os.remove(c_file)
    return out


# --------------------------------------------------------------------------
# synthetic flexible plants (cost against plant size)
# --------------------------------------------------------------------------

def synthetic_plant(n_modes: int) -> Plant:
    """``n_modes`` lightly damped modes: Table 1 repeated with each copy shifted
    up by 1.3 % and the modal gains divided by the number of copies, so the
    total modal gain (and the loop's character) stays that of the HST."""
    copies = int(np.ceil(n_modes / len(TABLE1)))
    f, k = [], []
    for c in range(copies):
        for fm, km, _ in TABLE1:
            f.append(fm * (1.0 + 0.013 * c))
            k.append(km / copies)
    return Plant(tuple(f[:n_modes]), tuple(k[:n_modes]))


def with_plant(spec, plant: Plant):
    """``spec`` on ``plant`` instead of the HST: the NLP's grid and plant response, the
    guard bias and the reference loops all follow ``spec.plant`` (this is for timing the
    NLP build and its solves)."""
    return dataclasses.replace(spec, plant=plant)

"""What a working set of rows would buy the robust NLP's QPs (a lead, not used by the tuner).

CasADi's ``sqpmethod`` hands qpOASES every row of the NLP, and qpOASES works on every row
whatever its bounds (rows far from active given ``lbg = -inf`` cost as much: README,
sixteenth session).  This measures the alternative an SQP of our own could use: solve the
QP on the rows nearest to active only, add the rows its step violates in the
linearization, and repeat until it violates none; the step is then the full QP's.

For ``specs/robust.toml``'s NLP with n scenario models (as ``bench/measure.py:
scenario_scaling_job`` builds it), at two points: the tuner's start point from the spec's
initial values, and the point 15 SQP iterations later (rows not finite at a point are
left out of its QPs).  The QP is the SQP's first one at
each point (identity Hessian; the constraints linearized there), solved cold by CasADi's
qpOASES conic, median of 5 solves per working set.

    PYTHONPATH=. .venv/bin/python bench/qp_screen_measure.py [n_models ...]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

import hsttune  # noqa: F401 (before casadi)
import casadi as ca
import measure  # bench/ (this script's folder, first on sys.path)
from hsttune.solve import session
from hsttune.solve.solveropts import silenced

ROOT = Path(__file__).resolve().parents[1]
FRACTIONS = (0.02, 0.05, 0.10)  # of the rows, the nearest to active: the first working set


def problem(n_models: int):
    """The robust NLP with ``n_models`` scenario slots, all filled, as the bench's scenario
    section builds it (``measure.scenario_problem``); its parameters, the start point, and
    the point after 15 SQP iterations."""
    prob, values = measure.scenario_problem(str(ROOT / "specs" / "robust.toml"), n_models, 15)
    b = prob.get()
    tr = b.tr
    p = measure.scenario_params(prob, tr, values)
    x0 = np.asarray(session.start_point(tr, b.gfun, values, p)).ravel()
    sol = silenced(b.sqp, x0=x0, p=p, lbx=tr.lbx, ubx=tr.ubx, lbg=0.0, ubg=np.inf)
    return b, tr, p, {"start": x0, "after 15 SQP iterations": np.asarray(sol["x"]).ravel()}


def qp_data(b, tr, p, x: np.ndarray):
    """The QP at ``x``: gradient, constraint values, their Jacobian, step bounds."""
    xs, ps = ca.MX.sym("x", tr.x.numel()), ca.MX.sym("p", tr.p.numel())
    f, g = b.nlp(xs, ps)
    fun = ca.Function("qp_data", [xs, ps], [ca.gradient(f, xs), g, ca.jacobian(g, xs)])
    gf, g0, a = (np.asarray(ca.DM(v)) for v in fun(x, p))
    g0, a = g0.ravel(), np.asarray(a)
    finite = np.isfinite(g0) & np.isfinite(a).all(axis=1)  # a row not finite here: left out
    return gf.ravel(), g0[finite], a[finite], tr.lbx - x, tr.ubx - x, int((~finite).sum())


def solve(data, rows: np.ndarray, reps: int = 5) -> tuple[np.ndarray, float, bool]:
    """The QP on ``rows`` only: its step, the median seconds of ``reps`` cold solves, and
    whether qpOASES reported success."""
    gf, g0, a, lbd, ubd, _ = data
    n, k = len(gf), len(rows)
    qp = ca.conic("q", "qpoases", {"h": ca.Sparsity.dense(n, n), "a": ca.Sparsity.dense(k, n)},
                  {"printLevel": "none", "error_on_fail": False})
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        r = silenced(qp, h=np.eye(n), g=gf, a=a[rows], lba=-g0[rows], uba=np.inf,
                     lbx=lbd, ubx=ubd)
        ts.append(time.perf_counter() - t0)
    return np.asarray(r["x"]).ravel(), float(np.median(ts)), bool(qp.stats()["success"])


def screened(data, frac: float, tol: float = 1e-8) -> dict:
    """The working-set loop from the ``frac`` of rows nearest to active."""
    g0, a = data[1], data[2]
    rows = np.sort(np.argsort(g0)[:max(1, int(frac * len(g0)))])
    total, rounds = 0.0, 0
    while True:
        d, t, ok = solve(data, rows)
        total, rounds = total + t, rounds + 1
        bad = np.setdiff1d(np.nonzero(g0 + a @ d < -tol)[0], rows)
        if not len(bad) or rounds >= 20:
            return {"rounds": rounds, "rows": len(rows), "s": total, "step": d, "ok": ok}
        rows = np.union1d(rows, bad)


def main(models: list[int]) -> None:
    print("| models | rows (not finite there, left out) | point | all rows | "
          + " | ".join(f"from {100 * f:.0f} %: rounds, rows, time" for f in FRACTIONS)
          + " | step difference |")
    print("|---" * (5 + len(FRACTIONS)) + "|")
    for n in models:
        b, tr, p, points = problem(n)
        for name, x in points.items():
            data = qp_data(b, tr, p, x)
            d_all, t_all, ok_all = solve(data, np.arange(len(data[1])))
            cells, diff = [], 0.0
            for f in FRACTIONS:
                s = screened(data, f)
                cells.append(f"{s['rounds']}, {s['rows']}, {1e3 * s['s']:.1f} ms"
                             + ("" if s["ok"] else " (not solved)"))
                diff = max(diff, float(np.abs(s["step"] - d_all).max()))
            print(f"| {n} | {len(data[1])} ({data[5]}) | {name} | {1e3 * t_all:.1f} ms"
                  + ("" if ok_all else " (not solved)") + " | "
                  + " | ".join(cells) + f" | {diff:.1e} |", flush=True)


if __name__ == "__main__":
    main([int(a) for a in sys.argv[1:]] or [1, 4, 8, 16])

"""Pareto fronts by the epsilon-constraint method: warm-started sweeps of ``tune``.

A sweep of the spec's ``[pareto]`` section sets one requirement bound (e.g.
``rolloff.min_db``) to each of a list of values and, at each value, minimizes
the spec's objective (Ms for ``specs/classical.toml``) subject to it and to
every other requirement.  Points are solved outward from the value nearest
the spec's own bound; each starts from its solved neighbour (``tune(...,
starts=1, init=neighbour)``) and falls back to the spec's seeded multi-start
when that start is not validated.  A repair pass re-solves points that are
provably suboptimal (a looser bound with a worse objective than a tighter
one, whose design is feasible for it) or were dropped.

Only designs the independent analysis validates (what ``tune`` returns as a
success) become points; points are then filtered to the non-dominated set
in the plane of the sweep's two declared metrics ``x`` and ``y``.  The
time-domain figures of eq. (9) are not in the NLP: a sweep may drive them
through a frequency-domain bound and plot their validated values.

Layering: schema, dominance and point specs need no solver; ``tune`` (and
so casadi) is imported only when a sweep is solved.
"""

from __future__ import annotations

import csv
import dataclasses
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .analysis import Metrics
from .specs import REQ_FIELDS, Spec, SpecError, _Reader

# which way a bound tightens the problem (+1: larger is tighter, -1: smaller
# is tighter); a bound not listed moves a window (e.g. bandwidth.target_hz)
TIGHTER = {
    ("margins", "pm_deg"): 1, ("margins", "gm_db"): 1, ("rolloff", "min_db"): 1,
    ("attenuation", "min_db"): 1, ("attenuation", "rel_band"): 1,
    ("low_frequency_gain", "min_db"): 1, ("sensitivity", "max_db"): -1,
    ("torque", "max_nm"): -1, ("bandwidth", "tol_hz"): -1,
}
LABELS = {
    "ms_db": "Ms = max |S| (dB)",
    "mt_db": "Mt = max |T| (dB)",
    "settle_below_req_s": "time after which |error| < 0.007 arcsec (s)",
    "peak_pointing_arcsec": "peak pointing error, eq. (9) (arcsec)",
    "suppression_db": "10-16 Hz suppression of |L| (dB)",
    "bandwidth_hz": "gain crossover (Hz)",
    "phase_margin_deg": "phase margin (deg)",
    "gain_margin_db": "gain margin (dB)",
    "attenuation_worst_db": "worst attenuation vs original, ±2 % bands (dB)",
    "peak_torque_nm": "peak wheel torque, eq. (9) (N m)",
}
DERIVED = {"attenuation_worst_db"}
OBJ_TOL_DB = 0.01  # objective differences below this are ties (repair pass)
ON_FRONT_REL = 0.02  # a published design within 2 % of the front's span is "on" it


# --------------------------------------------------------------------------
# schema
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class Axis:
    """One objective of a front: a metric and which way is better."""

    metric: str
    better: str  # "lower" or "higher"

    @property
    def sign(self) -> float:
        """Multiplier that turns the metric into a quantity to minimize."""
        return 1.0 if self.better == "lower" else -1.0

    @property
    def label(self) -> str:
        return LABELS.get(self.metric, self.metric)


@dataclass(frozen=True)
class Sweep:
    """One declared sweep: ``requirement.field`` set to each of ``values``."""

    name: str
    title: str
    requirement: str
    field: str
    values: tuple[float, ...]
    x: Axis
    y: Axis
    objective: str  # the objective kind minimized at every point

    @property
    def bound(self) -> str:
        return f"{self.requirement}.{self.field}"


@dataclass(frozen=True)
class ParetoSpec:
    sweeps: tuple[Sweep, ...]
    fallback_starts: int


def metric_names() -> set[str]:
    """Scalar metrics a front axis may name."""
    num = {f.name for f in dataclasses.fields(Metrics) if f.type in ("float", float)}
    return num | DERIVED


def parse_pareto(spec: Spec) -> ParetoSpec:
    """Validate ``spec.pareto`` (raises :class:`SpecError`, one line)."""
    r = _Reader(spec.path)
    d = spec.pareto
    if not d:
        raise r.fail("pareto", "missing (expected a [pareto] table with [pareto.sweeps.NAME])")
    r.check_keys(d, {"sweeps", "fallback_starts"}, "pareto.")
    fb = r.num(d, "fallback_starts", "pareto.", spec.solver.starts, integer=True, lo=1, hi=1000)
    sweeps = r.table(d, "sweeps", "pareto.", required=True)
    if not sweeps:
        raise r.fail("pareto.sweeps", "empty (expected at least one [pareto.sweeps.NAME])")
    reqs = {q.name: q for q in spec.requirements}
    out = []
    for name, s in sweeps.items():
        w = f"pareto.sweeps.{name}"
        if not re.fullmatch(r"[a-z0-9][a-z0-9_-]*", name):
            raise r.fail(w, "is not a file-name-safe name (expected lower-case letters, digits, - _)")
        if not isinstance(s, dict):
            raise r.fail(w, f"is {s!r} (expected a table)")
        r.check_keys(s, {"title", "bound", "range", "points", "values", "x", "y", "objective"},
                     w + ".")
        req_name, fld = _bound(r, s, w, reqs)
        values = _values(r, s, w, reqs[req_name], fld)
        x, y = (_axis(r, s, k, w) for k in ("x", "y"))
        if x.metric == y.metric:
            raise r.fail(w + ".y", f"is the same metric as x ({x.metric}) (expected two objectives)")
        obj = r.string(s, "objective", w + ".", spec.objective.kind, ("min_ms", "min_wt", "none"))
        out.append(Sweep(name, r.string(s, "title", w + ".", name), req_name, fld, values, x, y,
                         obj))
    return ParetoSpec(tuple(out), fb)


def _bound(r: _Reader, s: dict, w: str, reqs: dict) -> tuple[str, str]:
    b = r.string(s, "bound", w + ".")
    req_name, _, fld = b.partition(".")
    if req_name not in reqs:
        raise r.fail(w + ".bound", f"{b!r} names no requirement of this spec "
                                   f"(expected REQUIREMENT.FIELD with one of {', '.join(reqs)})")
    numeric = [k for k, how in REQ_FIELDS[reqs[req_name].kind].items() if isinstance(how, dict)]
    if fld not in numeric:
        raise r.fail(w + ".bound", f"{b!r} is not a numeric field of {reqs[req_name].kind} "
                                   f"(expected one of {', '.join(req_name + '.' + k for k in numeric)})")
    return req_name, fld


def _values(r: _Reader, s: dict, w: str, req: Any, fld: str) -> tuple[float, ...]:
    if "values" in s:
        if "range" in s or "points" in s:
            raise r.fail(w + ".values", "excludes range/points (expected one form)")
        vals = r.numlist(s, "values", w + ".", positive=False)
    else:
        lo, hi = r.numlist(s, "range", w + ".", n=2, positive=False)
        if lo == hi:
            raise r.fail(w + ".range", f"[{lo:g}, {hi:g}] is a single value (expected two ends)")
        n = r.num(s, "points", w + ".", integer=True, lo=2, hi=1000)
        vals = tuple(float(v) for v in np.linspace(lo, hi, n))
    if len(set(vals)) != len(vals):
        raise r.fail(w + ".values", "repeats a value (expected distinct values)")
    rule = REQ_FIELDS[req.kind][fld]
    for v in vals:  # each value must be a legal value of the field itself
        r.num({fld: v}, fld, f"{w}.bound {req.name}.", **rule)
        if req.kind == "bandwidth":
            tgt = v if fld == "target_hz" else req.target_hz
            tol = v if fld == "tol_hz" else req.tol_hz
            if tol >= tgt:
                raise r.fail(w + ".range", f"reaches target_hz {tgt:g} <= tol_hz {tol:g} "
                                           "(expected a window above 0 Hz)")
    return tuple(vals)


def _axis(r: _Reader, s: dict, key: str, w: str) -> Axis:
    a = r.table(s, key, w + ".", required=True)
    r.check_keys(a, {"metric", "better"}, f"{w}.{key}.")
    names = sorted(metric_names())
    m = r.string(a, "metric", f"{w}.{key}.")
    if m not in names:
        import difflib

        near = difflib.get_close_matches(m, names, n=1)
        raise r.fail(f"{w}.{key}.metric", f"is {m!r} (expected a scalar metric"
                     + (f", did you mean '{near[0]}'?)" if near else f": {', '.join(names)})"))
    return Axis(m, r.string(a, "better", f"{w}.{key}.", choices=("lower", "higher")))


def point_spec(spec: Spec, sweep: Sweep, value: float) -> Spec:
    """The spec of one point: the swept bound set to ``value``, the sweep's objective."""
    from .requirements import Objective

    reqs = tuple(dataclasses.replace(q, **{sweep.field: float(value)})
                 if q.name == sweep.requirement else q for q in spec.requirements)
    return dataclasses.replace(spec, requirements=reqs, objective=Objective(sweep.objective))


# --------------------------------------------------------------------------
# metrics, dominance, knee
# --------------------------------------------------------------------------

def metric(m: Metrics | dict, name: str) -> float:
    """A scalar metric from a :class:`Metrics` or its ``to_json()`` dict."""
    d = m.to_json() if isinstance(m, Metrics) else m
    if name == "attenuation_worst_db":
        return min(_num(v) for v in d["attenuation_db"].values())
    return _num(d[name])


def _num(v: Any) -> float:
    if v is None:
        return float("nan")
    return float(v)  # float("inf") parses the JSON's "inf"


def dominates(a: np.ndarray, b: np.ndarray) -> bool:
    """``a`` no worse than ``b`` in every (minimized) coordinate and better in one."""
    return bool(np.all(a <= b) and np.any(a < b))


def nondominated(xy: np.ndarray, better: tuple[str, str]) -> np.ndarray:
    """Mask of the points of ``xy`` (n x 2) that no other point dominates.

    ``better`` gives each column's direction, "lower" or "higher".  Equal
    points do not dominate each other (both are kept).  NaN points are dropped.
    """
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    sgn = np.array([1.0 if b == "lower" else -1.0 for b in better])
    z = xy * sgn
    ok = ~np.isnan(z).any(axis=1)
    keep = ok.copy()
    for i in np.nonzero(ok)[0]:
        others = z[ok]
        le = np.all(others <= z[i], axis=1)
        lt = np.any(others < z[i], axis=1)
        keep[i] = not np.any(le & lt)
    return keep


def knee_index(xy: np.ndarray, better: tuple[str, str]) -> int:
    """The knee of a front: farthest (normalized) from the chord joining its ends."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    if len(xy) <= 2:
        return 0
    span = np.ptp(xy, axis=0)
    z = (xy - xy.min(axis=0)) / np.where(span > 0, span, 1.0)
    order = np.argsort(z[:, 0])
    a, b = z[order[0]], z[order[-1]]
    u = (b - a) / max(np.linalg.norm(b - a), 1e-300)
    dist = np.abs((z[:, 0] - a[0]) * u[1] - (z[:, 1] - a[1]) * u[0])
    dist[~np.isfinite(dist)] = -1.0
    return int(np.argmax(dist))


# --------------------------------------------------------------------------
# solving
# --------------------------------------------------------------------------

@dataclass
class Solve:
    """One point's solve: the validated tune result (None if none) and how it got there."""

    value: float
    result: Any  # hsttune.tuner.TuneResult with success True, or None
    how: str  # "anchor" (multi-start), "warm", "fallback" (multi-start), "repair"
    time_s: float
    attempts: list[str] = field(default_factory=list)
    failure: str = ""  # why no design was validated (the worst requirement)

    @property
    def ok(self) -> bool:
        return self.result is not None

    @property
    def objective(self) -> float:
        return self.result.validation.objective_db if self.ok else np.inf


class Bar:
    """A one-line progress bar on stderr; silent when stderr is not a terminal."""

    def __init__(self, name: str, total: int, on: bool | None = None):
        self.name, self.total, self.done = name, total, 0
        self.on = sys.stderr.isatty() if on is None else on

    def show(self, status: str) -> None:
        if not self.on:
            return
        n = 20 * self.done // max(self.total, 1)
        line = f"\r{self.name} [{'#' * n}{'.' * (20 - n)}] {self.done}/{self.total} {status}"
        print(line[:150].ljust(150), end="", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.on:
            print(file=sys.stderr, flush=True)


def _tune(pspec: Spec, **kw):
    from .tuner import tune

    with np.errstate(all="ignore"):  # unstable candidates overflow the eq. (9) simulation
        return tune(pspec, **kw)


def solve_point(pspec: Spec, value: float, init: dict | None, fallback_starts: int,
                bar: Bar | None = None) -> Solve:
    """Warm start from ``init`` (one start); else the spec's seeded multi-start."""
    t0 = time.perf_counter()
    attempts = []
    if init is not None:
        r = _tune(pspec, starts=1, init=init)
        attempts.append(f"warm: {'validated' if r.success else 'not validated'}")
        if r.success:
            return Solve(value, r, "warm", time.perf_counter() - t0, attempts)
        if bar:
            bar.show(f"{value:g}: warm start not validated, multi-start ({fallback_starts})")
    r = _tune(pspec, starts=fallback_starts)
    how = "anchor" if init is None else "fallback"
    attempts.append(f"{how} ({fallback_starts} starts): "
                    f"{'validated' if r.success else 'not validated'}")
    return Solve(value, r if r.success else None, how, time.perf_counter() - t0, attempts,
                 "" if r.success else _worst(r))


def _worst(r) -> str:
    bad = [v for v in r.best_slack.values() if not v.met]
    if not bad:
        return "no stable candidate" if not r.stats.get("stable_found", True) else "not validated"
    v = min(bad, key=lambda v: v.slack)
    return f"{v.name}: {v.detail}"


def _key(pspec: Spec) -> tuple:
    return (pspec.requirements, pspec.objective)


def solve_sweep(spec: Spec, sweep: Sweep, fallback_starts: int, memo: dict,
                progress: bool | None = None) -> list[Solve]:
    """Solve every value of ``sweep`` (order of ``sweep.values`` in the list returned).

    ``memo`` maps a point's (requirements, objective) to its :class:`Solve`, so
    sweeps that share points (or the spec's own point) solve them once.
    """
    vals = np.array(sweep.values)
    nominal = getattr(next(q for q in spec.requirements if q.name == sweep.requirement),
                      sweep.field)
    a = int(np.argmin(np.abs(vals - nominal)))
    order = list(range(a, len(vals))) + list(range(a - 1, -1, -1))
    sol: dict[int, Solve] = {}
    bar = Bar(sweep.name, len(vals), progress)
    for i in order:
        pspec = point_spec(spec, sweep, vals[i])
        step = -1 if i > a else 1
        nb = next((sol[j] for j in range(i + step, a + step, step) if j in sol and sol[j].ok),
                  None) if i != a else None
        bar.show(f"{sweep.bound} = {vals[i]:g}: {'warm' if nb else 'multi-start'} ...")
        if _key(pspec) in memo:
            sol[i] = memo[_key(pspec)]
        else:
            sol[i] = solve_point(pspec, float(vals[i]), nb.result.values if nb else None,
                                 fallback_starts, bar)
            memo[_key(pspec)] = sol[i]
        bar.done += 1
        s = sol[i]
        bar.show(f"{sweep.bound} = {vals[i]:g}: {s.how}, "
                 + (f"validated, objective {s.objective:.3f} dB" if s.ok else "DROPPED"))
    _repair(spec, sweep, sol, vals, memo, bar)
    bar.close()
    return [sol[i] for i in range(len(vals))]


def _repair(spec: Spec, sweep: Sweep, sol: dict[int, Solve], vals: np.ndarray, memo: dict,
            bar: Bar) -> None:
    """Re-solve provably suboptimal or dropped points from a better neighbour.

    Tightening bounds: the design of a tighter point is feasible for every
    looser one, so a looser point with a worse objective (or none) is
    re-solved from the best tighter design.  Window bounds: a dropped point,
    or a point worse than both neighbours, is re-solved from each neighbour.
    """
    d = TIGHTER.get((next(q.kind for q in spec.requirements if q.name == sweep.requirement),
                     sweep.field), 0)
    jobs = []  # (index, init values) in the order to try
    if d:
        best = None
        for i in sorted(sol, key=lambda k: -d * vals[k]):  # tightest first
            if best is not None and sol[i].objective > best.objective + OBJ_TOL_DB:
                jobs.append((i, best))
            if sol[i].ok and (best is None or sol[i].objective < best.objective):
                best = sol[i]
    else:
        for i in sol:
            nbs = [sol[j] for j in (i - 1, i + 1) if j in sol and sol[j].ok]
            if nbs and (not sol[i].ok or sol[i].objective > max(n.objective for n in nbs)
                        + OBJ_TOL_DB):
                jobs += [(i, n) for n in sorted(nbs, key=lambda n: n.objective)]
    for i, src in jobs:
        cur = sol[i]
        if cur.ok and cur.objective <= src.objective + OBJ_TOL_DB and d:
            continue  # already repaired by an earlier job
        pspec = point_spec(spec, sweep, vals[i])
        bar.show(f"{sweep.bound} = {vals[i]:g}: repair from {src.value:g} ...")
        t0 = time.perf_counter()
        r = _tune(pspec, starts=1, init=src.result.values)
        dt = time.perf_counter() - t0
        note = f"repair from {src.value:g}: " + ("validated" if r.success else "not validated")
        if r.success and r.validation.objective_db < cur.objective - OBJ_TOL_DB:
            sol[i] = Solve(cur.value, r, "repair", cur.time_s + dt, cur.attempts + [note])
            memo[_key(pspec)] = sol[i]
        else:
            cur.attempts.append(note + ", kept")
            cur.time_s += dt


# --------------------------------------------------------------------------
# fronts and the published designs
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class Front:
    """A sweep's validated points split into the front and the dominated rest."""

    sweep: Sweep
    solves: tuple[Solve, ...]
    on_front: tuple[bool, ...]  # per validated point, in solves order
    knee: int  # index into front()

    def validated(self) -> list[Solve]:
        return [s for s in self.solves if s.ok]

    def front(self) -> list[Solve]:
        """Front points sorted by x."""
        pts = [s for s, f in zip(self.validated(), self.on_front) if f]
        return sorted(pts, key=lambda s: xy_of(self.sweep, s.result.validation.metrics)[0])

    def dominated(self) -> list[Solve]:
        return [s for s, f in zip(self.validated(), self.on_front) if not f]

    def dropped(self) -> list[Solve]:
        return [s for s in self.solves if not s.ok]


def xy_of(sweep: Sweep, m: Metrics | dict) -> tuple[float, float]:
    return metric(m, sweep.x.metric), metric(m, sweep.y.metric)


def make_front(sweep: Sweep, solves: list[Solve]) -> Front:
    val = [s for s in solves if s.ok]
    xy = np.array([xy_of(sweep, s.result.validation.metrics) for s in val]).reshape(-1, 2)
    mask = nondominated(xy, (sweep.x.better, sweep.y.better))
    fr = sorted(np.nonzero(mask)[0], key=lambda i: xy[i, 0])
    knee = knee_index(xy[fr], (sweep.x.better, sweep.y.better)) if fr else 0
    return Front(sweep, tuple(solves), tuple(bool(v) for v in mask), knee)


@dataclass(frozen=True)
class Placement:
    """Where a published design lies relative to a front, and by how much."""

    status: str  # "on", "inside (dominated)", "outside (beyond)", "outside the swept range"
    dy: float  # published y minus the front's y at the published x (nan: x off the front)
    dx: float  # published x minus the front's x at the published y
    dominated_by: int  # front points that dominate it
    dominates: int  # front points it dominates
    text: str


def place(sweep: Sweep, front_xy: np.ndarray, p: tuple[float, float]) -> Placement:
    """Compare published point ``p`` with the front (piecewise linear between points)."""
    sx, sy = sweep.x.sign, sweep.y.sign
    z = np.asarray(front_xy, dtype=float).reshape(-1, 2) * [sx, sy]
    z = z[np.all(np.isfinite(z), axis=1)]
    q = np.array(p) * [sx, sy]
    n_by = sum(dominates(f, q) for f in z)
    n_of = sum(dominates(q, f) for f in z)
    o = np.argsort(z[:, 0])
    zx, zy = z[o, 0], z[o, 1]
    # on a front, minimized y falls as minimized x grows
    dy = (q[1] - np.interp(q[0], zx, zy)) if zx[0] <= q[0] <= zx[-1] else np.nan
    dx = (q[0] - np.interp(q[1], zy[::-1], zx[::-1])) if zy.min() <= q[1] <= zy.max() else np.nan
    span_y = max(np.ptp(zy), 1e-12)
    span_x = max(np.ptp(zx), 1e-12)
    near = (np.isfinite(dy) and abs(dy) <= ON_FRONT_REL * span_y) or \
           (np.isfinite(dx) and abs(dx) <= ON_FRONT_REL * span_x)
    if near and not n_by and not n_of:
        status = "on"
    elif n_by or (np.isfinite(dy) and dy > 0) or (np.isfinite(dx) and dx > 0):
        status = "inside (dominated)"
    elif n_of or np.isfinite(dy) or np.isfinite(dx):
        status = "outside (beyond)"
    else:
        status = "outside the swept range"
    parts = []
    if np.isfinite(dy):
        fy = (q[1] - dy) * sy
        parts.append(f"at its {_fmt(p[0])} the front has {sweep.y.metric} = {_fmt(fy)} "
                     f"({_fmt(abs(dy))} {'better' if dy > 0 else 'worse'} than its {_fmt(p[1])})")
    if np.isfinite(dx):
        fx = (q[0] - dx) * sx
        parts.append(f"at its {_fmt(p[1])} the front has {sweep.x.metric} = {_fmt(fx)} "
                     f"({_fmt(abs(dx))} {'better' if dx > 0 else 'worse'} than its {_fmt(p[0])})")
    if n_by:
        parts.append(f"dominated by {n_by} front point{'s' * (n_by > 1)}")
    if n_of:
        parts.append(f"dominates {n_of} front point{'s' * (n_of > 1)}")
    return Placement(status, float(dy * sy) if np.isfinite(dy) else np.nan,
                     float(dx * sx) if np.isfinite(dx) else np.nan, int(n_by), int(n_of),
                     "; ".join(parts) or "no comparable front point")


def _fmt(x: float) -> str:
    return f"{x:.4g}" if np.isfinite(x) else str(x)


def published_metrics(delay: str) -> dict[str, Metrics]:
    """The paper's classical and H-inf designs under the independent analysis."""
    from .analysis import analyze
    from .designs import published
    from .loop import Loop

    ref = Loop.of(published("original"), delay)
    return {n: analyze(Loop.of(published(n), delay), ref) for n in ("classical", "hinf")}


def published_fails(spec: Spec, sweep: Sweep) -> dict[str, list[str]]:
    """Requirements other than the swept one that each published design fails."""
    from .designs import published
    from .validate import validate

    rest = dataclasses.replace(spec, requirements=tuple(
        q for q in spec.requirements if q.name != sweep.requirement))
    out = {}
    for n in ("classical", "hinf"):
        v = validate(rest, published(n))
        out[n] = [f"{x.name} ({x.detail})" for x in v.verdicts if not x.met]
        if not v.stable:
            out[n].append("closed-loop stability")
    return out


# --------------------------------------------------------------------------
# command line
# --------------------------------------------------------------------------

def run_cli(spec_path: str, out: Path | None) -> int:
    """``hsttune pareto SPEC.toml``: solve every sweep, write ``OUT/pareto/``.

    Exit status 0; 1 when a sweep produced no validated point (existing
    results are left as they were); 2 for a bad spec or [pareto] section.
    """
    from .specs import load_spec

    try:
        spec = load_spec(spec_path)
        ps = parse_pareto(spec)
    except SpecError as e:
        print(e, file=sys.stderr)
        return 2
    out = Path(out) if out is not None else Path("results") / spec.name
    t0 = time.perf_counter()
    memo: dict = {}
    fronts = []
    for sw in ps.sweeps:
        t1 = time.perf_counter()
        fr = make_front(sw, solve_sweep(spec, sw, ps.fallback_starts, memo))
        fronts.append(fr)
        print(f"{sw.name}: {len(fr.solves)} points, {len(fr.validated())} validated, "
              f"{len(fr.dropped())} dropped, {len(fr.dominated())} dominated, "
              f"{len(fr.front())} on the front ({time.perf_counter() - t1:.1f} s)", flush=True)
    empty = [f.sweep.name for f in fronts if not f.validated()]
    if empty:
        print(f"{spec_path}: sweep(s) {', '.join(empty)} produced no validated point; "
              f"{out}/pareto/ left as it was", file=sys.stderr)
        return 1
    timing = {"total_s": time.perf_counter() - t0, "solves": len(memo)}
    write_pareto(spec, fronts, out / "pareto", timing)
    print(f"wrote {out}/pareto/ ({timing['total_s']:.0f} s in all, {len(memo)} distinct solves)")
    return 0

"""Pareto fronts by the epsilon-constraint method: warm-started sweeps of ``tune``.

A sweep of the spec's ``[pareto]`` section sets one requirement bound (e.g.
``rolloff.min_db``) to each of a list of values and, at each value, minimizes
the objective (Ms for ``specs/classical.toml``) subject to that bound, made
hard, and to every other hard requirement; soft goals are dropped, so the
front trades the objective alone against the bound (:func:`point_spec`).

Points are solved outward from the value nearest the spec's own bound; each
starts from its solved neighbour (``tune(..., starts=1, init=neighbour)``)
and falls back to the spec's seeded multi-start when that start is not
validated.  A repair pass then improves points that are provably
suboptimal: for a tightening bound, a tighter point's design is feasible at
every looser value, so a looser point with a worse objective is re-solved
from it, or takes that design itself (:func:`_repair`).

Only designs the independent analysis validates (what ``tune`` returns as
a success, or a design re-judged by ``validate`` against the point's own
spec) become points.  Each distinct design counts once; the front is the
non-dominated subset in the plane of the sweep's two declared metrics
``x`` and ``y``.  The time-domain figures of eq. (9) are not in the NLP: a
sweep drives them through a frequency-domain bound and plots their
validated values.

Layering: schema, dominance, point specs and placement need no solver;
``tune`` (and so casadi) is imported only when a sweep is solved.  The
output half (JSON, CSV, figures, README) is the judge-and-show layer.
"""

from __future__ import annotations

import csv
import dataclasses
import re
import shutil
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
    ("torque", "max_nm"): -1, ("bandwidth", "tol_hz"): -1, ("transient", "max_arcsec2_s"): -1,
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
    "transient_energy_arcsec2_s": "∫θ² dt of eq. (9) (arcsec² s)",
}
DERIVED = {"attenuation_worst_db"}
OBJ_TOL_DB = 0.01  # objective differences below this are ties (repair pass)
ON_FRONT_REL = 0.02  # a published design within 2 % of the front's span is "on" it
SAME_DESIGN_REL = 1e-6  # two points whose parameters all agree to this are one design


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
    keep_soft: bool = False  # keep the spec's other soft requirements (default: dropped)
    starts: int = 1  # per point: the warm start, plus starts - 1 of the spec's spread starts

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
    r.check_keys(d, {"sweeps", "fallback_starts", "keep_soft", "starts"}, "pareto.")
    starts = r.num(d, "starts", "pareto.", 1, integer=True, lo=1, hi=1000)
    fb = r.num(d, "fallback_starts", "pareto.", spec.solver.starts, integer=True, lo=1, hi=1000)
    keep_soft = r.boolean(d, "keep_soft", "pareto.", False)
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
        r.check_keys(s, {"title", "bound", "range", "points", "spacing", "values", "x", "y",
                         "objective", "keep_soft", "starts"}, w + ".")
        req_name, fld = _bound(r, s, w, reqs)
        values = _values(r, s, w, reqs[req_name], fld)
        x, y = (_axis(r, s, k, w) for k in ("x", "y"))
        if x.metric == y.metric:
            raise r.fail(w + ".y", f"is the same metric as x ({x.metric}) (expected two objectives)")
        obj = r.string(s, "objective", w + ".", spec.objective.kind, ("min_ms", "min_wt", "none"))
        out.append(Sweep(name, r.string(s, "title", w + ".", name), req_name, fld, values, x, y,
                         obj, r.boolean(s, "keep_soft", w + ".", keep_soft),
                         r.num(s, "starts", w + ".", starts, integer=True, lo=1, hi=1000)))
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
        if any(k in s for k in ("range", "points", "spacing")):
            raise r.fail(w + ".values", "excludes range/points/spacing (expected one form)")
        vals = r.numlist(s, "values", w + ".", positive=False)
    else:
        lo, hi = r.numlist(s, "range", w + ".", n=2, positive=False)
        if lo == hi:
            raise r.fail(w + ".range", f"[{lo:g}, {hi:g}] is a single value (expected two ends)")
        n = r.num(s, "points", w + ".", integer=True, lo=2, hi=1000)
        spacing = r.string(s, "spacing", w + ".", "linear", ("linear", "log"))
        if spacing == "log" and min(lo, hi) <= 0:
            raise r.fail(w + ".spacing", f"log spacing needs positive range ends, not "
                                         f"[{lo:g}, {hi:g}] (expected spacing = \"linear\")")
        space = np.geomspace if spacing == "log" else np.linspace
        vals = tuple(float(f"{v:.6g}") for v in space(lo, hi, n))
    if len(set(vals)) != len(vals):
        raise r.fail(w + ".values", "repeats a value (expected distinct values)")
    rule, where = REQ_FIELDS[req.kind][fld], w + (".values" if "values" in s else ".range")
    for v in vals:  # each value must be a legal value of the field itself
        name = f"{req.name}.{fld} = {v:g}"
        if rule.get("positive") and v <= 0:
            raise r.fail(where, f"reaches {name} (expected positive values)")
        if "hi" in rule and v > rule["hi"]:
            raise r.fail(where, f"reaches {name} (expected <= {rule['hi']:g})")
        if "below" in rule and v >= rule["below"]:
            raise r.fail(where, f"reaches {name}, at or above the {rule['below']:g} Hz Nyquist "
                                "frequency (expected below it)")
        if req.kind == "bandwidth":
            tgt = v if fld == "target_hz" else req.target_hz
            tol = v if fld == "tol_hz" else req.tol_hz
            if tol >= tgt:
                raise r.fail(where, f"reaches target_hz {tgt:g} <= tol_hz {tol:g} "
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
    """The spec of one point of ``sweep``.

    The swept requirement is hard with its bound at ``value`` (the epsilon
    constraint); the other soft requirements, weighted shortfalls added to
    the objective, are dropped unless ``sweep.keep_soft``, so that the front trades
    the objective alone against the swept bound.  The objective is the sweep's.
    """
    from .requirements import Objective

    reqs = []
    for q in spec.requirements:
        if q.name == sweep.requirement:
            reqs.append(dataclasses.replace(q, **{sweep.field: float(value)}, hard=True))
        elif q.hard or sweep.keep_soft:
            reqs.append(q)
    return dataclasses.replace(spec, requirements=tuple(reqs), objective=Objective(sweep.objective))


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
    """The knee of a front: the point that bulges farthest toward the ideal corner."""
    return knee(xy, better)[0]


def knee(xy: np.ndarray, better: tuple[str, str]) -> tuple[int, float]:
    """(index, bulge) of a front's knee.

    Both objectives are normalized to [0, 1] over the front (minimized, so
    the ideal corner is (0, 0)); the knee has the largest distance from the
    chord joining the front's two ends, on the ideal side, and the bulge is
    that distance (0 for a straight front; below ~0.05 there is no clear
    knee).  Fronts of one or two points: the first, bulge 0.
    """
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    if len(xy) <= 2:
        return 0, 0.0
    z = xy * [1.0 if b == "lower" else -1.0 for b in better]
    span = np.ptp(z, axis=0)
    z = (z - z.min(axis=0)) / np.where(span > 0, span, 1.0)
    order = np.argsort(z[:, 0])
    a, b = z[order[0]], z[order[-1]]
    u = (b - a) / max(np.linalg.norm(b - a), 1e-300)
    n = np.array([u[1], -u[0]])  # normal to the chord
    if np.dot(-a, n) < 0:  # pointing toward the ideal corner
        n = -n
    dist = (z - a) @ n
    dist[~np.isfinite(dist)] = -np.inf
    i = int(np.argmax(dist))
    return i, float(max(dist[i], 0.0))


# --------------------------------------------------------------------------
# solving
# --------------------------------------------------------------------------

@dataclass
class Solve:
    """One point's solve: the validated tune result (None if none) and how it got there."""

    value: float
    result: Any  # hsttune.tuner.TuneResult with success True, or None
    how: str  # "anchor", "warm", "fallback", "repair" or "inherited from VALUE" (README)
    time_s: float
    attempts: list[str] = field(default_factory=list)
    failure: str = ""  # why no design was validated (the worst requirement)
    shared: bool = False  # solved by an earlier sweep with the same point spec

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
        line = f"{self.name} [{'#' * n}{'.' * (20 - n)}] {self.done}/{self.total} {status}"
        width = shutil.get_terminal_size((100, 20)).columns - 1
        print("\r" + line[:width].ljust(width), end="", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.on:
            print(file=sys.stderr, flush=True)


def _tune(pspec: Spec, **kw):
    from .tuner import tune

    with np.errstate(all="ignore"):  # unstable candidates overflow the eq. (9) simulation
        return tune(pspec, **kw)


def solve_point(pspec: Spec, value: float, init: dict | None, fallback_starts: int,
                bar: Bar | None = None, starts: int = 1, warm=None) -> Solve:
    """Warm start from ``init`` (plus ``starts - 1`` spread starts); else the multi-start.

    ``warm``: the neighbour's Ipopt primal-dual point (``TuneResult.warm``),
    resumed when the point's NLP has the same shape.
    """
    t0 = time.perf_counter()
    attempts = []
    if init is not None:
        r = _tune(pspec, starts=starts, init=init, warm=warm)
        attempts.append(f"warm{f' + {starts - 1} spread' if starts > 1 else ''}: "
                        f"{'validated' if r.success else 'not validated'}")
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
        if _key(pspec) in memo:  # the same problem, solved by an earlier sweep
            sol[i] = dataclasses.replace(memo[_key(pspec)], value=float(vals[i]), shared=True)
        else:
            sol[i] = solve_point(pspec, float(vals[i]), nb.result.values if nb else None,
                                 fallback_starts, bar, sweep.starts,
                                 nb.result.warm if nb else None)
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
    """Improve provably suboptimal or dropped points from a better neighbour.

    Tightening bounds: a tighter point's design is feasible for every looser
    point, whose optimum is therefore no worse; a looser point with a worse
    objective (or none) is re-solved from the best tighter design, and takes
    that design itself (validated against its own point spec) if the
    re-solve does no better.  Window bounds (no such order): a dropped point,
    or one worse than both neighbours, is re-solved from each neighbour.
    """
    kind = next(q.kind for q in spec.requirements if q.name == sweep.requirement)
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


def _improve(spec: Spec, sweep: Sweep, cur: Solve, src: Solve, memo: dict, bar: Bar,
             inherit: bool) -> Solve:
    """The better of ``cur``, a re-solve from ``src`` and (``inherit``) ``src``'s design."""
    from .validate import validate

    pspec = point_spec(spec, sweep, cur.value)
    bar.show(f"{sweep.bound} = {cur.value:g}: repair from {src.value:g} ...")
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


# --------------------------------------------------------------------------
# fronts and the published designs
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class Front:
    """A sweep's validated points: the front, the dominated rest, and duplicates."""

    sweep: Sweep
    solves: tuple[Solve, ...]
    on_front: tuple[bool, ...]  # per validated point, in solves order
    dup_of: tuple[float | None, ...]  # per validated point: the value whose design it repeats
    knee: int  # index into front()
    bulge: float = 0.0  # the knee's distance from the chord (normalized; see knee())

    def validated(self) -> list[Solve]:
        return [s for s in self.solves if s.ok]

    def front(self) -> list[Solve]:
        """Front points sorted by x."""
        pts = [s for s, f in zip(self.validated(), self.on_front) if f]
        return sorted(pts, key=lambda s: xy_of(self.sweep, s.result.validation.metrics)[0])

    def dominated(self) -> list[Solve]:
        return [s for s, f, d in zip(self.validated(), self.on_front, self.dup_of)
                if not f and d is None]

    def duplicates(self) -> list[tuple[Solve, float]]:
        return [(s, d) for s, d in zip(self.validated(), self.dup_of) if d is not None]

    def dropped(self) -> list[Solve]:
        return [s for s in self.solves if not s.ok]


def xy_of(sweep: Sweep, m: Metrics | dict) -> tuple[float, float]:
    return metric(m, sweep.x.metric), metric(m, sweep.y.metric)


def make_front(sweep: Sweep, solves: list[Solve]) -> Front:
    """Split validated points: one per distinct design, then the non-dominated ones."""
    val = [s for s in solves if s.ok]
    dup: list[float | None] = [None] * len(val)
    # a design reached at several values (inherited, or the same optimum from two
    # starts: parameters equal to SAME_DESIGN_REL) counts once, where not inherited
    kept: list[tuple[np.ndarray, float]] = []
    for i in sorted(range(len(val)), key=lambda i: val[i].how.startswith("inherited")):
        v = np.array([x for _, x in sorted(val[i].result.values.items())])
        same = next((value for w, value in kept
                     if np.allclose(v, w, rtol=SAME_DESIGN_REL, atol=0.0)), None)
        if same is None:
            kept.append((v, val[i].value))
        else:
            dup[i] = same
    xy = np.array([xy_of(sweep, s.result.validation.metrics) for s in val]).reshape(-1, 2)
    uniq = np.array([d is None for d in dup], dtype=bool)
    mask = np.zeros(len(val), dtype=bool)
    mask[uniq] = nondominated(xy[uniq], (sweep.x.better, sweep.y.better))
    fr = sorted(np.nonzero(mask)[0], key=lambda i: xy[i, 0])
    k, bulge = knee(xy[fr], (sweep.x.better, sweep.y.better)) if fr else (0, 0.0)
    return Front(sweep, tuple(solves), tuple(bool(v) for v in mask), tuple(dup), k, bulge)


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
    """Compare published point ``p`` with the front (piecewise linear between its points).

    ``dy``: the published y minus the front's y at the published x, in y's
    unit (its sign says nothing about better: see ``status``); ``dx`` likewise
    at the published y.  "on": within ``ON_FRONT_REL`` of the front's span.
    """
    sx, sy = sweep.x.sign, sweep.y.sign
    z = np.asarray(front_xy, dtype=float).reshape(-1, 2) * [sx, sy]
    z = z[np.all(np.isfinite(z), axis=1)]
    q = np.array(p) * [sx, sy]
    if not len(z) or not np.all(np.isfinite(q)):
        return Placement("not comparable", np.nan, np.nan, 0, 0, "no finite front or point")
    by = [f for f in z if dominates(f, q)]
    of = [f for f in z if dominates(q, f)]
    o = np.argsort(z[:, 0])
    zx, zy = z[o, 0], z[o, 1]  # minimized coordinates: zy falls as zx grows
    dy = q[1] - np.interp(q[0], zx, zy) if zx[0] <= q[0] <= zx[-1] else np.nan
    dx = q[0] - np.interp(q[1], zy[::-1], zx[::-1]) if zy[-1] <= q[1] <= zy[0] else np.nan
    tol_y, tol_x = ON_FRONT_REL * max(np.ptp(zy), 1e-12), ON_FRONT_REL * max(np.ptp(zx), 1e-12)
    if (np.isfinite(dy) and abs(dy) <= tol_y) or (np.isfinite(dx) and abs(dx) <= tol_x):
        status = "on"
    elif by or (np.isfinite(dy) and dy > 0) or (np.isfinite(dx) and dx > 0):
        status = "inside (dominated)"
    elif of or np.isfinite(dy) or np.isfinite(dx):
        status = "outside (beyond)"
    else:
        status = "outside the swept range"
    ux, uy = _unit(sweep.x.metric), _unit(sweep.y.metric)
    parts = []
    if np.isfinite(dy):
        parts.append(f"at its {sweep.x.metric} {_fmt(p[0])}{ux} the front has {sweep.y.metric} "
                     f"{_fmt((q[1] - dy) * sy)}{uy}, {_fmt(abs(dy))}{uy} "
                     f"{'better' if dy > 0 else 'worse'} than its {_fmt(p[1])}{uy}")
    if np.isfinite(dx):
        parts.append(f"at its {sweep.y.metric} {_fmt(p[1])}{uy} the front has {sweep.x.metric} "
                     f"{_fmt((q[0] - dx) * sx)}{ux}, {_fmt(abs(dx))}{ux} "
                     f"{'better' if dx > 0 else 'worse'} than its {_fmt(p[0])}{ux}")
    for pts, verb in ((by, "dominated by"), (of, "dominates")):
        if pts:
            f = min(pts, key=lambda f: abs(f[0] - q[0]))  # the one nearest in x
            parts.append(f"{verb} {len(pts)} front point{'s' * (len(pts) > 1)}, e.g. "
                         f"({_fmt(f[0] * sx)}{ux}, {_fmt(f[1] * sy)}{uy})")
    return Placement(status, float(dy * sy) if np.isfinite(dy) else np.nan,
                     float(dx * sx) if np.isfinite(dx) else np.nan, len(by), len(of),
                     "; ".join(parts) or "no comparable front point")


def _unit(name: str) -> str:
    for suffix, u in (("_db", " dB"), ("_deg", " deg"), ("_hz", " Hz"), ("_arcsec", " arcsec"),
                      ("_nm", " N m"), ("_s", " s")):
        if name.endswith(suffix):
            return u
    return ""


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

    ps = point_spec(spec, sweep, sweep.values[0])
    rest = dataclasses.replace(ps, requirements=tuple(
        q for q in ps.requirements if q.name != sweep.requirement))
    out = {}
    for n in ("classical", "hinf"):
        with np.errstate(all="ignore"):
            v = validate(rest, published(n))
        out[n] = [f"{x.name} ({x.detail})" for x in v.verdicts if not x.met]
        if not v.stable:
            out[n].append("closed-loop stability")
    return out


# --------------------------------------------------------------------------
# output: OUT/pareto/{<sweep>.json, <sweep>.csv, <sweep>.png, knee-<sweep>/, README.md}
# --------------------------------------------------------------------------

PUB_STYLE = {"classical": {"marker": "*", "s": 180, "color": "C3", "label": "published classical (eqs. 7-8)"},
             "hinf": {"marker": "D", "s": 70, "color": "C1", "label": "published H∞ (eqs. 14-16)"}}


def point_json(sweep: Sweep, s: Solve) -> dict:
    """design.json of the point (``design_json``) plus its place in the sweep."""
    from .tunereport import design_json

    d = design_json(s.result)
    x, y = xy_of(sweep, s.result.validation.metrics)
    d["pareto"] = {"sweep": sweep.name, "bound": sweep.bound, "value": s.value,
                   "objective": sweep.objective, "x": {"metric": sweep.x.metric, "value": _j(x)},
                   "y": {"metric": sweep.y.metric, "value": _j(y)}, "how": s.how,
                   "shared": s.shared, "time_s": s.time_s, "attempts": s.attempts}
    return d


def _j(x: float) -> float | str | None:
    if np.isnan(x):
        return None
    return float(x) if np.isfinite(x) else ("inf" if x > 0 else "-inf")


def sweep_json(fr: Front, pubs: dict[str, Metrics], places: dict[str, Placement],
               fails: dict[str, list[str]]) -> dict:
    sw = fr.sweep
    front = fr.front()
    return {
        "sweep": {"name": sw.name, "title": sw.title, "bound": sw.bound, "values": list(sw.values),
                  "objective": sw.objective,
                  "x": {"metric": sw.x.metric, "better": sw.x.better, "label": sw.x.label},
                  "y": {"metric": sw.y.metric, "better": sw.y.better, "label": sw.y.label}},
        "points": [point_json(sw, s) for s in front],
        "knee": fr.knee if front else None,
        "knee_bulge": fr.bulge,
        "dominated": [point_json(sw, s) for s in fr.dominated()],
        "duplicates": [{"value": s.value, "same_design_as": v, "how": s.how}
                       for s, v in fr.duplicates()],
        "dropped": [{"value": s.value, "how": s.how, "attempts": s.attempts, "failure": s.failure,
                     "time_s": s.time_s} for s in fr.dropped()],
        "published": {n: {"x": _j(xy_of(sw, m)[0]), "y": _j(xy_of(sw, m)[1]),
                          "status": places[n].status, "dy": _j(places[n].dy),
                          "dx": _j(places[n].dx), "text": places[n].text,
                          "fails_other_requirements": fails[n]} for n, m in pubs.items()},
    }


def _flat(prefix: str, v: Any, row: dict) -> None:
    if isinstance(v, dict):
        for k, x in v.items():
            _flat(f"{prefix}[{k}]", x, row)
    elif not isinstance(v, list):
        row[prefix] = v


def csv_rows(fr: Front) -> list[dict]:
    """One row per validated point: swept value, front flag, every scalar metric, parameters."""
    sw, rows = fr.sweep, []
    knee = fr.front()[fr.knee] if fr.front() else None
    on = {id(s) for s in fr.front()}
    dup = {id(s): v for s, v in fr.duplicates()}
    for s in fr.validated():
        m = s.result.validation.metrics
        x, y = xy_of(sw, m)
        row = {"sweep": sw.name, "bound": sw.bound, "value": s.value, "on_front": id(s) in on,
               "knee": s is knee, "same_design_as": dup.get(id(s), ""), "how": s.how,
               "shared": s.shared,
               "time_s": round(s.time_s, 3),
               "x_" + sw.x.metric: x, "y_" + sw.y.metric: y,
               "objective_db": s.result.validation.objective_db}
        for k, v in m.to_json().items():
            _flat(k, v, row)
        row["attenuation_worst_db"] = metric(m, "attenuation_worst_db")
        row.update({f"param[{k}]": v for k, v in s.result.values.items()})
        rows.append(row)
    return rows


def write_csv(path: Path, rows: list[dict]) -> None:
    cols: list[str] = []
    for r in rows:
        cols += [k for k in r if k not in cols]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        w.writerows(rows)


def plot_front(path: Path, fr: Front, pubs: dict[str, Metrics]) -> None:
    """The front in the (x, y) plane, dominated points greyed, published designs marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sw, front = fr.sweep, fr.front()
    fig, ax = plt.subplots(figsize=(7.5, 5))
    if front:
        xy = np.array([xy_of(sw, s.result.validation.metrics) for s in front])
        v = np.array([s.value for s in front])
        ax.plot(xy[:, 0], xy[:, 1], color="C0", lw=1, zorder=2)
        from matplotlib.colors import LogNorm

        norm = LogNorm() if v.min() > 0 and v.max() > 20 * v.min() else None
        sc = ax.scatter(xy[:, 0], xy[:, 1], c=v, cmap="viridis", norm=norm, s=36, zorder=3,
                        edgecolors="k", linewidths=0.4,
                        label=f"front: {len(front)} validated, non-dominated")
        fig.colorbar(sc, ax=ax, label=f"swept bound {sw.bound}")
        k = xy[fr.knee]
        ax.scatter(*k, s=220, facecolors="none", edgecolors="C3", lw=1.5, zorder=4,
                   label=f"knee: {sw.bound} = {front[fr.knee].value:.4g}")
    dom = fr.dominated()
    if dom:
        d = np.array([xy_of(sw, s.result.validation.metrics) for s in dom])
        ax.scatter(d[:, 0], d[:, 1], marker="x", color="0.6", zorder=2,
                   label=f"dominated, removed ({len(dom)})")
    for n, m in pubs.items():
        px, py = xy_of(sw, m)
        if np.isfinite(px) and np.isfinite(py):
            ax.scatter(px, py, zorder=5, edgecolors="k", linewidths=0.5, **PUB_STYLE[n])
    corner = ("lower" if sw.y.better == "lower" else "upper") + " " + \
             ("left" if sw.x.better == "lower" else "right")
    ax.set(xlabel=f"{sw.x.label}, {sw.x.better} is better",
           ylabel=f"{sw.y.label}, {sw.y.better} is better", title=sw.title)
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=8, title=f"better: toward the {corner}", title_fontsize=8,
              loc="best", framealpha=0.9)
    _better_arrow(ax, sw)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _better_arrow(ax, sw: Sweep) -> None:
    """An arrow in the axes' corner pointing to the better side."""
    dx = -1 if sw.x.better == "lower" else 1
    dy = -1 if sw.y.better == "lower" else 1
    cx, cy = 0.5 - 0.38 * dx, 0.5 - 0.38 * dy  # start from the worse corner
    ax.annotate("better", xy=(cx + 0.1 * dx, cy + 0.1 * dy), xytext=(cx, cy),
                xycoords="axes fraction", textcoords="axes fraction", ha="center",
                va="center", fontsize=8, color="0.3",
                arrowprops={"arrowstyle": "->", "color": "0.3"})


def write_pareto(spec: Spec, fronts: list[Front], target: Path, timing: dict) -> None:
    """Everything under ``target`` (``OUT/pareto``), atomically."""
    from .designs import published
    from .loop import Loop
    from .outputs import atomic_dir, write_json
    from .report import write_figures

    pubs = published_metrics(spec.delay)
    rows = []
    with atomic_dir(target) as tmp:
        for fr in fronts:
            sw, front = fr.sweep, fr.front()
            fxy = np.array([xy_of(sw, s.result.validation.metrics) for s in front])
            places = {n: place(sw, fxy, xy_of(sw, m)) for n, m in pubs.items()}
            fails = published_fails(spec, sw)
            write_json(tmp / f"{sw.name}.json", sweep_json(fr, pubs, places, fails))
            write_csv(tmp / f"{sw.name}.csv", csv_rows(fr))
            plot_front(tmp / f"{sw.name}.png", fr, pubs)
            knee = front[fr.knee]
            kd = tmp / f"knee-{sw.name}"
            kd.mkdir()
            write_json(kd / "design.json", point_json(sw, knee))
            loops = {"knee": Loop.of(knee.result.controller, spec.delay),
                     **{n: Loop.of(published(n), spec.delay) for n in ("classical", "hinf")},
                     "original": Loop.of(published("original"), spec.delay)}
            margins = next((q for q in spec.requirements if q.kind == "margins"), None)
            write_figures(loops, kd, (margins.pm_deg, margins.gm_db) if margins else None)
            rows.append((fr, places, fails, pubs))
        (tmp / "README.md").write_text(readme_text(spec, rows, timing))


def _counts(fr: Front) -> str:
    return (f"{len(fr.solves)} solved, {len(fr.validated())} validated, "
            f"{len(fr.dropped())} dropped; of the validated, {len(fr.duplicates())} repeat the "
            f"design of another value, {len(fr.dominated())} are dominated (removed), "
            f"**{len(fr.front())} on the front**")


def _timing(fr: Front) -> str:
    by: dict[str, list[float]] = {}
    own = [s for s in fr.solves if not s.shared]
    for s in own:
        by.setdefault(s.how, []).append(s.time_s)
    tot = sum(s.time_s for s in own)
    parts = [f"{h} {len(t)} × {np.mean(t):.1f} s" for h, t in sorted(by.items())]
    shared = len(fr.solves) - len(own)
    if not own:
        return f"none of its own: all {shared} solves shared with an earlier sweep"
    return (f"{tot:.0f} s for {len(own)} solves, {tot / max(len(own), 1):.1f} s per point "
            f"({', '.join(parts)})" + (f"; {shared} shared with an earlier sweep" if shared else ""))


def _ranges(front: list[Solve]) -> str:
    """Min-max of the figures a reader checks, over the front's designs."""
    out = []
    for key, label, unit, f in (("phase_margin_deg", "PM", " deg", ".1f"),
                                ("gain_margin_db", "GM", " dB", ".2f"),
                                ("ms_db", "Ms", " dB", ".2f"),
                                ("suppression_db", "10-16 Hz suppression", " dB", ".1f"),
                                ("peak_pointing_arcsec", "eq. (9) peak error", " arcsec", ".4f"),
                                ("settle_below_req_s", "below 0.007 arcsec after", " s", ".1f")):
        v = [metric(s.result.validation.metrics, key) for s in front]
        out.append(f"{label} {min(v):{f}}-{max(v):{f}}{unit}")
    return ", ".join(out)


def readme_text(spec: Spec, rows: list, timing: dict) -> str:
    lines = [
        f"# Pareto fronts of `{spec.name}`",
        "",
        (f"Spec `{spec.path}` (sha256 `{spec.sha256[:12]}`), `[pareto]` section. "
        f"Regenerate with `make pareto SPEC={spec.name}` "
        f"({timing['total_s']:.0f} s on the machine that wrote this, "
        f"{timing['solves']} distinct solves)."),
        "",
        ("**How to read a front.** Each point is one validated design: the best the optimizer "
         "found for one value of the swept bound. Along the front one objective can only be "
         "bought with the other; a design off the front toward the *better* corner (legend, "
         "arrow) does not exist among the points found, one toward the worse corner is "
         "dominated: some front design is at least as good on both axes. The knee is where "
         "the trade turns steep; the published designs are marked for comparison."),
        "",
        ("Each sweep is the epsilon-constraint method: the swept bound, made hard, is set to "
         "each value in turn and the objective is minimized under it and every other hard "
         "requirement (the spec's soft goals are dropped unless `keep_soft`). Each point "
         "starts from its solved neighbour, falls back to the spec's multi-start, and counts "
         "only if the independent analysis validates it (dense grid, closed-loop poles, "
         "eq. (9) simulation). A design reached at several values counts once; dominated "
         "points are removed from the front; values no design was validated for are dropped "
         "and counted. `how`: anchor = first point, multi-start; warm = a start from the "
         "neighbour (with the sweep's `starts` > 1, plus spread starts); fallback = multi-start after a failed warm start; repair = re-solved from "
         "a better neighbour; inherited = a tighter point's design, better than the re-solve "
         "and validated against this value's spec."),
        "",
        (f"A published design is *on* the front when it lies within {100 * ON_FRONT_REL:g} % of "
         "the front's span of it (piecewise linear between points), *inside* when the front "
         "does better (it is dominated), *outside* when it does better than the front. Its "
         "last column lists the requirements of the sweep's problem it does not meet itself."),
        "",
    ]
    for fr, places, fails, pubs in rows:
        sw, front = fr.sweep, fr.front()
        kn = front[fr.knee]
        kx, ky = xy_of(sw, kn.result.validation.metrics)
        lines += [
            f"## `{sw.name}`: {sw.title}",
            "",
            (f"Swept `{sw.bound}` over {_fmt(sw.values[0])} … {_fmt(sw.values[-1])} "
            f"({len(sw.values)} values), minimizing `{sw.objective}`. Front: **{sw.y.label}, "
            f"{sw.y.better} is better** against **{sw.x.label}, {sw.x.better} is better**."),
            "",
            (f"Points: {_counts(fr)}. Time: {_timing(fr)}."),
            "",
            f"![{sw.name}.png]({sw.name}.png)",
            "",
            f"Along the front: {_ranges(front)}.",
            "",
            "| published design | " + sw.x.metric + " | " + sw.y.metric +
            " | position | by how much | fails other requirements of this sweep |",
            "|---|---|---|---|---|---|",
        ]
        for n, m in pubs.items():
            px, py = xy_of(sw, m)
            p = places[n]
            lines.append(f"| {n} | {_fmt(px)} | {_fmt(py)} | **{p.status}** | {p.text} | "
                         f"{'; '.join(fails[n]) or 'none'} |")
        lines += [
            "",
            (f"Knee (farthest from the chord joining the front's ends toward the better corner, "
             f"both axes normalized to the front's span; bulge {fr.bulge:.3f}"
             + (", i.e. no clear knee: the front is nearly straight" if fr.bulge < 0.05 else "")
             + f"): `{sw.bound}` = {kn.value:.4g}, {sw.x.metric} = {_fmt(kx)}, "
             f"{sw.y.metric} = {_fmt(ky)}; exported as "
             f"[`knee-{sw.name}/design.json`](knee-{sw.name}/design.json) with figures."),
            "",
            (f"| {sw.bound} | {sw.x.metric} | {sw.y.metric} | PM (deg) | GM (dB) | "
            "bandwidth (Hz) | suppression (dB) | peak error (arcsec) | settle (s) | how |"),
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for s in front:
            m = s.result.validation.metrics
            x, y = xy_of(sw, m)
            lines.append(f"| {s.value:.4g} | {_fmt(x)} | {_fmt(y)} | {m.phase_margin_deg:.2f} | "
                         f"{m.gain_margin_db:.2f} | {m.bandwidth_hz:.4f} | "
                         f"{m.suppression_db:.2f} | {m.peak_pointing_arcsec:.4f} | "
                         f"{m.settle_below_req_s:.2f} | {s.how}{' (shared)' * s.shared} |")
        for s, v in fr.duplicates():
            lines.append(f"| {s.value:.4g} | same design as {v:.4g} | | | | | | | | {s.how} |")
        for s in fr.dropped():
            lines.append(f"| {s.value:.4g} | dropped | | | | | | | | {s.failure} |")
        lines.append("")
    return "\n".join(lines) + "\n"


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
    target = out / "pareto"
    if target.exists() and (not target.is_dir() or (any(target.iterdir())
                                                    and not (target / "README.md").exists())):
        print(f"{target}: exists and is not a pareto results folder (expected a new folder "
              "or one holding README.md)", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    memo: dict = {}
    fronts = []
    for sw in ps.sweeps:
        t1 = time.perf_counter()
        fr = make_front(sw, solve_sweep(spec, sw, ps.fallback_starts, memo))
        fronts.append(fr)
        print(f"{sw.name}: {_counts(fr).replace('**', '')} ({time.perf_counter() - t1:.1f} s)",
              flush=True)
    empty = [f.sweep.name for f in fronts if not f.validated()]
    if empty:
        print(f"{spec_path}: sweep(s) {', '.join(empty)} produced no validated point; "
              f"{out}/pareto/ left as it was", file=sys.stderr)
        return 1
    timing = {"total_s": time.perf_counter() - t0, "solves": len(memo)}
    write_pareto(spec, fronts, target, timing)
    print(f"wrote {out}/pareto/ ({timing['total_s']:.0f} s in all, {len(memo)} distinct solves)")
    return 0

"""Fronts of a sweep: dominance, the knee, and where the published designs lie.

Judge layer: numpy and the independent analysis only, no solver.  A point
(:class:`Solve`) carries whatever validated result the solver produced.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hsttune.judge.analysis import Metrics
from hsttune.judge.fmt import fmt
from hsttune.judge.validate import validate
from hsttune.model.designs import published
from hsttune.spec.specfile import Spec
from hsttune.spec.sweeps import UNCERTAINTY_SCALE, Sweep, point_spec

ON_FRONT_REL = 0.02  # a published design within 2 % of the front's span is "on" it
SAME_DESIGN_REL = 1e-6  # two points whose parameters all agree to this are one design


@dataclass
class Solve:
    """One point's solve: the validated tune result (None if none) and how it got there."""

    value: float
    result: Any  # hsttune.solve.tuner.TuneResult with success True, or None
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


# --------------------------------------------------------------------------
# metrics, dominance, knee
# --------------------------------------------------------------------------

def metric(m: Metrics | dict, name: str) -> float:
    """A scalar metric from a :class:`Metrics` or its ``to_json()`` dict."""
    # a Metrics' fields read as they are (its to_json() is not built: ~1 ms a call)
    get = (lambda k: getattr(m, k)) if isinstance(m, Metrics) else m.__getitem__
    if name == "attenuation_worst_db":
        return min((_num(v) for v in get("attenuation_db").values()), default=float("nan"))
    return _num(get(name))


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
        return sorted(pts, key=lambda s: xy_of(self.sweep, s.result.validation.metrics,
                                               s.value)[0])

    def dominated(self) -> list[Solve]:
        return [s for s, f, d in zip(self.validated(), self.on_front, self.dup_of)
                if not f and d is None]

    def duplicates(self) -> list[tuple[Solve, float]]:
        return [(s, d) for s, d in zip(self.validated(), self.dup_of) if d is not None]

    def dropped(self) -> list[Solve]:
        return [s for s in self.solves if not s.ok]


def xy_of(sweep: Sweep, m: Metrics | dict, value: float = float("nan")) -> tuple[float, float]:
    """The point's two axes; ``value``: the swept value (the uncertainty-size axis)."""
    return tuple(value if a.metric == UNCERTAINTY_SCALE else metric(m, a.metric)
                 for a in (sweep.x, sweep.y))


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
    xy = np.array([xy_of(sweep, s.result.validation.metrics, s.value)
                   for s in val]).reshape(-1, 2)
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
        parts.append(f"at its {sweep.x.metric} {fmt(p[0])}{ux} the front has {sweep.y.metric} "
                     f"{fmt((q[1] - dy) * sy)}{uy}, {fmt(abs(dy))}{uy} "
                     f"{'better' if dy > 0 else 'worse'} than its {fmt(p[1])}{uy}")
    if np.isfinite(dx):
        parts.append(f"at its {sweep.y.metric} {fmt(p[1])}{uy} the front has {sweep.x.metric} "
                     f"{fmt((q[0] - dx) * sx)}{ux}, {fmt(abs(dx))}{ux} "
                     f"{'better' if dx > 0 else 'worse'} than its {fmt(p[0])}{ux}")
    for pts, verb in ((by, "dominated by"), (of, "dominates")):
        if pts:
            f = min(pts, key=lambda f: abs(f[0] - q[0]))  # the one nearest in x
            parts.append(f"{verb} {len(pts)} front point{'s' * (len(pts) > 1)}, e.g. "
                         f"({fmt(f[0] * sx)}{ux}, {fmt(f[1] * sy)}{uy})")
    return Placement(status, float(dy * sy) if np.isfinite(dy) else np.nan,
                     float(dx * sx) if np.isfinite(dx) else np.nan, len(by), len(of),
                     "; ".join(parts) or "no comparable front point")


def _unit(name: str) -> str:
    for suffix, u in (("_db", " dB"), ("_deg", " deg"), ("_hz", " Hz"), ("_arcsec", " arcsec"),
                      ("_nm", " N m"), ("_s", " s")):
        if name.endswith(suffix):
            return u
    return ""


def published_fails(spec: Spec, sweep: Sweep) -> dict[str, list[str]]:
    """Requirements other than the swept one that each published design fails."""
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



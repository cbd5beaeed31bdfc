"""Sweep schema of a spec's ``[pareto]`` section: which bound, which values, which axes.

Declared data only (see ``specs/classical.toml`` for the format, commented);
solving a sweep is :mod:`hsttune.solve.sweeps`, its front :mod:`hsttune.judge.front`.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass
from typing import Any

import numpy as np

from hsttune.spec.reader import Reader
from hsttune.spec.requirements import Objective
from hsttune.spec.specfile import REQ_FIELDS, UNIT_ALIASES, Spec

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
    "uncertainty_scale": "size of the uncertainty set (fraction of every range)",
}
DERIVED = {"attenuation_worst_db"}
# the swept size of an uncertainty-size sweep (bound = "uncertainty.scale"): a property of
# the point's spec, not of its design (published designs have none)
UNCERTAINTY_SCALE = "uncertainty_scale"

# The scalar metrics of the independent analysis a front axis may name
# (``hsttune.judge.analysis.Metrics``' float fields; a test keeps them equal).
SCALAR_METRICS = (
    "bandwidth_hz", "phase_margin_deg", "phase_margin_hz", "gain_margin_db", "gain_margin_hz",
    "lower_gain_margin_db", "lower_gain_margin_hz", "ms_db", "mt_db", "disk_alpha",
    "disk_gain_margin_db", "disk_phase_margin_deg", "suppression_db", "suppression_hz",
    "wt_hinf", "max_pole_real", "peak_pointing_arcsec", "residual_after_150s_arcsec",
    "settle_below_req_s", "peak_torque_nm", "transient_energy_arcsec2_s",
)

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
    # start 1 resumes the neighbour's other branch (TuneResult.branch) instead of a spread draw
    branch: bool = False

    @property
    def bound(self) -> str:
        return f"{self.requirement}.{self.field}"


@dataclass(frozen=True)
class ParetoSpec:
    sweeps: tuple[Sweep, ...]
    fallback_starts: int


def metric_names() -> set[str]:
    """Scalar metrics a front axis may name."""
    return set(SCALAR_METRICS) | DERIVED | {UNCERTAINTY_SCALE}


def parse_pareto(spec: Spec) -> ParetoSpec:
    """Validate ``spec.pareto`` (raises :class:`SpecError`, one line)."""
    r = Reader(spec.path)
    d = spec.pareto
    if not d:
        raise r.fail("pareto", "missing (expected a [pareto] table with [pareto.sweeps.NAME])")
    r.check_keys(d, {"sweeps", "fallback_starts", "keep_soft", "starts", "branch"}, "pareto.")
    starts = r.num(d, "starts", "pareto.", 1, integer=True, lo=1, hi=1000)
    branch = r.boolean(d, "branch", "pareto.", False)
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
            raise r.fail(w, "is not a file-name-safe name "
                            "(expected lower-case letters, digits, - _)")
        if not isinstance(s, dict):
            raise r.fail(w, f"is {s!r} (expected a table)")
        r.check_keys(s, {"title", "bound", "range", "points", "spacing", "values", "x", "y",
                         "objective", "keep_soft", "starts", "branch"}, w + ".")
        req_name, fld = _bound(r, s, w, reqs, spec)
        values = _values(r, s, w, reqs.get(req_name), fld)
        x, y = (_axis(r, s, k, w) for k in ("x", "y"))
        if x.metric == y.metric:
            raise r.fail(w + ".y", f"is the same metric as x ({x.metric}) "
                                   "(expected two objectives)")
        obj = r.string(s, "objective", w + ".", spec.objective.kind, ("min_ms", "min_wt", "none"))
        n = r.num(s, "starts", w + ".", starts, integer=True, lo=1, hi=1000)
        carry = r.boolean(s, "branch", w + ".", branch)
        if carry and n < 2:
            raise r.fail(w + ".branch", "is true with starts = 1 (expected starts >= 2: start 1 "
                                        "carries the other branch)")
        out.append(Sweep(name, r.string(s, "title", w + ".", name), req_name, fld, values, x, y,
                         obj, r.boolean(s, "keep_soft", w + ".", keep_soft), n, carry))
    return ParetoSpec(tuple(out), fb)


def _bound(r: Reader, s: dict, w: str, reqs: dict, spec: Spec) -> tuple[str, str]:
    b = r.string(s, "bound", w + ".")
    req_name, _, fld = b.partition(".")
    if b == "uncertainty.scale":
        if spec.uncertainty is None:
            raise r.fail(w + ".bound", "'uncertainty.scale' needs an [uncertainty] section")
        return req_name, fld
    if req_name not in reqs:
        raise r.fail(w + ".bound", f"{b!r} names no requirement of this spec "
                                   f"(expected REQUIREMENT.FIELD with one of {', '.join(reqs)})")
    kind = reqs[req_name].kind
    if not spec.plant.is_hst:  # the plant's unit names (max_u, max_y2_s) for the same bound
        fld = UNIT_ALIASES.get(kind, {}).get(fld, fld)
    numeric = [k for k, how in REQ_FIELDS[kind].items() if isinstance(how, dict)]
    if fld not in numeric:
        raise r.fail(w + ".bound", f"{b!r} is not a numeric field of {reqs[req_name].kind} "
                                   "(expected one of "
                                   f"{', '.join(req_name + '.' + k for k in numeric)})")
    return req_name, fld


def _values(r: Reader, s: dict, w: str, req: Any, fld: str) -> tuple[float, ...]:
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
    if req is None:  # uncertainty.scale
        bad = [v for v in vals if not 0.0 <= v <= 2.0]
        if bad:
            raise r.fail(w + (".values" if "values" in s else ".range"),
                         f"reaches uncertainty.scale = {bad[0]:g} (expected 0 to 2)")
        return tuple(vals)
    rule, where = REQ_FIELDS[req.kind][fld], w + (".values" if "values" in s else ".range")
    for v in vals:  # each value must be a legal value of the field itself
        name = f"{req.name}.{fld} = {v:g}"
        if rule.get("positive") and v <= 0:
            raise r.fail(where, f"reaches {name} (expected positive values)")
        if "lo" in rule and v < rule["lo"]:
            raise r.fail(where, f"reaches {name} (expected >= {rule['lo']:g})")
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


def _axis(r: Reader, s: dict, key: str, w: str) -> Axis:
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
    constraint; ``uncertainty.scale``: the set's size); the other soft
    requirements, weighted shortfalls added to the objective, are dropped
    unless ``sweep.keep_soft``, so that the front trades the objective alone
    against the swept bound.  The objective is the sweep's.
    """
    reqs = []
    if sweep.bound == "uncertainty.scale":
        reqs = [q for q in spec.requirements if q.hard or sweep.keep_soft]
        unc = dataclasses.replace(spec.uncertainty, scale=float(value))
        return dataclasses.replace(spec, requirements=tuple(reqs), uncertainty=unc,
                                   objective=Objective(sweep.objective))
    for q in spec.requirements:
        if q.name == sweep.requirement:
            reqs.append(dataclasses.replace(q, **{sweep.field: float(value)}, hard=True))
        elif q.hard or sweep.keep_soft:
            reqs.append(q)
    return dataclasses.replace(spec, requirements=tuple(reqs), objective=Objective(sweep.objective))



"""Spec files: TOML under ``specs/`` -> a frozen, validated :class:`Spec`.

Every error is one line ``FILE: KEY: what is wrong (expected ...)``; unknown
keys suggest the nearest valid one.  See ``specs/classical.toml`` for the
format, commented.
"""

from __future__ import annotations

import json
import re

import numpy as np
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hsttune.model.blocks import BLOCK_KINDS
from hsttune.model.discrete import Implementation
from hsttune.spec.reader import Reader, SpecError, read_text, text_hash
from hsttune.model.plant import SAMPLE_PERIOD_S, hst_plant
from hsttune.spec.plantspec import (NO_SCENARIO_ON_DATA, parse_implementation, parse_plant,
                                    parse_scenario, plant_checks, transient_checks,
                                    requirement_refusal)
from hsttune.spec.uncertainty import UncertaintySpec, parse_uncertainty
from hsttune.spec.requirements import REQUIREMENT_TYPES, Objective, Requirement

NYQUIST_HZ = 0.5 / SAMPLE_PERIOD_S
MIN_PARAM_HZ = 1e-6  # a block's frequency: the grids' own floor (grid.f_min_hz)
MAX_PARAM = 1e6  # a gain, damping ratio or FIR coefficient: |value| within it
MIN_PARAM = 1e-12  # ... and 0 or at least this size (kp = 1e-300: every start faulted)
FREQ_KEYS_NYQUIST = ("f_zero_hz", "f_pole_hz", "f_hz")  # controller frequencies


@dataclass(frozen=True)
class Param:
    """One controller parameter (lmfit-style record)."""

    name: str  # "<block label>.<parameter>"
    init: float
    lower: float
    upper: float
    free: bool = True
    scale: str = "log"  # "log" or "linear": the optimizer's variable


@dataclass(frozen=True)
class BlockSpec:
    kind: str
    label: str
    params: tuple[Param, ...]


@dataclass(frozen=True)
class GridSpec:
    f_min_hz: float = 1e-3
    f_max_hz: float = 100.0
    n_log: int = 200
    n_per_mode: int = 15
    mode_halfwidth_zeta: float = 6.0


@dataclass(frozen=True)
class SolverSpec:
    starts: int = 6
    seed: int = 0
    max_iter: int = 300
    refine_rounds: int = 4
    tol: float = 1e-7
    perturb: float = 0.25  # multi-start: log-normal spread around the initial values
    # stop the multi-start once this many validated starts reach the best
    # objective within agree_tol_db (0: run every start)
    agree: int = 0
    agree_tol_db: float = 0.01
    # a start that validates nothing is re-solved by relax-and-tighten continuation
    continuation: bool = True
    # each NLP solve tries SQP (qpOASES, limited-memory Hessian) first, Ipopt after it
    sqp_first: bool = True
    sqp_max_iter: int = 150
    # an unstable start is first stabilized (hsttune.solve.stabilize), then solved
    stabilize: bool = True
    # wall-time bound of one Ipopt solve (s): on a robust NLP whose SQP failed, Ipopt's
    # fallback has spent over 35 min in MUMPS (README, "Speed"); a solve stopped at the
    # bound ends Maximum_WallTime_Exceeded and the judge decides on its last iterate
    ipopt_max_wall_s: float = 120.0


@dataclass(frozen=True)
class Spec:
    name: str
    path: str
    sha256: str
    description: str
    delay: str
    blocks: tuple[BlockSpec, ...]
    requirements: tuple[Requirement, ...]
    objective: Objective
    grid: GridSpec
    solver: SolverSpec
    pareto: dict = field(default_factory=dict)
    uncertainty: UncertaintySpec | None = None
    # how the flight computer runs K: 40 Hz, 8 ms, matched sections, float32 (HST)
    implementation: Implementation = field(default_factory=Implementation)
    # sha256 of the spec's data without [pareto] (canonical JSON; comments and
    # sweep edits do not change it) and of the plant's data files: what design.json depends on
    design_sha256: str = ""
    # [plant]: the HST model (default) or a plant given as data (hsttune.model.lti)
    plant: Any = field(default_factory=hst_plant)
    plant_description: str = "HST pitch axis, eq. (1) with Table 1"
    # what the spec's reader noticed but did not refuse (printed by the CLI, in the report)
    warnings: tuple[str, ...] = ()
    # [scenario]: the time-domain input (hsttune.model.scenario.Scenario); None: eq. (9)
    scenario: Any = None

    @property
    def is_hst(self) -> bool:
        """The plant is the HST's: eq. (9), the published designs and Table 1 apply."""
        return bool(getattr(self.plant, "is_hst", False))

    @property
    def disturbance_hz(self) -> tuple[float, ...] | None:
        """The attenuation requirements' frequencies (the analysis reports at them), or
        None without one (the HST's eq. (3) then)."""
        f = [x for r in self.requirements if r.kind == "attenuation" for x in r.f_hz]
        return tuple(dict.fromkeys(f)) if f else None

    @property
    def params(self) -> tuple[Param, ...]:
        return tuple(p for b in self.blocks for p in b.params)

    @property
    def free(self) -> tuple[Param, ...]:
        return tuple(p for p in self.params if p.free)

    def at_bounds(self, values: dict[str, float], rel: float = 1e-6) -> dict[str, str]:
        """Free parameters that end at a bound (lmfit's flag): name -> "lower" / "upper"."""
        out = {}
        for p in self.free:
            v = values.get(p.name, p.init)
            for side, b in (("lower", p.lower), ("upper", p.upper)):
                near = (abs(np.log(v / b)) <= rel if p.scale == "log" and v > 0
                        else abs(v - b) <= rel * max(p.upper - p.lower, abs(b), 1e-300))
                if near:
                    out[p.name] = side
        return out

    def controller(self, values: dict[str, float] | None = None):
        """The controller at the initial values, or at ``values`` by name."""
        from hsttune.model.blocks import Block, Controller

        k = Controller(tuple(Block(b.kind, {p.name.split(".", 1)[1]: p.init for p in b.params},
                                   b.label) for b in self.blocks))
        return k.with_values(values) if values else k


def _param(r: Reader, kind: str, label: str, name: str, d: Any, where: str,
           nyquist_hz: float = NYQUIST_HZ) -> Param:
    full = f"{label}.{name}"
    if isinstance(d, (int, float)) and not isinstance(d, bool):
        d = {"value": d}
    if not isinstance(d, dict):
        raise r.fail(where, f"is {d!r} (expected a number or a table with init/lower/upper)")
    r.check_keys(d, {"init", "lower", "upper", "free", "value", "scale"}, where + ".")
    if "value" in d:
        if any(k in d for k in ("init", "lower", "upper")) or d.get("free", False):
            raise r.fail(where, "a fixed 'value' excludes init/lower/upper/free "
                                "(expected one form)")
        v = r.num(d, "value", where + ".")
        p = Param(full, v, v, v, False, "linear")
    else:
        init = r.num(d, "init", where + ".")
        lower = r.num(d, "lower", where + ".")
        upper = r.num(d, "upper", where + ".")
        if lower > upper:
            raise r.fail(where + ".lower", f"{lower:g} is above upper {upper:g} "
                                           "(expected lower <= upper)")
        if not lower <= init <= upper:
            raise r.fail(where + ".init", f"{init:g} is outside [{lower:g}, {upper:g}] "
                                          "(expected within bounds)")
        free = r.boolean(d, "free", where + ".", True)
        scale = r.string(d, "scale", where + ".", "log" if lower > 0 else "linear",
                         ("log", "linear"))
        if scale == "log" and lower <= 0:
            raise r.fail(where + ".scale", "log scale needs lower > 0 "
                                           "(expected scale = \"linear\")")
        p = Param(full, init, lower, upper, free, scale)
    if name.endswith("_hz") or name.startswith("f_"):
        if p.lower <= 0:
            raise r.fail(where, f"frequency {p.lower:g} Hz is not positive (expected > 0)")
        if p.lower < MIN_PARAM_HZ:  # 1e-200 Hz: a ZeroDivisionError inside the block's zpk
            raise r.fail(where, f"frequency {p.lower:g} Hz is below {MIN_PARAM_HZ:g} Hz "
                                f"(expected at least {MIN_PARAM_HZ:g} Hz, the grids' floor)")
        if name in FREQ_KEYS_NYQUIST and p.upper >= nyquist_hz:
            raise r.fail(where, f"frequency {p.upper:g} Hz is at or above the {nyquist_hz:g} Hz "
                                f"Nyquist frequency of the {2 * nyquist_hz:g} Hz loop "
                                "(expected below it)")
    elif max(abs(p.lower), abs(p.upper)) > MAX_PARAM:  # 1e308: inf or NaN in the loop
        v = max((p.lower, p.upper), key=abs)
        raise r.fail(where, f"{v:g} is beyond +-{MAX_PARAM:g} "
                            "(expected a gain, damping ratio or coefficient within it)")
    elif any(0 < abs(v) < MIN_PARAM for v in (p.lower, p.init, p.upper)):  # 1e-300: NaN rows
        v = min((v for v in (p.lower, p.init, p.upper) if v), key=abs)
        raise r.fail(where, f"{v:g} is below {MIN_PARAM:g} in size (expected 0 or a gain, "
                            "damping ratio or coefficient of at least that size)")
    if name == "kd" and p.free is False and p.init == 0.0 and kind == "pid":
        return p  # a PI: the derivative fixed at 0
    if name in ("kp", "kd") and p.lower <= 0:
        raise r.fail(where, f"gain {p.lower:g} is not positive (expected > 0)")
    return p


def _blocks(r: Reader, data: dict, nyquist_hz: float = NYQUIST_HZ) -> tuple[BlockSpec, ...]:
    raw = data.get("blocks")
    if not isinstance(raw, list) or not raw:
        raise r.fail("blocks", "missing or empty (expected [[blocks]] tables)")
    out, labels = [], set()
    for i, b in enumerate(raw):
        where = f"blocks[{i}]"
        if not isinstance(b, dict):
            raise r.fail(where, f"is {b!r} (expected a table)")
        r.check_keys(b, {"kind", "label", "params"}, where + ".")
        kind = r.string(b, "kind", where + ".", choices=[k for k in BLOCK_KINDS])
        label = r.string(b, "label", where + ".", f"{kind}{i}")
        if "." in label or not label:
            raise r.fail(where + ".label", f"is {label!r} (expected a non-empty name without dots)")
        if label in labels:
            raise r.fail(where + ".label", f"{label!r} is used twice (expected unique labels)")
        labels.add(label)
        params = r.table(b, "params", where + ".", required=True)
        names = BLOCK_KINDS[kind].params
        r.check_keys(params, set(names), where + ".params.")
        for n in names:
            if n not in params:
                raise r.fail(f"{where}.params.{n}", f"missing (expected parameter of {kind})")
        out.append(BlockSpec(kind, label, tuple(
            _param(r, kind, label, n, params[n], f"{where}.params.{n}", nyquist_hz)
            for n in names)))
    return tuple(out)


# Bounds beyond which a requirement stops being a meaningful row of the NLP
# (the hostile runs of issue 15: PM or GM of 1e-300, min_db -1e308 turned it into NaN)
_DB = "a level in dB within what a loop gain can be"
REQ_FIELDS = {
    "margins": {"pm_deg": dict(positive=True, lo=1.0, hi=89.999,
                               why="a phase margin in (1, 90) deg: below 1 deg the Nichols "
                                   "margin row is ill-conditioned"),
                "gm_db": dict(positive=True, lo=0.5, hi=40.0,
                              why="a gain margin in dB a loop can have"),
                "gm_up_db": dict(positive=True, lo=0.5, hi=40.0,
                                 why="a gain margin in dB a loop can have"),
                "gm_low_db": dict(positive=True, lo=0.5, hi=40.0,
                                  why="a gain margin in dB a loop can have")},
    "bandwidth": {"target_hz": dict(positive=True, below=NYQUIST_HZ),
                  "tol_hz": dict(positive=True), "f_top_hz": dict(positive=True, below=NYQUIST_HZ)},
    "rolloff": {"band_hz": "band", "min_db": dict(lo=-100.0, hi=200.0, why=_DB)},
    "attenuation": {"f_hz": "list", "rel_band": dict(positive=True, hi=0.5),
                    "min_db": dict(lo=-100.0, hi=300.0, why=_DB), "reference": "str"},
    "low_frequency_gain": {"f_hz": dict(positive=True, lo=1e-6, below=NYQUIST_HZ,
                                        why="a frequency above the grids' 1e-6 Hz floor"),
                           "min_db": dict(lo=-100.0, hi=400.0, why=_DB)},
    "sensitivity": {"max_db": dict(positive=True, hi=100.0, why=_DB), "which": "str"},
    "transient": {"max_arcsec2_s": dict(positive=True, lo=1e-15, hi=1e9,
                                        why="a transient energy the 200 s run can show")},
    "torque": {"max_nm": dict(positive=True, hi=1e6, why="a wheel torque")},
    "pointing": {"max_peak_arcsec": dict(positive=True), "max_settle_s": dict(positive=True)},
    "settling": {"threshold": dict(positive=True), "after_s": dict(lo=0.0)},
}
# off the HST the HST's unit names are wrong: the same bounds under the plant's own
# units (u and y): alias -> field
UNIT_ALIASES = {"torque": {"max_u": "max_nm"}, "transient": {"max_y2_s": "max_arcsec2_s"}}
# fields whose defaults are the HST's (the paper's 1.5 Hz crossover, 10-16 Hz telescope
# modes, 0.12/0.66 Hz disturbances, ...): off the HST a bare requirement took them silently
HST_DEFAULTS = {"bandwidth": ("target_hz",), "rolloff": ("band_hz", "min_db"),
                "attenuation": ("f_hz", "min_db"), "low_frequency_gain": ("f_hz", "min_db")}


def _requirements(r: Reader, data: dict, nyquist_hz: float = NYQUIST_HZ,
                  hst: bool = True, scenario=None) -> tuple[Requirement, ...]:
    NYQUIST_HZ = nyquist_hz  # noqa: N806  (the checks below: this spec's Nyquist frequency)
    reqs = r.table(data, "requirements", "", required=True)
    if not reqs:
        raise r.fail("requirements", "empty (expected at least one requirement)")
    out = []
    for name, d in reqs.items():
        where = f"requirements.{name}"
        if not isinstance(d, dict):
            raise r.fail(where, f"is {d!r} (expected a table)")
        kind = r.string(d, "type", where + ".", choices=list(REQUIREMENT_TYPES))
        why = requirement_refusal(kind, hst, scenario)
        if why:
            raise r.fail(where + ".type", why)
        fields = REQ_FIELDS[kind]
        alias = {} if hst else UNIT_ALIASES.get(kind, {})
        r.check_keys(d, {"type", "hard", "weight", "robust", *fields, *alias}, where + ".")
        for a, f in alias.items():
            if a in d and f in d:
                raise r.fail(f"{where}.{a}", f"and {f} are the same bound (expected one of them)")
        kw: dict[str, Any] = {"name": name, "hard": r.boolean(d, "hard", where + ".", True),
                              "weight": r.num(d, "weight", where + ".", 1.0, positive=True,
                                              hi=1e4, why="a soft goal's weight next to the "
                                              "objective's dB; larger only stalls the solver"),
                              "robust": r.boolean(d, "robust", where + ".", True)}
        for f in HST_DEFAULTS.get(kind, ()) if not hst else ():
            if f not in d:
                default = getattr(REQUIREMENT_TYPES[kind], f)
                raise r.fail(f"{where}.{f}", f"missing (expected a value for this plant: the "
                                             f"default, {default}, is the HST's)")
        if kind == "pointing" and not {"max_peak_arcsec", "max_settle_s"} & d.keys():
            raise r.fail(where, "has no bound (expected max_peak_arcsec or max_settle_s)")
        for f, how in fields.items():
            f_in = next((a for a, ff in alias.items() if ff == f and a in d), f)  # its key
            if f_in not in d:
                continue
            if how == "band":
                lo, hi = r.numlist(d, f, where + ".", n=2)
                if lo >= hi:
                    raise r.fail(f"{where}.{f}", f"[{lo:g}, {hi:g}] is empty or reversed "
                                                 "(expected [low, high] with low < high)")
                if hi >= NYQUIST_HZ:
                    raise r.fail(f"{where}.{f}", f"{hi:g} Hz is at or above the {NYQUIST_HZ:g} Hz "
                                                 "Nyquist frequency (expected below it)")
                kw[f] = (lo, hi)
            elif how == "list":
                kw[f] = r.numlist(d, f, where + ".")
                for x in kw[f]:
                    if x >= NYQUIST_HZ:
                        raise r.fail(f"{where}.{f}", f"{x:g} Hz is at or above the {NYQUIST_HZ:g} "
                                                     "Hz Nyquist frequency (expected below it)")
            elif how == "str":
                choices = {"reference": (["original", "classical-pid", "classical", "hinf",
                                          "open_loop"] if hst else ["open_loop"]),
                           "which": ["S", "T"]}[f]
                kw[f] = r.string(d, f, where + ".", choices=choices)
            else:
                if how.get("below") is not None:
                    how = {**how, "below": nyquist_hz}
                kw[f] = r.num(d, f_in, where + ".", **how)
        if kind == "attenuation" and not hst:
            kw.setdefault("reference", "open_loop")
        if kind == "margins" and "gm_db" not in d and ("gm_up_db" in kw or "gm_low_db" in kw):
            up, low = kw.get("gm_up_db", 5.0), kw.get("gm_low_db", 5.0)
            kw.update(gm_db=min(up, low), gm_up_db=up, gm_low_db=low)
        req = REQUIREMENT_TYPES[kind](**kw)
        if kind == "bandwidth":
            if req.tol_hz >= req.target_hz:
                raise r.fail(f"{where}.tol_hz", "is not below target_hz "
                                                "(expected a window above 0 Hz)")
            if req.f_top_hz <= req.target_hz + req.tol_hz:
                raise r.fail(f"{where}.f_top_hz", "is not above target_hz + tol_hz "
                                                  "(expected above)")
        out.append(req)
    return tuple(out)


def parse_spec(text: str, path: str = "<spec>") -> Spec:
    """Validate TOML text into a :class:`Spec` (raises :class:`SpecError`)."""
    r = Reader(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SpecError(f"{path}: (file): not valid TOML: {e} (expected TOML text)") from None
    r.check_keys(data, {"name", "description", "plant", "blocks", "requirements", "objective",
                        "grid", "solver", "pareto", "uncertainty", "implementation",
                        "scenario"}, "")
    name = r.string(data, "name", "", Path(path).stem)
    if not re.fullmatch(r"[A-Za-z0-9_][A-Za-z0-9._-]*", name) or name in (".", ".."):
        raise r.fail("name", f"is {name!r} (expected a folder name: letters, digits, . _ -)")
    plant_t = r.table(data, "plant", "")
    grid = _grid(r, data)
    base = Path(path).parent
    ps = parse_plant(r, plant_t, base, (grid.f_min_hz, grid.f_max_hz))
    hst = ps.plant.is_hst
    delay = ps.delay
    impl_t = r.table(data, "implementation", "")
    if impl_t and not ps.plant.has_ss:
        raise r.fail("implementation", "no realization is judged on frd data (expected no "
                                       "[implementation] with this plant)")
    impl, impl_note = parse_implementation(r, impl_t, hst, delay, grid.f_max_hz)
    nyq = 0.5 / impl.sample_s if ps.plant.has_ss else float("inf")  # data: no realization
    blocks = _blocks(r, data, nyq)
    scenario = parse_scenario(r, r.table(data, "scenario", ""), impl.sample_s)
    if scenario is not None and not ps.plant.has_ss:
        raise r.fail("scenario", NO_SCENARIO_ON_DATA)
    reqs = _requirements(r, data, nyq, hst, scenario)
    obj = r.table(data, "objective", "")
    r.check_keys(obj, {"type"}, "objective.")
    objective = Objective(r.string(obj, "type", "objective.", "min_ms",
                                   ("min_ms", "min_wt", "none")))
    warnings = plant_checks(r, ps.plant, blocks, reqs, grid, impl, objective)
    warnings += transient_checks(blocks, reqs, scenario, hst)
    warnings += (impl_note,) if impl_note and ps.plant.has_ss else ()
    solver = _solver(r, data)
    pareto = r.table(data, "pareto", "")
    unc_t = r.table(data, "uncertainty", "")
    if unc_t and not hst:
        raise r.fail("uncertainty", "the uncertainty sets perturb the HST's modes (expected "
                                    "no [uncertainty] with this plant)")
    unc = parse_uncertainty(r, unc_t, len(hst_plant().f_modes_hz))
    payload = {k: v for k, v in data.items() if k != "pareto"}
    if ps.data_sha256:  # the plant's data files: a changed CSV/.npz makes design.json stale
        payload["plant_data_sha256"] = ps.data_sha256
    design = json.dumps(payload, sort_keys=True, default=str)
    return Spec(name, path, text_hash(text), r.string(data, "description", "", ""), delay,
                blocks, reqs, objective, grid, solver, pareto, unc, impl, text_hash(design),
                ps.plant, ps.description, warnings, scenario)


def _grid(r: Reader, data: dict) -> GridSpec:
    g = r.table(data, "grid", "")
    r.check_keys(g, set(GridSpec.__dataclass_fields__), "grid.")
    d0 = GridSpec()
    grid = GridSpec(
        r.num(g, "f_min_hz", "grid.", d0.f_min_hz, positive=True, lo=1e-6,
              why="below, the rigid body's 1/s^2 overflows the NLP's rows"),
        r.num(g, "f_max_hz", "grid.", d0.f_max_hz, positive=True, hi=1e3,
              why="beyond 1 kHz a 40 Hz loop has nothing to constrain"),
        r.num(g, "n_log", "grid.", d0.n_log, integer=True, lo=20, hi=5000,
              why="solve time grows superlinearly beyond ~4000 points (results/bench.md)"),
        r.num(g, "n_per_mode", "grid.", d0.n_per_mode, integer=True, lo=3, hi=200,
              why="points per resonance beyond which nothing is resolved better"),
        r.num(g, "mode_halfwidth_zeta", "grid.", d0.mode_halfwidth_zeta, positive=True))
    if grid.f_min_hz >= grid.f_max_hz:
        raise r.fail("grid.f_min_hz", "is not below f_max_hz (expected f_min_hz < f_max_hz)")
    return grid


def _solver(r: Reader, data: dict) -> SolverSpec:
    s = r.table(data, "solver", "")
    r.check_keys(s, set(SolverSpec.__dataclass_fields__), "solver.")
    s0 = SolverSpec()
    solver = SolverSpec(
        r.num(s, "starts", "solver.", s0.starts, integer=True, lo=1, hi=1000),
        r.num(s, "seed", "solver.", s0.seed, integer=True, lo=0),
        r.num(s, "max_iter", "solver.", s0.max_iter, integer=True, lo=1, hi=100000),
        r.num(s, "refine_rounds", "solver.", s0.refine_rounds, integer=True, lo=0, hi=50),
        r.num(s, "tol", "solver.", s0.tol, positive=True),
        r.num(s, "perturb", "solver.", s0.perturb, lo=0.0, hi=5.0),
        r.num(s, "agree", "solver.", s0.agree, integer=True, lo=0, hi=1000),
        r.num(s, "agree_tol_db", "solver.", s0.agree_tol_db, positive=True),
        r.boolean(s, "continuation", "solver.", s0.continuation),
        r.boolean(s, "sqp_first", "solver.", s0.sqp_first),
        r.num(s, "sqp_max_iter", "solver.", s0.sqp_max_iter, integer=True, lo=1, hi=100000),
        r.boolean(s, "stabilize", "solver.", s0.stabilize),
        r.num(s, "ipopt_max_wall_s", "solver.", s0.ipopt_max_wall_s, positive=True))
    return solver


def load_spec(path: str | Path) -> Spec:
    """Read and validate a spec file (raises :class:`SpecError`, one line).

    Examples
    --------
    >>> from hsttune import load_spec
    >>> spec = load_spec("specs/classical.toml")
    >>> spec.name, [p.name for p in spec.free][:2]
    ('classical', ['pid.kp', 'pid.ki'])
    """
    return parse_spec(read_text(path), str(path))


def shipped_spec(name: str) -> Path:
    """The path of a spec shipped with the package (``classical``, ``hinf``, ``robust``):
    package data, so it is there in an installed wheel; ``specs/`` links to them."""
    from importlib import resources
    p = Path(str(resources.files("hsttune.spec") / "data" / f"{name}.toml"))
    if not p.is_file():
        raise SpecError(f"{name}: (name): no shipped spec of that name (expected classical, "
                        "hinf or robust)")
    return p

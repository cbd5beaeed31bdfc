"""``[plant]``: the HST model, or any SISO plant given as data (README, "Plants as data").

Forms (``model = ...``): ``hst`` (eq. 1, the default), ``modal`` (inertia, rigid
body on/off, modes), ``tf`` (num/den, descending powers of s), ``zpk`` (zeros and
poles as ``[re, im]`` pairs, gain), ``ss`` (a, b, c, d inline, or ``file`` = an .npz
with arrays a, b, c, d or a CSV of the block matrix ``[A B; C D]``), ``frd`` (``file``
= a CSV with columns ``f_hz,re,im`` or ``f_hz,mag_db,phase_deg``).  ``disturbance``
(a table in the same forms) is the d->y transfer when d does not enter where u does.
Files are read next to the spec, through the bounded reader.
"""

from __future__ import annotations

import hashlib
import io
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hsttune.model.lti import (FrequencyData, LinearPlant, disturbance_pole_check, from_frd,
                               from_ss, tf_to_ss, zpk_to_tf)
from hsttune.model.plant import (DELAY_MODELS, SAMPLE_PERIOD_S, Plant, StateSpace,
                                 custom_delay_name, delay_model, hst_plant)
from hsttune.model.discrete import DERIVATIVES, METHODS, WORDS, Implementation
from hsttune.model.scenario import DISTURBANCE_HZ
from hsttune.spec.reader import Reader, SpecError, read_bytes

MODELS = ("hst", "modal", "tf", "zpk", "ss", "frd")
_FORM_KEYS = {
    "hst": set(),
    "modal": {"inertia", "rigid", "modes"},
    "tf": {"num", "den"},
    "zpk": {"zeros", "poles", "gain"},
    "ss": {"a", "b", "c", "d", "file"},
    "frd": {"file", "unstable_poles", "integrators"},
}
ANALYSIS_BAND_REL = 0.02  # the analysis's own attenuation band (hsttune.judge.analysis)
MAX_DATA_BYTES = 4 << 20  # a measured response or a model file: 4 MiB at most


@dataclass(frozen=True)
class PlantSpec:
    """The plant of a spec, its delay model's name and a one-line description."""

    plant: Any
    delay: str
    description: str
    # sha256 of each data file read (CSV/.npz), by its name in the spec: design_sha256 covers them
    data_sha256: dict = field(default_factory=dict)


def data_files_sha256(r: Reader, d: dict, base: Path) -> dict:
    """``{file name as written: sha256 of its bytes}`` of the data files ``[plant]`` and
    ``[plant.disturbance]`` read (empty without one: such specs keep their hash)."""
    out = {}
    for where, t in (("plant.", d), ("plant.disturbance.", d.get("disturbance"))):
        if isinstance(t, dict) and isinstance(t.get("file"), str):
            raw = read_bytes(_file(r, t, where, base), "a data file", MAX_DATA_BYTES)
            out[where + t["file"]] = hashlib.sha256(raw).hexdigest()
    return out


def _file(r: Reader, d: dict, where: str, base: Path) -> Path:
    name = r.string(d, "file", where)
    p = Path(name)
    return p if p.is_absolute() else base / p


def _csv_rows(r: Reader, path: Path, where: str) -> tuple[list[str], np.ndarray]:
    """Header and numeric rows of a CSV (``#`` comments allowed)."""
    raw = read_bytes(path, "a CSV file", MAX_DATA_BYTES)
    try:
        text = raw.decode("utf-8-sig")  # a spreadsheet's byte-order mark: not a header
    except UnicodeDecodeError:
        raise SpecError(f"{path}: (file): not UTF-8 text (expected a CSV file)") from None
    lines = [(i, ln.strip()) for i, ln in enumerate(text.splitlines(), start=1)
             if ln.strip() and not ln.lstrip().startswith("#")]  # (line number, text)
    if not lines:
        raise SpecError(f"{path}: (file): empty (expected a CSV file)")
    head = [h.strip() for h in lines[0][1].split(",")]
    rows = []
    for i, ln in lines[1:]:
        try:
            vals = [float(x) for x in ln.split(",")]
        except ValueError:
            raise SpecError(f"{path}: line {i}: {ln[:40]!r} is not numbers "
                            "(expected comma-separated numbers)") from None
        if len(vals) != len(head):
            raise SpecError(f"{path}: line {i}: {len(vals)} values for {len(head)} columns "
                            "(expected one number per column)")
        if not all(np.isfinite(vals)):
            raise SpecError(f"{path}: line {i}: {ln[:40]!r} holds a value that is not finite "
                            "(expected finite numbers)")
        rows.append(vals)
    return head, np.array(rows, dtype=float).reshape(-1, len(head))


def _frd_data(r: Reader, d: dict, where: str, base: Path) -> FrequencyData:
    path = _file(r, d, where, base)
    head, rows = _csv_rows(r, path, where)
    cols = {h: i for i, h in enumerate(head)}
    if {"f_hz", "re", "im"} <= cols.keys():
        v = rows[:, cols["re"]] + 1j * rows[:, cols["im"]]
    elif {"f_hz", "mag_db", "phase_deg"} <= cols.keys():
        v = (10 ** (rows[:, cols["mag_db"]] / 20)
             * np.exp(1j * np.radians(rows[:, cols["phase_deg"]])))
    else:
        raise SpecError(f"{path}: (header): columns {','.join(head)} (expected f_hz,re,im or "
                        "f_hz,mag_db,phase_deg)")
    try:
        p = from_frd(rows[:, cols["f_hz"]], v, "")
    except ValueError as e:
        raise SpecError(f"{path}: (data): {e}") from None
    return p.data


def _matrix(r: Reader, d: dict, key: str, where: str) -> np.ndarray:
    v = d.get(key)
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        v = [[v]]
    if not isinstance(v, list) or not v or not all(isinstance(row, list) for row in v):
        raise r.fail(where + key, f"is {v!r} (expected a matrix: a list of rows)")
    rows = [[r.num({key: x}, key, where) for x in row] for row in v]
    if len({len(row) for row in rows}) != 1:
        raise r.fail(where + key, "rows of different lengths (expected a rectangular matrix)")
    return np.array(rows, dtype=float)


def _ss_file(r: Reader, d: dict, where: str, base: Path) -> StateSpace:
    path = _file(r, d, where, base)
    if path.suffix == ".npz":
        raw = read_bytes(path, "an .npz file", MAX_DATA_BYTES)
        try:
            z = np.load(io.BytesIO(raw), allow_pickle=False)
            a, b, c, dd = (np.atleast_2d(np.asarray(z[k], dtype=float)) for k in "abcd")
        except Exception as e:  # a damaged archive: say so in one line
            raise SpecError(f"{path}: (file): {type(e).__name__} (expected an .npz with "
                            "arrays a, b, c, d)") from None
        return StateSpace(a, b.reshape(-1, 1) if b.shape[0] == 1 and a.shape[0] > 1 else b, c, dd)
    _, m = _csv_rows(r, path, where)
    n = m.shape[0] - 1
    if n < 1 or m.shape[1] != n + 1:
        raise SpecError(f"{path}: (data): a {m.shape[0]} x {m.shape[1]} matrix (expected "
                        "[A B; C D], n + 1 rows and n + 1 columns after the header)")
    return StateSpace(m[:n, :n], m[:n, n:], m[n:, :n], m[n:, n:])


def _pairs(r: Reader, d: dict, key: str, where: str) -> np.ndarray:
    v = d.get(key, [])
    if not isinstance(v, list) or not all(isinstance(x, list) and len(x) == 2 for x in v):
        raise r.fail(where + key, f"is {v!r} (expected a list of [re, im] pairs)")
    return np.array([complex(r.num({key: x[0]}, key, where), r.num({key: x[1]}, key, where))
                     for x in v], dtype=complex)


def _linear(r: Reader, d: dict, where: str, base: Path, f_range: tuple, kind: str,
            disturbance=None) -> LinearPlant:
    """A tf / zpk / ss / frd plant (``disturbance``: its d->y part, already parsed)."""
    ss_d = disturbance.ss_u if isinstance(disturbance, LinearPlant) else None
    data_d = disturbance.data if isinstance(disturbance, LinearPlant) else None
    try:
        if kind == "tf":
            num = r.numlist(d, "num", where, positive=False)
            den = r.numlist(d, "den", where, positive=False)
            g = tf_to_ss(num, den)
            desc = f"G(s) = ({_poly(num)}) / ({_poly(den)})"
        elif kind == "zpk":
            z, p = _pairs(r, d, "zeros", where), _pairs(r, d, "poles", where)
            k = r.num(d, "gain", where)
            g = tf_to_ss(*zpk_to_tf(z, p, k))
            desc = f"G(s) = {k:g} prod(s - z) / prod(s - p), {len(z)} zeros, {len(p)} poles"
        elif kind == "ss":
            if "file" in d:
                if any(x in d for x in "abcd"):
                    raise r.fail(where + "file", "given with a, b, c, d (expected one form)")
                g = _ss_file(r, d, where, base)
                desc = f"state space from {d['file']}, order {g.a.shape[0]}"
            else:
                g = StateSpace(*(_matrix(r, d, k, where) for k in "abc"),
                               _matrix(r, d, "d", where) if "d" in d else np.zeros((1, 1)))
                desc = f"state space, order {g.a.shape[0]}"
        else:  # frd
            data = _frd_data(r, d, where, base)
            n_u = r.num(d, "unstable_poles", where, 0, integer=True, lo=0, hi=100)
            n_i = r.num(d, "integrators", where, 0, integer=True, lo=0, hi=4)
            if ss_d is not None:
                raise r.fail(where + "disturbance", "a state space beside data "
                                                    "(expected frd data for an frd plant)")
            return LinearPlant("frd", f"measured frequency response from {d['file']} "
                               f"({len(data.f_hz)} points, {data.f_hz[0]:g}-{data.f_hz[-1]:g} Hz)",
                               None, None, data, data_d, n_u, n_i,
                               (float(data.f_hz[0]), float(data.f_hz[-1])))
        if data_d is not None:
            raise r.fail(where + "disturbance", "frd data beside a state space "
                                                "(expected the same kind of form)")
        if ss_d is not None:
            try:
                disturbance_pole_check(g, ss_d)
            except ValueError as e:
                raise r.fail(where + "disturbance", f"{e}") from None
        return from_ss(g, kind, desc, f_range, ss_d,
                       channel="d->y" if where.startswith("plant.disturbance") else "u->y")
    except ValueError as e:
        if isinstance(e, SpecError):
            raise
        raise r.fail(where.rstrip(".") or "plant", f"{e}") from None


def _poly(c) -> str:
    n = len(c) - 1
    terms = [f"{x:g}" + (f" s^{n - i}" if n - i > 1 else " s" if n - i == 1 else "")
             for i, x in enumerate(c) if x != 0]
    return " + ".join(terms).replace("+ -", "- ") or "0"


def _modal(r: Reader, d: dict, where: str) -> Plant:
    modes = d.get("modes", [])
    if not isinstance(modes, list):
        raise r.fail(where + "modes", f"is {modes!r} (expected [{{ f_hz, gain, zeta }}, ...])")
    f, k, z = [], [], []
    for i, m in enumerate(modes):
        w = f"{where}modes[{i}]."
        if not isinstance(m, dict):
            raise r.fail(w.rstrip("."), f"is {m!r} (expected a table {{ f_hz, gain, zeta }})")
        r.check_keys(m, {"f_hz", "gain", "zeta"}, w)
        f.append(r.num(m, "f_hz", w, positive=True))
        k.append(r.num(m, "gain", w))
        z.append(r.num(m, "zeta", w, positive=True, hi=1.0, why="a lightly damped mode"))
    rigid = r.boolean(d, "rigid", where, True)
    if not rigid and not f:
        raise r.fail(where + "modes", "empty with rigid = false (expected a plant)")
    return Plant(tuple(f), tuple(k), tuple(z), r.num(d, "inertia", where, 1.0, positive=True),
                 rigid=rigid, name="modal")


def parse_delay(r: Reader, d: dict, default: str, hst: bool) -> str:
    v = d.get("delay", default)
    if isinstance(v, dict):
        w = "plant.delay."
        r.check_keys(v, {"compute_s", "sample_s", "holds"}, w)
        t = r.num(v, "sample_s", w, positive=True, hi=100.0)
        c = r.num(v, "compute_s", w, 0.0, lo=0.0, hi=t, why="a delay within one sample")
        h = r.num(v, "holds", w, 1, integer=True, lo=0, hi=2)
        return custom_delay_name(c, t, h)
    names = [k for k in DELAY_MODELS if hst is False or k != "none"]
    return r.string(d, "delay", "plant.", default, names)


def parse_plant(r: Reader, d: dict, base: Path, f_range: tuple) -> PlantSpec:
    """``[plant]`` -> the plant, the delay model's name and a description."""
    kind = r.string(d, "model", "plant.", "hst", MODELS)
    allowed = {"model", "delay", "disturbance"} | _FORM_KEYS[kind]
    r.check_keys(d, allowed, "plant.")
    if kind == "hst":
        if "disturbance" in d:
            raise r.fail("plant.disturbance", "the HST's disturbance enters with u "
                                              "(expected model = \"modal\" or another form)")
        return PlantSpec(hst_plant(), parse_delay(r, d, "paper", True),
                         "HST pitch axis, eq. (1) with Table 1")
    delay = parse_delay(r, d, "none", False)
    delay_model(delay)
    dist = None
    if "disturbance" in d:
        dd = r.table(d, "disturbance", "plant.")
        dk = r.string(dd, "model", "plant.disturbance.", choices=("tf", "zpk", "ss", "frd"))
        r.check_keys(dd, {"model"} | _FORM_KEYS[dk], "plant.disturbance.")
        dist = _linear(r, dd, "plant.disturbance.", base, f_range, dk)
    if kind == "modal":
        if dist is not None:
            raise r.fail("plant.disturbance", "not with a modal plant (expected the d->y "
                                              "transfer with a tf/zpk/ss plant)")
        p = _modal(r, d, "plant.")
        return PlantSpec(p, delay, f"modal plant: inertia {p.inertia_kg_m2:g}, rigid body "
                                   f"{'on' if p.rigid else 'off'}, {len(p.f_modes_hz)} modes")
    p = _linear(r, d, "plant.", base, f_range, kind, dist)
    desc = p.description + ("; disturbance: its own transfer d->y" if dist is not None else "")
    return PlantSpec(p, delay, desc, data_files_sha256(r, d, base))


HST_ONLY_KINDS = ("transient", "torque", "pointing")  # eq. (9): the HST's scenario
SCENARIO_KINDS_REQ = ("transient", "torque", "settling")  # a [scenario] drives them
NO_SCENARIO_ON_DATA = ("a time response needs a state space (expected no [scenario] with "
                       "frd data)")


def requirement_refusal(kind: str, hst: bool, scenario) -> str | None:
    """Why a requirement of ``kind`` cannot be judged on this plant and scenario (None: it
    can).  One rule for :func:`~hsttune.spec.specfile.parse_spec` and ``with_plant``."""
    if kind == "settling" and scenario is None:
        return ("'settling' is judged on the [scenario]'s time response (expected a "
                "[scenario] section)")
    if not hst and kind in HST_ONLY_KINDS and not (scenario is not None
                                                   and kind in SCENARIO_KINDS_REQ):
        return (f"{kind!r} is judged in the HST's eq. (9) scenario (expected model = \"hst\", "
                "or a [scenario] for transient and torque)")
    return None


def plant_rules(r: Reader, plant, reqs, scenario, uncertainty) -> None:
    """parse_spec's rules for a spec put on ``plant`` (``with_plant``): a [scenario] needs a
    state space, [uncertainty] the HST, each requirement a plant and scenario it can be
    judged on, and off the HST attenuation is relative to the open loop."""
    if scenario is not None and not plant.has_ss:
        raise r.fail("scenario", NO_SCENARIO_ON_DATA)
    if uncertainty is not None and not plant.is_hst:
        raise r.fail("uncertainty", "the uncertainty sets perturb the HST's modes (expected "
                                    "no [uncertainty] with this plant)")
    for q in reqs:
        why = requirement_refusal(q.kind, plant.is_hst, scenario)
        if why:
            raise r.fail(f"requirements.{q.name}.type", why)
        if not plant.is_hst and getattr(q, "reference", "open_loop") != "open_loop":
            raise r.fail(f"requirements.{q.name}.reference", f"{q.reference!r} is a published "
                         "HST design (expected \"open_loop\" on another plant)")


def plant_checks(r: Reader, plant, blocks, reqs, grid, impl, objective) -> tuple[str, ...]:
    """Refuse what a non-HST plant cannot have; warnings for what looks unintended."""
    warnings = []
    if not plant.is_hst:
        if objective.kind == "min_wt":
            raise r.fail("objective.type", "'min_wt' uses the HST's weight of eq. (13) "
                                           "(expected min_ms or none with this plant)")
        if (any(b.kind == "pid_fir" for b in blocks)
                and abs(impl.sample_s - SAMPLE_PERIOD_S) > 1e-12):
            raise r.fail("blocks", "pid_fir's FIR is the 40 Hz HST computer's (expected "
                                   "sample_hz = 40 or a pid block)")
    if not plant.has_ss:
        lo, hi = plant.f_range_hz
        for key, v in (("f_min_hz", grid.f_min_hz), ("f_max_hz", grid.f_max_hz)):
            if not lo * (1 - 1e-9) <= v <= hi * (1 + 1e-9):
                raise r.fail("grid." + key, f"{v:g} Hz is outside the data's {lo:g}-{hi:g} Hz "
                                            "(expected the grid within the measured response)")
        dd = getattr(plant, "data_d", None)
        if dd is not None and (dd.f_hz[0] > lo * (1 + 1e-9) or dd.f_hz[-1] < hi * (1 - 1e-9)):
            raise r.fail("plant.disturbance", f"the data's {dd.f_hz[0]:g}-{dd.f_hz[-1]:g} Hz do "
                                              f"not cover the plant data's {lo:g}-{hi:g} Hz "
                                              "(expected y/d measured where the analysis "
                                              "evaluates it, over the plant's range)")
        for q in reqs:
            f = q.required_hz()
            if q.kind == "attenuation":  # the analysis reports over +-2 % whatever rel_band is
                band = max(q.rel_band, ANALYSIS_BAND_REL)
                f = np.concatenate([f, np.outer(q.f_hz, (1 - band, 1 + band)).ravel()])
            if len(f) and (f.min() < lo * (1 - 1e-9) or f.max() > hi * (1 + 1e-9)):
                raise r.fail(f"requirements.{q.name}", f"needs {f.min():g}-{f.max():g} Hz, "
                                                       f"outside the data's {lo:g}-{hi:g} Hz")
        if any(b.kind == "dipole" for b in blocks):
            raise r.fail("blocks", "a dipole's poles on the imaginary axis with a data plant "
                                   "(expected no dipole: the Nyquist count does not indent them)")
    # a plant whose gain overflows (tf num = 1e308, frd values of 1e308): every start
    # faulted (Invalid_Number_Detected) after pages of warnings; off the samples a little,
    # so that an undamped mode on one does not count
    f = np.geomspace(grid.f_min_hz * (1 + 1.2345e-7), grid.f_max_hz * (1 - 1.2345e-7), 64)
    with np.errstate(all="ignore"):
        g = np.abs(plant.response_normalized(2j * np.pi * f))
    if not np.all(np.isfinite(g) & (g < 1e150) & (g > 1e-150)):
        raise r.fail("plant", f"its response is not finite, or beyond 1e+-150, on the grid's "
                              f"{grid.f_min_hz:g}-{grid.f_max_hz:g} Hz (expected a gain a loop "
                              "can carry)")
    fixed = fixed_dipole_poles_hz(blocks)
    # a free dipole pole (on the j w axis) whose bound is a frequency the NLP evaluates
    # puts an infinite gain on a grid point when it reaches that bound (NaN rows)
    grid_hz = np.concatenate([q.required_hz() for q in reqs] + [
        np.outer(q.f_hz, (1 - q.rel_band, 1, 1 + q.rel_band)).ravel()
        for q in reqs if q.kind == "attenuation"] + [np.array([])])
    for b in blocks:
        for p in b.params:
            if b.kind == "dipole" and p.name.endswith(".f_pole_hz") and p.free:
                for side, v in (("lower", p.lower), ("upper", p.upper)):
                    if np.any(np.isclose(grid_hz, v, rtol=1e-9, atol=0)):
                        raise r.fail(f"blocks.{p.name}", f"its {side} bound {v:g} Hz is a "
                                     "frequency the requirements are evaluated at: a dipole "
                                     "pole reaching it makes the NLP's rows infinite (expected "
                                     "the bound strictly inside the band)")
    for q in reqs:
        if q.kind == "attenuation" and fixed:
            for f in q.f_hz:
                if not any(abs(f / fp - 1) < 1e-6 for fp in fixed):
                    warnings.append(f"requirements.{q.name}: {f:g} Hz is not at a fixed dipole "
                                    f"pole ({', '.join(f'{x:g}' for x in fixed)} Hz): the "
                                    "attenuation there is finite")
    return tuple(warnings)


def fixed_dipole_poles_hz(blocks) -> list[float]:
    """The dipoles' fixed pole frequencies (Hz): where K rejects a sine exactly."""
    return [p.init for b in blocks if b.kind == "dipole" for p in b.params
            if p.name.endswith(".f_pole_hz") and not p.free]


def transient_checks(blocks, reqs, scenario, hst: bool) -> tuple[str, ...]:
    """A warning for a transient (Parseval) requirement the controller cannot meet at
    all: with sines at the input, the error's energy is finite only when K has poles
    at every sine frequency (fixed dipole poles), else its steady-state sine never
    decays and the energy is infinite.  Not judged with a zpk block (its poles are
    the user's)."""
    if scenario is not None:
        sines = scenario.f_hz if scenario.kind == "sines" else ()
    else:
        sines = DISTURBANCE_HZ if hst else ()
    if not sines or any(b.kind == "zpk" for b in blocks):
        return ()
    fixed = fixed_dipole_poles_hz(blocks)
    miss = [f for f in sines if not any(abs(f / fp - 1) < 1e-6 for fp in fixed)]
    return tuple(f"requirements.{q.name}: no fixed dipole pole at "
                 f"{', '.join(f'{f:g}' for f in miss)}"
                 f" Hz: the steady-state error there never decays, so int e^2 dt is infinite "
                 "and this requirement cannot be met" for q in reqs if q.kind == "transient"
                 and miss)


def parse_implementation(r: Reader, d: dict, hst: bool = True, delay: str = "paper",
                    f_max_hz: float = 100.0) -> tuple[Implementation, str]:
    """``[implementation]``: the flight computer, and a note when none was stated.

    Defaults: the HST's (40 Hz, 8 ms; Sec. III); off the HST with a ``{ compute_s,
    sample_s }`` delay, that delay's; off the HST with ``delay = "none"``, no computational
    delay (the delay model states none) and, without ``sample_hz``, a computer 20 x the
    grid's top frequency (the continuous design, nearly)."""
    w = "implementation."
    r.check_keys(d, {"sample_hz", "compute_delay_s", "method", "derivative",
                     "derivative_pole_hz", "word"}, w)
    i0, note = Implementation(), ""
    if delay.startswith("custom:"):
        dm = delay_model(delay)
        i0 = Implementation(dm.sample_s, min(dm.compute_s, dm.sample_s))
    elif not hst:
        i0 = Implementation(1.0 / (20 * f_max_hz), 0.0)
        if "sample_hz" not in d:
            note = (f"implementation: no computer stated (delay = \"{delay}\", no sample_hz): "
                    f"the flown realization is judged at {20 * f_max_hz:g} Hz (20 x "
                    "grid.f_max_hz) with no computational delay")
    sample_hz = r.num(d, "sample_hz", w, 1.0 / i0.sample_s, positive=True, hi=1e5)
    if hst and abs(sample_hz * SAMPLE_PERIOD_S - 1.0) > 1e-12:
        raise r.fail(w + "sample_hz", f"is {sample_hz:g} (expected 40: the plant's delay models "
                                      "and the FIR are those of the 40 Hz HST computer)")
    if "compute_delay_s" not in d and i0.compute_delay_s > 1.0 / sample_hz:
        raise r.fail(w + "compute_delay_s", f"missing, and the delay model's "
                     f"{i0.compute_delay_s:g} s exceeds the {1 / sample_hz:g} s period (expected "
                     "compute_delay_s <= 1/sample_hz stated)")
    delay = r.num(d, "compute_delay_s", w, i0.compute_delay_s, lo=0.0, hi=1.0 / sample_hz)
    method = r.string(d, "method", w, i0.method, METHODS)
    deriv = r.string(d, "derivative", w, i0.derivative, DERIVATIVES)
    pole = r.num(d, "derivative_pole_hz", w, 0.0, lo=0.0, below=0.5 * sample_hz)
    if deriv == "filtered" and pole <= 0:
        raise r.fail(w + "derivative_pole_hz", "missing or 0 (expected a positive pole in Hz "
                                               "for derivative = \"filtered\")")
    word = r.string(d, "word", w, i0.word, tuple(WORDS))
    return Implementation(1.0 / sample_hz if sample_hz != 40 else SAMPLE_PERIOD_S, delay,
                          method, deriv, pole, word), note


def parse_scenario(r: Reader, d: dict, sample_s: float):
    """``[scenario]``: kind (sines / step / impulse), input (disturbance / reference),
    amplitude (one, or one per sine), f_hz (sines), duration_s, dt_s."""
    from hsttune.model.scenario import SCENARIO_INPUTS, SCENARIO_KINDS, Scenario

    if not d:
        return None
    w = "scenario."
    r.check_keys(d, {"kind", "input", "amplitude", "f_hz", "duration_s", "dt_s"}, w)
    kind = r.string(d, "kind", w, choices=SCENARIO_KINDS)
    inp = r.string(d, "input", w, "disturbance", SCENARIO_INPUTS)
    if kind == "impulse" and inp == "reference":
        raise r.fail(w + "kind", "an impulse at the reference is no signal a sampled loop "
                                 "sees (expected a step or sines there)")
    if kind == "sines":
        f = r.numlist(d, "f_hz", w)
        if any(x >= 0.5 / sample_s for x in f):
            raise r.fail(w + "f_hz", f"a sine at or above the {0.5 / sample_s:g} Hz Nyquist "
                                     "frequency (expected below it)")
        amp = r.numlist(d, "amplitude", w, positive=False) if "amplitude" in d else (1.0,)
        if len(amp) == 1:
            amp = amp * len(f)
        if len(amp) != len(f):
            raise r.fail(w + "amplitude", f"{len(amp)} amplitudes for {len(f)} sines "
                                          "(expected one, or one per f_hz)")
    else:
        if "f_hz" in d:
            raise r.fail(w + "f_hz", f"given with kind = {kind!r} (expected it for sines only)")
        f, amp = (), (r.num(d, "amplitude", w, 1.0),)
    dur = r.num(d, "duration_s", w, positive=True, hi=1e5)
    dt = r.num(d, "dt_s", w, dur / 20000, positive=True)
    if not dur / 1e6 <= dt <= dur / 10:
        raise r.fail(w + "dt_s", f"is {dt:g} for {dur:g} s (expected 10 to 1e6 steps)")
    return Scenario(kind, inp, tuple(amp), tuple(f), dur, dt)

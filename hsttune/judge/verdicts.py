"""The exact judgement of each requirement type on one design (crossings, dense peaks, poles).

A requirement (:mod:`hsttune.spec.requirements`) declares itself and its slack
formula; here the independent analysis judges it by its definition, in its
own unit.  :func:`verdict` dispatches on the requirement's kind.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hsttune.judge.analysis import Metrics, attenuation_band_db, loop_peak_db
from hsttune.model.loop import Loop
from hsttune.spec.requirements import (Attenuation, Bandwidth, LowFrequencyGain, Margins,
                                       Pointing, Requirement, Rolloff, RolloffEnvelope,
                                       Sensitivity, Torque,
                                       Transient)


@dataclass(frozen=True)
class Verdict:
    """The exact judgement of one requirement on one design."""

    name: str
    met: bool
    slack: float  # in the requirement's unit, >= 0 met
    unit: str
    f_hz: float  # where the worst slack occurs (nan if not a frequency figure)
    detail: str = ""


def gm_slack(r: Margins, gm_db):
    """A phase crossing's slack against the margins requirement (dB): an upper margin
    (``gm_db > 0``) against ``up_db``, a lower one against ``low_db``; scalar or array."""
    return np.where(gm_db > 0, gm_db - r.up_db, -gm_db - r.low_db)


def pm_binds(r: Margins, pm_slack, gm_slack_db):
    """Whether the phase margin binds the margins verdict: its slack, in the binding gain
    side's dB, at most the gain margins' (scalar or array; the verdict's slack is then
    the PM's, in deg, else the GM's, in dB)."""
    return pm_slack * min(r.up_db, r.low_db) / r.pm_deg <= gm_slack_db


def _margins(self: Margins, m: Metrics, loop: Loop) -> Verdict:
    pm = m.phase_margin_deg - self.pm_deg
    up, low = self.up_db, self.low_db
    gms = [float(gm_slack(self, c.value)) for c in m.phase_crossings]
    gm = min(gms) if gms else float("inf")
    gm_f = m.phase_crossings[int(np.argmin(gms))].f_hz if gms else float("nan")
    worst_pm = bool(pm_binds(self, pm, gm))
    need = f"+-{self.gm_db:g}" if up == low else f"+{up:g} / -{low:g}"
    return Verdict(self.name, bool(pm >= 0 and gm >= 0), pm if worst_pm else gm,
                   "deg" if worst_pm else "dB",
                   m.phase_margin_hz if worst_pm else gm_f,
                   f"PM {m.phase_margin_deg:.2f} deg (min {self.pm_deg:g}); "
                   f"GM {m.gain_margin_db:.2f} / {m.lower_gain_margin_db:.2f} dB "
                   f"(min {need})")


def _bandwidth(self: Bandwidth, m: Metrics, loop: Loop) -> Verdict:
    bw = m.bandwidth_hz
    sl = self.tol_hz - abs(bw - self.target_hz) if np.isfinite(bw) else -self.tol_hz
    return Verdict(self.name, bool(sl >= 0), sl, "Hz", bw,
                   f"crossover {bw:.4f} Hz (target {self.target_hz:g} +- {self.tol_hz:g})")


def _rolloff(self: Rolloff, m: Metrics, loop: Loop) -> Verdict:
    peak_db, f = loop_peak_db(loop, *self.band_hz)
    sl = -peak_db - self.min_db
    return Verdict(self.name, bool(sl >= 0), sl, "dB", f,
                   f"suppression {-peak_db:.2f} dB over {self.band_hz[0]:g}-"
                   f"{self.band_hz[1]:g} Hz (min {self.min_db:g})")


def _rolloff_envelope(self: RolloffEnvelope, m: Metrics, loop: Loop) -> Verdict:
    """The envelope bound on a dense uniform grid (its own, 20x the NLP's sites)."""
    f = np.geomspace(*self.band_hz, 20 * self.n_sites)
    s = 2j * np.pi * f
    mag = np.abs(loop.controller.response(s) * loop.delay.response(s)) * self.uset.envelope(f)
    i = int(np.argmax(mag))
    sl = -20 * np.log10(mag[i]) - self.min_db
    return Verdict(self.name, bool(sl >= 0), sl, "dB", float(f[i]),
                   f"worst-case suppression over the set >= {sl + self.min_db:.2f} dB over "
                   f"{self.band_hz[0]:.4g}-{self.band_hz[1]:.4g} Hz (bound; min {self.min_db:g})")


def _attenuation(self: Attenuation, m: Metrics, loop: Loop) -> Verdict:
    worst, where = float("inf"), float("nan")
    for f in self.f_hz:
        a, fw = attenuation_band_db(loop, self.reference, f, self.rel_band)
        if a - self.min_db < worst:
            worst, where = a - self.min_db, fw
    return Verdict(self.name, bool(worst >= 0), worst, "dB", where,
                   f"worst attenuation over +-{100 * self.rel_band:g} % "
                   f"{worst + self.min_db:.2f} dB (min {self.min_db:g})")


def _low_frequency_gain(self: LowFrequencyGain, m: Metrics, loop: Loop) -> Verdict:
    val = 20 * np.log10(abs(loop.L(np.array([2j * np.pi * self.f_hz]))[0]))
    sl = val - self.min_db
    return Verdict(self.name, bool(sl >= 0), sl, "dB", self.f_hz,
                   f"|L({self.f_hz:g} Hz)| = {val:.1f} dB (min {self.min_db:g})")


def _sensitivity(self: Sensitivity, m: Metrics, loop: Loop) -> Verdict:
    val = m.ms_db if self.which == "S" else m.mt_db
    sl = self.max_db - val
    return Verdict(self.name, bool(sl >= 0), sl, "dB", float("nan"),
                   f"M{self.which.lower()} {val:.2f} dB (max {self.max_db:g})")


def _transient(self: Transient, m: Metrics, loop: Loop) -> Verdict:
    e = m.transient_energy_arcsec2_s
    sl = 10 * np.log10(self.max_arcsec2_s / e) if e > 0 else float("inf")
    if loop is not None and loop.scenario is not None:
        return Verdict(self.name, bool(sl >= 0), sl, "dB", float("nan"),
                       f"int e^2 dt = {e:.4g} over the [scenario]'s {loop.scenario.duration_s:g} s "
                       f"(max {self.max_arcsec2_s:g}); peak |e| {m.peak_pointing_arcsec:.4g}")
    return Verdict(self.name, bool(sl >= 0), sl, "dB", float("nan"),
                   f"int theta^2 dt = {e:.4g} arcsec^2 s over 200 s (max "
                   f"{self.max_arcsec2_s:g}); peak {m.peak_pointing_arcsec:.4f} arcsec, "
                   f"below 0.007 after {m.settle_below_req_s:.2f} s")


def _torque(self: Torque, m: Metrics, loop: Loop) -> Verdict:
    sl = self.max_nm - m.peak_torque_nm
    if loop is not None and loop.scenario is not None:
        return Verdict(self.name, bool(sl >= 0), sl, "u", float("nan"),
                       f"peak |u| {m.peak_torque_nm:.4g} in the [scenario] (max {self.max_nm:g})")
    return Verdict(self.name, bool(sl >= 0), sl, "N m", float("nan"),
                   f"peak torque {m.peak_torque_nm:.3f} N m (max {self.max_nm:g})")


def _pointing(self: Pointing, m: Metrics, loop: Loop) -> Verdict:
    a = self.max_peak_arcsec - m.peak_pointing_arcsec
    b = self.max_settle_s - m.settle_below_req_s
    sl, unit = (a, "arcsec") if a * 100 <= b else (b, "s")
    return Verdict(self.name, bool(a >= 0 and b >= 0), sl, unit, float("nan"),
                   f"peak {m.peak_pointing_arcsec:.4f} arcsec, below 0.007 after "
                   f"{m.settle_below_req_s:.2f} s")


def _settling(self, m, loop: Loop) -> Verdict:
    from hsttune.judge.timeresponse import scenario_response, worst_after

    if loop is None or loop.scenario is None or not loop.plant.has_ss:
        return Verdict(self.name, False, float("nan"), self.unit, float("nan"),
                       "no time response (no [scenario], or the plant is data)")
    resp = scenario_response(loop, loop.scenario)
    worst = worst_after(resp, self.after_s)
    sl = self.threshold - worst
    return Verdict(self.name, bool(sl >= 0), sl, "y", float("nan"),
                   f"max |error| after {self.after_s:g} s = {worst:.4g} (max {self.threshold:g})")


_JUDGES = {
    "settling": _settling,
    "margins": _margins,
    "bandwidth": _bandwidth,
    "rolloff": _rolloff,
    "rolloff_envelope": _rolloff_envelope,
    "attenuation": _attenuation,
    "low_frequency_gain": _low_frequency_gain,
    "sensitivity": _sensitivity,
    "transient": _transient,
    "torque": _torque,
    "pointing": _pointing,
}


def verdict(req: Requirement, metrics: Metrics, loop: Loop) -> Verdict:
    """Judge ``req`` on ``loop`` (whose analysis is ``metrics``) by its exact definition."""
    return _JUDGES[req.kind](req, metrics, loop)

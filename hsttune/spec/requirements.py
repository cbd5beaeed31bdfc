"""Requirements as named objects that judge themselves.

Each requirement has a *slack* (>= 0 means met) written once, generically,
as a function of the loop's frequency response at its sites.  The optimizer
evaluates it on CasADi symbols over its grid (:mod:`hsttune.solve.transcription`);
the validation evaluates the very same formula on numpy arrays over its
dense grid, and in addition judges the requirement by its exact,
crossing-based definition (:mod:`hsttune.judge.verdicts`).

Slack units: dB for gain-type requirements, dimensionless for the margin
(Nichols) constraint; the verdicts are in the requirement's own units.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from hsttune.model.cplx import Cplx
from hsttune.model.grids import band_grid_hz
from hsttune.model.scenario import (DISTURBANCE_AMPLITUDE_NM, DISTURBANCE_HZ, RAD_TO_ARCSEC,
                                    weight_eq13)

def db2(z: Cplx) -> Any:
    """``20 log10 |z|`` computed as ``10 log10 |z|^2`` (smooth), in ``z``'s back-end."""
    return 10.0 * z.ops.log10(z.abs2())


@dataclass(frozen=True)
class Sites:
    """The loop evaluated at a requirement's sites (numeric or symbolic).

    ``L`` is a :class:`Cplx`; ``const`` holds per-site numeric constants a
    requirement asked for (e.g. the reference attenuation), by name.
    """

    f_hz: np.ndarray
    L: Cplx
    const: dict[str, np.ndarray]


# --------------------------------------------------------------------------
# the requirement types
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class Requirement:
    """Base: a named requirement, hard or soft (weighted)."""

    name: str
    hard: bool = True
    weight: float = 1.0
    # with an [uncertainty] section: hold over the whole set (False: nominal model only)
    robust: bool = True
    kind: ClassVar[str] = ""
    unit: ClassVar[str] = "dB"
    # pointwise: one slack per site (refinement adds sites); False for
    # integral requirements, whose single row is a quadrature over all sites
    pointwise: ClassVar[bool] = True
    # NLP back-off: the optimizer meets ``slack >= backoff`` on its grid so
    # that the true optimum between grid points still meets ``slack >= 0``
    backoff: ClassVar[float] = 0.02
    # thresholds: numeric fields nothing but the slack's value depends on (not the sites,
    # constants or the formula's form), each mapped to the attribute ``slack`` reads it
    # through: the field itself, or a number numpy derives from it.  The solver passes
    # that attribute's value as an NLP parameter, so specs that differ in thresholds
    # alone share one NLP (hsttune.solve.layout.Thresholds)
    thresholds: ClassVar[dict[str, str]] = {}

    def required_hz(self) -> np.ndarray:
        """Frequencies the requirement needs on any grid it is judged on."""
        return np.array([])

    def site_mask(self, f_hz: np.ndarray) -> np.ndarray:
        """Which grid points are this requirement's sites (default: none)."""
        return np.zeros(len(f_hz), dtype=bool)

    def constants(self, f_hz: np.ndarray, context: Any) -> dict[str, np.ndarray]:
        return {}

    def slack(self, sites: Sites) -> Any:
        raise NotImplementedError

    @property
    def in_nlp(self) -> bool:
        return True


@dataclass(frozen=True)
class Margins(Requirement):
    """Gain and phase margin minima, as one smooth Nichols-plane exclusion.

    With ``d`` the angular distance of L from -1 (so ``sin^2(d/2) =
    (1 + Re L/|L|)/2``) and ``m = 20 log10 |L|``, the slack is

        sin^2(d/2) / sin^2(PM/2) + (m / GM)^2 - 1 .

    Implication relied on: if the slack is >= 0 at every frequency, then at
    every gain crossing (m = 0) ``d >= PM``, and at every phase crossing
    (d = 0) ``|m| >= GM``: both the upper and the lower gain margin are at
    least GM dB and every crossing's phase margin at least PM.  The region
    excluded is the oval through (-180 +- PM, 0 dB) and (-180, +-GM dB).

    ``gm_up_db`` (how far the gain may rise: phase crossings with |L| < 1) and
    ``gm_low_db`` (how far it may fall: |L| > 1) default to ``gm_db``; when they
    differ the oval's two halves have their own semi-axes:
    ``(m+/GM_low)^2 + (m-/GM_up)^2`` with ``m+- = (m +- sqrt(m^2 + eps))/2`` (C1 at
    m = 0; eps = 1e-10 dB^2 moves the oval by < 1e-5 dB).
    """

    pm_deg: float = 20.0
    gm_db: float = 5.0
    gm_up_db: float | None = None  # None: gm_db
    gm_low_db: float | None = None  # None: gm_db
    kind: ClassVar[str] = "margins"
    unit: ClassVar[str] = "deg / dB"
    backoff: ClassVar[float] = 0.01
    # no thresholds: as an NLP parameter sin^2(PM/2) leaves the rows as they are but not
    # the last bits of their derivatives (4e-12 on the classical Jacobian), and solves
    # from poor starts part; the gain margins pick the oval's formula

    @property
    def up_db(self) -> float:
        return self.gm_db if self.gm_up_db is None else self.gm_up_db

    @property
    def low_db(self) -> float:
        return self.gm_db if self.gm_low_db is None else self.gm_low_db

    def site_mask(self, f_hz):
        return np.ones(len(f_hz), dtype=bool)

    def slack(self, s: Sites):
        a2 = s.L.abs2()
        h = (1.0 + s.L.re / s.L.ops.sqrt(a2)) / 2.0
        m = 10.0 * s.L.ops.log10(a2)
        ph = h / np.sin(np.radians(self.pm_deg) / 2) ** 2
        if self.up_db == self.low_db:
            return ph + (m / self.up_db) ** 2 - 1.0
        r = s.L.ops.sqrt(m * m + 1e-10)
        hi, lo = (m + r) / 2, (m - r) / 2  # |L| > 1 (lower margin) and |L| < 1 (upper)
        return ph + (hi / self.low_db) ** 2 + (lo / self.up_db) ** 2 - 1.0

@dataclass(frozen=True)
class Bandwidth(Requirement):
    """The rigid-body gain crossing lies in ``target +- tol`` Hz.

    Slack: ``|L| >= 0 dB`` at ``target - tol`` and ``|L| <= 0 dB`` on
    ``[target + tol, f_top]``, so the highest crossing below ``f_top`` (the
    analysis's bandwidth) is inside the window.
    """

    target_hz: float = 1.5
    tol_hz: float = 0.05
    f_top_hz: float = 5.0
    kind: ClassVar[str] = "bandwidth"
    unit: ClassVar[str] = "Hz"

    def required_hz(self):
        return np.array([self.target_hz - self.tol_hz, self.target_hz + self.tol_hz])

    def site_mask(self, f):
        lo = self.target_hz - self.tol_hz
        return np.isclose(f, lo, rtol=1e-12) | ((f >= self.target_hz + self.tol_hz * (1 - 1e-12))
                                                 & (f <= self.f_top_hz))

    def constants(self, f, context):
        return {"sign": np.where(np.isclose(f, self.target_hz - self.tol_hz, rtol=1e-12),
                                 1.0, -1.0)}

    def slack(self, s):
        return s.const["sign"] * db2(s.L)

@dataclass(frozen=True)
class Rolloff(Requirement):
    """``max |L| <= -min_db`` over a band (gain stabilization of the modes)."""

    band_hz: tuple[float, float] = (10.0, 16.0)
    min_db: float = 6.0
    kind: ClassVar[str] = "rolloff"
    thresholds: ClassVar[dict[str, str]] = {"min_db": "min_db"}

    def required_hz(self):
        """The band edges: a peak may sit on one (the judge checks them too)."""
        return np.array(self.band_hz, dtype=float)

    def site_mask(self, f):
        return (f >= self.band_hz[0]) & (f <= self.band_hz[1])

    def slack(self, s):
        return -db2(s.L) - self.min_db

@dataclass(frozen=True)
class RolloffEnvelope(Requirement):
    """A roll-off requirement over an uncertainty set, as one nominal bound (an NLP device).

    ``|K D(jw)| env(w) <= -min_db`` over ``band_hz``, where ``env`` bounds ``|Gn|`` over
    every member (:meth:`hsttune.model.uncertainty.UncertaintySet.envelope`): met here,
    the roll-off holds for every member, coalescing modes included.  Built by the solver
    from a robust roll-off requirement (never declared in a spec); its sites are a
    uniform log grid over the band (the envelope is smooth); rows on the nominal model
    only, ``slack = -20 log10 |L| - (20 log10 env - 20 log10 |Gn|) - min_db``.
    """

    band_hz: tuple[float, float] = (9.0, 17.6)
    min_db: float = 6.0
    uset: Any = field(default=None, compare=False, repr=False)
    n_sites: int = 240
    kind: ClassVar[str] = "rolloff_envelope"
    # the envelope's peaks (the mode peaks at the lowest damping, summed) fall between
    # the NLP's sites: a four-notch design of the first specs/robust.toml met the bound there and
    # fell 0.02-0.10 dB short on the judge's 20x denser grid in five refinement rounds
    backoff: ClassVar[float] = 0.1
    thresholds: ClassVar[dict[str, str]] = {"min_db": "min_db"}

    def required_hz(self):
        return np.geomspace(*self.band_hz, self.n_sites)

    def site_mask(self, f):
        return (f >= self.band_hz[0] * (1 - 1e-12)) & (f <= self.band_hz[1] * (1 + 1e-12))

    def constants(self, f, context):
        g = np.abs(context.plant.response_normalized(2j * np.pi * np.asarray(f)))
        return {"env_db": 20 * np.log10(self.uset.envelope(f) / g)}

    def slack(self, s):
        return -db2(s.L) - s.const["env_db"] - self.min_db

@dataclass(frozen=True)
class Attenuation(Requirement):
    """``|theta/d|`` at least ``min_db`` below the reference's over ``f (1 +- rel_band)``."""

    f_hz: tuple[float, ...] = (0.12, 0.66)
    rel_band: float = 0.02
    min_db: float = 20.0
    reference: str = "original"
    n_band: int = 20  # even: the centre (a dipole pole) is not a site
    kind: ClassVar[str] = "attenuation"
    thresholds: ClassVar[dict[str, str]] = {"min_db": "min_db"}

    def band_hz(self) -> np.ndarray:
        return np.concatenate([band_grid_hz(f, self.rel_band, self.n_band) for f in self.f_hz])

    def required_hz(self):
        return self.band_hz()

    def site_mask(self, f):
        m = np.zeros(len(f), dtype=bool)
        for fc in self.f_hz:
            m |= np.abs(f / fc - 1) <= self.rel_band * (1 + 1e-12)
        return m

    def constants(self, f, context):
        """``20 log10(|theta/d|_ref / |G|)``: attenuation = this + 20 log10|1 + L|."""
        ref = context.reference_loop(self.reference).responses(f)["theta_d"]
        g = context.plant.response_d(2j * np.pi * f)
        return {"ref_db": 20 * np.log10(np.abs(ref) / np.abs(g))}

    def slack(self, s):
        return s.const["ref_db"] + db2(1.0 + s.L) - self.min_db

@dataclass(frozen=True)
class LowFrequencyGain(Requirement):
    """``|L(f)| >= min_db`` at a low frequency (integral compensation)."""

    f_hz: float = 0.01
    min_db: float = 60.0
    kind: ClassVar[str] = "low_frequency_gain"
    thresholds: ClassVar[dict[str, str]] = {"min_db": "min_db"}

    def required_hz(self):
        return np.array([self.f_hz])

    def site_mask(self, f):
        return np.isclose(f, self.f_hz, rtol=1e-12)

    def slack(self, s):
        return db2(s.L) - self.min_db

@dataclass(frozen=True)
class Sensitivity(Requirement):
    """``max |S| <= max_db`` (``which = "S"``) or ``max |T| <= max_db`` (``"T"``)."""

    max_db: float = 6.0
    which: str = "S"
    kind: ClassVar[str] = "sensitivity"
    thresholds: ClassVar[dict[str, str]] = {"max_db": "max_db"}

    def site_mask(self, f):
        return np.ones(len(f), dtype=bool)

    def slack(self, s):
        base = self.max_db + db2(1.0 + s.L)
        return base if self.which == "S" else base - db2(s.L)

@dataclass(frozen=True)
class Transient(Requirement):
    """Energy of the pointing error in the eq. (9) scenario, ``int theta^2 dt``.

    By Parseval, ``int_0^inf theta(t)^2 dt = (1/pi) int_0^inf |Td(jw) D(jw)|^2 dw``
    with ``Td = theta/d`` and ``D(s) = sum A p_i / (s^2 + p_i^2)`` the Laplace
    transform of eq. (9).  Finite only when the loop rejects both sines
    exactly (dipole poles at the disturbance frequencies); it measures the
    size and duration of the transient, so it is the frequency-domain handle
    on the time response (peak error, time to stay below 0.007 arcsec).
    Slack in dB: ``10 log10(max / energy)``.
    """

    max_arcsec2_s: float = 0.0035
    kind: ClassVar[str] = "transient"
    thresholds: ClassVar[dict[str, str]] = {"max_arcsec2_s": "level_db"}
    unit: ClassVar[str] = "dB"
    pointwise: ClassVar[bool] = False
    backoff: ClassVar[float] = 0.05

    def site_mask(self, f):
        return np.ones(len(f), dtype=bool)

    def constants(self, f, context):
        w = 2 * np.pi * np.asarray(f, dtype=float)
        sc = getattr(context, "scenario", None)
        if sc is not None:  # the spec's [scenario]: E = Gd S D (disturbance) or S R (reference)
            g = context.plant.response_d(1j * w) if sc.input == "disturbance" else 1.0
            scale = RAD_TO_ARCSEC if context.plant.is_hst else 1.0
            return {"c": np.abs(g * sc.laplace(1j * w) * scale) ** 2 * _trapezoid(w) / np.pi}
        d = sum(DISTURBANCE_AMPLITUDE_NM * (2 * np.pi * fd) / ((2 * np.pi * fd) ** 2 - w**2)
                for fd in DISTURBANCE_HZ)
        g = context.plant.response_d(1j * w)
        wts = np.zeros(len(w))
        if len(w) > 1:
            wts[1:] += np.diff(w) / 2
            wts[:-1] += np.diff(w) / 2
        return {"c": np.abs(g * d * RAD_TO_ARCSEC) ** 2 * wts / np.pi}

    @property
    def level_db(self) -> float:
        """The bound in dB: ``10 log10 max_arcsec2_s``."""
        return 10.0 * np.log10(self.max_arcsec2_s)

    def slack(self, s):
        o = s.L.ops
        return self.level_db - 10.0 * o.log10(o.sum(s.const["c"] / (1.0 + s.L).abs2()))

def _trapezoid(w: np.ndarray) -> np.ndarray:
    wts = np.zeros(len(w))
    if len(w) > 1:
        wts[1:] += np.diff(w) / 2
        wts[:-1] += np.diff(w) / 2
    return wts


@dataclass(frozen=True)
class TimeDomain(Requirement):
    """A time-domain requirement: judged by the validation's exact simulation only,
    never an NLP row."""

    @property
    def in_nlp(self) -> bool:
        return False


@dataclass(frozen=True)
class Settling(TimeDomain):
    """``|error| <= threshold`` for every ``t >= after_s`` of the spec's ``[scenario]``
    (error: y for a disturbance input, r - y for a reference; arcsec on the HST, else the
    plant's units).  Time domain: judged by the validation's exact simulation only."""

    threshold: float = 0.01
    after_s: float = 10.0
    kind: ClassVar[str] = "settling"
    unit: ClassVar[str] = "y"


@dataclass(frozen=True)
class Torque(TimeDomain):
    """Peak wheel torque in the eq. (9) scenario (time domain, validation only)."""

    max_nm: float = 2.5
    kind: ClassVar[str] = "torque"
    unit: ClassVar[str] = "N m"


@dataclass(frozen=True)
class Pointing(TimeDomain):
    """Eq. (9) time response: peak error and/or time to stay below 0.007 arcsec."""

    max_peak_arcsec: float = float("inf")
    max_settle_s: float = float("inf")
    kind: ClassVar[str] = "pointing"
    unit: ClassVar[str] = "arcsec / s"


REQUIREMENT_TYPES: dict[str, type[Requirement]] = {
    c.kind: c for c in (Margins, Bandwidth, Rolloff, Attenuation, LowFrequencyGain,
                        Sensitivity, Transient, Torque, Pointing, Settling)
}


# --------------------------------------------------------------------------
# the stability guard (Bode's sensitivity integral)
# --------------------------------------------------------------------------

def sensitivity_integral(L: Cplx, w_rad_s: np.ndarray, n_low: int) -> Any:
    """Trapezoid estimate of Bode's integral ``int_0^inf ln|S(jw)| dw``.

    For a loop with no open-loop poles in the open right half plane and
    ``s L(s) -> 0`` (true here, delays included), the integral equals
    ``-pi * sum Re q`` over the closed-loop poles ``q`` in the right half
    plane: zero if and only if the loop is stable.  Below the first grid
    point ``|S| ~ w^n_low`` (``n_low`` = integrators in the loop), whose
    integral is added in closed form: ``w0 (ln|S(w0)| - n_low)``.
    """
    ln_s = -0.5 * L.ops.log((1.0 + L).abs2())
    w = np.asarray(w_rad_s, dtype=float)
    wts = np.zeros(len(w))
    wts[1:] += np.diff(w) / 2
    wts[:-1] += np.diff(w) / 2
    wts[0] += w[0]
    return L.ops.dot(wts, ln_s) - w[0] * n_low


# --------------------------------------------------------------------------
# objectives (epigraph form: minimize t subject to t - f(w) >= 0 on the grid)
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class Objective:
    """``min_ms``: peak sensitivity |S| (dB); ``min_wt``: ||W T||_inf of eq. (B14)
    with W of eq. (13) (dB); ``none``: feasibility only."""

    kind: str = "min_ms"

    def epigraph(self, s: Sites, t: Any) -> Any:
        """Slack ``t - f`` at each site (>= 0 when t bounds the objective there)."""
        if self.kind == "min_ms":
            return t + db2(1.0 + s.L)
        if self.kind == "min_wt":
            return t - s.const["w_db"] - db2(s.L) + db2(1.0 + s.L)
        raise ValueError(self.kind)

    def constants(self, f_hz: np.ndarray) -> dict[str, np.ndarray]:
        if self.kind == "min_wt":
            return {"w_db": 20 * np.log10(np.abs(weight_eq13(2j * np.pi * f_hz)))}
        return {}

    def value(self, metrics: Any) -> float:
        """The objective's value from the independent analysis (dB)."""
        if self.kind == "min_ms":
            return float(metrics.ms_db)
        if self.kind == "min_wt":
            return float(20 * np.log10(metrics.wt_hinf))
        return 0.0

    @property
    def label(self) -> str:
        return {"min_ms": "peak sensitivity Ms (dB), minimized",
                "min_wt": "||W T||_inf (dB) with W(s) of eq. (13), minimized",
                "none": "none (feasibility)"}[self.kind]

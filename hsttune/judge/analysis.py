"""Independent analysis of a loop: margins, peaks, attenuation, poles, time response.

numpy, scipy and python-control only; this module never imports casadi, so
it can judge the optimizer's designs without sharing its numbers.  Every
figure is computed on the analysis's own dense grid and refined by root
finding between grid points.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hsttune.model.linalg import expm
from hsttune.judge.brent import bounded_mins, hypot_abs
from hsttune.judge.refine import bracketed_roots
from hsttune.judge.fmt import metrics_json
from hsttune.judge.timeresponse import orbit_outputs, scenario_response, settling_time
from hsttune.model.grids import Resonance, band_grid_hz, drop_axis_poles, frequency_grid_hz
from hsttune.model.designs import PUBLISHED, published
from hsttune.model.loop import Loop, OpenLoop
from hsttune.model.lti import nyquist_winding
from hsttune.model.plant import lightly_damped
from hsttune.spec.plantspec import ANALYSIS_BAND_REL  # +-2 %: the spec checks data cover it
from hsttune.model.scenario import (DISTURBANCE_AMPLITUDE_NM, DISTURBANCE_HZ, POINTING_REQ_ARCSEC,
                                    RAD_TO_ARCSEC, weight_eq13)

TELESCOPE_BAND_HZ = (10.0, 16.0)
BANDWIDTH_SEARCH_HZ = (0.3, 5.0)
F_GRID_HZ = (1e-3, 100.0)
MODE_WINDOW_REL = 0.006  # +-0.6 %: a mode's own peak, clear of the 14.07/14.29 Hz pair


@dataclass(frozen=True)
class Crossing:
    f_hz: float
    value: float  # PM in deg (gain crossing) or margin in dB (phase crossing)


@dataclass(frozen=True)
class TimeResponse:
    t_s: np.ndarray
    theta_arcsec: np.ndarray
    torque_nm: np.ndarray
    disturbance_nm: np.ndarray


@dataclass(frozen=True)
class Metrics:
    """Every figure of merit of one loop (Hz, dB, deg, arcsec, N m)."""

    bandwidth_hz: float
    phase_margin_deg: float
    phase_margin_hz: float
    gain_margin_db: float  # upper
    gain_margin_hz: float
    lower_gain_margin_db: float  # negative dB: how far the gain may fall
    lower_gain_margin_hz: float
    gain_crossings: list[Crossing]
    phase_crossings: list[Crossing]
    ms_db: float
    mt_db: float
    disk_alpha: float
    disk_gain_margin_db: float
    disk_phase_margin_deg: float
    suppression_db: float
    suppression_hz: float
    mode_peaks_db: dict[str, float]
    theta_d_db: dict[str, float]  # |theta/d| in dB re 1 rad/(N m), exact frequency
    attenuation_db: dict[str, float]  # vs reference, worst over the band
    attenuation_exact_db: dict[str, float | str]  # vs reference, exact ("inf" = notch)
    wt_hinf: float  # ||W T||_inf with W of eq. (13)
    stable: bool
    max_pole_real: float
    n_poles: int
    peak_pointing_arcsec: float
    residual_after_150s_arcsec: float
    settle_below_req_s: float
    peak_torque_nm: float
    transient_energy_arcsec2_s: float = float("nan")  # int theta^2 dt over the 200 s run
    grid_points: int = 0
    notes: list[str] = field(default_factory=list)
    # |Im q| / 2 pi of the closed-loop poles q with Re q >= 0 (empty when stable)
    unstable_pole_hz: list[float] = field(default_factory=list)

    def to_json(self) -> dict:
        return metrics_json(self)


# --------------------------------------------------------------------------
# grids
# --------------------------------------------------------------------------

def resonances(loop: Loop) -> list[Resonance]:
    """Lightly damped poles and zeros of the plant and the controller (exact zpk)."""
    z, p, _ = loop.controller.zpk()
    roots = np.concatenate([z, p, loop.plant.zeros()])
    res = [Resonance(f, z) for f, z in loop.plant.resonances()]
    return res + [Resonance(f, zeta) for f, zeta in lightly_damped(roots)]


def disturbance_hz(loop: Loop, spec_hz=None) -> tuple[float, ...]:
    """The disturbance frequencies the analysis reports: the spec's (its attenuation
    requirements') when given, else eq. (3)'s on the HST and none on other plants."""
    if spec_hz is not None:
        return tuple(spec_hz)
    return DISTURBANCE_HZ if loop.plant.is_hst else ()


def analysis_grid_hz(loop: Loop, n_log: int = 6000, n_per_resonance: int = 81,
                     spec_hz=None) -> np.ndarray:
    """Dense validation grid: log base plus clusters at plant and controller resonances,
    over the plant's range (the HST's 1e-3-100 Hz; a data plant's own points added).
    Built once per loop and arguments (the analysis and the roll-off verdict both ask
    for it: 2.5 ms of a robust member's 12), returned read-only."""
    # by the disturbance frequencies it clusters at: the default's (eq. (3)'s on the HST)
    # and a spec's equal ones are one grid (the roll-off verdict asks with the default,
    # the analysis with the spec's: 1.7 ms of a classical validation built it twice)
    hz = disturbance_hz(loop, spec_hz)
    return loop.dense_grid(("analysis", n_log, n_per_resonance, tuple(float(f) for f in hz)),
                           lambda: _analysis_grid_hz(loop, n_log, n_per_resonance, hz))


def _analysis_grid_hz(loop: Loop, n_log: int, n_per_resonance: int, spec_hz) -> np.ndarray:
    res = resonances(loop)
    lo, hi = loop.plant.f_range_hz
    extra = [band_grid_hz(f, ANALYSIS_BAND_REL, 81) for f in disturbance_hz(loop, spec_hz)]
    if loop.plant.is_hst:
        extra.append(np.array(TELESCOPE_BAND_HZ))  # the band edges themselves
    if not loop.plant.has_ss:
        extra.append(loop.plant.data.f_hz)
    f = frequency_grid_hz(lo, hi, n_log, res, n_per_resonance,
                          np.concatenate(extra) if extra else ())
    return drop_axis_poles(loop.controller, f)


# --------------------------------------------------------------------------
# margins
# --------------------------------------------------------------------------

def _L_of(loop: Loop, f: np.ndarray) -> np.ndarray:
    return loop.L(2j * np.pi * np.asarray(f, dtype=float))


def gain_crossings(loop: Loop, f_hz: np.ndarray, lvals: np.ndarray) -> list[Crossing]:
    """Every |L| = 1 crossing, refined, with its phase margin (deg).

    The phase margin at a crossing is the angular distance of L from -1,
    ``180 deg - |arg L|`` with arg in (-180, 180]; stability is judged by poles, not by its sign.
    """
    g = np.log(np.abs(lvals))
    i = np.nonzero(np.sign(g[:-1]) * np.sign(g[1:]) < 0)[0]
    fc = bracketed_roots(lambda f: np.log(np.abs(_L_of(loop, f))), f_hz[i], f_hz[i + 1])
    lc = _L_of(loop, fc)
    return [Crossing(float(x), 180.0 - abs(np.degrees(np.angle(v)))) for x, v in zip(fc, lc)
            if np.isfinite(x)]


def phase_crossings(loop: Loop, f_hz: np.ndarray, lvals: np.ndarray) -> list[Crossing]:
    """Every crossing of the negative real axis, refined, with ``-20 log10 |L|`` (dB)."""
    im, re = lvals.imag, lvals.real
    out = []
    cand = np.nonzero((np.sign(im[:-1]) * np.sign(im[1:]) < 0) & (re[:-1] < 0) & (re[1:] < 0))[0]
    fcs = bracketed_roots(lambda f: _L_of(loop, f).imag, f_hz[cand], f_hz[cand + 1])
    for fc, lc in zip(fcs, _L_of(loop, fcs)):
        # a sign change through infinity (a pole on the axis) is not a crossing
        if abs(lc.imag) > 1e-6 * abs(lc) or not np.isfinite(abs(lc)) or lc.real >= 0:
            continue
        out.append(Crossing(float(fc), -20 * np.log10(abs(lc))))
    zero = _dc_crossing(loop, f_hz, lvals)
    return ([zero] if zero is not None else []) + out


def _dc_crossing(loop: Loop, f_hz: np.ndarray, lvals: np.ndarray) -> Crossing | None:
    """The crossing at omega = 0 when L(0) is finite, real and negative (an open-loop
    unstable real pole without an integrator): at f = 0 from L(0) exactly (every delay
    model has unit DC gain); for data, the grid's lowest point stands in (f = f[0]) when
    L there lies within 3 deg of the negative real axis."""
    if loop.plant.integrators or np.any(np.abs(loop.controller.zpk()[1]) < 1e-12):
        return None
    if loop.plant.has_ss:
        with np.errstate(all="ignore"):
            try:
                l0 = complex(loop.controller.response(np.array([0j]))[0]
                             * loop.plant.response_normalized(np.array([0j]))[0])
            except np.linalg.LinAlgError:
                return None
        f0 = 0.0
    else:
        l0, f0 = complex(lvals[0]), float(f_hz[0])
    if not np.isfinite(abs(l0)) or l0.real >= 0 or abs(l0.imag) > 0.05 * abs(l0):
        return None
    return Crossing(f0, -20 * np.log10(abs(l0)))


def _peak_db(loop: Loop, f_hz: np.ndarray, mag: np.ndarray, lo: float,
             hi: float) -> tuple[float, float]:
    """Max of 20 log10|L| over [lo, hi] Hz, refined around the best grid point."""
    return _peaks_db(loop, f_hz, mag, [(lo, hi)])[0]


def _peaks_db(loop: Loop, f_hz: np.ndarray, mag: np.ndarray,
              bands: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """:func:`_peak_db` of each band, refined together (:func:`bounded_mins`)."""
    grids, brackets = [], []
    for lo, hi in bands:
        sel = np.nonzero((f_hz >= lo) & (f_hz <= hi))[0]
        i = sel[np.argmax(mag[sel])]
        a, b = f_hz[max(i - 1, sel[0])], f_hz[min(i + 1, sel[-1])]
        grids.append((f_hz[i], mag[i], b > a))
        if b > a:
            brackets.append((a, b, 1e-9 * a))
    found = iter(bounded_mins(lambda f: -hypot_abs(_L_of(loop, f)), brackets))
    out = []
    for best_f, best, refined in grids:
        if refined:
            x, fun, _ = next(found)
            if -fun > best:
                best_f, best = x, -fun
        out.append((20 * np.log10(best), float(best_f)))
    return out


def loop_peak_db(loop: Loop, lo_hz: float, hi_hz: float) -> tuple[float, float]:
    """Max of 20 log10 |L| over [lo, hi] Hz on the dense grid, refined: (dB, Hz).  Once
    per loop and band (a spec's roll-off requirement and its soft goal share the band)."""
    memo = loop.__dict__.setdefault("_band_peaks", {})  # a frozen Loop's own memo
    key = (float(lo_hz), float(hi_hz))
    if key not in memo:
        f = analysis_grid_hz(loop)
        f = np.unique(np.concatenate([f[(f >= lo_hz) & (f <= hi_hz)], [lo_hz, hi_hz]]))
        memo[key] = _peak_db(loop, f, np.abs(loop.L(2j * np.pi * f)), lo_hz, hi_hz)
    return memo[key]


def attenuation_band_db(loop: Loop, reference: str | Loop, f_hz: float,
                        rel_band: float = 0.02, n: int = 201) -> tuple[float, float]:
    """Worst ``20 log10(|theta/d|_ref / |theta/d|)`` over ``f (1 +- rel_band)``: (dB, Hz)."""
    if isinstance(reference, str):
        reference = (OpenLoop(loop.plant) if reference == "open_loop"
                     else Loop(published(reference), loop.plant, loop.delay))
    fb = drop_axis_poles(loop.controller, band_grid_hz(f_hz, rel_band, n))
    ours = np.abs(loop.responses(fb)["theta_d"])
    ref = np.abs(reference.responses(fb)["theta_d"])
    att = 20 * np.log10(ref / ours)
    i = int(np.argmin(att))
    return float(att[i]), float(fb[i])


def _theta_d_exact(loop: Loop, f_hz: float) -> float:
    """|theta/d| at one frequency; 0 on a controller pole on the axis (|L| infinite)."""
    with np.errstate(all="ignore"):
        v = abs(loop.responses(np.array([f_hz]))["theta_d"][0])
    return v if np.isfinite(v) else 0.0


# --------------------------------------------------------------------------
# time response to eq. (9)
# --------------------------------------------------------------------------

def time_response(loop: Loop, t_end_s: float = 200.0, dt_s: float = 0.005) -> TimeResponse:
    """Response to d(t) = 0.2 sin(2 pi 0.12 t) + 0.2 sin(2 pi 0.66 t), zero initial state.

    Exact: the disturbance is generated by an exosystem appended to the
    closed loop, so the sampled solution is ``x_k = expm(A dt)^k x_0``.
    """
    cl = loop.closed_loop()
    n = cl.a.shape[0]
    # exosystem states: (sin, cos) per disturbance frequency, amplitude A
    m = 2 * len(DISTURBANCE_HZ)
    a = np.zeros((n + m, n + m))
    a[:n, :n] = cl.a
    x0 = np.zeros(n + m)
    for j, f in enumerate(DISTURBANCE_HZ):
        w = 2 * np.pi * f
        k = n + 2 * j
        a[k, k + 1] = w
        a[k + 1, k] = -w
        a[:n, k] = cl.b[:, 0]  # d = sum of the sin states
        x0[k + 1] = DISTURBANCE_AMPLITUDE_NM  # sin(0)=0, cos(0)=A
    steps = int(round(t_end_s / dt_s)) + 1
    outs = np.zeros((3, n + m))  # theta, u and d as functionals of the augmented state
    outs[:2, :n] = cl.c[:2]
    outs[2, n::2] = 1.0  # d = sum of the sin states
    y = orbit_outputs(expm(a * dt_s), x0, steps, outs)
    t = np.arange(steps) * dt_s
    return TimeResponse(t, y[:, 0] * RAD_TO_ARCSEC, y[:, 1], y[:, 2])


@dataclass(frozen=True)
class TimeMetrics:
    """The figures of an eq. (9) time response (arcsec, s, N m)."""

    peak_arcsec: float
    residual_after_150s_arcsec: float
    settle_below_req_s: float  # time after which |theta| stays below 0.007 arcsec
    peak_torque_nm: float
    energy_arcsec2_s: float  # int theta^2 dt over the run

    @staticmethod
    def nan() -> "TimeMetrics":
        return TimeMetrics(*(float("nan"),) * 5)


def time_metrics(tr: TimeResponse) -> TimeMetrics:
    """Peak, late residual, settling below 0.007 arcsec, peak torque and energy of ``tr``."""
    th = np.abs(tr.theta_arcsec)
    above = np.nonzero(th > POINTING_REQ_ARCSEC)[0]
    settle = float(tr.t_s[above[-1] + 1]) if len(above) and above[-1] + 1 < len(th) else (
        float("inf") if len(above) else 0.0)
    late = tr.t_s >= 150.0
    dt = float(tr.t_s[1] - tr.t_s[0])
    energy = float(np.sum(tr.theta_arcsec**2) * dt)
    residual = float(th[late].max()) if late.any() else float("nan")
    return TimeMetrics(float(th.max()), residual, settle,
                       float(np.abs(tr.torque_nm).max()), energy)


def scenario_metrics(loop: Loop) -> TimeMetrics:
    """:class:`TimeMetrics` of the spec's ``[scenario]`` (``loop.scenario``): peak and late
    (last quarter of the run) |error|, settling below 0.007 arcsec on the HST (nan
    elsewhere: the ``settling`` requirement states its own threshold), peak |u|, energy."""
    sc = loop.scenario
    resp = scenario_response(loop, sc)
    e = np.abs(resp.error)
    late = resp.t_s >= 0.75 * sc.duration_s
    settle = settling_time(resp, POINTING_REQ_ARCSEC) if loop.plant.is_hst else float("nan")
    return TimeMetrics(float(e.max()), float(e[late].max()), settle, float(np.abs(resp.u).max()),
                       float(np.sum(resp.error**2) * sc.dt_s))


# --------------------------------------------------------------------------
# everything
# --------------------------------------------------------------------------

def _stability(loop: Loop, f: np.ndarray, lv: np.ndarray) -> tuple[np.ndarray, str]:
    """Closed-loop poles (a plant with a state space), or for data the Nyquist count:
    no poles, and a note that states the count against the stated open-loop RHP poles."""
    if loop.plant.has_ss:
        return loop.closed_loop_poles(), ""
    n0 = loop.plant.integrators + int(np.sum(np.abs(loop.controller.zpk()[1]) < 1e-12))
    w = nyquist_winding(lv, n0)
    p = loop.plant.unstable_poles
    open_ends = nyquist_open_ends(f, lv, n0)
    ok = abs(w - p) < 0.25 and not open_ends
    return (np.array([-1.0 + 0j]) if ok else np.array([1.0 + 0j])), (
        f"plant is frequency-response data: stability by the Nyquist count, {w:.2f} "
        f"encirclements of -1 for {p} open-loop unstable poles ({'stable' if ok else 'UNSTABLE'})"
        + (f"; not proven: the count cannot be closed ({'; '.join(open_ends)}): extend the data"
           if open_ends else ""))


def nyquist_open_ends(f_hz: np.ndarray, lv: np.ndarray, n_integrators: int) -> list[str]:
    """Why a Nyquist count on data alone would not close (empty: it closes).

    Beyond the last frequency the count assumes ``|L| < 1`` (then ``1 + L`` stays in
    the right half-plane and cannot wind): the data must end with ``|L| < 0.5``.
    Below the first, with ``n`` poles at 0, it assumes ``L ~ c / (j w)^n`` with ``c``
    real (the indentation adds ``-n pi``): the first point must be that asymptote,
    ``|L| > 2`` and the phase of ``L (j w)^n`` within 20 deg of 0 or 180 deg.
    """
    out = []
    hi = float(abs(lv[-1]))
    if not hi < 0.5:
        out.append(f"|L| = {hi:.3g} at the last frequency {f_hz[-1]:.4g} Hz, needs < 0.5")
    if n_integrators:
        c = lv[0] * (2j * np.pi * f_hz[0]) ** n_integrators
        dev = float(np.degrees(abs(np.angle(c * np.sign(c.real or 1.0)))))
        if not (abs(lv[0]) > 2 and dev <= 20):
            out.append(f"at the first frequency {f_hz[0]:.4g} Hz |L| = {abs(lv[0]):.3g} and "
                       f"{dev:.0f} deg off the {n_integrators}-integrator asymptote "
                       "(needs |L| > 2, <= 20 deg)")
    return out


def analyze(loop: Loop, reference: Loop | None = None, simulate: bool = True,
            spec_hz=None, figures: bool = True) -> Metrics:
    """All metrics of ``loop``; attenuation is relative to ``reference`` at the spec's
    disturbance frequencies ``spec_hz`` (default: eq. (3)'s on the HST).  ``figures``
    False leaves out what only the report reads: the 10-16 Hz suppression, the per-mode
    peaks (NaN, none) and the attenuation figures (none).  A member of an uncertainty
    set is judged by its verdicts alone, which refine the roll-off peak on its followed
    band and the attenuation on the requirement's band themselves: 7 of its 8 refined
    peaks were the report's (a member of specs/robust.toml judged in 12 ms
    instead of 21)."""
    f = analysis_grid_hz(loop, spec_hz=spec_hz)
    r = loop.responses(f)
    lv, mag = r["L"], np.abs(r["L"])
    gcs = gain_crossings(loop, f, lv)
    pcs = phase_crossings(loop, f, lv)
    notes = []
    # bandwidth: the highest gain crossing in the rigid-body range
    bws = loop.plant.bandwidth_search_hz
    bw = [c for c in gcs if bws[0] <= c.f_hz <= bws[1]]
    bandwidth = bw[-1].f_hz if bw else float("nan")
    pm = min(gcs, key=lambda c: c.value) if gcs else Crossing(float("nan"), float("inf"))
    upper = [c for c in pcs if c.value > 0]
    lower = [c for c in pcs if c.value < 0]
    gm = min(upper, key=lambda c: c.value) if upper else Crossing(float("nan"), float("inf"))
    lgm = max(lower, key=lambda c: c.value) if lower else Crossing(float("nan"), float("-inf"))
    ms = np.abs(r["S"]).max()
    mt = np.abs(r["T"]).max()
    alpha = 1.0 / np.abs(r["S"] - 0.5).max()
    dgm = 20 * np.log10((2 + alpha) / (2 - alpha)) if alpha < 2 else float("inf")
    dpm = np.degrees(2 * np.arctan(alpha / 2))
    hst = loop.plant.is_hst
    want = hst and figures
    modes = {f"{fm:g}": (fm * (1 - MODE_WINDOW_REL), fm * (1 + MODE_WINDOW_REL))
             for fm in (loop.plant.f_modes_hz if want else ())
             if TELESCOPE_BAND_HZ[0] <= fm <= TELESCOPE_BAND_HZ[1]}
    found = _peaks_db(loop, f, mag, [TELESCOPE_BAND_HZ, *modes.values()]) if want else []
    sup_db, sup_hz = found[0] if want else (np.nan, np.nan)
    peaks = {k: v[0] for k, v in zip(modes, found[1:])}
    s = 2j * np.pi * f
    wt = float(np.abs(weight_eq13(s) * r["T"]).max()) if hst else float("nan")
    th_exact, att, att_exact = {}, {}, {}
    for fd in (disturbance_hz(loop, spec_hz) if figures else ()):
        key = f"{fd:g}"
        td = _theta_d_exact(loop, fd)
        th_exact[key] = 20 * np.log10(td) if td > 0 else float("-inf")
        if reference is not None:
            att[key] = attenuation_band_db(loop, reference, fd, ANALYSIS_BAND_REL)[0]
            ref0 = _theta_d_exact(reference, fd)
            att_exact[key] = 20 * np.log10(ref0 / td) if td > 0 else float("inf")
    poles, note = _stability(loop, f, lv)
    if note:
        notes.append(note)
    stable = bool(poles.real.max() < 0)
    # eq. (9) is the HST's scenario; other plants have none (yet): no time response
    if not simulate or not loop.plant.has_ss:
        tm = TimeMetrics.nan()
    elif loop.scenario is not None:  # the spec's [scenario]
        tm = scenario_metrics(loop)
    else:
        tm = time_metrics(time_response(loop)) if hst else TimeMetrics.nan()
    return Metrics(
        bandwidth_hz=bandwidth, phase_margin_deg=pm.value, phase_margin_hz=pm.f_hz,
        gain_margin_db=gm.value, gain_margin_hz=gm.f_hz,
        lower_gain_margin_db=lgm.value, lower_gain_margin_hz=lgm.f_hz,
        gain_crossings=gcs, phase_crossings=pcs,
        ms_db=20 * np.log10(ms), mt_db=20 * np.log10(mt), disk_alpha=alpha,
        disk_gain_margin_db=dgm, disk_phase_margin_deg=dpm,
        suppression_db=-sup_db, suppression_hz=sup_hz, mode_peaks_db=peaks,
        theta_d_db=th_exact, attenuation_db=att, attenuation_exact_db=att_exact,
        wt_hinf=wt, stable=stable,
        max_pole_real=float(poles.real.max()) if loop.plant.has_ss else float("nan"),
        n_poles=len(poles) if loop.plant.has_ss else 0,
        peak_pointing_arcsec=tm.peak_arcsec,
        residual_after_150s_arcsec=tm.residual_after_150s_arcsec,
        settle_below_req_s=tm.settle_below_req_s, peak_torque_nm=tm.peak_torque_nm,
        transient_energy_arcsec2_s=tm.energy_arcsec2_s,
        grid_points=len(f), notes=notes,
        unstable_pole_hz=sorted({round(float(abs(q.imag)) / (2 * np.pi), 9)
                                 for q in poles if q.real >= 0}) if loop.plant.has_ss else [],
    )


def published_metrics(delay: str = "paper", names: tuple[str, ...] | None = None
                      ) -> dict[str, Metrics]:
    """The paper's designs (default: all of :data:`~hsttune.model.designs.PUBLISHED`)
    under the independent analysis, attenuation relative to the original."""
    ref = Loop.of(published("original"), delay)
    return {n: analyze(Loop.of(published(n), delay), ref) for n in (names or PUBLISHED)}

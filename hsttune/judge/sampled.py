"""The exact sampled-data loop: K(z) at 40 Hz on the ZOH plant with its 8 ms delay.

No Pade forms and no ``e^{-sT}`` factors: the plant's u-path (``ss_loop``, else
``ss_normalized``) is discretized with the matrix exponential.

The plant's fractional-delay ZOH equivalent is :mod:`hsttune.model.zoh`'s.

Loop convention of :mod:`hsttune.model.loop`: ``u_n[k] = -K(z) theta[k]``, ``L(z) = K(z)
Gd(z)``, wheel torque ``u = I u_n``; the disturbance d enters where u does.  Modes above
the Nyquist frequency (20 Hz) fold: Gd(z) is the exact ZOH equivalent, so it aliases them
by itself; only the frequency grid has to know (:func:`fold_hz`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from hsttune.model.linalg import eigvals, expm
from hsttune.judge.brent import bounded_mins, hypot_abs
from hsttune.judge.analysis import (
    MODE_WINDOW_REL,
    TELESCOPE_BAND_HZ,
    Crossing,
    TimeResponse,
    time_metrics,
)
from hsttune.judge.fmt import metrics_json
from hsttune.judge.intersample import held_torque, intersample_rows
from hsttune.judge.refine import bracketed_roots
from hsttune.judge.timeresponse import orbit_outputs
from hsttune.judge.sampledatt import SampledOpenLoop, attenuation_band_db
from hsttune.model.blocks import Controller
from hsttune.model.designs import published
from hsttune.model.discrete import Implementation, Realization, realize
from hsttune.model.grids import Resonance, band_grid_hz, frequency_grid_hz
from hsttune.model.loop import series
from hsttune.model.plant import Plant, StateSpace, hst_plant
from hsttune.model.scenario import DISTURBANCE_AMPLITUDE_NM, DISTURBANCE_HZ, RAD_TO_ARCSEC
from hsttune.model.zoh import DiscretePlant, discretize

F_MIN_HZ = 1e-3
SIM_END_S = 200.0
N_PER_SAMPLE = 5  # output instants per sample period


# --------------------------------------------------------------------------
# controller
# --------------------------------------------------------------------------

def sos_state_space(realization: Realization) -> StateSpace:
    """Cascade of transposed direct-form II sections (the flight code's recursion):
    ``y = b0 u + s1; s1' = (b1 - a1 b0) u - a1 s1 + s2; s2' = (b2 - a2 b0) u - a2 s1``."""
    ss = None
    for s in realization.sections:
        (b0, b1, b2), (_, a1, a2) = s.b, s.a
        sec = StateSpace(np.array([[-a1, 1.0], [-a2, 0.0]]),
                         np.array([[b1 - a1 * b0], [b2 - a2 * b0]]),
                         np.array([[1.0, 0.0]]), np.array([[b0]]))
        ss = sec if ss is None else series(ss, sec)
    return ss


def fold_hz(f_hz: float, sample_s: float) -> float:
    """Where a continuous frequency appears on the unit circle, in [0, 1/(2T)]."""
    fs = 1.0 / sample_s
    return abs(((f_hz + fs / 2) % fs) - fs / 2)


def _z_resonances(roots: np.ndarray, t_s: float, zeta_max: float = 0.2) -> list[Resonance]:
    """(f, zeta) of the lightly damped z-roots (upper half plane), via s = ln(z)/T."""
    out = []
    for z in np.asarray(roots, dtype=complex):
        if z.imag > 1e-12 and abs(z) > 0:
            s = np.log(z) / t_s
            zeta = -s.real / abs(s)
            if zeta < zeta_max:
                out.append(Resonance(s.imag / (2 * np.pi),
                                     0.0 if abs(abs(z) - 1) < 1e-12 else zeta))
    return out


# --------------------------------------------------------------------------
# the loop
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class SampledMargins:
    bandwidth_hz: float
    phase_margin_deg: float
    phase_margin_hz: float
    gain_margin_db: float
    gain_margin_hz: float
    lower_gain_margin_db: float
    lower_gain_margin_hz: float
    gain_crossings: list[Crossing]
    phase_crossings: list[Crossing]


@dataclass(frozen=True, eq=False)
class SampledLoop:
    """K(z) (cascade SOS, as stored) on the ZOH plant with the fractional delay."""

    realization: Realization
    plant: Plant
    dplant: DiscretePlant
    controller: StateSpace

    @property
    def sample_s(self) -> float:
        return self.realization.sample_s

    @property
    def nyquist_hz(self) -> float:
        return 0.5 / self.sample_s

    def K(self, f_hz: np.ndarray) -> np.ndarray:
        return self.realization.response(f_hz)

    def L(self, f_hz: np.ndarray) -> np.ndarray:
        """``L(e^{j 2 pi f T}) = K Gd`` for f in (0, 1/(2T)]."""
        k, g = self._kg(f_hz)
        return k * g

    def _kg(self, f_hz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(K, Gd)`` at ``f_hz``; on a grid of :meth:`grid_hz` (that very array) computed
        once per loop: the margins, the responses and the peaks all read that grid."""
        memo = self.__dict__.get("_on_grid", {})
        hit = memo.get(id(f_hz))
        if hit is not None and hit[0] is f_hz:
            return hit[1], hit[2]
        k, g = self.K(f_hz), self.dplant.response(f_hz)
        if self._is_grid(f_hz):
            for v in (k, g):
                v.setflags(write=False)
            self.__dict__.setdefault("_on_grid", {})[id(f_hz)] = (f_hz, k, g)
        return k, g

    def _is_grid(self, f_hz) -> bool:
        return any(f_hz is grid for grid in self.__dict__.get("_grids", {}).values())

    def responses(self, f_hz: np.ndarray) -> dict[str, np.ndarray]:
        """L, S, T and theta/d (rad/(N m)) for a ZOH-held d through u's channel (Gd/I)."""
        k, g = self._kg(f_hz)
        lo = k * g
        sens = 1.0 / (1.0 + lo)
        return {"L": lo, "S": sens, "T": lo * sens, "theta_d": g / self.plant.inertia_kg_m2 * sens}

    def closed_loop(self) -> StateSpace:
        """States [x; u_{k-1}; controller]; input a ZOH-held d (N m) added to I u_k;
        outputs theta_k (rad) and the wheel torque I u_k (N m)."""
        p, k = self.dplant.augmented(), self.controller
        inertia = self.plant.inertia_kg_m2
        a = np.block([[p.a - p.b @ k.d @ p.c, -p.b @ k.c], [k.b @ p.c, k.a]])
        b = np.vstack([p.b / inertia, np.zeros((k.a.shape[0], 1))])
        c = np.vstack([np.hstack([p.c, np.zeros((1, k.a.shape[0]))]),
                       -inertia * np.hstack([k.d @ p.c, k.c])])
        return StateSpace(a, b, c, np.zeros((2, 1)))

    def eigenvalues(self) -> np.ndarray:
        return eigvals(self.closed_loop().a)

    @property
    def max_abs_eig(self) -> float:
        return float(np.abs(self.eigenvalues()).max())

    @property
    def stable(self) -> bool:
        return self.max_abs_eig < 1.0

    # ---- frequency grid and margins ----
    def unit_circle_poles_hz(self) -> np.ndarray:
        p = self.realization.poles_z()
        p = p[(np.abs(np.abs(p) - 1) < 1e-12) & (p.imag > 0)]
        return np.angle(p) / (2 * np.pi * self.sample_s)

    def grid_hz(self, n_log: int = 6000, n_per_resonance: int = 81) -> np.ndarray:
        """Log grid on (0, f_N) plus clusters at the folded plant modes, the discrete plant's
        zeros and K(z)'s lightly damped roots; K's unit-circle poles dropped.  Computed once
        per loop and arguments (read-only)."""
        grids = self.__dict__.setdefault("_grids", {})  # a frozen loop's own memo
        if (n_log, n_per_resonance) not in grids:
            f = self._grid_hz(n_log, n_per_resonance)
            f.setflags(write=False)
            grids[n_log, n_per_resonance] = f
        return grids[n_log, n_per_resonance]

    def _grid_hz(self, n_log: int, n_per_resonance: int) -> np.ndarray:
        t = self.sample_s
        res = [Resonance(fold_hz(f, t), z) for f, z in self.plant.resonances()]
        pa = self.dplant.augmented()
        n = pa.a.shape[0]
        e = np.zeros((n + 1, n + 1))
        e[:n, :n] = np.eye(n)
        zeros = eigvals(np.block([[pa.a, pa.b], [pa.c, pa.d]]), e)
        res += _z_resonances(zeros[np.isfinite(zeros)], t)
        r = self.realization
        res += _z_resonances(np.concatenate([r.poles_z(), r.zeros_z()]), t)
        extra = [band_grid_hz(f, 0.02, 81) for f in (DISTURBANCE_HZ if self.plant.is_hst else ())]
        extra = np.concatenate(extra) if extra else ()
        f_min = F_MIN_HZ if self.plant.is_hst else min(self.plant.f_range_hz[0],
                                                       0.01 * self.nyquist_hz)
        f = frequency_grid_hz(f_min, self.nyquist_hz * (1 - 1e-9), n_log,
                              [x for x in res if 0 < x.f_hz < self.nyquist_hz],
                              n_per_resonance, extra)
        return self.off_poles(f)

    def off_poles(self, f: np.ndarray, rel: float = 1e-9) -> np.ndarray:
        keep = np.ones(len(f), dtype=bool)
        for fa in self.unit_circle_poles_hz():
            keep &= np.abs(f - fa) > rel * fa
        return f[keep]

    def _at(self, f: float) -> complex:
        return complex(self.L(np.array([f]))[0])

    def margins(self, f_hz: np.ndarray | None = None) -> SampledMargins:
        """:mod:`hsttune.judge.analysis`'s definitions on the unit circle (PM, upper/lower GM
        at every negative-real crossing, z = 1 and z = -1 included, the bandwidth)."""
        f = self.grid_hz() if f_hz is None else f_hz
        lv = self.L(f)
        g = np.log(np.abs(lv))
        i = np.nonzero(np.sign(g[:-1]) * np.sign(g[1:]) < 0)[0]
        fc = bracketed_roots(lambda x: np.log(np.abs(self.L(x))), f[i], f[i + 1])
        gcs = [Crossing(float(x), 180.0 - abs(np.degrees(np.angle(v))))
               for x, v in zip(fc, self.L(fc)) if np.isfinite(x)]
        pcs, im, re = [], lv.imag, lv.real
        i = np.nonzero((np.sign(im[:-1]) * np.sign(im[1:]) < 0) & (re[:-1] < 0) & (re[1:] < 0))[0]
        fc = bracketed_roots(lambda x: self.L(x).imag, f[i], f[i + 1])
        for x, lc in zip(fc, self.L(fc)):
            if abs(lc.imag) <= 1e-6 * abs(lc) and np.isfinite(abs(lc)) and lc.real < 0:
                pcs.append(Crossing(float(x), -20 * np.log10(abs(lc))))
        ln = self._at(self.nyquist_hz)  # z = -1: L is real there (0 if K has zeros at -1)
        if np.isfinite(abs(ln)) and ln.real < 0 and abs(ln) > 1e-10:
            pcs.append(Crossing(self.nyquist_hz, -20 * np.log10(abs(ln))))
        pcs = self._dc_crossing() + pcs
        bws = self.plant.bandwidth_search_hz
        bw = [c for c in gcs if bws[0] <= c.f_hz <= bws[1]]
        pm = min(gcs, key=lambda c: c.value) if gcs else Crossing(float("nan"), float("inf"))
        up = [c for c in pcs if c.value > 0]
        lo = [c for c in pcs if c.value < 0]
        gm = min(up, key=lambda c: c.value) if up else Crossing(float("nan"), float("inf"))
        lgm = max(lo, key=lambda c: c.value) if lo else Crossing(float("nan"), float("-inf"))
        return SampledMargins(bw[-1].f_hz if bw else float("nan"), pm.value, pm.f_hz,
                              gm.value, gm.f_hz, lgm.value, lgm.f_hz, gcs, pcs)

    def _dc_crossing(self) -> list[Crossing]:
        """z = 1 (f = 0) when L(1) is finite, real and negative (no integrator in G or K)."""
        if self.plant.integrators or np.any(np.abs(self.realization.poles_z() - 1) < 1e-9):
            return []
        with np.errstate(all="ignore"):
            l1 = self._at(0.0)
        ok = np.isfinite(abs(l1)) and l1.real < 0 and abs(l1.imag) <= 1e-9 * abs(l1)
        return [Crossing(0.0, -20 * np.log10(abs(l1)))] if ok else []

    def peak_db(self, lo_hz: float, hi_hz: float, f_hz: np.ndarray | None = None
                ) -> tuple[float, float]:
        """Max of 20 log10 |L| over [lo, hi] Hz on the grid, refined: (dB, Hz)."""
        return self.peaks_db([(lo_hz, hi_hz)], f_hz)[0]

    def peaks_db(self, bands: list[tuple[float, float]], f_hz: np.ndarray | None = None
                 ) -> list[tuple[float, float]]:
        """:meth:`peak_db` of each band, refined together (:func:`bounded_mins`).  On the
        loop's own grid once per band (the report's 10-16 Hz suppression, a roll-off
        requirement and its soft goal share it)."""
        f = self.grid_hz() if f_hz is None else f_hz
        memo = self.__dict__.setdefault("_band_peaks", {}) if f is self.grid_hz() else {}
        keys = [(float(lo), float(hi)) for lo, hi in bands]
        todo = [k for k in dict.fromkeys(keys) if k not in memo]
        grids, brackets = [], []
        for lo_hz, hi_hz in todo:
            inside = (f >= lo_hz) & (f <= hi_hz)
            edges = np.array([lo_hz, hi_hz])  # the band edges included: a peak may sit on one
            l_in = self.L(f)[inside] if self._is_grid(f) else self.L(f[inside])
            fb, first = np.unique(np.concatenate([f[inside], edges]), return_index=True)
            mag = np.abs(np.concatenate([l_in, self.L(edges)]))[first]
            i = int(np.argmax(mag))
            a, b = fb[max(i - 1, 0)], fb[min(i + 1, len(fb) - 1)]
            grids.append((fb[i], mag[i], b > a))
            brackets += [(a, b, 1e-9 * a)] if b > a else []
        found = iter(bounded_mins(lambda x: -hypot_abs(self.L(x)), brackets))
        for key, (best_f, best, refined) in zip(todo, grids):
            if refined:
                x, fun, _ = next(found)
                if -fun > best:
                    best_f, best = x, -fun
            memo[key] = (float(20 * np.log10(best)), float(best_f))
        return [memo[k] for k in keys]

    # ---- eq. (9) with the continuous plant between samples ----
    def simulate(self, t_end_s: float = SIM_END_S) -> TimeResponse:
        """Response to eq. (9) from rest: K(z) at the samples, the plant continuous.

        The plant is augmented with the sine exosystem of d(t) and the held torque, so the
        propagation over [kT, kT + tau) and [kT + tau, (k+1)T) is one exact matrix
        exponential each; theta is read every T/5 = 5 ms (the grid of
        analysis.time_response) and the torque is the held value.
        """
        t, tau = self.sample_s, self.dplant.delay_s
        gp, inertia = self.plant.ss_normalized(), self.plant.inertia_kg_m2
        n, m = gp.a.shape[0], 2 * len(DISTURBANCE_HZ)
        nz = n + m + 1  # [x; exosystem (sin, cos) pairs; held u_n]
        mc = np.zeros((nz, nz))
        mc[:n, :n] = gp.a
        mc[:n, -1:] = gp.b
        z0 = np.zeros(nz)
        bd = self.plant.disturbance_input()[:, 0]  # d's input column (N m)
        for j, fd in enumerate(DISTURBANCE_HZ):
            k, w = n + 2 * j, 2 * np.pi * fd
            mc[k, k + 1], mc[k + 1, k] = w, -w
            mc[:n, k] = bd  # d = sum of the sin states
            z0[k + 1] = DISTURBANCE_AMPLITUDE_NM  # sin(0) = 0, cos(0) = A
        p1, p2 = expm(mc * tau), expm(mc * (t - tau))
        ctl = self.controller
        nq = ctl.a.shape[0]
        cx = np.concatenate([gp.c[0], np.zeros(m + 1)])
        ku = -np.concatenate([ctl.d[0, 0] * cx, ctl.c[0]])  # u_k = ku @ [z_k; q_k]
        last = np.zeros(nz)
        last[-1] = 1.0
        hold = np.eye(nz) - np.outer(last, last)  # drop u_{k-1}, then insert u_k
        top = p2 @ (np.hstack([hold @ p1, np.zeros((nz, nq))]) + np.outer(last, ku))
        bot = np.hstack([np.outer(ctl.b[:, 0], cx), ctl.a])
        step = np.vstack([top, bot])
        steps = int(round(t_end_s / t))
        offs = t * np.arange(N_PER_SAMPLE) / N_PER_SAMPLE  # the 5 ms grid of the analysis
        rows = intersample_rows(cx, mc, p1, hold, ku, nq, offs, tau)
        y = orbit_outputs(step, np.concatenate([z0, np.zeros(nq)]), steps + 1, rows)
        keep = steps * N_PER_SAMPLE + 1  # the last sample, t = t_end, alone
        tt = (np.arange(steps + 1)[:, None] * t + offs[None, :]).ravel()[:keep]
        th = y[:, :N_PER_SAMPLE].ravel()[:keep]
        u = held_torque(y, offs, tau)[:keep]
        d = sum(DISTURBANCE_AMPLITUDE_NM * np.sin(2 * np.pi * fd * tt) for fd in DISTURBANCE_HZ)
        return TimeResponse(tt, th * RAD_TO_ARCSEC, inertia * u, d)


def reference_loop(loop: SampledLoop, name: str = "original") -> SampledLoop:
    """The published design ``name`` realized with ``loop``'s implementation, on ``loop``'s
    own sampled plant (its ZOH equivalent shared, not computed again): the reference of
    the attenuation ratio.  The realization and its state space are made once per
    implementation (the robust check asks for one per member of the set)."""
    real, ss = _published_realized(name, loop.realization.implementation)
    return SampledLoop(real, loop.plant, loop.dplant, ss)


@lru_cache(maxsize=8)
def _published_realized(name: str, impl: Implementation) -> tuple[Realization, StateSpace]:
    real = realize(published(name), impl)
    return real, sos_state_space(real)


def sampled_loop(controller_or_realization: Controller | Realization, plant: Plant | None = None,
                 impl: Implementation = Implementation()) -> SampledLoop:
    """The sampled-data loop of a realization (or of a controller realized with ``impl``)."""
    r = controller_or_realization
    if not isinstance(r, Realization):
        r = realize(r, impl)
    plant = plant if plant is not None else hst_plant()
    dp = discretize(getattr(plant, "ss_loop", plant.ss_normalized)(), r.sample_s,
                    r.implementation.compute_delay_s)  # u's path: the loop's states
    return SampledLoop(r, plant, dp, sos_state_space(r))


# --------------------------------------------------------------------------
# everything
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class SampledMetrics:
    """Figures of merit of the sampled-data loop (Hz, dB, deg, arcsec, N m, s)."""

    sample_s: float
    compute_delay_s: float
    method: str
    word: str
    bandwidth_hz: float
    phase_margin_deg: float
    phase_margin_hz: float
    gain_margin_db: float
    gain_margin_hz: float
    lower_gain_margin_db: float
    lower_gain_margin_hz: float
    gain_crossings: list[Crossing]
    phase_crossings: list[Crossing]
    ms_db: float
    mt_db: float
    suppression_db: float
    suppression_hz: float
    mode_peaks_db: dict[str, float]
    attenuation_db: dict[str, float]  # vs the reference, worst over +-2 %
    attenuation_exact_db: dict[str, float]  # vs the reference at the exact frequency
    stable: bool
    max_abs_eig: float
    n_eig: int
    peak_pointing_arcsec: float
    residual_after_150s_arcsec: float
    settle_below_req_s: float
    peak_torque_nm: float
    transient_energy_arcsec2_s: float
    grid_points: int = 0
    notes: list[str] = field(default_factory=list)

    def to_json(self) -> dict:
        return metrics_json(self)


def analyze_sampled(realization: Realization | Controller | SampledLoop,
                    plant: Plant | None = None,
                    reference: SampledLoop | None = None, simulate: bool = True,
                    impl: Implementation = Implementation(), spec_hz=None,
                    figures: bool = True) -> SampledMetrics:
    """All sampled-data figures; attenuation relative to ``reference`` (default: the
    original controller realized with the same implementation) at the spec's disturbance
    frequencies ``spec_hz`` (default: eq. (3)'s on the HST, none elsewhere).  ``figures``
    False: without the report's figures (10-16 Hz suppression, per-mode peaks,
    attenuation), as :func:`hsttune.judge.analysis.analyze`.  A :class:`SampledLoop` is
    judged as it is (``plant`` and ``impl`` are its own), with what it has computed
    already: its grid and the responses on it."""
    loop = (realization if isinstance(realization, SampledLoop)
            else sampled_loop(realization, plant, impl))
    im = loop.realization.implementation
    hst = loop.plant.is_hst
    if reference is None:
        reference = reference_loop(loop) if hst else SampledOpenLoop(loop)
    f = loop.grid_hz()
    r = loop.responses(f)
    mg = loop.margins(f)
    want = hst and figures
    modes = {}  # the telescope modes' windows (folded), refined with the band's peak
    for fm in (loop.plant.f_modes_hz if want else ()):
        fa = fold_hz(fm, loop.sample_s)
        if TELESCOPE_BAND_HZ[0] <= fa <= TELESCOPE_BAND_HZ[1]:
            modes[f"{fm:g}"] = (fa * (1 - MODE_WINDOW_REL), fa * (1 + MODE_WINDOW_REL))
    found = loop.peaks_db([TELESCOPE_BAND_HZ, *modes.values()], f) if want else []
    sup_db, sup_hz = found[0] if want else (np.nan, np.nan)
    peaks = {k: v[0] for k, v in zip(modes, found[1:])}
    att, att_exact = {}, {}
    for fd in (() if not figures else spec_hz if spec_hz is not None
               else DISTURBANCE_HZ if hst else ()):
        key = f"{fd:g}"
        att[key] = attenuation_band_db(loop, reference, fd)[0]
        with np.errstate(all="ignore"):
            ours = abs(loop.responses(np.array([fd]))["theta_d"][0])
            ref = abs(reference.responses(np.array([fd]))["theta_d"][0])
            att_exact[key] = float(20 * np.log10(ref / ours)) if ours > 0 else float("inf")
    eig = loop.eigenvalues()
    tm = time_metrics(loop.simulate()) if simulate and hst else None
    nan = float("nan")
    notes = list(loop.realization.notes) + [
        "theta/d for a ZOH-held d through u's channel; the attenuation ratio is |1+L|/|1+L_ref|",
        "time response: the continuous plant between samples (exact), d(t) continuous"]
    return SampledMetrics(
        sample_s=loop.sample_s, compute_delay_s=im.compute_delay_s, method=im.method,
        word=im.word, bandwidth_hz=mg.bandwidth_hz, phase_margin_deg=mg.phase_margin_deg,
        phase_margin_hz=mg.phase_margin_hz, gain_margin_db=mg.gain_margin_db,
        gain_margin_hz=mg.gain_margin_hz, lower_gain_margin_db=mg.lower_gain_margin_db,
        lower_gain_margin_hz=mg.lower_gain_margin_hz, gain_crossings=mg.gain_crossings,
        phase_crossings=mg.phase_crossings,
        ms_db=float(20 * np.log10(np.abs(r["S"]).max())),
        mt_db=float(20 * np.log10(np.abs(r["T"]).max())),
        suppression_db=-sup_db, suppression_hz=sup_hz, mode_peaks_db=peaks,
        attenuation_db=att, attenuation_exact_db=att_exact,
        stable=bool(np.abs(eig).max() < 1), max_abs_eig=float(np.abs(eig).max()),
        n_eig=len(eig),
        peak_pointing_arcsec=tm.peak_arcsec if tm else nan,
        residual_after_150s_arcsec=tm.residual_after_150s_arcsec if tm else nan,
        settle_below_req_s=tm.settle_below_req_s if tm else nan,
        peak_torque_nm=tm.peak_torque_nm if tm else nan,
        transient_energy_arcsec2_s=tm.energy_arcsec2_s if tm else nan,
        grid_points=len(f), notes=notes)

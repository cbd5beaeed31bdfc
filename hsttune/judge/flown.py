"""The design as flown: its stored 40 Hz realization judged in the exact sampled-data loop.

The continuous K(s) is a step on the way.  :func:`flown_check` realizes the
controller as the spec's ``[implementation]`` says (second-order sections,
coefficients rounded to the word length as stored), builds the exact
sampled-data loop (:mod:`hsttune.judge.sampled`: ZOH plant by the matrix
exponential, the computational delay as a fractional delay, the continuous
plant between samples in the eq. (9) simulation) and judges every hard
requirement there by its own definition.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from hsttune.judge.sampled import (SampledLoop, SampledMetrics, analyze_sampled, reference_loop,
                                   sampled_loop)
from hsttune.judge.sampledatt import SampledOpenLoop, attenuation_band_db
from hsttune.judge.sampledscenario import simulate_scenario
from hsttune.judge.timeresponse import settling_time, worst_after
from hsttune.judge.verdicts import Verdict, verdict
from hsttune.model.blocks import Controller
from hsttune.model.directform import direct_form_warning
from hsttune.model.discrete import Realization, realize
from hsttune.model.plant import Plant
from hsttune.spec.requirements import Requirement
from hsttune.spec.specfile import Spec

# the solver's own bounds, not requirements of the flight (the roll-off envelope over an
# uncertainty set: the members themselves are judged as flown by judge.robust)
NLP_DEVICES = frozenset({"rolloff_envelope"})
LOOP_FREE = frozenset({"margins", "bandwidth", "sensitivity", "transient", "torque", "pointing"})


@dataclass(frozen=True)
class FlownCheck:
    """A realization and its judgement in the sampled-data loop."""

    realization: Realization
    metrics: SampledMetrics
    verdicts: tuple[Verdict, ...]
    hard: frozenset[str]
    warnings: tuple[str, ...] = ()

    @property
    def ok(self) -> bool:
        """Stable (every eigenvalue inside the unit circle) and every hard requirement met."""
        return bool(self.metrics.stable) and all(v.met for v in self.verdicts
                                                 if v.name in self.hard)

    def failing(self) -> list[Verdict]:
        return [v for v in self.verdicts if v.name in self.hard and not v.met]


def flown_verdict(r: Requirement, m: SampledMetrics, loop: SampledLoop,
                  reference: SampledLoop, scenario=None, response=None) -> Verdict:
    """Judge ``r`` in the sampled-data loop, by the same definitions as the continuous judge
    (``scenario``/``response``: the spec's [scenario] and its sampled-data simulation)."""
    if r.kind == "settling":
        worst = worst_after(response, r.after_s)
        sl = r.threshold - worst
        return Verdict(r.name, bool(sl >= 0), sl, "y", float("nan"),
                       f"max |error| after {r.after_s:g} s = {worst:.4g} as flown "
                       f"(max {r.threshold:g})")
    if r.kind in LOOP_FREE:  # these read the metrics only
        return verdict(r, m, SimpleNamespace(scenario=scenario) if scenario is not None else None)
    if r.kind == "rolloff":
        peak_db, f = loop.peak_db(*r.band_hz)
        sl = -peak_db - r.min_db
        return Verdict(r.name, bool(sl >= 0), sl, "dB", f,
                       f"suppression {-peak_db:.2f} dB over {r.band_hz[0]:g}-{r.band_hz[1]:g} Hz "
                       f"as flown (min {r.min_db:g})")
    if r.kind == "attenuation":
        worst, where = float("inf"), float("nan")
        for f in r.f_hz:
            a, fw = attenuation_band_db(loop, reference, f, r.rel_band)
            if a - r.min_db < worst:
                worst, where = a - r.min_db, fw
        return Verdict(r.name, bool(worst >= 0), worst, "dB", where,
                       f"worst attenuation over +-{100 * r.rel_band:g} % {worst + r.min_db:.2f} dB "
                       f"as flown (min {r.min_db:g})")
    if r.kind == "low_frequency_gain":
        val = 20 * np.log10(abs(loop.L(np.array([r.f_hz]))[0]))
        sl = val - r.min_db
        return Verdict(r.name, bool(sl >= 0), sl, "dB", r.f_hz,
                       f"|L({r.f_hz:g} Hz)| = {val:.1f} dB as flown (min {r.min_db:g})")
    raise ValueError(f"no sampled-data judgement for requirement kind {r.kind!r}")


def flown_check(spec: Spec, controller: Controller | Realization, plant: Plant | None = None,
                simulate: bool = True) -> FlownCheck:
    """Realize ``controller`` per ``spec.implementation`` (or take a stored
    :class:`Realization` as it is, e.g. ``design.json``'s ``controller.discrete``)
    and judge it as flown."""
    if isinstance(controller, Realization):
        real = controller
        impl = real.implementation
    else:
        impl = spec.implementation
        real = realize(controller, impl)
    plant = plant if plant is not None else spec.plant
    loop = sampled_loop(real, plant, impl)
    ref = reference_loop(loop) if plant.is_hst else SampledOpenLoop(loop)
    with np.errstate(all="ignore"):
        sc = spec.scenario
        m = analyze_sampled(loop, reference=ref, simulate=simulate and sc is None,
                            spec_hz=spec.disturbance_hz)  # the verdicts' own loop
        resp = simulate_scenario(loop, sc) if simulate and sc is not None else None
        if resp is not None:  # the [scenario]'s figures as flown
            e = np.abs(resp.error)
            m = dataclasses.replace(
                m, peak_pointing_arcsec=float(e.max()),
                residual_after_150s_arcsec=float(e[resp.t_s >= 0.75 * sc.duration_s].max()),
                settle_below_req_s=settling_time(resp, 0.007) if plant.is_hst else float("nan"),
                peak_torque_nm=float(np.abs(resp.u).max()),
                transient_energy_arcsec2_s=float(np.sum(resp.error[:-1] ** 2) *
                                                 (resp.t_s[1] - resp.t_s[0])))
        timed = simulate and (sc is not None or plant.is_hst)
        vs = tuple(flown_verdict(r, m, loop, ref, sc, resp) for r in spec.requirements
                   if (timed or r.kind not in ("torque", "pointing", "transient", "settling"))
                   and r.kind not in NLP_DEVICES)
    warn = direct_form_warning(real, impl.word)
    return FlownCheck(real, m, vs, frozenset(r.name for r in spec.requirements
                                             if r.hard and r.kind not in NLP_DEVICES),
                      tuple(w for w in (warn,) if w))

"""A spec's ``[scenario]`` in the exact sampled-data loop (the flown judgement of time).

The construction of :meth:`hsttune.judge.sampled.SampledLoop.simulate` (eq. 9), for any
scenario: the continuous plant is augmented with the input's exosystem (a (sin, cos) pair
per sine, a constant for the step; the impulse is the initial plant state ``B_d A``) and
the held control, so each of [kT, kT + tau) and [kT + tau, (k+1)T) is one matrix
exponential; K(z) sees ``y_k`` (disturbance input) or ``y_k - r_k`` (reference input).
The error is read every T / N_PER_SAMPLE; the control is the held value.
"""

from __future__ import annotations

import numpy as np

from hsttune.model.linalg import expm
from hsttune.judge.intersample import held_torque, intersample_rows
from hsttune.judge.sampled import N_PER_SAMPLE, SampledLoop
from hsttune.judge.timeresponse import ScenarioResponse, orbit_outputs
from hsttune.model.scenario import RAD_TO_ARCSEC, Scenario


def simulate_scenario(loop: SampledLoop, sc: Scenario) -> ScenarioResponse:
    """The sampled-data loop's response to ``sc`` from rest, over ``sc.duration_s``."""
    t, tau = loop.sample_s, loop.dplant.delay_s
    gp, inertia = loop.plant.ss_normalized(), loop.plant.inertia_kg_m2
    n = gp.a.shape[0]
    m = 2 * len(sc.f_hz) if sc.kind == "sines" else (1 if sc.kind == "step" else 0)
    nz = n + m + 1  # [x; exosystem; held u_n]
    mc = np.zeros((nz, nz))
    mc[:n, :n] = gp.a
    mc[:n, -1:] = gp.b
    z0, gen = np.zeros(nz), np.zeros(nz)  # gen: the input as a row on z
    bd = loop.plant.disturbance_input()[:, 0] if sc.input == "disturbance" else np.zeros(n)
    if sc.kind == "sines":
        for j, (amp, f) in enumerate(zip(sc.amplitudes, sc.f_hz)):
            k, w = n + 2 * j, 2 * np.pi * f
            mc[k, k + 1], mc[k + 1, k] = w, -w
            mc[:n, k] = bd
            z0[k + 1], gen[k] = amp, 1.0
    elif sc.kind == "step":
        mc[:n, n] = bd
        z0[n], gen[n] = sc.amplitudes[0], 1.0
    elif sc.input == "disturbance":
        z0[:n] = bd * sc.amplitudes[0]
    cx = np.concatenate([gp.c[0], np.zeros(m + 1)])
    ref = sc.input == "reference"
    ein = cx - gen if ref else cx  # what K(z) sees (its sign folded into u = -K ein)
    ctl = loop.controller
    nq = ctl.a.shape[0]
    p1, p2 = expm(mc * tau), expm(mc * (t - tau))
    ku = -np.concatenate([ctl.d[0, 0] * ein, ctl.c[0]])  # u_k = ku @ [z_k; q_k]
    last = np.zeros(nz)
    last[-1] = 1.0
    hold = np.eye(nz) - np.outer(last, last)
    top = p2 @ (np.hstack([hold @ p1, np.zeros((nz, nq))]) + np.outer(last, ku))
    bot = np.hstack([np.outer(ctl.b[:, 0], ein), ctl.a])
    step = np.vstack([top, bot])
    steps = int(round(sc.duration_s / t))
    offs = t * np.arange(N_PER_SAMPLE) / N_PER_SAMPLE
    out = (gen - cx) if ref else cx
    rows = intersample_rows(out, mc, p1, hold, ku, nq, offs, tau)
    y = orbit_outputs(step, np.concatenate([z0, np.zeros(nq)]), steps + 1, rows)
    keep = steps * N_PER_SAMPLE + 1
    tt = (np.arange(steps + 1)[:, None] * t + offs[None, :]).ravel()[:keep]
    e = y[:, :N_PER_SAMPLE].ravel()[:keep]
    u = held_torque(y, offs, tau)[:keep]
    scale = RAD_TO_ARCSEC if loop.plant.is_hst else 1.0
    return ScenarioResponse(tt, e * scale, inertia * u, sc.signal(tt))

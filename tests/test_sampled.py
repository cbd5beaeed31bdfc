"""The exact sampled-data loop against known answers.

* ZOH of the modal model = scipy.signal.cont2discrete (tau = 0); tau = T is a one-sample
  delay; tau = 8 ms = the two-interval composition from cont2discrete.
* Rigid body 1/s^2 with a pure gain k: closed forms.  The modified z-transform is
  ``G(z) = [s^2 z^2 + (s^2 + 4 s tau + tau^2) z + tau^2] / (2 z (z - 1)^2)`` with
  ``s = T - tau`` (tau = 0: ``T^2 (z+1) / (2 (z-1)^2)``).  On the unit circle, tau = 0,
  ``L = -k T^2 cos(wT/2) / (4 sin^2(wT/2)) e^{-jwT/2}``: the phase is -180 deg - wT/2, so
  there is no phase crossover (GM infinite), ``PM = wc T / 2`` with ``cos(wc T/2) = c``,
  ``4 c^2 + k T^2 c - 4 = 0``, and ``z^2 + (k T^2/2 - 2) z + 1 + k T^2/2 = 0``: unstable
  for every k > 0 (root product 1 + k T^2/2 > 1).
* Rigid body with a PD: margins against python-control's ``stability_margins`` of the
  closed-form G(z) times K(z) (an independent computation, dt = T).
* K = 0: the intersample simulation is d/(I s^2) exactly.
* The published classical design: margins within the issue's bands of the continuous
  ``paper`` figures; eq. (9) within 10 % of the continuous analysis.
"""

import json

import control
import numpy as np
import pytest
from scipy.optimize import brentq
from scipy.signal import cont2discrete

from hsttune.judge.sampled import analyze_sampled, discretize, sampled_loop
from hsttune.model.designs import published
from hsttune.model.discrete import Implementation, Realization, Section, realize
from hsttune.model.plant import Plant, hst_plant
from hsttune.model.scenario import DISTURBANCE_AMPLITUDE_NM, DISTURBANCE_HZ, RAD_TO_ARCSEC

T, TAU = 0.025, 0.008
RIGID = Plant((), ())


def gain_realization(b: tuple, tau: float) -> Realization:
    """K(z) = (b0 + b1 z^-1 + b2 z^-2), float64, with the computational delay tau."""
    return Realization(T, (Section(tuple(b), (1.0, 0.0, 0.0), "k", "gain"),),
                       Implementation(compute_delay_s=tau, word="float64"))


def g_closed_form(z: np.ndarray, tau: float) -> np.ndarray:
    sg = T - tau
    return (sg**2 * z**2 + (sg**2 + 4 * sg * tau + tau**2) * z + tau**2) / (2 * z * (z - 1) ** 2)


def test_zoh_matches_cont2discrete_and_the_delay_limits():
    """tau = 0: Phi, Gamma0 = cont2discrete zoh to 1e-10, Gamma1 = 0; tau = T: Gamma0 = 0,
    Gamma1 = the ZOH Gamma; tau = 8 ms: Gamma0 = Gamma(T - tau), Gamma1 = e^{A(T-tau)}
    Gamma(tau) from cont2discrete over the two intervals, to 1e-10."""
    g = hst_plant().ss_normalized()
    ad, bd, *_ = cont2discrete((g.a, g.b, g.c, g.d), T, method="zoh")
    d0 = discretize(g, T, 0.0)
    assert np.allclose(d0.phi, ad, rtol=0, atol=1e-10)
    assert np.allclose(d0.gamma0, bd, rtol=0, atol=1e-10)
    assert np.all(d0.gamma1 == 0)
    d1 = discretize(g, T, T)
    assert np.allclose(d1.phi, ad, atol=1e-10) and np.all(d1.gamma0 == 0)
    assert np.allclose(d1.gamma1, bd, rtol=0, atol=1e-10)
    f = np.geomspace(0.01, 19.9, 50)
    z = np.exp(2j * np.pi * f * T)
    assert np.allclose(d1.response(f) * z, d0.response(f), rtol=1e-9)  # one sample
    a1, b1, *_ = cont2discrete((g.a, g.b, g.c, g.d), T - TAU, method="zoh")
    _, bt, *_ = cont2discrete((g.a, g.b, g.c, g.d), TAU, method="zoh")
    d8 = discretize(g, T, TAU)
    assert np.allclose(d8.gamma0, b1, rtol=0, atol=1e-10)
    assert np.allclose(d8.gamma1, a1 @ bt, rtol=0, atol=1e-10)


@pytest.mark.parametrize("tau", [0.0, TAU, T])
def test_rigid_body_modified_z_transform(tau):
    """Gd of 1/s^2 equals the closed-form modified z-transform to 1e-10."""
    d = discretize(RIGID.ss_normalized(), T, tau)
    f = np.geomspace(0.01, 19.99, 200)
    assert np.allclose(d.response(f), g_closed_form(np.exp(2j * np.pi * f * T), tau), rtol=1e-10)


K_GAIN = (2 * np.pi * 1.0) ** 2  # continuous crossover 1 Hz


def test_pure_gain_rigid_body_tau0_closed_form():
    """PM = degrees(arccos c), f_c = 2 arccos(c)/(2 pi T); no phase crossing (GM inf);
    eigenvalues = roots of z^2 + (kT^2/2 - 2) z + 1 + kT^2/2: all to 1e-9."""
    k = K_GAIN
    loop = sampled_loop(gain_realization((k, 0, 0), 0.0), RIGID)
    m = loop.margins()
    c = (-k * T**2 + np.sqrt(k**2 * T**4 + 64)) / 8
    (gc,) = m.gain_crossings
    assert gc.value == pytest.approx(np.degrees(np.arccos(c)), rel=1e-9)
    assert gc.f_hz == pytest.approx(2 * np.arccos(c) / (2 * np.pi * T), rel=1e-9)
    assert m.phase_crossings == [] and m.gain_margin_db == np.inf
    eig = loop.eigenvalues()
    eig = np.sort_complex(eig[np.abs(eig) > 1e-9])
    want = np.sort_complex(np.roots([1, k * T**2 / 2 - 2, 1 + k * T**2 / 2]))
    assert np.allclose(eig, want, rtol=1e-9)
    assert not loop.stable and loop.max_abs_eig == pytest.approx(np.sqrt(1 + k * T**2 / 2))


def test_pure_gain_rigid_body_tau8ms_closed_form():
    """tau = 8 ms: the crossing of |k G| = 1 root-found on the closed form, PM to 1e-8;
    eigenvalues = roots of 2 z (z-1)^2 + k (s^2 z^2 + beta z + tau^2) to 1e-9.  On the
    circle Im(G e^{j theta} ...) keeps its sign: the phase crossing is only at z = -1,
    where G(-1) = s tau / 2 > 0 (positive real): no GM."""
    k = K_GAIN
    loop = sampled_loop(gain_realization((k, 0, 0), TAU), RIGID)
    m = loop.margins()

    def lcf(f):
        return k * g_closed_form(np.exp(2j * np.pi * f * T), TAU)

    fc = brentq(lambda f: abs(lcf(f)) - 1, 0.5, 5.0, xtol=1e-14)
    (gc,) = m.gain_crossings
    assert gc.f_hz == pytest.approx(fc, rel=1e-8)
    assert gc.value == pytest.approx(180 - abs(np.degrees(np.angle(lcf(fc)))), rel=1e-8)
    assert m.phase_crossings == []
    sg = T - TAU
    beta = sg**2 + 4 * sg * TAU + TAU**2
    char = np.polyadd(2 * np.polymul([1, 0], [1, -2, 1]), k * np.array([sg**2, beta, TAU**2]))
    eig = loop.eigenvalues()
    eig = np.sort_complex(eig[np.abs(eig) > 1e-9])
    assert np.allclose(eig, np.sort_complex(np.roots(char)), rtol=1e-9)
    assert not loop.stable


@pytest.mark.parametrize("tau", [0.0, TAU])
def test_pd_rigid_body_against_python_control(tau):
    """K(z) = kp + kd (1 - z^-1)/T on 1/s^2: PM, GM and both crossover frequencies agree
    with control.stability_margins of the closed-form G(z) K(z) (dt = T) to 1e-6."""
    kp, kd = 57.1, 7.22
    loop = sampled_loop(gain_realization((kp + kd / T, -kd / T, 0.0), tau), RIGID)
    m = loop.margins()
    sg = T - tau
    g = control.tf([sg**2, sg**2 + 4 * sg * tau + tau**2, tau**2], [2, -4, 2, 0], T)
    kz = control.tf([kp + kd / T, -kd / T], [1, 0], T)
    gm, pm, _, wpc, wgc, _ = control.stability_margins(kz * g)
    assert m.phase_margin_deg == pytest.approx(pm, rel=1e-6)
    assert m.phase_margin_hz == pytest.approx(wgc / (2 * np.pi), rel=1e-6)
    assert m.gain_margin_db == pytest.approx(20 * np.log10(gm), rel=1e-6)
    assert m.gain_margin_hz == pytest.approx(wpc / (2 * np.pi), rel=1e-6)
    assert loop.stable


def test_hst_loop_response_against_python_control():
    """tau = 0: L(e^{jwT}) = K(z) from the cascade times control.c2d(zoh) of the modal
    model evaluated by python-control, to 1e-8 (above 0.3 Hz, where the tf form of K
    is accurate; see test_discrete)."""
    r = realize(published("classical"), Implementation(compute_delay_s=0.0))
    loop = sampled_loop(r)
    g = hst_plant().ss_normalized()
    gd = control.c2d(control.ss(g.a, g.b, g.c, g.d), T, method="zoh")
    f = np.geomspace(0.3, 19.9, 300)
    z = np.exp(2j * np.pi * f * T)
    want = r.response(f) * np.array([complex(gd(zi)) for zi in z])
    assert np.allclose(loop.L(f), want, rtol=1e-8)


def test_intersample_simulation_is_exact():
    """K = 0 on 1/s^2: theta(t) = sum A/(I w^2) (w t - sin w t) at every 5 ms instant, to
    1e-9 relative; the torque is zero."""
    loop = sampled_loop(gain_realization((0.0, 0, 0), TAU), RIGID)
    tr = loop.simulate(t_end_s=20.0)
    i = RIGID.inertia_kg_m2
    want = sum(DISTURBANCE_AMPLITUDE_NM / (i * w**2) * (w * tr.t_s - np.sin(w * tr.t_s))
               for w in 2 * np.pi * np.asarray(DISTURBANCE_HZ)) * RAD_TO_ARCSEC
    assert np.allclose(np.diff(tr.t_s), T / 5) and tr.t_s[-1] == pytest.approx(20.0)
    assert np.allclose(tr.theta_arcsec, want, rtol=1e-9, atol=1e-12 * np.abs(want).max())
    assert np.all(tr.torque_nm == 0)


@pytest.fixture(scope="module")
def classical():
    return {m: analyze_sampled(published("classical"), impl=Implementation(method=m))
            for m in ("matched", "tustin")}


@pytest.mark.parametrize("method", ["matched", "tustin"])
def test_published_classical_margins_near_the_paper_model(classical, method):
    """Continuous `paper` model: PM 38.1 deg, GM 7.26 dB, bandwidth 1.51 Hz.  Measured
    (float32 cascade): matched PM 36.2, GM 6.82; tustin PM 39.7, GM 7.08.  Bands: the
    issue's -3...+8 deg and -1.3...+0.8 dB."""
    m = classical[method]
    assert m.stable and m.max_abs_eig < 1
    assert 38.08 - 3 <= m.phase_margin_deg <= 38.08 + 8
    assert 7.26 - 1.3 <= m.gain_margin_db <= 7.26 + 0.8
    assert m.bandwidth_hz == pytest.approx(1.51, abs=0.05)
    assert m.suppression_db > 6.0  # requirement 2
    assert all(a >= 20.0 for a in m.attenuation_db.values())  # requirement 3


def test_published_classical_eq9_simulation(classical):
    """Peak pointing within 10 % of the continuous 0.0310 arcsec, peak torque within 10 %
    of 0.418 N m (analysis.analyze, `paper` delay model)."""
    for m in classical.values():
        assert m.peak_pointing_arcsec == pytest.approx(0.0310, rel=0.10)
        assert m.peak_torque_nm == pytest.approx(0.418, rel=0.10)
        assert m.settle_below_req_s < 20.0


def test_metrics_to_json(classical):
    """inf -> "inf", nan -> None; the exact attenuation at a dipole frequency is finite
    only because float32 moved the dipole pole (by < 0.01 %)."""
    d = json.loads(json.dumps(classical["matched"].to_json()))
    assert d["stable"] is True and d["method"] == "matched" and d["word"] == "float32"
    assert isinstance(d["phase_crossings"][0], list)
    m = analyze_sampled(gain_realization((1.0, 0, 0), TAU), simulate=False)
    j = m.to_json()
    assert j["peak_pointing_arcsec"] is None
    assert all(v > 40 for v in classical["matched"].attenuation_exact_db.values())


def test_direct_form_in_float32_destabilizes_the_loop():
    """The classical design's 7th-order direct form with float32 coefficients (as a
    companion-form recursion) gives a closed-loop eigenvalue outside the unit circle; the
    float32 cascade is stable.  (Measured: max |eig| 1.021 vs 0.99991; 10 significant
    digits keep it stable, 9 do not.)"""
    from scipy.signal import tf2ss

    from hsttune.judge.sampled import SampledLoop
    from hsttune.model.directform import direct_form
    from hsttune.model.plant import StateSpace

    r = realize(published("classical"))
    loop = sampled_loop(r)
    assert loop.stable
    b, a = (x.astype(np.float32).astype(float) for x in direct_form(r))
    n = max(len(a), len(b))
    ctl = StateSpace(*tf2ss(np.pad(b, (0, n - len(b))), np.pad(a, (0, n - len(a)))))
    assert SampledLoop(r, loop.plant, loop.dplant, ctl).max_abs_eig > 1.0


def test_block_response_equals_the_dense_solve():
    """The modal plant's uncoupled 2x2 blocks, summed, give the response of the whole
    (zI - Phi)^-1 solve (an independent evaluation of the same matrices) to 1e-10."""
    import dataclasses

    p = dataclasses.replace(hst_plant(), zeta=0.0025, loop_gain=1.3)
    dp = discretize(p.ss_normalized(), 0.025, 0.008)
    assert len(dp.blocks) == 1 + len(p.f_modes_hz)  # rigid body + one per mode
    dense = dataclasses.replace(dp, blocks=())
    f = np.geomspace(1e-3, 19.99, 3001)
    a, b = dp.response(f), dense.response(f)
    assert np.max(np.abs(a - b) / np.abs(b)) < 1e-10


def test_orbit_by_doubling_is_the_step_by_step_recurrence():
    """judge.timeresponse.orbit (the simulations' x_k = phi^k x0): a rotation by
    0.01 rad per step (analytic: cos, sin of 0.01 k), and a random stable 30-state step
    against the Python loop it replaced, over 8,001 steps (eq. (9)'s 200 s at 40 Hz)."""
    from hsttune.judge.timeresponse import orbit

    c, s = np.cos(0.01), np.sin(0.01)
    x = orbit(np.array([[c, -s], [s, c]]), np.array([1.0, 0.0]), 8001)
    k = np.arange(8001)
    np.testing.assert_allclose(x[:, 0], np.cos(0.01 * k), atol=1e-11)
    np.testing.assert_allclose(x[:, 1], np.sin(0.01 * k), atol=1e-11)
    rng = np.random.default_rng(3)
    a = rng.normal(size=(30, 30))
    a *= 0.999 / max(abs(np.linalg.eigvals(a)))
    x0 = rng.normal(size=30)
    want = np.empty((8001, 30))
    want[0] = x0
    for i in range(8000):
        want[i + 1] = a @ want[i]
    got = orbit(a, x0, 8001)
    assert np.max(np.abs(got - want)) <= 1e-9 * np.max(np.abs(want))


@pytest.mark.parametrize("steps", [1, 2, 7, 8, 9, 40001])
def test_orbit_outputs_are_the_orbits_outputs(steps):
    """judge.timeresponse.orbit_outputs (states every 8th step, outputs in between)
    against the outputs of the full orbit, for step counts around the stride."""
    from hsttune.judge.timeresponse import orbit, orbit_outputs

    rng = np.random.default_rng(5)
    a = rng.normal(size=(30, 30))
    a *= 0.999 / max(abs(np.linalg.eigvals(a)))
    x0, outs = rng.normal(size=30), rng.normal(size=(3, 30))
    want = orbit(a, x0, steps) @ outs.T
    got = orbit_outputs(a, x0, steps, outs)
    assert got.shape == want.shape
    assert np.max(np.abs(got - want)) <= 1e-12 * np.max(np.abs(want))

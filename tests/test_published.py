"""The paper's published designs, analysed under the default (`paper`) delay model.

Tolerances are the ones of the foundation issue; the paper's figures are
quoted in Secs. II-IV.
"""

import subprocess
import sys

import control
import numpy as np
import pytest

from hsttune.judge.analysis import analyze
from hsttune.model.blocks import Block, Controller
from hsttune.model.designs import FIR_A, published
from hsttune.model.loop import Loop


@pytest.fixture(scope="module")
def metrics():
    ref = Loop.of(published("original"))
    return {n: analyze(Loop.of(published(n)), ref)
            for n in ("original", "classical-pid", "classical", "hinf")}


@pytest.mark.parametrize("name,bw,pm,gm,sup", [
    ("classical", 1.5, 38.0, 7.1, 12.0),
    ("hinf", 1.5, 37.0, 5.1, 21.0),
])
def test_margins_reproduce_the_paper(metrics, name, bw, pm, gm, sup):
    m = metrics[name]
    assert m.bandwidth_hz == pytest.approx(bw, abs=0.05)
    assert m.phase_margin_deg == pytest.approx(pm, abs=1.5)
    assert m.gain_margin_db == pytest.approx(gm, abs=0.4)
    assert m.suppression_db == pytest.approx(sup, abs=1.5)


def test_original_design(metrics):
    m = metrics["original"]
    assert m.bandwidth_hz == pytest.approx(1.03, abs=0.05)
    assert m.mode_peaks_db["13.201"] == pytest.approx(-2.3, abs=0.3)
    assert m.peak_pointing_arcsec == pytest.approx(0.1, rel=0.3)
    assert m.stable


@pytest.mark.parametrize("name", ["classical", "hinf"])
def test_new_designs_reject_the_disturbance(metrics, name):
    m = metrics[name]
    assert m.stable
    for f in ("0.12", "0.66"):
        att = m.attenuation_exact_db[f]
        assert att == "inf" or att >= 40.0
    assert m.peak_torque_nm < 2.5
    assert m.peak_pointing_arcsec < metrics["original"].peak_pointing_arcsec


def test_classical_pid_is_only_phase_stabilized(metrics):
    """Sec. III: with the FIR alone the 14 Hz modes exceed 0 dB yet the loop is stable."""
    m = metrics["classical-pid"]
    assert m.stable
    assert m.suppression_db < 0
    assert m.bandwidth_hz == pytest.approx(1.5, abs=0.06)


def test_fir_coefficient_is_the_fit_to_the_papers_2_3_db_suppression():
    """designs.FIR_A (the paper gives no FIR coefficients) is fitted so that the original
    design's loop-gain peak at the 13.2 Hz mode is Sec. II's "2.3-dB gain suppression":
    -2.3 dB within 0.05 dB there, and the peak crosses -2.3 dB between FIR_A - 0.002 and
    FIR_A + 0.002 (it falls ~0.15 dB per 0.001 of a), so no other nearby a fits."""

    def peak_db(a: float) -> float:
        c = Controller((Block("pid_fir", {"kp": 9.0, "ki": 0.05, "kd": 0.5, "fir_a": a},
                              "pid"),))
        return analyze(Loop.of(c), None, simulate=False).mode_peaks_db["13.201"]

    assert peak_db(FIR_A) == pytest.approx(-2.3, abs=0.05)
    assert peak_db(FIR_A - 0.002) > -2.3 > peak_db(FIR_A + 0.002)


@pytest.mark.parametrize("name", ["classical", "hinf"])
def test_margins_agree_with_python_control(name):
    """Under the rational eq45 model python-control's margins are reliable.

    ``control.stability_margins`` on the frequency response of the same
    rational loop (state space, no polynomial conversion) must find every
    gain crossing we find, with the same phase margin, and our upper gain
    margin.  (It also reports a spurious phase crossing at each dipole pole,
    where |L| is infinite; we exclude those by construction.)
    """
    from hsttune.model.loop import zpk_to_ss

    loop = Loop.of(published(name), "eq45")
    ours = analyze(loop, simulate=False)
    c = zpk_to_ss(*loop.compensator_zpk())
    lsys = control.ss(c.a, c.b, c.c, c.d) * control.ss(
        *(lambda g: (g.a, g.b, g.c, g.d))(loop.plant.ss_normalized()))
    w = 2 * np.pi * np.geomspace(1e-3, 30, 20000)
    gm, pm, _, wpc, wgc, _ = control.stability_margins(
        control.frequency_response(lsys, w), returnall=True)
    assert len(wgc) == len(ours.gain_crossings)
    for c_ours, w_c, pm_c in zip(ours.gain_crossings, wgc, pm):
        assert w_c / (2 * np.pi) == pytest.approx(c_ours.f_hz, rel=1e-4)
        assert 180 - abs(180 - abs(pm_c)) == pytest.approx(c_ours.value, abs=0.05)
    j = np.argmin(np.abs(np.asarray(wpc) - 2 * np.pi * ours.gain_margin_hz))
    assert wpc[j] / (2 * np.pi) == pytest.approx(ours.gain_margin_hz, rel=1e-4)
    assert 20 * np.log10(gm[j]) == pytest.approx(ours.gain_margin_db, abs=0.02)


def test_time_response_matches_the_steady_state_sinusoid():
    """Late in the eq. (9) response, theta equals sum A|Td| sin(wt + arg Td)."""
    from hsttune.judge.analysis import RAD_TO_ARCSEC, time_response

    loop = Loop.of(published("original"))
    tr = time_response(loop, t_end_s=200.0)
    late = tr.t_s > 190.0
    want = np.zeros(late.sum())
    for f in (0.12, 0.66):
        # the Pade (rational) loop is what is simulated: compare with it
        td = loop.responses(np.array([f]))["theta_d"][0]
        want += 0.2 * abs(td) * np.sin(2 * np.pi * f * tr.t_s[late] + np.angle(td))
    want *= RAD_TO_ARCSEC
    assert np.max(np.abs(tr.theta_arcsec[late] - want)) < 2e-3 * np.max(np.abs(want))


def test_closed_loop_poles_match_nyquist_free_check():
    """Characteristic equation 1 + L = 0 holds at each closed-loop pole (rational loop)."""
    loop = Loop.of(published("classical"), "eq45")
    z, p, k = loop.compensator_zpk()
    for pole in loop.closed_loop_poles():
        if abs(pole) > 400:
            continue
        kd = k * np.prod(pole - z) / np.prod(pole - p)
        lval = kd * loop.plant.response_normalized(np.array([pole]))[0]
        assert abs(1 + lval) < 1e-6 * max(1.0, abs(lval))


def test_analysis_never_imports_casadi():
    code = ("import sys, hsttune.judge.analysis, hsttune.judge.validate, hsttune.show.report, "
            "hsttune.show.tunereport; sys.exit(1 if 'casadi' in sys.modules else 0)")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0

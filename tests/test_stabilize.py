"""The stabilization phase (hsttune.solve.stabilize): known stability intervals, and a
bench draw that the direct solve and the continuation do not validate."""

from pathlib import Path

import numpy as np
import pytest

from hsttune.judge.analysis import analyze
from hsttune.model.loop import Loop
from hsttune.solve.stabilize import gain_scan, spectral_abscissa, stabilize
from hsttune.solve.tuner import tune, uniform_starts
from hsttune.spec.specfile import load_spec, parse_spec

ROOT = Path(__file__).resolve().parents[1]
CLASSICAL = ROOT / "specs" / "classical.toml"
DRAW_SEED = 20240613  # bench/run.py's random starts

# A rigid body 1/s^2 under Kp (1 + Ki/s + Kd s), no delay: the closed loop is
# s^3 + Kp Kd s^2 + Kp s + Kp Ki, stable (Routh) iff Kp Kd > Ki.  A fixed 19 Hz
# roll-off makes K proper (a realization needs it); at the ~1 rad/s crossover it
# adds 0.7 degrees of lag, which moves the Kp edge by well under 2 %.
RIGID = """name = "rigid"
[plant]
model = "tf"
num = [1.0]
den = [1.0, 0.0, 0.0]
delay = "none"
[[blocks]]
kind = "pid"
label = "pid"
params.kp = { init = 0.5, lower = 0.1, upper = 100.0 }
params.ki = 1.0
params.kd = { init = 0.5, lower = 0.05, upper = 5.0 }
[[blocks]]
kind = "lowpass2"
label = "lp"
params.f_hz = 19.0
params.zeta = 0.7
[requirements.margins]
type = "margins"
gm_db = 6.0
pm_deg = 30.0
[grid]
f_min_hz = 0.001
f_max_hz = 50.0
"""


@pytest.fixture(scope="module")
def rigid():
    return parse_spec(RIGID, "rigid.toml")


def test_gain_scan_on_a_rigid_body_finds_the_routh_interval(rigid):
    """Kd = 0.5, Ki = 1: stable for Kp > Ki / Kd = 2 (within 2 %: the roll-off)."""
    scan = gain_scan(rigid, {"pid.kp": 0.5, "pid.kd": 0.5}, points=81)
    g, a = scan.gains, scan.abscissas
    assert np.all(np.isfinite(a))
    assert np.all(a[g > 2.0 * 1.02] < 0) and np.all(a[g < 2.0 / 1.02] > 0)
    assert scan.abscissa < 0 and scan.values["pid.kp"] > 2.0


@pytest.mark.parametrize("kp,kd", [(0.5, 0.5), (0.2, 0.06), (1.5, 0.1)])
def test_stabilize_meets_the_routh_condition_on_a_rigid_body(rigid, kp, kd):
    assert kp * kd < 1.0  # unstable as given (Routh)
    st = stabilize(rigid, {"pid.kp": kp, "pid.kd": kd})
    assert st.abscissa_start > 0 and st.stable and st.step in ("gain", "descent")
    v = st.values
    assert v["pid.kp"] * v["pid.kd"] > 1.0  # Routh, independently of the poles
    assert spectral_abscissa(rigid, v) == pytest.approx(st.abscissa)


def test_published_classical_gain_interval_is_its_gain_margins():
    """The published classical design scaled by k is stable for k between its lower
    and upper gain margins (the judge's phase crossovers): the rational loop's
    poles agree 0.2 dB inside and outside each edge (the delay as its Pade form)."""
    spec = load_spec(CLASSICAL)
    v = {p.name: p.init for p in spec.free}
    m = analyze(Loop.of(spec.controller(v), spec.delay), None, simulate=False)
    edges = {"upper": m.gain_margin_db, "lower": m.lower_gain_margin_db}
    assert 7.0 < edges["upper"] < 7.5 and -20.0 < edges["lower"] < 0.0
    for side, gm in edges.items():
        inside, outside = gm - np.sign(gm) * 0.2, gm + np.sign(gm) * 0.2
        a_in = spectral_abscissa(spec, {**v, "pid.kp": v["pid.kp"] * 10 ** (inside / 20)})
        a_out = spectral_abscissa(spec, {**v, "pid.kp": v["pid.kp"] * 10 ** (outside / 20)})
        assert a_in < 0 < a_out, side


def test_a_stable_start_is_left_as_it_is():
    spec = load_spec(CLASSICAL)
    v = {p.name: p.init for p in spec.free}
    st = stabilize(spec, v)
    assert st.step == "stable" and st.stable
    assert all(st.values[k] == v[k] for k in v)


def test_spec_option_stabilize():
    text = CLASSICAL.read_text()
    assert load_spec(CLASSICAL).solver.stabilize is True
    off = parse_spec(text.replace("refine_rounds = 4", "refine_rounds = 4\nstabilize = false"),
                     "c.toml")
    assert off.solver.stabilize is False


@pytest.mark.slow
def test_a_draw_that_failed_validates_with_the_phase():
    """Bench draw 1 (seed 20240613): closed-loop unstable; without the phase the
    direct solve and the continuation end 'Infeasible_Problem_Detected' (measured,
    17 s); with it the start validates."""
    spec = load_spec(CLASSICAL)
    draw = uniform_starts(spec, 2, DRAW_SEED)[1]
    st = stabilize(spec, draw)
    assert st.abscissa_start > 0.5 and st.stable
    r = tune(spec, starts=1, init=draw)
    assert r.success and r.validation.ok and r.flown.ok
    assert r.timings["stabilize_s"] > 0

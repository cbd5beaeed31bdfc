"""The 40 Hz realization K(z): exact sections, word-length effects, forms, round trips.

Known answers: the PID difference equation, the matched and prewarped-Tustin root
maps, the float32 spacing near 2 (dipole poles move < 0.01 %), partial fractions
summing to the cascade.  Each test states its tolerance.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from hsttune.model.blocks import Block, Controller
from hsttune.model.designio import read_design
from hsttune.model.designs import published
from hsttune.model.directform import direct_form, direct_form_warning
from hsttune.model.discrete import Implementation, Realization, Section, realize
from hsttune.model.plant import TWO_PI

ROOT = Path(__file__).resolve().parents[1]
T = 0.025
F = np.geomspace(0.01, 19.5, 400)
F64 = Implementation(word="float64")


def committed(name: str) -> Controller:
    d = json.loads((ROOT / "results" / name / "design.json").read_text())
    return Controller(tuple(Block(b["kind"], b["values"], b["label"])
                            for b in d["controller"]["blocks"]))


DESIGNS = {"classical": lambda: published("classical"), "hinf": lambda: published("hinf"),
           "committed-classical": lambda: committed("classical"),
           "committed-hinf": lambda: committed("hinf")}


def _off_poles(r: Realization, f: np.ndarray) -> np.ndarray:
    p = r.poles_z()
    fa = np.angle(p[np.abs(np.abs(p) - 1) < 1e-9]) / (TWO_PI * T)
    return f[np.all(np.abs(f[:, None] - np.abs(fa)[None, :]) > 1e-3 * f[:, None], axis=1)]


@pytest.mark.parametrize("method", ["matched", "tustin"])
@pytest.mark.parametrize("name", list(DESIGNS))
def test_float32_sections_keep_dipoles_and_integrator_exact(name, method):
    """a2 = 1 exactly (dipole poles on the unit circle), the PID pole exactly at z = 1,
    every coefficient a float32 number, no dipole pole frequency off by > 0.01 %."""
    c = DESIGNS[name]()
    r = realize(c, Implementation(method=method))
    for s in r.sections:
        assert all(float(np.float32(x)) == x for x in s.b + s.a)
        assert s.a[0] == 1.0
    pid = [s for s in r.sections if s.kind == "pid"]
    assert len(pid) == 1 and pid[0].a == (1.0, -1.0, 0.0)
    assert 1.0 in pid[0].poles_z()
    dip = {s.label: s for s in r.sections if s.kind == "dipole"}
    for b in c.blocks:
        if b.kind == "dipole":
            s = dip[b.label]
            assert s.a[2] == 1.0
            z = s.poles_z()
            assert np.allclose(np.abs(z), 1.0, atol=1e-15)
            f = np.abs(np.angle(z)).max() / (TWO_PI * T)
            assert abs(f / b.values["f_pole_hz"] - 1) < 1e-4  # 0.01 %


def test_pid_is_the_backward_difference_equation():
    """Kp [1 + Ki T z/(z-1) + Kd (1 - z^-1)/T]: one section over (1 - z^-1), to 1e-12."""
    kp, ki, kd = 7.72, 0.492, 0.948
    r = realize(Controller((Block("pid", {"kp": kp, "ki": ki, "kd": kd}, "pid"),)), F64)
    (s,) = r.sections
    assert s.a == (1.0, -1.0, 0.0)
    w = np.exp(-2j * np.pi * F * T)
    want = kp * (1 + ki * T / (1 - w) + kd * (1 - w) / T)
    assert np.allclose(r.response(F), want, rtol=1e-12)
    assert any("improper" in n for n in r.notes)


def test_pid_tustin_integrator_and_filtered_derivative():
    """Tustin: Ki T/2 (1+w)/(1-w); filtered derivative -> backward as its pole -> infinity."""
    kp, ki, kd = 7.72, 0.492, 0.948
    c = Controller((Block("pid", {"kp": kp, "ki": ki, "kd": kd}, "pid"),))
    w = np.exp(-2j * np.pi * F * T)
    r = realize(c, Implementation(method="tustin", word="float64"))
    want = kp * (1 + ki * T / 2 * (1 + w) / (1 - w) + kd * (1 - w) / T)
    assert np.allclose(r.response(F), want, rtol=1e-12)
    rf = realize(c, Implementation(derivative="filtered", derivative_pole_hz=12.0, word="float64"))
    beta = np.exp(-TWO_PI * 12.0 * T)
    assert np.isclose(rf.sections[0].poles_z(), beta).any()  # the filter pole e^{-wd T}
    far = realize(c, Implementation(derivative="filtered", derivative_pole_hz=1e4, word="float64"))
    back = realize(c, F64)
    assert np.allclose(far.response(F), back.response(F), rtol=1e-9)
    with pytest.raises(ValueError):
        Implementation(derivative="filtered")


def test_pid_fir_is_exact_in_z():
    """Original: Kp [1 + Ki T/(1-w) + Kd (1-w)/T (a + (1-2a) w + a w^2)], to 1e-10."""
    c = published("original")
    v = c.blocks[0].values
    r = realize(c, F64)
    w = np.exp(-2j * np.pi * F * T)
    fir = v["fir_a"] + (1 - 2 * v["fir_a"]) * w + v["fir_a"] * w**2
    want = v["kp"] * (1 + v["ki"] * T / (1 - w) + v["kd"] * (1 - w) / T * fir)
    assert np.allclose(r.response(F), want, rtol=1e-10)
    assert [s.kind for s in r.sections] == ["pid", "fir"]


def test_matched_dipole_maps_roots_and_keeps_dc_gain():
    """Zeros at e^{zT}, poles at e^{+-jpT}, K(1) = 1: to 1e-12 (float64)."""
    b = Block("dipole", {"f_zero_hz": 0.124, "zeta_zero": 0.364, "f_pole_hz": 0.12}, "d")
    (s,) = realize(Controller((b,)), F64).sections
    z, p, _ = b.zpk()
    assert np.allclose(np.sort_complex(s.zeros_z()), np.sort_complex(np.exp(z * T)), rtol=1e-12)
    assert np.allclose(np.sort_complex(s.poles_z()), np.sort_complex(np.exp(p * T)), rtol=1e-12)
    assert np.isclose(sum(s.b) / sum(s.a), 1.0, rtol=1e-12)


@pytest.mark.parametrize("block", [
    Block("dipole", {"f_zero_hz": 0.612, "zeta_zero": 0.127, "f_pole_hz": 0.66}, "d"),
    Block("so2", {"f_zero_hz": 87 / TWO_PI, "zeta_zero": 0.001, "f_pole_hz": 45 / TWO_PI,
                  "zeta_pole": 0.7}, "notch"),
    Block("so2", {"f_zero_hz": 13.77, "zeta_zero": 0.00066, "f_pole_hz": 4.736,
                  "zeta_pole": 0.1}, "notch"),
    Block("lowpass2", {"f_hz": 58.4 / TWO_PI, "zeta": 0.862}, "rolloff"),
])
def test_tustin_prewarp_puts_each_pair_at_its_own_frequency(block):
    """Prewarped per section factor: every lightly damped pair (zeta <= 0.13: dipole zero
    and pole, notch zero, the 4.7 Hz notch pole of the committed H-inf design) keeps its
    natural frequency to 1e-3 (an undamped one to 1e-12); DC gain kept to 1e-9.  One
    prewarp per section, at the notch zero, would put the 4.7 Hz pole near 7.3 Hz."""
    (s,) = realize(Controller((block,)), Implementation(method="tustin", word="float64")).sections
    z, p, _ = block.zpk()
    for analog, digital in ((z, s.zeros_z()), (p, s.poles_z())):
        analog, digital = analog[analog.imag > 0], digital[digital.imag > 0]
        if len(analog) == 0 or -analog[0].real / abs(analog[0]) > 0.13:
            continue
        wn = abs(np.log(digital[0]) / T)
        assert wn == pytest.approx(abs(analog[0]), rel=1e-12 if analog[0].real == 0 else 1e-3)
    assert sum(s.b) / sum(s.a) == pytest.approx(1.0, rel=1e-9)


@pytest.mark.parametrize("name", ["classical", "committed-classical"])
def test_direct_form_in_float32_is_flagged(name):
    """The expanded 7th-order polynomial in float32 moves poles off (> 1e-3 relative) and
    off the unit circle; float64 keeps them; the cascade keeps them by construction."""
    r = realize(DESIGNS[name]())
    msg = direct_form_warning(r, "float32")
    assert "direct form" in msg and "relative" in msg
    assert direct_form_warning(r, "float64") == ""
    b, a = direct_form(r)
    assert len(a) == 8 and a[0] == 1.0
    w = np.exp(-2j * np.pi * F * T)
    err = np.abs(np.polyval(b[::-1], w) / np.polyval(a[::-1], w) / r.response(F) - 1)
    # even in float64 the expanded form loses ~5 digits next to the dipoles (1e-9 values
    # of the denominator from O(1) coefficients): 1e-3 below 1 Hz, 1e-8 above
    assert err[F < 1].max() < 1e-3 and err[F >= 1].max() < 1e-8


@pytest.mark.parametrize("method", ["matched", "tustin"])
@pytest.mark.parametrize("name", list(DESIGNS) + ["original"])
def test_json_round_trip_and_parallel_form(name, method):
    """to_json/from_json exact (==); parallel() sums to the cascade to 1e-9 relative."""
    c = published("original") if name == "original" else DESIGNS[name]()
    r = realize(c, Implementation(method=method))
    d = json.loads(json.dumps(r.to_json()))
    assert set(d) >= {"sample_s", "sos", "labels", "method", "derivative", "word", "form",
                      "notes"}
    assert all(len(row) == 6 for row in d["sos"]) and d["sample_s"] == T
    assert Realization.from_json(d) == r
    f = _off_poles(r, F)
    par = r.parallel()
    assert np.allclose(par.response(f), r.response(f), rtol=1e-9, atol=0)
    dip = [s for s in par.sections if s.kind == "dipole"]
    assert all(s.a[2] == 1.0 for s in dip)  # same exactly representable denominators


def test_zpk_design_realizes_like_its_blocks():
    """design.json's zpk (8 zeros, 7 poles) -> integrator, two unit-circle dipoles and the
    notch, the improper zero as a backward difference; equal to the block form to 1e-9."""
    _, cz = read_design(ROOT / "results" / "classical" / "design.json")
    rz = realize(cz, F64)
    rb = realize(committed("classical"), F64)
    assert [s.kind for s in rz.sections] == ["pid", "dipole", "dipole", "section"]
    assert rz.sections[0].a == (1.0, -1.0, 0.0)
    assert all(s.a[2] == 1.0 for s in rz.sections if s.kind == "dipole")
    assert any("improper (8 zeros, 7 poles" in n for n in rz.notes)
    assert np.allclose(rz.response(F), rb.response(F), rtol=1e-9)


def test_sos_and_python_control_interop():
    """sos() rows in scipy's order (sosfreqz agrees to 1e-9); to_control() agrees as
    well as its expanded polynomial allows."""
    from scipy.signal import sosfreqz

    r = realize(published("hinf"))
    sos = r.sos()
    assert sos.shape == (5, 6) and np.all(sos[:, 3] == 1.0)
    _, h = sosfreqz(sos, worN=2 * np.pi * F * T)
    assert np.allclose(h, r.response(F), rtol=1e-9)
    tf = r.to_control()  # python-control expands the product: the float64 direct form
    assert tf.dt == T
    err = np.abs(tf(np.exp(2j * np.pi * F * T)) / r.response(F) - 1)
    assert err[F < 1].max() < 1e-3 and err[F >= 1].max() < 1e-8  # see the test above


def test_implementation_is_validated():
    for bad in ({"method": "zoh"}, {"word": "float16"}, {"form": "direct"},
                {"compute_delay_s": 0.03}):
        with pytest.raises(ValueError):
            Implementation(**bad)
    s = Section((1.0, 0.0, 0.0), (1.0, 0.0, 0.0), "g", "gain")
    assert s.response_w(np.array([0.3])) == 1.0

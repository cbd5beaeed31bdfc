"""Plants as data (issue 14): forms, disturbance channel, stability, the two shipped examples.

Known answers: Skogestad & Postlethwaite, "Multivariable Feedback Control" (2nd ed.),
Sec. 2.4, Examples 2.3-2.5: G(s) = 3(-2s+1)/((10s+1)(5s+1)) under the Ziegler-Nichols PI
Kc = 1.136, tau_I = 12.7 s has GM 1.63, PM 19.4 deg, Ms 3.92, MT 3.35, w_c = 0.236 rad/s;
python-control's ``stability_margins`` and ``nyquist_response`` as independent checks.
"""

import re
import subprocess
import sys
from pathlib import Path

import control
import numpy as np
import pytest

from hsttune.judge.analysis import analyze
from hsttune.judge.validate import validate
from hsttune.model.blocks import Block, Controller, ZpkBlock
from hsttune.model.loop import Loop, OpenLoop
from hsttune.model.lti import from_frd, nyquist_winding
from hsttune.model.plant import delay_model
from hsttune.spec.specfile import SpecError, load_spec, parse_spec

ROOT = Path(__file__).resolve().parents[1]
SP = ROOT / "specs" / "sp-inverse-response.toml"
SP_FRD = ROOT / "specs" / "sp-inverse-response-frd.toml"
S = control.tf("s")
G_SP = 3 * (-2 * S + 1) / ((10 * S + 1) * (5 * S + 1))
ZN = Controller((Block("pid", {"kp": 1.136, "ki": 1 / 12.7, "kd": 0.0}, "pi"),))


def _db(x):
    return 20 * np.log10(x)


def test_published_zn_pi_on_the_sp_plant():
    """The judge on a tf plant reproduces the book's figures and python-control's margins."""
    spec = load_spec(SP)
    m = analyze(Loop.of(ZN, spec.delay, spec.plant), None, simulate=False)
    assert 10 ** (m.gain_margin_db / 20) == pytest.approx(1.63, abs=0.01)
    assert m.phase_margin_deg == pytest.approx(19.4, abs=0.1)
    assert 10 ** (m.ms_db / 20) == pytest.approx(3.92, abs=0.02)
    assert 10 ** (m.mt_db / 20) == pytest.approx(3.35, abs=0.02)
    assert 2 * np.pi * m.bandwidth_hz == pytest.approx(0.236, abs=0.001)
    gm, pm, _, _, wc, _ = control.stability_margins(G_SP * 1.136 * (1 + 1 / (12.7 * S)))
    assert m.gain_margin_db == pytest.approx(_db(gm), abs=1e-6)
    assert m.phase_margin_deg == pytest.approx(pm, abs=1e-6)
    assert m.stable and m.n_poles == 3
    # README's row (python-control, a dense grid): 1.635, 19.44 deg, Ms 3.912, MT 3.342
    w = np.geomspace(1e-5, 10, 200000)
    lv = control.frequency_response(G_SP * 1.136 * (1 + 1 / (12.7 * S)), w).complex.ravel()
    assert 10 ** (m.ms_db / 20) == pytest.approx(np.abs(1 / (1 + lv)).max(), abs=1e-4)
    assert 10 ** (m.mt_db / 20) == pytest.approx(np.abs(lv / (1 + lv)).max(), abs=1e-4)
    assert (round(10 ** (m.gain_margin_db / 20), 3), round(m.phase_margin_deg, 2),
            round(10 ** (m.ms_db / 20), 3), round(10 ** (m.mt_db / 20), 3)) == (
        1.635, 19.44, 3.912, 3.342)


def _brute_force_ms(f_int_hz=0.001, min_db=32.6) -> float:
    """min over Kp of Ms with the integral gain set so that |L(f_int)| = min_db exactly
    (python-control responses, a fine Kp grid): the PI optimum the tune must reach."""
    w = 2 * np.pi * np.geomspace(1e-4, 4, 20000)
    g = control.frequency_response(G_SP, w).complex.ravel()
    w0 = 2 * np.pi * f_int_hz
    g0 = abs(control.frequency_response(G_SP, [w0]).complex.ravel()[0])
    best = np.inf
    for kp in np.linspace(0.5, 1.0, 1001):
        # |kp + kint/(j w0)| = 10^(min_db/20) / |G(j w0)|
        kint = w0 * np.sqrt((10 ** (min_db / 20) / g0) ** 2 - kp**2)
        best = min(best, np.abs(1 / (1 + g * (kp + kint / (1j * w)))).max())
    return float(_db(best))


@pytest.fixture(scope="module")
def tuned():
    from hsttune import tune

    return {"model": tune(load_spec(SP)), "frd": tune(load_spec(SP_FRD))}


def test_sp_tune_beats_zn_and_matches_brute_force(tuned):
    r = tuned["model"]
    assert r.success and r.flown is not None and r.flown.ok
    assert r.flown.realization.sample_s == pytest.approx(0.1)  # the spec's 10 Hz
    ms = r.validation.metrics.ms_db
    assert ms < _db(3.92) - 1.5  # the Z-N design's Ms 3.92 at the same integral gain
    # the NLP's 0.02 dB back-off on the integral row costs < 0.05 dB of Ms
    assert ms == pytest.approx(_brute_force_ms(), abs=0.05)
    k = r.to_control()
    assert isinstance(k, control.TransferFunction)
    gm, pm, *_ = control.stability_margins(G_SP * k)
    assert pm == pytest.approx(r.validation.metrics.phase_margin_deg, abs=1e-3)


def _frd_rows(seed=14, n=241, noise=0.01):
    f = np.geomspace(1e-4, 4.0, n)
    s = 2j * np.pi * f
    g = 3 * (-2 * s + 1) / ((10 * s + 1) * (5 * s + 1))
    rng = np.random.default_rng(seed)
    return f, g * (1 + noise * (rng.standard_normal(n) + 1j * rng.standard_normal(n)))


def test_frd_data_is_the_seeded_model():
    f, g = _frd_rows()
    d = np.loadtxt(SP_FRD.with_suffix(".csv"), delimiter=",", comments="#", skiprows=5)
    assert np.allclose(d[:, 0], f, rtol=1e-9)
    assert np.allclose(d[:, 1] + 1j * d[:, 2], g, rtol=1e-8, atol=1e-12)


def test_frd_twin_agrees_with_its_model_within_the_noise(tuned):
    """The frd tune and the model tune agree to within what 1 % noise on L moves Ms:
    d(20 log10 |S|) = 8.69 |L S| |dL/L|, |dL/L| ~ 0.01 * sqrt(2) per point; 3 sigma."""
    rm, rf = tuned["model"], tuned["frd"]
    assert rf.success and rf.flown is None  # data: nothing to discretize
    assert any("Nyquist count" in n for n in rf.validation.metrics.notes)
    loop = Loop.of(rm.controller, "none", load_spec(SP).plant)
    f = np.geomspace(1e-4, 4, 4000)
    r = loop.responses(f)
    sigma = 8.686 * np.abs(r["L"] * r["S"]).max() * 0.01 * np.sqrt(2)
    assert abs(rf.validation.metrics.ms_db - rm.validation.metrics.ms_db) <= 3 * sigma
    # the frd-tuned controller on the true model: near the model's own optimum
    m_true = analyze(Loop.of(rf.controller, "none", load_spec(SP).plant), None, simulate=False)
    assert m_true.stable
    # at a minimum Ms is flat: the frd design's Kp/Ki offset (noise-driven, ~8 %) costs it
    # O(offset^2) on the true model (measured 0.007 dB), far below the 3 sigma (~1 dB) of
    # the noisy Ms itself; 0.1 dB bounds it (below 0: the model tune's 0.02 dB back-off
    # on the integral row, < 0.05 dB of Ms)
    assert -0.05 <= m_true.ms_db - rm.validation.metrics.ms_db <= 0.1
    for k in ("pi.kp", "pi.ki"):
        assert rf.values[k] == pytest.approx(rm.values[k], rel=0.1)


@pytest.mark.parametrize("plant,k", [(1 / (S - 1), 2.0), (1 / (S - 1), 0.5),
                                     (1 / ((S + 1) * (S + 2) * (S + 3)), 100.0),
                                     (1 / ((S + 1) * (S + 2) * (S + 3)), 10.0),
                                     ((S + 2) / ((S - 1) * (S + 5)), 8.0)])
def test_nyquist_count_matches_python_control_and_poles(plant, k):
    """The encirclement count (ccw) is minus python-control's (cw) count, and W == P is
    stability exactly when the closed-loop poles say so."""
    w = np.geomspace(1e-4, 1e4, 40000)
    lval = k * control.frequency_response(plant, w).complex.ravel()
    wind = nyquist_winding(lval, 0)
    count = control.nyquist_response(k * plant, omega=w).count
    assert wind == pytest.approx(-count, abs=0.05)
    p_ol = int(np.sum(np.real(control.poles(plant)) > 0))
    cl_stable = bool(np.all(np.real(control.poles(control.feedback(k * plant))) < 0))
    assert (abs(wind - p_ol) < 0.25) == cl_stable
    data = from_frd(w / (2 * np.pi), control.frequency_response(plant, w).complex.ravel(),
                    "", unstable_poles=p_ol)
    lp = Loop(Controller((ZpkBlock((), (), k),)), data, delay_model("none"))
    assert analyze(lp, None, simulate=False).stable == cl_stable


FORMS = {
    "tf": 'num = [2.0, 1.0]\nden = [1.0, 0.6, 4.0, 0.0]',
    "zpk": 'zeros = [[-0.5, 0.0]]\npoles = [[0.0, 0.0], [-0.3, 1.977371993328519], '
           '[-0.3, -1.977371993328519]]\ngain = 2.0',
    "ss": 'a = [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, -4.0, -0.6]]\nb = [[0.0], [0.0], [1.0]]\n'
          'c = [[1.0, 2.0, 0.0]]',
}


def _spec(plant: str, tmp_path=None, extra: str = "") -> str:
    return f"""name = "t"
[plant]
{plant}
{extra}
[[blocks]]
kind = "pid"
label = "pid"
params.kp = {{ init = 1.0, lower = 0.01, upper = 10.0 }}
params.ki = {{ init = 0.1, lower = 0.001, upper = 1.0 }}
params.kd = {{ init = 0.5, lower = 0.01, upper = 5.0 }}
[[blocks]]
kind = "lowpass2"
label = "lp"
params.f_hz = 5.0
params.zeta = 0.7
[requirements.margins]
type = "margins"
gm_db = 6.0
pm_deg = 30.0
[grid]
f_min_hz = 0.001
f_max_hz = 50.0
"""


@pytest.mark.parametrize("form", ["tf", "zpk", "ss", "npz", "csv"])
def test_plant_forms_agree_with_python_control(form, tmp_path):
    """(2s + 1)/(s (s^2 + 0.6 s + 4)) as tf, zpk, inline ss, .npz and CSV files."""
    ref = (2 * S + 1) / (S * (S**2 + 0.6 * S + 4))
    body = FORMS.get(form)
    if form in ("npz", "csv"):
        g = control.ss(ref)
        if form == "npz":
            np.savez(tmp_path / "g.npz", a=g.A, b=g.B, c=g.C, d=g.D)
        else:
            m = np.block([[g.A, g.B], [g.C, g.D]])
            (tmp_path / "g.csv").write_text("# [A B; C D]\nc0,c1,c2,c3\n" + "\n".join(
                ",".join(f"{x:.17g}" for x in row) for row in m) + "\n")
        body = f'file = "g.{form}"'
    p = tmp_path / "t.toml"
    p.write_text(_spec(f'model = "{"ss" if form in ("npz", "csv") else form}"\n{body}'))
    spec = load_spec(p)
    w = np.geomspace(0.01, 100, 50)
    want = control.frequency_response(ref, w).complex.ravel()
    assert np.allclose(spec.plant.response_normalized(1j * w), want, rtol=1e-10)
    assert spec.plant.integrators == 1 and spec.plant.resonances()[0][1] == pytest.approx(0.15)


def test_disturbance_elsewhere_closed_loop_is_gd_times_s(tmp_path):
    """y/d of the closed loop (state space, poles) equals Gd/(1 + K G) from python-control."""
    p = tmp_path / "t.toml"
    p.write_text(_spec('model = "tf"\nnum = [200.0]\nden = [0.025, 1.0025, 10.1, 1.0]',
                       extra='[plant.disturbance]\nmodel = "tf"\nnum = [100.0]\nden = [10.0, 1.0]'))
    spec = load_spec(p)
    k = spec.controller()
    loop = Loop.of(k, spec.delay, spec.plant)
    cl = loop.closed_loop()
    w = np.array([0.1, 1.0, 10.0])
    ours = np.array([(cl.c[0] @ np.linalg.solve(1j * x * np.eye(cl.a.shape[0]) - cl.a, cl.b))[0]
                     for x in w])
    kk = control.tf(*[np.real(np.poly(v)) for v in k.zpk()[:2]]) * k.zpk()[2]
    g, gd = 200 / ((10 * S + 1) * (0.05 * S + 1) ** 2), 100 / (10 * S + 1)
    want = control.frequency_response(gd * control.feedback(1, kk * g), w).complex.ravel()
    assert np.allclose(ours, want, rtol=1e-8)
    assert np.allclose(loop.responses(w / (2 * np.pi))["theta_d"], want, rtol=1e-8)


def test_api_tune_with_a_python_control_plant():
    """hsttune.tune(spec, plant=control.ss(...)): same plant as the spec's tf, same design;
    a FrequencyResponseData plant is accepted too."""
    from hsttune import tune

    r = tune(str(SP), plant=control.ss(G_SP), starts=1)
    assert r.success and r.spec.plant.kind == "control"
    twin = tune(load_spec(SP), starts=1)
    assert r.validation.metrics.ms_db == pytest.approx(twin.validation.metrics.ms_db, abs=1e-6)
    w = 2 * np.pi * np.geomspace(1e-4, 4, 300)
    frd = control.frd(control.frequency_response(G_SP, w).complex.ravel(), w)
    rf = tune(str(SP), plant=frd, unstable_poles=0, integrators=0, starts=1)
    assert rf.success and not rf.spec.plant.has_ss
    # noise-free data, 300 points: the twin's design within what the log-f interpolation
    # between points moves |L| (|G''| h^2 / 8 at h = ln(4e4)/299: < 1e-4 relative), i.e.
    # Ms within 0.01 dB and the flat optimum's Kp, Ki within 2 %
    assert rf.validation.metrics.ms_db == pytest.approx(twin.validation.metrics.ms_db, abs=0.01)
    for k in ("pi.kp", "pi.ki"):
        assert rf.values[k] == pytest.approx(twin.values[k], rel=0.02)
    with pytest.raises(SpecError, match="SISO"):
        tune(str(SP), plant=control.ss(np.eye(2) * -1, np.eye(2), np.eye(2), np.zeros((2, 2))))


def test_asymmetric_gain_margins():
    """gm_up_db / gm_low_db: the slack at a phase crossing (L real < 0) is zero where
    |L| sits exactly at the margin on its side; the verdict's wording names both."""
    from hsttune.model.cplx import Cplx
    from hsttune.spec.requirements import Margins, Sites

    req = Margins("m", pm_deg=30.0, gm_db=3.0, gm_up_db=6.0, gm_low_db=3.0)
    for m_db, need in ((-6.0, 6.0), (3.0, 3.0)):
        lval = -10 ** (m_db / 20)
        sl = float(req.slack(Sites(np.array([0]), Cplx(np.array([lval]), np.array([0.0])), {}))[0])
        assert sl == pytest.approx(0.0, abs=1e-5), (m_db, need)
    spec = parse_spec(SP.read_text().replace("gm_db = 4.3", "gm_up_db = 6.5\ngm_low_db = 2.0"),
                      str(SP))
    mreq = next(q for q in spec.requirements if q.kind == "margins")
    assert (mreq.up_db, mreq.low_db, mreq.gm_db) == (6.5, 2.0, 2.0)
    v = validate(spec, ZN)
    margins = next(x for x in v.verdicts if x.name == "margins")
    assert not margins.met and "+6.5 / -2" in margins.detail  # Z-N: upper GM 4.27 dB < 6.5


def test_at_bounds_flags_the_classical_ki():
    """The issue's example: the committed classical design's pid.ki ends at its lower 0.01."""
    import json

    spec = load_spec(ROOT / "specs" / "classical.toml")
    d = json.loads((ROOT / "results" / "classical" / "design.json").read_text())
    assert spec.at_bounds(d["parameters"]) == {"pid.ki": "lower"}


def test_attenuation_away_from_the_dipoles_warns():
    text = (ROOT / "specs" / "classical.toml").read_text().replace(
        "f_hz = [0.12, 0.66]\nrel_band = 0.02\nmin_db = 20.0",
        "f_hz = [0.25, 0.66]\nrel_band = 0.02\nmin_db = 20.0")
    spec = parse_spec(text, "classical-variant.toml")
    assert len(spec.warnings) == 1 and "0.25 Hz is not at a fixed dipole pole" in spec.warnings[0]
    assert load_spec(ROOT / "specs" / "classical.toml").warnings == ()


G_S_S1 = 'model = "tf"\nnum = [1.0]\nden = [1.0, 1.0, 0.0]'  # G = 1/(s (s + 1))
BAD = [
    ('model = "tf"\nnum = [1.0, 0.0, 0.0]\nden = [1.0, 1.0]', "plant: improper"),
    ('model = "tf"\nnum = [1.0, 1.0]\nden = [1.0, 1.0]', "plant: u->y not strictly proper"),
    ('model = "tf"\nnum = [1.0]\nden = [1.0, 1.0]\ninertia = 3.0', "plant.inertia: unknown key"),
    ('model = "frd"\nfile = "missing.csv"', "missing.csv: (file): not found"),
    ('model = "ss"\na = [[0.0, 1.0]]\nb = [[1.0]]\nc = [[1.0]]', "plant: SISO matrices"),
    ('model = "zpk"\nzeros = []\npoles = [[-1.0, 2.0]]\ngain = 1.0', "plant: poles: complex"),
    ('model = "tf"\nnum = [1.0]\nden = [1.0, 1.0]\ndelay = { sample_s = 0.0 }',
     "plant.delay.sample_s: is 0.0"),
    # the disturbance channel names itself (review finding 12) ...
    (f'{G_S_S1}\n[plant.disturbance]\nmodel = "tf"\nnum = [1.0, 0.0, 0.0]\nden = [1.0, 1.0]',
     "plant.disturbance: improper"),
    (f'{G_S_S1}\n[plant.disturbance]\nmodel = "tf"\nnum = [2.0, 1.0]\nden = [1.0, 1.0]',
     "plant.disturbance: d->y not strictly proper (d = 2; expected 0: a d->y feedthrough "
     "makes no algebraic loop"),
    # ... and a Gd pole in the closed RHP that G lacks is refused (finding 2): y/d unbounded
    (f'{G_S_S1}\n[plant.disturbance]\nmodel = "tf"\nnum = [1.0]\nden = [1.0, -2.0]',
     "plant.disturbance: pole at s = 2+0j in the closed right half plane that is not a pole"),
    (f'{G_S_S1}\n[plant.disturbance]\nmodel = "tf"\nnum = [1.0]\nden = [1.0, 0.0, 0.0]',
     "plant.disturbance: pole at s = 0+0j"),  # a double integrator: G has one pole at 0
]


@pytest.mark.parametrize("plant,msg", BAD, ids=[b[1][:24] for b in BAD])
def test_bad_plants_exit_2_with_one_line(tmp_path, plant, msg):
    p = tmp_path / "bad.toml"
    p.write_text(_spec(plant))
    proc = subprocess.run([sys.executable, "-m", "hsttune", "tune", str(p), "--out",
                           str(tmp_path / "out")], cwd=tmp_path, capture_output=True, text=True,
                          timeout=120, check=False)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr
    assert re.search(re.escape(msg), lines[0]) and (str(p) in lines[0] or "missing.csv" in msg)


def test_frd_csv_errors_name_the_file_and_line(tmp_path):
    (tmp_path / "d.csv").write_text("# a comment\nf_hz,re,im\n0.1,1,0\n0.2,x,0\n")
    p = tmp_path / "t.toml"
    p.write_text(_spec('model = "frd"\nfile = "d.csv"'))
    with pytest.raises(SpecError, match=r"d\.csv: line 4: '0\.2,x,0' is not numbers"):
        load_spec(p)
    (tmp_path / "d.csv").write_text("f_hz,gain\n0.1,1\n")
    with pytest.raises(SpecError, match="expected f_hz,re,im or f_hz,mag_db,phase_deg"):
        load_spec(p)
    # a NaN was reported as "3 values for 3 columns"
    (tmp_path / "d.csv").write_text("f_hz,re,im\n0.1,1,0\n0.2,nan,0\n")
    with pytest.raises(SpecError, match=r"line 3: '0\.2,nan,0' holds a value that is not fin"):
        load_spec(p)
    (tmp_path / "d.csv").write_text("f_hz,re,im\n0.1,1,0,7\n")
    with pytest.raises(SpecError, match="line 2: 4 values for 3 columns"):
        load_spec(p)


def test_frd_csv_with_a_byte_order_mark_reads_as_without(tmp_path):
    """A spreadsheet's UTF-8 export starts with a byte-order mark: its header was
    'line 5: 'f_hz,re,im' is not numbers'.  The same data with and without it: the same
    plant response."""
    rows = "\n".join(f"{f:g},{1 / (1 + f):.6g},{-f / (1 + f):.6g}"
                     for f in np.geomspace(1e-3, 100.0, 40))
    plants = []
    for name, bom in (("a", b""), ("b", b"\xef\xbb\xbf")):
        (tmp_path / f"{name}.csv").write_bytes(bom + f"f_hz,re,im\n{rows}\n".encode())
        p = tmp_path / f"{name}.toml"
        p.write_text(_spec(f'model = "frd"\nfile = "{name}.csv"\nunstable_poles = 0\n'
                           'integrators = 0'))
        plants.append(load_spec(p).plant)
    s = 2j * np.pi * np.array([0.01, 1.0])
    assert np.array_equal(plants[0].response_normalized(s), plants[1].response_normalized(s))


def test_hst_only_requirements_refused_on_another_plant(tmp_path):
    p = tmp_path / "t.toml"
    p.write_text(_spec('model = "tf"\nnum = [1.0]\nden = [1.0, 1.0, 0.0]')
                 + '[requirements.torque]\ntype = "torque"\nmax_nm = 2.5\n')
    with pytest.raises(SpecError, match="requirements.torque.type: 'torque' is judged in the HST"):
        load_spec(p)


def test_readme_plant_spec_tunes_and_its_report_speaks_of_it_alone(tmp_path):
    """The issue's done-when: the README's example spec (a tf plant, its disturbance
    entering elsewhere) tunes and validates; its report has no HST constant in it."""
    readme = (ROOT / "README.md").read_text()
    sec = readme[readme.index("## Plants as data"):]
    toml = re.search(r"```toml\n(.*?)```", sec, re.S).group(1)
    (tmp_path / "mine.toml").write_text(toml)
    proc = subprocess.run([sys.executable, "-m", "hsttune", "tune", "mine.toml", "--out", "out"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr[-2000:]
    report = (tmp_path / "out" / "report.md").read_text()
    for word in ("HST", "eq. (9)", "arcsec", "0.12 Hz", "0.66 Hz", "classical", "H∞", "40 Hz"):
        assert word not in report, word
    assert "disturbance: its own transfer d->y" in report
    import json

    d = json.loads((tmp_path / "out" / "design.json").read_text())
    assert d["success"] and d["plant"]["disturbance"] == "its own transfer d->y"
    assert d["flown"]["ok"] and d["controller"]["discrete"]["sample_s"] == pytest.approx(0.01)
    assert d["requirements"]["settling"]["met"] and d["scenario"]["kind"] == "step"
    assert d["flown"]["requirements"]["settling"]["met"]  # judged as flown too
    assert (tmp_path / "out" / "time_response.png").is_file()
    # the closed loop's y/d at the rejection frequency: 30 dB below the open loop's
    spec = load_spec(tmp_path / "mine.toml")
    loop = Loop.of(spec.controller(d["parameters"]), spec.delay, spec.plant)
    f = np.array([0.05])
    att = _db(abs(OpenLoop(spec.plant).responses(f)["theta_d"][0])
              / abs(loop.responses(f)["theta_d"][0]))
    assert att >= 30.0 - 1e-6


UNSTABLE = """name = "unstable"
[plant]
model = "zpk"                     # 10 / ((s - 1)(s + 5)): one open-loop RHP pole
zeros = []
poles = [[1.0, 0.0], [-5.0, 0.0]]
gain = 10.0
[[blocks]]
kind = "pid"
label = "pid"
params.kp = { init = 2.0, lower = 0.1, upper = 50.0 }
params.ki = { init = 0.2, lower = 0.01, upper = 5.0 }
params.kd = { init = 0.3, lower = 0.01, upper = 5.0 }
[[blocks]]
kind = "lowpass2"
label = "lp"
params.f_hz = 12.0
params.zeta = 0.7
[requirements.margins]
type = "margins"
pm_deg = 40.0
gm_up_db = 10.0
gm_low_db = 4.0
[requirements.bandwidth]
type = "bandwidth"
target_hz = 1.0
tol_hz = 0.2
f_top_hz = 15.0
[grid]
f_min_hz = 0.001
f_max_hz = 50.0
"""


def test_open_loop_unstable_plant_tunes_stable():
    """An open-loop unstable plant: the tuned loop is stable by its poles, the Nyquist
    count of the same loop as data agrees (W = P = 1), and the lower gain margin (how far
    the gain may fall before the RHP pole wins) is python-control's stability_margins'."""
    from hsttune import tune

    spec = parse_spec(UNSTABLE, "unstable.toml")
    assert spec.plant.unstable_poles == 1
    r = tune(spec, starts=2)
    m = r.validation.metrics
    assert r.success and m.stable and m.max_pole_real < 0
    k = r.to_control()
    g = 10 / ((S - 1) * (S + 5))
    gm, pm, *_ = control.stability_margins(g * k)  # k: the PID and its roll-off
    assert m.lower_gain_margin_db == pytest.approx(_db(gm), abs=1e-3) and _db(gm) < 0
    assert m.lower_gain_margin_db <= -4.0 and m.gain_margin_db >= 10.0
    assert m.phase_margin_deg == pytest.approx(pm, abs=1e-3) and pm >= 40
    w = np.geomspace(1e-4, 1e4, 40000)
    data = from_frd(w / (2 * np.pi), control.frequency_response(g, w).complex.ravel(), "",
                    unstable_poles=1, integrators=0)
    md = analyze(Loop(r.controller, data, delay_model("none")), None, simulate=False)
    assert md.stable and "1.00 encirclements" in md.notes[0]


# --------------------------------------------------------------------------
# [scenario]: the time-domain input
# --------------------------------------------------------------------------

def _first_order_loop(sc):
    """G = 1/(s + 1), K = 1 (u's channel): y/d = 1/(s + 2), e/r = (s + 1)/(s + 2)."""
    from hsttune.model.lti import from_control

    return Loop(Controller((ZpkBlock((), (), 1.0),)), from_control(1 / (S + 1)),
                delay_model("none"), sc)


@pytest.mark.parametrize("kind,inp,want", [
    ("impulse", "disturbance", lambda t: np.exp(-2 * t)),
    ("step", "disturbance", lambda t: (1 - np.exp(-2 * t)) / 2),
    ("step", "reference", lambda t: 0.5 + 0.5 * np.exp(-2 * t)),
])
def test_scenario_response_is_analytic(kind, inp, want):
    from hsttune.judge.timeresponse import scenario_response
    from hsttune.model.scenario import Scenario

    sc = Scenario(kind, inp, (1.0,), (), 5.0, 0.001)
    r = scenario_response(_first_order_loop(sc), sc)
    assert np.allclose(r.error[1:], want(r.t_s[1:]), atol=1e-9)
    if kind == "impulse":  # int y^2 dt = 1/4, by the trapezoid-free sum: within dt
        m = analyze(_first_order_loop(sc), None)
        assert m.transient_energy_arcsec2_s == pytest.approx(0.25, abs=2e-3)


def test_scenario_sines_steady_state_amplitude():
    from hsttune.judge.timeresponse import scenario_response
    from hsttune.model.scenario import Scenario

    sc = Scenario("sines", "disturbance", (2.0,), (0.5,), 40.0, 0.001)
    r = scenario_response(_first_order_loop(sc), sc)
    late = r.t_s > 20
    w = 2 * np.pi * 0.5
    assert np.abs(r.error[late]).max() == pytest.approx(2.0 / abs(1j * w + 2), rel=1e-4)


def test_explicit_eq9_scenario_equals_the_default():
    """[scenario] written as eq. (9) gives the HST's eq. (9) figures to 1e-9."""
    from hsttune.model.designs import published

    base = (ROOT / "specs" / "classical.toml").read_text()
    text = base.replace("[objective]", '[scenario]\nkind = "sines"\nf_hz = [0.12, 0.66]\n'
                                       'amplitude = 0.2\nduration_s = 200.0\ndt_s = 0.005\n\n'
                                       '[objective]', 1)
    s0, s1 = parse_spec(base, "a.toml"), parse_spec(text, "b.toml")
    assert s1.scenario is not None and s0.scenario is None
    k = published("classical")
    m0, m1 = validate(s0, k).metrics, validate(s1, k).metrics
    for key in ("peak_pointing_arcsec", "settle_below_req_s", "peak_torque_nm",
                "transient_energy_arcsec2_s"):
        assert getattr(m1, key) == pytest.approx(getattr(m0, key), rel=1e-9), key
    from hsttune.model.loop import Context

    f = np.geomspace(1e-3, 10, 50)
    tr = next(q for q in s0.requirements if q.kind == "transient")
    c0 = tr.constants(f, Context(s0.plant, s0.delay))["c"]
    c1 = tr.constants(f, Context(s1.plant, s1.delay, s1.scenario))["c"]
    assert np.allclose(c1, c0, rtol=1e-12)


def test_parseval_row_matches_the_simulated_energy():
    """The NLP's transient row (Parseval on the dense grid) and the exact simulation agree:
    the README example's step disturbance, within 1 % of the energy (0.04 dB)."""
    readme = (ROOT / "README.md").read_text()
    toml = re.search(r"```toml\n(.*?)```", readme[readme.index("## Plants as data"):],
                     re.S).group(1)
    spec = parse_spec(toml, "readme.toml")
    v = validate(spec, spec.controller())
    sim = next(x for x in v.verdicts if x.name == "transient").slack
    assert v.grid_worst["transient"][0] == pytest.approx(sim, abs=0.04)


def test_hst_variant_reports_its_own_disturbance_frequencies():
    """An HST spec rejecting 0.25 and 0.50 Hz: the analysis and the flown check report
    attenuation there (not at eq. (3)'s 0.12/0.66 Hz), equal to a direct computation."""
    from hsttune.judge.flown import flown_check
    from hsttune.model.designs import published

    text = (ROOT / "specs" / "classical.toml").read_text().replace(
        "f_hz = [0.12, 0.66]\nrel_band", "f_hz = [0.25, 0.5]\nrel_band").replace(
        "params.f_pole_hz = 0.12 ", "params.f_pole_hz = 0.25 ").replace(
        "params.f_pole_hz = 0.66 ", "params.f_pole_hz = 0.5 ")
    spec = parse_spec(text, "variant.toml")
    # its transient goal still faces eq. (9)'s sines (no [scenario]): flagged, rightly
    assert spec.disturbance_hz == (0.25, 0.5) and len(spec.warnings) == 1
    assert spec.warnings[0].startswith("requirements.transient_goal: no fixed dipole pole "
                                       "at 0.12, 0.66 Hz")
    k = spec.controller()
    m = validate(spec, k).metrics
    assert list(m.attenuation_db) == ["0.25", "0.5"]
    # directly: theta/d = (G/I) S on both loops, so the ratio is |1 + L| / |1 + L_ref|,
    # worst over 0.25 (1 +- 2 %) on a grid of its own (the dipole's notch at 0.25 excluded)
    fb = np.concatenate([np.linspace(0.245, 0.25, 2001)[:-1], np.linspace(0.25, 0.255, 2001)[1:]])
    sb = 2j * np.pi * fb
    g, dl = spec.plant.response_normalized(sb), delay_model(spec.delay).response(sb)
    ref = Loop.of(published("original"), spec.delay)
    att = _db(np.abs(1 + k.response(sb) * g * dl)
              / np.abs(1 + ref.controller.response(sb) * g * dl))
    assert m.attenuation_db["0.25"] == pytest.approx(att.min(), abs=1e-6)
    assert list(flown_check(spec, k, simulate=False).metrics.attenuation_db) == ["0.25", "0.5"]


@pytest.mark.parametrize("name", ["sp-inverse-response", "sp-inverse-response-frd"])
def test_committed_example_results_are_current(name):
    """results/<name>/design.json: what the judge gives for its parameters today, and the
    published comparison of README's table (Ms 10.14 dB; frd twin 10.31 dB; Z-N 11.84 dB)."""
    import json

    d = json.loads((ROOT / "results" / name / "design.json").read_text())
    spec = load_spec(ROOT / "specs" / f"{name}.toml")
    assert d["spec"]["sha256"] == spec.design_sha256 and d["success"]
    m = validate(spec, spec.controller(d["parameters"])).metrics
    for key in ("ms_db", "phase_margin_deg", "gain_margin_db", "bandwidth_hz"):
        assert m.to_json()[key] == pytest.approx(d["metrics"][key], rel=1e-9), key
    assert d["metrics"]["ms_db"] == pytest.approx(10.14 if name.endswith("response") else 10.31,
                                                  abs=0.01)
    assert d["at_bounds"] == {}
    assert d["plant"]["model"] == ("frd" if name.endswith("frd") else "tf")


def test_modal_plant_with_table1_is_the_hst_shape(tmp_path):
    """model = "modal" with Table 1's modes and I = 77076: the HST's response exactly;
    rigid = false drops the 1/s^2 (and its two integrators)."""
    from hsttune.model.plant import TABLE1, hst_plant

    modes = ", ".join(f"{{ f_hz = {f!r}, gain = {k!r}, zeta = 0.005 }}" for f, k, _ in TABLE1)
    for rigid in ("true", "false"):
        p = tmp_path / f"m{rigid}.toml"
        p.write_text(_spec(f'model = "modal"\ninertia = 77076.0\nrigid = {rigid}\n'
                           f'modes = [{modes}]'))
        spec = load_spec(p)
        s = 2j * np.pi * np.geomspace(0.01, 50, 200)
        want = hst_plant().response_normalized(s) - (0 if rigid == "true" else 1 / s**2)
        assert np.allclose(spec.plant.response_normalized(s), want, rtol=1e-12, atol=1e-15)
        assert spec.plant.integrators == (2 if rigid == "true" else 0)
        assert not spec.is_hst and spec.delay == "none"
        ss = spec.plant.ss_normalized()
        got = np.array([(ss.c @ np.linalg.solve(x * np.eye(ss.a.shape[0]) - ss.a, ss.b))[0, 0]
                        for x in s[:5]])
        assert np.allclose(got, want[:5], rtol=1e-9)


def test_frd_disturbance_channel(tmp_path):
    """An frd plant with its own frd disturbance: theta_d = Gd S from the data."""
    f = np.geomspace(1e-3, 50, 400)
    s = 2j * np.pi * f
    g, gd = 1 / (s * (s + 1)), 5 / (s + 2)
    for name, v in (("g", g), ("gd", gd)):
        (tmp_path / f"{name}.csv").write_text("f_hz,mag_db,phase_deg\n" + "\n".join(
            f"{float(a)!r},{float(20 * np.log10(abs(b)))!r},{float(np.degrees(np.angle(b)))!r}"
            for a, b in zip(f, v)))
    p = tmp_path / "t.toml"
    p.write_text(_spec('model = "frd"\nfile = "g.csv"\nintegrators = 1',
                       extra='[plant.disturbance]\nmodel = "frd"\nfile = "gd.csv"'))
    spec = load_spec(p)
    loop = Loop.of(spec.controller(), spec.delay, spec.plant)
    fx = np.array([0.01, 0.3, 7.0])
    r = loop.responses(fx)
    sx = 2j * np.pi * fx
    k = spec.controller().response(sx)
    want = 5 / (sx + 2) / (1 + k / (sx * (sx + 1)))
    assert np.allclose(r["theta_d"], want, rtol=1e-3)  # log-f interpolation between points
    m = analyze(loop, OpenLoop(spec.plant), simulate=False)
    assert m.stable == bool(np.all(np.real(control.poles(control.feedback(
        control.tf(*[np.real(np.poly(x)) for x in spec.controller().zpk()[:2]])
        * spec.controller().zpk()[2] / (S * (S + 1))))) < 0))


def test_sampled_scenario_is_eq9_and_the_continuous_response():
    """The flown [scenario] simulation: eq. (9) as a scenario is SampledLoop.simulate to the
    bit; on the S&P loop at 10 Hz (250x its crossover) each input's response is the
    continuous one's within what a one-sample lag can move it, T max |de/dt|."""
    from hsttune.judge.sampled import sampled_loop
    from hsttune.judge.sampledscenario import simulate_scenario
    from hsttune.judge.timeresponse import scenario_response
    from hsttune.model.designs import published
    from hsttune.model.scenario import Scenario

    hst = load_spec(ROOT / "specs" / "classical.toml")
    sl = sampled_loop(published("classical"), hst.plant, hst.implementation)
    r = simulate_scenario(sl, Scenario("sines", "disturbance", (0.2, 0.2), (0.12, 0.66),
                                       200.0, 0.005))
    tr = sl.simulate()
    assert np.array_equal(r.error, tr.theta_arcsec) and np.array_equal(r.u, tr.torque_nm)
    spec = load_spec(SP)
    sl = sampled_loop(spec.controller(), spec.plant, spec.implementation)
    for sc in (Scenario("step", "reference", (1.0,), (), 200.0, 0.02),  # dt: the sampled
               Scenario("step", "disturbance", (1.0,), (), 200.0, 0.02),  # reading's T/5
               Scenario("impulse", "disturbance", (1.0,), (), 200.0, 0.02),
               Scenario("sines", "disturbance", (1.0,), (0.01,), 400.0, 0.02)):
        a = simulate_scenario(sl, sc)
        b = scenario_response(Loop.of(spec.controller(), "none", spec.plant, sc), sc)
        assert len(a.t_s) == len(b.t_s) and np.allclose(a.t_s, b.t_s)
        lag = 0.1 * np.abs(np.diff(b.error)).max() / 0.02  # T max |de/dt|
        assert np.abs(a.error - b.error).max() <= lag, sc.kind
    assert abs(a.error[-1]) < 1 and abs(simulate_scenario(
        sl, Scenario("step", "reference", (1.0,), (), 400.0, 0.1)).error[-1]) < 1e-6


# --------------------------------------------------------------------------
# review of issue 14: each finding with its known answer
# --------------------------------------------------------------------------

G_UNST = 10 / ((S - 1) * (S + 5))
K_LEAD = Controller((ZpkBlock((-2.0,), (-20.0,), 10.0),))  # 10 (s + 2)/(s + 20), K(0) = 1


def test_phase_crossing_at_zero_frequency_is_the_lower_margin():
    """Finding 1: L(0) = K(0) G(0) = 1 * (-2) is real and negative, so the gain may fall by
    a factor 2 (-6.02 dB) before the RHP pole wins; python-control's stability_margins says
    gm = 0.5.  The judge (model, data, sampled) and the margins verdict see it at f = 0."""
    from hsttune.judge.sampled import analyze_sampled
    from hsttune.model.discrete import Implementation
    from hsttune.model.lti import from_control
    from hsttune.spec.requirements import Margins
    from hsttune.judge.verdicts import verdict

    gm, *_ = control.stability_margins(G_UNST * 10 * (S + 2) / (S + 20))
    assert gm == pytest.approx(0.5, rel=1e-9)
    loop = Loop(K_LEAD, from_control(G_UNST), delay_model("none"))
    m = analyze(loop, None, simulate=False)
    assert m.stable and m.gain_margin_db == float("inf")
    assert ((m.lower_gain_margin_db, m.lower_gain_margin_hz)
            == (pytest.approx(_db(gm), abs=1e-9), 0.0))
    v = verdict(Margins("m", pm_deg=30.0, gm_db=8.0, gm_up_db=8.0, gm_low_db=8.0), m, loop)
    assert not v.met and v.slack == pytest.approx(-_db(gm) - 8.0, abs=1e-9)  # -1.98 dB
    w = np.geomspace(1e-4, 1e4, 4000)  # as data: the lowest point (1.6e-5 Hz) stands in
    data = from_frd(w / (2 * np.pi), control.frequency_response(G_UNST, w).complex.ravel(), "",
                    unstable_poles=1)
    md = analyze(Loop(K_LEAD, data, delay_model("none")), None, simulate=False)
    assert md.lower_gain_margin_db == pytest.approx(_db(gm), abs=1e-6) and md.stable
    # sampled at 1 kHz, no delay: the ZOH and the matched K keep the DC gain, L(z = 1) = -2
    ms = analyze_sampled(K_LEAD, from_control(G_UNST), impl=Implementation(0.001, 0.0),
                         simulate=False)
    assert ms.stable and ms.lower_gain_margin_hz == 0.0
    assert ms.lower_gain_margin_db == pytest.approx(_db(gm), abs=1e-3)


def test_disturbance_states_are_not_loop_poles(tmp_path):
    """Finding 2: G = 1/(s (s + 1)), Gd = 1/s (its pole at 0 is G's, so Gd S is bounded).
    The loop's poles are python-control's feedback(K G) poles alone, stable; Gd's pole at 0
    is not among them; the sampled loop's eigenvalues are those without Gd."""
    from hsttune.judge.sampled import analyze_sampled

    base = _spec('model = "tf"\nnum = [1.0]\nden = [1.0, 1.0, 0.0]')
    p = tmp_path / "t.toml"
    p.write_text(_spec('model = "tf"\nnum = [1.0]\nden = [1.0, 1.0, 0.0]',
                       extra='[plant.disturbance]\nmodel = "tf"\nnum = [1.0]\nden = [1.0, 0.0]'))
    spec, alone = load_spec(p), parse_spec(base, "alone.toml")
    k = spec.controller()
    kk = control.tf(*[np.real(np.poly(v)) for v in k.zpk()[:2]]) * k.zpk()[2]
    want = np.sort_complex(control.poles(control.feedback(kk / (S * (S + 1)))))
    m = analyze(Loop.of(k, spec.delay, spec.plant), None, simulate=False)
    got = np.sort_complex(Loop.of(k, spec.delay, spec.plant).closed_loop_poles())
    assert m.stable and len(got) == len(want) and np.allclose(got, want, rtol=1e-6)
    assert m.max_pole_real == pytest.approx(float(want.real.max()), rel=1e-6)
    assert m.max_pole_real < 0
    sd = analyze_sampled(k, spec.plant, impl=spec.implementation, simulate=False)
    s0 = analyze_sampled(k, alone.plant, impl=alone.implementation, simulate=False)
    assert sd.stable and (sd.n_eig, sd.max_abs_eig) == (s0.n_eig, pytest.approx(s0.max_abs_eig))
    # y/d = Gd S, bounded (-> 0 with K's integrator): python-control's response
    w = np.array([1e-4, 0.1, 3.0])
    want_yd = control.frequency_response(1 / S * control.feedback(1, kk / (S * (S + 1))), w)
    th = Loop.of(k, spec.delay, spec.plant).responses(w / (2 * np.pi))["theta_d"]
    assert np.allclose(th, want_yd.complex.ravel(), rtol=1e-8)


def test_frd_through_the_api_states_its_unstable_poles():
    """Finding 3: an FRD of 1/(s - 1) cannot show its RHP pole.  Stated (unstable_poles=1),
    the Nyquist count judges K = 2 stable and K = 0.5 unstable, as python-control's
    closed-loop poles (-1 and +0.5) say; unstated on a tf spec it is refused; on an frd
    spec the spec's own counts are carried."""
    from hsttune.spec.replant import with_plant

    g = 1 / (S - 1)
    w = 2 * np.pi * np.geomspace(1e-4, 4, 400)
    frd = control.frd(control.frequency_response(g, w).complex.ravel(), w)
    spec = with_plant(load_spec(SP), frd, unstable_poles=1, integrators=0)
    assert (spec.plant.unstable_poles, spec.plant.integrators) == (1, 0)
    for k in (2.0, 0.5):
        want = bool(np.all(np.real(control.poles(control.feedback(k * g))) < 0))
        got = validate(spec, Controller((ZpkBlock((), (), k),))).metrics.stable
        assert got == want == (k > 1)
    with pytest.raises(SpecError, match="cannot show its unstable poles"):
        with_plant(load_spec(SP), frd)
    from hsttune.model.lti import from_control

    with pytest.raises(ValueError, match="cannot show its open-loop unstable poles"):
        from_control(frd)  # the model layer assumes no count either
    carried = with_plant(load_spec(SP_FRD), frd)
    assert (carried.plant.unstable_poles, carried.plant.integrators) == (0, 0)
    with pytest.raises(SpecError, match="unstable_poles = 1 stated, the plant has 0"):
        with_plant(load_spec(SP), control.ss(G_SP), unstable_poles=1)


def test_with_plant_follows_parse_specs_rules():
    """Finding 4: the README spec put on its own G as a python-control tf keeps its
    [scenario] requirements (transient, torque, settling), as parse_spec does; an FRD with a
    [scenario] and an HST spec's eq. (9) requirements on another plant are refused with
    parse_spec's messages."""
    from hsttune.spec.replant import with_plant

    readme = (ROOT / "README.md").read_text()
    toml = re.search(r"```toml\n(.*?)```", readme[readme.index("## Plants as data"):],
                     re.S).group(1)
    spec = parse_spec(toml, "readme.toml")
    g = 200 / ((10 * S + 1) * (0.05 * S + 1) ** 2)
    moved = with_plant(spec, g)
    assert {q.kind for q in moved.requirements} >= {"transient", "torque", "settling"}
    assert moved.scenario == spec.scenario and moved.plant.has_ss
    w = 2 * np.pi * np.geomspace(1e-3, 45, 300)
    frd = control.frd(control.frequency_response(g, w).complex.ravel(), w)
    with pytest.raises(SpecError, match=r"scenario: a time response needs a state space"):
        with_plant(spec, frd, unstable_poles=0, integrators=0)
    hst = load_spec(ROOT / "specs" / "classical.toml")
    with pytest.raises(SpecError, match=r"requirements\.attenuation\.reference: 'original' "
                                        r"is a published HST design"):
        with_plant(hst, 1 / S**2)
    text = (ROOT / "specs" / "classical.toml").read_text().replace(
        'reference = "original"', 'reference = "open_loop"')
    with pytest.raises(SpecError, match=r"requirements\.torque\.type: 'torque' is judged in "
                                        r"the HST's eq\. \(9\) scenario"):
        with_plant(parse_spec(text, "classical.toml"), 1 / S**2)


def test_implementation_defaults_off_the_hst(tmp_path):
    """Findings 5/6: off the HST no HST computer is assumed.  delay = "none" and no
    [implementation]: 20 x grid.f_max_hz (1 kHz here), no compute delay, and a warning says
    so; sample_hz = 200 alone: T = 5 ms and no compute delay (the delay model states none);
    a custom delay's 8 ms beyond a stated 5 ms period: one line, exit 2; frd data: no
    Nyquist bound on the controller (no realization) and no [implementation]."""
    spec = parse_spec(_spec('model = "tf"\nnum = [1.0]\nden = [1.0, 1.0, 0.0]'), "t.toml")
    im = spec.implementation
    assert (im.sample_s, im.compute_delay_s) == (pytest.approx(1 / 1000.0), 0.0)
    assert any("judged at 1000 Hz (20 x grid.f_max_hz)" in w for w in spec.warnings)
    s200 = parse_spec(_spec('model = "tf"\nnum = [1.0]\nden = [1.0, 1.0, 0.0]',
                            extra="[implementation]\nsample_hz = 200.0"), "t.toml")
    assert (s200.implementation.sample_s, s200.implementation.compute_delay_s) == (0.005, 0.0)
    assert s200.warnings == ()
    p = tmp_path / "late.toml"
    p.write_text(_spec('model = "tf"\nnum = [1.0]\nden = [1.0, 1.0, 0.0]\ndelay = { compute_s = '
                       '0.008, sample_s = 0.01 }', extra="[implementation]\nsample_hz = 200.0"))
    proc = subprocess.run([sys.executable, "-m", "hsttune", "tune", str(p), "--out",
                           str(tmp_path / "out")], capture_output=True, text=True, timeout=120,
                          check=False)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "implementation.compute_delay_s: missing, and the delay model's 0.008 s exceeds " \
           "the 0.005 s period" in proc.stderr
    frd = SP_FRD.read_text().replace('[requirements.integral]', '[[blocks]]\nkind = "lowpass2"\n'
                                     'label = "lp"\nparams.f_hz = { init = 30.0, lower = 25.0, '
                                     'upper = 35.0 }\nparams.zeta = 0.7\n\n'
                                     '[requirements.integral]', 1)
    assert parse_spec(frd, str(SP_FRD)).params[-2].upper == 35.0  # above 40 Hz's Nyquist
    with pytest.raises(SpecError, match="implementation: no realization is judged on frd"):
        parse_spec(frd + "\n[implementation]\nsample_hz = 10.0\n", str(SP_FRD))


def test_frd_disturbance_and_attenuation_band_within_the_data(tmp_path):
    """Finding 7: the disturbance data must cover the plant data's range (the analysis
    evaluates y/d there), and an attenuation requirement needs f (1 +- max(rel_band, 2 %))
    within the data: 3.95 Hz with rel_band 0.5 % is inside 4 Hz, but the analysis's +-2 %
    reaches 4.029 Hz: refused by key, not a fault at every start."""
    f = np.geomspace(1e-3, 4.0, 300)
    s = 2j * np.pi * f
    for name, v, lo in (("g", 1 / ((s + 1) * (s + 2)), 0), ("gd", 5 / (s + 2), 30)):
        (tmp_path / f"{name}.csv").write_text("f_hz,re,im\n" + "\n".join(
            f"{float(a)!r},{float(b.real)!r},{float(b.imag)!r}" for a, b in zip(f[lo:], v[lo:])))
    p = tmp_path / "t.toml"
    p.write_text(_spec('model = "frd"\nfile = "g.csv"',
                       extra='[plant.disturbance]\nmodel = "frd"\nfile = "gd.csv"')
                 .replace("f_max_hz = 50.0", "f_max_hz = 4.0"))
    with pytest.raises(SpecError, match=rf"plant\.disturbance: the data's {f[30]:g}-4 Hz do not "
                                        r"cover the plant data's 0\.001-4 Hz"):
        load_spec(p)
    att = '[requirements.att]\ntype = "attenuation"\nf_hz = [{}]\nrel_band = 0.005\nmin_db = 1.0\n'
    for fa, ok in ((3.9, True), (3.95, False)):  # 3.9 * 1.02 = 3.978 < 4 < 3.95 * 1.02
        p.write_text(_spec('model = "frd"\nfile = "g.csv"').replace("f_max_hz = 50.0",
                                                                    "f_max_hz = 4.0")
                     + att.format(fa))
        if ok:
            m = validate(load_spec(p), load_spec(p).controller()).metrics
            assert list(m.attenuation_db) == ["3.9"]
        else:
            with pytest.raises(SpecError, match=r"requirements\.att: needs .*-4\.029 Hz, outside"):
                load_spec(p)


def test_hst_report_follows_its_own_scenario(tmp_path, monkeypatch):
    """Finding 8: an HST spec with its own [scenario] (0.1 sin at 0.25 and 0.5 Hz, dipoles
    there): the published designs' time figures are judged in that scenario (equal to a
    direct scenario_metrics of published classical, not eq. (9)'s), the figures draw its
    frequencies and its time response, and the report says so."""
    from hsttune import tune
    from hsttune.judge.analysis import scenario_metrics, time_metrics, time_response
    from hsttune.judge.fmt import fmt
    from hsttune.model.designs import published
    from hsttune.show import plots
    from hsttune.show.tunereport import write_tune_results

    text = (ROOT / "specs" / "classical.toml").read_text().replace(
        "f_hz = [0.12, 0.66]\nrel_band", "f_hz = [0.25, 0.5]\nrel_band").replace(
        "params.f_pole_hz = 0.12 ", "params.f_pole_hz = 0.25 ").replace(
        "params.f_pole_hz = 0.66 ", "params.f_pole_hz = 0.5 ").replace(
        "[objective]", '[scenario]\nkind = "sines"\nf_hz = [0.25, 0.5]\namplitude = 0.1\n'
                       'duration_s = 200.0\ndt_s = 0.005\n\n[objective]', 1)
    spec = parse_spec(text, str(tmp_path / "variant.toml"))
    seen = {}
    monkeypatch.setenv("HSTTUNE_WORKERS", "1")  # the figures drawn here, where `seen` is
    real_d, real_t = plots.disturbance_response, plots.time_responses
    monkeypatch.setattr(plots, "disturbance_response", lambda c, p, **kw: (
        seen.update(lines=tuple(kw.get("lines_hz", ()))), real_d(c, p, **kw))[1])
    monkeypatch.setattr(plots, "time_responses", lambda trs, p, *a, **kw: (
        seen.update(title=a[1][2] if len(a) > 1 else "eq9"), real_t(trs, p, *a, **kw))[1])
    r = tune(spec, starts=1)
    write_tune_results(r, tmp_path / "out")
    report = (tmp_path / "out" / "report.md").read_text()
    assert "Time domain: the spec's [scenario], 0.1 sin(2π 0.25 t) + 0.1 sin(2π 0.5 t)" in report
    assert "[scenario] simulation" in report and "eq. (9) simulation" not in report
    assert seen == {"lines": (0.25, 0.5), "title": "[scenario]: sines at the disturbance"}
    cl = Loop.of(published("classical"), spec.delay, None, spec.scenario)
    want = scenario_metrics(cl).peak_arcsec
    eq9 = time_metrics(time_response(cl)).peak_arcsec
    assert abs(want / eq9 - 1) > 0.1  # the two scenarios differ
    row = next(ln for ln in report.splitlines() if ln.startswith("| peak pointing error"))
    assert row.split("|")[3].strip() == fmt(want)  # column: published classical


def test_design_hash_covers_the_plant_data_files(tmp_path):
    """Finding 9: design_sha256 covers the bytes of the data files the plant reads (a changed
    CSV makes design.json stale, the TOML untouched); specs without data files keep the
    hash of their TOML data alone: the committed classical/hinf/S&P results' hashes."""
    import hashlib
    import json
    import shutil
    import tomllib

    for name in ("classical", "hinf", "sp-inverse-response"):
        text = (ROOT / "specs" / f"{name}.toml").read_text()
        data = {k: v for k, v in tomllib.loads(text).items() if k != "pareto"}
        want = hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()
        d = json.loads((ROOT / "results" / name / "design.json").read_text())
        assert (load_spec(ROOT / "specs" / f"{name}.toml").design_sha256
                == want == d["spec"]["sha256"])
    shutil.copy(SP_FRD, tmp_path / SP_FRD.name)
    csv = tmp_path / SP_FRD.with_suffix(".csv").name
    shutil.copy(SP_FRD.with_suffix(".csv"), csv)
    h0 = load_spec(tmp_path / SP_FRD.name).design_sha256
    assert h0 == load_spec(SP_FRD).design_sha256  # the data's name, not its folder
    csv.write_text(csv.read_text().replace("0.0001,3.020510598", "0.0001,3.020510599", 1))
    assert load_spec(tmp_path / SP_FRD.name).design_sha256 != h0


def test_asymmetric_margins_scale_by_the_binding_side():
    """Finding 13: gm_db = 20 with gm_up_db = gm_low_db = 4.3 binds at 4.3 dB.  The Z-N PI's
    upper GM is python-control's 20 log10(1.635) = 4.27 dB (slack -0.03 dB), its PM 19.45 deg
    (-0.05 deg, i.e. -0.011 dB in the oval's 4.3 dB unit): the verdict reports the dB
    shortfall; the flown tightening and the scenario back-off divide by 4.3, not 20."""
    from types import SimpleNamespace

    from hsttune.judge.verdicts import verdict
    from hsttune.solve.scenarios import FLOWN_SAFETY, tighten_for_flown
    from hsttune.solve.transcription import Transcription
    from hsttune.spec.requirements import Margins

    req = Margins("margins", pm_deg=19.5, gm_db=20.0, gm_up_db=4.3, gm_low_db=4.3)
    loop = Loop.of(ZN, "none", load_spec(SP).plant)
    v = verdict(req, analyze(loop, None, simulate=False), loop)
    gm, pm, *_ = control.stability_margins(G_SP * 1.136 * (1 + 1 / (12.7 * S)))
    assert v.unit == "dB" and v.slack == pytest.approx(_db(gm) - 4.3, abs=1e-6) and not v.met
    problem = SimpleNamespace(spec=SimpleNamespace(requirements=(req,)), tighten={})
    tighten_for_flown(problem, SimpleNamespace(failing=lambda: [v]))
    want = -FLOWN_SAFETY * 2 * (-v.slack) / 4.3 - 0.01  # 2 short / GM: the oval's unit
    assert problem.tighten["margins"] == pytest.approx(want, rel=1e-12)
    ns = SimpleNamespace(spec=SimpleNamespace(uncertainty=SimpleNamespace(
        search=SimpleNamespace(backoff_db=0.5))))
    assert Transcription.scenario_backoff(ns, req) == pytest.approx(2 * 0.5 / 4.3, rel=1e-12)


@pytest.mark.parametrize("plant,k,w_lo,w_hi,closes", [
    (1 / ((S + 1) * (S + 2) * (S + 3)), 10.0, 1e-3, 1e3, True),   # stable, |L| -> 0 inside
    # the same data cut at 1 rad/s, where |L| = 10 / (1.414 * 2.236 * 3.162) = 1.0
    (1 / ((S + 1) * (S + 2) * (S + 3)), 10.0, 1e-3, 1.0, False),
    (1 / (S * (S + 1)), 0.5, 1e-4, 1e3, True),                   # one integrator, asymptote
    (1 / (S * (S + 1)), 0.5, 1.0, 1e3, False),                   # starts 45 deg off it
])
def test_a_nyquist_count_on_data_that_does_not_close_is_not_stability(plant, k, w_lo, w_hi,
                                                                     closes):
    """Data alone prove stability only when the contour closes: |L| < 0.5 at the last
    frequency (beyond it 1 + L cannot wind) and, with integrators, the first point on
    the c/(jw)^n asymptote.  Each closed-loop here is stable (python-control's poles);
    the cut data are judged not proven, with the reason in the note."""
    assert np.all(np.real(control.poles(control.feedback(k * plant))) < 0)
    w = np.geomspace(w_lo, w_hi, 4000)
    n0 = int(np.sum(np.abs(control.poles(plant)) < 1e-12))
    data = from_frd(w / (2 * np.pi), control.frequency_response(plant, w).complex.ravel(),
                    "", unstable_poles=0, integrators=n0)
    m = analyze(Loop(Controller((ZpkBlock((), (), k),)), data, delay_model("none")), None,
                simulate=False)
    assert m.stable == closes
    assert any("cannot be closed" in n for n in m.notes) != closes


def test_pareto_on_a_plant_that_is_not_the_hst(tmp_path):
    """`hsttune pareto` on the S&P plant: Ms against the crossover, swept by the
    integral-gain floor.  A known answer: the point at the spec's own 32.6 dB is the
    spec's own min-Ms tune (10.14 dB); a lower floor can only do better; the outputs
    carry no HST published design, and the knee's figures are the plant's."""
    import json

    from hsttune.show.pareto import run_cli

    text = SP.read_text() + (
        '\n[pareto]\nfallback_starts = 3\n\n[pareto.sweeps.integral]\n'
        'title = "Ms against the crossover"\nbound = "integral.min_db"\n'
        'values = [28.0, 30.3, 32.6]\nx = { metric = "bandwidth_hz", better = "higher" }\n'
        'y = { metric = "ms_db", better = "lower" }\n')
    p = tmp_path / "sp.toml"
    p.write_text(text)
    assert run_cli(str(p), tmp_path / "out") == 0
    d = json.loads((tmp_path / "out" / "pareto" / "integral.json").read_text())
    assert d["published"] == {}
    ms = {pt["pareto"]["value"]: pt["metrics"]["ms_db"] for pt in d["points"] + d["dominated"]}
    for dup in d["duplicates"]:  # a value whose design another value reached too
        ms[dup["value"]] = ms[dup["same_design_as"]]
    assert ms[32.6] == pytest.approx(10.14, abs=0.05)
    assert ms[28.0] <= ms[30.3] + 0.01 <= ms[32.6] + 0.02
    readme = (tmp_path / "out" / "pareto" / "README.md").read_text()
    assert "published" not in readme and "eq. (9)" not in readme
    table = [r for r in readme.splitlines() if r.startswith("| integral.min_db")
             or r.startswith("|---") or r.startswith("| 3") or r.startswith("| 28")]
    assert len(table) == 5 and len({r.count("|") for r in table}) == 1  # every row 7 cells
    assert "nan" not in readme  # no HST-only column on this plant
    knee = tmp_path / "out" / "pareto" / "knee-integral"
    assert {f.name for f in knee.iterdir()} >= {"design.json", "bode_loop.png", "nichols.png"}


@pytest.mark.parametrize("req,field,default", [
    ('type = "bandwidth"', "target_hz", "1.5"),
    ('type = "rolloff"', "band_hz", "(10.0, 16.0)"),
    ('type = "attenuation"', "f_hz", "(0.12, 0.66)"),
    ('type = "low_frequency_gain"\nmin_db = 20.0', "f_hz", "0.01"),
])
def test_a_bare_requirement_off_the_hst_does_not_take_the_hsts_values(tmp_path, req, field,
                                                                        default):
    """On another plant a bare `[requirements.x] type = "bandwidth"` imposed the HST's 1.5
    +- 0.05 Hz crossover (likewise the 10-16 Hz roll-off band, the 0.12/0.66 Hz
    attenuation): now the field is asked for, naming the HST default."""
    p = tmp_path / "t.toml"
    p.write_text(_spec('model = "tf"\nnum = [1.0]\nden = [1.0, 1.0, 0.0]')
                 + f"[requirements.x]\n{req}\n")
    with pytest.raises(SpecError) as e:
        load_spec(p)
    assert str(e.value) == (f"{p}: requirements.x.{field}: missing (expected a value for this "
                            f"plant: the default, {default}, is the HST's)")


def test_a_pointing_requirement_without_a_bound_is_refused():
    """A bare pointing requirement (both bounds infinite) constrained nothing."""
    text = (ROOT / "specs" / "classical.toml").read_text()
    text = text.replace("[grid]", '[requirements.p]\ntype = "pointing"\n\n[grid]', 1)
    with pytest.raises(SpecError, match=r"requirements\.p: has no bound \(expected "
                                        r"max_peak_arcsec or max_settle_s\)"):
        parse_spec(text, "c.toml")


@pytest.mark.parametrize("plant", [
    'model = "tf"\nnum = [1e308]\nden = [1.0, 1.0, 0.0]',
    'model = "zpk"\nzeros = []\npoles = [[0.0, 0.0], [-1.0, 0.0]]\ngain = 1e200',
    'model = "tf"\nnum = [1e-300]\nden = [1.0, 1.0, 0.0]',  # every start faulted too
])
def test_a_plant_whose_gain_overflows_is_refused_as_input(tmp_path, plant):
    """tf num = 1e308: every start faulted (Invalid_Number_Detected) after pages of warnings,
    exit 1; it is bad input: one line, naming the plant."""
    p = tmp_path / "t.toml"
    p.write_text(_spec(plant))
    with pytest.raises(SpecError, match=r"t\.toml: plant: its response is not finite, or "
                                        r"beyond 1e\+-150, on the grid's 0\.001-50 Hz"):
        load_spec(p)

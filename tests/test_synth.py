"""Issue 5: the full-order H-infinity synthesis rebuilds eqs. (14)-(16).

Known answers: the published controller (eqs. 14-16, ``designs.hinf``), its
analysis under the same delay model, slycot's own optimal-gamma search
(``sb10ad``, an algorithm independent of our bisection), and the transfer
functions of eq. (12) and eq. (13) written out by hand.
"""

import json

import numpy as np
import pytest

from hsttune.show import synth as synth_show
from hsttune.solve import synth
from hsttune.spec import synthspec
from hsttune.judge.analysis import analyze
from hsttune.model.scenario import weight_eq13
from hsttune.model.designio import controller_from_zpk_json, read_design, zpk_json
from hsttune.spec.reader import text_hash
from hsttune.model.designs import published
from hsttune.model.loop import Loop

TWO_PI = 2 * np.pi


@pytest.fixture(scope="module")
def spec():
    return synthspec.load_synth_spec(synthspec.spec_path("hinf"))


@pytest.fixture(scope="module")
def design(spec):
    return synth.synthesize(spec)


@pytest.fixture(scope="module")
def rebuilt(design):
    """The paper-form controller as design.json carries it."""
    return controller_from_zpk_json(zpk_json(*design.form.controller.zpk()))


def _ss_response(a, b, c, d, s):
    n = a.shape[0]
    return np.array([c @ np.linalg.solve(si * np.eye(n) - a, b) + d for si in s])


# ---- the generalized plant -------------------------------------------------

def test_weight_channel_is_eq13(spec):
    """u -> z_w of the generalized plant is W(s) of eq. (13) (analysis's own formula)."""
    p = synth.generalized_plant(spec)
    s = 1j * np.geomspace(0.1, 1e3, 50)
    h = _ss_response(p.a, p.b[:, [3]], p.c[[2]], p.d[[2]][:, [3]], s)[:, 0, 0]
    np.testing.assert_allclose(h, weight_eq13(s), rtol=1e-10)


def test_plant_channels_are_eq12(spec):
    """u -> z and v -> y, written out from eqs. (10)-(12) with the artificial damping."""
    p = synth.generalized_plant(spec)
    eps, (p1, p2) = spec.artificial_damping, (TWO_PI * f for f in spec.f_dist_hz)
    wa, wb1, wb1d, wb2, wb2d = spec.w_state
    s = 1j * np.geomspace(0.05, 50, 40)
    theta = 1 / s**2  # unit inertia: theta/u
    xd = (wa / (s + eps) + (wb1 + wb1d * s) / (s**2 + 2 * eps * p1 * s + p1**2)
          + (wb2 + wb2d * s) / (s**2 + 2 * eps * p2 * s + p2**2))
    z_u = _ss_response(p.a, p.b[:, [3]], p.c[[0]], p.d[[0]][:, [3]], s)[:, 0, 0]
    np.testing.assert_allclose(z_u, theta * (1 + xd), rtol=1e-9)
    y_v = _ss_response(p.a, p.b[:, [2]], p.c[[3]], p.d[[3]][:, [2]], s)[:, 0, 0]
    np.testing.assert_allclose(y_v, 0.002 + 0 * s, rtol=1e-12)
    z_v = _ss_response(p.a, p.b[:, [2]], p.c[[0]], p.d[[0]][:, [2]], s)[:, 0, 0]
    np.testing.assert_allclose(z_v, 0.002 * xd, rtol=1e-9)  # the noise drives the model


# ---- the rebuilt controller --------------------------------------------------

def test_poles_and_zeros_match_eqs_14_16(rebuilt):
    z, p, _ = rebuilt.zpk()
    zp, pp, _ = published("hinf").zpk()
    assert len(z) == 8 and len(p) == 9
    assert synth.root_rel_error(synth.match_roots(z, zp)) < 2e-3  # measured 6.2e-4
    assert synth.root_rel_error(synth.match_roots(p, pp)) < 2e-3  # measured 3.4e-4


def test_factors_match_the_printed_numbers(design):
    """Every number of eqs. (14)-(16) within 2e-3, or its printed rounding if coarser."""
    for r in synth.compare_factors(design.form):
        assert abs(r.rel_error) < max(2e-3, r.rounding), r
    assert len(design.form.controller.blocks) == 5


def test_central_controller_differs_only_by_the_artificial_damping(design, spec):
    eps = spec.artificial_damping
    assert design.form.residual["integrator_pole_rad_s"] == pytest.approx(-eps, rel=1e-3)
    for i in (1, 2):
        assert design.form.residual[f"dipole{i}_pole_zeta"] == pytest.approx(eps, rel=1e-3)
    z, p, k = design.central.zpk()
    raw = controller_from_zpk_json(zpk_json(z, p, k))
    w = synth.comparison_grid_rad_s(spec.f_dist_hz)
    assert np.abs(synth.response_error_db(raw, design.form.controller, w)).max() < 2e-3
    s = 1j * w[::200]  # zpk extraction against the state space itself
    h = _ss_response(design.central.a, design.central.b, design.central.c, design.central.d, s)
    np.testing.assert_allclose(h[:, 0, 0], raw.response(s), rtol=1e-9)


def test_frequency_response_matches_published(rebuilt, spec):
    w = synth.comparison_grid_rad_s(spec.f_dist_hz)  # 0.01-100 rad/s, +-1 % off the dipoles
    assert w.min() == pytest.approx(0.01) and w.max() == pytest.approx(100.0)
    err = synth.response_error_db(rebuilt, published("hinf"), w)
    assert np.abs(err).max() < 0.2  # measured 0.091 dB


def test_closed_loop_with_the_full_flexible_plant(rebuilt):
    ref = Loop.of(published("original"))
    ours = analyze(Loop.of(rebuilt), ref)
    pub = analyze(Loop.of(published("hinf")), ref)
    assert ours.stable
    assert ours.phase_margin_deg == pytest.approx(pub.phase_margin_deg, abs=0.2)
    assert ours.gain_margin_db == pytest.approx(pub.gain_margin_db, abs=0.05)
    assert ours.suppression_db == pytest.approx(pub.suppression_db, abs=0.1)
    assert ours.bandwidth_hz == pytest.approx(pub.bandwidth_hz, rel=2e-3)
    # the paper's text, Sec. IV (tolerances of tests/test_published.py)
    assert ours.phase_margin_deg == pytest.approx(37.0, abs=1.5)
    assert ours.gain_margin_db == pytest.approx(5.1, abs=0.4)
    assert ours.suppression_db == pytest.approx(21.0, abs=1.5)


# ---- gamma -------------------------------------------------------------------

def test_gamma_opt_is_near_3_86_and_agrees_with_slycot(design, spec):
    from slycot import sb10ad

    assert design.gamma == 4.39
    assert design.central.closed_loop_norm < design.gamma
    assert design.gamma_opt == pytest.approx(3.86, abs=0.005)
    p = synth.generalized_plant(spec)
    g_slycot = sb10ad(9, 4, 4, 1, 1, 1e6, p.a, p.b, p.c, p.d, job=3)[0]
    assert design.gamma_opt == pytest.approx(g_slycot, rel=1e-4)


def test_gamma_below_optimum_is_refused(design, spec):
    p = synth.generalized_plant(spec)
    # the trap: sb10fd returns a controller at 3.8 without complaint, and it destabilizes
    k, why = synth.try_gamma(p, 3.8)
    assert k is None and "destabilizing" in why
    msg = r"gamma 3.8 is below the optimum gamma_opt = 3\.8599"
    with pytest.raises(synth.GammaError, match=msg):
        synth.central_controller(p, 3.8, design.gamma_opt)
    with pytest.raises(synth.GammaError, match="below the optimum"):
        synth.synthesize(spec, 3.0)
    assert synth.try_gamma(p, design.gamma_opt * (1 - 1e-4))[0] is None
    assert synth.try_gamma(p, design.gamma_opt * (1 + 1e-4))[0] is not None


def test_near_optimal_controller_still_factors(spec):
    """Close to gamma_opt the roll-off pair splits into two real poles (zeta > 1)."""
    d = synth.synthesize(spec, optimal=True)
    assert d.gamma == pytest.approx(d.gamma_opt * (1 + synth.OPT_MARGIN))
    assert d.form.controller.values()["rolloff.zeta"] > 1.0
    assert analyze(Loop.of(d.form.controller), simulate=False).stable


# ---- spec validation -----------------------------------------------------------

@pytest.mark.parametrize("old,new,key,expected", [
    ("gamma = 4.39", "gamma = \"4.39\"", "synthesis.gamma", "positive number"),
    ("w_alpha = 0.3", "w_alpha = -0.3", "weights.w_alpha", "positive number"),
    ("w_alpha = 0.3", "w_alfa = 0.3", "weights.w_alfa", "did you mean 'w_alpha'"),
    ("w_dhat = [0.05, 3.10, 0.002]", "w_dhat = [0.05, 3.10]", "weights.w_dhat", "list of 3"),
    ("zeta_pole = 0.004", "", "uncertainty_weight.zeta_pole", "positive number"),
    ("name = \"hinf-synthesis\"", "name = \"x\"\ngamma = 4", "gamma", "one of"),
    ("artificial_damping = 1e-4", "artificial_damping = true", "synthesis.artificial_damping",
     "positive number below 1"),
    ("artificial_damping = 1e-4", "artificial_damping = 2.0", "synthesis.artificial_damping",
     "positive number below 1"),
    ("gamma = 4.39", "gamma = = 4.39", "(file)", "not valid TOML"),
])
def test_bad_spec_is_one_line_value_error(tmp_path, spec, old, new, key, expected):
    assert old in spec.text
    path = tmp_path / "bad.toml"
    path.write_text(spec.text.replace(old, new))
    with pytest.raises(ValueError) as e:
        synthspec.load_synth_spec(path)
    msg = str(e.value)
    assert (msg.startswith(f"{path}: {key}: ") and ("(expected" in msg or "did you mean" in msg)
            and expected in msg)
    assert "\n" not in msg


def test_spec_reads_the_paper_weights(spec):
    assert spec.gamma == 4.39
    assert spec.w_dhat == (0.05, 3.10, 0.002)
    assert spec.w_state == (0.3, 2.0, 1.8, 0.5, 20.0)
    assert (spec.w_gain, spec.w_zero_rad_s, spec.w_f_pole_hz, spec.w_zeta_pole) == (
        0.532, 30.0, 13.8, 0.004)
    assert spec.f_dist_hz == (0.12, 0.66)


def test_printed_table_is_the_published_design():
    """PAPER_EQ14_16 and designs.hinf() hold the same numbers."""
    values = published("hinf").values()
    for key, printed, unit, _ in synth.PAPER_EQ14_16:
        scale = TWO_PI if unit == "rad/s" else 1.0
        assert values[key] * scale == pytest.approx(float(printed), rel=1e-12)


# ---- run_cli -------------------------------------------------------------------

def test_run_cli_writes_the_design(tmp_path, spec, design, capsys):
    out = tmp_path / "hinf"
    assert synth_show.run_cli("hinf", out, figures=False) == 0
    d, k = read_design(out / "design.json")
    assert d["spec"] == {"name": "hinf-synthesis", "sha256": text_hash(spec.text)}
    assert d["gamma"] == 4.39 and d["gamma_opt"] == pytest.approx(design.gamma_opt)
    assert d["parameters"]["pid.kp"] == pytest.approx(5.945, rel=2e-3)
    assert d["metrics"]["stable"] is True
    s = 1j * np.array([0.1, 1.0, 10.0])
    np.testing.assert_allclose(k.response(s), design.form.controller.response(s), rtol=1e-12)
    report = (out / "report.md").read_text()
    assert "eqs. (14)-(16)" in report and "H-inf published" in report
    # a refused gamma leaves the folder as it was; a bad spec is exit status 2
    before = (out / "design.json").read_text()
    assert synth_show.run_cli("hinf", out, gamma=3.5, figures=False) == 1
    assert "below the optimum" in capsys.readouterr().err
    assert (out / "design.json").read_text() == before
    bad = tmp_path / "bad.toml"
    bad.write_text(spec.text.replace("gamma = 4.39", "gamma = 0"))
    assert synth_show.run_cli(str(bad), tmp_path / "x", figures=False) == 2
    assert capsys.readouterr().err.startswith(f"{bad}: synthesis.gamma: ")
    assert json.loads(before)["controller"]["zpk"]["gain"] > 0

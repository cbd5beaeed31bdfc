"""Spec loading: the shipped specs load; every kind of bad input is one line, exit 2."""

import subprocess
import sys
from pathlib import Path

import pytest

from hsttune.spec.specfile import SpecError, load_spec, parse_spec

ROOT = Path(__file__).resolve().parents[1]
CLASSICAL = (ROOT / "specs" / "classical.toml").read_text()


@pytest.mark.parametrize("name", ["classical", "hinf"])
def test_shipped_specs_load(name):
    spec = load_spec(ROOT / "specs" / f"{name}.toml")
    assert spec.name == name
    assert spec.delay == "paper"
    fixed = {p.name: p.init for p in spec.params if not p.free}
    assert fixed == {"dipole1.f_pole_hz": 0.12, "dipole2.f_pole_hz": 0.66}
    kinds = {r.kind for r in spec.requirements}
    assert {"margins", "rolloff", "attenuation", "bandwidth", "low_frequency_gain",
            "torque"} <= kinds
    hard = {r.name for r in spec.requirements if r.hard}
    assert hard == {"margins", "rolloff", "attenuation", "bandwidth", "integral", "torque"}


@pytest.mark.parametrize("name", ["classical", "hinf"])
def test_spec_starts_at_the_published_design(name):
    import numpy as np

    from hsttune.model.designs import published

    spec = load_spec(ROOT / "specs" / f"{name}.toml")
    f = np.geomspace(0.01, 19, 50)
    # the published H-inf dipole poles are printed as 0.754 and 4.147 rad/s,
    # 2e-5 off the disturbance frequencies the spec fixes them at exactly
    f = f[(np.abs(f / 0.12 - 1) > 0.03) & (np.abs(f / 0.66 - 1) > 0.03)]
    s = 2j * np.pi * f
    assert np.allclose(spec.controller().response(s), published(name).response(s), rtol=1e-3)


CASES = [
    # (old text, new text, expected fragment of the message)
    ('type = "margins"', 'type = "margins"\npm_dg = 3',
     "requirements.margins.pm_dg: unknown key (did you mean 'pm_deg'?)"),
    ("gm_db = 5.0", 'gm_db = "five"', "requirements.margins.gm_db: is 'five' (expected a number)"),
    ("pm_deg = 20.0", "pm_deg = 95.0",
     "requirements.margins.pm_deg: is 95.0 (expected <= 89.999: a phase margin"),
    ("band_hz = [10.0, 16.0]", "band_hz = [16.0, 10.0]",
     "requirements.rolloff.band_hz: [16, 10] is empty or reversed"),
    ("f_hz = [0.12, 0.66]", "f_hz = [0.12, 25.0]",
     "requirements.attenuation.f_hz: 25 Hz is at or above the 20 Hz Nyquist"),
    ("f_hz = [0.12, 0.66]", "f_hz = [0.12, -0.66]",
     "requirements.attenuation.f_hz: is -0.66 (expected a positive number)"),
    ("params.kp = { init = 7.72, lower = 1.0, upper = 60.0 }",
     "params.kp = { init = 7.72, lower = 70.0, upper = 60.0 }",
     "blocks[0].params.kp.lower: 70 is above upper 60"),
    ("params.kp = { init = 7.72, lower = 1.0, upper = 60.0 }",
     "params.kp = { init = 99.0, lower = 1.0, upper = 60.0 }",
     "blocks[0].params.kp.init: 99 is outside [1, 60]"),
    ("params.f_zero_hz = { init = 13.84648, lower = 8.0, upper = 19.0 }",
     "params.f_zero_hz = { init = 13.84648, lower = 8.0, upper = 21.0 }",
     "blocks[3].params.f_zero_hz: frequency 21 Hz is at or above"),
    ('kind = "so2"', 'kind = "notch"', "blocks[3].kind: is 'notch' (expected one of"),
    # fixed values that overflowed inside the loop (a ZeroDivisionError and a LinAlgError
    # traceback, exit 1): refused as input
    ("params.f_pole_hz = 0.12 ", "params.f_pole_hz = 1e-200 ",
     "blocks[1].params.f_pole_hz: frequency 1e-200 Hz is below 1e-06 Hz"),
    ("params.zeta_zero = { init = 0.364, lower = 0.005, upper = 1.5 }",
     "params.zeta_zero = -1e308", "blocks[1].params.zeta_zero: -1e+308 is beyond +-1e+06"),
    ("params.kp = { init = 7.72, lower = 1.0, upper = 60.0 }", "params.kp = 1e-300",
     "blocks[0].params.kp: 1e-300 is below 1e-12 in size (expected 0 or"),
    ("params.kp = { init = 7.72, lower = 1.0, upper = 60.0 }", "params.kp = 1e308",
     "blocks[0].params.kp: 1e+308 is beyond +-1e+06"),
    ("f_hz = 0.01", "f_hz = 1e-320", "requirements.integral.f_hz: is 1e-320 (expected"),
    ("n_log = 200", "n_log = 2.5", "grid.n_log: is 2.5 (expected an integer)"),
    ("starts = 6", "startz = 6", "solver.startz: unknown key (did you mean 'starts'?)"),
    ("starts = 6", "starts = 6\nstabilize = 1", "solver.stabilize: is 1 (expected true or false)"),
    ('delay = "paper"', 'delay = "pade"',
     "plant.delay: is 'pade' (expected one of paper, exact, eq45)"),
    ("min_db = 60.0", "min_db = inf",
     "requirements.integral.min_db: is inf (expected a finite number)"),
    ("[objective]", "[objectiv]", "objectiv: unknown key (did you mean 'objective'?)"),
    ("tol_hz = 0.05", "tol_hz = 2.0", "requirements.bandwidth.tol_hz: is not below target_hz"),
]


@pytest.mark.parametrize("old,new,msg", CASES)
def test_bad_spec_is_one_line_naming_file_and_key(old, new, msg):
    assert old in CLASSICAL
    with pytest.raises(SpecError) as e:
        parse_spec(CLASSICAL.replace(old, new, 1), "specs/bad.toml")
    text = str(e.value)
    assert "\n" not in text
    assert text.startswith("specs/bad.toml: ")
    assert msg in text


def test_not_toml_missing_file_and_binary(tmp_path):
    bad = tmp_path / "x.toml"
    bad.write_text("name = [unclosed")
    with pytest.raises(SpecError, match=r"x.toml: \(file\): not valid TOML"):
        load_spec(bad)
    with pytest.raises(SpecError, match=r"nope.toml: \(file\): not found"):
        load_spec(tmp_path / "nope.toml")
    bad.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(SpecError, match=r"\(file\): not UTF-8"):
        load_spec(bad)


def test_cli_bad_spec_exits_2_with_one_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(CLASSICAL.replace("gm_db = 5.0", "gm_db = -5.0"))
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-m", "hsttune", "tune", str(bad), "--out", str(out)],
                       capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert lines == [f"{bad}: requirements.margins.gm_db: is -5.0 (expected a positive number)"]
    assert not out.exists()


def test_design_hash_ignores_comments_and_pareto_but_not_requirements():
    """design.json records the sha256 of the spec without [pareto]: a comment or
    a sweep edit keeps a committed design current, a requirement edit does not."""
    text = Path("specs/classical.toml").read_text()
    base = parse_spec(text, "c.toml")
    commented = parse_spec("# a new comment\n" + text, "c.toml")
    swept = parse_spec(text.replace("points = 17", "points = 9"), "c.toml")
    tighter = parse_spec(text.replace("pm_deg = 20.0", "pm_deg = 25.0"), "c.toml")
    assert base.design_sha256 == commented.design_sha256 == swept.design_sha256
    assert swept.sha256 != base.sha256  # the fronts' hash does see the sweep
    assert tighter.design_sha256 != base.design_sha256


@pytest.mark.parametrize("old,new,key", [
    ("pm_deg = 20.0", "pm_deg = 1e-300", "requirements.margins.pm_deg"),
    ("gm_db = 5.0", "gm_db = 1e-300", "requirements.margins.gm_db"),
    ("f_max_hz = 100.0", "f_max_hz = 1e20", "grid.f_max_hz"),
    ("f_min_hz = 0.001", "f_min_hz = 1e-100", "grid.f_min_hz"),
    ("min_db = 6.0", "min_db = -1e308", "requirements.rolloff.min_db"),
    ("weight = 10.0", "weight = 1e308", "requirements.bandwidth_goal.weight"),
    ("n_log = 200", "n_log = 20000", "grid.n_log"),
])
def test_values_that_make_the_nlp_meaningless_are_refused_with_a_reason(old, new, key):
    """Issue 15's hostile values: each one line naming the key, the bound and why."""
    text = (ROOT / "specs" / "classical.toml").read_text()
    assert old in text
    with pytest.raises(SpecError) as e:
        parse_spec(text.replace(old, new, 1), "c.toml")
    msg = str(e.value)
    assert msg.startswith(f"c.toml: {key}: ") and "(expected" in msg and ": " in msg.split(
        "(expected", 1)[1] and "\n" not in msg


def test_a_transient_row_without_dipole_poles_at_the_sines_is_flagged():
    """Parseval's int theta^2 dt is finite only when K has poles at every sine of the
    input (eq. (9)'s 0.12 and 0.66 Hz): the shipped classical spec has both and no
    warning; with the first dipole's pole moved to 0.13 Hz its transient goal is
    flagged, naming the 0.12 Hz sine."""
    text = (ROOT / "specs" / "classical.toml").read_text()
    assert not any("int e^2" in w for w in parse_spec(text, "classical.toml").warnings)
    moved = text.replace("params.f_pole_hz = 0.12 ", "params.f_pole_hz = 0.13 ", 1)
    assert moved != text
    ws = [w for w in parse_spec(moved, "moved.toml").warnings if "int e^2" in w]
    assert ws == ["requirements.transient_goal: no fixed dipole pole at 0.12 Hz: the "
                  "steady-state error there never decays, so int e^2 dt is infinite and this "
                  "requirement cannot be met"]


def test_a_free_dipole_pole_bounded_on_a_band_edge_is_refused():
    """A dipole pole is on the j w axis: free, with its bound on the attenuation band's
    edge 0.66 (1 + 0.02) Hz (a grid point of every NLP), it makes the rows there
    infinite when it reaches the bound (seen as NaN in a robust tune): refused, one line
    naming the parameter; strictly inside the band it loads."""
    text = (ROOT / "specs" / "classical.toml").read_text()
    old = "params.f_pole_hz = 0.66 "
    assert old in text
    edge = text.replace(old, "params.f_pole_hz = { init = 0.66, lower = 0.65, upper = 0.6732 } ", 1)
    with pytest.raises(SpecError, match=r"blocks\.dipole2\.f_pole_hz: its upper bound 0\.6732 Hz"):
        parse_spec(edge, "edge.toml")
    inside = text.replace(old, "params.f_pole_hz = { init = 0.66, lower = 0.65, upper = 0.67 } ", 1)
    assert parse_spec(inside, "inside.toml").blocks


def test_off_the_hst_the_bounds_take_the_plants_units():
    """Off the HST `max_u` (torque) and `max_y2_s` (transient) are the bounds in the
    plant's units: the same requirement as `max_nm` / `max_arcsec2_s`; both at once, or
    the aliases on the HST, are refused in one line naming the key."""
    base = (ROOT / "specs" / "sp-inverse-response.toml").read_text() + (
        '\n[scenario]\nkind = "step"\ninput = "disturbance"\namplitude = 1.0\n'
        'duration_s = 100.0\n\n[requirements.effort]\ntype = "torque"\n@U\n\n'
        '[requirements.energy]\ntype = "transient"\n@Y\n')

    def spec(u, y, name):
        return parse_spec(base.replace("@U", u).replace("@Y", y), name)

    new = spec("max_u = 2.0", "max_y2_s = 5.0", "new.toml")
    old = spec("max_nm = 2.0", "max_arcsec2_s = 5.0", "old.toml")
    assert new.requirements == old.requirements
    from hsttune.spec.sweeps import parse_pareto  # a sweep may name the bound the same way

    swept = parse_spec(base.replace("@U", "max_u = 2.0").replace("@Y", "max_y2_s = 5.0") + (
        '\n[pareto.sweeps.effort]\nbound = "effort.max_u"\nvalues = [1.0, 2.0]\n'
        'x = { metric = "peak_torque_nm", better = "lower" }\n'
        'y = { metric = "ms_db", better = "lower" }\n'), "swept.toml")
    sw = parse_pareto(swept).sweeps[0]
    assert (sw.requirement, sw.field) == ("effort", "max_nm")
    with pytest.raises(SpecError, match=r"requirements\.effort\.max_u: and max_nm are the same"):
        spec("max_u = 2.0\nmax_nm = 2.0", "max_y2_s = 5.0", "b.toml")
    with pytest.raises(SpecError,
                       match=r"requirements\.effort\.max_u: is -1\.0 \(expected a positive"):
        spec("max_u = -1.0", "max_y2_s = 5.0", "c.toml")
    hst = (ROOT / "specs" / "classical.toml").read_text().replace(
        "max_nm = 2.5", "max_u = 2.5", 1)
    assert hst != (ROOT / "specs" / "classical.toml").read_text()
    with pytest.raises(SpecError, match=r"requirements\.torque\.max_u: unknown key"):
        parse_spec(hst, "hst.toml")

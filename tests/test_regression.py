"""CI regression: the committed results still hold under the independent analysis.

No casadi here: the designs are rebuilt from their ``controller.zpk`` and
judged by ``hsttune.judge.validate`` (dense grid, closed-loop poles, eq. (9)).
"""

import json
from pathlib import Path

import pytest

from hsttune.model.designio import read_design
from hsttune.model.loop import Loop
from hsttune.spec.specfile import load_spec
from hsttune.judge.validate import validate

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name", ["classical", "hinf"])
def test_committed_design_meets_its_spec(name):
    spec = load_spec(ROOT / "specs" / f"{name}.toml")
    d, controller = read_design(ROOT / "results" / name / "design.json")
    assert d["spec"]["sha256"] == spec.design_sha256, (
        f"results/{name} was tuned from another version of specs/{name}.toml: "
        f"run `make tune SPEC={name}` and commit")
    assert d["success"]
    val = validate(spec, controller)
    assert val.stable and val.ok
    hard = {r.name for r in spec.requirements if r.hard}
    for v in val.verdicts:
        assert v.met or v.name not in hard, f"{v.name}: {v.detail}"
        assert v.met == d["requirements"][v.name]["met"], v.name


def test_committed_classical_beats_the_published_on_every_axis():
    """The README's claim: PM, GM larger, Ms smaller, suppression, peak error and
    settling no worse than eqs. (7)-(8), at 1.5 +- 0.05 Hz."""
    from hsttune.judge.analysis import analyze
    from hsttune.model.designs import published
    from hsttune.show.tunereport import goal_table

    _, controller = read_design(ROOT / "results" / "classical" / "design.json")
    ref = Loop.of(published("original"))
    ours = analyze(Loop.of(controller), ref)
    table, ok = goal_table(ours, analyze(Loop.of(published("classical")), ref))
    assert ok, table


@pytest.mark.parametrize("name", ["classical", "hinf"])
def test_committed_metrics_match_a_fresh_analysis(name):
    """design.json's metrics are what the analysis gives for its zpk today."""
    from hsttune.judge.analysis import analyze
    from hsttune.model.designs import published

    d, controller = read_design(ROOT / "results" / name / "design.json")
    m = analyze(Loop.of(controller, d["delay_model"]), Loop.of(published("original")))
    old = d["metrics"]
    assert m.phase_margin_deg == pytest.approx(old["phase_margin_deg"], abs=0.01)
    assert m.gain_margin_db == pytest.approx(old["gain_margin_db"], abs=0.01)
    assert m.bandwidth_hz == pytest.approx(old["bandwidth_hz"], rel=1e-4)
    assert m.suppression_db == pytest.approx(old["suppression_db"], abs=0.01)
    assert m.ms_db == pytest.approx(old["ms_db"], abs=0.01)
    assert m.peak_pointing_arcsec == pytest.approx(old["peak_pointing_arcsec"], rel=1e-3)
    assert m.peak_torque_nm == pytest.approx(old["peak_torque_nm"], rel=1e-3)


def test_design_json_zpk_matches_its_parameters():
    """controller.zpk and the named parameters describe the same K(s)."""
    import numpy as np

    spec = load_spec(ROOT / "specs" / "classical.toml")
    d, from_zpk = read_design(ROOT / "results" / "classical" / "design.json")
    from_params = spec.controller(d["parameters"])
    s = 2j * np.pi * np.geomspace(0.01, 19, 100)
    assert np.allclose(from_zpk.response(s), from_params.response(s), rtol=1e-8)


def test_published_metrics_are_current():
    """results/published/metrics.json is what `make analyze` gives today."""
    from hsttune.judge.analysis import published_metrics

    old = json.loads((ROOT / "results" / "published" / "metrics.json").read_text())
    for name, m in published_metrics().items():
        for key in ("bandwidth_hz", "phase_margin_deg", "gain_margin_db", "suppression_db"):
            assert getattr(m, key) == pytest.approx(old[name][key], abs=1e-3), (name, key)
        assert m.stable == old[name]["stable"]


@pytest.mark.parametrize("name", ["classical", "hinf"])
def test_committed_design_meets_its_spec_as_flown(name):
    """The stored 40 Hz coefficients (``controller.discrete``, float32 as stored) in
    the exact sampled-data loop: stable, every hard requirement met."""
    from hsttune.judge.flown import flown_check
    from hsttune.model.discrete import Realization

    spec = load_spec(ROOT / "specs" / f"{name}.toml")
    d = json.loads((ROOT / "results" / name / "design.json").read_text())
    real = Realization.from_json(d["controller"]["discrete"])
    assert real.implementation.word == "float32" and real.sample_s == 0.025
    fc = flown_check(spec, real)
    assert fc.metrics.stable and fc.ok, [v.detail for v in fc.failing()]
    for v in fc.verdicts:
        assert v.met == d["flown"]["requirements"][v.name]["met"], v.name

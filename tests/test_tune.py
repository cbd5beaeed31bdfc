"""Fresh tunes of the shipped specs (solver tests: marked slow, still run in CI)."""

from pathlib import Path

import numpy as np
import pytest

import hsttune
from hsttune.analysis import analyze
from hsttune.designs import published
from hsttune.loop import Loop

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def results():
    return {name: hsttune.tune(hsttune.load_spec(ROOT / "specs" / f"{name}.toml"), seed=0)
            for name in ("classical", "hinf")}


@pytest.mark.slow
@pytest.mark.parametrize("name", ["classical", "hinf"])
def test_fresh_tune_is_validated(results, name):
    r = results[name]
    assert r.success
    assert r.validation.stable and r.validation.ok
    hard = {q.name for q in r.spec.requirements if q.hard}
    assert all(v.met for v in r.verdicts if v.name in hard)
    assert r.stats["starts_validated"] >= 1


@pytest.mark.slow
@pytest.mark.parametrize("name", ["classical", "hinf"])
def test_start_from_the_stated_initial_values_is_validated(results, name):
    assert results[name].starts[0].validated


@pytest.mark.slow
def test_tuned_classical_is_more_robust_than_the_published(results):
    """The objective (Ms) improves on the paper's classical design, judged independently."""
    m = analyze(Loop.of(published("classical")), Loop.of(published("original")))
    assert results["classical"].metrics.ms_db < m.ms_db - 1.0


@pytest.mark.slow
def test_structured_hinf_beats_the_published_wt(results):
    """||W T||_inf of eq. (B14): the structured design improves on eqs. (14)-(16)."""
    m = analyze(Loop.of(published("hinf")), Loop.of(published("original")))
    assert results["hinf"].metrics.wt_hinf < m.wt_hinf


@pytest.mark.slow
def test_result_parameters_respect_bounds_and_fixed_poles(results):
    for r in results.values():
        for p in r.spec.params:
            v = r.values[p.name]
            assert p.lower <= v <= p.upper
            if not p.free:
                assert v == p.init
        assert np.isclose(r.values["dipole1.f_pole_hz"], 0.12)

"""Points a sweep cannot meet: the early-stopped fallback and the values beyond it.

The rules (hsttune/solve/sweeps.py): a warm start that Ipopt finds infeasible short
of a requirement runs the fallback's first ``PROOF_STARTS`` starts alone; if they
end infeasible short of the same requirement the point is dropped, named, and the
other starts are not run; of a tightening bound the values beyond it are skipped.
The stubbed tests check the rules' known answers; the slow one checks, on the
rolloff sweep's 30 dB point, that the early stop reaches the full fallback's verdict.
"""

import dataclasses
import json
from pathlib import Path
from types import SimpleNamespace

import pytest

from hsttune.judge.front import Solve
from hsttune.solve import sweeps
from hsttune.spec.specfile import load_spec
from hsttune.spec.sweeps import parse_pareto, point_spec

ROOT = Path(__file__).resolve().parents[1]
SPEC = ROOT / "specs" / "classical.toml"
INF = sweeps.INFEASIBLE


def _verdict(name: str, slack: float) -> SimpleNamespace:
    return SimpleNamespace(name=name, slack=slack, met=slack >= 0, detail=f"{name} {slack:g}")


def _result(status: list[str], slacks: dict[str, float], success: bool = False):
    """A TuneResult as the sweep reads one."""
    return SimpleNamespace(success=success, stats={"status": status},
                           best_slack={k: _verdict(k, v) for k, v in slacks.items()},
                           values={"x": 1.0}, warm=None,
                           validation=SimpleNamespace(objective_db=3.0))


def test_infeasible_short_known_answers():
    short = sweeps.infeasible_short
    assert short(_result([INF, INF], {"margins": -0.03, "rolloff": 0.2})) == {"margins"}
    assert short(_result([INF], {"margins": -0.1, "bandwidth": -0.02})) == {"margins",
                                                                            "bandwidth"}
    # one start converged (or faulted): not a certificate from every start
    assert short(_result([INF, "Solve_Succeeded"], {"margins": -0.03})) == set()
    assert short(_result([INF, "fault"], {"margins": -0.03})) == set()
    assert short(_result([], {})) == set()
    assert short(_result([INF], {"margins": 0.1}, success=True)) == set()


@pytest.fixture
def stub_tune(monkeypatch):
    """Replace the sweep's tune by a script: results by (warm?, starts)."""
    calls, script = [], {}

    def fake(pspec, starts=1, init=None, warm=None):
        key = ("warm" if init is not None else "cold", starts)
        calls.append(key)
        return script[key]

    monkeypatch.setattr(sweeps, "_tune", fake)
    return calls, script


def test_fallback_stops_when_proven_infeasible(stub_tune):
    calls, script = stub_tune
    script[("warm", 1)] = _result([INF], {"margins": -0.13, "bandwidth": -0.03})
    script[("cold", sweeps.PROOF_STARTS)] = _result([INF] * sweeps.PROOF_STARTS,
                                                     {"margins": -0.03, "bandwidth": 0.1})
    s = sweeps.solve_point(None, 30.0, {"x": 1.0}, 6)
    assert calls == [("warm", 1), ("cold", sweeps.PROOF_STARTS)]  # 6 - 2 starts not run
    assert not s.ok and s.how == "fallback"
    assert s.failure.startswith("margins: margins -0.03") and sweeps.PROVEN in s.failure


@pytest.mark.parametrize("probe", [
    _result([INF, INF], {"bandwidth": -0.01, "margins": 0.2}),  # another requirement short
    _result([INF, "Solve_Succeeded"], {"margins": -0.03}),  # one start not infeasible
    _result([INF, "Solve_Succeeded"], {"margins": 0.1}, success=True),  # a start validated
])
def test_fallback_runs_in_full_unless_proven(stub_tune, probe):
    calls, script = stub_tune
    full = _result(["Solve_Succeeded"] * 6, {"margins": 0.1}, success=True)
    script[("warm", 1)] = _result([INF], {"margins": -0.13})
    script[("cold", sweeps.PROOF_STARTS)] = probe
    script[("cold", 6)] = full
    s = sweeps.solve_point(None, 30.0, {"x": 1.0}, 6)
    assert calls == [("warm", 1), ("cold", sweeps.PROOF_STARTS), ("cold", 6)]
    assert s.result is full and s.how == "fallback"  # the full multi-start's own result


def test_warm_start_not_infeasible_gets_the_full_fallback(stub_tune):
    calls, script = stub_tune
    script[("warm", 1)] = _result(["Maximum_Iterations_Exceeded"], {"margins": -0.13})
    script[("cold", 6)] = _result([INF] * 6, {"margins": -0.03})
    s = sweeps.solve_point(None, 30.0, {"x": 1.0}, 6)
    assert calls == [("warm", 1), ("cold", 6)]
    assert s.failure == "margins: margins -0.03" and sweeps.PROVEN not in s.failure


def test_values_beyond_a_proven_infeasible_one_are_skipped(monkeypatch):
    spec = load_spec(SPEC)
    sw = next(s for s in parse_pareto(spec).sweeps if s.name == "rolloff")
    sw = dataclasses.replace(sw, values=(6.0, 18.0, 30.0, 31.5, 33.0))
    solved = []

    def fake_point(pspec, value, init, fallback_starts, report=None, starts=1, warm=None):
        solved.append(value)
        if value >= 30:
            return Solve(value, None, "fallback", 1.0, [],
                         f"margins: GM 4.97 dB ({sweeps.PROVEN}: ...)")
        return Solve(value, _result(["Solve_Succeeded"], {}, success=True), "warm", 0.1)

    monkeypatch.setattr(sweeps, "solve_point", fake_point)
    out = sweeps.solve_sweep(spec, sw, 6, {})
    assert solved == [6.0, 18.0, 30.0]
    assert [s.how for s in out] == ["warm", "warm", "fallback", "skipped", "skipped"]
    for s in out[3:]:
        assert not s.ok and s.failure.startswith("margins: not solved, tighter than 30")
    # a window bound (bandwidth.target_hz) has no such order: every value is solved
    bw = next(s for s in parse_pareto(spec).sweeps if s.name == "bandwidth")
    bw = dataclasses.replace(bw, values=(1.5, 1.9, 2.0))
    solved.clear()
    monkeypatch.setattr(sweeps, "solve_point", lambda pspec, value, *a, **k: (
        solved.append(value) or Solve(value, None, "fallback", 1.0, [],
                                      f"margins: x ({sweeps.PROVEN})")))
    sweeps.solve_sweep(spec, bw, 6, {})
    assert solved == [1.5, 1.9, 2.0]


@pytest.mark.slow
def test_early_stop_reaches_the_full_fallbacks_verdict_at_30_db():
    """The rolloff sweep's 30 dB point from the committed 28.5 dB design: the early-
    stopped fallback drops it naming margins, as the full multi-start (3 starts here,
    of which the probe's 2 are the first) does; neither validates a design."""
    spec = load_spec(SPEC)
    sw = next(s for s in parse_pareto(spec).sweeps if s.name == "rolloff")
    d = json.loads((ROOT / "results/classical/pareto/rolloff.json").read_text())
    p28 = next(p for p in d["points"] + d["dominated"] if p["pareto"]["value"] == 28.5)
    init = {k: float(v) for k, v in p28["parameters"].items()}
    pspec = point_spec(spec, sw, 30.0)
    early = sweeps.solve_point(pspec, 30.0, init, 3)
    full = sweeps._tune(pspec, starts=3)
    assert not early.ok and not full.success
    assert early.failure.startswith("margins:") and sweeps.PROVEN in early.failure
    assert "1 not run" in early.attempts[-1]
    assert sweeps._worst(full).startswith("margins:")  # the same requirement named
    # every start short of the margins, by little (measured: GM 4.97 dB, slack -0.032)
    assert -0.2 < full.best_slack["margins"].slack < 0

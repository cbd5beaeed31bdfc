"""Points a sweep cannot meet: the early-stopped fallback and the values beyond it.

The rules (hsttune/solve/sweeps.py): a warm start that Ipopt finds infeasible short
of a requirement runs the fallback's first ``PROOF_STARTS`` starts alone; if they
end infeasible short of the same requirement the point is dropped, named, and the
other starts are not run; of a tightening bound the values beyond it are skipped.
The stubbed tests check the rules' known answers; the slow one checks, on the
rolloff sweep's 30 dB point, that the early stop reaches the full fallback's verdict.
Between 28.5 and 30 dB, where the NLP has no feasible point but the judge's requirements
have, the least relaxation's candidate finds the design (the last tests).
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
    return SimpleNamespace(success=success, stats={"status": status}, starts=(),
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
    # a sweep point's least-relaxation candidate: its NLP had no feasible point either
    assert short(_result(["Least_Relaxation"], {"margins": -0.03})) == {"margins"}


def test_a_failure_names_the_requirement_missed_as_flown():
    """A failed tune whose best design met every requirement continuous but not as
    flown: its worst flown verdict is named, said to be as flown; the continuous
    shortfall is named when there is one; 'not validated' only without either."""
    flown_margins = _verdict("margins", -0.11)
    flown = SimpleNamespace(ok=False, failing=lambda: [_verdict("rolloff", -0.02),
                                                        flown_margins])
    r = _result([INF], {"margins": 0.03, "rolloff": 0.02})
    assert sweeps._worst(r) == "not validated"
    r.flown = flown
    assert sweeps._worst(r) == "margins: margins -0.11 (as flown)"
    r = _result([INF], {"margins": -0.03, "rolloff": 0.02})
    r.flown = flown
    assert sweeps._worst(r) == "margins: margins -0.03"  # continuous first


@pytest.fixture
def stub_tune(monkeypatch):
    """Replace the sweep's tune by a script: results by (warm?, starts)."""
    calls, script = [], {}

    def fake(pspec, starts=1, init=None, warm=None, bound=None, branches=()):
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

    def fake_point(pspec, value, init, fallback_starts, *a):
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


def _rolloff_point_from_28_5(value: float) -> tuple:
    """The rolloff sweep's point spec at ``value`` and the committed 28.5 dB design's
    values."""
    spec = load_spec(SPEC)
    sw = next(s for s in parse_pareto(spec).sweeps if s.name == "rolloff")
    d = json.loads((ROOT / "results/classical/pareto/rolloff.json").read_text())
    p28 = next(p for p in d["points"] + d["dominated"] if p["pareto"]["value"] == 28.5)
    return point_spec(spec, sw, value), {k: float(v) for k, v in p28["parameters"].items()}


def _rolloff_30_from_28_5() -> tuple:
    """The rolloff sweep's 30 dB point spec and the committed 28.5 dB design's values."""
    return _rolloff_point_from_28_5(30.0)


@pytest.mark.slow
def test_early_stop_reaches_the_full_fallbacks_verdict_at_30_db():
    """The rolloff sweep's 30 dB point from the committed 28.5 dB design: the early-
    stopped fallback drops it naming margins, as the full multi-start (3 starts here,
    of which the probe's 2 are the first) does; neither validates a design."""
    pspec, init = _rolloff_30_from_28_5()
    early = sweeps.solve_point(pspec, 30.0, init, 3)
    full = sweeps._tune(pspec, starts=3)
    assert not early.ok and not full.success
    assert early.failure.startswith("margins:") and sweeps.PROVEN in early.failure
    assert "1 not run" in early.attempts[-1]
    assert sweeps._worst(full).startswith("margins:")  # the same requirement named
    # every start short of the margins, by little.  Where Ipopt's infeasible endpoints
    # lie moves with rounding: the best slack measured -0.032 (GM 4.97 dB) at 1995d5e,
    # -0.16 at 4f4c5ce and -0.24 (GM 4.76 dB) once K(s) was built once for the
    # refinement slots (the derivatives sum in another order); the least relaxation
    # of the roll-off bound itself is 1.15-1.2 dB (README).  Since each start corrects
    # only its own sampled-data defect (Problem.new_start), start 2's design meets the
    # margins continuous (8.86 dB) and misses them as flown: GM 4.89 dB
    short = (full.best_slack["margins"] if not full.best_slack["margins"].met else
             next(v for v in full.flown.failing() if v.name == "margins"))
    assert -0.5 < short.slack < 0


def _relaxation(need: float, values: dict | None = None, ok: bool = True):
    return SimpleNamespace(ok=ok, proven=ok and need > sweeps.FEAS_TOL,
                           by_req={"rolloff": need}, values=values or {"x": 2.0})


def _warm_short_of_rolloff(need: float):
    """A warm start whose NLP needed rolloff relaxed by ``need`` (tune's bound rule)."""
    r = _result([INF], {"margins": -0.1, "rolloff": -0.02})
    r.best_slack["rolloff"].unit = "dB"
    r.starts = (SimpleNamespace(relaxation={"rolloff": need}),)
    return r


def test_a_bound_out_of_reach_of_every_design_is_dropped_without_a_multi_start(
        stub_tune, monkeypatch):
    """The warm start's least relaxation of the swept bound is positive, and so is it
    from PROOF_STARTS other validated designs: dropped, naming the least of them, no
    cold start run."""
    calls, script = stub_tune
    script[("warm", 1)] = _warm_short_of_rolloff(1.2)
    needs = [1.15, 1.3]
    asked = []
    monkeypatch.setattr(sweeps, "least_relaxation", lambda pspec, d, names: (
        asked.append((d, names)) or _relaxation(needs.pop(0))))
    designs = ({"x": 3.0}, {"x": 4.0}, {"x": 5.0})
    s = sweeps.solve_point(None, 30.0, {"x": 1.0}, 6, bound="rolloff", designs=designs)
    assert calls == [("warm", 1)]
    assert asked == [({"x": 3.0}, ("rolloff",)), ({"x": 4.0}, ("rolloff",))]
    assert not s.ok and s.how == "relaxation" and sweeps.PROVEN in s.failure
    assert s.failure.startswith("rolloff: its bound must be relaxed by at least 1.15 dB")


def test_a_design_the_relaxation_makes_feasible_is_tuned_from(stub_tune, monkeypatch):
    """Zero relaxation from another design: the NLP is feasible there, and the point is
    tuned from the design the relaxation ended at; an unconverged relaxation, or fewer
    designs than PROOF_STARTS, leaves the decision to the multi-start rule."""
    calls, script = stub_tune
    good = _result(["Solve_Succeeded"], {"rolloff": 0.01}, success=True)
    script[("warm", 1)] = _warm_short_of_rolloff(1.2)
    tuned = []

    def fake(pspec, starts=1, init=None, warm=None, bound=None, branches=()):
        tuned.append(init)
        return good if init == {"x": 7.0} else script[("warm", 1)]

    monkeypatch.setattr(sweeps, "_tune", fake)
    monkeypatch.setattr(sweeps, "least_relaxation",
                        lambda pspec, d, names: _relaxation(0.0, {"x": 7.0}))
    s = sweeps.solve_point(None, 30.0, {"x": 1.0}, 6, bound="rolloff",
                           designs=({"x": 3.0}, {"x": 4.0}))
    assert s.ok and s.how == "relaxed" and s.result is good and tuned[-1] == {"x": 7.0}
    # not converged, or a single design: the old rule (probe starts, then the multi-start)
    full = _result(["Solve_Succeeded"] * 6, {"margins": 0.1}, success=True)
    for designs, rel in ((({"x": 3.0}, {"x": 4.0}), _relaxation(1.0, ok=False)),
                         (({"x": 3.0},), _relaxation(1.0))):
        monkeypatch.setattr(sweeps, "_tune", lambda pspec, starts=1, init=None, warm=None,
                            bound=None, branches=(): script[("warm", 1)] if init else full)
        monkeypatch.setattr(sweeps, "least_relaxation", lambda pspec, d, names: rel)
        s = sweeps.solve_point(None, 30.0, {"x": 1.0}, 6, bound="rolloff", designs=designs)
        assert s.ok and s.how == "fallback" and s.result is full


def test_least_relaxation_of_the_rolloff_bound_is_what_the_judge_measures():
    """From the committed 28.5 dB design, the least relaxation of the 30 dB roll-off
    bound alone: positive and below the 1.5 dB step (28.5 dB is met), and the design it
    ends at is judged independently to suppress 30 dB minus that relaxation (within
    0.1 dB: grids differ) while meeting every other requirement."""
    from hsttune.judge.validate import validate
    from hsttune.solve.feasibility import least_relaxation

    pspec, init = _rolloff_30_from_28_5()
    rel = least_relaxation(pspec, init, ("rolloff",))
    assert rel.ok and rel.proven and set(rel.by_req) == {"rolloff"}
    need = rel.by_req["rolloff"]
    assert 0.1 < need < 1.5
    val = validate(pspec, pspec.controller(rel.values))
    assert val.stable
    # the NLP grid's minimum over 10-16 Hz against the dense grid's: measured 0.04 dB
    assert val.metrics.suppression_db == pytest.approx(30.0 - need, abs=0.1)
    assert all(v.met for v in val.verdicts if v.name != "rolloff"), val.verdicts


def _oval_min(pspec, values) -> float:
    """The NLP's margin requirement (its Nichols-plane oval) evaluated by numpy on the
    NLP's base grid: its least slack there (negative: inside the oval)."""
    import numpy as np

    from hsttune.judge.validate import loop_of
    from hsttune.model.cplx import Cplx
    from hsttune.solve.session import Problem, ipopt_options
    from hsttune.spec.requirements import Sites

    f = Problem(pspec, ipopt_options(pspec)).get().tr.f_hz
    lv = loop_of(pspec, pspec.controller(values)).L(2j * np.pi * f)
    req = next(r for r in pspec.requirements if r.kind == "margins")
    return float(np.min(req.slack(Sites(np.arange(len(f)), Cplx(lv.real, lv.imag), {}))))


def test_the_least_relaxation_candidate_known_answers():
    """From the committed 28.5 dB design: at 28.5 dB its NLP is feasible (no candidate:
    the cold Ipopt runs); at 29 and 30 dB it is not, and the least relaxation of every
    hard requirement relaxes only the margins' oval (0.029 and 0.162: what each
    candidate's oval slack on the NLP grid lacks, evaluated by numpy).  The
    judge then finds the 29 dB candidate within the gain and phase margins (PM 33.3 deg,
    GM +5.19 / -5.71 dB; its roll-off 28.98 dB short on the dense grid, which refinement
    repairs), the 30 dB one not (GM +4.74 dB < 5)."""
    from hsttune.judge.validate import validate
    from hsttune.solve.feasibility import relaxed_candidate
    from hsttune.solve.session import (RELAXED_STATUS, Problem, guard_bias, ipopt_options,
                                       start_point)

    from hsttune.solve.feasibility import FEAS_TOL, _least

    def candidate(value, least=False):
        pspec, init = _rolloff_point_from_28_5(value)
        problem = Problem(pspec, ipopt_options(pspec))
        b = problem.get()
        p = b.tr.param_values(guard_bias(b.tr, init), {}, problem.tighten)
        x0 = start_point(b.tr, b.gfun, init, p)
        if least:  # the least relaxation itself
            hard = [k for k, q in enumerate(b.tr.nlp_reqs) if q.hard]
            return _least(problem, b, x0, p, {}, hard)
        return pspec, relaxed_candidate(problem, b, x0, p, {})

    assert candidate(28.5)[1] is None
    rel = candidate(28.5, least=True)  # None because converged at zero, not unconverged
    assert rel.ok and rel.total <= FEAS_TOL
    relaxed = []
    for value, gm_ok in ((29.0, True), (30.0, False)):
        pspec, out = candidate(value)
        assert out.status == RELAXED_STATUS and out.warm is None
        assert set(out.relaxation) == {"margins"}
        # the relaxation is what the candidate lacks on the NLP's grid, evaluated by
        # numpy (_oval_min): its least oval slack is the back-off minus the relaxation
        need = out.relaxation["margins"]
        back = next(r for r in pspec.requirements if r.kind == "margins").backoff
        assert _oval_min(pspec, out.values) == pytest.approx(back - need, abs=1e-9)
        relaxed.append(need)
        m = validate(pspec, pspec.controller(out.values)).metrics
        assert m.phase_margin_deg > 30
        assert (m.gain_margin_db >= 5 and m.lower_gain_margin_db <= -5) == gm_ok
        assert m.suppression_db == pytest.approx(value, abs=0.05)
    assert 0 < relaxed[0] < relaxed[1]  # a tighter bound needs more


@pytest.mark.slow
def test_29_db_from_the_committed_28_5_db_design_is_met_outside_the_nlps_oval():
    """The rolloff sweep's 29 dB point tuned from the committed 28.5 dB design (no warm
    primal-dual point): the SQP fails, the NLP has no feasible point, and the least
    relaxation's design, refined, is validated by the judge, continuous and as flown.
    On the NLP's grid it lies inside the margins' oval (slack -0.022, where the 28.5 dB
    design sits on its back-off, +0.010), so the NLP could not reach it; the judge finds
    it within the gain and phase margins.  Ms: measured 7.727 dB, against 7.530 dB at
    28.5 dB.  Before this candidate existed, the cold Ipopt ended infeasible and the
    bound's least relaxation (0.20 dB) dropped the point as proven infeasible."""
    from hsttune.solve.session import RELAXED_STATUS

    pspec, init = _rolloff_point_from_28_5(29.0)
    r = sweeps._tune(pspec, starts=1, init=init, bound="rolloff")
    assert r.success and r.flown.ok and r.stats["status"] == [RELAXED_STATUS]
    m = r.validation.metrics
    assert m.suppression_db >= 29.0
    assert m.phase_margin_deg >= 20 and m.gain_margin_db >= 5 and m.lower_gain_margin_db <= -5
    assert _oval_min(pspec, init) == pytest.approx(0.010, abs=5e-4)
    assert _oval_min(pspec, r.values) == pytest.approx(-0.022, abs=0.005)
    assert r.validation.objective_db == pytest.approx(7.727, abs=0.02)


def test_30_db_from_the_committed_28_5_db_design_ends_at_the_bounds_least_relaxation():
    """The rolloff sweep's 30 dB point tuned from the committed 28.5 dB design: the least-
    relaxation candidates, refined, are not validated (they need the margins' oval relaxed
    by ~0.16, GM +4.74 dB), and the roll-off bound's own least relaxation from the start
    then ends the start: measured 1.2044 dB, what the earlier path (the cold Ipopt
    infeasible, then the same relaxation) measured too."""
    from hsttune.solve.session import RELAXED_STATUS

    pspec, init = _rolloff_point_from_28_5(30.0)
    r = sweeps._tune(pspec, starts=1, init=init, bound="rolloff")
    assert not r.success and r.stats["status"] == [RELAXED_STATUS]
    assert set(r.starts[0].relaxation) == {"rolloff"}
    assert r.starts[0].relaxation["rolloff"] == pytest.approx(1.2044, abs=0.02)
    assert not r.best_slack["margins"].met

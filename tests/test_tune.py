"""Fresh tunes of the shipped specs (solver tests: marked slow, still run in CI)."""

import signal
from pathlib import Path

import numpy as np
import pytest

import hsttune
from hsttune.judge.analysis import analyze
from hsttune.model.designs import published
from hsttune.model.loop import Loop
from hsttune.spec.specfile import parse_spec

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


@pytest.mark.slow
def test_multistart_stops_when_two_starts_agree(results):
    """``[solver] agree = 2``: the run stops at the second validated start that
    reaches the best objective (within agree_tol_db), not after all starts."""
    for r in results.values():
        sv = r.spec.solver
        assert sv.agree == 2 and sv.starts == r.stats["starts_planned"] == 6
        ok = [s for s in r.starts if s.validated]
        assert r.stats["starts_tried"] == len(r.starts) < sv.starts
        best = min(s.objective_db for s in ok)
        assert sum(s.objective_db <= best + sv.agree_tol_db for s in ok) == 2
        assert r.starts[-1].validated and r.starts[-1].objective_db <= best + sv.agree_tol_db


@pytest.mark.slow
def test_warm_start_resumes_the_optimum():
    """Resuming Ipopt's primal-dual point on the same NLP returns the same
    optimum (to 1e-6 dB) in a few iterations; a cold start from the
    same parameter values needs several times as many."""
    spec = hsttune.load_spec(ROOT / "specs" / "classical.toml")
    r = hsttune.tune(spec, starts=1)
    assert r.success and r.warm is not None
    again = hsttune.tune(spec, starts=1, init=r.values, warm=r.warm)
    cold = hsttune.tune(spec, starts=1, init=r.values)
    assert again.success
    assert again.validation.objective_db == pytest.approx(r.validation.objective_db, abs=1e-6)
    assert again.stats["iterations"] <= 20  # measured 15; cold 70
    assert cold.stats["iterations"] >= 3 * again.stats["iterations"]


# The benchmark's random starts inside the bounds (results/bench.md, section 2)
BENCH_SEED = 20240613


@pytest.mark.slow
def test_continuation_from_an_unstable_start_reaches_a_measured_local_optimum():
    """The relax-and-tighten continuation from an unstable start (then refinement, as
    the tuner runs it) reaches a validated design at one of the local optima measured
    from this family of starts (4.373 dB, the multi-start's, 4.555 or 4.910 dB).

    The continuation is called itself: whether the direct solve from this start fails
    first (and so whether tune() gets to the continuation) depends on rounding-level
    details of the path, which differ between machines (this draw was lost by the
    direct solve on the machines of earlier sessions and validated on 2026-12-21's).
    How often the continuation rescues a start is a benchmark figure
    (results/bench.md, section 2), not a test."""
    from hsttune.solve import session, tuner
    from hsttune.solve.tuner import uniform_starts

    spec = hsttune.load_spec(ROOT / "specs" / "classical.toml")
    # draw 2: closed-loop unstable
    poor = uniform_starts(spec, 3, BENCH_SEED)[2]
    values = {**{p.name: p.init for p in spec.params}, **poor}
    assert not Loop.of(spec.controller(values), spec.delay).closed_loop_poles().real.max() < 0
    problem = session.Problem(spec, session.ipopt_options(spec))
    times = {"solve": 0.0, "validate": 0.0, "continuation": 0.0, "robust": 0.0, "flown": 0.0}
    with np.errstate(all="ignore"):
        cont = tuner.relax_and_tighten(problem, values, times)
        assert cont.warm is not None  # its last stage converged
        out = tuner._refined(problem, cont.values, {}, times, cont.warm)
    assert out.ok
    ctl = spec.controller(out.values)
    ref = analyze(Loop.of(ctl, spec.delay), Loop.of(published("original")))
    assert ref.ms_db == pytest.approx(out.validation.objective_db, abs=1e-9)
    # which local optimum the continuation ends in depends on rounding-level details of
    # the path (a reordered sum of the modal terms moved this draw from 4.373 to 4.910):
    # the known answer is that it ends in one of the measured local optima
    assert min(abs(out.validation.objective_db - v) for v in (4.373, 4.555, 4.910)) < 0.01


def test_an_ipopt_solve_stops_at_its_wall_time_bound():
    """[solver] ipopt_max_wall_s bounds one Ipopt solve: with the SQP off and a bound of
    1 ms the classical start ends Maximum_WallTime_Exceeded after at most a few
    iterations (a full solve takes ~70), is not retried cold and ends its refinement;
    the judge decides on its last iterate (from the spec's initial values, a few
    iterations already validate: the result is that iterate, judged)."""
    import dataclasses

    spec = hsttune.load_spec(ROOT / "specs" / "classical.toml")
    spec = dataclasses.replace(spec, solver=dataclasses.replace(
        spec.solver, sqp_first=False, continuation=False, ipopt_max_wall_s=1e-3))
    with np.errstate(all="ignore"):
        r = hsttune.tune(spec, starts=1)
    assert [s.status for s in r.starts] == ["Maximum_WallTime_Exceeded"]
    assert r.starts[0].iterations <= 5 and r.starts[0].rounds == 0
    assert r.success and r.starts[0].validated
    assert r.validation.ok and r.validation.objective_db > 4.374  # not the optimum


LOOSER = [  # (requirement table, field line in the shipped spec, the looser line)
    ("margins", "pm_deg = 20.0", "pm_deg = 10.0"),
    ("margins", "pm_deg = 20.0", "pm_deg = 1.0"),  # the smallest the reader accepts
    ("margins", "gm_db = 5.0", "gm_db = 3.0"),
    ("rolloff", "min_db = 6.0", "min_db = 3.0"),
    ("attenuation", "min_db = 20.0", "min_db = 15.0"),
    ("bandwidth", "tol_hz = 0.05", "tol_hz = 0.1"),
    ("integral", "min_db = 60.0", "min_db = 50.0"),
    ("torque", "max_nm = 2.5", "max_nm = 5.0"),
]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["classical", "hinf"])
@pytest.mark.parametrize("table,old,new", LOOSER, ids=[f"{t}:{n}" for t, _, n in LOOSER])
def test_loosening_a_hard_bound_keeps_a_shipped_spec_feasible(name, table, old, new):
    """Issue 15: a looser spec is never less feasible (pm_deg = 0.1 in hinf was
    reported infeasible although the shipped optimum met it)."""
    text = (ROOT / "specs" / f"{name}.toml").read_text()
    head = f"[requirements.{table}]"
    i = text.index(head)
    j = text.index(old, i)
    assert text.find("[requirements.", i + 1) == -1 or j < text.find("[requirements.", i + 1)
    spec = parse_spec(text[:j] + new + text[j + len(old):], f"{name}-looser.toml")
    r = hsttune.tune(spec, starts=1)
    assert r.success, r.summary()


@pytest.mark.slow
def test_a_signal_stops_a_long_ipopt_solve_within_an_iteration():
    """Issue 15: a signal is honoured inside a long solve, not at its end.  The
    workload really runs long: the robust spec's NLP (scenario slots filled with
    its corners) solved cold by Ipopt takes several seconds; SIGINT 1 s in must
    end it within 2 s (one iteration is ~30 ms)."""
    import dataclasses
    import os
    import signal
    import threading
    import time

    from hsttune.solve import interrupt, session

    spec = hsttune.load_spec(ROOT / "specs" / "robust.toml")
    prob = session.Problem(spec, session.ipopt_options(spec))
    b = dataclasses.replace(prob.get(), sqp=None)  # Ipopt alone: the long solve
    b.cold.ready()  # built before the clock starts (Ipopt is built on first use, ~10 s)
    values = {q.name: q.init for q in spec.params}
    p = b.tr.scenario_values(b.tr.param_values(session.guard_bias(b.tr, values), {}),
                             prob.scenarios)
    old = signal.signal(signal.SIGINT, interrupt.on_signal)
    sent = []
    timer = threading.Timer(1.0, lambda: (sent.append(time.perf_counter()),
                                          os.kill(os.getpid(), signal.SIGINT)))
    try:
        timer.start()
        t0 = time.perf_counter()
        with pytest.raises(KeyboardInterrupt):
            session.solve_nlp(b, values, p, None, {"solve": 0.0})
        t_end = time.perf_counter()
    finally:
        timer.cancel()
        signal.signal(signal.SIGINT, old)
        interrupt.reset()  # the interrupt is over: the next one raises again
    assert sent and t_end - sent[0] < 2.0, (t_end - t0, t_end - sent[0])


def test_a_second_interrupt_does_not_interrupt_the_first_ones_cleanup():
    """Once the handler has raised KeyboardInterrupt, more signals are recorded, not
    raised: three Ctrl-C 10 ms apart during the final write raised again inside the
    cleanup (a traceback after the "interrupted" line, exit by signal, once a half-removed
    temporary folder).  A new command (``reset``, as ``cli.main`` does) raises again."""
    from hsttune.solve import interrupt

    interrupt.reset()
    try:
        with pytest.raises(KeyboardInterrupt):
            interrupt.on_signal(signal.SIGINT, None)
        interrupt.on_signal(signal.SIGINT, None)  # the cleanup goes on
        interrupt.on_signal(signal.SIGTERM, None)
        interrupt.reset()
        with interrupt.solving():  # inside a solve: recorded, raised when it returns
            interrupt.on_signal(signal.SIGINT, None)
        raise AssertionError("the solve's interrupt was not raised")
    except KeyboardInterrupt:
        interrupt.on_signal(signal.SIGINT, None)  # after it, ignored as well
    finally:
        interrupt.reset()


def _start0(spec):
    """A fresh Problem's base NLP and the solver arguments of start 0 (the spec's values)."""
    from hsttune.solve import session

    b = session.Problem(spec, session.ipopt_options(spec)).get()
    values = {q.name: q.init for q in spec.params}
    p = b.tr.param_values(session.guard_bias(b.tr, values), {}, {})
    return b, {"x0": session.start_point(b.tr, b.gfun, values, p), "p": p, "lbx": b.tr.lbx,
               "ubx": b.tr.ubx, "lbg": 0.0, "ubg": np.inf}


def test_a_signal_during_the_sqp_solve_stops_it_at_its_next_iteration():
    """The SQP instance has the same per-iteration stop as Ipopt's: with a signal
    recorded (solve.interrupt's state, as its handler sets it inside a solve) the SQP
    returns after its first iteration with CasADi's User_Requested_Stop, where it
    otherwise takes tens of iterations (start 0 of specs/classical.toml)."""
    from hsttune.solve import interrupt, session

    spec = hsttune.load_spec(ROOT / "specs" / "classical.toml")
    b, kw = _start0(spec)
    session.silenced(b.sqp, **kw)
    free = b.sqp.stats()["iter_count"]
    interrupt._STATE["stop"] = True
    try:
        session.silenced(b.sqp, **kw)
    finally:
        interrupt._STATE["stop"] = False
    st = b.sqp.stats()
    assert free >= 10 and st["iter_count"] <= 1
    assert st["return_status"] == "User_Requested_Stop"


def test_the_childrens_spare_sqp_runs_without_the_iteration_callback():
    """The spare SQP instance, which only forked children call (they ignore SIGINT: this
    process ends them), is built without the per-iteration stop: a recorded stop does
    not end it, and from start 0 of specs/classical.toml it reaches the very point, bit
    for bit, that a fresh instance with the callback reaches (the callback reads
    nothing and returns 0 until a stop is requested)."""
    from hsttune.solve import interrupt, nlpcache, session

    spec = hsttune.load_spec(ROOT / "specs" / "classical.toml")
    try:
        nlpcache.clear()  # this test calls the spare: no later tune may fork a copy of it
        b, kw = _start0(spec)
        with_stop = np.asarray(session.silenced(b.sqp, **kw)["x"]).ravel()
        n = b.sqp.stats()["iter_count"]
        interrupt._STATE["stop"] = True
        try:
            spare = b.spare.get()
            plain = np.asarray(session.silenced(spare, **kw)["x"]).ravel()
        finally:
            interrupt._STATE["stop"] = False
        assert n >= 10 and spare.stats()["iter_count"] == n
        assert spare.stats()["return_status"] != "User_Requested_Stop"
        assert np.array_equal(plain, with_stop)
    finally:
        nlpcache.clear()


@pytest.mark.slow
def test_iterations_per_solver_add_up_to_the_total():
    """Every NLP iteration of a tune is counted once, under the solver that ran it: the
    SQP's (failed ones too) and Ipopt's add up to the total.  specs/sp-inverse-response-frd
    falls back to Ipopt (measured: 496 = SQP 249 + Ipopt 247); Ipopt's count once
    included the failed SQP's iterations before it (496)."""
    r = hsttune.tune(hsttune.load_spec(ROOT / "specs" / "sp-inverse-response-frd.toml"))
    st = r.stats
    assert st["iterations_ipopt"] > 0 and st["iterations_sqp"] > 0
    assert st["iterations"] == st["iterations_sqp"] + st["iterations_ipopt"]
    assert st["iterations"] == sum(s.iterations for s in r.starts)


def test_a_continuation_that_does_not_converge_counts_its_iterations(monkeypatch):
    """A start whose direct solve fails and whose continuation's last stage does not
    converge: its iterations are the direct solve's plus the continuation's (stubbed:
    10 + 7; the continuation's were once left out, measured on draw 0 of the bench's
    uniform starts: 408 SQP and 2002 Ipopt iterations, 1047 counted)."""
    from types import SimpleNamespace

    from hsttune.solve import tuner
    from hsttune.solve.session import SolveOutcome

    failed = tuner.StartOutcome({"x": 1.0}, None, "Infeasible_Problem_Detected", 10, 0, None)
    monkeypatch.setattr(tuner, "_refined", lambda *a, **k: failed)
    monkeypatch.setattr(tuner, "relax_and_tighten", lambda *a, **k: SolveOutcome(
        {"x": 2.0}, None, "Maximum_Iterations_Exceeded", 7))
    problem = SimpleNamespace(spec=SimpleNamespace(
        solver=SimpleNamespace(stabilize=False, continuation=True)))
    out = tuner._run_start(problem, {"x": 1.0}, {}, {"continuation": 0.0})
    assert out.iterations == 17 and out.values == {"x": 1.0} and not out.ok


@pytest.mark.slow
def test_a_start_whose_ipopt_runs_out_of_iterations_goes_to_the_continuation():
    """Draw 7 of the bench's uniform starts (seed 20240613) on specs/classical.toml: its
    direct solve ends at Ipopt's iteration limit (300) with an unstable candidate.
    Refining the grid then re-solved from that candidate and spent Ipopt's limit again
    (556 Ipopt iterations in all, 13-15 s); now the start goes to the continuation, whose
    SQP stages reach the classical optimum (4.3732 dB, as from the spec's own start) with
    no more Ipopt iterations."""
    from hsttune.solve import tuner

    spec = hsttune.load_spec(ROOT / "specs" / "classical.toml")
    draw = tuner.uniform_starts(spec, 8, 20240613)[7]
    r = hsttune.tune(spec, starts=1, init=draw)
    assert r.success and r.flown.ok
    assert r.validation.objective_db == pytest.approx(4.3732, abs=1e-3)
    assert r.stats["iterations_ipopt"] == spec.solver.max_iter
    assert r.starts[0].rounds == 0


def test_the_infeasible_hint_ranks_what_an_unstable_search_could_not_meet():
    """The classical spec with a roll-off bound of 80 dB: every candidate was unstable,
    and the hint ranked first a 6.9e32 N m torque shortfall (a diverging simulation,
    '100 % of its bound' whatever its size) above the roll-off that could not be met.
    Now the instability is said first and the time-domain figures are left out of the
    ranking; a torque shortfall is relative to its bound."""
    from hsttune.judge.verdicts import Verdict
    from hsttune.solve.result import binding

    spec = hsttune.load_spec(ROOT / "specs" / "classical.toml")
    best = {"torque": Verdict("torque", False, -6.9e32, "N m", float("nan")),
            "margins": Verdict("margins", False, -3.7, "dB", 0.91),
            "rolloff": Verdict("rolloff", False, -0.44, "dB", 14.3)}
    ranked = binding(spec, best)
    assert [n for n, _ in ranked] == ["torque", "margins", "rolloff"]
    assert dict(ranked)["torque"] == pytest.approx(6.9e32 / 2.5)  # max_nm = 2.5
    assert [n for n, _ in binding(spec, best, frequency_only=True)] == ["margins", "rolloff"]

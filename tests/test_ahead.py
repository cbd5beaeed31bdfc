"""Starts run ahead on forked children (hsttune.solve.ahead): the outcomes of one start
after the other, and a tune's result on two workers that of one, each start that of its
draw alone."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
import pytest

import hsttune
from hsttune.solve.ahead import Ahead
from procs import alive

ROOT = Path(__file__).resolve().parents[1]


@dataclasses.dataclass
class _Problem:  # what Ahead reads of a Problem
    tighten: dict = dataclasses.field(default_factory=dict)
    uset: object = None
    t_build: float = 0.0

    def ready_to_fork(self):
        pass

    def forked(self):
        self.on_child = True

    def has_spare(self):
        return True


def _scripted(problem, extra):
    """Start i's outcome: a function of i alone.  As in the tuner, its refinement points
    and flown tightening are its own (cleared when it begins); the odd starts add a
    refinement point, start 3 a tightening."""
    def run(i, here):
        problem.tighten.clear()
        extra.clear()
        if i % 2:
            extra.setdefault("margins", []).append(1.0 + i)
        if i == 3:
            problem.tighten["attenuation"] = -0.5
        problem.t_build += 0.25  # every start builds a solver (Ipopt's, lazily)
        return (i, os.getpid()), ({} if here else {"solve": 0.1})
    return run


@pytest.mark.parametrize("n", [1, 4, 5])
def test_the_outcomes_of_one_start_after_the_other(monkeypatch, n):
    monkeypatch.setenv("HSTTUNE_WORKERS", "2")
    problem, extra = _Problem(), {}
    seq = _scripted(problem, extra)
    want = [seq(i, True)[0][0] for i in range(n)]
    want_extra, want_tighten = dict(extra), dict(problem.tighten)
    problem, extra = _Problem(), {}
    ahead = Ahead(problem, extra, n, _scripted(problem, extra))
    try:
        got = [ahead.start(i) for i in range(n)]
    finally:
        ahead.cancel()
    assert [g[0][0] for g in got] == want == list(range(n))
    # what the last start left behind, handed back by its child
    assert extra == want_extra and problem.tighten == want_tighten
    # every start's build, on whichever child it ran
    assert problem.t_build == pytest.approx(0.25 * n, abs=1e-12)
    # every start on a child: start i with the next, whose child is then waited for
    here = os.getpid()
    assert all(g[0][1] != here for g in got)
    assert ahead.taken == n
    assert all(g[1] == {"solve": 0.1} for g in got)


def test_one_worker_runs_every_start_here(monkeypatch):
    monkeypatch.setenv("HSTTUNE_WORKERS", "1")
    problem, extra = _Problem(), {}
    ahead = Ahead(problem, extra, 4, _scripted(problem, extra))
    assert {ahead.start(i)[0][1] for i in range(4)} == {os.getpid()}
    assert ahead.taken == 0


def test_a_robust_tune_runs_every_start_here(monkeypatch):
    """A robust tune's start grows the scenario models the next start solves with: its
    starts are not run ahead, whatever the workers."""
    monkeypatch.setenv("HSTTUNE_WORKERS", "2")
    problem, extra = _Problem(uset=object()), {}
    ahead = Ahead(problem, extra, 3, _scripted(problem, extra))
    assert ahead.width == 0
    assert {ahead.start(i)[0][1] for i in range(3)} == {os.getpid()}
    assert ahead.taken == 0


def test_a_child_that_raises_is_run_here(monkeypatch):
    """A start that raises on the child is run again here, so its error is raised here
    (the tuner records it as a fault), as one after the other would."""
    monkeypatch.setenv("HSTTUNE_WORKERS", "2")
    problem, extra = _Problem(), {}

    def run(i, here):
        if i == 1:
            raise RuntimeError(f"start {i} failed {'here' if here else 'on the child'}")
        return i, {}

    ahead = Ahead(problem, extra, 3, run)
    try:
        assert ahead.start(0)[0] == 0
        with pytest.raises(RuntimeError, match="failed here"):
            ahead.start(1)
        assert ahead.start(2)[0] == 2
    finally:
        ahead.cancel()


def test_classical_tune_on_two_workers_is_that_of_one(monkeypatch):
    """The default classical tune (two starts, both on children): the same starts,
    statuses, iterations, verdicts and values, bit for bit, as with one worker.  One
    after the other, each start runs on SQP instances never called
    (``Problem.new_start``), as a child's copy of the spare is (each start as a tune of
    its own: tested below), so a second tune in the process is the first bit for bit,
    without building its SQP."""
    from hsttune.solve import nlpcache

    nlpcache.clear()  # whatever ran before: this process builds the NLP and its SQPs
    spec = hsttune.load_spec(ROOT / "specs" / "classical.toml")
    monkeypatch.setenv("HSTTUNE_WORKERS", "1")
    one = hsttune.tune(spec)
    monkeypatch.setenv("HSTTUNE_WORKERS", "2")
    two = hsttune.tune(spec)
    assert two.timings["starts_ahead"] == 2 and one.timings["starts_ahead"] == 0
    assert [(s.index, s.status, s.iterations, s.rounds, s.validated) for s in two.starts] == \
        [(s.index, s.status, s.iterations, s.rounds, s.validated) for s in one.starts]
    assert [s.objective_db for s in two.starts] == [s.objective_db for s in one.starts]
    assert two.values == one.values
    assert [(v.name, v.met) for v in two.validation.verdicts] == \
        [(v.name, v.met) for v in one.validation.verdicts]
    assert two.flown.ok and one.flown.ok
    # start 1 as a tune of its own (a fresh solver): the child's answer bit for bit
    rng = np.random.default_rng(spec.solver.seed)
    draws = [hsttune.solve.tuner.start_values(spec, i, rng) for i in range(2)]
    monkeypatch.setenv("HSTTUNE_WORKERS", "1")
    alone = hsttune.tune(spec, starts=1, init=draws[1])
    assert alone.starts[0].objective_db == two.starts[1].objective_db
    first = hsttune.tune(spec, starts=1)
    assert first.starts[0].objective_db == two.starts[0].objective_db
    monkeypatch.setenv("HSTTUNE_WORKERS", "2")
    again = hsttune.tune(spec)  # its SQP the same spare's copies: no build
    assert again.values == two.values
    assert [s.objective_db for s in again.starts] == [s.objective_db for s in two.starts]
    # a build's seconds are the only ones build_s adds up (session.Problem.t_build): none
    assert one.timings["build_s"] > 0 and again.timings["build_s"] == 0.0


def test_a_start_after_another_is_the_start_on_a_child_and_alone(monkeypatch):
    """The classical spec's 20 dB dipole point (the shared anchor of its fronts), four
    starts.  One after the other, a start ran on the SQP instance the starts before had
    used (qpOASES resumed their last QP) and inherited their refinement points and
    flown tightening: its start 2 ended at 3.2087 dB where a child's ended at 3.4356 dB,
    and the tune won at 3.2084 dB with one worker against 3.1994 dB with two.  Each
    start now inherits nothing: every start the same bit for bit with one worker as
    with two, and as a tune of its draw alone."""
    from hsttune.show.pareto import parse_pareto
    from hsttune.spec.sweeps import point_spec
    spec = hsttune.load_spec(ROOT / "specs" / "classical.toml")
    sw = next(s for s in parse_pareto(spec).sweeps if s.name == "dipole")
    pspec = point_spec(spec, sw, 20.0)
    got = {}
    for w in ("1", "2"):
        monkeypatch.setenv("HSTTUNE_WORKERS", w)
        got[w] = hsttune.tune(pspec, starts=4)
    one, two = got["1"], got["2"]
    assert one.timings["starts_ahead"] == 0 and two.timings["starts_ahead"] == 4
    runs = [(s.status, s.iterations, s.validated, s.objective_db) for s in one.starts]
    assert runs == [(s.status, s.iterations, s.validated, s.objective_db) for s in two.starts]
    assert one.values == two.values
    rng = np.random.default_rng(pspec.solver.seed)
    draws = [hsttune.solve.tuner.start_values(pspec, i, rng) for i in range(4)]
    monkeypatch.setenv("HSTTUNE_WORKERS", "1")
    for i in (1, 3):  # each validated at once (a tune's start 0 alone has the continuation)
        alone = hsttune.tune(pspec, starts=1, init=draws[i])
        assert (alone.starts[0].status, alone.starts[0].iterations,
                alone.starts[0].objective_db) == (runs[i][0], runs[i][1], runs[i][3])
    # the starts reach different optima (the spread is what the multi-start is for), and
    # the tune's design is the best validated start's, judged again by the validation
    best = min(r[3] for r in runs if r[2])
    assert max(r[3] for r in runs if r[2]) - best > 0.1
    assert one.validation.objective_db == pytest.approx(best, abs=1e-9)


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
def test_a_child_that_answered_is_reaped_without_another_fork(monkeypatch):
    """judge.parallel.Forked: a child that answered is still ending when its answer is
    read; it is reaped as soon as it has ended, not left a zombie until the next fork
    (a tune's children stayed defunct until the next tune forked)."""
    import time

    from hsttune.judge.parallel import Forked

    monkeypatch.setenv("HSTTUNE_WORKERS", "2")
    kids = [Forked(os.getpid) for _ in range(2)]
    pids = [k.pid for k in kids]
    assert all(pids) and [k.result() for k in kids] == [("ok", p) for p in pids]
    t_end = time.monotonic() + 5
    while any(Path(f"/proc/{p}").exists() for p in pids) and time.monotonic() < t_end:
        time.sleep(0.01)
    assert not any(Path(f"/proc/{p}").exists() for p in pids), "a zombie was left"


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
def test_a_forked_child_ends_when_its_parent_is_killed(tmp_path):
    """judge.parallel.Forked: a child still computing when its parent is SIGKILLed (no
    handler, no cancel) ends too, instead of computing on as an orphan."""
    import signal
    import subprocess
    import sys
    import time

    code = ("import os, sys, time\n"
            "from hsttune.judge.parallel import Forked\n"
            "f = Forked(time.sleep, 60)\n"
            "print(f.pid, flush=True)\n"
            "time.sleep(60)\n")
    env = dict(os.environ, HSTTUNE_WORKERS="2")
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True,
                         env=env, cwd=ROOT)
    kid = int(p.stdout.readline())
    p.send_signal(signal.SIGKILL)
    p.wait(timeout=30)

    t_end = time.monotonic() + 5
    while alive(kid) and time.monotonic() < t_end:
        time.sleep(0.05)
    assert not alive(kid), "the child outlived its killed parent"


def test_forked_children_run_one_blas_thread_whatever_the_parent_runs():
    """judge.parallel: a child (Forked, fork_map's workers) sets every BLAS pool to one
    thread, from the pools the parent found before forking, including a library loaded
    after an earlier fork (scipy's OpenBLAS; the parent's scan is redone when a module
    was imported).  The parent runs two threads (its user's OPENBLAS_NUM_THREADS)."""
    import subprocess
    import sys

    code = ("import json\n"
            "import numpy\n"
            "from threadpoolctl import threadpool_info\n"
            "from hsttune.judge.parallel import Forked, fork_map\n"
            "def threads(_=None):\n"
            "    return sorted((i['filepath'], i['num_threads']) for i in threadpool_info()\n"
            "                  if i['user_api'] == 'blas')\n"
            "out = {'parent': threads(), 'forked': Forked(threads).result()[1]}\n"
            "import scipy.linalg\n"
            "out['parent_scipy'] = threads()\n"
            "out['forked_scipy'] = Forked(threads).result()[1]\n"
            "out['pool_scipy'] = fork_map(threads, (), [0, 1], min_per_worker=1)\n"
            "print(json.dumps(out))\n")
    env = dict(os.environ, HSTTUNE_WORKERS="2", OPENBLAS_NUM_THREADS="2")
    got = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, cwd=ROOT, timeout=120)
    assert got.returncode == 0, got.stderr
    import json

    out = json.loads(got.stdout)
    assert out["parent"] and {n for _, n in out["parent"]} == {2}
    assert len(out["parent_scipy"]) >= len(out["parent"])
    assert {n for _, n in out["parent_scipy"]} == {2}
    assert [f for f, _ in out["forked"]] == [f for f, _ in out["parent"]]
    assert {n for _, n in out["forked"]} == {1}
    for child in [out["forked_scipy"], *out["pool_scipy"]]:
        assert [f for f, _ in child] == [f for f, _ in out["parent_scipy"]]
        assert {n for _, n in child} == {1}


def test_a_tune_of_one_start_forks_only_once_the_spare_sqp_is_built(monkeypatch):
    """A single start runs here in a process whose NLP has no spare SQP yet (forking it
    would cost a first tune the fork and the spare's build), and on a child once a
    multi-start has built the spare; the same design either way."""
    from hsttune.solve import nlpcache

    monkeypatch.setenv("HSTTUNE_WORKERS", "2")
    nlpcache.clear()
    spec = hsttune.load_spec(ROOT / "specs" / "classical.toml")
    here = hsttune.tune(spec, starts=1)
    assert here.timings["starts_ahead"] == 0
    hsttune.tune(spec, starts=2)  # builds the spare
    kid = hsttune.tune(spec, starts=1)
    # nothing built (build_s adds up the builds' seconds alone: session.Problem.t_build)
    assert kid.timings["starts_ahead"] == 1 and kid.timings["build_s"] == 0.0
    assert kid.values == here.values

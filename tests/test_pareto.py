"""Pareto fronts: the committed fronts hold under the analysis; dominance; the schema.

No casadi in the judging: every committed front point is rebuilt from its
``controller.zpk`` and judged by ``hsttune.judge.validate`` against its own point
spec (the swept bound at its value), as a single tune is.
"""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hsttune.model.designio import controller_from_zpk_json
from hsttune.judge.front import knee_index, metric, nondominated, place
from hsttune.spec.sweeps import Axis, Sweep, parse_pareto, point_spec
from hsttune.spec.specfile import SpecError, load_spec, parse_spec
from hsttune.judge.validate import validate

ROOT = Path(__file__).resolve().parents[1]
SPEC = ROOT / "specs" / "classical.toml"
OUT = ROOT / "results" / "classical" / "pareto"
TEXT = SPEC.read_text()

# Reported metrics vs a fresh analysis of the committed zpk.  The zpk is a
# float round trip of the tuned blocks, realized differently; measured
# agreement is ~1e-13 (dB, deg, Hz) and exact (time domain).  The tolerances
# leave room for other BLAS/LAPACK builds, well below what a design reads:
# 1e-3 dB and deg, 1e-6 relative in Hz, 1e-4 relative for the eq. (9) peaks,
# one 5 ms simulation step for the settling time.
TOL = {"ms_db": {"abs": 1e-3}, "phase_margin_deg": {"abs": 1e-3},
       "gain_margin_db": {"abs": 1e-3}, "bandwidth_hz": {"rel": 1e-6},
       "suppression_db": {"abs": 1e-3}, "attenuation_worst_db": {"abs": 1e-3},
       "peak_pointing_arcsec": {"rel": 1e-4}, "peak_torque_nm": {"rel": 1e-4},
       "settle_below_req_s": {"abs": 0.0051}}


# --------------------------------------------------------------------------
# the committed fronts (results/classical/pareto/)
# --------------------------------------------------------------------------

@pytest.fixture(scope="module")
def committed():
    spec = load_spec(SPEC)
    out = {}
    for sw in parse_pareto(spec).sweeps:
        path = OUT / f"{sw.name}.json"
        assert path.exists(), f"{path} is missing: run `make pareto SPEC=classical` and commit"
        out[sw.name] = (sw, json.loads(path.read_text()))
    return spec, out


@pytest.fixture(scope="module")
def judged(committed):
    """(sweep name, index) -> (point dict, fresh Validation) for every front point."""
    spec, data = committed
    cache, out = {}, {}
    for name, (sw, d) in data.items():
        for i, p in enumerate(d["points"]):
            key = (sw.bound, p["pareto"]["value"], json.dumps(p["controller"]["zpk"]))
            if key not in cache:  # sweeps sharing their solves are judged once
                pspec = point_spec(spec, sw, p["pareto"]["value"])
                with np.errstate(all="ignore"):
                    cache[key] = validate(pspec, controller_from_zpk_json(p["controller"]["zpk"]))
            out[name, i] = (p, cache[key])
    return out


def test_committed_fronts_are_of_this_spec(committed):
    """Each front was swept over this spec's sweep values, from this spec's
    requirements (the design hash: the spec without [pareto])."""
    spec, data = committed
    for name, (sw, d) in data.items():
        assert d["sweep"]["bound"] == sw.bound and d["sweep"]["values"] == list(sw.values), name
        for p in d["points"] + d["dominated"]:
            assert p["spec"]["sha256"] == spec.design_sha256, (
                f"{name}: results/classical/pareto was swept from another version of "
                "specs/classical.toml: run `make pareto SPEC=classical` and commit")


def test_every_sweep_has_validated_points(committed):
    """Every value is accounted for; at least 15 validated points per sweep."""
    for name, (sw, d) in committed[1].items():
        n = len(d["points"]) + len(d["dominated"]) + len(d["duplicates"])
        assert n + len(d["dropped"]) == len(sw.values), name
        assert n >= 15, f"{name}: only {n} validated points"
        assert len(d["points"]) >= 3, name
        distinct = {p["pareto"]["value"] for p in d["points"] + d["dominated"]}
        assert all(q["same_design_as"] in distinct for q in d["duplicates"]), name


def test_front_points_meet_their_spec(judged):
    """Every front point meets every hard requirement of its point spec, stable."""
    for (name, i), (p, val) in judged.items():
        assert val.stable, (name, i)
        assert val.ok, (name, i, [v.detail for v in val.verdicts if not v.met])
        swept = p["pareto"]["bound"].split(".")[0]
        assert any(v.name == swept and v.met for v in val.verdicts), (name, i)


def test_front_metrics_match_a_fresh_analysis(judged):
    for (name, i), (p, val) in judged.items():
        for key, tol in TOL.items():
            assert metric(val.metrics, key) == pytest.approx(metric(p["metrics"], key), **tol), (
                name, i, key)


def test_fronts_are_nondominated(committed, judged):
    """No front point dominates another, by the reported and by the fresh metrics;
    every removed point is dominated by a front point."""
    for name, (sw, d) in committed[1].items():
        better = (sw.x.better, sw.y.better)
        xy = np.array([[metric(p["metrics"], sw.x.metric), metric(p["metrics"], sw.y.metric)]
                       for p in d["points"]])
        assert nondominated(xy, better).all(), name
        fresh = np.array([[metric(judged[name, i][1].metrics, a.metric) for a in (sw.x, sw.y)]
                          for i in range(len(d["points"]))])
        assert nondominated(fresh, better).all(), name
        for q in d["dominated"]:
            qxy = [metric(q["metrics"], sw.x.metric), metric(q["metrics"], sw.y.metric)]
            assert not nondominated(np.vstack([xy, qxy]), better)[-1], name


def test_front_points_are_distinct_designs(committed):
    from hsttune.judge.front import SAME_DESIGN_REL

    for name, (sw, d) in committed[1].items():
        v = [np.array([x for _, x in sorted(p["parameters"].items())]) for p in d["points"]]
        for i in range(len(v)):
            for j in range(i):
                assert not np.allclose(v[i], v[j], rtol=SAME_DESIGN_REL, atol=0.0), (name, i, j)


def test_knee_design_is_exported(committed):
    for name, (sw, d) in committed[1].items():
        knee = json.loads((OUT / f"knee-{name}" / "design.json").read_text())
        assert knee["controller"]["zpk"] == d["points"][d["knee"]]["controller"]["zpk"], name
        assert knee["pareto"]["bound"] == sw.bound


# --------------------------------------------------------------------------
# dominance, knee, placement: known answers
# --------------------------------------------------------------------------

def test_dominance_filter_known_answer():
    # minimize both: (4, 4) is dominated by (2, 3); (3, 3) by (2, 3); duplicates both kept
    xy = np.array([[1, 5], [2, 3], [3, 3], [4, 4], [5, 1], [5, 1], [6, 0.5], [np.nan, 0]])
    keep = nondominated(xy, ("lower", "lower"))
    assert keep.tolist() == [True, True, False, False, True, True, True, False]
    # x to maximize instead: (6, 0.5) now dominates every point with y >= 0.5
    keep = nondominated(xy, ("higher", "lower"))
    assert keep.tolist() == [False, False, False, False, False, False, True, False]


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 6), st.integers(0, 6)), min_size=1, max_size=25),
       st.sampled_from(["lower", "higher"]), st.sampled_from(["lower", "higher"]))
def test_dominance_filter_properties(pts, bx, by):
    xy = np.array(pts, dtype=float)
    keep = nondominated(xy, (bx, by))
    z = xy * [1 if bx == "lower" else -1, 1 if by == "lower" else -1]

    def dom(a, b):
        return np.all(a <= b) and np.any(a < b)

    for i in range(len(z)):
        dominated = any(dom(z[j], z[i]) for j in range(len(z)))
        assert keep[i] == (not dominated)
    assert keep.any()  # a finite set always has a non-dominated point


def test_knee_known_answer():
    # an L-shaped front: the corner (1, 1) is the knee, whatever the units
    xy = np.array([[0, 10], [0.1, 3], [1, 1], [3, 0.5], [10, 0]]) * [1.0, 100.0]
    assert knee_index(xy, ("lower", "lower")) == 2
    assert knee_index(xy[:2], ("lower", "lower")) == 0


def _sweep(bx="lower", by="lower"):
    return Sweep("t", "t", "rolloff", "min_db", (1.0, 2.0), Axis("ms_db", bx),
                 Axis("suppression_db", by), "min_ms")


def test_placement_known_answers():
    front = np.array([[0.0, 4.0], [2.0, 2.0], [4.0, 0.0]])  # the line x + y = 4
    sw = _sweep()
    p = place(sw, front, (1.0, 4.0))  # front has y = 3 at x = 1
    assert p.status == "inside (dominated)" and p.dy == pytest.approx(1.0)
    assert p.dx == pytest.approx(1.0) and p.dominated_by == 1
    p = place(sw, front, (1.0, 2.0))
    assert p.status == "outside (beyond)" and p.dy == pytest.approx(-1.0) and p.dominates == 1
    assert place(sw, front, (1.0, 3.01)).status == "on"  # within 2 % of the 4-unit span
    assert place(sw, front, (9.0, 9.0)).status == "inside (dominated)"
    assert place(sw, front, (-1.0, 5.0)).status == "outside the swept range"
    assert place(sw, front[:0], (1.0, 1.0)).status == "not comparable"
    assert place(sw, front, (np.inf, 1.0)).status == "not comparable"
    # maximize y: the same geometry mirrored
    p = place(_sweep(by="higher"), front * [1, -1], (1.0, -4.0))
    assert p.status == "inside (dominated)" and p.dy == pytest.approx(-1.0)


# --------------------------------------------------------------------------
# point specs and the schema
# --------------------------------------------------------------------------

def test_point_spec_sets_the_bound_hard_and_drops_soft_goals():
    spec = load_spec(SPEC)
    sw = next(s for s in parse_pareto(spec).sweeps if s.requirement == "rolloff")
    ps = point_spec(spec, sw, 17.5)
    req = {q.name: q for q in ps.requirements}
    assert req["rolloff"].min_db == 17.5 and req["rolloff"].hard
    assert all(q.hard for q in ps.requirements)
    assert {q.name for q in spec.requirements if q.hard} == set(req)
    assert ps.objective.kind == "min_ms"


def _pareto_text(new_section: str) -> str:
    return TEXT[:TEXT.index("\n[pareto]\n") + 1] + new_section


BASE = '''[pareto]
[pareto.sweeps.r]
bound = "rolloff.min_db"
range = [6.0, 12.0]
points = 3
x = { metric = "suppression_db", better = "higher" }
y = { metric = "ms_db", better = "lower" }
'''

CASES = [
    ('bound = "rolloff.min_db"', 'bound = "rollof.min_db"',
     "pareto.sweeps.r.bound: 'rollof.min_db' names no requirement of this spec (expected"),
    ('bound = "rolloff.min_db"', 'bound = "rolloff.band_hz"',
     "pareto.sweeps.r.bound: 'rolloff.band_hz' is not a numeric field of rolloff (expected"),
    ("points = 3", "points = 1", "pareto.sweeps.r.points: is 1 (expected >= 2)"),
    ("points = 3", "pionts = 3", "pareto.sweeps.r.pionts: unknown key (did you mean 'points'?)"),
    ('better = "higher"', 'better = "more"',
     "pareto.sweeps.r.x.better: is 'more' (expected one of lower, higher)"),
    ('metric = "ms_db"', 'metric = "ms_dB"',
     "pareto.sweeps.r.y.metric: is 'ms_dB' (expected a scalar metric, did you mean 'ms_db'?)"),
    ('metric = "ms_db"', 'metric = "suppression_db"', "pareto.sweeps.r.y: is the same metric as x"),
    ("range = [6.0, 12.0]", "range = [6.0, 6.0]",
     "pareto.sweeps.r.range: [6, 6] is a single value"),
    ("range = [6.0, 12.0]", "range = [-6.0, 12.0]\nspacing = \"log\"",
     "pareto.sweeps.r.spacing: log spacing needs positive range ends"),
    ("range = [6.0, 12.0]\npoints = 3", "values = [6.0, 6.0]",
     "pareto.sweeps.r.values: repeats a value"),
    ("range = [6.0, 12.0]", "range = [6.0, 12.0]\nvalues = [1.0]",
     "pareto.sweeps.r.values: excludes range"),
    ("[pareto.sweeps.r]", "[pareto.sweeps.R]", "pareto.sweeps.R: is not a file-name-safe name"),
    ("points = 3", "points = 3\nstarts = 0", "pareto.sweeps.r.starts: is 0 (expected >= 1)"),
    ("points = 3", "points = 3\nbranch = true",
     "pareto.sweeps.r.branch: is true with starts = 1 (expected starts >= 2"),
    ("[pareto]\n", "[pareto]\nfallback_start = 2\n",
     "pareto.fallback_start: unknown key (did you mean 'fallback_starts'?)"),
]


@pytest.mark.parametrize("old,new,msg", CASES)
def test_schema_errors_are_one_line(old, new, msg):
    assert old in BASE
    spec = parse_spec(_pareto_text(BASE.replace(old, new, 1)), "specs/x.toml")
    with pytest.raises(SpecError) as e:
        parse_pareto(spec)
    text = str(e.value)
    assert "\n" not in text
    assert text.startswith("specs/x.toml: pareto.")
    assert msg in text


def test_bound_values_are_checked_like_the_spec():
    bad = BASE.replace('bound = "rolloff.min_db"', 'bound = "bandwidth.target_hz"').replace(
        "range = [6.0, 12.0]", "range = [0.03, 1.0]")
    with pytest.raises(SpecError, match=r"pareto.sweeps.r.range: reaches target_hz 0.03 <= tol_hz"):
        parse_pareto(parse_spec(_pareto_text(bad), "x.toml"))
    with pytest.raises(SpecError, match=r"^x.toml: pareto: missing"):
        parse_pareto(parse_spec(TEXT[:TEXT.index("\n[pareto]\n") + 1], "x.toml"))


def test_cli_bad_pareto_section_exits_2_with_one_line(tmp_path, capsys):
    from hsttune.show.cli import main

    path = tmp_path / "bad.toml"
    path.write_text(_pareto_text(BASE.replace("points = 3", "points = 0")))
    assert main(["pareto", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"{path}: pareto.sweeps.r.points: is 0 (expected >= 2)"
    assert not (tmp_path / "out").exists()


def test_bound_values_must_stay_below_nyquist():
    bad = BASE.replace('bound = "rolloff.min_db"', 'bound = "bandwidth.target_hz"').replace(
        "range = [6.0, 12.0]", "range = [1.0, 25.0]")
    with pytest.raises(SpecError, match=r"pareto.sweeps.r.range: reaches bandwidth.target_hz = 25, "
                                        r"at or above the 20 Hz Nyquist"):
        parse_pareto(parse_spec(_pareto_text(bad), "x.toml"))


def test_cli_refuses_to_replace_a_foreign_folder(tmp_path, capsys):
    from hsttune.show.cli import main

    (tmp_path / "pareto").mkdir()
    (tmp_path / "pareto" / "notes.txt").write_text("mine")
    assert main(["pareto", str(SPEC), "--out", str(tmp_path)]) == 2
    assert "is not a pareto results folder" in capsys.readouterr().err
    assert (tmp_path / "pareto" / "notes.txt").read_text() == "mine"


def test_pareto_schema_and_judging_need_no_casadi():
    code = ("import sys, hsttune.judge.front, hsttune.judge.validate; "
            "from hsttune.spec.sweeps import parse_pareto, point_spec; "
            "sys.exit(1 if 'casadi' in sys.modules else 0)")
    assert subprocess.run([sys.executable, "-c", code], check=False, cwd=ROOT).returncode == 0


def test_uncertainty_scale_sweep_point_specs():
    """bound = "uncertainty.scale": each point is the spec with every range of its set
    scaled about the nominal model (0: the nominal model alone), the hard requirements
    kept; values outside 0..2 and specs without a set are refused (one line)."""
    from hsttune.model.plant import hst_plant

    text = (ROOT / "specs" / "robust.toml").read_text()  # its own uncertainty-size sweep
    text = text.replace("values = [0.0, 0.25, 0.5, 0.75, 1.0]", "values = [0.0, 0.5, 1.0]")
    spec = parse_spec(text, "r.toml")
    sw = parse_pareto(spec).sweeps[0]
    assert sw.bound == "uncertainty.scale" and sw.values == (0.0, 0.5, 1.0)
    full = spec.uncertainty.build(hst_plant())
    for v in sw.values:
        ps = point_spec(spec, sw, v)
        u = ps.uncertainty.build(hst_plant())
        assert u.single == (v == 0.0)
        for c, c0 in zip(u.coordinates, full.coordinates):
            assert c.upper - c.lower == pytest.approx(v * (c0.upper - c0.lower))
        assert [q.name for q in ps.requirements] == [q.name for q in spec.requirements if q.hard]
    with pytest.raises(SpecError,
                       match=r"^r.toml: pareto.sweeps.uncertainty-size.values: reaches"):
        parse_pareto(parse_spec(text.replace("values = [0.0, 0.5, 1.0]", "values = [0.5, 3.0]"),
                                "r.toml"))
    nounc = SPEC.read_text()
    nounc = nounc[:nounc.index("\n[pareto]\n") + 1] + text[text.index("\n[pareto]\n"):]
    with pytest.raises(SpecError, match=r"needs an \[uncertainty\] section"):
        parse_pareto(parse_spec(nounc, "c.toml"))


def test_an_uncertainty_size_sweep_starts_at_its_largest_set_and_shrinks(monkeypatch):
    """solve.sweeps.solve_sweep on specs/robust.toml's sweep (scales 0-1): the full set
    is solved first from no design (the tune grows it in stages), then each smaller set
    from the next larger one's design, which meets it already (the scaled sets are
    nested: every range of scale 0.5 lies inside that of scale 0.75).  The point solver
    is stubbed; it records each call."""
    from types import SimpleNamespace

    from hsttune.judge.front import Solve
    from hsttune.solve import sweeps as solve_sweeps
    from hsttune.model.plant import hst_plant

    spec = load_spec(ROOT / "specs" / "robust.toml")
    sw = parse_pareto(spec).sweeps[0]
    calls = []

    def point(pspec, value, init, *a, **kw):
        calls.append((value, None if init is None else init["v"]))
        res = SimpleNamespace(values={"v": value}, warm=None,
                              validation=SimpleNamespace(objective_db=2.0 + value))
        return Solve(value, res, "warm" if init else "anchor", 0.0)

    monkeypatch.setattr(solve_sweeps, "solve_point", point)
    out = solve_sweeps.solve_sweep(spec, sw, 2, {})
    assert calls == [(1.0, None), (0.75, 1.0), (0.5, 0.75), (0.25, 0.5), (0.0, 0.25)]
    assert [s.value for s in out] == [0.0, 0.25, 0.5, 0.75, 1.0]
    sets = [point_spec(spec, sw, v).uncertainty.build(hst_plant()) for v in (0.5, 0.75)]
    for small, large in zip(*(u.coordinates for u in sets)):
        assert large.lower <= small.lower <= small.upper <= large.upper


def test_sweeps_on_workers_solve_what_one_process_solves(monkeypatch):
    """solve.sweeps.solve_sweeps on 2 workers against 1, every point by a scripted
    solve_point whose answer depends on the value and on the neighbour it started from:
    the same points (value, how, shared, objective) in the same order, the spec's own
    point (the roll-off, dipole and bandwidth sweeps' shared anchor) solved once, ahead,
    in this process, the transient sweeps (which share every point) on one worker."""
    import os
    from types import SimpleNamespace

    from hsttune.judge.front import Solve
    from hsttune.solve import sweeps as S
    from hsttune.solve.sweeps import _anchor
    from hsttune.spec.sweeps import TIGHTER, parse_pareto

    spec = load_spec(SPEC)
    ps = parse_pareto(spec)

    def point(pspec, value, init, fallback_starts, report=None, starts=1, warm=None,
              bound=None, designs=(), branch=None):
        sw = next(s for s in ps.sweeps if pspec.requirements == point_spec(
            spec, s, value).requirements)
        kind = next(q.kind for q in spec.requirements if q.name == sw.requirement)
        d = TIGHTER.get((kind, sw.field), 1) or 1
        obj = 3.0 + 0.1 * d * value + (0.001 * init["v"] if init else 0.0)
        r = SimpleNamespace(success=True, values={"v": value}, warm=None,
                            validation=SimpleNamespace(objective_db=obj),
                            branch=({"v": -value}, None))
        return Solve(value, r, "warm" if init else "anchor", 0.1,
                     [str(os.getpid()), branch[0]["v"] if branch else None])

    monkeypatch.setattr(S, "solve_point", point)
    runs = {}
    for n in ("1", "2"):
        monkeypatch.setenv("HSTTUNE_WORKERS", n)
        out, solved = S.solve_sweeps(spec, list(ps.sweeps), 2)
        runs[n] = (out, solved)
    (one, n1), (two, n2) = runs["1"], runs["2"]
    assert n1 == n2 == len({(q.requirements, q.objective) for sw in ps.sweeps
                            for q in (point_spec(spec, sw, v) for v in sw.values)})
    key = [[(s.value, s.how, s.shared, round(s.objective, 12)) for s in sols] for sols in one]
    assert [[(s.value, s.how, s.shared, round(s.objective, 12)) for s in sols]
            for sols in two] == key
    pids = {s.attempts[0] for sols in two for s in sols}
    names = [sw.name for sw in ps.sweeps]
    anchors = [s for sw, sols in zip(ps.sweeps, two) for s in sols
               if sw.name in ("dipole", "rolloff", "bandwidth") and s.how == "anchor"]
    assert len(anchors) == 3 and {s.attempts[0] for s in anchors} == {str(os.getpid())}
    # the rest on the workers (a worker may take both lanes: the scripted ones are quick)
    assert pids - {str(os.getpid())} and len(pids) <= 3
    # a branch = true sweep's warm points carry their neighbour's other branch; others none
    for sw, sols in zip(ps.sweeps, two):
        a = _anchor(spec, sw)
        for i, s in enumerate(sols):
            nb = sols[i - 1] if i > a else sols[i + 1] if i < a else None
            assert s.attempts[1] == (nb.result.branch[0]["v"] if sw.branch and s.how == "warm"
                                     else None)
    assert any(sw.branch for sw in ps.sweeps) and not all(sw.branch for sw in ps.sweeps)
    tr = [two[names.index(n)] for n in ("transient-settling", "transient-peak")]
    assert {s.attempts[0] for sols in tr for s in sols} - {str(os.getpid())} \
        == {tr[0][1].attempts[0]}  # one worker


def test_a_tune_carries_its_other_branch_and_resumes_given_branches():
    """``TuneResult.branch``: the best validated start ranked more than agree_tol_db
    worse than the winner (the dipole sweep's 20 dB point: start 0 at 3.21 dB, the
    spread start 1 at 3.39 dB, measured), re-judged by the analysis at that objective;
    ``tune(branches=...)`` starts start 1 there: it ends on the same optimum (to
    1e-3 dB) in a few iterations, not a cold start's 100-300."""
    spec = load_spec(SPEC)
    sw = next(s for s in parse_pareto(spec).sweeps if s.name == "dipole")
    pspec = point_spec(spec, sw, 20.0)
    from hsttune.solve.sweeps import _tune  # tune, overflow warnings silenced

    r = _tune(pspec, starts=2)
    assert r.success and [s.validated for s in r.starts] == [True, True]
    lo, hi = sorted(r.starts, key=lambda s: s.objective_db)
    assert hi.objective_db > lo.objective_db + pspec.solver.agree_tol_db
    assert r.validation.objective_db == pytest.approx(lo.objective_db, abs=1e-12)
    values, warm = r.branch
    with np.errstate(all="ignore"):
        again = validate(pspec, pspec.controller(values))
    assert again.ok and again.objective_db == pytest.approx(hi.objective_db, abs=1e-9)
    r2 = _tune(pspec, starts=2, init=r.values, warm=r.warm, branches=(r.branch,))
    assert r2.starts[1].objective_db == pytest.approx(hi.objective_db, abs=1e-3)
    assert r2.starts[1].iterations <= 40
    assert r2.branch is not None  # still two branches

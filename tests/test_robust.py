"""Robust tuning: uncertainty sets, scenario models in the NLP, the robust judge.

Known answers: the exact delta interval of a published design against its
closed-loop poles; the NLP's scenario rows against the judge's slack formula
on the same member plant; a band that follows the modes; a one-model set
against nominal tuning.
"""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from hsttune.judge.robust import delta_intervals, member_requirements
from hsttune.model.designs import published
from hsttune.model.loop import Loop
from hsttune.model.plant import hst_plant
from hsttune.model.uncertainty import Member, follow_band
from hsttune.spec.reader import SpecError
from hsttune.spec.specfile import load_spec, parse_spec

ROOT = Path(__file__).resolve().parents[1]
HINF = (ROOT / "specs" / "hinf.toml").read_text()


def test_robust_spec_reads_the_issue_set():
    spec = load_spec(ROOT / "specs" / "robust.toml")
    u = spec.uncertainty
    assert u.delta == (-0.3, 0.3) and u.mode_frequency == (-0.1, 0.1)
    assert u.grouping == "independent"
    assert u.zeta == (0.0025, 0.01) and u.modal_gain == (-0.3, 0.3)
    assert u.check.seed != u.search.seed and u.check.samples >= 500
    uset = u.build(hst_plant())
    # delta, 9 independent frequencies, 9 dampings, 9 gains
    assert len(uset.coordinates) == 1 + 9 + 9 + 9
    assert not next(r for r in spec.requirements if r.name == "bandwidth").robust


@pytest.mark.parametrize("text,key", [
    ("delta = [0.3, -0.3]", "uncertainty.delta"),
    ("mode_frequency = [-0.7, 0.1]", "uncertainty.mode_frequency"),
    ("mode_frequency_grouping = \"groups\"", "uncertainty.groups"),
    ("deltaa = [0, 0.1]", "uncertainty.deltaa"),
])
def test_bad_uncertainty_is_one_line(text, key):
    with pytest.raises(SpecError) as e:
        parse_spec(HINF + "\n[uncertainty]\n" + text + "\nzeta = [0.003, 0.006]\n", "x.toml")
    assert str(e.value).startswith(f"x.toml: {key}") and "\n" not in str(e.value)


def test_check_seed_must_differ_from_the_search_seed():
    with pytest.raises(SpecError, match="uncertainty.check.seed"):
        parse_spec(HINF + "\n[uncertainty]\ndelta = [-0.1, 0.1]\n[uncertainty.search]\nseed = 3"
                   "\n[uncertainty.check]\nseed = 3\n", "x.toml")


def test_samples_stay_inside_and_an_outside_member_is_clipped_not_counted():
    spec = load_spec(ROOT / "specs" / "robust.toml")
    uset = spec.uncertainty.build(hst_plant())
    for m in uset.sample(300, 7):
        assert uset.contains(m)
    outside = Member({**uset.nominal().values, "delta": 0.9, "f_scale[6]": -0.4}, "outside")
    assert not uset.contains(outside)
    clipped = uset.clip(outside)
    assert uset.contains(clipped) and clipped.values["delta"] == 0.3
    assert clipped.values["f_scale[6]"] == -0.1


def test_member_plant_applies_each_coordinate():
    spec = load_spec(ROOT / "specs" / "robust.toml")
    uset = spec.uncertainty.build(hst_plant())
    v = dict(uset.nominal().values)
    v.update({"delta": 0.2, "f_scale[6]": -0.05, "zeta[6]": 0.008, "gain[6]": 0.1})
    p = uset.plant(Member(v))
    nom = hst_plant()
    assert p.loop_gain == pytest.approx(1.2)
    assert p.f_modes_hz[5] == pytest.approx(0.95 * nom.f_modes_hz[5], rel=1e-12)
    assert p.zeta_modes[5] == 0.008 and p.zeta_modes[4] == nom.zeta
    assert p.gains[5] == pytest.approx(1.1 * nom.gains[5], rel=1e-12)
    s = 2j * np.pi * np.array([0.05, 1.0])  # rigid body dominates: the gain scales it
    assert np.allclose(p.response_normalized(s) / nom.response_normalized(s), 1.2, rtol=2e-2)


def test_band_follows_the_modes():
    nom = hst_plant()
    up = dataclasses.replace(nom, f_modes_hz=tuple(f * 1.1 for f in nom.f_modes_hz))
    lo, hi = follow_band((10.0, 16.0), nom, up)
    assert lo == 10.0 and hi == pytest.approx(16.0 * 1.1)  # never shrinks, covers 15.264*1.1
    down = dataclasses.replace(nom, f_modes_hz=tuple(f * 0.9 for f in nom.f_modes_hz))
    assert follow_band((10.0, 16.0), nom, down) == (pytest.approx(9.0), 16.0)


@pytest.mark.parametrize("name", ["classical", "hinf"])
def test_delta_stability_interval_agrees_with_the_closed_loop_poles(name):
    """The exact interval from the phase crossings: 1 % inside both ends the loop
    (1 + delta) L is stable, 1 % outside it is not (an independent computation:
    the eigenvalues of the closed loop)."""
    spec = load_spec(ROOT / "specs" / "classical.toml")
    (lo, up), _ = delta_intervals(spec, published(name), None)
    base = Loop.of(published(name))

    def stable(d):
        p = dataclasses.replace(base.plant, loop_gain=1.0 + d)
        return bool(Loop(base.controller, p, base.delay).closed_loop_poles().real.max() < 0)

    assert -1.0 < lo < 0.0 < up
    for edge in (lo, up):
        inside, outside = edge * 0.99, edge * 1.01
        assert stable(inside) and not stable(outside), (edge, inside, outside)


def test_scenario_rows_equal_the_judges_slack_on_the_member_plant():
    """A scenario slot of the NLP, filled with a member of the set, evaluates the
    very slack formula the judge evaluates on that member's plant (1e-9)."""
    from hsttune.judge.validate import grid_slack
    from hsttune.model.loop import Context
    from hsttune.model.plant import delay_model
    from hsttune.solve import session

    spec = load_spec(ROOT / "specs" / "robust.toml")
    prob = session.Problem(spec, session.ipopt_options(spec))
    b = prob.get()
    tr = b.tr
    values = {q.name: q.init for q in spec.params}
    member = prob.uset.sample(1, 11)[0]
    sc = session.scenario_model(spec, prob.uset, member, values)
    p = tr.scenario_values(tr.param_values(session.guard_bias(tr, values), {}), [sc])
    x = np.zeros(len(tr.lbx))
    x[tr.layout.free] = tr.encode(values)
    g = np.asarray(b.gfun(x, p)).ravel()
    names = np.array(tr.g_names)
    loop = Loop(spec.controller(values), sc.plant, delay_model(spec.delay))
    ctx = Context(sc.plant, spec.delay)
    margins = next(r for r in sc.requirements if r.kind == "margins")
    want, f = grid_slack(margins, loop, sc.grid_hz, ctx)
    # slot 0's margin rows: the first scenario block of that name, on-sites first
    rows = np.nonzero((names == "margins") & tr.g_slot)[0]
    nominal_slots = tr.slots
    got = g[rows[nominal_slots:nominal_slots + len(want)]] + margins.backoff \
        + tr.scenario_backoff(margins)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)


@pytest.mark.slow
def test_a_one_model_set_equals_nominal_tuning(tmp_path):
    """A set of one model (delta in [0, 0]) is the nominal model: the robust tune
    gives the nominal tune's design (1e-9) and its own check finds every model met.
    (That scenario rows equal the judge's formula on another member is tested above.)"""
    from hsttune.solve.tuner import tune

    nominal = tune(parse_spec(HINF, "hinf.toml"), starts=1)
    text = HINF + ("\n[uncertainty]\ndelta = [0.0, 0.0]\n[uncertainty.search]\nsamples = 5\n"
                   "max_scenarios = 2\n[uncertainty.check]\nsamples = 5\n")
    events = []
    one = tune(parse_spec(text, "one.toml"), starts=1, on_event=events.append)
    assert nominal.success and one.success
    # a robust tune reports each round of its search (minutes each on the full HST set)
    rounds = [e.message for e in events if e.message.startswith("robust round")]
    assert rounds and "the search found 0 failing member(s), 0 added" in rounds[-1]
    assert one.validation.objective_db == pytest.approx(nominal.validation.objective_db,
                                                        abs=1e-9)
    assert one.values == pytest.approx(nominal.values, rel=1e-9)
    assert one.robust.ok and one.robust.n_samples_ok == 5
    # the robust verdict is written: design.json's robust section, the report's table
    import json

    from hsttune.show.tunereport import write_tune_results

    write_tune_results(one, tmp_path / "one")
    d = json.loads((tmp_path / "one" / "design.json").read_text())
    assert d["robust"]["ok"] and d["robust"]["monte_carlo"] == {
        "samples": 5, "met_all": 5, "seed": 20261215, "fraction": 1.0}
    assert d["flown"]["ok"] and len(d["controller"]["discrete"]["sos"]) >= 5
    report = (tmp_path / "one" / "report.md").read_text()
    assert "Robustness over the uncertainty set" in report and "published designs" in report
    assert (tmp_path / "one" / "coefficients.h").read_text().count("{") >= 6


def test_published_designs_under_the_issue_set():
    """The issue's independent check: the published classical design keeps the
    margins over delta from about -65 % to +30 %; measured here exactly."""
    spec = load_spec(ROOT / "specs" / "robust.toml")
    margins = next(r for r in spec.requirements if r.kind == "margins")
    _, (lo, up) = delta_intervals(spec, published("classical"), margins)
    assert lo == pytest.approx(-0.65, abs=0.04) and up == pytest.approx(0.30, abs=0.04)
    reqs = member_requirements(spec, spec.uncertainty.build(hst_plant()), hst_plant())
    assert "bandwidth" not in {r.name for r in reqs}


def test_coalescence_members_are_inside_the_set_and_worse_than_a_random_sample():
    """Independent mode frequencies let modes of one sign share a frequency, where their
    peaks add; a random sample almost never draws that.  Known answers: the top member
    puts the three large negative-gain telescope modes (13.2, 14.07, 14.29 Hz) on one
    frequency inside their common range 12.86-14.52 Hz; its exact |L| peak (judged by
    the dense-grid analysis) is within 0.1 dB of the closed-form sum of the modal
    terms at that frequency, and more than 3 dB above the worst of 300 random models."""
    from hsttune.judge.robust import member_verdicts, peak_members

    spec = load_spec(ROOT / "specs" / "robust.toml")
    uset = spec.uncertainty.build(hst_plant())
    ctl = published("classical")
    top = peak_members(spec, ctl, uset)[0]
    assert uset.contains(top)
    p = uset.plant(top)
    f = np.array(p.f_modes_hz)
    assert np.ptp(f[[5, 6, 7]]) < 1e-9 and 14.285 * 0.9 - 1e-9 <= f[5] <= 13.201 * 1.1 + 1e-9
    roll = lambda j: next(v.slack for v in j.verdicts if v.name == "rolloff")  # noqa: E731
    exact = roll(member_verdicts(spec, ctl, uset, top))
    s = 2j * np.pi * f[5]
    w = 2 * np.pi * f
    gn = 1 / s**2 + sum(k / (s**2 + 2 * z * wi * s + wi**2)
                        for k, z, wi in zip(p.gains, p.zeta_modes, w))
    lv = ctl.response(s) * gn * p.loop_gain * Loop.of(ctl).delay.response(s)
    closed_form = -20 * np.log10(abs(lv)) - 6.0
    assert exact == pytest.approx(closed_form, abs=0.1)
    sample = min(roll(member_verdicts(spec, ctl, uset, m)) for m in uset.sample(300, 7))
    assert exact < sample - 3.0


def test_envelope_bounds_every_member_and_is_tight_at_the_coalesced_peak():
    """The set's envelope of |Gn| is an upper bound (triangle inequality) of every
    member's |Gn|: checked against 300 random members, the corners and the coalescence
    members on a band grid (an independent evaluation, Plant.response_normalized); at
    the coalesced peak it is within 1.5 dB of that member's own |Gn|."""
    from hsttune.judge.robust import peak_members

    spec = load_spec(ROOT / "specs" / "robust.toml")
    uset = spec.uncertainty.build(hst_plant())
    assert uset.independent_modes
    f = np.geomspace(0.05, 20.0, 4000)
    env = uset.envelope(f)
    top = peak_members(spec, published("classical"), uset)
    for m in uset.sample(300, 11) + uset.corners() + top + [uset.nominal()]:
        g = np.abs(uset.plant(m).response_normalized(2j * np.pi * f))
        assert np.all(g <= env * (1 + 1e-9)), m.label
    p = uset.plant(top[0])
    fc = p.f_modes_hz[5]
    fine = np.linspace(fc * 0.999, fc * 1.001, 2001)
    g = np.abs(p.response_normalized(2j * np.pi * fine)).max()
    assert 20 * np.log10(uset.envelope(np.array([fc]))[0] / g) < 1.5
    assert uset.band_reach((10.0, 16.0)) == (pytest.approx(9.0), pytest.approx(17.6))


def test_group_peak_members_beat_a_random_sample():
    """Modes moving in groups cannot coalesce: the worst peak is the group factor's scan
    with the loop gain, damping and modal gains at their worst.  Known answer: inside the
    set, and its roll-off slack no better than the worst of 300 random members."""
    from hsttune.judge.robust import member_verdicts, peak_members

    text = (ROOT / "specs" / "robust.toml").read_text().replace(
        'mode_frequency_grouping = "independent"',
        'mode_frequency_grouping = "groups"\n'
        'groups = { telescope = [4, 5, 6, 7, 8, 9], appendage = [1, 2, 3] }')
    spec = parse_spec(text, "g.toml")
    uset = spec.uncertainty.build(hst_plant())
    assert not uset.independent_modes
    ctl = published("hinf")
    top = peak_members(spec, ctl, uset)
    assert top and all(uset.contains(m) for m in top)
    roll = lambda m: next(v.slack for v in member_verdicts(spec, ctl, uset, m).verdicts  # noqa
                          if v.name == "rolloff")
    assert roll(top[0]) <= min(roll(m) for m in uset.sample(300, 5)) + 1e-9


def test_worst_case_search_stays_inside_a_set_of_zero_width():
    """A set scaled to 0 is the nominal model alone: the search (corners, coalescence,
    sample, local search) finds no failing member for a design that meets the nominal
    requirements (the committed robust design), and for one that fails them nominally
    (the published classical design: its attenuation is 1.08 dB short of the robust
    spec's) it returns the nominal model alone, inside the set (the local search once
    moved zero-width coordinates by a whole unit)."""
    import dataclasses as dc

    from hsttune.judge.robust import member_verdicts, worst_members

    spec = load_spec(ROOT / "specs" / "robust.toml")
    spec = dc.replace(spec, uncertainty=dc.replace(spec.uncertainty, scale=0.0))
    uset = spec.uncertainty.build(hst_plant())
    assert uset.single
    values = json.loads((ROOT / "results" / "robust" / "design.json").read_text())["parameters"]
    assert worst_members(spec, spec.controller(values), uset, 20, 3, local=True, n_add=6) == []
    ctl = published("classical")
    nominal = member_verdicts(spec, ctl, uset, uset.nominal())
    short = [v for v in nominal.verdicts if not v.met]
    assert [v.name for v in short] == ["attenuation"]
    assert short[0].slack == pytest.approx(-1.08, abs=0.01)
    bad = worst_members(spec, ctl, uset, 20, 3, local=True, n_add=6)
    assert [j.member.key() for j in bad] == [uset.nominal().key()]
    assert all(uset.contains(j.member) for j in bad)


def test_envelope_rows_equal_the_closed_form_bound():
    """The NLP's roll-off envelope rows at the initial values are
    ``-20 log10(|K D| env) - min_db - backoff`` at their own frequencies (the bound
    written out with numpy: controller, delay model and the set's envelope; 1e-9 dB),
    and they cover the band the modes reach (9.0-17.6 Hz)."""
    from hsttune.model.plant import delay_model
    from hsttune.solve import session

    spec = load_spec(ROOT / "specs" / "robust.toml")
    prob = session.Problem(spec, session.ipopt_options(spec))
    env = next(r for r in prob.spec.requirements if r.kind == "rolloff_envelope")
    assert env.name == "rolloff-envelope" and not env.robust
    assert env.band_hz == (pytest.approx(9.0), pytest.approx(17.6))
    b = prob.get()
    tr = b.tr
    values = {q.name: q.init for q in spec.params}
    p = tr.param_values(session.guard_bias(tr, values), {})
    if prob.n_scenarios:
        p = tr.scenario_values(p, [session.rebias(spec, sc, values) for sc in prob.scenarios])
    x = np.zeros(len(tr.lbx))
    x[tr.layout.free] = tr.encode(values)
    g = np.asarray(b.gfun(x, p)).ravel()
    rows = np.nonzero((np.array(tr.g_names) == env.name) & ~tr.g_slot.astype(bool))[0]
    f = tr.g_f_hz[rows]
    assert len(rows) >= env.n_sites and f.min() >= 9.0 - 1e-9 and f.max() <= 17.6 + 1e-9
    s = 2j * np.pi * f
    kd = np.abs(spec.controller(values).response(s) * delay_model(spec.delay).response(s))
    want = -20 * np.log10(kd * prob.uset.envelope(f)) - env.min_db - env.backoff
    np.testing.assert_allclose(g[rows], want, rtol=0, atol=1e-9)


def test_member_flown_at_the_nominal_member_is_the_flown_check():
    """The robust check as flown, at the nominal member, gives the flown check's own
    verdicts (an independent path: judge.flown.flown_check on the nominal plant) for
    every robust requirement it judges, to 1e-9."""
    from hsttune.judge.flown import flown_check
    from hsttune.judge.robust import member_flown
    from hsttune.model.discrete import realize

    spec = load_spec(ROOT / "specs" / "robust.toml")
    uset = spec.uncertainty.build(hst_plant())
    ctl = published("hinf")
    real = realize(ctl, spec.implementation)
    got = {v.name: v.slack for v in member_flown(spec, real, uset, uset.nominal()).verdicts}
    want = {v.name: v.slack for v in flown_check(spec, real, simulate=False).verdicts}
    assert set(got) == {"margins", "rolloff", "attenuation", "integral"}
    for k, v in got.items():
        assert v == pytest.approx(want[k], abs=1e-9), k


def test_committed_uncertainty_size_sweep_still_holds():
    """results/robust/pareto: every point was swept from this spec, its judge met every
    robust requirement on all 500 of its own random models, continuous and as flown;
    re-judged here (the committed coefficients and zpk, this code) on its set's corners
    and coalesced members, continuous and as flown, every robust requirement holds."""
    import json

    from hsttune.spec.sweeps import parse_pareto, point_spec

    spec = load_spec(ROOT / "specs" / "robust.toml")
    sw = parse_pareto(spec).sweeps[0]
    d = json.loads((ROOT / "results" / "robust" / "pareto" / "uncertainty-size.json").read_text())
    assert [p["pareto"]["value"] for p in d["points"]] == list(sw.values)
    for p in d["points"]:
        assert p["spec"]["sha256"] == spec.design_sha256
        rv = p["robust"]
        assert rv["ok"] and rv["monte_carlo"]["met_all"] == rv["monte_carlo"]["samples"] == 500
        assert rv["flown"]["monte_carlo"]["met_all"] == 500
    p = d["points"][-1]  # the largest set
    pspec = point_spec(spec, sw, p["pareto"]["value"])
    _rejudge_fixed_members(pspec, p["controller"])


def _rejudge_fixed_members(spec, controller_json) -> None:
    """The committed zpk and stored coefficients meet every robust requirement on the
    set's corners and coalesced members, continuous and as flown, at this code."""
    from hsttune.judge.robust import member_flown, member_verdicts, peak_members
    from hsttune.model.designio import controller_from_zpk_json
    from hsttune.model.discrete import Realization

    uset = spec.uncertainty.build(hst_plant())
    ctl = controller_from_zpk_json(controller_json["zpk"])
    real = Realization.from_json(controller_json["discrete"])
    for m in uset.corners() + peak_members(spec, ctl, uset):
        assert member_verdicts(spec, ctl, uset, m).ok, m.label
        assert member_flown(spec, real, uset, m).ok, m.label


@pytest.mark.parametrize("name", ["robust", "robust-paper"])
def test_committed_robust_design_meets_the_set_as_flown(name):
    """results/robust and results/robust-paper (make tune SPEC=...): tuned from
    the committed spec, the judge met every robust requirement on 517 models and all 500
    of its random ones, continuous and as flown (read from design.json); re-judged here
    (the committed coefficients and zpk, this code) on the set's corners and coalesced
    members, continuous and as flown, and at the nominal model in the exact sampled-data
    loop, every requirement holds."""
    import json

    from hsttune.judge.flown import flown_check

    spec = load_spec(ROOT / "specs" / f"{name}.toml")
    d = json.loads((ROOT / "results" / name / "design.json").read_text())
    assert d["spec"]["sha256"] == spec.design_sha256 and d["success"]
    rv = d["robust"]
    assert rv["ok"] and rv["monte_carlo"]["met_all"] == rv["monte_carlo"]["samples"] == 500
    assert rv["flown"]["monte_carlo"]["met_all"] == 500 and rv["models_checked"] >= 517
    _rejudge_fixed_members(spec, d["controller"])
    assert flown_check(spec, spec.controller(d["parameters"])).ok


def test_report_where_lists_the_mode_frequencies_first():
    """A coalesced member is made by its mode frequencies: the report's 'where' column
    names them before the loop gain and the modal gains, largest offset first."""
    from types import SimpleNamespace

    from hsttune.show.robustreport import _where  # noqa: PLC2701 (the row under test)

    uset = load_spec("specs/robust.toml").uncertainty.build(hst_plant())
    vals = dict(uset.nominal().values)
    vals.update({"delta": 0.3, "gain[6]": 0.3, "gain[7]": 0.3, "f_scale[7]": -0.02,
                 "f_scale[6]": 0.06})
    rv = SimpleNamespace(worst={"rolloff": SimpleNamespace(member=Member(vals, "coalesced"))})
    txt = _where(rv, "rolloff", uset)
    assert txt.startswith("coalesced: f_scale[6] +0.06, f_scale[7] -0.02, delta +0.3")
    assert txt.endswith(" ...")  # five moved coordinates, four shown


def test_members_judged_on_workers_are_the_sequential_verdicts(monkeypatch):
    """fork_map forks workers over contiguous chunks: the verdicts, their order and
    every number equal the sequential loop's (here 60 random members of the issue's
    set, the published classical design, continuous and as flown)."""
    from hsttune.judge.parallel import fork_map, workers
    from hsttune.judge.robust import member_flown, member_verdicts
    from hsttune.model.discrete import realize

    spec = load_spec("specs/robust.toml")
    uset = spec.uncertainty.build(hst_plant())
    ctl = published("classical")
    members = uset.sample(60, 7)
    real = realize(ctl, spec.implementation)

    def judge(n):
        monkeypatch.setenv("HSTTUNE_WORKERS", str(n))
        assert workers() == n
        return (fork_map(member_verdicts, (spec, ctl, uset), members),
                fork_map(member_flown, (spec, real, uset), members))

    seq, par = judge(1), judge(2)
    for a_list, b_list in zip(seq, par):
        assert [j.member for j in a_list] == members == [j.member for j in b_list]
        for a, b in zip(a_list, b_list):
            assert repr(a) == repr(b)
    assert sum(j.ok for j in seq[0]) < 60  # a real mix: the published design fails some


def test_scenarios_added_by_the_search_are_solved_before_the_start_ends(monkeypatch):
    """The robust loop: when the search adds failing members as scenario models, the
    start re-solves with them next (before the flown check), and reports each round;
    when nothing fails it goes on to the flown check.  The search is stubbed (one round
    adding a member, then none) and the order of solve / search / flown check is
    recorded, on the one-model set (fast)."""
    from hsttune.solve import tuner

    text = HINF + ("\n[uncertainty]\ndelta = [0.0, 0.0]\n[uncertainty.search]\nsamples = 5\n"
                   "max_scenarios = 2\n[uncertainty.check]\nsamples = 5\n")
    order = []
    real_solve, real_flown = tuner.solve_nlp, tuner.flown_check

    def grow(problem, values, round_):
        order.append("search adds" if "search adds" not in order else "search: none")
        return (1, 1) if order[-1] == "search adds" else (0, 0)

    def solve(*a, **kw):
        order.append("solve")
        return real_solve(*a, **kw)

    def flown(*a, **kw):
        order.append("flown")
        return real_flown(*a, **kw)

    monkeypatch.setattr(tuner, "grow_scenarios", grow)
    monkeypatch.setattr(tuner, "solve_nlp", solve)
    monkeypatch.setattr(tuner, "flown_check", flown)
    events = []
    r = tuner.tune(parse_spec(text, "one.toml"), starts=1, on_event=events.append)
    assert r.success
    assert order[:5] == ["solve", "search adds", "solve", "search: none", "flown"], order
    notes = [e.message for e in events if e.message.startswith("robust round")]
    assert "1 failing member(s), 1 added" in notes[0] and "0 added" in notes[1]


def test_fork_map_raises_a_workers_error_at_once_and_an_interrupt_ends_it(monkeypatch):
    """An error in a worker is raised in the caller without judging the list again in
    process; a Ctrl-C (SIGINT to the caller) ends the workers at once: 100 items of
    0.1 s on 2 workers (5 s of work), interrupted at 1 s, end within 2.5 s."""
    import signal
    import subprocess
    import sys

    from hsttune.judge.parallel import fork_map

    here = []

    def bad(x):
        here.append(x)  # only this process's calls are seen here
        if x == 150:
            raise FileNotFoundError("item 150")
        return x

    monkeypatch.setenv("HSTTUNE_WORKERS", "2")
    with pytest.raises(FileNotFoundError, match="item 150"):
        fork_map(bad, (), list(range(200)))
    assert here == []  # judged on the workers only, not again here
    code = ("import os, signal, threading, time\n"
            "os.environ['HSTTUNE_WORKERS'] = '2'\n"
            "from hsttune.judge.parallel import fork_map\n"
            "def slow(x):\n    time.sleep(0.1)\n    return x\n"
            "threading.Timer(1.0, lambda: os.kill(os.getpid(), signal.SIGINT)).start()\n"
            "t = time.time()\n"
            "try:\n    fork_map(slow, (), list(range(100)))\n"
            "except KeyboardInterrupt:\n    print(round(time.time() - t, 2))\n")
    # SIGINT at its default in the child: a test run started as a background job of a
    # shell without job control ignores SIGINT, and a child inherits that (tests/test_cli.py)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=30, check=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL)).stdout
    assert 0.9 <= float(out) <= 2.5


def test_fork_map_each_hands_items_to_whichever_worker_is_free(monkeypatch):
    """``each=True``: one item at a time to a free worker, in order.  Item 0 takes 1.0 s
    and items 1-4 0.1 s each on 2 workers: one worker runs item 0 alone while the
    other runs the four short ones (in equal chunks, items 0-1 share a worker);
    the results come back in the items' order."""
    import os
    import time

    from hsttune.judge.parallel import fork_map

    def job(x):
        time.sleep(1.0 if x == 0 else 0.1)
        return x, os.getpid()

    monkeypatch.setenv("HSTTUNE_WORKERS", "2")
    out = fork_map(job, (), list(range(5)), min_per_worker=1, each=True)
    assert [x for x, _ in out] == list(range(5))
    pids = [p for _, p in out]
    assert os.getpid() not in pids and pids[0] not in pids[1:] and len(set(pids[1:])) == 1
    chunks = [p for _, p in fork_map(job, (), list(range(5)), min_per_worker=1)]
    assert chunks[0] == chunks[1] and len(set(chunks[2:])) == 1 and chunks[2] != chunks[0]


# A design the delta-only set's NLP met on its scenario grids while the judge found
# PM 13.8 deg at a gain crossover near 0.063 Hz at the delta -30 % corner (a narrow
# dip of |L| from the dipole zero at 0.064 Hz, zeta 0.014, between grid points)
DIP_DESIGN = {
    "pid.kp": 2.61848, "pid.ki": 0.133285, "pid.kd": 0.301123,
    "dipole1.f_zero_hz": 0.0643596, "dipole1.zeta_zero": 0.0140803,
    "dipole2.f_zero_hz": 0.42957, "dipole2.zeta_zero": 0.0416896,
    "notch.f_zero_hz": 13.5672, "notch.zeta_zero": 0.0130426, "notch.f_pole_hz": 18.1211,
    "notch.zeta_pole": 0.234167, "rolloff.f_hz": 19.0, "rolloff.zeta": 0.296416,
    "notch2.f_zero_hz": 14.5366, "notch2.zeta_zero": 0.0524465, "notch2.f_pole_hz": 19.0,
    "notch2.zeta_pole": 0.296416,
    # the identity (zero = pole): the third filter of specs/robust-paper.toml
    "notch3.f_zero_hz": 12.0, "notch3.zeta_zero": 0.3, "notch3.f_pole_hz": 12.0,
    "notch3.zeta_pole": 0.3}


def _delta_only_spec():
    # the one-dipole structure (0.12 Hz pole) the design above was found on
    text = (ROOT / "specs" / "robust-paper.toml").read_text()
    text = text.replace("mode_frequency = [-0.10, 0.10]", "mode_frequency = [0.0, 0.0]")
    text = text.replace("zeta = [0.0025, 0.01]", "zeta = [0.005, 0.005]")
    text = text.replace("modal_gain = [-0.30, 0.30]", "modal_gain = [0.0, 0.0]")
    return parse_spec(text, "delta-only.toml")


def test_a_scenario_model_failing_between_its_grid_points_is_refined():
    """The judge's failing frequency of a scenario model joins that model's NLP grid
    (the robust search's grid refinement), and the NLP's margin row there then equals
    the judge's slack formula at that point (1e-9): the NLP sees the violation it
    missed.  Before, a model already in the set failed forever (the search found it
    and it was not new; the tune stopped with 382/500)."""
    from hsttune.judge.robust import member_verdicts
    from hsttune.judge.validate import grid_slack
    from hsttune.model.loop import Context
    from hsttune.model.plant import delay_model
    from hsttune.solve import session
    from hsttune.solve.scenarios import refine_scenarios

    spec = _delta_only_spec()
    prob = session.Problem(spec, session.ipopt_options(spec))
    ctl = prob.spec.controller(DIP_DESIGN)
    i, sc = next((i, sc) for i, sc in enumerate(prob.scenarios)
                 if sc.member.values["delta"] == pytest.approx(-0.3))
    judged = member_verdicts(prob.spec, ctl, prob.uset, sc.member)
    pm = next(v for v in judged.verdicts if v.name == "margins")
    assert not pm.met and 0.05 < pm.f_hz < 0.08 and pm.slack == pytest.approx(13.79 - 20, abs=0.01)
    assert not np.any(np.isclose(sc.grid_hz, pm.f_hz, rtol=1e-6, atol=0))
    assert refine_scenarios(prob, ctl) >= 1
    sc = prob.scenarios[i]
    assert pm.f_hz in sc.refined_hz and prob.refinements == 1
    b = prob.get()
    tr = b.tr
    p = tr.scenario_values(tr.param_values(session.guard_bias(tr, DIP_DESIGN), {}),
                           [session.rebias(prob.spec, s, DIP_DESIGN, tr.scenario_n)
                            for s in prob.scenarios])
    x = np.zeros(len(tr.lbx))
    x[tr.layout.free] = tr.encode(DIP_DESIGN)
    g = np.asarray(b.gfun(x, p)).ravel()
    lay = tr._scen_layout[i]
    f_slot = p[lay["f"]]
    k = int(np.argmin(np.abs(f_slot - pm.f_hz)))
    assert f_slot[k] == pytest.approx(pm.f_hz, rel=1e-12)
    margins = next(r for r in sc.requirements if r.kind == "margins")
    loop = Loop(ctl, sc.plant, delay_model(prob.spec.delay))
    want, _ = grid_slack(margins, loop, np.array([pm.f_hz]), Context(sc.plant, prob.spec.delay))
    rows = np.nonzero((np.array(tr.g_names) == "margins") & tr.g_slot)[0][tr.slots:]
    got = g[rows[i * tr.scenario_n + k]] + margins.backoff + tr.scenario_backoff(margins)
    assert want[0] < 0
    assert got == pytest.approx(want[0], abs=1e-9)


def test_a_scenario_grid_keeps_its_refined_points_when_subsampled():
    from hsttune.solve.scenariomodel import ScenarioModel

    sc = ScenarioModel(None, np.geomspace(0.01, 10, 101), (), refined_hz=(0.0123456, 3.21))
    f = sc.grid(40)
    assert len(f) == 40 and 0.0123456 in f and 3.21 in f and np.all(np.diff(f) > 0)
    assert len(sc.grid()) == 103
    # a refined point that is a grid point subsampling would drop (review finding): kept
    base = np.geomspace(0.01, 10, 101)
    f = dataclasses.replace(sc, grid_hz=base, refined_hz=(float(base[1]),)).grid(40)
    assert len(f) == 40 and base[1] in f
    from hsttune.solve.scenariomodel import band_sites
    from hsttune.spec.requirements import Rolloff

    r = Rolloff("rolloff", band_hz=(1.0, 10.0))
    inside = base[(base >= 1) & (base <= 10)]
    sub = band_sites(base, r, 10, (float(inside[1]) * (1 + 5e-7),))
    assert len(sub) == 10 and np.any(np.isclose(sub, inside[1], rtol=1e-6, atol=0))


def test_scenario_rows_are_elastic_and_the_nominal_rows_are_not():
    """Elastic mode: raising one requirement's elastic variable by e raises exactly its
    rows on the scenario models by e (the nominal rows and other requirements' rows
    unchanged, 1e-12), and the cost by ELASTIC_WEIGHT * e; the start sets each elastic
    to its rows' shortfall there plus 0.1."""
    from hsttune.solve import session
    from hsttune.solve.transcription import ELASTIC_WEIGHT

    spec = load_spec(ROOT / "specs" / "robust.toml")
    prob = session.Problem(spec, session.ipopt_options(spec))
    b = prob.get()
    tr = b.tr
    assert set(tr.layout.elastic) == {"margins", "rolloff", "attenuation", "integral",
                                      "stability-guard"}
    values = {q.name: q.init for q in spec.params}
    p = tr.scenario_values(tr.param_values(session.guard_bias(tr, values), {}),
                           [session.rebias(spec, sc, values, tr.scenario_n)
                            for sc in prob.scenarios])
    x0 = session.start_point(tr, b.gfun, values, p)
    names = np.array(tr.g_names)
    x = x0.copy()
    for name, i in tr.layout.elastic.items():
        x[i] = 0.0
    g0 = np.asarray(b.gfun(x, p)).ravel()
    for name, i in tr.layout.elastic.items():
        rows = (names == name) & tr.g_scenario
        assert rows.any()
        assert x0[i] == pytest.approx(max(0.0, -g0[rows].min()) + 0.1, abs=1e-12)
    i = tr.layout.elastic["margins"]
    x[i] = 0.7
    g1 = np.asarray(b.gfun(x, p)).ravel()
    on = (names == "margins") & tr.g_scenario
    np.testing.assert_allclose(g1[on] - g0[on], 0.7, atol=1e-12)
    np.testing.assert_allclose(g1[~on], g0[~on], atol=1e-12)
    cost = ca_cost(tr, x) - ca_cost(tr, np.where(np.arange(len(x)) == i, 0.0, x))
    assert cost == pytest.approx(ELASTIC_WEIGHT * 0.7, rel=1e-12)


def ca_cost(tr, x):
    import casadi as ca

    return float(ca.Function("f", [tr.x], [tr.f])(x))


def test_the_tuners_flown_check_covers_the_coalescence_members(monkeypatch):
    """The tuner judges as flown what the judge will: its scenario models, the
    coalescence members (judge.robust.peak_members, the same list) and a seeded sample
    (the search's), so a design whose sampled loop fails at a coalesced member or a
    random one is corrected before the judge's check."""
    from hsttune.judge.robust import peak_members
    from hsttune.solve import scenarios, session

    spec = load_spec(ROOT / "specs" / "robust.toml")
    prob = session.Problem(spec, session.ipopt_options(spec))
    values = {q.name: q.init for q in spec.params}
    ctl = prob.spec.controller(values)
    seen = []
    monkeypatch.setattr(scenarios, "fork_map", _recording_map(seen))
    scenarios.flown_scenarios(prob, _realized(ctl), ctl)
    s = prob.spec.uncertainty.search
    want = ([prob.uset.clip(sc.member) for sc in prob.scenarios]
            + peak_members(prob.spec, ctl, prob.uset) + prob.uset.sample(s.samples, s.seed))
    assert len(want) > len(prob.scenarios)
    assert [m.values for m in seen] == [m.values for m in want]


def test_the_screen_keeps_every_failing_member_and_the_nearest_per_requirement():
    """judge.robust.screened: of 40 members with two requirements whose slacks are known
    (a: 0..39, b: 39..0, member 17 unstable), n_min 3 and 5 % keep members 0-2 (a),
    37-39 (b) and 17; 25 % keeps 0-9 and 30-39 and 17."""
    from hsttune.judge.robust import MemberResult, screened
    from hsttune.judge.verdicts import Verdict
    from hsttune.model.uncertainty import Member

    judged = [MemberResult(Member({"i": float(i)}), i != 17,
                           (Verdict("a", True, float(i), "dB", 1.0),
                            Verdict("b", True, float(39 - i), "deg", 1.0)))
              for i in range(40)]
    keep = [int(j.member.values["i"]) for j in screened(judged, 3, 0.05)]
    assert keep == [0, 1, 2, 17, 37, 38, 39]
    keep = [int(j.member.values["i"]) for j in screened(judged, 3, 0.25)]
    assert keep == list(range(10)) + [17] + list(range(30, 40))


def test_the_tuners_flown_check_screens_the_searchs_own_candidates(monkeypatch):
    """After a search round on the same controller (problem.searched), the flown check
    judges the scenario models and the screened candidates of that search (by their
    continuous slacks; a corner once), not a fresh sample; for another controller it takes the full
    list (corners' scenarios, coalescence members, the seeded sample)."""
    from hsttune.judge.robust import screened, search_candidates
    from hsttune.solve import scenarios, session

    spec = load_spec(ROOT / "specs" / "robust.toml")
    prob = session.Problem(spec, session.ipopt_options(spec))
    values = json.loads((ROOT / "results" / "robust" / "design.json").read_text())["parameters"]
    ctl = prob.spec.controller(values)
    monkeypatch.setattr(scenarios, "FLOWN_SCREEN", (3, 0.05))
    judged = search_candidates(prob.spec, ctl, prob.uset, 40, 5)
    prob.searched = (ctl.values(), judged)
    seen = []
    monkeypatch.setattr(scenarios, "fork_map", _recording_map(seen))
    scenarios.flown_scenarios(prob, _realized(ctl), ctl)
    want = [prob.uset.clip(sc.member) for sc in prob.scenarios]
    want += [j.member for j in screened(judged, *scenarios.FLOWN_SCREEN)
             if j.member.key() not in {m.key() for m in want}]
    assert len(prob.scenarios) < len(want) < len(judged)
    assert [m.values for m in seen] == [m.values for m in want]
    seen.clear()
    other = prob.spec.controller({**values, "pid.kp": values["pid.kp"] * 1.01})
    scenarios.flown_scenarios(prob, _realized(other), other)
    assert len(seen) == len(prob.scenarios) + len(
        scenarios.peak_members(prob.spec, other, prob.uset)) + spec.uncertainty.search.samples


def _recording_map(seen: list):
    """A stand-in for judge.parallel.fork_map that records the members it is given and
    judges only the first as flown (what the flown check is asked to judge is tested)."""
    from hsttune.solve import scenarios

    def fake_map(fn, args, items, **kw):
        seen.extend(items)
        return [scenarios.member_flown(*args, m) for m in items[:1]]

    return fake_map


def _realized(ctl):
    from hsttune.model.discrete import realize

    return realize(ctl)


def test_a_scenario_models_rows_see_the_flown_loop_below_nyquist():
    """With the realization folded in (solve.scenarios.fold_flown), a scenario slot's
    margin rows are the margins' slack formula on the loop with its filter blocks as
    their matched 40 Hz sections (model.flownfilter, 1e-9 relative), and that loop agrees with
    the exact sampled-data loop of the member's plant (judge.sampled.sampled_loop of the
    stored realization) within 1 deg and 0.25 dB from 0.2 to 7.5 Hz away from the dipole
    poles and the plant's 0.88 Hz zeros (below 0.2 Hz the matched integrator's lead, up
    to 0.6 deg, is left out with the PID); the continuous filters above 0.4 of Nyquist."""
    import dataclasses

    from hsttune.judge.sampled import sampled_loop
    from hsttune.model.cplx import Cplx
    from hsttune.model.discrete import realize
    from hsttune.model.flownfilter import controller_flown_response
    from hsttune.model.loop import Context
    from hsttune.model.plant import delay_model
    from hsttune.solve import session
    from hsttune.solve.scenarios import fold_flown
    from hsttune.spec.requirements import Sites

    spec = load_spec(ROOT / "specs" / "robust.toml")
    prob = session.Problem(spec, session.ipopt_options(spec))
    values = {q.name: q.init for q in spec.params}
    prob.fold = True  # as the tuner sets it at the first flown failure
    fold_flown(prob, values)
    # each model carries the loop that binds for it, by the judge's worst slacks
    from hsttune.judge.robust import member_flown, member_verdicts

    ctl0, real0 = prob.spec.controller(values), realize(prob.spec.controller(values),
                                                         spec.implementation)
    for q in prob.scenarios:
        assert q.flown == (member_flown(prob.spec, real0, prob.uset, q.member).worst
                           <= member_verdicts(prob.spec, ctl0, prob.uset, q.member).worst)
    prob.scenarios[:] = [dataclasses.replace(q, flown=True) for q in prob.scenarios]
    b = prob.get()
    tr = b.tr
    scs = [session.rebias(prob.spec, s, values, tr.scenario_n) for s in prob.scenarios]
    p = tr.scenario_values(tr.param_values(session.guard_bias(tr, values), {}), scs)
    x = np.zeros(len(tr.lbx))
    x[tr.layout.free] = tr.encode(values)
    g = np.asarray(b.gfun(x, p)).ravel()
    sc = scs[0]
    f = p[tr._scen_layout[0]["f"]]
    on = p[tr._scen_layout[0]["on"]] > 0
    margins = next(r for r in sc.requirements if r.kind == "margins")
    ctl = prob.spec.controller(values)
    cont = Loop(ctl, sc.plant, delay_model(spec.delay))
    t = spec.implementation.sample_s

    def flown_l(fq):
        k = controller_flown_response(ctl, fq, t, (fq < 8.0).astype(float),
                                      spec.implementation.word)
        return cont.L(2j * np.pi * fq) / ctl.response(2j * np.pi * fq) * k

    lval = flown_l(f)
    consts = margins.constants(f, Context(sc.plant, spec.delay))
    want = np.asarray(margins.slack(Sites(np.arange(len(f)), Cplx(lval.real, lval.imag),
                                          consts)), dtype=float)
    rows = np.nonzero((np.array(tr.g_names) == "margins") & tr.g_scenario)[0][:tr.scenario_n]
    got = g[rows] + margins.backoff + tr.scenario_backoff(margins)
    mask = on & np.asarray(margins.site_mask(f), dtype=bool)
    np.testing.assert_allclose(got[mask], want[mask], rtol=1e-9, atol=1e-9)
    hi = f[f >= 8.0]
    np.testing.assert_allclose(flown_l(hi), cont.L(2j * np.pi * hi), rtol=1e-12)
    # the guard rows stay the continuous loop's: equal to the unfolded problem's
    prob.scenarios[:] = [dataclasses.replace(q, flown=False) for q in prob.scenarios]
    p0 = tr.scenario_values(tr.param_values(session.guard_bias(tr, values), {}),
                            [session.rebias(prob.spec, q, values, tr.scenario_n)
                             for q in prob.scenarios])
    g0 = np.asarray(b.gfun(x, p0)).ravel()
    guard = (np.array(tr.g_names) == "stability-guard") & tr.g_scenario
    assert guard.sum() == tr.n_scenarios
    np.testing.assert_allclose(g[guard], g0[guard], atol=1e-12)
    assert not np.allclose(g[rows], g0[rows])  # while the margin rows moved
    fc = np.geomspace(0.2, 7.5, 400)
    fc = fc[(np.abs(fc / 0.12 - 1) > 0.05) & (np.abs(fc / 0.66 - 1) > 0.05)
            & (np.abs(fc / 0.88 - 1) > 0.05)]
    flown = sampled_loop(realize(ctl, spec.implementation), sc.plant, spec.implementation)
    exact = flown.L(fc) / cont.L(2j * np.pi * fc)
    r = flown_l(fc) / cont.L(2j * np.pi * fc)
    np.testing.assert_allclose(np.degrees(np.angle(r / exact)), 0, atol=1.0)
    np.testing.assert_allclose(20 * np.log10(np.abs(r / exact)), 0, atol=0.25)
    assert np.degrees(np.angle(r[-1])) < -10  # what the continuous rows missed


def test_the_flown_formula_of_a_filter_is_its_stored_section():
    """model.flownfilter: a dipole, a so2 (complex, critically damped and real roots,
    zeta up to 2) and a lowpass2 evaluate to their realization by model.discrete
    (matched, float64 words) within 1e-11 from 0.01 Hz to Nyquist, and cos(sqrt(x)) by
    its series equals cos / cosh within 4e-15 (relative) on -120 <= x <= 30."""
    from hsttune.model.blocks import Block, Controller
    from hsttune.model.discrete import Implementation, realize
    from hsttune.model.flownfilter import cos_sqrt, flown_section, unit_delay

    impl = Implementation(word="float64")
    f = np.geomspace(0.01, 19.9, 400)
    cases = [("so2", {"f_zero_hz": 13.9, "zeta_zero": 0.0227, "f_pole_hz": 19.0,
                      "zeta_pole": 0.32}),
             ("so2", {"f_zero_hz": 12.3, "zeta_zero": 2.0, "f_pole_hz": 7.3, "zeta_pole": 1.0}),
             ("so2", {"f_zero_hz": 12.3, "zeta_zero": 1.3, "f_pole_hz": 7.3,
                      "zeta_pole": 0.999999}),
             ("lowpass2", {"f_hz": 19.0, "zeta": 0.3197}), ("lowpass2", {"f_hz": 5.0, "zeta": 1.0}),
             ("dipole", {"f_zero_hz": 0.22, "zeta_zero": 1.73, "f_pole_hz": 0.12}),
             ("dipole", {"f_zero_hz": 0.33, "zeta_zero": 0.2, "f_pole_hz": 0.66})]
    for kind, v in cases:
        want = realize(Controller((Block(kind, v, "b"),)), impl).response(f)
        got = flown_section(kind, v, unit_delay(f, impl.sample_s), impl.sample_s)
        np.testing.assert_allclose(got / want, 1, rtol=0, atol=1e-11, err_msg=kind)
    # a dipole's fixed pole coefficient as stored: the float32 section within 1e-3 (0.01
    # dB: the numerator's rounding, left exact) from DC to Nyquist and at +-0.05-0.1 % of
    # its 0.12 Hz pole, where the unrounded pole is off by 0.6-1.4 dB
    v = {"f_zero_hz": 0.1074, "zeta_zero": 0.2, "f_pole_hz": 0.12}
    near = 0.12 * np.array([0.999, 0.9995, 1.0005, 1.001])
    fp = np.r_[0.001, near, 1.0, 19.0]
    stored = realize(Controller((Block("dipole", v, "b"),))).response(fp)
    wp = unit_delay(fp, impl.sample_s)
    got = flown_section("dipole", v, wp, impl.sample_s, word="float32")
    np.testing.assert_allclose(got / stored, 1, rtol=0, atol=1e-3)
    exact = flown_section("dipole", v, wp, impl.sample_s)
    assert np.all(np.abs(20 * np.log10(np.abs(exact / stored)))[1:5] > 0.5)
    x = np.linspace(-120, 30, 301)
    ref = np.where(x >= 0, np.cos(np.sqrt(np.abs(x))), np.cosh(np.sqrt(np.abs(x))))
    np.testing.assert_allclose((cos_sqrt(x) - ref) / np.cosh(np.sqrt(np.abs(x))), 0, atol=4e-15)


def test_the_filters_spec_bounds_keep_the_loop_shape_it_states():
    """specs/robust.toml: the issue's set (delta +-30 %, every mode +-10 % on its own,
    damping 0.0025-0.01, modal gains +-30 %) and requirements, and bounds under which the
    PID's zeros have zeta = 1/(2 sqrt(Ki Kd)) >= 0.3, every dipole zero zeta >= 0.2 and
    every filter pole zeta <= 1 (none above Nyquist)."""
    spec = load_spec(ROOT / "specs" / "robust.toml")
    u = spec.uncertainty
    assert u.delta == (-0.3, 0.3) and u.mode_frequency == (-0.1, 0.1)
    assert u.grouping == "independent"
    assert u.zeta == (0.0025, 0.01) and u.modal_gain == (-0.3, 0.3)
    assert [(r.name, r.kind) for r in spec.requirements] == [
        ("margins", "margins"), ("rolloff", "rolloff"), ("attenuation", "attenuation"),
        ("bandwidth", "bandwidth"), ("integral", "low_frequency_gain"), ("torque", "torque")]
    req = {r.name: r for r in spec.requirements}
    assert (req["margins"].gm_db, req["margins"].pm_deg) == (5.0, 20.0)
    assert req["attenuation"].rel_band == 0.03 and req["attenuation"].min_db == 20.0
    assert not req["bandwidth"].robust and req["torque"].max_nm == 2.5
    assert spec.uncertainty.search.stages == (1.0,)
    q = {p.name: p for p in spec.params}
    assert 1 / (2 * np.sqrt(q["pid.ki"].upper * q["pid.kd"].upper)) >= 0.3
    for name, p in q.items():
        if name.startswith("dipole") and name.endswith("zeta_zero"):
            assert p.lower >= 0.2
        if name.endswith("zeta_pole") or name == "rolloff.zeta":
            assert p.upper <= 1.0
        if name.endswith("f_pole_hz") and p.free:
            assert p.upper < 20.0


def test_the_nominal_flown_correction_leaves_folded_scenario_rows_alone():
    """Transcription.param_values: the scenario rows have their own relaxations.  With
    relax margins -0.3 and scenario_relax {} (solve.tuner once the scenario rows are the
    flown loop's) the nominal margin rows move by -0.3 exactly and the scenario rows not
    at all; without scenario_relax both move (the correction as before the fold)."""
    from hsttune.solve import session

    spec = load_spec(ROOT / "specs" / "robust.toml")
    prob = session.Problem(spec, session.ipopt_options(spec))
    values = {q.name: q.init for q in spec.params}
    b = prob.get()
    tr = b.tr
    scs = [session.rebias(prob.spec, s, values, tr.scenario_n) for s in prob.scenarios]
    x = np.zeros(len(tr.lbx))
    x[tr.layout.free] = tr.encode(values)
    bias = session.guard_bias(tr, values)

    def rows(**kw):
        p = tr.scenario_values(tr.param_values(bias, {}, **kw), scs)
        return np.asarray(b.gfun(x, p)).ravel()

    base, apart, shared = rows(), rows(relax={"margins": -0.3}, scenario_relax={}), \
        rows(relax={"margins": -0.3})
    m = np.array(tr.g_names) == "margins"
    nom, scen = m & ~tr.g_scenario, m & tr.g_scenario
    assert nom.sum() > 100 and scen.sum() > 100
    np.testing.assert_allclose(apart[nom] - base[nom], -0.3, atol=1e-12)
    np.testing.assert_allclose(apart[scen], base[scen], atol=1e-12)
    np.testing.assert_allclose(shared[scen] - base[scen], -0.3, atol=1e-9)



def test_a_scenarios_room_for_an_exchange_is_its_worse_loop_once_folded():
    """solve.scenarios._exchange_slack: before any flown failure (no realization) a
    scenario's room is its worst continuous slack; once folded it is the worse of that
    and its worst slack as flown (the judge's member_flown), so a member admitted for a
    flown failure is not handed away as loose.  On the committed design and a coalesced member
    of specs/robust.toml the two differ, and each equals the judge's own figure."""
    from hsttune.judge.robust import member_flown, member_verdicts, peak_members
    from hsttune.solve import session
    from hsttune.solve.scenarios import _exchange_slack

    spec = load_spec(ROOT / "specs" / "robust.toml")
    prob = session.Problem(spec, session.ipopt_options(spec))
    values = json.loads((ROOT / "results" / "robust" / "design.json").read_text())["parameters"]
    ctl = prob.spec.controller(values)
    real = _realized(ctl)
    pairs = [(m, member_verdicts(prob.spec, ctl, prob.uset, m).worst,
              member_flown(prob.spec, real, prob.uset, m).worst)
             for m in peak_members(prob.spec, ctl, prob.uset)]
    m, cont, flown = max(pairs, key=lambda t: abs(t[1] - t[2]))
    assert abs(cont - flown) > 0.05  # a coalesced member: GM 5.51 dB, 5.09 dB as flown
    assert _exchange_slack(prob, ctl, None, m) == pytest.approx(cont, abs=1e-12)
    assert _exchange_slack(prob, ctl, real, m) == pytest.approx(min(cont, flown), abs=1e-12)


def test_refined_points_are_never_put_on_a_dipole_pole(monkeypatch):
    """solve.scenarios.refine_scenarios drops a failing frequency that sits on a fixed
    on-axis controller pole (a dipole's: |L| is infinite there and no grid point is
    placed on it); the others join the scenario model's refined points."""
    from types import SimpleNamespace

    from hsttune.judge.verdicts import Verdict
    from hsttune.solve import scenarios, session

    spec = load_spec(ROOT / "specs" / "robust.toml")
    prob = session.Problem(spec, session.ipopt_options(spec))
    values = {q.name: q.init for q in spec.params}
    ctl = prob.spec.controller(values)
    fails = (Verdict("margins", False, -1.0, "deg", 0.1176 * (1 + 1e-9)),
             Verdict("attenuation", False, -1.0, "dB", 0.1190))

    def judged(*a, **kw):
        return SimpleNamespace(ok=False, verdicts=fails, unstable_pole_hz=())

    monkeypatch.setattr(scenarios, "plant_verdicts", judged)
    assert scenarios.refine_scenarios(prob, ctl) == len(prob.scenarios)
    for sc in prob.scenarios:
        assert sc.refined_hz == (0.1190,)


def _kp_design(scale: float):
    spec = load_spec(ROOT / "specs" / "robust.toml")
    values = json.loads((ROOT / "results" / "robust" / "design.json").read_text())["parameters"]
    values = {**values, "pid.kp": values["pid.kp"] * scale}
    return spec, spec.controller(values)


def test_the_screen_finds_every_failing_member_and_agrees_near_the_limits():
    """judge.screen.screen_slacks against the exact judge (member_verdicts) on the
    committed design with kp x 1.2 (members of specs/robust.toml that fail the margins
    and the roll-off): every member the exact judge fails has a negative screened slack,
    none that it meets does, and where the exact slack is within 3 (dB or deg) of its
    limit the screened one agrees to 0.01 (the screen interpolates on its grid where the
    judge refines)."""
    from hsttune.judge.robust import member_requirements, member_verdicts, peak_members
    from hsttune.judge.screen import KINDS, screen_slacks

    spec, ctl = _kp_design(1.2)
    uset = spec.uncertainty.build(hst_plant())
    members = uset.corners() + peak_members(spec, ctl, uset) + uset.sample(160, 7)
    reqs = [r for r in member_requirements(spec, uset, uset.nominal_plant) if r.kind in KINDS]
    sl = screen_slacks(spec, ctl, uset, members, reqs)
    n_fail = 0
    for i, m in enumerate(members):
        j = member_verdicts(spec, ctl, uset, m)
        n_fail += not j.ok
        assert (not j.ok) == bool(np.any(sl[i] < 0)), (m.label, sl[i])
        for c, r in enumerate(reqs):
            v = next(v for v in j.verdicts if v.name == r.name)
            if (abs(v.slack) < 3
                    and not (r.kind == "margins" and np.sign(v.slack) != np.sign(sl[i, c]))):
                assert sl[i, c] == pytest.approx(v.slack, abs=0.01), (r.name, m.label)
    assert n_fail >= 3


def test_the_screen_marks_unstable_members_as_the_closed_loop_poles_do():
    """The screen's stability (one batched eigenvalue call) on members either side of the
    committed design's stable delta interval (the judge's own bisection, delta_intervals),
    at the nominal modes and with every mode 5 % low: a member is -inf in every column
    exactly when its closed loop has a pole in the right half plane (the loop's own
    eigenvalues, an independent computation), and both kinds occur."""
    from hsttune.judge.screen import KINDS, screen_slacks
    from hsttune.model.plant import delay_model

    spec, ctl = _kp_design(1.0)
    uset = spec.uncertainty.build(hst_plant())
    (lo, up), _ = delta_intervals(spec, ctl, None)
    nom = uset.nominal().values
    low = {k: (-0.05 if k.startswith("f_scale") else v) for k, v in nom.items()}
    members = [Member({**base, "delta": d}, f"delta {d:g}")
               for base in (nom, low) for d in (lo * 1.05, lo * 0.95, up * 0.95, up * 1.05)]
    reqs = [r for r in member_requirements(spec, uset, uset.nominal_plant) if r.kind in KINDS]
    sl = screen_slacks(spec, ctl, uset, members, reqs)
    unstable = []
    for m, row in zip(members, sl):
        poles = Loop(ctl, uset.plant(m), delay_model(spec.delay)).closed_loop_poles()
        unstable.append(bool(poles.real.max() >= 0))
        assert np.all(np.isneginf(row)) == unstable[-1], (m.label, row)
        assert unstable[-1] or np.all(np.isfinite(row)), (m.label, row)
    assert unstable[:4] == [True, False, False, True]  # at the nominal modes: the interval
    assert any(unstable[4:]) and not all(unstable[4:])


def test_the_search_judges_exactly_the_members_the_screen_keeps(monkeypatch):
    """judge.robust.search_candidates: the corners and the coalescence members always,
    and of the sample those with a screened slack below its kind's SCREEN_KEEP or among the
    SCREEN_WORST smallest of a requirement: every failing member of the sample is judged,
    and far fewer than the whole sample (kp x 1.2 of the committed design)."""
    from hsttune.judge import robust

    spec, ctl = _kp_design(1.2)
    uset = spec.uncertainty.build(hst_plant())
    judged = robust.search_candidates(spec, ctl, uset, 160, 7)
    fixed = uset.corners() + robust.peak_members(spec, ctl, uset)
    keys = [j.member.key() for j in judged]
    assert keys[:len(fixed)] == [m.key() for m in fixed]
    failing = [m for m in uset.sample(160, 7)
               if not robust.member_verdicts(spec, ctl, uset, m).ok]
    assert failing and all(m.key() in keys for m in failing)
    assert len(judged) - len(fixed) < 0.5 * 160
    assert robust.SCREEN_KEEP["low_frequency_gain"] < 0.5  # below that room on all

"""The process's NLP cache (hsttune.solve.nlpcache): the same NLP is built once, a
changed one never served from an earlier build, and what the cache serves solves to
what a fresh build solves to."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from hsttune import load_spec
from hsttune.solve import nlpcache, session, transcription
from hsttune.solve.tuner import tune

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def spec():
    nlpcache.clear()
    yield load_spec(ROOT / "specs" / "classical.toml")
    nlpcache.clear()


def _key(spec, opts=None):
    p = session.Problem(spec, opts or session.ipopt_options(spec))
    return nlpcache.nlp_key(p.spec, p.base_hz, p.n_scenarios, p.opts)


def _with_req(spec, name, **kw):
    return dataclasses.replace(spec, requirements=tuple(
        dataclasses.replace(r, **kw) if r.name == name else r for r in spec.requirements))


def _with_param(spec, name, **kw):
    return dataclasses.replace(spec, blocks=tuple(dataclasses.replace(b, params=tuple(
        dataclasses.replace(p, **kw) if p.name == name else p for p in b.params))
        for b in spec.blocks))


def _rel(a: dict, b: dict) -> float:
    return max(abs(a[k] - b[k]) / max(abs(b[k]), 1e-300) for k in b)


def test_the_key_follows_what_enters_the_graph(spec, monkeypatch):
    """Equal for another reading of the same file, for other bounds, another
    time-domain limit and other thresholds (none is in the graph: bounds and thresholds
    are passed at solve time); different for what the graph bakes in: the margins (not
    thresholds: see Margins), a roll-off band, hard or soft, a fixed parameter's value,
    another objective, other Ipopt options, another symbol type."""
    k = _key(spec)
    assert _key(load_spec(ROOT / "specs" / "classical.toml")) == k
    assert _key(_with_param(spec, "pid.kp", upper=30.0)) == k
    assert _key(_with_req(spec, "torque", max_nm=2.0)) == k
    assert _key(_with_req(spec, "rolloff", min_db=20.0)) == k
    assert _key(_with_req(spec, "transient_goal", max_arcsec2_s=0.003)) == k
    assert _key(_with_req(spec, "attenuation", min_db=25.0)) == k
    assert _key(_with_req(spec, "margins", gm_db=6.0)) != k
    assert _key(_with_req(spec, "margins", pm_deg=30.0)) != k
    assert _key(_with_req(spec, "rolloff", band_hz=(10.0, 17.0))) != k
    assert _key(_with_req(spec, "rolloff", hard=False)) != k
    assert _key(_with_param(spec, "dipole1.f_pole_hz", init=0.121, lower=0.121,
                            upper=0.121)) != k
    assert _key(dataclasses.replace(spec, objective=type(spec.objective)("none"))) != k
    assert _key(spec, session.ipopt_options(spec, verbose=True)) != k
    monkeypatch.setattr(transcription, "SYM", __import__("casadi").SX)
    assert _key(spec) != k


def _rows(b, spec, values=None):
    values = values or {q.name: q.init for q in spec.params}
    x = np.zeros(len(b.tr.lbx))
    x[b.tr.layout.free] = b.tr.encode(values)
    return np.asarray(b.gfun(x, b.tr.param_values(0.0))).ravel()


def test_sweep_points_share_one_nlp_and_solve_their_own_threshold(spec):
    """The points of the rolloff sweep (min_db 6, 20, 30 dB; hard, soft goals dropped)
    are one NLP: one build, then hits, the same solver objects.  Each point's roll-off
    rows at the same design are the 6 dB point's minus (min_db - 6) (1e-9), every
    other row equal (1e-12): the threshold each point solves for is its own."""
    from hsttune.spec.sweeps import parse_pareto, point_spec

    sw = next(s for s in parse_pareto(spec).sweeps if s.bound == "rolloff.min_db")
    built = {v: session.Problem(point_spec(spec, sw, v),
                                session.ipopt_options(spec)).get() for v in (6.0, 20.0, 30.0)}
    assert (nlpcache.CACHE.misses, nlpcache.CACHE.hits) == (1, 2)
    assert built[20.0].cold._lazy is built[6.0].cold._lazy and built[30.0].gfun is built[6.0].gfun
    pspec = point_spec(spec, sw, 6.0)
    g = {v: _rows(b, pspec) for v, b in built.items()}
    names = np.array(built[6.0].tr.g_names)
    rows = (names == "rolloff") & ~built[6.0].tr.g_slot
    assert rows.sum() > 10
    for v in (20.0, 30.0):
        assert np.allclose(g[v][rows] - g[6.0][rows], 6.0 - v, atol=1e-9, rtol=0)
        assert np.allclose(g[v][names != "rolloff"], g[6.0][names != "rolloff"], atol=1e-12,
                           rtol=0)


def test_a_baked_in_change_is_built_anew_with_its_own_rows(spec):
    """The gain margin is baked into the graph: gm_db 5 -> 6 dB builds a second NLP
    (a miss), whose margin rows at the same design are the first's less
    (m/5)^2 - (m/6)^2 with m = 20 log10 |L| at each row (1e-9), the rows of the NLP
    as built for 6 dB, not the old graph's."""
    b5 = session.Problem(spec, session.ipopt_options(spec)).get()
    spec6 = _with_req(spec, "margins", gm_db=6.0)
    b6 = session.Problem(spec6, session.ipopt_options(spec6)).get()
    assert ((nlpcache.CACHE.misses, nlpcache.CACHE.hits) == (2, 0)
            and b6.cold._lazy is not b5.cold._lazy)
    g5, g6 = _rows(b5, spec), _rows(b6, spec)
    names = np.array(b5.tr.g_names)
    rows = (names == "margins") & ~b5.tr.g_slot
    values = {q.name: q.init for q in spec.params}
    from hsttune.judge.validate import loop_of

    lval = loop_of(spec, spec.controller(values)).L(2j * np.pi * b5.tr.g_f_hz[rows])
    m = 20 * np.log10(np.abs(lval))
    assert np.allclose(g5[rows] - g6[rows], (m / 5) ** 2 - (m / 6) ** 2, atol=1e-9, rtol=1e-9)
    assert np.allclose(g5[names != "margins"], g6[names != "margins"], atol=1e-12, rtol=0)


@pytest.mark.slow
def test_a_cached_retune_gives_the_fresh_design(spec):
    """A second tune of the same spec (read again) builds nothing (one miss, then
    hits only) and returns the first tune's design (1e-9)."""
    r1 = tune(spec, starts=1)
    misses = nlpcache.CACHE.misses
    r2 = tune(load_spec(ROOT / "specs" / "classical.toml"), starts=1)
    assert nlpcache.CACHE.misses == misses and nlpcache.CACHE.hits >= 1
    assert r1.success and r2.success
    assert _rel(r2.values, r1.values) < 1e-9


@pytest.mark.slow
def test_a_changed_threshold_tunes_to_what_a_fresh_build_gives(spec):
    """After a tune at rolloff.min_db = 6 dB, a tune at 20 dB (the same NLP, its
    threshold passed) returns the design a tune at 20 dB from an empty cache returns
    (1e-9), and that design differs from the 6 dB one (it has the larger roll-off the
    new bound demands)."""
    spec20 = _with_req(spec, "rolloff", min_db=20.0)
    r6 = tune(spec, starts=1)
    misses = nlpcache.CACHE.misses
    r20 = tune(spec20, starts=1)
    assert nlpcache.CACHE.misses == misses  # no build: the threshold is a parameter
    nlpcache.clear()
    fresh = tune(spec20, starts=1)
    assert r6.success and r20.success and fresh.success
    assert _rel(r20.values, fresh.values) < 1e-9
    assert _rel(r20.values, r6.values) > 1e-3
    sup = [r.validation.metrics.suppression_db for r in (r6, r20)]
    assert sup[1] >= 20.0 - 1e-6 and sup[0] < 20.0 - 1e-3, sup


@pytest.mark.slow
def test_changed_bounds_hit_the_cache_and_are_honoured(spec):
    """pid.ki's lower bound raised from 0.01 to 0.02 (the 0.01 optimum's ki sits on it):
    the cached NLP is used (no build), with the new bounds: ki ends at 0.02, and the
    design is the one a fresh build finds (1e-9)."""
    tune(spec, starts=1)
    misses = nlpcache.CACHE.misses
    spec2 = _with_param(spec, "pid.ki", lower=0.02)
    r = tune(spec2, starts=1)
    assert nlpcache.CACHE.misses == misses
    nlpcache.clear()
    fresh = tune(spec2, starts=1)
    assert r.success and fresh.success
    assert r.values["pid.ki"] == pytest.approx(0.02, rel=1e-9)
    assert _rel(r.values, fresh.values) < 1e-9


def test_the_cache_is_bounded_least_recently_used_and_clears():
    """Size 2: a third NLP evicts the least recently used one; clear() empties it."""
    c = nlpcache.NlpCache(2)
    built = []

    def make(k):
        return lambda: built.append(k) or k

    for k in ("a", "b", "a", "c", "a", "b"):
        assert c.get(k, make(k)) == k
    assert built == ["a", "b", "c", "b"]  # "b" was evicted by "c", "a" kept (recently used)
    assert (c.hits, c.misses, len(c)) == (2, 4, 2)
    c.clear()
    assert (c.hits, c.misses, len(c)) == (0, 0, 0)
    off = nlpcache.NlpCache(0)
    off.get("a", make("a"))
    off.get("a", make("a"))
    assert len(off) == 0 and built[-2:] == ["a", "a"]


def test_the_judges_slack_is_the_formula_written_out():
    """The thresholds' attributes leave the judge's numpy slack as it was: the margins'
    and the transient's slack (its bound read through ``level_db``) equal their formulas
    written out with numpy, bit for bit."""
    from hsttune.model.cplx import Cplx
    from hsttune.spec.requirements import Margins, Sites, Transient

    rng = np.random.default_rng(3)
    lval = rng.normal(size=50) * 3 + 1j * rng.normal(size=50) * 3
    site = Sites(np.arange(50), Cplx(lval.real, lval.imag), {"c": rng.uniform(size=50)})
    m = Margins("m", pm_deg=38.5, gm_db=7.5)
    a2 = lval.real**2 + lval.imag**2
    want = ((1.0 + lval.real / np.sqrt(a2)) / 2.0 / np.sin(np.radians(38.5) / 2) ** 2
            + (10.0 * np.log10(a2) / 7.5) ** 2 - 1.0)
    assert np.array_equal(m.slack(site), want)
    t = Transient("t", max_arcsec2_s=0.002)
    abs2 = (1.0 + lval.real) ** 2 + lval.imag**2
    want = 10.0 * np.log10(0.002) - 10.0 * np.log10(np.sum(site.const["c"] / abs2))
    assert t.slack(site) == want


@pytest.mark.slow
def test_a_tune_does_not_depend_on_the_tunes_before_it(spec):
    """A poor start's direct solve (draw 2 of the bench's uniform draws, continuation
    off: a long non-convex path, which qpOASES's hot start from an earlier tune's last QP
    once turned from a failure into a validated design) ends where it ends from an empty
    cache, after a multi-start tune of the same NLP: the same iterations per solver and
    the same design (1e-12)."""
    from hsttune.solve.tuner import uniform_starts

    poor = uniform_starts(spec, 3, 20240613)[2]
    direct = dataclasses.replace(spec, solver=dataclasses.replace(spec.solver,
                                                                  continuation=False))
    with np.errstate(all="ignore"):
        first = tune(direct, starts=1, init=poor)
        tune(spec, starts=2)
        again = tune(direct, starts=1, init=poor)
    assert nlpcache.CACHE.misses >= 1 and nlpcache.CACHE.hits >= 2
    assert first.success and again.success  # draw 2 validates (SQP alone, 120 iterations)
    for k in ("iterations_sqp", "iterations_ipopt"):
        assert again.stats[k] == first.stats[k]
    assert _rel(again.values, first.values) < 1e-12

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
    return nlpcache.nlp_key(p.spec, p.base_hz, p.n_scenarios, p.opts,
                            session.sqp_options(p.spec))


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
    """Equal for another reading of the same file, for other bounds and for another
    time-domain limit (none enters the graph); different for a threshold, a fixed
    parameter's value, another objective, other Ipopt options or another symbol type."""
    k = _key(spec)
    assert _key(load_spec(ROOT / "specs" / "classical.toml")) == k
    assert _key(_with_param(spec, "pid.kp", upper=30.0)) == k
    assert _key(_with_req(spec, "torque", max_nm=2.0)) == k
    assert _key(_with_req(spec, "rolloff", min_db=6.5)) != k
    assert _key(_with_req(spec, "transient_goal", max_arcsec2_s=0.003)) != k
    assert _key(_with_param(spec, "dipole1.f_pole_hz", init=0.121, lower=0.121,
                            upper=0.121)) != k
    assert _key(dataclasses.replace(spec, objective=type(spec.objective)("none"))) != k
    assert _key(spec, session.ipopt_options(spec, verbose=True)) != k
    monkeypatch.setattr(transcription, "SYM", __import__("casadi").SX)
    assert _key(spec) != k


def test_a_changed_threshold_is_built_anew_with_its_own_rows(spec):
    """rolloff.min_db 6 -> 20 dB: a second NLP is built (a cache miss), and its roll-off
    rows at the same point are the first NLP's minus 14 dB (1e-9): the old graph,
    with 6 dB baked in, is not what the second Problem solves."""
    b6 = session.Problem(spec, session.ipopt_options(spec)).get()
    spec20 = _with_req(spec, "rolloff", min_db=20.0)
    b20 = session.Problem(spec20, session.ipopt_options(spec20)).get()
    assert (nlpcache.CACHE.misses, nlpcache.CACHE.hits) == (2, 0)
    values = {q.name: q.init for q in spec.params}
    x = np.zeros(len(b6.tr.lbx))
    x[b6.tr.layout.free] = b6.tr.encode(values)
    p = b6.tr.param_values(0.0)
    g6, g20 = (np.asarray(b.gfun(x, p)).ravel() for b in (b6, b20))
    rows = (np.array(b6.tr.g_names) == "rolloff") & ~b6.tr.g_slot
    assert rows.sum() > 10
    assert np.allclose(g20[rows] - g6[rows], -14.0, atol=1e-9, rtol=0)
    others = np.array(b6.tr.g_names) != "rolloff"
    assert np.allclose(g20[others], g6[others], atol=1e-12, rtol=0)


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
    """After a tune at rolloff.min_db = 6 dB, a tune at 20 dB returns the design a
    tune at 20 dB from an empty cache returns (1e-9), and that design differs from the
    6 dB one (it has the larger roll-off the new bound demands)."""
    spec20 = _with_req(spec, "rolloff", min_db=20.0)
    r6 = tune(spec, starts=1)
    r20 = tune(spec20, starts=1)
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

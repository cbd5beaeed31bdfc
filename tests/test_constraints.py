"""The transcription against the numeric formulas, and the margin constraint's implication."""

import casadi as ca
import numpy as np
import pytest

from hsttune.model.blocks import BLOCK_KINDS, Block
from hsttune.solve.transcription import CASADI, Transcription, nlp_grid_hz
from hsttune.model.cplx import Cplx
from hsttune.model.designs import published
from hsttune.model.loop import Context, Loop
from hsttune.spec.requirements import Margins, Sites, sensitivity_integral
from hsttune.spec.specfile import load_spec
from hsttune.judge.validate import grid_slack

F_HZ = np.geomspace(0.01, 19.0, 200)
VALUES = {
    "pid": {"kp": 7.72, "ki": 0.492, "kd": 0.948},
    "pid_fir": {"kp": 9.0, "ki": 0.05, "kd": 0.5, "fir_a": 0.2946},
    "dipole": {"f_zero_hz": 0.124, "zeta_zero": 0.364, "f_pole_hz": 0.12},
    "so2": {"f_zero_hz": 13.85, "zeta_zero": 0.001, "f_pole_hz": 7.16, "zeta_pole": 0.7},
    "lowpass2": {"f_hz": 9.29, "zeta": 0.862},
}


@pytest.mark.parametrize("kind", list(BLOCK_KINDS))
def test_symbolic_and_numeric_block_agree(kind):
    """The same formula on CasADi symbols and on numpy arrays: 1e-10 relative."""
    vals = VALUES[kind]
    syms = {k: ca.SX.sym(k) for k in vals}
    s = Cplx(ca.DM.zeros(len(F_HZ)), ca.DM(2 * np.pi * F_HZ), CASADI)
    out = BLOCK_KINDS[kind].formula(s, **syms)
    fun = ca.Function("b", list(syms.values()), [out.re, out.im])
    re, im = fun(*vals.values())
    sym = np.asarray(re).ravel() + 1j * np.asarray(im).ravel()
    num = Block(kind, vals).response(2j * np.pi * F_HZ)
    assert np.max(np.abs(sym - num) / np.abs(num)) < 1e-10


@pytest.fixture(scope="module")
def classical_nlp():
    spec = load_spec("specs/classical.toml")
    return spec, Transcription(spec, nlp_grid_hz(spec))


def test_nlp_constraints_equal_the_analysis_slack(classical_nlp):
    """At the published classical design, every NLP row equals the validation's
    slack formula (minus the NLP back-off) at the same grid point."""
    spec, tr = classical_nlp
    values = published("classical").values()
    x = np.zeros(len(tr.lbx))  # objective epigraph and soft-requirement slacks at 0
    x[: len(spec.free)] = tr.encode(values)
    g = np.asarray(tr.constraint_function()(x, tr.param_values(0.0))).ravel()
    names = np.array(tr.g_names)
    loop = Loop.of(spec.controller(values), spec.delay)
    ctx = Context(loop.plant, spec.delay)
    checked = 0
    for r in spec.requirements:
        if not r.in_nlp:
            continue
        sl, _ = grid_slack(r, loop, tr.f_hz, ctx)
        rows = g[(names == r.name) & ~tr.g_slot]
        assert len(rows) == len(sl) > 0
        assert np.allclose(rows + r.backoff, sl, rtol=1e-9, atol=1e-9)
        checked += 1
    assert checked == sum(r.in_nlp for r in spec.requirements) >= 5


def test_margin_constraint_implies_the_margins():
    """On the unit circle the slack is >= 0 exactly where the angular distance
    from -1 is >= PM; on the negative real axis exactly where |20 log|L|| >= GM."""
    req = Margins("m", pm_deg=20.0, gm_db=5.0)
    phi = np.radians(np.linspace(-179.9, 179.9, 3601))
    lval = np.exp(1j * phi)
    sl = req.slack(Sites(np.arange(len(phi)), Cplx(lval.real, lval.imag), {}))
    dist = 180 - np.abs(np.degrees(phi))
    assert np.all((sl >= -1e-12) == (dist >= 20 - 1e-9))
    mag_db = np.linspace(-20, 20, 4001)
    lval = -(10 ** (mag_db / 20)) + 0j
    sl = req.slack(Sites(np.arange(len(mag_db)), Cplx(lval.real, lval.imag), {}))
    assert np.all((sl >= -1e-12) == (np.abs(mag_db) >= 5 - 1e-9))


def test_margin_constraint_rejects_and_accepts_designs():
    """A loop whose margins the analysis finds below the minima has a negative
    slack somewhere on the dense grid; one above them has none."""
    from hsttune.judge.analysis import analysis_grid_hz, analyze

    ctx = Context(Loop.of(published("classical")).plant, "paper")
    for name, pm, gm, ok in (("classical", 20, 5, True), ("hinf", 37.0, 5.5, False)):
        loop = Loop.of(published(name))
        m = analyze(loop, simulate=False)
        sl, _ = grid_slack(Margins("m", pm_deg=pm, gm_db=gm), loop, analysis_grid_hz(loop), ctx)
        assert (m.phase_margin_deg >= pm and m.gain_margin_db >= gm) == ok
        assert (sl.min() >= 0) == ok


def test_bode_integral_is_zero_iff_stable():
    """Bode's sensitivity integral: 0 for the stable published designs, and
    -pi * sum Re(q) for an unstable loop (gain raised 6x)."""
    from hsttune.judge.analysis import analysis_grid_hz
    from hsttune.model.blocks import Controller

    unstable = Controller((Block("pid", {"kp": 7.72 * 6, "ki": 0.492, "kd": 0.948}, "pid"),)
                          + published("classical").blocks[1:])
    for k, stable in ((published("classical"), True), (published("hinf"), True), (unstable, False)):
        loop = Loop.of(k)
        f = analysis_grid_hz(loop, n_log=20000, n_per_resonance=201)
        f = f[f <= 100]
        lval = loop.L(2j * np.pi * f)
        est = sensitivity_integral(Cplx(lval.real, lval.imag), 2 * np.pi * f, 3)
        q = loop.closed_loop_poles()
        exact = -np.pi * q.real[q.real > 0].sum()
        assert (exact == 0) == stable and (stable or exact < -0.5)
        assert est == pytest.approx(exact, abs=0.02 + 0.02 * abs(exact))


def test_relaxation_shifts_exactly_its_own_rows(classical_nlp):
    """A relaxation r of one requirement adds r to its rows (slots included)
    and to no other row; the guard's relaxation moves the guard row alone."""
    spec, tr = classical_nlp
    values = published("classical").values()
    x = np.zeros(len(tr.lbx))
    x[: len(spec.free)] = tr.encode(values)
    gf = tr.constraint_function()
    names = np.array(tr.g_names)
    g0 = np.asarray(gf(x, tr.param_values(0.0))).ravel()
    for name, r in (("margins", 0.7), ("rolloff", 3.25), ("stability-guard", 1.5)):
        g1 = np.asarray(gf(x, tr.param_values(0.0, relax={name: r}))).ravel()
        assert np.allclose(g1[names == name] - g0[names == name], r, atol=1e-12)
        assert np.array_equal(g1[names != name], g0[names != name])
    assert tr.relax_names[-1] == "stability-guard"
    assert set(tr.relax_names[:-1]) == {q.name for q in spec.requirements if q.in_nlp}


def test_bracketed_roots_are_the_analytic_roots_and_brentqs():
    """All brackets refined together: cos x in [k pi, (k+1) pi] gives (k + 1/2) pi to
    1e-12; the published designs' gain and phase crossings equal scipy's brentq one by
    one (xtol 1e-12 Hz) to 1e-11 Hz; an exact zero at a bracket end is returned as is."""
    from scipy.optimize import brentq

    from hsttune.judge.analysis import analysis_grid_hz
    from hsttune.judge.refine import bracketed_roots
    from hsttune.model.designs import published
    from hsttune.model.loop import Loop

    k = np.arange(8)
    got = bracketed_roots(np.cos, k * np.pi + 0.1, (k + 1) * np.pi - 0.2)
    assert np.allclose(got, (k + 0.5) * np.pi, atol=1e-12, rtol=0)
    assert bracketed_roots(np.sin, np.array([0.0]), np.array([1.0]))[0] == 0.0

    def holed(x):  # tanh(5 (x - 1.7)), not finite on (0.7, 1.1)
        return np.where((x > 0.7) & (x < 1.1), np.nan, np.tanh(5 * (x - 1.7)))

    got = bracketed_roots(holed, np.array([0.0, 1.5]), np.array([2.0, 2.0]))
    assert np.isnan(got[0]) and got[1] == pytest.approx(1.7, abs=1e-12)  # no false root
    for name in ("original", "classical", "hinf"):
        lp = Loop.of(published(name), "paper")
        f = analysis_grid_hz(lp)
        lv = lp.L(2j * np.pi * f)
        for fun, pick in (
                (lambda x: np.log(np.abs(lp.L(2j * np.pi * np.asarray(x)))),
                 np.sign(np.log(np.abs(lv[:-1]))) != np.sign(np.log(np.abs(lv[1:])))),
                (lambda x: lp.L(2j * np.pi * np.asarray(x)).imag,
                 (np.sign(lv.imag[:-1]) != np.sign(lv.imag[1:])) & (lv.real[:-1] < 0))):
            i = np.nonzero(pick)[0]
            want = [brentq(lambda x: float(fun(np.array([x]))[0]), f[j], f[j + 1], xtol=1e-12)
                    for j in i]
            assert len(i) >= 3
            assert np.allclose(bracketed_roots(fun, f[i], f[i + 1]), want, atol=1e-11, rtol=0)


def test_grid_slack_from_one_evaluation_of_L_is_per_requirement_evaluation():
    """validate evaluates L once on the union of the requirements' grids (_l_on: the dense
    grid's part is the analysis's own) and each requirement reads its sites from it: every
    slack the same, bit for bit, as evaluating L at that requirement's own sites, for every
    requirement the NLP carries (classical spec, its initial design and two others)."""
    from hsttune.judge.analysis import analysis_grid_hz
    from hsttune.judge.validate import _l_on, loop_of

    spec = load_spec("specs/classical.toml")
    init = {q.name: q.init for q in spec.free}  # the dipoles' poles stay at eq. (3)'s
    for scale in (1.0, 0.8, 1.3):
        loop = loop_of(spec, spec.controller({k: v * scale for k, v in init.items()}))
        ctx = Context(loop.plant, spec.delay, spec.scenario)
        f_dense = analysis_grid_hz(loop, spec_hz=spec.disturbance_hz)
        reqs = [r for r in spec.requirements if r.in_nlp]
        l_at = _l_on(loop, f_dense, np.concatenate([r.required_hz() for r in reqs]))
        # the dense grid's part is the analysis's L, computed once per loop and grid
        assert loop.responses(f_dense) is loop.responses(f_dense)
        assert not loop.responses(f_dense)["L"].flags.writeable
        for r in reqs:
            f_r = np.unique(np.concatenate([f_dense, r.required_hz()]))
            want, fw = grid_slack(r, loop, f_r, ctx)
            got, fg = grid_slack(r, loop, f_r, ctx, l_at)
            assert len(want) > 0
            np.testing.assert_array_equal(got, want)
            np.testing.assert_array_equal(fg, fw)
    off = np.array([0.123456789, 3.3333])  # not on the grid: evaluated there
    np.testing.assert_array_equal(l_at(off), loop.L(2j * np.pi * off))


def test_loop_responses_are_kept_only_on_the_loops_own_dense_grids():
    """Loop.responses is kept for a grid of Loop.dense_grid (the analysis's) only: on any
    other array, read-only or not, it is computed each time, so a view of an array
    changed since cannot be answered from the memo."""
    from hsttune.judge.analysis import analysis_grid_hz
    from hsttune.judge.validate import loop_of

    spec = load_spec("specs/classical.toml")
    loop = loop_of(spec, spec.controller({q.name: q.init for q in spec.free}))
    f = analysis_grid_hz(loop, spec_hz=spec.disturbance_hz)
    assert loop.responses(f) is loop.responses(f)
    base = np.array(f[:200])
    view = base.view()
    view.setflags(write=False)
    first = loop.responses(view)["L"].copy()
    base *= 1.5
    np.testing.assert_array_equal(loop.responses(view)["L"], loop.L(2j * np.pi * base))
    assert not np.array_equal(loop.responses(view)["L"], first)

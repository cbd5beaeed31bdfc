"""What replaces scipy.optimize in a tune (importing it cost a process 0.4 s): the
judge's bounded Brent against scipy's, which it transcribes (the same iterates bit for
bit, so the same verdicts, on the peaks the judge refines and on analytic cases), and
the flown check's pole matching against ``linear_sum_assignment``."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment, minimize_scalar

from hsttune.judge.brent import bounded_min, bounded_mins
from hsttune.model.designs import published
from hsttune.model.directform import assignment
from hsttune.model.loop import Loop

ROOT = Path(__file__).resolve().parents[1]


def _L_at(loop, f):
    """L at one frequency (Hz), as the judge's peaks took it one point at a time."""
    return complex(loop.L(np.array([2j * np.pi * f]))[0])


def _scipy(func, lo, hi, xatol, maxiter=500):
    r = minimize_scalar(func, bounds=(lo, hi), method="bounded",
                        options={"xatol": xatol, "maxiter": maxiter})
    return float(r.x), float(r.fun), int(r.nfev)


CASES = [  # (function, lo, hi, xatol)
    (lambda x: (x - 0.3) ** 2, 0.0, 1.0, 1e-5),            # interior minimum
    (lambda x: x, 0.0, 1.0, 1e-5),                          # minimum on the lower edge
    (lambda x: -x, 2.0, 7.0, 1e-9),                          # on the upper edge
    (lambda x: math.cos(x), 0.0, 2 * math.pi, 1e-12),       # at pi
    (lambda x: abs(x - 1.234567), 1.0, 2.0, 1e-10),         # kink: golden steps
    (lambda x: -1.0 / ((1 - x * x) ** 2 + (0.002 * x) ** 2), 0.99, 1.01, 1e-9 * 0.99),
]


@pytest.mark.parametrize("k", range(len(CASES)))
def test_bounded_min_is_scipys_step_for_step(k):
    func, lo, hi, xatol = CASES[k]
    assert bounded_min(func, lo, hi, xatol=xatol) == _scipy(func, lo, hi, xatol)


def test_analytic_minimum_found():
    x, fx, _ = bounded_min(lambda x: (x - 0.3) ** 2 + 2.0, 0.0, 1.0, xatol=1e-8)
    assert x == pytest.approx(0.3, abs=1e-7)
    assert fx == pytest.approx(2.0, abs=1e-12)


def test_iteration_limit_as_scipys():
    func = lambda x: math.sin(7 * x) + 0.1 * x  # noqa: E731
    got = bounded_min(func, 0.0, 3.0, xatol=1e-14, maxiter=5)
    assert got == _scipy(func, 0.0, 3.0, 1e-14, maxiter=5)
    assert got[2] == 5


def test_the_judges_peaks_as_scipys():
    """The refinement `_peak_db` runs: -|L| around the grid's best point, for the three
    published loops in the paper's delay model (the 14 Hz modes' peaks and the low band)."""
    for name in ("classical", "hinf", "original"):
        loop = Loop.of(published(name), "paper")
        f = np.geomspace(0.01, 100.0, 4001)
        mag = np.abs(loop.L(2j * np.pi * f))
        for lo, hi in ((10.0, 16.0), (0.05, 1.0), (1.0, 100.0)):
            sel = np.nonzero((f >= lo) & (f <= hi))[0]
            i = sel[np.argmax(mag[sel])]
            a, b = float(f[i - 1]), float(f[i + 1])
            func = lambda x: -abs(_L_at(loop, x))  # noqa: E731
            assert bounded_min(func, a, b, xatol=1e-9 * a) == _scipy(func, a, b, 1e-9 * a)


def test_brackets_stepped_together_as_one_at_a_time():
    """bounded_mins: each bracket's (x, fun, nfev) is bounded_min's alone, bit for bit, for
    brackets that end after different numbers of steps (one function with several minima
    and a kink, in arithmetic that is the same elementwise and scalar), and with an
    iteration limit."""
    def func(x):  # minima near 0.3 and 2.1, a kink at 1.234567, a slope
        return (x - 0.3) ** 2 * (x - 2.1) ** 2 + 0.1 * x + 0.05 * abs(x - 1.234567)
    brackets = [(0.0, 1.0, 1e-5), (1.5, 3.0, 1e-9), (1.0, 1.5, 1e-12), (0.2, 0.4, 1e-3),
                (-1.0, 4.0, 1e-10), (2.0, 2.2, 1e-9 * 2.0)]
    alone = [bounded_min(func, lo, hi, xatol=tol) for lo, hi, tol in brackets]
    got = bounded_mins(func, brackets)
    assert got == alone
    assert len({g[2] for g in got}) > 2  # the brackets ended at different steps
    assert got[0][0] == pytest.approx(0.3, abs=0.03)  # a minimum where it is
    lim = bounded_mins(func, brackets, maxiter=5)
    assert lim == [bounded_min(func, lo, hi, xatol=tol, maxiter=5) for lo, hi, tol in brackets]
    assert all(g[2] == 5 for g in lim)
    assert bounded_mins(func, []) == []


def test_the_judges_peaks_refined_together_as_one_at_a_time():
    """The analysis and the flown judge refine the 10-16 Hz peak and each telescope mode's
    window together (bounded_mins): the same (dB, Hz), bit for bit, as refining each one
    alone with the scalar -|L| (the earlier path), for the published loops and a range of
    controllers."""
    from hsttune import load_spec
    from hsttune.judge.analysis import (MODE_WINDOW_REL, TELESCOPE_BAND_HZ, _peaks_db,
                                        analysis_grid_hz)
    from hsttune.judge.sampled import fold_hz, sampled_loop

    spec = load_spec(ROOT / "specs" / "classical.toml")
    rng = np.random.default_rng(3)
    controllers = [published(n) for n in ("classical", "hinf", "original")]
    for _ in range(4):
        controllers.append(spec.controller({q.name: float(q.init * rng.uniform(0.8, 1.25))
                                            for q in spec.params}))
    for ctl in controllers:
        loop = Loop.of(ctl, "paper")
        f = analysis_grid_hz(loop)
        mag = np.abs(loop.L(2j * np.pi * f))
        bands = [TELESCOPE_BAND_HZ] + [(fm * (1 - MODE_WINDOW_REL), fm * (1 + MODE_WINDOW_REL))
                                       for fm in loop.plant.f_modes_hz
                                       if TELESCOPE_BAND_HZ[0] <= fm <= TELESCOPE_BAND_HZ[1]]
        assert len(bands) >= 3
        want = []
        for lo, hi in bands:  # the earlier path, one band at a time
            sel = np.nonzero((f >= lo) & (f <= hi))[0]
            i = sel[np.argmax(mag[sel])]
            a, b = f[max(i - 1, sel[0])], f[min(i + 1, sel[-1])]
            x, fun, _ = bounded_min(lambda v: -abs(_L_at(loop, v)), a, b, xatol=1e-9 * a)
            best_f, best = (x, -fun) if -fun > mag[i] else (f[i], mag[i])
            want.append((20 * np.log10(best), float(best_f)))
        assert _peaks_db(loop, f, mag, bands) == want
        sl = sampled_loop(ctl, loop.plant)
        g = sl.grid_hz()
        sbands = [TELESCOPE_BAND_HZ] + [(fa * (1 - MODE_WINDOW_REL), fa * (1 + MODE_WINDOW_REL))
                                        for fa in (fold_hz(fm, sl.sample_s)
                                                   for fm in loop.plant.f_modes_hz)
                                        if TELESCOPE_BAND_HZ[0] <= fa <= TELESCOPE_BAND_HZ[1]]
        swant = []
        for lo, hi in sbands:
            inside = (g >= lo) & (g <= hi)
            fb, first = np.unique(np.concatenate([g[inside], [lo, hi]]), return_index=True)
            m = np.abs(np.concatenate([sl.L(g)[inside], sl.L(np.array([lo, hi]))]))[first]
            i = int(np.argmax(m))
            a, b = fb[max(i - 1, 0)], fb[min(i + 1, len(fb) - 1)]
            x, fun, _ = bounded_min(lambda v: -abs(complex(sl.L(np.array([v]))[0])), a, b,
                                    xatol=1e-9 * a)
            best_f, best = (x, -fun) if -fun > m[i] else (fb[i], m[i])
            swant.append((float(20 * np.log10(best)), float(best_f)))
        assert sl.peaks_db(sbands, g) == swant
        assert sl.peak_db(*sbands[1]) == swant[1]  # alone, on the loop's own grid (memo)


def test_bad_bounds():
    with pytest.raises(ValueError, match="lower bound exceeds"):
        bounded_min(lambda x: x, 1.0, 0.0)
    with pytest.raises(ValueError, match="finite"):
        bounded_min(lambda x: x, 0.0, math.inf)


def test_assignment_is_scipys():
    rng = np.random.default_rng(7)
    for n in [1, 2, 3, 5, 8, 13, 20] * 20:
        c = rng.random((n, n)) * rng.choice([1e-6, 1.0, 1e6])
        rows, cols = assignment(c)
        r2, c2 = linear_sum_assignment(c)
        np.testing.assert_array_equal(rows, r2)
        np.testing.assert_array_equal(cols, c2)


def test_assignment_known_answer():
    # rows 0, 1, 2 take columns 2, 0, 1 at cost 1 + 2 + 1 = 4 (every other perfect
    # matching costs at least 7)
    c = np.array([[9.0, 7.0, 1.0], [2.0, 8.0, 9.0], [6.0, 1.0, 9.0]])
    rows, cols = assignment(c)
    assert cols.tolist() == [2, 0, 1]
    assert c[rows, cols].sum() == 4.0
    with pytest.raises(ValueError, match="square"):
        assignment(np.ones((2, 3)))


def test_assignment_on_a_realizations_poles():
    """The match direct_form_warning makes: the cascade's poles against the rounded
    direct form's, for the committed classical design as flown."""
    from hsttune.judge.flown import flown_check
    from hsttune.model.directform import _match, direct_form
    from hsttune.spec.specfile import load_spec

    spec = load_spec(ROOT / "specs" / "classical.toml")
    fc = flown_check(spec, spec.controller({p.name: p.init for p in spec.params}))
    _, a = direct_form(fc.realization)
    ref = fc.realization.poles_z()
    moved = np.roots(a.astype(np.float32).astype(float))
    ref, moved = ref[np.abs(ref) > 0], moved[np.abs(moved) > 0]
    got = _match(ref, moved)
    want = linear_sum_assignment(np.abs(ref[:, None] - moved[None, :]))
    np.testing.assert_array_equal(got[1], want[1])


def test_a_tune_process_does_not_import_scipy_optimize():
    """What the transcriptions are for: a classical tune (its validations and flown
    checks) and its report need no scipy.optimize."""
    code = ("import sys\n"
            "from hsttune.spec.specfile import load_spec\n"
            "from hsttune.solve.tuner import tune\n"
            "from hsttune.show import tunereport, cli\n"
            f"r = tune(load_spec({str(ROOT / 'specs' / 'classical.toml')!r}), starts=1)\n"
            "print(r.success, 'scipy.optimize' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out[-2:] == ["True", "False"]


def test_linalg_known_answers():
    """hsttune.model.linalg (scipy's expm and eigvals, imported on first use) against
    independent answers: a nilpotent A, expm(A) = I + A; a diagonalizable A = V D V^-1,
    expm(A) = V exp(D) V^-1; the pencil (A, B) = (diag(2, 6), diag(1, 2)), eigenvalues 2
    and 3, and a random pencil's against numpy's eigenvalues of B^-1 A."""
    from hsttune.model.linalg import eigvals, expm

    np.testing.assert_allclose(expm(np.array([[0.0, 1.0], [0.0, 0.0]])), [[1, 1], [0, 1]],
                               atol=1e-15)
    rng = np.random.default_rng(3)
    v, d = rng.standard_normal((6, 6)), rng.uniform(-3.0, 1.0, 6)
    a = v @ np.diag(d) @ np.linalg.inv(v)
    np.testing.assert_allclose(expm(a), v @ np.diag(np.exp(d)) @ np.linalg.inv(v),
                               rtol=1e-9, atol=1e-9)
    assert sorted(eigvals(np.diag([2.0, 6.0]), np.diag([1.0, 2.0])).real) == \
        pytest.approx([2.0, 3.0], rel=1e-14)
    a, b = rng.standard_normal((5, 5)), rng.standard_normal((5, 5)) + 5 * np.eye(5)
    got, want = eigvals(a, b), np.linalg.eigvals(np.linalg.solve(b, a))
    # matched nearest to nearest: sorting a conjugate pair whose real parts differ in the
    # last bit puts its members in either order
    gap = np.abs(got[:, None] - want[None, :])
    assert sorted(gap.argmin(axis=1)) == list(range(len(want)))
    np.testing.assert_allclose(want[gap.argmin(axis=1)], got, rtol=1e-9)
    np.testing.assert_allclose(np.sort_complex(eigvals(a)),
                               np.sort_complex(np.linalg.eigvals(a)), rtol=1e-9)


@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="no /proc/PID/maps")
def test_the_figure_helper_draws_without_scipy_linalg():
    """``hsttune tune``'s figure helper, forked where the command forks it (its imports
    and the spec loaded; before the judge's imports), draws a report's four figures
    without loading scipy.linalg (0.13-0.19 s of a process): its process maps
    matplotlib's Agg renderer and no scipy/linalg library, while this process (which
    computed the figures' data, a time response among them) has imported scipy.linalg."""
    code = ("import pathlib, sys, tempfile\n"
            # what the command has imported when it forks the helper (hsttune.show.cli)
            "import hsttune.show.cli, hsttune.solve.interrupt, hsttune.show.outputs\n"
            "from hsttune.spec.specfile import load_spec\n"
            f"load_spec({str(ROOT / 'specs' / 'classical.toml')!r})\n"
            "from hsttune.show import figserver\n"
            "assert figserver.start()\n"
            "pid = figserver.helper_pid()\n"
            "from hsttune.model.designs import published\n"
            "from hsttune.model.loop import Loop\n"
            "from hsttune.show.report import figure_data, figure_jobs\n"
            "out = pathlib.Path(tempfile.mkdtemp())\n"
            "names, jobs = figure_jobs(figure_data({'classical': Loop.of(published("
            "'classical'))}), out)\n"
            "figserver.draw_figures(jobs)\n"
            "maps = open(f'/proc/{pid}/maps').read()\n"
            "print('scipy.linalg' in sys.modules, 'scipy/linalg' in maps, '_backend_agg' "
            "in maps, all((out / n).stat().st_size > 10000 for n in names))\n"
            "figserver.stop()\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, env={**__import__("os").environ, "HSTTUNE_WORKERS": "2"}
                         ).stdout.split()
    assert out[-4:] == ["True", "False", "True", "True"]

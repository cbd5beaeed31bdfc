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

from hsttune.judge.analysis import _L_at
from hsttune.judge.brent import bounded_min
from hsttune.model.designs import published
from hsttune.model.directform import assignment
from hsttune.model.loop import Loop

ROOT = Path(__file__).resolve().parents[1]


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


def test_linalg_is_scipys_imported_on_first_use():
    """hsttune.model.linalg: scipy.linalg's expm and eigvals, the same arrays; an
    analytic case (a nilpotent A: expm(A) = I + A; the pencil (A, B) = (diag(2, 6),
    diag(1, 2)): eigenvalues 2 and 3)."""
    import scipy.linalg as sl

    from hsttune.model.linalg import eigvals, expm

    rng = np.random.default_rng(3)
    for n in (1, 2, 6, 21):
        a, b = rng.standard_normal((n, n)), rng.standard_normal((n, n))
        np.testing.assert_array_equal(expm(a), sl.expm(a))
        np.testing.assert_array_equal(eigvals(a), sl.eigvals(a))
        np.testing.assert_array_equal(eigvals(a, b), sl.eigvals(a, b))
    np.testing.assert_allclose(expm(np.array([[0.0, 1.0], [0.0, 0.0]])), [[1, 1], [0, 1]],
                               atol=1e-15)
    assert sorted(eigvals(np.diag([2.0, 6.0]), np.diag([1.0, 2.0])).real) == \
        pytest.approx([2.0, 3.0], rel=1e-14)


def test_the_figure_helper_imports_no_scipy_linalg():
    """What ``hsttune tune``'s figure helper imports (the figure module, and the judge's
    records it unpickles) does not import scipy.linalg (0.13-0.19 s of a process): only a
    time response or a sampled-data check does, on first use."""
    code = ("import sys, pickle\n"
            "import hsttune.show.plots\n"
            "from hsttune.judge.analysis import TimeResponse\n"
            "print('scipy.linalg' in sys.modules)\n"
            "from hsttune.judge.analysis import time_response\n"
            "from hsttune.model.designs import published\n"
            "from hsttune.model.loop import Loop\n"
            "time_response(Loop.of(published('classical')))\n"
            "print('scipy.linalg' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out[-2:] == ["False", "True"]

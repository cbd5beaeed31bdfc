"""The judge's bounded Brent against scipy's, which it transcribes: the same iterates bit
for bit (so the same verdicts), on the peaks the judge refines and on analytic cases."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from hsttune.judge.analysis import _L_at
from hsttune.judge.brent import bounded_min
from hsttune.model.designs import published
from hsttune.model.loop import Loop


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


def test_a_tune_process_does_not_import_scipy_optimize():
    """What the transcription is for: a classical tune and its report need no
    scipy.optimize (0.4 s of a process's start)."""
    code = ("import sys\n"
            "from hsttune.spec.specfile import load_spec\n"
            "from hsttune.solve.tuner import tune\n"
            "from hsttune.show import tunereport, cli\n"
            "from hsttune.judge.analysis import analyze\n"
            "from hsttune.model.loop import Loop\n"
            "from hsttune.model.designs import published\n"
            "lp = Loop.of(published('classical'), 'paper')\n"
            "analyze(lp, Loop.of(published('original'), 'paper'))\n"
            "print('scipy.optimize' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out[-1] == "False"

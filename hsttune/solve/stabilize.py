"""Solve: a stabilization phase before the optimization (HIFOO's first phase).

Every start drawn at random inside the classical spec's bounds is closed-loop
unstable, and the NLP, whose only handle on stability is the Bode-integral
guard, mostly ends locally infeasible from there.  This phase hands it a
stable, robustly stable start instead, in three cheap numpy steps on the
rational closed loop (``Loop.closed_loop_poles``, the judge's own poles):

1. a loop-gain scan: the overall gain (a PID block's ``kp``) over its log range,
   keeping the factor with the least spectral abscissa ``max Re q``;
2. a descent of a smooth spectral abscissa over every free parameter inside its
   bounds (L-BFGS-B, finite differences, the optimizer's log/linear variables),
   stopped as soon as ``max Re q < -STABLE_MARGIN``;
3. a descent of a smooth peak sensitivity ``max |S|`` on the NLP's grid among
   stable loops (an unstable trial point is refused), so that the start keeps
   away from -1 as well: its margins are what the NLP then fails on.

The smooth maxima are log-sum-exp forms.  The plain spectral abscissa, HIFOO's
own objective, stalls at its kinks here (results in the README, "Speed").  The
phase never judges a design: the stabilized values are only a start, and the
independent validation decides as before.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from hsttune.model.loop import Loop
from hsttune.model.plant import delay_model
from hsttune.solve.transcription import nlp_grid_hz
from hsttune.spec.specfile import Param, Spec

STABLE_MARGIN = 1e-3  # 1/s: the descent's goal, max Re q < -STABLE_MARGIN (the HST's
# lightly damped modes keep max Re q above about -0.0035 for every design)
ABSCISSA_TEMP = 0.05  # 1/s: temperature of the log-sum-exp over the poles' Re q
MS_TEMP_DB = 0.5  # dB: temperature of the log-sum-exp over 20 log10 |S| on the grid
KEEP_DEGREE = 0.5  # the |S| descent keeps max Re q below this fraction of the reached one
PEAK_POLES = 12  # |S| also at the frequencies of this many slowest closed-loop poles
RETRY_MS_DB = 10.0  # peak |S| (dB) above which the phase also tries the start as it is
GAIN_POINTS = 40  # loop-gain scan: points over the gain's log range
ABSCISSA_ITER = 100  # L-BFGS-B iterations, abscissa descent
MS_ITER = 30  # L-BFGS-B iterations, sensitivity descent
FD_STEP = 1e-6  # finite-difference step in the optimizer's variables
REFUSED = 1e3  # objective of a refused (unstable or failing) trial point
GAIN_BLOCKS = ("pid", "pid_fir")  # blocks whose kp is the overall loop gain


@dataclass(frozen=True)
class Stabilization:
    """The phase's outcome for one start.

    ``values``: the start to hand to the solve (the given one when the phase did
    not stabilize it); ``abscissa_start`` / ``abscissa``: ``max Re q`` (1/s) before
    and after; ``ms_db``: peak |S| on the NLP grid at ``values`` (nan when unstable);
    ``evaluations``: closed loops evaluated; ``step``: ``"stable"`` (nothing to do),
    ``"gain"``, ``"descent"`` (which step reached stability) or ``"failed"``.
    """

    values: dict[str, float]
    abscissa_start: float
    abscissa: float
    ms_db: float
    evaluations: int
    step: str

    @property
    def stable(self) -> bool:
        return bool(self.abscissa < 0)


class _Stable(Exception):
    """Raised inside the abscissa descent once the goal is reached."""


class _Space:
    """The free parameters as the optimizer's variables (log or linear), with bounds."""

    def __init__(self, spec: Spec, values: dict[str, float]):
        self.free: tuple[Param, ...] = spec.free
        self.log = np.array([p.scale == "log" for p in self.free])
        self.lo = np.array([self._var(p, p.lower) for p in self.free])
        self.hi = np.array([self._var(p, p.upper) for p in self.free])
        self.base = dict(values)

    @staticmethod
    def _var(p: Param, v: float) -> float:
        return float(np.log(v)) if p.scale == "log" else float(v)

    def z(self, values: dict[str, float]) -> np.ndarray:
        return np.array([self._var(p, values[p.name]) for p in self.free])

    def values(self, z: np.ndarray) -> dict[str, float]:
        z = np.clip(z, self.lo, self.hi)
        out = dict(self.base)
        out.update({p.name: float(np.exp(x) if lg else x)
                    for p, x, lg in zip(self.free, z, self.log)})
        return out

    @property
    def bounds(self) -> list[tuple[float, float]]:
        return list(zip(self.lo, self.hi))


class _Counted:
    """The closed loop at given values, counting evaluations."""

    def __init__(self, spec: Spec):
        self.spec, self.delay, self.n = spec, delay_model(spec.delay), 0

    def loop(self, values: dict[str, float]) -> Loop:
        return Loop(self.spec.controller(values), self.spec.plant, self.delay)

    def poles(self, values: dict[str, float]) -> np.ndarray | None:
        self.n += 1
        try:
            q = self.loop(values).closed_loop_poles()
        except (np.linalg.LinAlgError, ValueError):
            return None
        return q if np.all(np.isfinite(q)) else None


def smooth_max(x: np.ndarray, temp: float) -> float:
    """Log-sum-exp ``temp log sum exp(x / temp)``: a smooth upper bound of ``max x``
    (by at most ``temp log len(x)``)."""
    m = float(np.max(x))
    return m + temp * float(np.log(np.sum(np.exp((x - m) / temp))))


def spectral_abscissa(spec: Spec, values: dict[str, float]) -> float:
    """``max Re q`` (1/s) over the closed-loop poles of the rational loop at ``values``."""
    q = _Counted(spec).poles(values)
    return float(q.real.max()) if q is not None else np.inf


def gain_parameter(spec: Spec) -> str | None:
    """The free parameter that is the overall loop gain (a PID block's ``kp``), if any."""
    free = {p.name for p in spec.free}
    for b in spec.blocks:
        if b.kind in GAIN_BLOCKS and f"{b.label}.kp" in free:
            return f"{b.label}.kp"
    return None


@dataclass(frozen=True)
class GainScan:
    """The loop-gain scan: the values with the best gain, its abscissa (1/s), the
    scanned gains and their abscissas."""

    values: dict[str, float]
    abscissa: float
    gains: np.ndarray
    abscissas: np.ndarray


def gain_scan(spec: Spec, values: dict[str, float], points: int = GAIN_POINTS,
              counter: _Counted | None = None) -> GainScan | None:
    """Scan the overall gain over its bounds (log-spaced) and keep the one with the
    least spectral abscissa (None: the spec has no free overall gain)."""
    name = gain_parameter(spec)
    if name is None:
        return None
    c = counter or _Counted(spec)
    p = next(p for p in spec.free if p.name == name)
    gains = np.exp(np.linspace(np.log(p.lower), np.log(p.upper), points))
    absc = np.full(points, np.inf)
    for i, g in enumerate(gains):
        q = c.poles({**values, name: float(g)})
        if q is not None:
            absc[i] = float(q.real.max())
    i = int(np.argmin(absc))
    return GainScan({**values, name: float(gains[i])}, float(absc[i]), gains, absc)


def _abscissa_descent(space: _Space, c: _Counted, values: dict[str, float]
                      ) -> tuple[dict[str, float], float]:
    best = [np.inf, values]

    def f(z: np.ndarray) -> float:
        v = space.values(z)
        q = c.poles(v)
        if q is None:
            return REFUSED
        a = float(q.real.max())
        if a < best[0]:
            best[:] = [a, v]
        if a < -STABLE_MARGIN:
            raise _Stable
        return smooth_max(q.real, ABSCISSA_TEMP)

    from scipy.optimize import minimize  # here: importing it costs a process ~0.4 s

    try:
        minimize(f, space.z(values), method="L-BFGS-B", bounds=space.bounds,
                 options={"maxiter": ABSCISSA_ITER, "eps": FD_STEP})
    except _Stable:
        pass
    return best[1], best[0]


def _ms_descent(spec: Spec, space: _Space, c: _Counted, values: dict[str, float],
                limit: float) -> tuple[dict[str, float], float]:
    """Peak |S| descent among loops with ``max Re q < limit`` (1/s); |S| on the NLP
    grid and at the frequencies of the slowest closed-loop poles (their resonant
    peaks of |S| fall between grid points)."""
    f_hz = nlp_grid_hz(spec)
    best = [np.inf, values]

    def f(z: np.ndarray) -> float:
        v = space.values(z)
        q = c.poles(v)
        if q is None or q.real.max() >= limit:
            return REFUSED  # stays among stable loops
        slow = q[np.argsort(-q.real)[:PEAK_POLES]]
        s = 2j * np.pi * np.concatenate([f_hz, np.abs(slow.imag) / (2 * np.pi)])
        s_db = -20 * np.log10(np.abs(1 + c.loop(v).L(s[s != 0])))
        peak = float(np.max(s_db))
        if peak < best[0]:
            best[:] = [peak, v]
        return smooth_max(s_db, MS_TEMP_DB)

    from scipy.optimize import minimize  # here: importing it costs a process ~0.4 s

    minimize(f, space.z(values), method="L-BFGS-B", bounds=space.bounds,
             options={"maxiter": MS_ITER, "eps": FD_STEP})
    return best[1], best[0]


def stabilize(spec: Spec, values: dict[str, float]) -> Stabilization:
    """The stabilization phase from ``values`` (free parameters by name).

    A start that is already stable is returned as it is (``step="stable"``); one
    the phase cannot stabilize, or of a plant given as data (no poles), is
    returned unchanged with ``step="failed"``.
    """
    values = {p.name: p.init for p in spec.params} | dict(values)
    if not spec.plant.has_ss:
        return Stabilization(values, np.nan, np.nan, np.nan, 0, "failed")
    c = _Counted(spec)
    q0 = c.poles(values)
    a0 = float(q0.real.max()) if q0 is not None else np.inf
    if a0 < 0:
        return Stabilization(values, a0, a0, np.nan, c.n, "stable")
    best = None
    scan = gain_scan(spec, values, counter=c)
    # from the best gain first; from the start as it is when that ends poorly robust
    for v in ([scan.values] if scan is not None else []) + [values]:
        out = _from(spec, c, v, a0)
        if out is not None and (best is None or out.ms_db < best.ms_db):
            best = out
        if best is not None and best.ms_db <= RETRY_MS_DB:
            break
    if best is None:
        return Stabilization(values, a0, spectral_abscissa(spec, values), np.nan, c.n, "failed")
    return dataclasses.replace(best, evaluations=c.n)


def _from(spec: Spec, c: _Counted, v: dict[str, float], a0: float) -> Stabilization | None:
    """Abscissa descent (unless ``v`` is stable enough), then the |S| descent; None
    when ``v`` could not be stabilized."""
    space = _Space(spec, v)
    q = c.poles(v)
    a = float(q.real.max()) if q is not None else np.inf
    step = "gain" if a < -STABLE_MARGIN else "descent"
    if a >= -STABLE_MARGIN:
        v, a = _abscissa_descent(space, c, v)
    if a >= 0:
        return None
    v, ms = _ms_descent(spec, space, c, v, KEEP_DEGREE * a)
    return Stabilization(v, a0, spectral_abscissa(spec, v), ms, c.n, step)

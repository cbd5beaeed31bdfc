"""Plants given as data: any SISO linear plant, with its own disturbance channel.

:class:`LinearPlant` honours the protocol of the HST :class:`~hsttune.model.plant.Plant`
(``response_normalized``, ``response``, ``ss_normalized``, ``poles``, ``zeros``,
``resonances``, ``f_modes_hz``, ``inertia_kg_m2``, ``loop_gain``), so the NLP, the
judge, the sampled-data judge and the reports run on it unchanged.

Conventions and assumptions (README, "Plants as data"):

* The controller acts on the plant as given (``inertia_kg_m2 = 1``: no normalization);
  ``y`` and ``u`` are in the plant's own units.
* With a state space (forms ``tf``, ``zpk``, ``ss``) the u->y and d->y transfers must be
  strictly proper (no feedthrough): the closed loop is then well posed with any proper
  controller.  Open-loop unstable plants are allowed: the closed loop's poles decide.
* ``frd`` (measured data) has no state space: between its points the response is
  interpolated linearly in log f (log magnitude and unwrapped phase), and it is never
  extrapolated; stability is the Nyquist count (:func:`nyquist_winding`) against the
  stated number of open-loop unstable poles.
* The disturbance ``d`` enters where ``u`` does unless a ``disturbance`` transfer (d->y)
  is given; then the realization is ``[x_u; x_d]`` with ``y = C_u x_u + C_d x_d``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hsttune.model.plant import StateSpace, lightly_damped

F_RANGE_HZ = (1e-3, 100.0)  # default analysis range of a plant given by a state space


class DataOnlyError(ValueError):
    """A state-space quantity asked of a plant given as frequency-response data."""


def ss_response(ss: StateSpace, s: np.ndarray) -> np.ndarray:
    """SISO frequency response ``C (sI - A)^-1 B + D`` at complex ``s`` (any shape), batched."""
    s = np.asarray(s, dtype=complex)
    flat = s.ravel()
    n = ss.a.shape[0]
    if n == 0:
        return np.full(s.shape, ss.d[0, 0], dtype=complex)
    m = flat[:, None, None] * np.eye(n)[None] - ss.a[None]
    x = np.linalg.solve(m, np.broadcast_to(ss.b[:, :1].astype(complex), (len(flat), n, 1)))
    out = (ss.c[0] @ x[..., 0].T) + ss.d[0, 0]
    return np.asarray(out, dtype=complex).reshape(s.shape)


def tf_to_ss(num, den) -> StateSpace:
    """Controllable canonical realization of ``num(s)/den(s)`` (descending powers)."""
    num = np.trim_zeros(np.atleast_1d(np.asarray(num, dtype=float)), "f")
    den = np.trim_zeros(np.atleast_1d(np.asarray(den, dtype=float)), "f")
    if len(den) == 0 or len(num) == 0:
        raise ValueError("numerator and denominator must not be zero")
    if len(num) > len(den):
        raise ValueError(f"improper: numerator degree {len(num) - 1} > denominator degree "
                         f"{len(den) - 1}")
    num, den = num / den[0], den / den[0]
    n = len(den) - 1
    num = np.concatenate([np.zeros(n + 1 - len(num)), num])
    d = num[0]
    r = num[1:] - d * den[1:]
    a = np.zeros((n, n))
    if n:
        a[0, :] = -den[1:]
        a[1:, :-1] = np.eye(n - 1)
    b = np.zeros((n, 1))
    if n:
        b[0, 0] = 1.0
    return StateSpace(a, b, r.reshape(1, n), np.array([[d]]))


def zpk_to_tf(zeros, poles, gain) -> tuple[np.ndarray, np.ndarray]:
    """(num, den) of ``gain prod(s - z)/prod(s - p)``; complex roots must come in pairs."""
    num = gain * np.poly(np.asarray(zeros, dtype=complex)) if len(zeros) else np.array([gain])
    den = np.poly(np.asarray(poles, dtype=complex)) if len(poles) else np.array([1.0])
    for name, v in (("zeros", num), ("poles", den)):
        if np.max(np.abs(np.imag(v))) > 1e-9 * max(1.0, np.max(np.abs(v))):
            raise ValueError(f"{name}: complex values without their conjugates")
    return np.real(num), np.real(den)


def _transmission_zeros(ss: StateSpace) -> np.ndarray:
    import scipy.linalg

    n = ss.a.shape[0]
    if n == 0:
        return np.array([], dtype=complex)
    m = np.block([[ss.a, ss.b[:, :1]], [ss.c[:1], ss.d[:1, :1]]])
    e = np.zeros_like(m)
    e[:n, :n] = np.eye(n)
    vals = scipy.linalg.eigvals(m, e)
    return vals[np.isfinite(vals)]


@dataclass(frozen=True)
class FrequencyData:
    """Measured frequency response: strictly increasing ``f_hz`` and complex ``values``."""

    f_hz: np.ndarray
    values: np.ndarray

    def at(self, s: np.ndarray) -> np.ndarray:
        """Interpolated response at ``s = j 2 pi f`` within the data (log f: log|G|, phase)."""
        s = np.asarray(s, dtype=complex)
        if np.any(np.abs(s.real) > 1e-12 * np.maximum(np.abs(s), 1.0)):
            raise DataOnlyError("a plant given as data has a response on the imaginary axis only")
        f = np.abs(s.imag) / (2 * np.pi)
        lo, hi = self.f_hz[0], self.f_hz[-1]
        if np.any((f < lo * (1 - 1e-9)) | (f > hi * (1 + 1e-9))):
            bad = f[(f < lo * (1 - 1e-9)) | (f > hi * (1 + 1e-9))].ravel()[0]
            raise DataOnlyError(f"{bad:g} Hz is outside the data's {lo:g}-{hi:g} Hz "
                                "(the response is never extrapolated)")
        x = np.log(np.clip(f, lo, hi))
        lx = np.log(self.f_hz)
        mag = np.interp(x, lx, np.log(np.abs(self.values)))
        ph = np.interp(x, lx, np.unwrap(np.angle(self.values)))
        out = np.exp(mag + 1j * ph)
        return np.where(s.imag < 0, np.conj(out), out)


@dataclass(frozen=True, eq=False)
class LinearPlant:
    """A SISO plant from data: a state space (u->y, and optionally d->y) or frequency data.

    ``unstable_poles`` and ``integrators`` are computed from the state space; for ``frd``
    they are stated (the data cannot show them).
    """

    kind: str  # "tf", "zpk", "ss", "frd", "control" (from a python-control object)
    description: str
    ss_u: StateSpace | None = None
    ss_d: StateSpace | None = None  # d->y when d does not enter where u does
    data: FrequencyData | None = None
    data_d: FrequencyData | None = None
    stated_unstable: int = 0
    stated_integrators: int = 0
    f_range_hz: tuple[float, float] = F_RANGE_HZ
    inertia_kg_m2: float = 1.0
    loop_gain: float = 1.0
    name: str = "data"
    rigid: bool = False
    extra: dict = field(default_factory=dict)

    # ---- what the rest of hsttune reads ----
    @property
    def is_hst(self) -> bool:
        return False

    @property
    def has_ss(self) -> bool:
        return self.ss_u is not None

    @property
    def d_at_u(self) -> bool:
        return self.ss_d is None and self.data_d is None

    @property
    def bandwidth_search_hz(self) -> tuple[float, float]:
        return self.f_range_hz

    def response_normalized(self, s: np.ndarray) -> np.ndarray:
        """The plant ``G(s) = y/u`` (no normalization: ``inertia_kg_m2`` is 1)."""
        out = ss_response(self.ss_u, s) if self.has_ss else self.data.at(s)
        return out if self.loop_gain == 1.0 else self.loop_gain * out

    def response(self, s: np.ndarray) -> np.ndarray:
        return self.response_normalized(s) / self.inertia_kg_m2

    def response_d(self, s: np.ndarray) -> np.ndarray:
        """The disturbance transfer ``y/d`` (u's channel when none was given)."""
        if self.ss_d is not None:
            return ss_response(self.ss_d, s)
        if self.data_d is not None:
            return self.data_d.at(s)
        return self.response(s)

    def _need_ss(self, what: str) -> None:
        if not self.has_ss:
            raise DataOnlyError(f"{what}: the plant is frequency-response data (no state space)")

    def ss_normalized(self) -> StateSpace:
        """Realization with input u; with a d->y transfer its states are appended."""
        self._need_ss("state space")
        g = self.ss_u
        b = g.b * self.loop_gain
        if self.ss_d is None:
            return StateSpace(g.a, b, g.c, g.d * self.loop_gain)
        h = self.ss_d
        n1, n2 = g.a.shape[0], h.a.shape[0]
        a = np.block([[g.a, np.zeros((n1, n2))], [np.zeros((n2, n1)), h.a]])
        return StateSpace(a, np.vstack([b, np.zeros((n2, 1))]), np.hstack([g.c, h.c]),
                          g.d * self.loop_gain)

    def ss_loop(self) -> StateSpace:
        """The u-path realization alone (the loop's states): stability is decided on it and
        the controller; a d->y transfer's states are driven by d only and are not part of
        the loop (:func:`from_ss` refuses a ``Gd`` whose unstable poles G lacks)."""
        self._need_ss("state space")
        g = self.ss_u
        return StateSpace(g.a, g.b * self.loop_gain, g.c, g.d * self.loop_gain)

    def disturbance_input(self) -> np.ndarray:
        """Input column of ``d`` in :meth:`ss_normalized`'s states."""
        g = self.ss_normalized()
        if self.ss_d is None:
            return g.b / self.inertia_kg_m2
        n1 = self.ss_u.a.shape[0]
        return np.vstack([np.zeros((n1, 1)), self.ss_d.b[:, :1]])

    def poles(self) -> np.ndarray:
        """Poles of u->y (the loop's open-loop poles)."""
        self._need_ss("poles")
        return np.linalg.eigvals(self.ss_u.a) if self.ss_u.a.size else np.array([], complex)

    def zeros(self) -> np.ndarray:
        if not self.has_ss:
            return np.array([], dtype=complex)
        return _transmission_zeros(self.ss_u)

    @property
    def unstable_poles(self) -> int:
        """Open-loop poles in the open right half plane (stated for frd)."""
        if not self.has_ss:
            return self.stated_unstable
        p = self.poles()
        return int(np.sum(p.real > 1e-9 * np.maximum(1.0, np.abs(p))))

    @property
    def unstable_real_sum(self) -> float:
        """Sum of Re p over the open-loop RHP poles (0 for frd: not known)."""
        if not self.has_ss:
            return 0.0
        p = self.poles()
        return float(np.sum(p.real[p.real > 1e-9 * np.maximum(1.0, np.abs(p))]))

    @property
    def integrators(self) -> int:
        """Poles at s = 0 (stated for frd)."""
        if not self.has_ss:
            return self.stated_integrators
        p = self.poles()
        return int(np.sum(np.abs(p) < 1e-9))

    def resonances(self) -> list[tuple[float, float]]:
        """(f_hz, zeta) of the lightly damped poles (zeta < 0.2): the grids cluster there."""
        if not self.has_ss:
            return []
        p = self.poles()
        if self.ss_d is not None:
            p = np.concatenate([p, np.linalg.eigvals(self.ss_d.a)]) if self.ss_d.a.size else p
        return lightly_damped(p)

    @property
    def f_modes_hz(self) -> tuple[float, ...]:
        return tuple(f for f, _ in self.resonances())

    @property
    def zeta_modes(self) -> tuple[float, ...]:
        return tuple(z for _, z in self.resonances())

    def to_json(self) -> dict:
        """The plant as design.json records it."""
        out: dict = {"model": self.kind, "description": self.description,
                     "disturbance": "u's input" if self.d_at_u else "its own transfer d->y"}
        if self.has_ss:
            out["poles"] = [[float(p.real), float(p.imag)] for p in self.poles()]
            out["order"] = int(self.ss_u.a.shape[0])
        else:
            out["points"] = int(len(self.data.f_hz))
            out["f_range_hz"] = [float(self.data.f_hz[0]), float(self.data.f_hz[-1])]
        out["open_loop_unstable_poles"] = self.unstable_poles
        out["integrators"] = self.integrators
        return out


def nyquist_winding(L: np.ndarray, n_integrators: int) -> float:
    """Counter-clockwise encirclements of -1 by ``L(j w)`` over the full Nyquist contour.

    ``L`` on an increasing positive-frequency grid from ``w_min`` (where, with
    ``n_integrators`` poles at 0, |L| is large) to ``w_max`` (where |L| is small): the
    negative frequencies mirror the positive ones and the indentation around the poles
    at 0 adds ``-n pi``, so ``W = (2 Delta_+ - n pi) / (2 pi)``.  Closed-loop stable iff
    ``W`` equals the number of open-loop RHP poles (not rounded here).
    """
    ph = np.unwrap(np.angle(1.0 + np.asarray(L, dtype=complex)))
    return float((2 * (ph[-1] - ph[0]) - n_integrators * np.pi) / (2 * np.pi))


def from_control(sys, description: str = "", f_range_hz=F_RANGE_HZ,
                 unstable_poles: int | None = None, integrators: int | None = None
                 ) -> LinearPlant:
    """A plant from a python-control ``TransferFunction``, ``StateSpace`` or
    ``FrequencyResponseData`` (SISO, continuous time).  An FRD's ``unstable_poles`` and
    ``integrators`` must be stated (the data cannot show them; never assumed 0)."""
    import control

    if getattr(sys, "ninputs", 1) != 1 or getattr(sys, "noutputs", 1) != 1:
        raise ValueError("a SISO system is expected")
    if isinstance(sys, control.FrequencyResponseData):
        w = np.asarray(sys.omega, dtype=float)
        resp = np.asarray(getattr(sys, "frdata", None) if hasattr(sys, "frdata")
                          else sys.fresp).reshape(-1)
        if unstable_poles is None or integrators is None:
            raise ValueError("a FrequencyResponseData cannot show its open-loop unstable "
                             "poles or integrators: state unstable_poles and integrators")
        return from_frd(w / (2 * np.pi), resp, description or "python-control FRD",
                        unstable_poles, integrators)
    if not sys.isctime(strict=False) or (sys.dt not in (0, None)):
        raise ValueError("a continuous-time system is expected (dt = 0)")
    ss = control.ss(sys)
    g = StateSpace(np.asarray(ss.A, float), np.asarray(ss.B, float),
                   np.asarray(ss.C, float), np.asarray(ss.D, float))
    return from_ss(g, "control", description or f"python-control {type(sys).__name__}",
                   f_range_hz)


_WHY_D = "a d->y feedthrough makes no algebraic loop, but the time responses realize y/d "\
    "without one: give Gd strictly proper"


def from_ss(g: StateSpace, kind: str, description: str, f_range_hz=F_RANGE_HZ,
            ss_d: StateSpace | None = None, data_d: FrequencyData | None = None,
            channel: str = "u->y") -> LinearPlant:
    """A plant from a state space (strictly proper, checked; ``channel = "d->y"`` when ``g``
    is a disturbance transfer read alone).  The messages name no key: the spec's reader
    prefixes ``plant`` or ``plant.disturbance``."""
    _check_ss(g, channel, _WHY_D if channel == "d->y" else "the loop has no algebraic loop "
                                                           "only then")
    if ss_d is not None:
        _check_ss(ss_d, "d->y", _WHY_D)
        disturbance_pole_check(g, ss_d)
    return LinearPlant(kind, description, g, ss_d, None, data_d, f_range_hz=tuple(f_range_hz))


def _check_ss(h: StateSpace, what: str, why: str) -> None:
    n = h.a.shape[0]
    if h.a.shape != (n, n) or h.b.shape != (n, 1) or h.c.shape != (1, n) or h.d.shape != (1, 1):
        raise ValueError("SISO matrices expected (a n x n, b n x 1, c 1 x n, d 1 x 1)")
    if not all(np.all(np.isfinite(m)) for m in (h.a, h.b, h.c, h.d)):
        raise ValueError("matrices must be finite")
    if abs(h.d[0, 0]) > 0:
        raise ValueError(f"{what} not strictly proper (d = {h.d[0, 0]:g}; expected 0: {why})")


def disturbance_pole_check(g: StateSpace, h: StateSpace) -> None:
    """The rule for ``y = G u + Gd d``: every pole of Gd with Re >= 0 (closed right half
    plane, the axis included) must be a pole of G, with at least its multiplicity.  Then
    S = 1/(1 + K G) has a zero there and Gd S is bounded whenever the loop is stable; else
    y/d is unbounded for every controller."""
    pg = list(np.linalg.eigvals(g.a)) if g.a.size else []
    for p in (np.linalg.eigvals(h.a) if h.a.size else []):
        tol = 1e-6 * max(1.0, abs(p))
        if p.real < -tol:
            continue
        near = [i for i, q in enumerate(pg) if abs(q - p) <= tol]
        if not near:
            raise ValueError(f"pole at s = {p.real + 0.0:.4g}{abs(p.imag):+.4g}j in the closed "
                             "right half plane that is not a pole of G (expected Gd's unstable "
                             "and axis poles among G's: y/d = Gd S is unbounded otherwise)")
        pg.pop(near[0])


def from_frd(f_hz, values, description: str, unstable_poles: int = 0, integrators: int = 0,
             data_d: FrequencyData | None = None) -> LinearPlant:
    """A plant from measured data (Hz, complex response)."""
    f = np.asarray(f_hz, dtype=float)
    v = np.asarray(values, dtype=complex)
    if f.ndim != 1 or len(f) < 4 or len(f) != len(v):
        raise ValueError("at least 4 points of f_hz and response are expected")
    if not np.all(np.isfinite(f)) or not np.all(np.isfinite(v)) or np.any(f <= 0):
        raise ValueError("frequencies must be positive and finite, responses finite")
    if np.any(np.diff(f) <= 0):
        raise ValueError("f_hz must be strictly increasing")
    if np.any(np.abs(v) == 0):
        raise ValueError("a response of exactly 0 has no phase")
    return LinearPlant("frd", description, None, None, FrequencyData(f, v), data_d,
                       unstable_poles, integrators, (float(f[0]), float(f[-1])))

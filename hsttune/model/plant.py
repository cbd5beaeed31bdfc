"""HST pitch-axis plant (eq. 1, Table 1) and the delay/sampling models.

Conventions
-----------
* ``inertia_kg_m2`` is I = 77,076 kg m^2; the *inertia-normalized* plant is
  ``Gn(s) = I * theta/u = 1/s^2 + sum K_i / (s^2 + 2 zeta w_i s + w_i^2)``.
  Controllers in the paper's loop convention (eqs. 7 and 14) act on ``Gn``.
* The solar-array disturbance torque ``d`` enters where the wheel torque
  ``u`` does (the H-infinity model of Sec. IV puts both on the same state),
  so ``theta/d = theta/u = Gn/I``.
* Frequencies inside the code are rad/s; names ending ``_hz`` are Hz.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from math import factorial

import numpy as np

from hsttune.model.gridmemo import Kept, on_grid, state_of

TWO_PI = 2 * np.pi
INERTIA_KG_M2 = 77076.0
ZETA_MODES = 0.005
SAMPLE_PERIOD_S = 0.025  # 40 Hz control loop
COMPUTE_DELAY_S = 0.008  # computational delay of eq. (4)

# Table 1: (frequency in Hz, modal gain K_i, description)
TABLE1 = (
    (0.110, 0.018, "Solar array"),
    (0.432, 0.012, "High-gain antenna"),
    (0.912, 0.057, "Aperture door"),
    (10.834, 0.024, "Telescope structure"),
    (12.133, 0.155, "Telescope structure"),
    (13.201, -1.341, "Telescope structure"),
    (14.068, -1.387, "Telescope structure"),
    (14.285, -0.806, "Telescope structure"),
    (15.264, -0.134, "Telescope structure"),
)

# The transfer-function zeros the paper prints under Table 1 (rad/s).
PAPER_ZEROS_RAD_S = (
    complex(-0.0034, 0.6850), complex(-0.0134, 2.6983), complex(-0.0272, 5.5805),
    complex(-0.3397, 67.945), complex(-0.3790, 75.818), complex(-0.4255, 85.079),
    complex(-0.4464, 89.286), complex(-0.4780, 95.589),
    complex(-58.678, 0.0), complex(59.069, 0.0),
)


@dataclass(frozen=True)
class StateSpace:
    """A (SISO, unless its matrices say otherwise) state-space model ``(A, B, C, D)``."""

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray

    def response(self, s: np.ndarray) -> np.ndarray:
        """Frequency response of a SISO system at complex ``s``."""
        s = np.atleast_1d(np.asarray(s, dtype=complex))
        n = self.a.shape[0]
        out = np.empty(s.shape, dtype=complex)
        for i, si in enumerate(s.flat):
            x = np.linalg.solve(si * np.eye(n) - self.a, self.b[:, 0])
            out.flat[i] = self.c[0] @ x + self.d[0, 0]
        return out


def modal_response(s: np.ndarray, w: np.ndarray, k: np.ndarray, zeta: np.ndarray,
                   rigid: bool, loop_gain) -> np.ndarray:
    """``loop_gain (1/s^2 + sum_i k_i / (s^2 + 2 zeta_i w_i s + w_i^2))`` (the rigid term
    when ``rigid``): one plant's ``Gn`` at ``s`` of any shape with ``w, k, zeta`` of shape
    ``(n_modes,)``, or many plants' at once with ``s`` of shape ``(m, n)``, ``w, k, zeta``
    of shape ``(m, 1, n_modes)`` and ``loop_gain`` of shape ``(m, 1)`` (the modes along a
    last axis, summed)."""
    ss = s[..., None]
    modes = (k / (ss**2 + 2 * zeta * w * ss + w**2)).sum(axis=-1)
    out = 1.0 / s**2 + modes if rigid else modes
    return loop_gain * out  # exact for a loop gain of 1


@dataclass(frozen=True)
class Plant:
    """Rigid body plus lightly damped flexible modes (eq. 1)."""

    f_modes_hz: tuple[float, ...]
    gains: tuple[float, ...]
    zeta: float | tuple[float, ...] = ZETA_MODES  # one for all modes, or one per mode
    inertia_kg_m2: float = INERTIA_KG_M2  # the nominal I the controller normalizes by
    # (1 + delta) of Sec. IV: the loop-gain variation from inertia uncertainty; the
    # true plant is (1 + delta) times the nominal shape, in the u and the d path
    loop_gain: float = 1.0
    rigid: bool = True  # the rigid body 1/s^2 (off: flexible modes only)
    name: str = "hst"  # "hst": eq. (1) and its variants (uncertainty sets); "modal": a spec's

    # ---- the plant protocol shared with hsttune.model.lti.LinearPlant ----
    @property
    def is_hst(self) -> bool:
        """The HST model (or a member of an uncertainty set around it): the paper's
        constants (eq. 9, the published designs, the 10-16 Hz band) apply."""
        return self.name == "hst"

    has_ss = True  # a state space exists (not frequency-response data)
    d_at_u = True  # the disturbance torque enters where u does
    f_range_hz = (1e-3, 100.0)  # the analysis's frequency range

    @property
    def bandwidth_search_hz(self) -> tuple[float, float]:
        """Where the rigid-body crossover is looked for (the HST: 0.3-5 Hz)."""
        return (0.3, 5.0) if self.is_hst else self.f_range_hz
    unstable_poles = 0
    unstable_real_sum = 0.0

    @property
    def integrators(self) -> int:
        return 2 if self.rigid else 0

    def response_d(self, s: np.ndarray) -> np.ndarray:
        """``theta/d``: d enters where u does (rad/(N m))."""
        return self.response(s)

    def disturbance_input(self) -> np.ndarray:
        """Input column of d (N m) in :meth:`ss_normalized`'s states."""
        return self.ss_normalized().b / self.inertia_kg_m2

    def to_json(self) -> dict:
        return {"model": self.name, "inertia_kg_m2": self.inertia_kg_m2, "rigid": self.rigid,
                "modes": [{"f_hz": f, "gain": k, "zeta": z} for f, k, z in
                          zip(self.f_modes_hz, self.gains, self.zeta_modes)]}

    @property
    def zeta_modes(self) -> tuple[float, ...]:
        """Damping ratio of each flexible mode."""
        if isinstance(self.zeta, tuple):
            return self.zeta
        return (float(self.zeta),) * len(self.f_modes_hz)

    def resonances(self) -> list[tuple[float, float]]:
        """(f_hz, zeta) of each flexible mode."""
        return list(zip(self.f_modes_hz, self.zeta_modes))

    @property
    def w_modes_rad_s(self) -> np.ndarray:
        return 2 * np.pi * np.asarray(self.f_modes_hz, dtype=float)

    def response_normalized(self, s: np.ndarray) -> np.ndarray:
        """``Gn(s) = I * theta/u`` at complex ``s`` (numpy, any shape); on a dense grid,
        computed once (:func:`~hsttune.model.gridmemo.on_grid`, read-only)."""
        return on_grid(self, np.asarray(s, dtype=complex), self._response_normalized)

    def _response_normalized(self, s: np.ndarray) -> np.ndarray:
        return modal_response(s, self.w_modes_rad_s, np.asarray(self.gains, dtype=float),
                              np.asarray(self.zeta_modes, dtype=float), self.rigid,
                              self.loop_gain)

    def __getstate__(self) -> dict:
        return state_of(self)

    def response(self, s: np.ndarray) -> np.ndarray:
        """Physical ``theta/u`` in rad/(N m)."""
        return self.response_normalized(s) / self.inertia_kg_m2

    def ss_normalized(self) -> StateSpace:
        """Modal realization (A, B, C, D) of ``Gn``.

        States: rigid (theta_r, theta_r'), then per mode (w_i q_i, q_i') so
        that every 2x2 block has entries of order w_i (well conditioned).
        """
        n = 2 + 2 * len(self.gains)
        a = np.zeros((n, n))
        b = np.zeros((n, 1))
        c = np.zeros((1, n))
        a[0, 1] = 1.0
        b[1, 0] = 1.0
        c[0, 0] = 1.0
        for i, (w, k, z) in enumerate(zip(self.w_modes_rad_s, self.gains, self.zeta_modes)):
            j = 2 + 2 * i
            # x1 = w q, x2 = q'  ->  x1' = w x2 ; x2' = -w x1 - 2 zeta w x2 + k u
            a[j, j + 1] = w
            a[j + 1, j] = -w
            a[j + 1, j + 1] = -2 * z * w
            b[j + 1, 0] = k
            c[0, j] = 1.0 / w
        if not self.rigid:
            a, b, c = a[2:, 2:], b[2:], c[:, 2:]
        return StateSpace(a, b * self.loop_gain, c, np.zeros((1, 1)))

    def poles(self) -> np.ndarray:
        return np.linalg.eigvals(self.ss_normalized().a)

    def zeros(self) -> np.ndarray:
        """Transmission zeros of ``Gn`` (generalized eigenvalues, well posed), computed once
        per plant (every NLP grid and every dense validation grid clusters at them)."""
        return _ZEROS.get(tuple(getattr(self, f.name) for f in fields(self)),
                          self._zeros).copy()

    def _zeros(self) -> np.ndarray:
        import scipy.linalg

        g = self.ss_normalized()
        a, b, c, d = g.a, g.b, g.c, g.d
        n = a.shape[0]
        m = np.block([[a, b], [c, d]])
        e = np.zeros_like(m)
        e[:n, :n] = np.eye(n)
        vals = scipy.linalg.eigvals(m, e)
        return vals[np.isfinite(vals)]


_ZEROS = Kept(256)  # Plant.zeros by the plant's fields (not the plant: its memos stay its own)


def clear_memos() -> None:
    """Forget the plants' zeros (:mod:`hsttune.model.memos`)."""
    _ZEROS.clear()


def memo_sizes() -> dict[str, int]:
    return {"plant zeros": len(_ZEROS)}


def lightly_damped(roots: np.ndarray, zeta_max: float = 0.2) -> list[tuple[float, float]]:
    """(f_hz, zeta) of the complex roots with damping below ``zeta_max``."""
    out = []
    for r in np.asarray(roots, dtype=complex):
        w = abs(r)
        if r.imag > 0 and w > 0 and abs(r.real) / w < zeta_max:
            out.append((w / (2 * np.pi), abs(r.real) / w))
    return out


def hst_plant() -> Plant:
    """The pitch-axis model of eq. (1) with Table 1."""
    return Plant(tuple(r[0] for r in TABLE1), tuple(r[1] for r in TABLE1))


# --------------------------------------------------------------------------
# Delay and sampling models
# --------------------------------------------------------------------------

def pade_exp(tau_s: float, order: int) -> tuple[np.ndarray, np.ndarray]:
    """Diagonal Pade approximant of ``exp(-tau s)``: (num, den) coefficients.

    Highest power first (numpy.polyval convention).
    """
    n = order
    c = [factorial(2 * n - k) * factorial(n) / (factorial(2 * n) * factorial(k) * factorial(n - k))
         for k in range(n + 1)]
    den = np.array([c[k] * tau_s**k for k in range(n + 1)])[::-1]
    num = np.array([c[k] * (-tau_s) ** k for k in range(n + 1)])[::-1]
    return num / den[-1], den / den[-1]


def pade_zoh(t_s: float, order: int) -> tuple[np.ndarray, np.ndarray]:
    """Rational ``(1 - exp(-sT))/(sT)`` from the order-n Pade of ``exp(-sT)``.

    ``(1 - N/D)/(sT) = (D - N)/(sT D)``; ``D - N`` has a root at 0 that
    cancels the ``s``.  Relative degree 1, like the exact hold.
    """
    num, den = pade_exp(t_s, order)
    diff = np.polysub(den, num)  # zero constant term
    q = diff[:-1] / t_s
    return q, den


@dataclass(frozen=True)
class DelayModel:
    """A named model of the computational delay and sample-and-hold effects.

    ``custom`` models (``[plant] delay = { compute_s, sample_s, holds }``) are
    ``exp(-compute_s s) [(1 - exp(-s T))/(s T)]^holds`` with ``T = sample_s``.
    """

    name: str
    description: str
    compute_s: float = COMPUTE_DELAY_S
    sample_s: float = SAMPLE_PERIOD_S
    holds: int = -1  # -1: by name (paper 2, exact 1)

    @property
    def n_holds(self) -> int:
        return self.holds if self.holds >= 0 else (2 if self.name == "paper" else 1)

    def response(self, s: np.ndarray) -> np.ndarray:
        """Frequency response at complex ``s`` (numpy); on a dense grid, computed once
        (:func:`~hsttune.model.gridmemo.on_grid`, read-only)."""
        return on_grid(self, np.asarray(s, dtype=complex), self._response)

    def __getstate__(self) -> dict:
        return state_of(self)

    def _response(self, s: np.ndarray) -> np.ndarray:
        if self.name == "none":
            return np.ones_like(s)
        if self.name == "eq45":
            return _polyratio(self.rational(), s)
        tau, t = self.compute_s, self.sample_s
        x = s * t
        zoh = np.where(np.abs(x) < 1e-8, 1.0 - x / 2, (1 - np.exp(-x)) / np.where(x == 0, 1, x))
        return np.exp(-tau * s) * zoh**self.n_holds

    def rational(self) -> tuple[np.ndarray, np.ndarray]:
        """Rational (num, den) for closed-loop poles and time simulation."""
        tau, t = self.compute_s, self.sample_s
        if self.name == "none":
            return np.array([1.0]), np.array([1.0])
        if self.name == "eq45":
            # eq. (4) and eq. (5) exactly as printed
            n4 = np.array([tau**2 / 12, -tau / 2, 1.0])
            d4 = np.array([tau**2 / 12, tau / 2, 1.0])
            d5 = np.array([t**2 / 12, t / 2, 1.0])
            return n4, np.polymul(d4, d5)
        num, den = pade_exp(tau, 3) if tau > 0 else (np.array([1.0]), np.array([1.0]))
        qn, qd = pade_zoh(t, 4)
        for _ in range(self.n_holds):
            num, den = np.polymul(num, qn), np.polymul(den, qd)
        return num, den


def _polyratio(nd: tuple[np.ndarray, np.ndarray], s: np.ndarray) -> np.ndarray:
    return np.polyval(nd[0], s) / np.polyval(nd[1], s)


DELAY_MODELS = {
    "paper": DelayModel(
        "paper",
        "exp(-0.008 s) * [(1 - exp(-sT))/(sT)]^2, T = 0.025 s: computational delay, "
        "the ZOH and a second sample-and-hold (default; reproduces the paper's margins)",
    ),
    "exact": DelayModel("exact", "exp(-0.008 s) * (1 - exp(-sT))/(sT), T = 0.025 s"),
    "eq45": DelayModel("eq45", "the Pade forms of eqs. (4) and (5)"),
    "none": DelayModel("none", "no delay (analytic test cases only)"),
}


def custom_delay_name(compute_s: float, sample_s: float, holds: int) -> str:
    """The name under which a spec's ``delay = { compute_s, sample_s, holds }`` travels."""
    return f"custom:{compute_s!r},{sample_s!r},{int(holds)}"


def delay_model(name: str) -> DelayModel:
    """Look up a delay model by name (``paper``, ``exact``, ``eq45``, ``none``, or
    ``custom:COMPUTE_S,SAMPLE_S,HOLDS`` from :func:`custom_delay_name`)."""
    if name.startswith("custom:"):
        try:
            c, t, h = name[7:].split(",")
            return DelayModel(name, f"exp(-{float(c):g} s) * [(1 - exp(-sT))/(sT)]^{int(h)}, "
                                    f"T = {float(t):g} s", float(c), float(t), int(h))
        except ValueError:
            raise ValueError(f"bad custom delay model {name!r}") from None
    try:
        return DELAY_MODELS[name]
    except KeyError:
        raise ValueError(
            f"unknown delay model {name!r} (expected one of {', '.join(DELAY_MODELS)})"
        ) from None

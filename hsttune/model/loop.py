"""The feedback loop: plant, delay model and controller, numerically.

``L(s) = K(s) Gn(s) D(s)``, negative feedback; ``S = 1/(1+L)``,
``T = L/(1+L)``; disturbance to attitude ``theta/d = G/(1+L)`` with the
physical plant ``G = Gn/I`` (rad per N m); wheel torque per disturbance
``u/d = -L/(1+L)`` (the controller cancels the disturbance torque).

For closed-loop poles and time responses the loop is realized in state
space: the modal plant and the compensator ``K(s) D(s)`` (rational; the FIR
and the exponential delays through their Pade forms) as a cascade of first
and second order sections.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from hsttune.model.blocks import Controller
from hsttune.model.gridmemo import Kept
from hsttune.model.plant import DelayModel, Plant, StateSpace, delay_model, hst_plant


def _groups(roots: np.ndarray) -> list[np.ndarray]:
    """Split roots into conjugate pairs / real pairs / a single real."""
    roots = np.asarray(roots, dtype=complex)
    tol = 1e-9 * (1 + np.abs(roots))
    cpx = roots[(roots.imag > tol)]
    real = np.sort(roots[np.abs(roots.imag) <= tol].real)
    groups = [np.array([r, np.conj(r)]) for r in cpx]
    for i in range(0, len(real) - 1, 2):
        groups.append(real[i:i + 2].astype(complex))
    if len(real) % 2:
        groups.append(real[-1:].astype(complex))
    return groups


def _section(zeros: np.ndarray, poles: np.ndarray) -> StateSpace:
    """Controllable-form realization of prod(s - z)/prod(s - p), len(z) <= len(p): of
    the same roots the same matrices, once (:func:`_section_of`; read-only)."""
    return _section_of(zeros.astype(complex).tobytes(), poles.astype(complex).tobytes())


@lru_cache(maxsize=4096)
def _section_of(zb: bytes, pb: bytes) -> StateSpace:
    ss = _realize(np.frombuffer(zb, dtype=complex), np.frombuffer(pb, dtype=complex))
    for m in (ss.a, ss.b, ss.c, ss.d):
        m.setflags(write=False)
    return ss


def _realize(zeros: np.ndarray, poles: np.ndarray) -> StateSpace:
    num = np.real(np.poly(zeros)) if len(zeros) else np.array([1.0])
    den = np.real(np.poly(poles))
    n = len(den) - 1
    num = np.concatenate([np.zeros(n + 1 - len(num)), num])
    d = num[0]
    r = num[1:] - d * den[1:]  # strictly proper remainder
    a = np.zeros((n, n))
    a[0, :] = -den[1:]
    if n > 1:
        a[1:, :-1] = np.eye(n - 1)
    b = np.zeros((n, 1))
    b[0, 0] = 1.0
    c = r.reshape(1, n)
    return StateSpace(a, b, c, np.array([[d]]))


def series(first: StateSpace, second: StateSpace) -> StateSpace:
    """``second * first`` (signal passes ``first`` then ``second``)."""
    n1, n2 = first.a.shape[0], second.a.shape[0]
    a = np.zeros((n1 + n2, n1 + n2))  # [[A1, 0], [B2 C1, A2]], assembled by hand (np.block
    a[:n1, :n1] = first.a  # cost more than the products here)
    a[n1:, :n1] = second.b @ first.c
    a[n1:, n1:] = second.a
    b = np.concatenate([first.b, second.b @ first.d])
    c = np.concatenate([second.d @ first.c, second.c], axis=1)
    return StateSpace(a, b, c, second.d @ first.d)


@lru_cache(maxsize=64)
def _delay_zpk(delay: DelayModel) -> tuple[np.ndarray, np.ndarray, float]:
    """The delay model's zeros, poles and gain (its Pade form): once per model."""
    num, den = delay.rational()
    zd, pd = np.roots(num), np.roots(den)
    for m in (zd, pd):
        m.setflags(write=False)
    return zd, pd, (num[0] / den[0] if len(num) else 1.0)


def zpk_to_ss(zeros: np.ndarray, poles: np.ndarray, gain: float) -> StateSpace:
    """Cascade realization of ``gain prod(s - z) / prod(s - p)`` (proper)."""
    if len(zeros) > len(poles):
        raise ValueError(f"improper: {len(zeros)} zeros > {len(poles)} poles")
    zg = sorted(_groups(zeros), key=lambda g: np.abs(g).max())
    pg = sorted(_groups(poles), key=lambda g: np.abs(g).max())
    # give each pole group the zero group nearest in frequency that fits
    sections = []
    mz = [float(np.abs(z).max()) for z in zg]  # each group's largest |root|, once
    for p in pg:
        pick, mp = None, float(np.abs(p).max())
        for i, z in enumerate(zg):
            if len(z) <= len(p) and (pick is None or abs(mz[i] - mp) < abs(mz[pick] - mp)):
                pick = i
        if pick is not None:
            z = zg.pop(pick)
            mz.pop(pick)
        else:
            z = np.array([], dtype=complex)
        sections.append(_section(z, p))
    if zg:  # a lone real zero left with only pairs used: split a pair group
        raise ValueError("could not pair zeros with poles; realize with fewer zeros")
    ss = sections[0] if sections else StateSpace(np.zeros((0, 0)), np.zeros((0, 1)),
                                                 np.zeros((1, 0)), np.ones((1, 1)))
    for sec in sections[1:]:
        ss = series(ss, sec)
    return StateSpace(ss.a, ss.b, ss.c * gain, ss.d * gain)


# compensator realizations by (Controller.key, delay model)
_COMPENSATORS = Kept(256)


def clear_memos() -> None:
    """Forget the compensator realizations, their sections and the delay models' Pade
    roots (:mod:`hsttune.model.memos`)."""
    _COMPENSATORS.clear()
    _section_of.cache_clear()
    _delay_zpk.cache_clear()


def memo_sizes() -> dict[str, int]:
    return {"compensators": len(_COMPENSATORS), "sections": _section_of.cache_info().currsize,
            "delay roots": _delay_zpk.cache_info().currsize}


@dataclass(frozen=True)
class Loop:
    """Controller ``K`` on the inertia-normalized plant with delay model ``D``."""

    controller: Controller
    plant: Plant
    delay: DelayModel
    # the spec's [scenario] (hsttune.model.scenario.Scenario); None: eq. (9) on the HST
    scenario: object = None

    @staticmethod
    def of(controller: Controller, delay: str = "paper", plant: Plant | None = None,
           scenario: object = None) -> "Loop":
        return Loop(controller, plant if plant is not None else hst_plant(), delay_model(delay),
                    scenario)

    # ---- frequency responses (numpy) ----
    def L(self, s: np.ndarray) -> np.ndarray:
        return (self.controller.response(s) * self.plant.response_normalized(s)
                * self.delay.response(s))

    def dense_grid(self, key: tuple, make) -> np.ndarray:
        """The dense grid ``make()`` kept on this loop by ``key`` (made once, read-only):
        :meth:`responses` on it are computed once too."""
        grids = self.__dict__.setdefault("_dense_grids", {})  # a frozen Loop's own memo
        if key not in grids:
            grids[key] = make()
            grids[key].setflags(write=False)
        return grids[key]

    def responses(self, f_hz: np.ndarray) -> dict[str, np.ndarray]:
        """L, S, T, KS (normalized) and theta/d (rad/(N m)) on a grid in Hz.  On a grid of
        :meth:`dense_grid` (that very array) computed once per loop, read-only: the
        analysis and the validation's grid slacks both read the dense grid's L."""
        f = np.asarray(f_hz, dtype=float)
        if not any(f is g for g in self.__dict__.get("_dense_grids", {}).values()):
            return self._responses(f)
        memo = self.__dict__.setdefault("_on_grids", {})
        if id(f) not in memo:  # a grid the loop keeps: its id is not reused
            memo[id(f)] = self._responses(f)
            for v in memo[id(f)].values():
                v.setflags(write=False)
        return memo[id(f)]

    def _responses(self, f_hz: np.ndarray) -> dict[str, np.ndarray]:
        s = 2j * np.pi * f_hz
        k = self.controller.response(s)
        g = self.plant.response_normalized(s)
        lo = k * g * self.delay.response(s)
        sens = 1.0 / (1.0 + lo)
        gd = g / self.plant.inertia_kg_m2 if self.plant.d_at_u else self.plant.response_d(s)
        return {"L": lo, "S": sens, "T": lo * sens, "KS": k * sens, "theta_d": gd * sens}

    # ---- rational realization ----
    def compensator_zpk(self) -> tuple[np.ndarray, np.ndarray, float]:
        """Zeros, poles, gain of ``K(s) D(s)`` (Pade forms where irrational)."""
        zk, pk, kk = self.controller.zpk()
        zd, pd, kd = _delay_zpk(self.delay)
        return np.concatenate([zk, zd]), np.concatenate([pk, pd]), kk * kd

    def compensator_ss(self) -> StateSpace:
        """:func:`zpk_to_ss` of ``K(s) D(s)``, once per controller values and delay model
        (read-only): every member of an uncertainty set shares it (10 ms each, asked 2-3
        times per member by the judge), and so do two controllers of the same values (a
        start's stabilization check and its guard bias: 2 ms of a forked start's 12 before
        its solve)."""
        key = getattr(self.controller, "key", None)  # None: not kept
        if key is None:
            return self._compensator_ss()
        return _COMPENSATORS.get((key, self.delay), self._compensator_ss)

    def _compensator_ss(self) -> StateSpace:
        ss = zpk_to_ss(*self.compensator_zpk())
        for m in (ss.a, ss.b, ss.c, ss.d):
            m.setflags(write=False)
        return ss

    @staticmethod
    def closed_loop_a(gp: StateSpace, comp: StateSpace) -> np.ndarray:
        """The loop's state matrix: the plant's ``gp`` closed by the compensator ``comp``."""
        # u_n = K D (-theta); theta = Cp x; x' = Ap x + Bp (u_n + d/I)
        ap, bp, cp = gp.a, gp.b, gp.c
        return np.block([[ap - bp @ comp.d @ cp, bp @ comp.c], [-comp.b @ cp, comp.a]])

    def closed_loop(self) -> StateSpace:
        """Closed loop from disturbance torque d (N m) to [theta (rad), u (N m)]."""
        gp = self.plant.ss_normalized()
        cp = gp.c
        comp = self.compensator_ss()
        ak, ck, dk = comp.a, comp.c, comp.d
        inertia = self.plant.inertia_kg_m2
        a = self.closed_loop_a(gp, comp)
        b = np.vstack([self.plant.disturbance_input(), np.zeros((ak.shape[0], 1))])
        c = np.vstack([np.hstack([cp, np.zeros((1, ak.shape[0]))]),
                       inertia * np.hstack([-dk @ cp, ck])])
        return StateSpace(a, b, c, np.zeros((2, 1)))

    def closed_loop_reference(self) -> StateSpace:
        """Closed loop from the reference r (plant units) to [y, u]: ``u_n = K D (r - y)``."""
        cl = self.closed_loop()
        comp = self.compensator_ss()
        gp = self.plant.ss_normalized()
        inertia = self.plant.inertia_kg_m2
        b = np.vstack([gp.b @ comp.d, comp.b])
        return StateSpace(cl.a, b, cl.c, np.array([[0.0], [inertia * comp.d[0, 0]]]))

    def closed_loop_poles(self) -> np.ndarray:
        """Poles of the loop: the plant's u-path states and the compensator's (a d->y
        transfer's own states are not in the loop: ``LinearPlant.ss_loop``)."""
        gp = getattr(self.plant, "ss_loop", self.plant.ss_normalized)()
        return np.linalg.eigvals(self.closed_loop_a(gp, self.compensator_ss()))

    def rhp_pole_sum(self) -> float:
        """Sum of Re q over the closed-loop poles with Re q > 0 (0 for a plant given as
        data, which has no poles: the Nyquist count judges it)."""
        if not self.plant.has_ss:
            return 0.0
        q = self.closed_loop_poles()
        return float(np.sum(q.real[q.real > 0]))


@dataclass(frozen=True)
class OpenLoop:
    """The reference "no control": ``theta/d`` is the plant's disturbance transfer."""

    plant: object

    def responses(self, f_hz: np.ndarray) -> dict[str, np.ndarray]:
        s = 2j * np.pi * np.asarray(f_hz, dtype=float)
        return {"theta_d": self.plant.response_d(s)}


@dataclass(frozen=True)
class Context:
    """What requirement constants need: the plant and the reference loops."""

    plant: Plant
    delay: str
    scenario: object = None  # the spec's [scenario]; None: eq. (9)

    def reference_loop(self, name: str) -> Loop:
        """A published design on this context's plant (cached for the nominal HST), or
        ``open_loop``: no control (the reference of attenuation on other plants)."""
        if name == "open_loop":
            return OpenLoop(self.plant)  # type: ignore[return-value]
        if self.plant == hst_plant():
            return _reference_loop(name, self.delay)
        from hsttune.model.designs import published

        return Loop(published(name), self.plant, delay_model(self.delay))


@lru_cache(maxsize=None)
def _reference_loop(name: str, delay: str) -> Loop:
    from hsttune.model.designs import published

    return Loop.of(published(name), delay)

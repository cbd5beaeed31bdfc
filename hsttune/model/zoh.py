"""The plant's exact ZOH equivalent at the flight computer's rate, with its delay.

Fractional delay (tau < T).  The control ``u_k`` computed from ``theta_k = C x(kT)`` is
applied at ``kT + tau``, so the wheel torque is ``u_{k-1}`` on ``[kT, kT + tau)`` and
``u_k`` on ``[kT + tau, (k+1)T)``.  With ``Gamma(t) = int_0^t e^{As} ds B``::

    x(kT + tau) = e^{A tau} x_k + Gamma(tau) u_{k-1}
    x_{k+1}     = e^{A(T - tau)} x(kT + tau) + Gamma(T - tau) u_k
                = Phi x_k + Gamma1 u_{k-1} + Gamma0 u_k,
    Phi = e^{AT},  Gamma0 = Gamma(T - tau),  Gamma1 = e^{A(T - tau)} Gamma(tau)

(the modified z-transform), state ``[x_k; u_{k-1}]``.  ``e^{At}`` and ``Gamma(t)`` are
the blocks of ``expm([[A, B], [0, 0]] t)``.  tau = 0 gives the ZOH (Gamma1 = 0), tau = T a
one-sample delay (Gamma0 = 0).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from hsttune.model.linalg import expm
from hsttune.model.plant import StateSpace


def _phi_gamma(a: np.ndarray, b: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """``(e^{At}, int_0^t e^{As} ds B)`` from one exponential of the augmented matrix."""
    n, m = a.shape[0], b.shape[1]
    e = expm(np.block([[a, b], [np.zeros((m, n + m))]]) * t)
    return e[:n, :n], e[:n, n:]


@dataclass(frozen=True, eq=False)
class ModalRational:
    """2x2 modal blocks as ``(a z^2 + b z + c) / (z (z - p1) (z - p2))``, one entry per
    mode (:attr:`DiscretePlant._two_by_two_rational`)."""

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    p1: np.ndarray
    p2: np.ndarray


@dataclass(frozen=True, eq=False)
class DiscretePlant:
    """``x_{k+1} = Phi x_k + Gamma1 u_{k-1} + Gamma0 u_k``, ``y_k = C x_k``."""

    phi: np.ndarray
    gamma0: np.ndarray
    gamma1: np.ndarray
    c: np.ndarray
    sample_s: float
    delay_s: float

    blocks: tuple[np.ndarray, ...] = ()  # index sets of A's uncoupled diagonal blocks

    def response(self, f_hz: np.ndarray) -> np.ndarray:
        """``Gd(e^{jwT}) = C (zI - Phi)^-1 (Gamma0 + Gamma1 / z)``, summed over the
        uncoupled blocks of Phi (a modal plant: 2x2 each)."""
        z = np.exp(2j * np.pi * np.atleast_1d(np.asarray(f_hz, dtype=float)) * self.sample_s)
        out = np.zeros(z.shape, dtype=complex)
        two = self._two_by_two_rational
        if two is not None:  # every 2x2 block at once: (A z^2 + B z + C) / (z (z - p1)(z - p2))
            zz = z[:, None]
            out += (((two.a * zz + two.b) * zz + two.c)
                    / ((zz - two.p1) * (zz - two.p2) * zz)).sum(axis=1)
        for phi, g0, g1, c in self._parts:
            if len(c) == 2 and two is not None:
                continue
            r = g0[None, :] + g1[None, :] / z[:, None]
            m = z[:, None, None] * np.eye(len(c)) - phi
            out += np.linalg.solve(m, r[..., None])[..., 0] @ c
        return out.reshape(np.shape(f_hz))

    @cached_property
    def _two_by_two_rational(self) -> ModalRational | None:
        """Each 2x2 block ``C (zI - Phi)^-1 (Gamma0 + Gamma1/z)`` as the rational function
        ``(A z^2 + B z + C) / (z (z - p1) (z - p2))`` (by the adjugate of ``zI - Phi``;
        ``p1``, ``p2`` its eigenvalues), the modes stacked; None when there are no 2x2
        blocks.  One complex division per mode and frequency, where the adjugate form took
        four (a flown member's dense grid, 8,241 points of ten modes: 17-21 -> 3.4 ms; 2e-12
        from an extended-precision evaluation, the adjugate form 1e-12)."""
        two = self._two_by_two
        if two is None:
            return None
        phi, g0, g1, c = two
        alpha = c[:, 1] * phi[:, 1, 0] - c[:, 0] * phi[:, 1, 1]
        beta = c[:, 0] * phi[:, 0, 1] - c[:, 1] * phi[:, 0, 0]
        a = c[:, 0] * g0[:, 0] + c[:, 1] * g0[:, 1]
        b = c[:, 0] * g1[:, 0] + c[:, 1] * g1[:, 1] + alpha * g0[:, 0] + beta * g0[:, 1]
        cc = alpha * g1[:, 0] + beta * g1[:, 1]
        # the eigenvalues, so the denominator is evaluated factored: (z - p1)(z - p2) keeps
        # its digits near a root (z -> 1 for the rigid body, where z^2 - T z + D lost 8)
        half = 0.5 * (phi[:, 0, 0] + phi[:, 1, 1])
        root = np.sqrt((0.25 * (phi[:, 0, 0] - phi[:, 1, 1]) ** 2
                        + phi[:, 0, 1] * phi[:, 1, 0]).astype(complex))
        return ModalRational(a, b, cc, half + root, half - root)

    @cached_property
    def _two_by_two(self) -> tuple[np.ndarray, ...] | None:
        """The 2x2 blocks' (Phi, Gamma0, Gamma1, C) stacked (a modal plant: one per mode),
        None when there are none."""
        two = [p for p in self._parts if len(p[3]) == 2]
        if not two:
            return None
        return tuple(np.array([p[k] for p in two]) for k in range(4))

    @cached_property
    def _parts(self) -> list[tuple[np.ndarray, ...]]:
        """(Phi, Gamma0, Gamma1, C) of each uncoupled block."""
        return [(self.phi[np.ix_(i, i)], self.gamma0[i, 0], self.gamma1[i, 0], self.c[0, i])
                for i in self.blocks or (np.arange(self.phi.shape[0]),)]

    def augmented(self) -> StateSpace:
        """State ``[x_k; u_{k-1}]``, input ``u_k``, output ``y_k``."""
        n = self.phi.shape[0]
        a = np.block([[self.phi, self.gamma1], [np.zeros((1, n + 1))]])
        b = np.vstack([self.gamma0, np.ones((1, 1))])
        return StateSpace(a, b, np.hstack([self.c, np.zeros((1, 1))]), np.zeros((1, 1)))


def diagonal_blocks(a: np.ndarray) -> tuple[np.ndarray, ...]:
    """Index sets of the uncoupled diagonal blocks of ``a`` (connected components of its
    nonzero pattern); one block when everything couples."""
    n = a.shape[0]
    link = (a != 0) | (a.T != 0)
    seen, out = np.zeros(n, dtype=bool), []
    for i in range(n):
        if seen[i]:
            continue
        comp, todo = [], [i]
        seen[i] = True
        while todo:
            j = todo.pop()
            comp.append(j)
            for k in np.nonzero(link[j] & ~seen)[0]:
                seen[k] = True
                todo.append(k)
        out.append(np.array(sorted(comp)))
    return tuple(out)


def discretize(ss: StateSpace, sample_s: float, delay_s: float) -> DiscretePlant:
    """Exact ZOH equivalent of ``ss`` with the input delayed by ``0 <= delay_s <= sample_s``.

    Uncoupled diagonal blocks of A (the modes of a modal plant) stay uncoupled in Phi
    and the Gammas (exact zeros); the frequency response is summed over them."""
    if not 0 <= delay_s <= sample_s:
        raise ValueError("the fractional-delay form needs 0 <= delay <= T")
    phi, _ = _phi_gamma(ss.a, ss.b, sample_s)
    phi_rest, gamma0 = _phi_gamma(ss.a, ss.b, sample_s - delay_s)
    _, gamma_tau = _phi_gamma(ss.a, ss.b, delay_s)
    return DiscretePlant(phi, gamma0, phi_rest @ gamma_tau, ss.c, sample_s, delay_s,
                         diagonal_blocks(ss.a))

"""Controller blocks: one formula per block, evaluated numerically and symbolically.

Every block is a function of the Laplace variable ``s`` and its parameters,
written with ``+ - * /`` only, so the same code runs on complex numpy arrays
(analysis) and on :class:`hsttune.model.cplx.Cplx` pairs of CasADi expressions
(optimizer).  Frequencies are parameters in Hz (``*_hz``) and converted to
rad/s inside.  Each block also exports its exact zeros/poles/gain (rad/s,
``K(s) = k prod(s - z) / prod(s - p)``) for closed-loop poles and simulation.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property, lru_cache
from typing import Any, Callable

import numpy as np

from hsttune.model.cplx import Cplx
from hsttune.model.plant import SAMPLE_PERIOD_S, TWO_PI, pade_exp

FIR_PADE_ORDER = 5  # rational form of exp(-sT) inside the FIR
FIR_PADE_ORDER_2T = 8  # ... and of exp(-2sT)


# --------------------------------------------------------------------------
# formulas (generic in s)
# --------------------------------------------------------------------------

def pid(s: Any, kp: Any, ki: Any, kd: Any) -> Any:
    """Series PID of the paper, ``Kp (1 + Ki/s + Kd s)``."""
    return kp * (1 + ki / s + kd * s)


def fir3(zinv: Any, a: Any) -> Any:
    """Symmetric 3-tap FIR ``a + (1 - 2a) z^-1 + a z^-2`` (unit DC gain)."""
    return a + (1 - 2 * a) * zinv + a * zinv * zinv


def pid_fir(s: Any, kp: Any, ki: Any, kd: Any, fir_a: Any) -> Any:
    """PID with the 40 Hz FIR in the rate path, ``Kp (1 + Ki/s + Kd s F(z))``."""
    return kp * (1 + ki / s + kd * s * fir3(exp_neg(s, SAMPLE_PERIOD_S), fir_a))


def quad(s: Any, w: Any, zeta: Any) -> Any:
    """Normalized second-order polynomial ``(s/w)^2 + 2 zeta s/w + 1``."""
    x = s / w
    return x * x + 2 * zeta * x + 1


def dipole(s: Any, f_zero_hz: Any, zeta_zero: Any, f_pole_hz: Any) -> Any:
    """Disturbance-rejection dipole ``quad(z, zeta_z) / ((s/p)^2 + 1)`` (eq. 6)."""
    return quad(s, TWO_PI * f_zero_hz, zeta_zero) / quad(s, TWO_PI * f_pole_hz, 0.0)


def so2(s: Any, f_zero_hz: Any, zeta_zero: Any, f_pole_hz: Any, zeta_pole: Any) -> Any:
    """Generalized second-order filter of Appendix A (structural filter, eq. 8)."""
    return quad(s, TWO_PI * f_zero_hz, zeta_zero) / quad(s, TWO_PI * f_pole_hz, zeta_pole)


def lowpass2(s: Any, f_hz: Any, zeta: Any) -> Any:
    """Second-order roll-off ``1 / quad(w, zeta)`` (last factor of eq. 16)."""
    return 1 / quad(s, TWO_PI * f_hz, zeta)


def exp_neg(s: Any, tau_s: float) -> Any:
    """``exp(-tau s)``: on a :class:`Cplx` with its own back-end's functions, else numpy."""
    if isinstance(s, Cplx):
        o = s.ops
        mag = o.exp(-tau_s * s.re)
        return Cplx(mag * o.cos(tau_s * s.im), -mag * o.sin(tau_s * s.im), o)
    return np.exp(-tau_s * np.asarray(s, dtype=complex))


# --------------------------------------------------------------------------
# exact zeros / poles / gain
# --------------------------------------------------------------------------

Zpk = tuple[np.ndarray, np.ndarray, float]


def _quad_zpk(w: float, zeta: float) -> tuple[np.ndarray, float]:
    """Roots of ``quad`` and its leading coefficient ``1/w^2``."""
    return np.roots([1.0, 2 * zeta * w, w * w]), 1.0 / (w * w)


def _ratio_zpk(wz: float, zz: float, wp: float, zp: float) -> Zpk:
    z, kz = _quad_zpk(wz, zz)
    p, kp_ = _quad_zpk(wp, zp)
    return z, p, kz / kp_


def _pid_zpk(kp: float, ki: float, kd: float) -> Zpk:
    if kd == 0:  # a PI: Kp (s + Ki) / s
        return np.array([-ki + 0j]), np.array([0.0 + 0j]), kp
    return np.roots([kd, 1.0, ki]), np.array([0.0 + 0j]), kp * kd


def _pid_fir_zpk(kp: float, ki: float, kd: float, fir_a: float) -> Zpk:
    # exp(-sT) ~ N1/D1 and exp(-2sT) ~ N2/D2 (distinct Pade poles, no repeats)
    #   F = a + (1-2a) N1/D1 + a N2/D2 = F_num / (D1 D2)
    n1, d1 = pade_exp(SAMPLE_PERIOD_S, FIR_PADE_ORDER)
    n2, d2 = pade_exp(2 * SAMPLE_PERIOD_S, FIR_PADE_ORDER_2T)
    a = fir_a
    dd = np.polymul(d1, d2)
    f_num = np.polyadd(np.polyadd(a * dd, (1 - 2 * a) * np.polymul(n1, d2)),
                       a * np.polymul(n2, d1))
    # K = kp (s DD + ki DD + kd s^2 F_num) / (s DD)
    num = np.polyadd(np.polyadd(np.polymul([1.0, 0.0], dd), ki * dd),
                     kd * np.polymul([1.0, 0.0, 0.0], f_num))
    den = np.polymul([1.0, 0.0], dd)
    return np.roots(num), np.roots(den), kp * num[0] / den[0]


# --------------------------------------------------------------------------
# registry
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class BlockKind:
    """A block type: its formula, parameter names and exact zpk."""

    name: str
    params: tuple[str, ...]
    formula: Callable[..., Any]
    zpk: Callable[..., Zpk]
    rational: bool = True  # False: zpk is a Pade approximation
    doc: str = ""


BLOCK_KINDS: dict[str, BlockKind] = {
    "pid": BlockKind("pid", ("kp", "ki", "kd"), pid, _pid_zpk,
                     doc="Kp (1 + Ki/s + Kd s)"),
    "pid_fir": BlockKind("pid_fir", ("kp", "ki", "kd", "fir_a"), pid_fir, _pid_fir_zpk,
                         rational=False,
                         doc="Kp (1 + Ki/s + Kd s F), F = a + (1-2a) z^-1 + a z^-2 at 40 Hz"),
    "dipole": BlockKind(
        "dipole", ("f_zero_hz", "zeta_zero", "f_pole_hz"), dipole,
        lambda f_zero_hz, zeta_zero, f_pole_hz: _ratio_zpk(
            TWO_PI * f_zero_hz, zeta_zero, TWO_PI * f_pole_hz, 0.0),
        doc="[(s/z)^2 + 2 zeta_z s/z + 1] / [(s/p)^2 + 1]"),
    "so2": BlockKind(
        "so2", ("f_zero_hz", "zeta_zero", "f_pole_hz", "zeta_pole"), so2,
        lambda f_zero_hz, zeta_zero, f_pole_hz, zeta_pole: _ratio_zpk(
            TWO_PI * f_zero_hz, zeta_zero, TWO_PI * f_pole_hz, zeta_pole),
        doc="[(s/z)^2 + 2 zeta_z s/z + 1] / [(s/p)^2 + 2 zeta_p s/p + 1]"),
    "lowpass2": BlockKind(
        "lowpass2", ("f_hz", "zeta"), lowpass2,
        lambda f_hz, zeta: (np.array([], dtype=complex),) + _quad_zpk(TWO_PI * f_hz, zeta)[:1]
        + ((TWO_PI * f_hz) ** 2,),
        doc="1 / [(s/w)^2 + 2 zeta s/w + 1]"),
}


def block_kind(name: str) -> BlockKind:
    try:
        return BLOCK_KINDS[name]
    except KeyError:
        raise ValueError(
            f"unknown block kind {name!r} (expected one of {', '.join(BLOCK_KINDS)})"
        ) from None


@dataclass(frozen=True)
class Block:
    """One block of a controller with numeric parameter values."""

    kind: str
    values: dict[str, float] = field(default_factory=dict)
    label: str = ""

    def response(self, s: Any) -> Any:
        return block_kind(self.kind).formula(s, **self.values)

    def zpk(self) -> Zpk:
        z, p, k = _block_zpk(self.kind, tuple(self.values.items()))
        return z.copy(), p.copy(), k

    @property
    def key(self) -> tuple:
        """What defines the block's math, hashable: its kind and values (not its label)."""
        return (self.kind, tuple(self.values.items()))


def clear_memos() -> None:
    """Forget the blocks' zeros and poles (:mod:`hsttune.model.memos`)."""
    _block_zpk.cache_clear()


def memo_sizes() -> dict[str, int]:
    return {"block roots": _block_zpk.cache_info().currsize}


@lru_cache(maxsize=4096)
def _block_zpk(kind: str, items: tuple) -> Zpk:
    """A block's zeros, poles and gain by its kind and parameter values: a search that
    moves one parameter at a time (finite differences) finds the other blocks' roots
    here (the same arrays: ``np.roots`` is a pure function of its coefficients)."""
    z, p, k = block_kind(kind).zpk(**dict(items))
    return np.asarray(z, dtype=complex), np.asarray(p, dtype=complex), float(k)


@dataclass(frozen=True)
class ZpkBlock:
    """A block given by its zeros, poles and gain (rad/s), e.g. read from design.json."""

    zeros: tuple[complex, ...]
    poles: tuple[complex, ...]
    gain: float
    label: str = "zpk"
    kind: str = "zpk"

    def response(self, s: Any) -> Any:
        s = np.asarray(s, dtype=complex)
        out = np.full(s.shape, self.gain, dtype=complex)
        for z in self.zeros:
            out = out * (s - z)
        for p in self.poles:
            out = out / (s - p)
        return out

    def zpk(self) -> Zpk:
        return (np.asarray(self.zeros, dtype=complex), np.asarray(self.poles, dtype=complex),
                float(self.gain))

    @property
    def values(self) -> dict[str, float]:
        return {}

    @property
    def key(self) -> tuple:
        """What defines the block's math, hashable: its roots and gain (as tuples: a block
        may be given arrays)."""
        return (self.kind, (tuple(complex(z) for z in self.zeros),
                            tuple(complex(p) for p in self.poles), float(self.gain)))


@dataclass(frozen=True)
class Controller:
    """A series connection of blocks, ``K(s) = prod_i B_i(s)``."""

    blocks: tuple[Block, ...]

    def response(self, s: Any) -> Any:
        out: Any = 1.0
        for b in self.blocks:
            out = out * b.response(s)
        return out

    @property
    def rational(self) -> bool:
        """True when the zpk is exact (no FIR approximated by Pade)."""
        return all(b.kind == "zpk" or block_kind(b.kind).rational for b in self.blocks)

    def zpk(self) -> Zpk:
        """Zeros, poles (rad/s) and gain; computed once per controller (a judge asks for
        them 5-10 times per model: grids, resonances, axis poles), copies returned."""
        z, p, k = self._zpk
        return z.copy(), p.copy(), k

    @cached_property
    def key(self) -> tuple:
        """What defines the controller's math, hashable: each block's :attr:`Block.key`
        (kind and values; a :class:`ZpkBlock`'s roots and gain), in order."""
        return tuple(b.key for b in self.blocks)

    @cached_property
    def _zpk(self) -> Zpk:
        zs, ps, k = [], [], 1.0
        for b in self.blocks:
            z, p, kb = b.zpk()
            zs.append(z)
            ps.append(p)
            k *= kb
        return np.concatenate(zs), np.concatenate(ps), k

    def with_values(self, values: dict[str, float]) -> "Controller":
        """Copy with parameters replaced, keyed ``"<label>.<param>"``."""
        blocks: list[Any] = []
        for b in self.blocks:
            if isinstance(b, ZpkBlock):
                blocks.append(b)
                continue
            v = dict(b.values)
            for p in v:
                key = f"{b.label}.{p}"
                if key in values:
                    v[p] = float(values[key])
            blocks.append(Block(b.kind, v, b.label))
        return Controller(tuple(blocks))

    def values(self) -> dict[str, float]:
        return {f"{b.label}.{p}": float(x) for b in self.blocks for p, x in b.values.items()}

"""A filter block as flown, as one formula: its matched 40 Hz section in ``w = z^-1``.

:mod:`hsttune.model.discrete` realizes a dipole, a generalized second-order filter
(``so2``) or a second-order roll-off (``lowpass2``) as one second-order section by
the matched pole-zero map: every root ``r -> e^{rT}``, zeros at infinity at
``z = -1``, the DC gain matched, a dipole's poles exactly on the unit circle.  Here
the same map is written with ``+ - *`` and one ``exp`` of the block's parameters, so
it runs on numpy (the judge, the tests) and on CasADi expressions (the NLP rows of a
scenario model as flown, :mod:`hsttune.solve.transcription`): the optimizer sees the
section the flight computer runs, not a ratio frozen at the last design.

A quadratic ``(s/w0)^2 + 2 zeta s/w0 + 1`` maps to ``1 + a1 w + a2 w^2`` with
``a2 = e^{-2 zeta w0 T}`` and ``a1 = -2 e^{-zeta w0 T} cos(w0 T sqrt(1 - zeta^2))``,
whose cosine is ``cosh`` of the real part for ``zeta > 1``: both are ``cos(sqrt(x))``
at ``x = (w0 T)^2 (1 - zeta^2)``, an entire function of ``x``, evaluated by its Taylor
series (smooth through ``zeta = 1``, where the two roots meet).  The coefficients are
not rounded to the flight word here (float32: relative 6e-8).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from hsttune.model.blocks import block_kind
from hsttune.model.cplx import Cplx
from hsttune.model.discrete import WORDS
from hsttune.model.ops import NUMPY, Ops
from hsttune.model.plant import TWO_PI

FLOWN_KINDS = frozenset({"dipole", "so2", "lowpass2"})  # the PID keeps the delay model
# A scenario model's rows see its filters as flown below this fraction of the Nyquist
# frequency, where the margins' crossings live (the defect there: 4.7 deg at 0.9 Hz and
# 21 deg at 4 Hz for a design of specs/robust.toml).  Above it, in the HST's
# roll-off band, the matched map of a lowpass adds up to 14 dB of attenuation at 16 Hz
# that the continuous judge does not credit: the continuous filters stay there.
FLOWN_BAND = 0.4
# Taylor terms of cos(sqrt(x)): the last one is below 1e-16 of the sum for
# -120 <= x <= 30 (w0 T <= pi and zeta <= 3.5)
COS_SQRT_TERMS = 40
_COS_SQRT = tuple((-1) ** k / math.factorial(2 * k) for k in range(COS_SQRT_TERMS))


def cos_sqrt(x: Any) -> Any:
    """``cos(sqrt(x))`` for real ``x`` of either sign (``cosh(sqrt(-x))`` below 0)."""
    out: Any = _COS_SQRT[-1]
    for c in reversed(_COS_SQRT[:-1]):
        out = out * x + c
    return out


def matched_quad(w0_rad_s: Any, zeta: Any, t_s: float, ops: Ops = NUMPY) -> tuple[Any, Any]:
    """``(a1, a2)`` of ``1 + a1 w + a2 w^2``: the roots of ``(s/w0)^2 + 2 zeta s/w0 + 1``
    mapped by ``e^{sT}``."""
    wt = w0_rad_s * t_s
    r = ops.exp(-zeta * wt)
    return -2 * r * cos_sqrt(wt * wt * (1 - zeta * zeta)), r * r


def _poly(a1: Any, a2: Any, w: Any) -> Any:
    return (w * a2 + a1) * w + 1


def flown_section(kind: str, values: dict[str, Any], w: Any, t_s: float,
                  ops: Ops = NUMPY, word: str | None = None) -> Any:
    """The block's matched section at ``w = e^{-j 2 pi f T}`` (a complex array or a
    :class:`Cplx`), with ``values`` its parameters (numbers or expressions of ``ops``).

    ``word`` ("float32"): a dipole's fixed pole coefficient rounded to it, as stored (the
    rounding moves a 0.12 Hz pole by 7e-5 relative, 0.6-1.4 dB within +-0.1 % of it);
    every other coefficient is a function of free parameters and left exact."""
    return section_coefficients(kind, values, t_s, ops, word).at(w)


@dataclass(frozen=True)
class MatchedSection:
    """What :func:`flown_section` evaluates, of the parameters alone (not of ``w``): the
    section ``gain (1 + b1 w + b2 w^2) / (1 + a1 w + a2 w^2)``, or ``gain (w + 1)^2 /
    (1 + a1 w + a2 w^2)`` for the roll-off (``lowpass``); numbers or expressions."""

    gain: Any
    a1: Any
    a2: Any
    b1: Any = None
    b2: Any = None
    lowpass: bool = False

    def at(self, w: Any) -> Any:
        """The section at ``w = e^{-j 2 pi f T}``."""
        if self.lowpass:
            return self.gain * ((w + 1) * (w + 1)) / _poly(self.a1, self.a2, w)
        return self.gain * _poly(self.b1, self.b2, w) / _poly(self.a1, self.a2, w)


def section_coefficients(kind: str, values: dict[str, Any], t_s: float, ops: Ops = NUMPY,
                         word: str | None = None) -> MatchedSection:
    """The block's matched section (:func:`flown_section`) as coefficients."""
    if kind == "lowpass2":
        a1, a2 = matched_quad(TWO_PI * values["f_hz"], values["zeta"], t_s, ops)
        return MatchedSection((1 + a1 + a2) / 4, a1, a2, lowpass=True)
    if kind not in ("so2", "dipole"):
        raise ValueError(f"no flown formula for a {kind!r} block (expected one of "
                         f"{', '.join(sorted(FLOWN_KINDS))})")
    b1, b2 = matched_quad(TWO_PI * values["f_zero_hz"], values["zeta_zero"], t_s, ops)
    if kind == "so2":
        a1, a2 = matched_quad(TWO_PI * values["f_pole_hz"], values["zeta_pole"], t_s, ops)
    else:  # poles on the unit circle at the disturbance frequency: cos(pT) exactly
        pt = TWO_PI * values["f_pole_hz"] * t_s
        a1, a2 = -2 * cos_sqrt(pt * pt), 1.0
        if word is not None and isinstance(a1, (float, np.floating)):
            # the gain is matched on the exact coefficient, then stored (model.discrete)
            return MatchedSection((1 + a1 + a2) / (1 + b1 + b2), float(WORDS[word](a1)), a2,
                                  b1, b2)
    return MatchedSection((1 + a1 + a2) / (1 + b1 + b2), a1, a2, b1, b2)


def unit_delay(f_hz: Any, t_s: float, ops: Ops = NUMPY) -> Any:
    """``w = e^{-j 2 pi f T}``: a complex array (numpy) or a :class:`Cplx` (``ops``)."""
    if ops is NUMPY:
        return np.exp(-1j * TWO_PI * np.asarray(f_hz, dtype=float) * t_s)
    x = TWO_PI * t_s * f_hz
    return Cplx(ops.cos(x), -ops.sin(x), ops)


def controller_flown(blocks: list[tuple[str, dict[str, Any]]], s: Any, w: Any, flown: Any,
                     t_s: float, ops: Ops = NUMPY, word: str | None = None,
                     both: bool = False, memo: dict | None = None) -> Any:
    """K with its filter blocks blended to their flown sections: ``K_rest(s) [F(s) +
    flown (F_z(w) - F(s))]``, ``F`` the product of the :data:`FLOWN_KINDS` blocks,
    ``flown`` 0 or 1 per site (the PID and every other block continuous: the paper's
    delay model covers the PID's sampling).  ``blocks``: (kind, parameters) pairs;
    ``word``: see :func:`flown_section`; ``both``: (that, the continuous K(s)).
    ``memo``: a dict that keeps each block's section coefficients (functions of its
    parameters only) across calls with the same parameter objects, so a symbolic graph
    that evaluates K at many grids holds them once (the robust NLP's 32 calls built
    them 32 times: 3.7 s of its 13.7 s build)."""
    rest: Any = 1.0
    f_c: Any = 1.0
    f_z: Any = 1.0
    for kind, v in blocks:
        k_s = block_kind(kind).formula(s, **v)
        if kind in FLOWN_KINDS:
            f_c = k_s * f_c
            f_z = _coefficients(kind, v, t_s, ops, word, memo).at(w) * f_z
        else:
            rest = k_s * rest
    out = rest * (f_c + (f_z - f_c) * flown)
    return (out, rest * f_c) if both else out


def _coefficients(kind: str, v: dict, t_s: float, ops: Ops, word: str | None,
                  memo: dict | None) -> MatchedSection:
    """:func:`section_coefficients`, from ``memo`` when the same parameter objects had them."""
    if memo is None:
        return section_coefficients(kind, v, t_s, ops, word)
    key = (kind, tuple((k, id(x)) for k, x in v.items()), t_s, word)
    if key not in memo:
        memo[key] = (section_coefficients(kind, v, t_s, ops, word), v)  # v keeps its ids
    return memo[key][0]


def controller_flown_response(controller, f_hz: np.ndarray, t_s: float,
                              flown: np.ndarray | float = 1.0, word: str | None = None
                              ) -> np.ndarray:
    """:func:`controller_flown` of a numeric :class:`~hsttune.model.blocks.Controller`."""
    f = np.asarray(f_hz, dtype=float)
    blocks = [(b.kind, dict(b.values)) for b in controller.blocks]
    return controller_flown(blocks, 2j * np.pi * f, unit_delay(f, t_s), flown, t_s,
                            word=word)

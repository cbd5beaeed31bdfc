"""Uncertainty sets of the modal plant: the nominal model is one member, not the truth.

The paper names the uncertainty itself: the loop-gain variation delta of the
inertia (Sec. IV, ``B2 = [0; 1 + delta]``) and the 14 Hz bending modes, known
only roughly (treated as unmodeled dynamics there).  A :class:`UncertaintySet`
states ranges for

* ``delta``: the loop gain ``1 + delta`` (both the u and the d path, as an
  inertia change does; :attr:`hsttune.model.plant.Plant.loop_gain`);
* the flexible-mode frequencies, as relative errors: ``"together"`` (one
  factor for every mode), ``"groups"`` (one factor per named group, e.g. the
  10-16 Hz telescope modes and the appendage modes) or ``"independent"`` (one
  factor per mode);
* the modal damping ratio (one range, each mode independently);
* the modal gains, as relative errors (each mode independently);

or, for plants that are not modal, a plain list of plant variants.

A member of the set is a point ``u`` of named coordinates (:class:`Member`);
:meth:`UncertaintySet.plant` builds its :class:`~hsttune.model.plant.Plant`.
Corners are the extreme points of the coordinates that move frequencies and
the loop gain (2^k of them, capped), the seeded Monte-Carlo sample draws each
coordinate uniformly in its range.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field, replace

import numpy as np

from hsttune.model.plant import Plant

MAX_CORNERS = 64


@dataclass(frozen=True)
class Coordinate:
    """One uncertain parameter: its name, range and the modes it acts on."""

    name: str  # e.g. "delta", "f_scale[telescope]", "f_scale[6]", "zeta[3]", "gain[4]"
    kind: str  # "delta", "f_scale", "zeta", "gain"
    lower: float
    upper: float
    modes: tuple[int, ...] = ()  # indices into the plant's modes (empty for delta)
    nominal: float = 0.0


@dataclass(frozen=True)
class Member:
    """One model of the set: a value per coordinate (by name), and where it came from."""

    values: dict[str, float]
    label: str = ""

    def key(self) -> tuple:
        return tuple(sorted((k, round(v, 12)) for k, v in self.values.items()))


@dataclass(frozen=True)
class UncertaintySet:
    """Ranges around a nominal modal plant (see the module docstring)."""

    nominal_plant: Plant
    coordinates: tuple[Coordinate, ...] = ()
    variants: tuple[Plant, ...] = ()  # explicit plants (non-modal or measured)
    variant_labels: tuple[str, ...] = ()
    groups: dict[str, tuple[int, ...]] = field(default_factory=dict)

    @property
    def empty(self) -> bool:
        return not self.coordinates and not self.variants

    @property
    def single(self) -> bool:
        """The set is one model, the nominal one (every range of zero width)."""
        return not self.variants and all(c.lower == c.upper == c.nominal
                                         for c in self.coordinates)

    def nominal(self) -> Member:
        return Member({c.name: c.nominal for c in self.coordinates}, "nominal")

    def contains(self, m: Member, tol: float = 1e-12) -> bool:
        """True when every coordinate of ``m`` lies in its range."""
        for c in self.coordinates:
            v = m.values.get(c.name, c.nominal)
            if not (c.lower - tol <= v <= c.upper + tol):
                return False
        return set(m.values) <= {c.name for c in self.coordinates}

    def plant(self, m: Member) -> Plant:
        """The plant of member ``m``."""
        p = self.nominal_plant
        f = np.array(p.f_modes_hz, dtype=float)
        zeta = np.array(p.zeta_modes, dtype=float)
        gain = np.array(p.gains, dtype=float)
        loop_gain = 1.0
        for c in self.coordinates:
            v = m.values.get(c.name, c.nominal)
            idx = list(c.modes)
            if c.kind == "delta":
                loop_gain = 1.0 + v
            elif c.kind == "f_scale":
                f[idx] = f[idx] * (1.0 + v)
            elif c.kind == "zeta":
                zeta[idx] = v
            elif c.kind == "gain":
                gain[idx] = gain[idx] * (1.0 + v)
        return replace(p, f_modes_hz=tuple(float(x) for x in f),
                       gains=tuple(float(x) for x in gain),
                       zeta=tuple(float(x) for x in zeta), loop_gain=float(loop_gain))

    def mode_scale(self, m: Member) -> np.ndarray:
        """Per-mode frequency factor of member ``m`` (1 = nominal)."""
        s = np.ones(len(self.nominal_plant.f_modes_hz))
        for c in self.coordinates:
            if c.kind == "f_scale":
                s[list(c.modes)] *= 1.0 + m.values.get(c.name, c.nominal)
        return s

    def corners(self) -> list[Member]:
        """Extreme points of the delta and frequency coordinates (the others nominal).

        At most :data:`MAX_CORNERS`: beyond that the frequency coordinates move
        together in the corners (all up, all down) and delta at both ends.
        """
        cs = [c for c in self.coordinates if c.kind in ("delta", "f_scale")]
        if not cs:
            return []
        base = self.nominal().values
        if 2 ** len(cs) <= MAX_CORNERS:
            combos = itertools.product(*[(c.lower, c.upper) for c in cs])
            return [Member({**base, **{c.name: v for c, v in zip(cs, vs)}}, "corner")
                    for vs in combos]
        out = []
        fs = [c for c in cs if c.kind == "f_scale"]
        ds = [c for c in cs if c.kind == "delta"]
        for side_f in ("lower", "upper"):
            for side_d in ("lower", "upper"):
                v = dict(base)
                v.update({c.name: getattr(c, side_f) for c in fs})
                v.update({c.name: getattr(c, side_d) for c in ds})
                out.append(Member(v, "corner"))
        return out

    def sample(self, n: int, seed: int) -> list[Member]:
        """``n`` members drawn uniformly in every coordinate's range (seeded)."""
        rng = np.random.default_rng(seed)
        out = []
        for _ in range(n):
            out.append(Member({c.name: float(rng.uniform(c.lower, c.upper))
                               for c in self.coordinates}, "sample"))
        return out

    def clip(self, m: Member) -> Member:
        """``m`` with every coordinate clipped into its range."""
        return Member({c.name: float(np.clip(m.values.get(c.name, c.nominal), c.lower,
                                             c.upper)) for c in self.coordinates}, m.label)

    def scaled(self, fraction: float) -> "UncertaintySet":
        """The set with every range shrunk to ``fraction`` of itself about the nominal."""
        cs = tuple(replace(c, lower=c.nominal + fraction * (c.lower - c.nominal),
                           upper=c.nominal + fraction * (c.upper - c.nominal))
                   for c in self.coordinates)
        return replace(self, coordinates=cs)

    def rescale(self, m: Member, factor: float) -> Member:
        """``m`` with its offsets from the nominal multiplied by ``factor``, then clipped."""
        v = {c.name: c.nominal + factor * (m.values.get(c.name, c.nominal) - c.nominal)
             for c in self.coordinates}
        return self.clip(Member(v, m.label))

    @property
    def independent_modes(self) -> bool:
        """Every mode frequency has a coordinate of its own (modes may coalesce)."""
        own = [c.modes for c in self.coordinates if c.kind == "f_scale"]
        return bool(own) and all(len(m) == 1 for m in own)

    def envelope(self, f_hz: np.ndarray) -> np.ndarray:
        """An upper bound of ``|Gn(j 2 pi f)|`` over every member of the set.

        The triangle inequality term by term: ``(1 + delta_max) (1/w^2 + sum_i
        |K_i| (1 + g_max) / min |w_i^2 - w^2 + 2 j zeta w_i w|)``, each mode's
        minimum over its own frequency range and damping range (at the lowest
        damping, ``w_i = w sqrt(1 - 2 zeta^2)`` clipped into the range: the
        exact minimizer).  Modes that can coalesce are bounded together, as
        their peaks add; the bound is within ~1 dB of the coalesced members
        themselves (``hsttune.judge.robust.peak_members``) on the HST set.
        """
        p0 = self.nominal_plant
        f0 = np.asarray(p0.f_modes_hz, dtype=float)
        lo, hi = f0.copy(), f0.copy()
        zlo = np.asarray(p0.zeta_modes, dtype=float).copy()
        gmax, lg = np.ones(len(f0)), 1.0
        for c in self.coordinates:
            i = list(c.modes)
            if c.kind == "f_scale":
                lo[i], hi[i] = f0[i] * (1 + c.lower), f0[i] * (1 + c.upper)
            elif c.kind == "zeta":
                zlo[i] = c.lower
            elif c.kind == "gain":
                gmax[i] = 1 + max(c.upper, -c.lower)
            elif c.kind == "delta":
                lg = 1 + c.upper
        f = np.asarray(f_hz, dtype=float)[:, None]
        w, wi = 2 * np.pi * f, 2 * np.pi * np.clip(f * np.sqrt(1 - 2 * zlo**2), lo, hi)
        terms = np.abs(p0.gains) * gmax / np.abs(wi**2 - w**2 + 2j * zlo * wi * w)
        return lg * (1 / w[:, 0] ** 2 + terms.sum(axis=1))

    def band_reach(self, band_hz: tuple[float, float]) -> tuple[float, float]:
        """Every band :func:`follow_band` can give ``band_hz`` over the set, as one band."""
        lo, hi = band_hz
        for c in self.coordinates:
            if c.kind == "f_scale" and any(lo <= self.nominal_plant.f_modes_hz[i] <= hi
                                           for i in c.modes):
                lo, hi = min(lo, band_hz[0] * (1 + c.lower)), max(hi, band_hz[1] * (1 + c.upper))
        return float(lo), float(hi)

    def describe(self) -> list[str]:
        """One line per coordinate, for reports."""
        out = []
        for c in self.coordinates:
            unit = {"delta": "", "f_scale": " (relative frequency error)", "zeta": " (damping)",
                    "gain": " (relative modal-gain error)"}[c.kind]
            modes = (f" modes {', '.join(str(i + 1) for i in c.modes)}"
                     if c.modes and c.kind != "delta" else "")
            out.append(f"{c.name}: [{c.lower:+.4g}, {c.upper:+.4g}]{unit}{modes}")
        for lab in self.variant_labels:
            out.append(f"variant: {lab}")
        return out


def telescope_modes(plant: Plant, band_hz: tuple[float, float] = (10.0, 16.0)) -> tuple[int, ...]:
    """Indices of the modes inside ``band_hz`` (the 10-16 Hz telescope modes of Table 1)."""
    return tuple(i for i, f in enumerate(plant.f_modes_hz) if band_hz[0] <= f <= band_hz[1])


def follow_band(band_hz: tuple[float, float], nominal: Plant, member_plant: Plant
                ) -> tuple[float, float]:
    """A band that belongs to the modes follows them.

    The rule: the band is widened so that every mode nominally inside it is
    still inside at its shifted frequency, by the same relative margin it had
    to the nearer band edge; it never shrinks.  So the 10-16 Hz roll-off band
    keeps covering the telescope modes wherever they are.
    """
    lo, hi = band_hz
    new_lo, new_hi = lo, hi
    for f0, f1 in zip(nominal.f_modes_hz, member_plant.f_modes_hz):
        if lo <= f0 <= hi:
            new_lo = min(new_lo, f1 * lo / f0)
            new_hi = max(new_hi, f1 * hi / f0)
    return float(new_lo), float(new_hi)

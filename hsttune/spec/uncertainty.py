"""The ``[uncertainty]`` section of a spec: ranges over which the hard requirements hold.

::

    [uncertainty]
    delta = [-0.3, 0.3]                  # loop gain 1 + delta (inertia, Sec. IV)
    mode_frequency = [-0.10, 0.10]       # relative error of the flexible-mode frequencies
    mode_frequency_grouping = "independent"   # "together", "groups" or "independent"
    groups = { telescope = [4, 5, 6, 7, 8, 9], appendage = [1, 2, 3] }   # Table 1 numbers
    zeta = [0.0025, 0.01]                # modal damping ratio, each mode
    modal_gain = [-0.3, 0.3]             # relative error of each modal gain K_i
    scale = 1.0                          # every range times this (0..2; default 1)
    [uncertainty.search]                 # the tuner's worst-case search
    samples = 200                        # seeded Monte-Carlo models per round (>= 1)
    seed = 1
    max_scenarios = 6                    # scenario slots in the NLP (built once)
    local = true                         # local search from the worst sample
    stages = [0.25, 0.5, 0.75, 1.0]      # homotopy in the set's size (default [1.0])
    backoff_db = 0.5                     # room on the scenario models (default 0.5 dB)
    envelope = true                      # roll-off also as a bound over the set (default)
    [uncertainty.check]                  # the judge's own sample, another seed
    samples = 500
    seed = 20261215

Every hard requirement holds over the whole set unless it says
``robust = false`` (for example the bandwidth: the crossover of the nominal
model).  A roll-off band follows the modes
(:func:`hsttune.model.uncertainty.follow_band`).
"""

from __future__ import annotations

from dataclasses import dataclass

from hsttune.model.plant import Plant
from hsttune.model.uncertainty import Coordinate, UncertaintySet
from hsttune.spec.reader import Reader

GROUPINGS = ("together", "groups", "independent")


@dataclass(frozen=True)
class SearchSpec:
    samples: int = 200
    seed: int = 1
    max_scenarios: int = 6
    local: bool = True
    # homotopy in the size of the set: start 0 solved for these fractions of every
    # range in turn, each stage a problem of its own started from the last stage's
    # design (the last must be 1: the set as stated)
    stages: tuple[float, ...] = (1.0,)
    # room on the scenario models (dB; for the margins, dB of gain margin): the set
    # between scenarios is not in the NLP
    backoff_db: float = 0.5
    # with every mode frequency free: each robust roll-off also as one nominal bound over
    # the set's envelope of |Gn| (modes that coalesce; hsttune.spec.requirements.RolloffEnvelope)
    envelope: bool = True


@dataclass(frozen=True)
class CheckSpec:
    samples: int = 500
    seed: int = 20261215


@dataclass(frozen=True)
class UncertaintySpec:
    """The declared ranges (relative errors, damping ratios), not yet a set of plants."""

    delta: tuple[float, float] | None = None
    mode_frequency: tuple[float, float] | None = None
    grouping: str = "independent"
    groups: tuple[tuple[str, tuple[int, ...]], ...] = ()  # (name, 0-based mode indices)
    zeta: tuple[float, float] | None = None
    modal_gain: tuple[float, float] | None = None
    search: SearchSpec = SearchSpec()
    check: CheckSpec = CheckSpec()
    # every range shrunk (or grown) to this fraction of itself about the nominal model
    # (0: the nominal model alone); what an uncertainty-size sweep moves
    scale: float = 1.0

    def build(self, plant: Plant) -> UncertaintySet:
        """The uncertainty set around ``plant``."""
        n = len(plant.f_modes_hz)
        cs: list[Coordinate] = []
        if self.delta:
            cs.append(Coordinate("delta", "delta", *self.delta))
        if self.mode_frequency:
            lo, hi = self.mode_frequency
            if self.grouping == "together":
                cs.append(Coordinate("f_scale[all]", "f_scale", lo, hi, tuple(range(n))))
            elif self.grouping == "groups":
                cs += [Coordinate(f"f_scale[{g}]", "f_scale", lo, hi, idx)
                       for g, idx in self.groups]
            else:
                cs += [Coordinate(f"f_scale[{i + 1}]", "f_scale", lo, hi, (i,)) for i in range(n)]
        if self.zeta:
            z0 = plant.zeta_modes
            cs += [Coordinate(f"zeta[{i + 1}]", "zeta", *self.zeta, (i,), z0[i])
                   for i in range(n)]
        if self.modal_gain:
            cs += [Coordinate(f"gain[{i + 1}]", "gain", *self.modal_gain, (i,)) for i in range(n)]
        uset = UncertaintySet(plant, tuple(cs), groups=dict(self.groups))
        return uset if self.scale == 1.0 else uset.scaled(self.scale)


def _range(r: Reader, d: dict, key: str, where: str, lo: float, hi: float
           ) -> tuple[float, float] | None:
    if key not in d:
        return None
    a, b = r.numlist(d, key, where, n=2, positive=False)
    if not lo <= a <= b <= hi:
        raise r.fail(where + key, f"[{a:g}, {b:g}] is not an ordered range within "
                                  f"[{lo:g}, {hi:g}] (expected [low, high])")
    return a, b


def _stages(r: Reader, s: dict, where: str) -> tuple[float, ...]:
    if "stages" not in s:
        return (1.0,)
    st = r.numlist(s, "stages", where)
    if any(b <= a for a, b in zip(st, st[1:])) or st[-1] != 1.0 or st[0] <= 0:
        raise r.fail(where + "stages", f"is {list(st)!r} (expected increasing fractions in "
                                       "(0, 1], ending with 1)")
    return st


def parse_uncertainty(r: Reader, d: dict, n_modes: int) -> UncertaintySpec | None:
    """Validate the ``[uncertainty]`` table (None when the spec has none)."""
    if not d:
        return None
    w = "uncertainty."
    r.check_keys(d, {"delta", "mode_frequency", "mode_frequency_grouping", "groups", "zeta",
                     "modal_gain", "search", "check", "scale"}, w)
    delta = _range(r, d, "delta", w, -0.9, 5.0)
    freq = _range(r, d, "mode_frequency", w, -0.5, 0.5)
    zeta = _range(r, d, "zeta", w, 1e-5, 0.9)
    gain = _range(r, d, "modal_gain", w, -0.95, 5.0)
    grouping = r.string(d, "mode_frequency_grouping", w, "independent", GROUPINGS)
    groups: list[tuple[str, tuple[int, ...]]] = []
    gt = r.table(d, "groups", w)
    if grouping == "groups" and not gt:
        raise r.fail(w + "groups", "missing (expected { name = [mode numbers], ... } with "
                                   "mode_frequency_grouping = \"groups\")")
    for name, modes in gt.items():
        nums = r.numlist(gt, name, w + "groups.")
        if any(int(m) != m or not 1 <= m <= n_modes for m in nums):
            raise r.fail(f"{w}groups.{name}", f"is {list(nums)!r} (expected mode numbers "
                                              f"1..{n_modes} of Table 1)")
        groups.append((name, tuple(int(m) - 1 for m in nums)))
    s = r.table(d, "search", w)
    r.check_keys(s, set(SearchSpec.__dataclass_fields__), w + "search.")
    s0 = SearchSpec()
    search = SearchSpec(r.num(s, "samples", w + "search.", s0.samples, integer=True, lo=1,
                              hi=100000),
                        r.num(s, "seed", w + "search.", s0.seed, integer=True, lo=0),
                        r.num(s, "max_scenarios", w + "search.", s0.max_scenarios, integer=True,
                              lo=1, hi=32),
                        r.boolean(s, "local", w + "search.", s0.local),
                        _stages(r, s, w + "search."),
                        r.num(s, "backoff_db", w + "search.", s0.backoff_db, lo=0.0, hi=20.0),
                        r.boolean(s, "envelope", w + "search.", s0.envelope))
    c = r.table(d, "check", w)
    r.check_keys(c, set(CheckSpec.__dataclass_fields__), w + "check.")
    c0 = CheckSpec()
    check = CheckSpec(r.num(c, "samples", w + "check.", c0.samples, integer=True, lo=1,
                            hi=100000),
                      r.num(c, "seed", w + "check.", c0.seed, integer=True, lo=0))
    if check.seed == search.seed:
        raise r.fail(w + "check.seed", f"is the search's seed {search.seed} (expected another "
                                       "seed: the judge samples the set on its own)")
    if not any((delta, freq, zeta, gain)):
        raise r.fail("uncertainty", "declares no range (expected delta, mode_frequency, zeta "
                                    "or modal_gain)")
    scale = r.num(d, "scale", w, 1.0, lo=0.0, hi=2.0)
    return UncertaintySpec(delta, freq, grouping, tuple(groups), zeta, gain, search, check, scale)

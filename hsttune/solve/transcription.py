"""Transcription: a spec on a frequency grid -> one CasADi NLP.

The decision vector is built from the spec's parameter records by name:
free parameters in their scale (``log`` or ``linear``), then the objective's
epigraph variable ``t`` (dB), then one elastic slack per soft requirement.
The loop is evaluated vectorized over the whole grid: ``s`` is a
:class:`~hsttune.model.cplx.Cplx` of ``DM`` columns, the plant and delay are
numeric constants, and each block's formula is the very one the analysis
evaluates on numpy arrays.  Every requirement's refinement slots share one more
column, on which K(s) is built once; so do a robust tune's scenario slots
(:class:`~hsttune.solve.scenariorows.ScenarioRows`, the rows on models of the set).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from hsttune.model.blocks import block_kind
from hsttune.model.cplx import Cplx
from hsttune.model.flownfilter import controller_flown, unit_delay
from hsttune.model.ops import Ops
from hsttune.model.loop import Context
from hsttune.model.plant import delay_model
from hsttune.solve.layout import Thresholds, XLayout, x_bounds
from hsttune.solve.scenariomodel import foldable, nlp_grid_hz  # noqa: F401 (nlp_grid_hz: also here)
from hsttune.solve.scenariorows import ScenarioRows
from hsttune.spec.requirements import Sites, sensitivity_integral
from hsttune.spec.specfile import Spec


# the CasADi back-end of every formula (hsttune.model.ops)
CASADI = Ops("casadi", ca.exp, ca.log, ca.log10, ca.sqrt, ca.cos, ca.sin, ca.sum1,
             lambda w, x: ca.dot(ca.DM(w), x))


def _as_dm(z: np.ndarray) -> Cplx:
    return Cplx(ca.DM(np.real(z)), ca.DM(np.imag(z)), CASADI)


# Bode-integral guard tolerance: admits closed-loop poles with sum Re q below
# about GUARD_TOL/pi = 0.01 1/s, so gross instability is excluded in the NLP;
# the validation's pole check is what decides.
GUARD_TOL = 0.03


# The expression graph: MX keeps the vectorized operations as whole-vector
# nodes (3x faster to build and to differentiate than SX's scalar graph for
# this NLP; measured in results/bench.md, section 6).
SYM = ca.MX

# Refinement slots per requirement: extra sites whose frequency and constants
# are NLP parameters, so refining the grid does not rebuild the NLP.
SLOTS = 8
SLOT_OFF = 1e4  # added to an inactive slot's row: never binding

# Scenario models (robust tuning): sites of a scenario's full grid, and of each
# band requirement's own block; requirement kinds judged on the full grid.
SCENARIO_SUB = 160
SCENARIO_HEADROOM = 24
# A scenario's coarser grid makes its Bode-integral estimate drift by up to ~0.3
# as the design moves within one solve (its bias is exact only at the solve's
# start): a tight guard there makes the NLP spuriously infeasible (measured on
# the first specs/robust.toml).  Loose, it still excludes gross instability; the judge's
# poles decide.
SCENARIO_GUARD_TOL = 1.0
FULL_GRID_KINDS = frozenset({"margins", "sensitivity"})
# Elastic mode for the scenario rows: each requirement's rows on the scenario models
# (and their stability guards) share one elastic variable >= 0, priced in the cost at
# this many objective units (dB) per unit of shortfall.  The NLP is then feasible
# from any start, so Ipopt does not enter its restoration phase, which with ~13,000
# scenario rows took minutes per solve (measured); a met set has elastics 0 (an exact
# penalty: the weight is above the rows' multipliers), and the judge decides anyway.
ELASTIC_WEIGHT = 100.0


@dataclass
class Transcription(ScenarioRows):
    """The NLP of one spec on one grid, ready for ``casadi.nlpsol``.

    Parameters ``p``: the stability guard's quadrature bias, one relaxation
    per row group (each NLP requirement, then the guard: added to its slack,
    0 = the requirement as stated; the continuation of :mod:`hsttune.solve.tuner`
    tightens them to 0), the requirements' thresholds (:class:`Thresholds`),
    then for each NLP requirement ``SLOTS`` refinement
    slots (frequency, plant-and-delay response, active flag, the
    requirement's constants).
    """

    spec: Spec
    f_hz: np.ndarray
    slots: int = SLOTS
    # scenario-model slots (robust tuning): 0 without an [uncertainty] section
    n_scenarios: int = 0
    x: ca.MX = field(init=False)
    p: ca.MX = field(init=False)
    g: ca.MX = field(init=False)
    f: ca.MX = field(init=False)
    lbx: np.ndarray = field(init=False)
    ubx: np.ndarray = field(init=False)
    g_names: list[str] = field(init=False)  # one per row of g: requirement name
    g_f_hz: np.ndarray = field(init=False)  # frequency of each row (nan for slots)
    g_slot: np.ndarray = field(init=False)  # True for refinement-slot rows

    def __post_init__(self) -> None:
        spec = self.spec
        free = spec.free
        soft = [r for r in spec.requirements if r.in_nlp and not r.hard]
        self.nlp_reqs = [r for r in spec.requirements if r.in_nlp]
        elastic = (tuple(dict.fromkeys(r.name for r in self.robust_reqs if r.hard))
                   + ("stability-guard",) if self.n_scenarios else ())
        self.layout = XLayout.of(len(free), [r.name for r in soft], elastic)
        self.x = SYM.sym("x", self.layout.size)
        values = self.values_sym()
        self.ctx = Context(spec.plant, spec.delay, spec.scenario)
        relax = SYM.sym("relax", len(self.nlp_reqs) + 1)
        self.thresholds = Thresholds.of(self.nlp_reqs, SYM)
        pars: list[ca.MX] = [SYM.sym("bias"), relax, self.thresholds.sym]
        self._layout: dict[str, dict[str, slice]] = {}
        # the refinement slots' parameters, in p's order: frequency, plant-and-delay
        # response, on-flag, the requirement's constants
        blocks: dict[str, tuple] = {}
        for r in self.nlp_reqs:
            if not r.pointwise:
                continue
            lay, n0 = {}, sum(int(q.numel()) for q in pars)
            fs, gre, gim, act = (SYM.sym(f"{r.name}_{k}", self.slots)
                                  for k in ("f", "re", "im", "on"))
            consts = {}
            for cname in r.constants(self.f_hz[:1], self.ctx):
                consts[cname] = SYM.sym(f"{r.name}_{cname}", self.slots)
            block = [fs, gre, gim, act, *consts.values()]
            for i, nm in enumerate(["f", "re", "im", "on", *consts]):
                lay[nm] = slice(n0 + i * self.slots, n0 + (i + 1) * self.slots)
            pars += block
            self._layout[r.name] = lay
            blocks[r.name] = (fs, gre, gim, act, consts)
        s = Cplx(ca.DM.zeros(len(self.f_hz)), ca.DM(2 * np.pi * self.f_hz), CASADI)
        L = self._controller_sym(s, values) * _as_dm(self._gd(self.f_hz))
        # K(s) at every requirement's slots at once, one column: its nodes once, not once
        # per slot block (the classical NLP's build 0.17 -> 0.05 s, an SQP iteration
        # ~30 % cheaper; the same values bit for bit: Re s stays a constant zero, which
        # CasADi folds as it did per block)
        m = self.slots * len(blocks)
        k_all = self._controller_sym(Cplx(SYM.zeros(m), 2 * np.pi * ca.vertcat(
            *(b[0] for b in blocks.values())), CASADI), values) if blocks else None
        k_slot = {name: Cplx(k_all.re[j * self.slots:(j + 1) * self.slots],
                             k_all.im[j * self.slots:(j + 1) * self.slots], CASADI)
                  for j, name in enumerate(blocks)}
        rows, names, freqs, slot = [], [], [], []
        t = self.x[self.layout.t]
        for k, r in enumerate(self.nlp_reqs):
            rs = self.thresholds.reqs[k]  # r with its thresholds parameters of the NLP
            idx = np.nonzero(r.site_mask(self.f_hz))[0]
            sl = rs.slack(self._sites(L, idx, r.constants(self.f_hz[idx], self.ctx))) - r.backoff \
                + relax[k]
            if not r.pointwise:  # one quadrature row, no refinement slots
                if not r.hard:
                    sl = sl + self.x[self.layout.soft[r.name]]
                rows.append(sl)
                names.append(r.name)
                slot.append(False)
                freqs.append(np.array([np.nan]))
                continue
            fs, gre, gim, act, consts = blocks[r.name]  # its refinement slots
            ls = k_slot[r.name] * Cplx(gre, gim, CASADI)
            sl_slot = rs.slack(Sites(np.arange(self.slots), ls, consts)) - r.backoff \
                + SLOT_OFF * (1 - act) + relax[k]
            for part, nrow, is_slot in ((sl, len(idx), False), (sl_slot, self.slots, True)):
                if not r.hard:
                    part = part + self.x[self.layout.soft[r.name]]
                rows.append(part)
                names += [r.name] * nrow
                slot += [is_slot] * nrow
            freqs += [self.f_hz[idx], np.full(self.slots, np.nan)]
        scen_rows = []
        if self.n_scenarios:  # the scenario rows' own relaxations (solve.tuner: not the
            # nominal flown correction once the scenario rows are the flown loop's)
            n0 = sum(int(q.numel()) for q in pars)
            srelax = SYM.sym("scenario_relax", len(self.nlp_reqs) + 1)
            pars.append(srelax)
            self._srelax = slice(n0, n0 + len(self.nlp_reqs) + 1)
            scen_rows = self._scenario_blocks(values, srelax, pars)
        self.p = ca.vertcat(*pars)
        obj = spec.objective
        cost = SYM(0)
        if obj.kind != "none":
            idx = np.arange(len(self.f_hz))
            rows.append(obj.epigraph(self._sites(L, idx, obj.constants(self.f_hz)), t))
            names += ["objective"] * len(idx)
            slot += [False] * len(idx)
            freqs.append(self.f_hz)
            cost = t
        for r in soft:
            cost = cost + r.weight * self.x[self.layout.soft[r.name]]
        for i in self.layout.elastic.values():
            cost = cost + ELASTIC_WEIGHT * self.x[i]
        # stability guard: Bode's integral (0 iff stable) may not fall below
        # -GUARD_TOL once corrected by the quadrature bias of this grid
        rows.append(sensitivity_integral(L, 2 * np.pi * self.f_hz, self.n_low) - self.p[0]
                    + GUARD_TOL + relax[-1])
        names.append("stability-guard")
        slot.append(False)
        freqs.append(np.array([np.nan]))
        scen = [len(names)]  # scenario rows: from here to the end
        for name, part, nrow in scen_rows:  # scenario models: after every nominal row
            if name == "objective":
                part = part(t)
            elif name in self.layout.soft:
                part = part + self.x[self.layout.soft[name]]
            if name in self.layout.elastic:
                part = part + self.x[self.layout.elastic[name]]
            rows.append(part)
            names += [name] * nrow
            slot += [True] * nrow
            freqs.append(np.full(nrow, np.nan))
            scen.append(len(names))
        self.g = ca.vertcat(*rows)
        self.f = cost
        self.g_names = names
        self.g_f_hz = np.concatenate(freqs)
        self.g_slot = np.array(slot)
        self.g_scenario = np.arange(len(names)) >= scen[0]
        self.lbx, self.ubx = x_bounds(spec, self.layout.n_slack)
        # the masks of rows_of, made here once (a forked start's copy of the cached NLP
        # finds them made)
        arr = np.array(names)
        self._rows_of = {name: arr == name for name in dict.fromkeys(names)}
        for m in self._rows_of.values():
            m.setflags(write=False)

    def rows_of(self, name: str) -> np.ndarray:
        """The rows of ``g`` of requirement (or group) ``name``, as a mask (read-only, made
        once per name: comparing the 2,112 row names took 0.25 ms per start point)."""
        if name not in self._rows_of:  # no row of that name
            self._rows_of[name] = np.zeros(len(self.g_names), dtype=bool)
            self._rows_of[name].setflags(write=False)
        return self._rows_of[name]

    def _gd(self, f_hz: np.ndarray) -> np.ndarray:
        """Plant times delay model, numeric, at frequencies in Hz."""
        sn = 2j * np.pi * np.asarray(f_hz, dtype=float)
        return self.ctx.plant.response_normalized(sn) * delay_model(self.spec.delay).response(sn)

    @property
    def relax_names(self) -> list[str]:
        """The row groups a relaxation applies to, in ``p`` order."""
        return [r.name for r in self.nlp_reqs] + ["stability-guard"]

    def param_values(self, bias: float, extra_hz: dict[str, list[float]] | None = None,
                     relax: dict[str, float] | None = None,
                     scenario_relax: dict[str, float] | None = None) -> np.ndarray:
        """Numeric ``p``: the guard bias, the relaxations by row group name
        (default 0; the scenario rows' ``scenario_relax``, by default ``relax``), and
        the refinement slots filled with
        ``extra_hz[requirement]`` (at most ``slots`` each; the rest inactive)."""
        p = np.zeros(int(self.p.numel()))
        p[0] = bias
        names = self.relax_names
        for name, v in (relax or {}).items():
            p[1 + names.index(name)] = v
        if self.n_scenarios:
            for name, v in ((relax if scenario_relax is None else scenario_relax) or {}).items():
                p[self._srelax.start + names.index(name)] = v
        n0 = 1 + len(names)  # the thresholds: the spec's own (a cached NLP's are symbols)
        p[n0:n0 + len(self.thresholds.fields)] = self.thresholds.values(self.nlp_reqs)
        for r in self.nlp_reqs:
            if r.name not in self._layout:
                continue
            lay = self._layout[r.name]
            fx = list((extra_hz or {}).get(r.name, []))[-self.slots:]
            sites = np.nonzero(r.site_mask(self.f_hz))[0]
            dummy = self.f_hz[sites[0]] if len(sites) else self.f_hz[0]
            f = np.array(fx + [dummy] * (self.slots - len(fx)), dtype=float)
            gd = self._gd(f)
            p[lay["f"]], p[lay["re"]], p[lay["im"]] = f, gd.real, gd.imag
            p[lay["on"]] = [1.0] * len(fx) + [0.0] * (self.slots - len(fx))
            for cname, v in r.constants(f, self.ctx).items():
                p[lay[cname]] = v
        return p

    @staticmethod
    def _sites(L: Cplx, idx: np.ndarray, const: dict) -> Sites:
        ii = [int(i) for i in idx]
        return Sites(np.asarray(idx), Cplx(L.re[ii], L.im[ii], L.ops), const)

    @property
    def n_low(self) -> int:
        """Integrators in the loop: the plant's (the HST's two) plus the controller's poles at 0."""
        _, p, _ = self.spec.controller().zpk()
        return self.spec.plant.integrators + int(np.sum(np.abs(p) < 1e-12))

    def values_sym(self) -> dict[str, object]:
        """Parameter values by name, symbolic for free ones (``exp`` of log-scaled)."""
        vals: dict[str, object] = {}
        i = 0
        for p in self.spec.params:
            if p.free:
                vals[p.name] = ca.exp(self.x[i]) if p.scale == "log" else self.x[i]
                i += 1
            else:
                vals[p.name] = p.init
        return vals

    def _controller_sym(self, s: Cplx, values: dict[str, object], flown=None,
                        f_hz=None, both: bool = False):
        """K(s) symbolic; with ``flown`` (a 0/1 column per site, and the sites' ``f_hz``)
        the filter blocks are blended to their matched 40 Hz sections where it is 1
        (:func:`hsttune.model.flownfilter.controller_flown`); ``both``: that and the
        continuous K(s)."""
        blocks = [(b.kind, {p.name.split(".", 1)[1]: values[p.name] for p in b.params})
                  for b in self.spec.blocks]
        if flown is None or not foldable(self.spec):  # no flown formula: mask always 0
            out: object = 1.0
            for kind, kw in blocks:
                out = block_kind(kind).formula(s, **kw) * out
            return (out, out) if both else out  # type: ignore[return-value]
        impl = self.spec.implementation
        t = impl.sample_s
        memo = self.__dict__.setdefault("_flown_memo", {})  # coefficients: once per graph
        return controller_flown(blocks, s, unit_delay(f_hz, t, CASADI), flown, t, CASADI,
                                word=impl.word, both=both, memo=memo)

    # ---- conversions between the flat vector and named values ----
    def encode(self, values: dict[str, float]) -> np.ndarray:
        """Free parameters by name -> their scaled entries of x."""
        return np.array([np.log(values[p.name]) if p.scale == "log" else values[p.name]
                         for p in self.spec.free])

    def decode(self, x: np.ndarray) -> dict[str, float]:
        vals = {p.name: p.init for p in self.spec.params}
        for i, p in enumerate(self.spec.free):
            v = float(np.exp(x[i]) if p.scale == "log" else x[i])
            vals[p.name] = min(max(v, p.lower), p.upper)  # Ipopt relaxes bounds by ~1e-8
        return vals

    def constraint_function(self) -> ca.Function:
        """``g(x, p)``: every constraint row."""
        return ca.Function("g", [self.x, self.p], [self.g])

"""The scenario slots of a robust tune's NLP: :class:`ScenarioRows`, the part of
:class:`~hsttune.solve.transcription.Transcription` that imposes the NLP requirements on
``n_scenarios`` models of the uncertainty set whose responses are NLP parameters.

Each slot has a full grid (margin-type requirements, the objective, the stability
guard) and one block of sites per band requirement; growing the scenario set fills
slots, nothing is rebuilt.  The constants and the symbolic back-end are the
transcription module's (:mod:`hsttune.solve.nlpcache` keys the NLP on them there).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from hsttune.model.cplx import Cplx
from hsttune.model.flownfilter import FLOWN_BAND
from hsttune.model.loop import Context
from hsttune.model.plant import delay_model
from hsttune.solve.scenariomodel import band_sites, scenario_grid_hz
from hsttune.spec.requirements import Sites


def _t():
    """:mod:`hsttune.solve.transcription` (which imports this module), read at build time."""
    from hsttune.solve import transcription

    return transcription


class ScenarioRows:
    """The scenario slots' rows and parameters of a :class:`Transcription` (a mixin: it
    reads the transcription's ``spec``, ``nlp_reqs``, ``thresholds``, ``ctx``, ``f_hz``,
    ``n_scenarios`` and ``n_low``, and builds K(s) with its ``_controller_sym``)."""

    @property
    def robust_reqs(self) -> list:
        """The NLP requirements imposed on the scenario models: pointwise and robust."""
        return [r for r in self.nlp_reqs if r.robust and r.pointwise]

    def _scenario_blocks(self, values: dict, relax, pars: list) -> list:
        """Rows of ``n_scenarios`` scenario slots whose models are NLP parameters.

        Slot ``j`` has a full grid (:attr:`scenario_n` sites: frequency, plant-and-delay
        response, on-flag, quadrature weight; guard bias; slot on-flag), on which
        the margin-type requirements, the objective and the stability guard are
        imposed, and per band requirement a block of its own sites.  An empty
        slot (on-flag 0) adds ``SLOT_OFF`` to its rows: never binding.  Growing
        the scenario set fills slots; nothing is rebuilt.

        K(s) is built once, on one column of every slot's sites (its full grid and its
        band blocks), as flown and continuous; each block's rows take their slice.
        """
        T = _t()
        self._scen_layout, self._sub_sizes = [], {}
        n = self.scenario_n
        band = [(k, r) for k, r in enumerate(self.nlp_reqs)
                if r.robust and r.pointwise and r.kind not in T.FULL_GRID_KINDS]
        syms, cols = [], []  # per slot its parameters by name; K's sites (f, flown mask)
        for j in range(self.n_scenarios):  # the parameters, in p's order
            lay: dict = {}
            sym: dict = {}

            def take(name: str, size: int):
                n0 = sum(int(q.numel()) for q in pars)
                sym[name] = T.SYM.sym(f"sc{j}_{name}", size)
                pars.append(sym[name])
                lay[name] = slice(n0, n0 + size)
                return sym[name]

            for k in ("f", "re", "im", "on", "w", "bias", "slot_on", "fm"):
                take(k, 1 if k in ("bias", "slot_on") else n)
            cols.append((sym["f"], sym["fm"]))
            for k, r in enumerate(self.nlp_reqs):
                if not (r.robust and r.pointwise):
                    continue
                consts = r.constants(self.f_hz[:1], self.ctx)
                if r.kind in T.FULL_GRID_KINDS:
                    for c in consts:
                        take(f"{r.name}_{c}", n)
                    take(f"{r.name}_mask", n)
                    continue
                m = self._sub_size(r)
                for k2 in ("f", "re", "im", "on", "fm", *consts):
                    take(f"{r.name}_{k2}", m)
                cols.append((sym[f"{r.name}_f"], sym[f"{r.name}_fm"]))
            if self.spec.objective.kind != "none":
                for c in self.spec.objective.constants(self.f_hz[:1]):
                    take(f"objective_{c}", n)
            syms.append(sym)
            self._scen_layout.append(lay)
        if not syms:
            return []
        f_all = ca.vertcat(*(c[0] for c in cols))
        k_fl, k_c = self._controller_sym(Cplx(T.SYM.zeros(f_all.numel()), 2 * np.pi * f_all,
                                              T.CASADI), values,
                                         ca.vertcat(*(c[1] for c in cols)), f_all, both=True)
        at = [0]

        def k_next(size: int, continuous: bool = False):  # the next column's K, in order
            a, at[0] = at[0], at[0] + size
            return tuple(Cplx(k.re[a:a + size], k.im[a:a + size], T.CASADI)
                         for k in ((k_fl, k_c) if continuous else (k_fl,)))

        out = []
        for sym in syms:
            k_fl_j, k_c_j = k_next(n, continuous=True)
            gsc = Cplx(sym["re"], sym["im"], T.CASADI)
            L, L_c = k_fl_j * gsc, k_c_j * gsc  # the rows' loop; the guard's, continuous
            off = T.SLOT_OFF * (1 - sym["on"] * sym["slot_on"])
            k2s = {r.name: k_next(self._sub_size(r))[0] for _, r in band}
            for k, r in enumerate(self.nlp_reqs):
                if not (r.robust and r.pointwise):
                    continue
                rs = self.thresholds.reqs[k]
                consts = r.constants(self.f_hz[:1], self.ctx)
                if r.kind in T.FULL_GRID_KINDS:
                    sl = rs.slack(Sites(np.arange(n), L, {c: sym[f"{r.name}_{c}"]
                                                          for c in consts})) \
                        - r.backoff - self.scenario_backoff(r) + relax[k] + off \
                        + T.SLOT_OFF * (1 - sym[f"{r.name}_mask"])
                    out.append((r.name, sl, n))
                    continue
                m = self._sub_size(r)
                l2 = k2s[r.name] * Cplx(sym[f"{r.name}_re"], sym[f"{r.name}_im"], T.CASADI)
                sl = rs.slack(Sites(np.arange(m), l2, {c: sym[f"{r.name}_{c}"]
                                                       for c in consts})) \
                    - r.backoff - self.scenario_backoff(r) + relax[k] \
                    + T.SLOT_OFF * (1 - sym[f"{r.name}_on"] * sym["slot_on"])
                out.append((r.name, sl, m))
            if self.spec.objective.kind != "none":
                oc = {c: sym[f"objective_{c}"]
                      for c in self.spec.objective.constants(self.f_hz[:1])}
                sites = Sites(np.arange(n), L, oc)
                obj = self.spec.objective
                out.append(("objective", lambda t, sites=sites, off=off:
                            obj.epigraph(sites, t) + off, n))
            # Bode's integral is 0 for a stable continuous loop; the folded one (flown below
            # FLOWN_BAND, continuous above) has no such invariant (it moved by 6 between
            # stable designs of specs/robust.toml): the guard stays on the continuous loop
            ln_s = -0.5 * T.CASADI.log((1.0 + L_c).abs2())
            guard = ca.dot(sym["w"], ln_s) - sym["bias"] + T.SCENARIO_GUARD_TOL + relax[-1] \
                + T.SLOT_OFF * (1 - sym["slot_on"])
            out.append(("stability-guard", guard, 1))
        return out

    def scenario_backoff(self, r) -> float:
        """The extra back-off of a requirement on the scenario models: the set between
        the scenarios is not sampled, so they are met with room (``[uncertainty.search]
        backoff_db``; the margins oval's unit: that many dB of GM)."""
        db = self.spec.uncertainty.search.backoff_db
        return 2 * db / min(r.up_db, r.low_db) if r.kind == "margins" else db  # binding side

    def _sub_size(self, r) -> int:
        """Sites of a band requirement's scenario block (by name): its count on the
        nominal model's scenario grid plus headroom for a band that follows the modes."""
        T = _t()
        if r.name not in self._sub_sizes:
            f = scenario_grid_hz(self.spec, self.ctx.plant)
            sub = np.unique(np.concatenate([f[r.site_mask(f)], r.required_hz()]))
            self._sub_sizes[r.name] = min(T.SCENARIO_SUB,
                                          len(sub[r.site_mask(sub)]) + T.SCENARIO_HEADROOM)
        return self._sub_sizes[r.name]

    @property
    def scenario_n(self) -> int:
        """Sites of a scenario's full grid: the nominal scenario grid's plus headroom."""
        T = _t()
        if "_full" not in self._sub_sizes:
            n = len(scenario_grid_hz(self.spec, self.ctx.plant))
            self._sub_sizes["_full"] = n + T.SCENARIO_HEADROOM
        return self._sub_sizes["_full"]

    def scenario_values(self, p: np.ndarray, scenarios: list) -> np.ndarray:
        """Fill the scenario slots of ``p`` (a copy) with ``scenarios``.

        Each scenario is a :class:`ScenarioModel` (its plant, the requirements as
        they apply to it, e.g. a roll-off band that follows the modes, and its
        guard bias); slots beyond ``len(scenarios)`` stay empty.
        """
        T = _t()
        p = np.array(p, dtype=float)
        if len(scenarios) > self.n_scenarios:
            raise ValueError(f"{len(scenarios)} scenarios for {self.n_scenarios} slots")
        delay = delay_model(self.spec.delay)
        for j, lay in enumerate(self._scen_layout):
            if j >= len(scenarios):
                p[lay["slot_on"]] = 0.0
                for name, sl in lay.items():  # finite values: s != 0 and L != 0
                    if name == "f" or name.endswith("_f"):
                        p[sl] = self.f_hz[0]
                    elif name == "re" or name.endswith("_re"):
                        p[sl] = 1.0
                continue
            sc = scenarios[j]
            ctx = Context(sc.plant, self.spec.delay)
            n = self.scenario_n
            f = sc.grid(n)  # too long: the log part subsampled evenly, refined points kept
            pad = n - len(f)
            fp = np.concatenate([f, np.full(pad, f[-1])])
            gd = sc.plant.response_normalized(2j * np.pi * fp) * delay.response(2j * np.pi * fp)
            p[lay["f"]], p[lay["re"]], p[lay["im"]] = fp, gd.real, gd.imag
            p[lay["fm"]] = self.flown_mask(fp, sc.flown)
            p[lay["on"]] = np.r_[np.ones(len(f)), np.zeros(pad)]
            w = 2 * np.pi * f
            wts = np.zeros(len(f))
            wts[1:] += np.diff(w) / 2
            wts[:-1] += np.diff(w) / 2
            wts[0] += w[0]
            p[lay["w"]] = np.r_[wts, np.zeros(pad)]
            p[lay["bias"]] = sc.guard_bias + w[0] * self.n_low  # the n_low term folded in
            p[lay["slot_on"]] = 1.0
            for r in sc.requirements:
                if not (r.robust and r.pointwise and r.in_nlp):
                    continue
                if r.kind in T.FULL_GRID_KINDS:
                    p[lay[f"{r.name}_mask"]] = np.r_[r.site_mask(f).astype(float), np.zeros(pad)]
                    for c, v in r.constants(fp, ctx).items():
                        p[lay[f"{r.name}_{c}"]] = v
                    continue
                m = self._sub_sizes[r.name]
                sub = band_sites(f, r, m, sc.refined_hz)
                k = len(sub)
                sp = np.concatenate([sub, np.full(m - k, sub[-1] if k else f[0])])
                g2 = sc.plant.response_normalized(2j * np.pi * sp) * delay.response(2j * np.pi * sp)
                p[lay[f"{r.name}_fm"]] = self.flown_mask(sp, sc.flown)
                p[lay[f"{r.name}_f"]], p[lay[f"{r.name}_re"]] = sp, g2.real
                p[lay[f"{r.name}_im"]] = g2.imag
                p[lay[f"{r.name}_on"]] = np.r_[np.ones(k), np.zeros(m - k)]
                for c, v in r.constants(sp, ctx).items():
                    p[lay[f"{r.name}_{c}"]] = v
            if self.spec.objective.kind != "none":
                for c, v in self.spec.objective.constants(fp).items():
                    p[lay[f"objective_{c}"]] = v
        return p

    def flown_mask(self, f_hz: np.ndarray, flown: bool) -> np.ndarray:
        """Per scenario site, 1 where its rows see the filter blocks as flown: a model
        folded (``flown``), below ``FLOWN_BAND`` of the Nyquist frequency."""
        nyq = 0.5 / self.spec.implementation.sample_s
        return (bool(flown) & (np.asarray(f_hz) < FLOWN_BAND * nyq)).astype(float)


"""A member of an uncertainty set as the robust NLP sees it (a scenario model): its
plant, its own grid and the band sites of its requirements; and the nominal model's
NLP grid (:func:`nlp_grid_hz`).

The model's data fill a scenario slot of the one built NLP
(:meth:`hsttune.solve.transcription.Transcription.scenario_values`); refining its
grid (:func:`hsttune.solve.scenarios.refine_scenarios`) changes data, not the graph.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from hsttune.model.cplx import Cplx
from hsttune.model.grids import Resonance, drop_axis_poles, frequency_grid_hz
from hsttune.model.plant import lightly_damped
from hsttune.model.uncertainty import Member
from hsttune.spec.requirements import sensitivity_integral
from hsttune.spec.specfile import Spec


def nlp_grid_hz(spec: Spec, extra_hz: np.ndarray = np.array([])) -> np.ndarray:
    """Base NLP grid: log-spaced plus clusters at the plant modes, plus what
    the requirements need, minus the fixed on-axis controller poles."""
    plant = spec.plant
    g = spec.grid
    res = [Resonance(f, z) for f, z in plant.resonances()]
    res += [Resonance(f, z) for f, z in lightly_damped(plant.zeros())]
    # the fixed on-axis controller poles (dipoles): their neighbourhood
    controller = spec.controller()
    _, p, _ = controller.zpk()
    res += [Resonance(f, 0.0) for f, z in lightly_damped(p) if z == 0.0]
    req = [r.required_hz() for r in spec.requirements if r.in_nlp]
    if not plant.has_ss:  # measured data: its own points too (interpolated between them)
        req.append(plant.data.f_hz)
    f = frequency_grid_hz(g.f_min_hz, g.f_max_hz, g.n_log, res, g.n_per_mode,
                          np.concatenate(req + [np.asarray(extra_hz, dtype=float)]),
                          halfwidth=g.mode_halfwidth_zeta)
    return drop_axis_poles(controller, f, rel=1e-6)


# a refined point and a grid point closer than this are one site
REFINED_RTOL = 1e-6


@dataclass(frozen=True)
class ScenarioModel:
    """One member of an uncertainty set as the NLP sees it: its plant, its own
    grid (clustered at its modes), the requirements as they apply to it (a band
    that follows the modes) and its stability guard's quadrature bias."""

    plant: object
    grid_hz: np.ndarray
    requirements: tuple
    guard_bias: float = 0.0
    label: str = ""
    member: object = None  # the uncertainty-set member it models
    # points the judge found failing on this model and its grid missed (refinement):
    # always kept when the slot's grid is subsampled
    refined_hz: tuple[float, ...] = ()
    # the rows see the filter blocks as flown (their matched sections, below
    # hsttune.model.flownfilter.FLOWN_BAND of Nyquist): set by solve.scenarios.fold_flown
    flown: bool = False

    def grid(self, n: int | None = None) -> np.ndarray:
        """The model's NLP grid: its own grid plus every refined point, at most ``n``
        sites (the base grid subsampled evenly; the refined points always kept, a base
        point within ``REFINED_RTOL`` of one dropped for it)."""
        extra = np.unique(np.asarray(self.refined_hz, dtype=float))
        base = self.grid_hz
        if len(extra):
            near = np.any(np.isclose(base[:, None], extra[None, :], rtol=REFINED_RTOL, atol=0),
                          axis=1)
            base = base[~near]
        if n is not None and len(base) + len(extra) > n:
            base = base[np.round(np.linspace(0, len(base) - 1, n - len(extra))).astype(int)]
        return np.unique(np.concatenate([base, extra]))


def foldable(spec: Spec) -> bool:
    """A scenario model's rows can see the filters as flown: a state-space plant (a
    sampled-data loop) realized by the matched map (:mod:`hsttune.model.flownfilter`'s
    formula).  Otherwise the rows are built continuous, without the flown sections."""
    return bool(spec.plant.has_ss and spec.implementation.method == "matched")


def scenario_grid_hz(spec: Spec, plant) -> np.ndarray:
    """A scenario's grid: a coarser log base plus clusters at its own modes and the
    fixed on-axis controller poles, and the requirements' required points."""
    g = spec.grid
    controller = spec.controller()
    res = [Resonance(f, z) for f, z in plant.resonances()]
    _, p, _ = controller.zpk()
    res += [Resonance(f, 0.0) for f, z in lightly_damped(p) if z == 0.0]
    req = [r.required_hz() for r in spec.requirements if r.in_nlp]
    f = frequency_grid_hz(g.f_min_hz, g.f_max_hz, g.n_log, res, g.n_per_mode, np.concatenate(req),
                          halfwidth=g.mode_halfwidth_zeta)
    return drop_axis_poles(controller, f, rel=1e-6)


def band_sites(f: np.ndarray, r, m: int, keep: tuple[float, ...]) -> np.ndarray:
    """A band requirement's sites on a scenario grid ``f``: its masked points and
    required points, at most ``m`` (subsampled evenly, the ``keep`` points kept)."""
    sub = np.unique(np.concatenate([f[r.site_mask(f)], r.required_hz()]))
    sub = sub[r.site_mask(sub)]
    if len(sub) <= m:
        return sub
    is_kept = np.any(np.isclose(sub[:, None], np.asarray(keep, dtype=float)[None, :],
                                rtol=REFINED_RTOL, atol=0), axis=1) if len(keep) else \
        np.zeros(len(sub), dtype=bool)
    kept = sub[is_kept][:m]
    rest = sub[~is_kept]
    rest = rest[np.round(np.linspace(0, len(rest) - 1, m - len(kept))).astype(int)]
    return np.unique(np.concatenate([rest, kept]))


def scenario_model(spec: Spec, uset, member: Member, values: dict[str, float]) -> ScenarioModel:
    """The NLP's view of a member of the set: plant, own grid, requirements, guard bias."""
    from hsttune.judge.robust import member_requirements
    from hsttune.model.loop import Loop
    from hsttune.model.plant import delay_model

    plant = uset.plant(member)
    f = scenario_grid_hz(spec, plant)
    reqs = member_requirements(spec, uset, plant)
    bias = _bias(Loop(spec.controller(values), plant, delay_model(spec.delay)), f)
    return ScenarioModel(plant, f, reqs, bias, member.label, member)


def rebias(spec: Spec, sc: ScenarioModel, values: dict[str, float],
           n: int | None = None) -> ScenarioModel:
    """``sc`` with its guard's quadrature bias made exact at ``values`` on its NLP grid
    of at most ``n`` sites (:meth:`ScenarioModel.grid`)."""
    from hsttune.model.loop import Loop
    from hsttune.model.plant import delay_model

    loop = Loop(spec.controller(values), sc.plant, delay_model(spec.delay))
    return dataclasses.replace(sc, guard_bias=_bias(loop, sc.grid(n)))


def _bias(loop, f_hz: np.ndarray) -> float:
    """Grid estimate of Bode's integral minus its exact value from the poles, of the
    continuous loop (the stability guard's, folded scenario models included)."""
    n_low = loop.plant.integrators + int(np.sum(np.abs(loop.controller.zpk()[1]) < 1e-12))
    lval = loop.L(2j * np.pi * f_hz)
    with np.errstate(all="ignore"):
        est = sensitivity_integral(Cplx(lval.real, lval.imag), 2 * np.pi * f_hz, n_low)
        q = loop.rhp_pole_sum()
    return float(est + np.pi * q)


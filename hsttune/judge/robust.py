"""The robust judge: a design against every hard requirement over an uncertainty set.

numpy/scipy only, its own samples (the spec's ``[uncertainty.check]`` seed,
never the search's).  A member of the set is judged exactly as the nominal
design is (:func:`member_verdicts`: dense grid, crossings, closed-loop poles),
with the requirements as they apply to it: a roll-off band follows the modes
(:func:`hsttune.model.uncertainty.follow_band`), requirements marked
``robust = false`` are not imposed.  The tuner's worst-case search
(:func:`worst_members`) uses the same verdicts on corners, a seeded
Monte-Carlo sample and a local search; the final check (:func:`robust_check`)
reports the worst case per requirement, where it happens, the fraction of
samples that meet everything, and the exact delta intervals.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from hsttune.judge.analysis import analyze, time_metrics, time_response
from hsttune.judge.verdicts import Verdict, verdict
from hsttune.model.blocks import Controller
from hsttune.model.loop import Context, Loop
from hsttune.model.plant import Plant, delay_model
from hsttune.model.scenario import DISTURBANCE_AMPLITUDE_NM, DISTURBANCE_HZ
from hsttune.model.uncertainty import Member, UncertaintySet, follow_band
from hsttune.spec.requirements import Requirement
from hsttune.spec.specfile import Spec

TORQUE_SIM_S = 30.0  # the transient's peak torque; the steady state is added exactly


@dataclass(frozen=True)
class MemberResult:
    """One member of the set judged: its verdicts and whether it meets everything."""

    member: Member
    stable: bool
    verdicts: tuple[Verdict, ...]

    @property
    def ok(self) -> bool:
        return self.stable and all(v.met for v in self.verdicts)

    @property
    def worst(self) -> float:
        """The most negative slack, each in its unit (-inf when unstable)."""
        if not self.stable:
            return -np.inf
        return min((v.slack for v in self.verdicts), default=np.inf)


def member_requirements(spec: Spec, uset: UncertaintySet, plant: Plant) -> tuple[Requirement, ...]:
    """The spec's hard, robust requirements as they apply to ``plant``."""
    out = []
    for r in spec.requirements:
        if not (r.hard and r.robust):
            continue
        if r.kind == "rolloff":
            r = dataclasses.replace(r, band_hz=follow_band(r.band_hz, uset.nominal_plant, plant))
        out.append(r)
    return tuple(out)


def member_verdicts(spec: Spec, controller: Controller, uset: UncertaintySet, member: Member,
                    simulate: bool = False) -> MemberResult:
    """Judge ``controller`` on the member's plant (exact verdicts, poles)."""
    plant = uset.plant(member)
    loop = Loop(controller, plant, delay_model(spec.delay))
    ctx = Context(plant, spec.delay)
    with np.errstate(all="ignore"):
        m = analyze(loop, ctx.reference_loop("original"), simulate=False)
        reqs = member_requirements(spec, uset, plant)
        vs = []
        for r in reqs:
            if r.kind == "torque":
                if not (simulate and m.stable):
                    continue
                vs.append(_torque_verdict(r, loop))
            elif r.kind in ("pointing", "transient"):
                continue  # nominal scenario figures: judged on the nominal model
            else:
                vs.append(verdict(r, m, loop))
    return MemberResult(member, bool(m.stable), tuple(vs))


def _torque_verdict(r: Requirement, loop: Loop) -> Verdict:
    """Peak wheel torque for eq. (9): the transient over ``TORQUE_SIM_S`` simulated,
    the steady state bounded exactly by ``sum A |u/d(j p_i)|``."""
    tm = time_metrics(time_response(loop, t_end_s=TORQUE_SIM_S))
    f = np.array(DISTURBANCE_HZ)
    t_ss = np.abs(loop.responses(f * (1 + 1e-9))["T"])  # |u/d| = |L/(1+L)|
    peak = max(tm.peak_torque_nm, float(DISTURBANCE_AMPLITUDE_NM * t_ss.sum()))
    sl = r.max_nm - peak
    return Verdict(r.name, bool(sl >= 0), sl, "N m", float("nan"),
                   f"peak torque {peak:.3f} N m (max {r.max_nm:g})")


def worst_members(spec: Spec, controller: Controller, uset: UncertaintySet, n_samples: int,
                  seed: int, local: bool = True, n_add: int = 2) -> list[MemberResult]:
    """The worst violators of the set: corners, a seeded sample, a local search.

    Returns at most ``n_add`` failing members, worst first (empty: none of
    those checked fails).
    """
    cands = uset.corners() + uset.sample(n_samples, seed)
    judged = [member_verdicts(spec, controller, uset, m) for m in cands]
    bad = sorted([j for j in judged if not j.ok], key=lambda j: j.worst)
    if local and judged:
        start = bad[0] if bad else min(judged, key=lambda j: j.worst)
        found = _local_search(spec, controller, uset, start.member)
        if found is not None and not found.ok:
            bad = [found] + bad
    out, seen = [], set()
    for j in bad:
        if j.member.key() not in seen:
            seen.add(j.member.key())
            out.append(j)
        if len(out) >= n_add:
            break
    return out


def _local_search(spec: Spec, controller: Controller, uset: UncertaintySet, start: Member,
                  max_evals: int = 40) -> MemberResult | None:
    """Maximize the violation over the coordinates from ``start`` (bounded Nelder-Mead)."""
    cs = uset.coordinates
    if not cs:
        return None
    lo = np.array([c.lower for c in cs])
    span = np.array([c.upper - c.lower for c in cs])
    span[span == 0] = 1.0
    best: list[MemberResult] = []

    def member(z: np.ndarray) -> Member:
        v = lo + np.clip(z, 0.0, 1.0) * span
        return Member({c.name: float(x) for c, x in zip(cs, v)}, "local search")

    def f(z: np.ndarray) -> float:
        j = member_verdicts(spec, controller, uset, member(z))
        if not best or j.worst < best[0].worst:
            best[:] = [j]
        return max(j.worst, -1e3)

    z0 = (np.array([start.values[c.name] for c in cs]) - lo) / span
    minimize(f, z0, method="Nelder-Mead", options={"maxfev": max_evals, "xatol": 1e-3,
                                                   "fatol": 1e-3})
    return best[0] if best else None


@dataclass(frozen=True)
class RobustVerdict:
    """The design over the set: per requirement the worst case and where; the sample."""

    worst: dict[str, MemberResult]  # requirement -> the member where it is worst
    worst_slack: dict[str, float]
    n_checked: int
    n_samples: int
    n_samples_ok: int
    seed: int
    unstable: int  # checked members with an unstable closed loop
    delta_stable: tuple[float, float]  # exact interval of delta keeping the loop stable
    delta_margins: tuple[float, float]  # ... keeping the margins requirement

    @property
    def ok(self) -> bool:
        return self.unstable == 0 and all(s >= 0 for s in self.worst_slack.values())

    @property
    def fraction_ok(self) -> float:
        return self.n_samples_ok / max(self.n_samples, 1)


def robust_check(spec: Spec, controller: Controller, uset: UncertaintySet,
                 extra: list[Member] = (), simulate: bool = True) -> RobustVerdict:
    """The judge's own check: the corners, ``extra`` members (e.g. the tuner's
    scenarios) and ``[uncertainty.check] samples`` Monte-Carlo members drawn
    with the check's seed; torque simulated for every member when ``simulate``."""
    chk = spec.uncertainty.check
    samples = uset.sample(chk.samples, chk.seed)
    fixed = [uset.nominal()] + uset.corners() + [uset.clip(m) for m in extra]
    judged = [member_verdicts(spec, controller, uset, m, simulate) for m in fixed + samples]
    worst: dict[str, MemberResult] = {}
    wslack: dict[str, float] = {}
    for j in judged:
        for v in j.verdicts:
            if v.name not in wslack or v.slack < wslack[v.name]:
                wslack[v.name], worst[v.name] = v.slack, j
    n_ok = sum(j.ok for j in judged[len(fixed):])
    margins = next((r for r in spec.requirements if r.kind == "margins" and r.hard), None)
    ds = delta_intervals(spec, controller, margins)
    return RobustVerdict(worst, wslack, len(judged), len(samples), n_ok, chk.seed,
                         sum(not j.stable for j in judged), *ds)


def delta_intervals(spec: Spec, controller: Controller, margins: Requirement | None
                    ) -> tuple[tuple[float, float], tuple[float, float]]:
    """Exact delta intervals of the nominal-shape loop ``(1 + delta) L``.

    Stability: from the phase crossings of L, the loop stays stable for
    ``1 + delta`` between the largest crossing gain below 1 and the smallest
    above 1, i.e. ``10^(lower GM / 20) - 1`` to ``10^(upper GM / 20) - 1``.
    The margins requirement additionally needs ``GM`` dB left on both sides
    and the phase margin at the moved crossover: that interval is found by
    bisection on delta with the exact analysis.
    """
    loop = Loop.of(controller, spec.delay)
    m = analyze(loop, None, simulate=False)
    up = 10 ** (m.gain_margin_db / 20) - 1 if np.isfinite(m.gain_margin_db) else np.inf
    lo = 10 ** (m.lower_gain_margin_db / 20) - 1 if np.isfinite(m.lower_gain_margin_db) else -1.0
    if margins is None:
        return (lo, up), (lo, up)

    def meets(d: float) -> bool:
        p = dataclasses.replace(loop.plant, loop_gain=1.0 + d)
        mm = analyze(Loop(loop.controller, p, loop.delay), None, simulate=False)
        return bool(mm.stable and verdict(margins, mm, Loop(loop.controller, p, loop.delay)).met)

    def edge(inside: float, outside: float) -> float:
        for _ in range(30):
            mid = 0.5 * (inside + outside)
            inside, outside = (mid, outside) if meets(mid) else (inside, mid)
        return inside

    if not meets(0.0):
        return (lo, up), (np.nan, np.nan)
    hi_end = edge(0.0, min(up, 10.0))
    lo_end = edge(0.0, max(lo, -0.999))
    return (lo, up), (lo_end, hi_end)

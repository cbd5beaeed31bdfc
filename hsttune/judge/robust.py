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

from hsttune.judge.analysis import analyze, time_metrics, time_response
from hsttune.judge.flown import flown_verdict
from hsttune.judge.parallel import fork_map
from hsttune.judge.sampled import analyze_sampled, reference_loop, sampled_loop
from hsttune.judge.screen import screen_slacks
from hsttune.judge.verdicts import Verdict, verdict
from hsttune.model.blocks import Controller
from hsttune.model.discrete import Realization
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
    unstable_pole_hz: tuple[float, ...] = ()  # frequencies of its unstable closed-loop poles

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
    return plant_verdicts(spec, controller, uset, uset.plant(member), member, simulate)


def _judged(spec: Spec, controller: Controller, uset: UncertaintySet, simulate: bool,
            member: Member) -> MemberResult:
    return member_verdicts(spec, controller, uset, member, simulate)


def plant_verdicts(spec: Spec, controller: Controller, uset: UncertaintySet, plant: Plant,
                   member: Member, simulate: bool = False) -> MemberResult:
    """Judge ``controller`` on ``plant`` (a member's, or any variation of the nominal)."""
    loop = Loop(controller, plant, delay_model(spec.delay))
    ctx = Context(plant, spec.delay)
    with np.errstate(all="ignore"):
        m = analyze(loop, ctx.reference_loop("original"), simulate=False, figures=False)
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
    return MemberResult(member, bool(m.stable), tuple(vs), tuple(m.unstable_pole_hz))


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


# the search's screen (hsttune.judge.screen): a sampled member is judged exactly when
# its screened slack of a requirement is below that kind's SCREEN_KEEP (dB or deg) or
# unknown, or among the SCREEN_WORST = max(10, 2 %) smallest of a requirement; the corners
# and the coalescence members always are.  Measured on 508 members of the committed
# specs/robust.toml design and of its kp x 0.8 and x 1.2 (bench/screen_measure.py): every
# exactly failing member (0, 488, 12) had a negative screened slack and none that met did;
# the exact 10 worst of each requirement were among the screen's 51 worst; where the exact
# slack was within 3 of its limit the screen was off by at most 8e-4 (margins), 7e-4 dB
# (roll-off), 1e-14 (attenuation, low-frequency gain: the same formula); 1.2 ms per member
# against 11 ms.  (One threshold of 1 for every kind kept nearly every member: the
# low-frequency gain has 0.5 dB of room on all of them.)
SCREEN_KEEP = {"margins": 0.5, "rolloff": 0.1, "attenuation": 0.01, "low_frequency_gain": 0.01}
SCREEN_WORST = (10, 0.02)


def search_candidates(spec: Spec, controller: Controller, uset: UncertaintySet,
                      n_samples: int, seed: int) -> list[MemberResult]:
    """The worst-case search's candidates judged: corners, coalescence members, and of a
    seeded sample the members the screen finds near a limit (``SCREEN_KEEP``,
    ``SCREEN_WORST``), each exactly (:func:`member_verdicts`).  Plants given whole (a
    set of variants) are all judged."""
    fixed = uset.corners() + peak_members(spec, controller, uset)
    sample = uset.sample(n_samples, seed)
    # what member_verdicts judges without a simulation (torque is simulated per member
    # only in the judge's check; the eq. (9) figures are nominal)
    reqs = [r for r in member_requirements(spec, uset, uset.nominal_plant)
            if r.kind not in ("torque", "pointing", "transient")]
    if uset.variants or not sample:  # plants given whole: no modes to screen
        return fork_map(_judged, (spec, controller, uset, False), fixed + sample)
    with np.errstate(all="ignore"):
        sl = screen_slacks(spec, controller, uset, sample, reqs)
    limit = np.array([SCREEN_KEEP.get(r.kind, np.inf) for r in reqs])
    keep = ~np.all(sl >= limit, axis=1)  # NaN (a kind not screened) keeps it
    k = max(SCREEN_WORST[0], int(np.ceil(SCREEN_WORST[1] * len(sample))))
    for j in range(sl.shape[1]):
        keep[np.argsort(sl[:, j], kind="stable")[:k]] = True
    cands = fixed + [m for m, kept in zip(sample, keep) if kept]
    return fork_map(_judged, (spec, controller, uset, False), cands)


def worst_members(spec: Spec, controller: Controller, uset: UncertaintySet, n_samples: int,
                  seed: int, local: bool = True, n_add: int = 2,
                  judged: list[MemberResult] | None = None) -> list[MemberResult]:
    """The worst violators of the set: corners, a seeded sample, a local search.

    Returns at most ``n_add`` failing members, worst first (empty: none of
    those checked fails).  ``judged``: :func:`search_candidates` of the same
    controller, when the caller has them.
    """
    if judged is None:
        judged = search_candidates(spec, controller, uset, n_samples, seed)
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


# the coalescence search: a log grid over the modes' reachable frequencies
PEAK_GRID = 1500
PEAK_MEMBERS = 4


def peak_members(spec: Spec, controller: Controller, uset: UncertaintySet,
                 n_out: int = PEAK_MEMBERS) -> list[Member]:
    """The members that put the largest resonant peak of |L| on the roll-off band.

    A random sample almost never finds them: with every mode frequency free
    (independent coordinates), modes of the same modal-gain sign can sit on one
    frequency, where their peaks add (the 13.2, 14.07 and 14.29 Hz telescope
    modes all reach 13.74-14.52 Hz at +-10 %: about 8 dB above the largest
    single peak).  For each frequency ``f`` of a fine grid over the band the
    modes that can reach it and share a sign are put on it, the others at
    the end of their range farthest from it; the loop gain at its upper end,
    every damping at its lower end and every modal gain at its largest
    magnitude.  ``|L(j 2 pi f)|`` of each such member is evaluated exactly
    (vectorized over the grid) and the ``n_out`` largest peaks, at least 1 %
    apart in frequency, are returned.  Modes are those nominally inside a
    hard roll-off requirement's band; the set needs one frequency coordinate
    per mode, otherwise (modes moving together or in groups) the corners and
    the sample already cover it and nothing is returned.
    """
    p0 = uset.nominal_plant
    f0 = np.asarray(p0.f_modes_hz, dtype=float)
    bands = [r.band_hz for r in spec.requirements if r.kind == "rolloff" and r.hard and r.robust]
    own = {c.modes[0]: c for c in uset.coordinates if c.kind == "f_scale" and len(c.modes) == 1}
    moving = np.array([i in own and any(lo <= f0[i] <= hi for lo, hi in bands)
                       for i in range(len(f0))], dtype=bool)
    base = {c.name: {"delta": c.upper, "zeta": c.lower, "gain": c.upper}.get(c.kind, c.nominal)
            for c in uset.coordinates}
    if not moving.any():
        return _group_peak_members(spec, controller, uset, base, bands, n_out)
    top = uset.plant(Member(base))  # loop gain, damping and modal gains at their worst
    lo = np.where(moving, f0 * (1 + np.array([own[i].lower if i in own else 0.0
                                               for i in range(len(f0))])), f0)
    hi = np.where(moving, f0 * (1 + np.array([own[i].upper if i in own else 0.0
                                               for i in range(len(f0))])), f0)
    fg = np.geomspace(lo[moving].min(), hi[moving].max(), PEAK_GRID)
    s = 2j * np.pi * fg
    kd = controller.response(s) * delay_model(spec.delay).response(s) * top.loop_gain
    k = np.asarray(top.gains)
    zeta = np.asarray(top.zeta_modes)
    reach = moving[None, :] & (lo[None, :] <= fg[:, None]) & (fg[:, None] <= hi[None, :])
    far = np.where(np.abs(lo[None, :] - fg[:, None]) > np.abs(hi[None, :] - fg[:, None]),
                   lo[None, :], hi[None, :])
    cands = []
    for sign in (-1.0, 1.0):
        on = reach & (np.sign(k)[None, :] == sign)
        fpos = np.where(on, fg[:, None], np.where(moving[None, :], far, f0[None, :]))
        w = 2 * np.pi * fpos
        g = 1 / s**2 + (k / (s[:, None] ** 2 + 2 * zeta * w * s[:, None] + w**2)).sum(axis=1)
        mag = np.abs(kd * g)
        cands += [(mag[j], fg[j], fpos[j]) for j in range(len(fg)) if on[j].any()]
    cands.sort(key=lambda t: -t[0])
    out: list[Member] = []
    used: list[float] = []
    for _, f, fpos in cands:
        if any(abs(f / u - 1) < 0.01 for u in used):
            continue
        used.append(f)
        v = dict(base)
        for i, c in own.items():
            if moving[i]:
                v[c.name] = float(np.clip(fpos[i] / f0[i] - 1, c.lower, c.upper))
        out.append(Member(v, f"coalesced at {f:.4f} Hz"))
        if len(out) >= n_out:
            break
    return out


def _group_peak_members(spec: Spec, controller: Controller, uset: UncertaintySet, base: dict,
                        bands: list, n_out: int) -> list[Member]:
    """Modes moving together (or in groups): the worst peaks over a scan of each frequency
    factor that moves a roll-off band's modes (41 values over its range, the others
    nominal), loop gain, damping and modal gains at their worst; |L| exact on the
    followed band."""
    f0 = uset.nominal_plant.f_modes_hz
    cands = []
    for c in uset.coordinates:
        if c.kind != "f_scale" or not any(lo <= f0[i] <= hi for i in c.modes
                                           for lo, hi in bands):
            continue
        for v in np.linspace(c.lower, c.upper, 41):
            m = Member({**base, c.name: float(v)}, f"worst peak, {c.name} {v:+.3f}")
            p = uset.plant(m)
            worst = 0.0
            for band in bands:
                lo, hi = follow_band(band, uset.nominal_plant, p)
                f = np.unique(np.concatenate([np.geomspace(lo, hi, 400),
                                              [fm for fm in p.f_modes_hz if lo <= fm <= hi]]))
                s = 2j * np.pi * f
                lv = (controller.response(s) * p.response_normalized(s)
                      * delay_model(spec.delay).response(s))
                worst = max(worst, float(np.abs(lv).max()))
            cands.append((worst, m))
    cands.sort(key=lambda t: -t[0])
    return [m for _, m in cands[:n_out]]


def _local_search(spec: Spec, controller: Controller, uset: UncertaintySet, start: Member,
                  max_evals: int = 40) -> MemberResult | None:
    """Maximize the violation over the coordinates from ``start`` (bounded Nelder-Mead)."""
    cs = uset.coordinates
    fixed = {c.name: c.lower for c in cs if c.upper == c.lower}  # a range of zero width
    cs = tuple(c for c in cs if c.upper > c.lower)  # only these move
    if not cs:
        return None
    lo = np.array([c.lower for c in cs])
    span = np.array([c.upper - c.lower for c in cs])
    best: list[MemberResult] = []

    def member(z: np.ndarray) -> Member:
        v = lo + np.clip(z, 0.0, 1.0) * span
        return Member({**fixed, **{c.name: float(x) for c, x in zip(cs, v)}}, "local search")

    def f(z: np.ndarray) -> float:
        j = member_verdicts(spec, controller, uset, member(z))
        if not best or j.worst < best[0].worst:
            best[:] = [j]
        return max(j.worst, -1e3)

    from scipy.optimize import minimize  # here: importing it costs a process ~0.4 s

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
    # every mode frequency scaled by (1 + e) together: the e range keeping every robust
    # requirement (the nominal damping and gains)
    mode_shift: tuple[float, float] = (float("nan"), float("nan"))
    flown: "FlownSample | None" = None  # the same members, judged as flown

    @property
    def ok(self) -> bool:
        return (self.unstable == 0 and all(s >= 0 for s in self.worst_slack.values())
                and (self.flown is None or self.flown.ok))

    @property
    def fraction_ok(self) -> float:
        return self.n_samples_ok / max(self.n_samples, 1)


def robust_check(spec: Spec, controller: Controller, uset: UncertaintySet,
                 extra: list[Member] = (), simulate: bool = True,
                 realization: Realization | None = None) -> RobustVerdict:
    """The judge's own check: the nominal model, the corners, the coalescence
    members (:func:`peak_members`), ``extra`` members (e.g. the tuner's
    scenarios) and ``[uncertainty.check] samples`` Monte-Carlo members drawn
    with the check's seed; torque simulated for every member when ``simulate``.
    With ``realization`` (the stored discrete controller) every one of those
    members is judged again as flown, in the exact sampled-data loop."""
    chk = spec.uncertainty.check
    samples = uset.sample(chk.samples, chk.seed)
    fixed = ([uset.nominal()] + uset.corners() + peak_members(spec, controller, uset)
             + [uset.clip(m) for m in extra])
    judged = fork_map(_judged, (spec, controller, uset, simulate), fixed + samples)
    worst, wslack = worst_per_requirement(judged)
    n_ok = sum(j.ok for j in judged[len(fixed):])
    margins = next((r for r in spec.requirements if r.kind == "margins" and r.hard), None)
    ds = delta_intervals(spec, controller, margins)
    flown = None
    if realization is not None:
        flown = flown_sample(spec, realization, uset, fixed, samples)
    return RobustVerdict(worst, wslack, len(judged), len(samples), n_ok, chk.seed,
                         sum(not j.stable for j in judged), *ds,
                         mode_shift=mode_shift_interval(spec, controller, uset), flown=flown)


def screened(judged: list[MemberResult], n_min: int, frac: float) -> list[MemberResult]:
    """The members of ``judged`` nearest to failing: every failing or unstable one, and per
    requirement the ``max(n_min, frac * len(judged))`` with the smallest slack (in the
    order given, each once)."""
    k = max(n_min, int(np.ceil(frac * len(judged))))
    keep = {i for i, j in enumerate(judged) if not j.ok}
    names = {v.name for j in judged for v in j.verdicts}
    for name in names:
        sl = [(next((v.slack for v in j.verdicts if v.name == name), np.inf), i)
              for i, j in enumerate(judged)]
        keep |= {i for _, i in sorted(sl)[:k]}
    return [judged[i] for i in sorted(keep)]


def worst_per_requirement(judged: list[MemberResult]
                          ) -> tuple[dict[str, MemberResult], dict[str, float]]:
    """Per requirement: the member with the smallest slack, and that slack."""
    worst: dict[str, MemberResult] = {}
    wslack: dict[str, float] = {}
    for j in judged:
        for v in j.verdicts:
            if v.name not in wslack or v.slack < wslack[v.name]:
                wslack[v.name], worst[v.name] = v.slack, j
    return worst, wslack


@dataclass(frozen=True)
class FlownSample:
    """The robust check's members judged as flown (stored coefficients, sampled-data loop)."""

    worst: dict[str, MemberResult]
    worst_slack: dict[str, float]
    n_checked: int
    n_samples: int
    n_samples_ok: int
    unstable: int

    @property
    def ok(self) -> bool:
        return self.unstable == 0 and all(s >= 0 for s in self.worst_slack.values())


def member_flown(spec: Spec, realization: Realization, uset: UncertaintySet, member: Member
                 ) -> MemberResult:
    """``realization`` in the exact sampled-data loop of the member's plant: the robust
    requirements by their flown definitions (torque and the eq. (9) figures are judged
    continuous, per member, by :func:`robust_check`)."""
    plant = uset.plant(member)
    impl = realization.implementation
    loop = sampled_loop(realization, plant, impl)
    ref = reference_loop(loop)  # the same sampled plant
    m = analyze_sampled(loop, reference=ref, simulate=False, figures=False)  # the same loop
    vs = tuple(flown_verdict(r, m, loop, ref) for r in member_requirements(spec, uset, plant)
               if r.kind not in ("torque", "pointing", "transient"))
    return MemberResult(member, bool(m.stable), vs)


def flown_sample(spec: Spec, realization: Realization, uset: UncertaintySet,
                 fixed: list[Member], samples: list[Member]) -> FlownSample:
    """Every member of the robust check again, as flown."""
    with np.errstate(all="ignore"):
        judged = fork_map(member_flown, (spec, realization, uset), fixed + samples)
    worst, wslack = worst_per_requirement(judged)
    return FlownSample(worst, wslack, len(judged), len(samples),
                       sum(j.ok for j in judged[len(fixed):]), sum(not j.stable for j in judged))


def bisect_edge(meets, inside: float, outside: float, steps: int = 30) -> float:
    """The last point found meeting ``meets`` between ``inside`` (meets) and ``outside``
    (does not), by ``steps`` bisections."""
    for _ in range(steps):
        mid = 0.5 * (inside + outside)
        inside, outside = (mid, outside) if meets(mid) else (inside, mid)
    return inside


def mode_shift_interval(spec: Spec, controller: Controller, uset: UncertaintySet,
                        limit: float = 0.5) -> tuple[float, float]:
    """The largest common error of every flexible-mode frequency tolerated, down and up.

    Every mode scaled by ``1 + e`` (damping, gains and loop gain nominal): the loop
    stays stable and every robust requirement the nominal model meets stays met
    (judged exactly); bisection from ``e = 0`` to the first failure in each
    direction, up to ``limit``.  (nan, nan) when the nominal loop is unstable."""
    p0 = uset.nominal_plant
    if not p0.f_modes_hz:
        return float("nan"), float("nan")
    nominal = plant_verdicts(spec, controller, uset, p0, uset.nominal())
    if not nominal.stable:
        return float("nan"), float("nan")
    kept = {v.name for v in nominal.verdicts if v.met}  # those the nominal model meets

    def meets(e: float) -> bool:
        p = dataclasses.replace(p0, f_modes_hz=tuple(f * (1 + e) for f in p0.f_modes_hz))
        j = plant_verdicts(spec, controller, uset, p, Member({}, f"modes {e:+.3f}"))
        return j.stable and all(v.met for v in j.verdicts if v.name in kept)

    def edge(outside: float) -> float:
        return outside if meets(outside) else bisect_edge(meets, 0.0, outside, 14)

    return edge(-limit), edge(limit)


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

    if not meets(0.0):
        return (lo, up), (np.nan, np.nan)
    hi_end = bisect_edge(meets, 0.0, min(up, 10.0))
    lo_end = bisect_edge(meets, 0.0, max(lo, -0.999))
    return (lo, up), (lo_end, hi_end)

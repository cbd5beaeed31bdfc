"""The records a tune returns: each start's outcome and the :class:`TuneResult`.

``TuneResult`` is inspectable also when ``success`` is False (the best slack per
requirement, which hard requirement binds); ``summary()`` is the CLI's table.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hsttune.judge.flown import FlownCheck
from hsttune.judge.robust import RobustVerdict
from hsttune.judge.validate import Validation
from hsttune.judge.verdicts import Verdict
from hsttune.model.blocks import Controller
from hsttune.solve.feasibility import describe
from hsttune.solve.session import WarmStart
from hsttune.spec.specfile import Spec


@dataclass(frozen=True)
class StartRecord:
    """What one start did: its end status and judgement."""

    index: int
    status: str
    iterations: int
    rounds: int
    validated: bool
    objective_db: float
    fault: str = ""
    # the least relaxation, by hard requirement (its units, from the judge's bound), that
    # made the start's NLP feasible when it was proven infeasible (feasibility.min_relaxation)
    relaxation: dict = field(default_factory=dict)


@dataclass(frozen=True)
class TuneResult:
    """The outcome of :func:`tune` (inspectable also when ``success`` is False)."""

    spec: Spec
    success: bool
    values: dict[str, float]
    controller: Controller | None
    validation: Validation | None
    stats: dict
    starts: tuple[StartRecord, ...]
    best_slack: dict[str, Verdict] = field(default_factory=dict)
    warm: WarmStart | None = None  # the winning start's last solve, to resume from
    timings: dict = field(default_factory=dict)  # seconds: time_s, build_s, solve_s, ...
    robust: RobustVerdict | None = None  # the judge's check over the uncertainty set
    flown: FlownCheck | None = None  # the stored realization in the sampled-data loop
    # (values, warm start) of the best validated start on another branch than the winner's
    # (ranked more than [solver] agree_tol_db worse), or None: a sweep carries it along
    branch: tuple[dict, WarmStart | None] | None = None

    @property
    def metrics(self):
        return self.validation.metrics if self.validation else None

    def to_control(self, discrete: bool = False):
        """The tuned controller as a python-control ``TransferFunction``.

        ``discrete=False``: K(s) from its exact zeros, poles and gain (improper
        when it has an ideal derivative, as eq. 7 does); ``True``: the stored
        realization K(z) with ``dt`` = the sample time (judge with its own
        cascade response: multiplying the sections out costs ~1e-5 near the dipoles).
        """
        import control

        if self.controller is None:
            raise ValueError(f"{self.spec.name}: no validated design to convert")
        if discrete:
            if self.flown is None:
                raise ValueError(f"{self.spec.name}: no realization")
            return self.flown.realization.to_control()
        z, p, k = self.controller.zpk()
        num, den = k * np.poly(z), np.poly(p)
        return control.tf(np.real_if_close(num).real, np.real_if_close(den).real)

    @property
    def verdicts(self) -> tuple[Verdict, ...]:
        if self.validation is not None:
            return self.validation.verdicts
        return tuple(self.best_slack.values())

    def summary(self) -> str:
        """Per-requirement table: met, worst slack, where."""
        head = (f"{self.spec.name}: {'validated design' if self.success else 'NO validated design'}"
                f" ({self.stats.get('starts_validated', 0)} of {self.stats.get('starts_tried', 0)}"
                f" starts validated, {self.timings.get('time_s', 0):.1f} s)")
        hard = {r.name: r.hard for r in self.spec.requirements}
        rows = [head, f"  {'requirement':<14} {'met':<4} {'kind':<4} {'worst slack':>14}  "
                      f"{'at':>12}  detail"]
        verdicts = self.verdicts if self.success else tuple(self.best_slack.values())
        for v in verdicts:
            at = f"{v.f_hz:.4g} Hz" if np.isfinite(v.f_hz) else "-"
            rows.append(f"  {v.name:<14} {'yes' if v.met else 'NO':<4} "
                        f"{'hard' if hard.get(v.name, True) else 'soft':<4} "
                        f"{v.slack:>10.4g} {v.unit:<4} {at:>12}  {v.detail}")
        if self.validation is not None:
            rows.append(f"  objective: {self.spec.objective.label} = "
                        f"{self.validation.objective_db:.3f}")
        if self.flown is not None:
            fm, im = self.flown.metrics, self.flown.realization.implementation
            rows.append(f"  as flown ({1 / im.sample_s:g} Hz, {im.method}, {im.word} sections, "
                        f"exact sampled-data loop): {'stable' if fm.stable else 'UNSTABLE'}, "
                        f"PM {fm.phase_margin_deg:.2f} deg, GM {fm.gain_margin_db:.2f} dB"
                        + (f", suppression {fm.suppression_db:.2f} dB"
                           if np.isfinite(fm.suppression_db) else ""))
            for v in self.flown.failing():
                rows.append(f"  as flown: '{v.name}' fails: {v.detail}")
        for w in self.spec.warnings:
            rows.append(f"  warning: {w}")
        if self.robust is not None:
            rv = self.robust
            rows.append(f"  robust: {rv.n_samples_ok} of {rv.n_samples} Monte-Carlo models (seed "
                        f"{rv.seed}) meet every robust requirement; {rv.n_checked} models "
                        f"checked, {rv.unstable} unstable")
            rows += _failing_rows("robust", "fails over the set", rv)
            fs = rv.flown
            if fs is not None:
                rows.append(f"  robust as flown: {fs.n_samples_ok} of {fs.n_samples} Monte-Carlo "
                            f"models meet every robust requirement in the sampled-data loop; "
                            f"{fs.unstable} of {fs.n_checked} unstable")
                rows += _failing_rows("robust as flown", "fails", fs)
        if not self.success and self.best_slack:
            unstable = not self.stats.get("stable_found", True)
            bind = binding(self.spec, self.best_slack, frequency_only=unstable)
            if unstable:  # first: the time responses diverged, their figures say nothing
                rows.append("  hint: every candidate was closed-loop unstable (the "
                            "time-domain figures above are those of a diverging response)")
            if bind:
                parts = []
                for name, rel in bind:
                    v = self.best_slack[name]
                    at = f" at {v.f_hz:.4g} Hz" if np.isfinite(v.f_hz) else ""
                    parts.append(f"'{name}' short by {-v.slack:.4g} {v.unit}{at} "
                                 f"({100 * rel:.0f} % of its bound)")
                rows.append("  hint: hard requirements no candidate met, furthest first: "
                            + "; ".join(parts) + "; relax one or free more parameters")
        proofs = [s for s in self.starts if s.relaxation]
        if not self.success and proofs:
            least = min(proofs, key=lambda s: sum(s.relaxation.values()))
            rows.append(f"  hint: {len(proofs)} of {len(self.starts)} starts ended where the "
                        "NLP itself is infeasible; the least relaxation found (start "
                        f"{least.index + 1}, each in its requirement's units): "
                        + describe(least.relaxation))
        if not self.success and self.starts and all(s.status == "fault" for s in self.starts):
            rows.append(f"  hint: every start faulted ({self.starts[0].fault})")
        return "\n".join(rows)


def binding(spec: Spec, best: dict[str, Verdict], frequency_only: bool = False
            ) -> list[tuple[str, float]]:
    """The hard requirements no candidate met, furthest first, each with its relative
    shortfall judged in its own scale: a margin's shortfall relative to its bound (deg
    of PM or dB of GM), a dB level relative to its bound (at least 1 dB), a crossover
    by its relative frequency error.  Soft goals never bind.  ``frequency_only``: no
    time-domain requirement (every candidate unstable: a 6.9e32 N m torque ranked first,
    above the roll-off bound that could not be met)."""
    out = []
    for r in spec.requirements:
        v = best.get(r.name)
        if not r.hard or v is None or v.met:
            continue
        if frequency_only and r.kind in TIME_DOMAIN_KINDS:
            continue
        if r.kind == "margins":
            scale = r.pm_deg if v.unit == "deg" else r.gm_db
        elif r.kind == "bandwidth":
            scale = r.target_hz
        elif v.unit == "dB":
            scale = max(abs(getattr(r, "min_db", getattr(r, "max_db", 1.0))), 1.0)
        else:  # a time-domain bound (N m, arcsec, s): relative to it
            bound = next((getattr(r, f) for f in TIME_BOUNDS
                          if np.isfinite(getattr(r, f, np.inf))), None)
            scale = abs(bound) if bound else max(abs(v.slack), 1e-12)
        out.append((r.name, -v.slack / scale))
    return sorted(out, key=lambda x: -x[1])


# requirements judged on a simulated time response (diverging for an unstable loop)
TIME_DOMAIN_KINDS = frozenset({"torque", "transient", "pointing", "settling"})
TIME_BOUNDS = ("max_nm", "max_arcsec2_s", "max_peak_arcsec", "threshold")


def _failing_rows(tag: str, verb: str, rv) -> list[str]:
    """One line per requirement whose worst slack over a robust check is negative."""
    out = []
    for name, s in rv.worst_slack.items():
        if s < 0:
            w = rv.worst[name]
            v = next(x for x in w.verdicts if x.name == name)
            out.append(f"  {tag}: '{name}' {verb}: worst slack {s:.4g} {v.unit} at a "
                       f"{w.member.label} model ({v.detail})")
    return out


def soft_penalty(spec: Spec, val: Validation | None) -> float:
    """The soft requirements' weighted shortfalls beyond their back-off, in dB: what the
    multi-start adds to a validated start's objective to rank it."""
    if val is None:
        return 0.0
    # a shortfall within the NLP back-off is grid noise: the NLP met it on its grid
    soft = {r.name: r for r in spec.requirements if not r.hard}
    return sum(soft[v.name].weight * max(0.0, -v.slack - soft[v.name].backoff)
               for v in val.verdicts if v.name in soft)

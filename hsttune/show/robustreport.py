"""The robust verdict in design.json and report.md, beside the published designs.

Show layer: takes :class:`hsttune.judge.robust.RobustVerdict` records (the
judge's own sample of the set) and writes them; the published designs are
judged under the same set and the same seed for the side-by-side table.
"""

from __future__ import annotations

import numpy as np

from hsttune.judge.fmt import fmt, jsonable
from hsttune.judge.robust import RobustVerdict, robust_check
from hsttune.model.designs import published
from hsttune.model.uncertainty import UncertaintySet
from hsttune.spec.specfile import Spec


def robust_json(rv: RobustVerdict) -> dict:
    """design.json's ``robust`` section."""
    return {
        "ok": bool(rv.ok),
        "models_checked": rv.n_checked,
        "monte_carlo": {"samples": rv.n_samples, "met_all": rv.n_samples_ok, "seed": rv.seed,
                        "fraction": rv.fraction_ok},
        "unstable_models": rv.unstable,
        "delta_stable": [jsonable(x) for x in rv.delta_stable],
        "delta_margins": [jsonable(x) for x in rv.delta_margins],
        "mode_shift_tolerated": [jsonable(x) for x in rv.mode_shift],
        "worst": _worst_json(rv.worst, rv.worst_slack),
        **({"flown": {"ok": bool(rv.flown.ok), "models_checked": rv.flown.n_checked,
                      "monte_carlo": {"samples": rv.flown.n_samples,
                                      "met_all": rv.flown.n_samples_ok},
                      "unstable_models": rv.flown.unstable,
                      "worst": _worst_json(rv.flown.worst, rv.flown.worst_slack)}}
           if rv.flown is not None else {}),
    }


def _worst_json(worst: dict, slack: dict) -> dict:
    out = {}
    for name, s in slack.items():
        v = next(x for x in worst[name].verdicts if x.name == name)
        m = worst[name].member
        out[name] = {"slack": jsonable(s), "unit": v.unit, "member": m.label,
                     "where": {k: round(x, 6) for k, x in m.values.items()}, "detail": v.detail}
    return out


def _where(rv, name: str, uset: UncertaintySet) -> str:
    """The coordinates of the worst member that are off nominal, briefly."""
    m = rv.worst[name].member
    nom = uset.nominal().values
    # mode frequencies first (they make a coalesced or shifted member), then the
    # loop gain, modal gains and damping; within a kind the largest offset first
    rank = {"f_scale": 0, "delta": 1, "gain": 2, "zeta": 3}
    moved = sorted(((k, v) for k, v in m.values.items() if abs(v - nom.get(k, 0.0)) > 1e-9),
                   key=lambda kv: (rank.get(kv[0].split("[")[0], 4),
                                   -abs(kv[1] - nom.get(kv[0], 0.0))))
    txt = ", ".join(f"{k} {v:+.3g}" for k, v in moved[:4])
    return f"{m.label}: {txt}" + (" ..." if len(moved) > 4 else "") if txt else m.label


def _worst_rows(rv, uset: UncertaintySet) -> list[str]:
    """Table rows: per requirement its worst slack over the check, where, and the detail."""
    out = []
    for name, s in rv.worst_slack.items():
        v = next(x for x in rv.worst[name].verdicts if x.name == name)
        out.append(f"| {name} | {fmt(s)} {v.unit} | {_where(rv, name, uset)} | {v.detail} |")
    return out


def _pct(x: float) -> str:
    return f"{100 * x:+.1f} %" if np.isfinite(x) else "n/a (the nominal loop is unstable)"


def published_under_set(spec: Spec, uset: UncertaintySet) -> dict[str, RobustVerdict]:
    """The paper's classical and H-inf designs judged over the same set, same seed."""
    with np.errstate(all="ignore"):
        return {n: robust_check(spec, published(n), uset) for n in ("classical", "hinf")}


def robust_section(spec: Spec, rv: RobustVerdict, uset: UncertaintySet,
                   pubs: dict[str, RobustVerdict]) -> list[str]:
    """report.md lines: the set, the worst case per requirement, the sample, delta."""
    chk = spec.uncertainty.check
    lines = ["## Robustness over the uncertainty set (the judge's own sample)", "",
             "The set (`[uncertainty]`):", ""]
    lines += [f"- {d}" for d in uset.describe()]
    verdict = ("every robust requirement met on every model checked" if rv.ok
               else "NOT met on every model")
    lines += ["", f"Checked: the nominal model, the corners, the tuner's scenario models and "
                  f"{chk.samples} Monte-Carlo models drawn with the judge's seed {chk.seed} "
                  f"(the tuner's search uses seed {spec.uncertainty.search.seed}): "
                  f"{rv.n_checked} models, the coalescence members among them (modes of one "
                  "sign put on one frequency, where their peaks add; a random sample "
                  "almost never finds them). Each is judged exactly as the nominal design "
                  "(dense grid, crossings, closed-loop poles; peak torque from a 30 s "
                  "simulation plus the exact steady state); a roll-off band follows the modes; "
                  "requirements with `robust = false` are nominal only.", "",
              f"**Verdict: {verdict}**; "
              f"Monte-Carlo models meeting everything: **{rv.n_samples_ok} of {rv.n_samples}** "
              f"({100 * rv.fraction_ok:.1f} %); unstable models: {rv.unstable}.", "",
              "| requirement | worst slack | where | detail |", "|---|---|---|---|"]
    lines += _worst_rows(rv, uset)
    fs = rv.flown
    if fs is not None:
        lines += ["", f"**As flown** (the stored coefficients in the exact sampled-data loop of "
                      f"each member's plant; torque and the eq. (9) figures stay continuous): "
                      f"**{fs.n_samples_ok} of {fs.n_samples}** Monte-Carlo models meet every "
                      f"robust requirement; unstable: {fs.unstable} of {fs.n_checked}.", "",
                  "| requirement | worst slack as flown | where | detail |", "|---|---|---|---|"]
        lines += _worst_rows(fs, uset)
    lines += ["", "Loop-gain variation (exact, nominal mode shapes): "
                  f"stable for delta in [{fmt(rv.delta_stable[0])}, {fmt(rv.delta_stable[1])}]; "
                  f"margins requirement kept for delta in [{fmt(rv.delta_margins[0])}, "
                  f"{fmt(rv.delta_margins[1])}].", "",
              "Every mode frequency off by the same fraction (nominal damping and gains): "
              "stable, with every robust requirement the nominal model meets still met, "
              f"from {_pct(rv.mode_shift[0])} to {_pct(rv.mode_shift[1])}.", "",
              "### The published designs under the same set", "",
              "| design | MC models meeting all | unstable | worst margins slack | "
              "worst roll-off slack | worst attenuation slack | stable delta | mode shift kept |",
              "|---|---|---|---|---|---|---|---|"]
    rows = {"tuned": rv, **pubs}
    for n, r in rows.items():
        w = r.worst_slack
        lines.append(f"| {n} | {r.n_samples_ok} of {r.n_samples} ({100 * r.fraction_ok:.0f} %) | "
                     f"{r.unstable} | {fmt(w.get('margins', np.nan))} | "
                     f"{fmt(w.get('rolloff', np.nan))} | {fmt(w.get('attenuation', np.nan))} | "
                     f"[{fmt(r.delta_stable[0])}, {fmt(r.delta_stable[1])}] | "
                     f"{_pct(r.mode_shift[0])} .. {_pct(r.mode_shift[1])} |")
    return lines + [""]

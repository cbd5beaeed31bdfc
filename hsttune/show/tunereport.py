"""design.json, report.md and figures of a tuned design, beside the published ones.

Judge-and-show layer: takes a :class:`~hsttune.solve.tuner.TuneResult`'s data and
the independent analysis; never solves.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hsttune.judge.analysis import Metrics, analyze
from hsttune.model.blocks import Controller
from hsttune.model.designio import zpk_json
from hsttune.model.designs import published
from hsttune.model.loop import Loop
from hsttune.model.scenario import DISTURBANCE_HZ, Scenario
from hsttune.show.outputs import results_dir, write_json
from hsttune.judge.fmt import fmt
from hsttune.show.figserver import drawing
from hsttune.show.report import FigureData, figure_data, figure_jobs, metrics_table
from hsttune.show.coefficients import coefficients_csv, coefficients_header
from hsttune.show.robustreport import published_under_set, robust_json, robust_section


def paper_form(controller: Controller) -> list[tuple[str, str]]:
    """Each block's parameters in the paper's notation (rad/s as in eqs. 6-8, 14-16)."""
    rows = []
    tw = 2 * np.pi
    for b in controller.blocks:
        v = b.values
        if b.kind in ("pid", "pid_fir"):
            txt = f"Kp = {v['kp']:.4g}, Ki = {v['ki']:.4g}, Kd = {v['kd']:.4g}"
            if b.kind == "pid_fir":
                txt += f", FIR a = {v['fir_a']:.4g}"
        elif b.kind == "dipole":
            txt = (f"z = {tw * v['f_zero_hz']:.4g} rad/s ({v['f_zero_hz']:.4g} Hz), "
                   f"ζz = {v['zeta_zero']:.4g}; p = {tw * v['f_pole_hz']:.4g} rad/s")
        elif b.kind == "so2":
            txt = (f"z = {tw * v['f_zero_hz']:.4g} rad/s, ζz = {v['zeta_zero']:.4g}; "
                   f"p = {tw * v['f_pole_hz']:.4g} rad/s, ζp = {v['zeta_pole']:.4g}")
        elif b.kind == "lowpass2":
            txt = f"w = {tw * v['f_hz']:.4g} rad/s, ζ = {v['zeta']:.4g}"
        else:
            txt = "zeros/poles/gain"
        rows.append((f"{b.label} ({b.kind})", txt))
    return rows


def design_json(result) -> dict:
    """The design.json of a tune result (see README for the keys)."""
    spec, val = result.spec, result.validation
    return {
        # sha256 of the spec without [pareto]: editing the sweeps keeps a design current
        "spec": {"name": spec.name, "path": spec.path, "sha256": spec.design_sha256},
        "success": bool(result.success),
        "delay_model": spec.delay,
        "parameters": {k: float(v) for k, v in result.values.items()},
        # free parameters that ended at a bound (lmfit's flag): the bound may be what binds
        "at_bounds": spec.at_bounds(result.values),
        **({} if spec.scenario is None else {"scenario": spec.scenario.to_json()}),
        **({} if spec.is_hst else {"plant": {**spec.plant.to_json(), "delay": spec.delay,
                                             "sample_hz": (1.0 / spec.implementation.sample_s
                                                           if spec.plant.has_ss else None),
                                             "description": spec.plant_description}}),
        "controller": {
            "zpk": zpk_json(*result.controller.zpk()),
            "blocks": [{"kind": b.kind, "label": b.label, "values": b.values}
                       for b in result.controller.blocks],
            **({"discrete": result.flown.realization.to_json()} if result.flown else {}),
        },
        **({"flown": flown_json(result.flown)} if result.flown else {}),
        "objective": {"kind": spec.objective.kind, "label": spec.objective.label,
                      "value_db": float(val.objective_db)},
        "metrics": val.metrics.to_json(),
        "requirements": {
            v.name: {"met": bool(v.met), "hard": next(r.hard for r in spec.requirements
                                                      if r.name == v.name),
                     "worst_slack": float(v.slack), "unit": v.unit,
                     "worst_f_hz": None if not np.isfinite(v.f_hz) else float(v.f_hz),
                     "detail": v.detail}
            for v in val.verdicts},
        "solver": {k: (v if not isinstance(v, (np.floating, np.integer)) else v.item())
                   for k, v in result.stats.items()},
        **({"robust": robust_json(result.robust)} if result.robust is not None else {}),
        "starts": [{"index": s.index, "status": s.status, "iterations": s.iterations,
                    "rounds": s.rounds, "validated": s.validated,
                    "objective_db": None if not np.isfinite(s.objective_db) else s.objective_db,
                    "fault": s.fault, "relaxation_needed": s.relaxation}
                   for s in result.starts],
    }


GOAL_AXES = (
    ("phase_margin_deg", "phase margin (deg)", "larger", 1),
    ("gain_margin_db", "gain margin (dB)", "larger", 1),
    ("ms_db", "Ms (dB)", "smaller", -1),
    ("suppression_db", "10-16 Hz suppression (dB)", "no less", 0),
    ("peak_pointing_arcsec", "peak pointing error (arcsec)", "no worse", 0),
    ("settle_below_req_s", "time to stay below 0.007 arcsec (s)", "no worse", 0),
)


def goal_table(ours: Metrics, theirs: Metrics) -> tuple[str, bool]:
    """Does ``ours`` beat ``theirs`` on every axis at once?"""
    rows = ["| axis | ours | published classical | needed | met |", "|---|---|---|---|---|"]
    all_ok = abs(ours.bandwidth_hz - 1.5) <= 0.05
    for key, label, need, sign in GOAL_AXES:
        a, b = getattr(ours, key), getattr(theirs, key)
        if sign == 1:
            ok = a > b
        elif sign == -1:
            ok = a < b
        elif key == "suppression_db":
            ok = a >= b
        else:
            ok = a <= b
        all_ok &= bool(ok)
        rows.append(f"| {label} | {fmt(a)} | {fmt(b)} | {need} | {'yes' if ok else 'no'} |")
    rows.append(f"| bandwidth (Hz) | {fmt(ours.bandwidth_hz)} | {fmt(theirs.bandwidth_hz)} | "
                f"1.5 ± 0.05 | {'yes' if abs(ours.bandwidth_hz - 1.5) <= 0.05 else 'no'} |")
    return "\n".join(rows), all_ok


def write_tune_results(result, out: Path) -> None:
    """Write ``out/design.json``, ``report.md`` and figures atomically."""
    spec = result.spec
    if not spec.is_hst:  # another plant: no published HST designs, no eq. (9)
        from hsttune.show.plantreport import write_plant_results

        return write_plant_results(result, out, design_json(result), flown_json)
    sc, hz = spec.scenario, spec.disturbance_hz  # every loop is judged in the spec's
    # [scenario] (None: eq. (9)), attenuation at the spec's own disturbance frequencies
    pub = published_parts(spec.delay, sc, hz)
    m_pub = {n: pub.metrics[n] for n in ("classical", "hinf")}
    m_all = {f"tuned ({spec.name})": result.validation.metrics, **m_pub,
             "original": pub.metrics["original"]}
    data = {**figure_data({"tuned": Loop.of(result.controller, spec.delay, None, sc)}, sc),
            **pub.figures}
    margins = next((r for r in spec.requirements if r.kind == "margins"), None)
    excl = (margins.pm_deg, margins.gm_db) if margins else None
    with results_dir(out, "tune", spec.name, spec.path) as tmp:  # keeps pareto/ (pareto's)
        figs, jobs = figure_jobs(data, tmp, excl, sc, hz or DISTURBANCE_HZ)
        with drawing(jobs):  # on the command's helper, if any, while the rest is written
            write_json(tmp / "design.json", design_json(result))
            # seconds differ every run: kept apart, a re-tune leaves design.json as it was
            write_json(tmp / "timings.json", {k: float(v) for k, v in result.timings.items()})
            if result.flown is not None:
                real = result.flown.realization
                (tmp / "coefficients.csv").write_text(coefficients_csv(real))
                (tmp / "coefficients.h").write_text(coefficients_header(real, spec.name))
            (tmp / "report.md").write_text(_report_text(result, m_all, m_pub, figs))


@dataclass(frozen=True)
class PublishedParts:
    """The published designs (classical, hinf, original) as a tune's report shows them."""

    metrics: dict[str, Metrics]
    figures: dict[str, FigureData]


def published_parts(delay: str, sc: Scenario | None, hz: tuple[float, ...] | None
                    ) -> PublishedParts:
    """The published designs' metrics and figure data in a spec's delay model, [scenario]
    (None: eq. (9)) and disturbance frequencies (None: eq. (3)'s): independent of the
    tune."""
    ref = Loop.of(published("original"), delay, None, sc)
    loops = {n: Loop.of(published(n), delay, None, sc) for n in ("classical", "hinf")}
    metrics = {n: analyze(lp, ref, spec_hz=hz) for n, lp in loops.items()}
    metrics["original"] = analyze(ref, ref, spec_hz=hz)
    return PublishedParts(metrics, figure_data({**loops, "original": ref}, sc))


def flown_json(fc) -> dict:
    """design.json's ``flown`` section: the sampled-data judgement of the stored realization."""
    return {"metrics": fc.metrics.to_json(), "ok": bool(fc.ok),
            "requirements": {v.name: {"met": bool(v.met), "worst_slack": float(v.slack),
                                      "unit": v.unit, "detail": v.detail} for v in fc.verdicts},
            "warnings": list(fc.warnings)}


def flown_section(result) -> list[str]:
    """report.md: the design as flown beside the continuous `paper` model."""
    fc, m = result.flown, result.validation.metrics
    fm, im = fc.metrics, fc.realization.implementation
    rows = (("bandwidth (Hz)", m.bandwidth_hz, fm.bandwidth_hz),
            ("phase margin (deg)", m.phase_margin_deg, fm.phase_margin_deg),
            ("upper gain margin (dB)", m.gain_margin_db, fm.gain_margin_db),
            ("lower gain margin (dB)", m.lower_gain_margin_db, fm.lower_gain_margin_db),
            ("Ms (dB)", m.ms_db, fm.ms_db),
            ("10-16 Hz suppression (dB)", m.suppression_db, fm.suppression_db),
            *((f"attenuation ±2 % at {f} Hz (dB)", m.attenuation_db.get(f, np.nan),
               fm.attenuation_db.get(f, np.nan))
              for f in (list(m.attenuation_db) or ["0.12", "0.66"])),
            ("peak pointing error (arcsec)", m.peak_pointing_arcsec, fm.peak_pointing_arcsec),
            ("below 0.007 arcsec after (s)", m.settle_below_req_s, fm.settle_below_req_s),
            ("peak torque (N m)", m.peak_torque_nm, fm.peak_torque_nm))
    lines = ["## As flown: the stored 40 Hz realization in the exact sampled-data loop", "",
             f"K(z): {len(fc.realization.sections)} second-order sections in cascade "
             f"(`coefficients.csv`, `coefficients.h`, `design.json` `controller.discrete`), "
             f"{im.method} mapping per section, derivative `{im.derivative}`, {im.word} "
             f"coefficients as stored; plant discretized by ZOH (matrix exponential) with the "
             f"{1000 * im.compute_delay_s:g} ms computational delay as a fractional delay; "
             f"the {_sim(result.spec)} runs the continuous plant between samples.", ""]
    lines += [f"- {n}" for n in fc.realization.notes]
    lines += [f"- warning: {w}" for w in fc.warnings]
    tight = result.stats.get("flown_tightening") or {}
    if tight:
        lines.append("- sampled-data defect correction: the continuous NLP rows were tightened "
                     "(" + ", ".join(f"{k} {v:+.3g}" for k, v in tight.items()) + ") until the "
                     "realization met every hard requirement as flown")
    verdict = "every hard requirement met" if fc.ok else "NOT every hard requirement met"
    lines += ["", f"**As flown: {verdict}; "
                  f"closed loop {'stable' if fm.stable else 'UNSTABLE'} (max |z| "
                  f"{fm.max_abs_eig:.6f}).**", "",
              f"| quantity | continuous (`{result.spec.delay}` delay model) | as flown |",
              "|---|---|---|"]
    lines += [f"| {n} | {fmt(a)} | {fmt(b)} |" for n, a, b in rows]
    lines += ["", "| requirement | met as flown | worst slack | detail |", "|---|---|---|---|"]
    lines += [f"| {v.name} | {'yes' if v.met else 'NO'} | {v.slack:.4g} {v.unit} | {v.detail} |"
              for v in fc.verdicts]
    return lines + [""]


def bounds_section(spec, values: dict[str, float]) -> list[str]:
    """report.md: every free parameter with its bounds; those that ended at one flagged."""
    flags = spec.at_bounds(values)
    lines = ["", "## Parameters and their bounds", "",
             "| parameter | tuned | lower | upper | at a bound |", "|---|---|---|---|---|"]
    for p in spec.free:
        lines.append(f"| {p.name} | {values[p.name]:.6g} | {p.lower:g} | {p.upper:g} | "
                     f"{'**' + flags[p.name] + '**' if p.name in flags else '-'} |")
    if flags:
        lines += ["", f"{len(flags)} parameter(s) ended at a bound: the bound, not the "
                      "requirements, may be what holds them; widen it to see."]
    return lines


def _sim(spec) -> str:
    return "eq. (9) simulation" if spec.scenario is None else "[scenario] simulation"


def _report_text(result, m_all: dict, m_pub: dict, figs: list[str]) -> str:
    spec, val, st = result.spec, result.validation, result.stats
    lines = [
        f"# Tuned design: `{spec.name}`",
        "",
        f"{spec.description}",
        "",
        f"Spec `{spec.path}` (sha256 `{spec.design_sha256[:12]}` of its data without "
        f"`[pareto]`), delay model `{spec.delay}`. "
        f"Regenerate with `make tune SPEC={spec.name}`.",
        "",
        f"**Objective**: {spec.objective.label}. Ours: **{val.objective_db:.3f} dB**.",
    ]
    if spec.objective.kind == "min_wt":
        pub = 20 * np.log10(m_pub["hinf"].wt_hinf)
        lines.append(f"The published H∞ controller (eqs. 14-16) reaches {pub:.3f} dB on the same "
                     "quantity, evaluated by the same analysis.")
    lines += [
        "",
        f"Solver: {st['starts_validated']} of {st['starts_tried']} starts validated "
        f"(seed {st['seed']}"
        + (f"; at most {st['starts_planned']}, stopped when {spec.solver.agree} agreed on the best"
           if st.get("starts_planned", st["starts_tried"]) > st["starts_tried"] else "")
        + f"), {st['iterations']} solver iterations in all (SQP "
        f"{st.get('iterations_sqp', 0)}, Ipopt {st.get('iterations_ipopt', 0)}), "
        f"{st['refinement_rounds']} grid refinement rounds at most, "
        f"{st['grid_points']} NLP grid points ({st['grid_points_added']} added by refinement).",
        "",
        f"## Requirements (independent analysis: dense grid, poles, {_sim(spec)})",
        "",
        *([f"Time domain: the spec's [scenario], {spec.scenario.describe()}; the published "
           "designs' time figures below (metrics, time_response.png) are in the same scenario, "
           "not eq. (9).", ""] if spec.scenario is not None else []),
        "| requirement | hard | met | worst slack | at | detail |",
        "|---|---|---|---|---|---|",
    ]
    hard = {r.name: r.hard for r in spec.requirements}
    for v in val.verdicts:
        at = f"{v.f_hz:.4g} Hz" if np.isfinite(v.f_hz) else "-"
        lines.append(f"| {v.name} | {'hard' if hard[v.name] else 'soft'} | "
                     f"{'yes' if v.met else 'NO'} | {v.slack:.4g} {v.unit} | {at} | {v.detail} |")
    lines += [f"| closed-loop stable | hard | {'yes' if val.stable else 'NO'} | "
              f"max Re pole {val.metrics.max_pole_real:.4g} 1/s | - | "
              f"{val.metrics.n_poles} poles |", ""]
    lines += ["## Parameters in the paper's form", "",
              "| block | tuned | published classical (eqs. 7-8) | published H∞ (eqs. 14-16) |",
              "|---|---|---|---|"]
    cl = dict(paper_form(published("classical")))
    hi = dict(paper_form(published("hinf")))
    for name, txt in paper_form(result.controller):
        lines.append(f"| {name} | {txt} | {cl.get(name, '')} | {hi.get(name, '')} |")
    lines += bounds_section(spec, result.values)
    lines += ["", "## Metrics side by side", "", metrics_table(m_all), ""]
    if spec.name == "classical":
        tab, ok = goal_table(val.metrics, m_pub["classical"])
        lines += ["## Goal beyond the paper",
                  "",
                  "A design at the same 1.5 Hz bandwidth that beats the published classical "
                  "design on every axis at once.",
                  "",
                  tab,
                  "",
                  f"**Reached: {'yes' if ok else 'no'}.**",
                  ""]
    if result.flown is not None:
        lines += flown_section(result)
    if result.robust is not None:
        uset = spec.uncertainty.build(spec.plant)  # the set the tuner searched
        lines += robust_section(spec, result.robust, uset, published_under_set(spec, uset))
    lines += ["## Figures", ""] + [f"![{f}]({f})" for f in figs]
    return "\n".join(lines) + "\n"

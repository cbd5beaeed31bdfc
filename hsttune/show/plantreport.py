"""design.json, report.md and figures of a design tuned on a plant other than the HST.

The report speaks of the spec's plant alone: its description, delay model, sample
rate and disturbance frequencies; no published HST design, no eq. (9), no arcsec.
The comparison design is the spec's own initial controller.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hsttune.judge.analysis import analysis_grid_hz, analyze
from hsttune.judge.fmt import fmt
from hsttune.model.loop import Loop, OpenLoop
from hsttune.show.coefficients import coefficients_csv, coefficients_header
from hsttune.show.figserver import draw_figures
from hsttune.show.outputs import results_dir, write_json
from hsttune.show.report import METRIC_ROWS

# the HST report's loop rows, without the HST's own (suppression, W T, eq. 9)
ROWS = (("bandwidth_hz", "highest gain crossover (Hz)"),) + METRIC_ROWS[1:8]


def _table(m: dict) -> list[str]:
    names = list(m)
    out = ["| metric | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for key, label in ROWS:
        out.append(f"| {label} | " + " | ".join(fmt(getattr(m[n], key)) for n in names) + " |")
    for f in next(iter(m.values())).attenuation_db:
        out.append(f"| attenuation vs open loop, worst over ±2 % at {f} Hz (dB) | "
                   + " | ".join(fmt(m[n].attenuation_db.get(f, np.nan)) for n in names) + " |")
    out.append("| closed-loop stable | " + " | ".join(str(m[n].stable) for n in names) + " |")
    return out


def _flown(result) -> list[str]:
    fc, m = result.flown, result.validation.metrics
    fm, im = fc.metrics, fc.realization.implementation
    verdict = "every hard requirement met" if fc.ok else "NOT every hard requirement met"
    lines = [f"## As flown: K(z) at {1 / im.sample_s:g} Hz in the exact sampled-data loop", "",
             f"{len(fc.realization.sections)} second-order sections ({im.method} mapping, "
             f"{im.word} coefficients as stored, `coefficients.csv`/`.h`); the plant "
             f"discretized by ZOH with a {1000 * im.compute_delay_s:g} ms computational delay.",
             "", f"**As flown: {verdict}; closed loop "
             f"{'stable' if fm.stable else 'UNSTABLE'} (max |z| {fm.max_abs_eig:.6f}).**", "",
             f"| quantity | continuous (`{result.spec.delay}` delay) | as flown |", "|---|---|---|"]
    for key, label in ROWS[:5]:
        lines.append(f"| {label} | {fmt(getattr(m, key))} | {fmt(getattr(fm, key))} |")
    lines += ["", "| requirement | met as flown | worst slack | detail |", "|---|---|---|---|"]
    lines += [f"| {v.name} | {'yes' if v.met else 'NO'} | {v.slack:.4g} {v.unit} | {v.detail} |"
              for v in fc.verdicts]
    return lines + [""]


def _text(result, m_all: dict, figs: list[str]) -> str:
    from hsttune.show.tunereport import bounds_section, paper_form

    spec, val, st = result.spec, result.validation, result.stats
    lines = [f"# Tuned design: `{spec.name}`", "", spec.description, "",
             f"**Plant** ({getattr(spec.plant, 'kind', 'modal')}): "
             f"{spec.plant_description}. Delay model "
             f"`{spec.delay}`; " + (f"realization at {1 / spec.implementation.sample_s:g} Hz."
                                    if spec.plant.has_ss else "no realization (data)."), ""]
    if not spec.plant.has_ss:
        lines += ["The plant is **measured frequency-response data**: between its points the "
                  "response is interpolated linearly in log f (log magnitude and unwrapped "
                  "phase), never extrapolated; closed-loop stability is the Nyquist count "
                  f"against the stated {spec.plant.unstable_poles} open-loop unstable poles; "
                  "there are no poles, no time response and no realization judged as flown.", ""]
    lines += [f"Spec `{spec.path}` (sha256 `{spec.design_sha256[:12]}` of its data without "
              f"`[pareto]`). Regenerate with `hsttune tune {spec.path}`.", "",
              f"**Objective**: {spec.objective.label}. Ours: **{val.objective_db:.3f} dB**.", "",
              f"Solver: {st['starts_validated']} of {st['starts_tried']} starts validated "
              f"(seed {st['seed']}), {st['iterations']} solver iterations, "
              f"{st['grid_points']} NLP grid points.", ""]
    if spec.scenario is not None:
        lines += [f"**Scenario**: {spec.scenario.describe()} (exact simulation; the "
                  "`transient` row of the NLP is its Parseval energy).", ""]
    lines += [f"- warning: {w}" for w in spec.warnings]
    lines += ["## Requirements (independent analysis: dense grid, closed-loop poles"
              + (", the [scenario]'s simulation)" if spec.scenario is not None else ")"), "",
              "| requirement | hard | met | worst slack | at | detail |",
              "|---|---|---|---|---|---|"]
    hard = {r.name: r.hard for r in spec.requirements}
    for v in val.verdicts:
        at = f"{v.f_hz:.4g} Hz" if np.isfinite(v.f_hz) else "-"
        lines.append(f"| {v.name} | {'hard' if hard[v.name] else 'soft'} | "
                     f"{'yes' if v.met else 'NO'} | {v.slack:.4g} {v.unit} | {at} | {v.detail} |")
    m = val.metrics
    how = (f"max Re pole {m.max_pole_real:.4g} 1/s | - | {m.n_poles} poles" if spec.plant.has_ss
           else "Nyquist count | - | " + "; ".join(m.notes))
    lines += [f"| closed-loop stable | hard | {'yes' if val.stable else 'NO'} | {how} |", ""]
    lines += ["## Controller", "", "| block | tuned | initial (spec) |", "|---|---|---|"]
    init = dict(paper_form(spec.controller()))
    for name, txt in paper_form(result.controller):
        lines.append(f"| {name} | {txt} | {init.get(name, '')} |")
    lines += bounds_section(spec, result.values)
    lines += ["", "## Metrics", ""] + _table(m_all) + [""]
    if result.flown is not None:
        lines += _flown(result)
    lines += ["## Figures", ""] + [f"![{f}]({f})" for f in figs]
    return "\n".join(lines) + "\n"


def _time_job(spec, loops: dict, tmp: Path) -> tuple:
    from hsttune.judge.analysis import TimeResponse
    from hsttune.judge.timeresponse import scenario_response

    sc = spec.scenario
    trs = {}
    for name, lp in loops.items():
        r = scenario_response(lp, sc)
        trs[name] = TimeResponse(r.t_s, r.error, r.u, r.input)
    what = "y" if sc.input == "disturbance" else "e = r - y"
    thr = next((q.threshold for q in spec.requirements if q.kind == "settling"), None)
    return ("time_responses", (trs, tmp / "time_response.png", sc.duration_s,
                               (f"{what} (plant units)", "u (plant units)",
                                f"[scenario]: a {sc.kind} at the {sc.input}"),
                               thr), {})


def write_plant_results(result, out: Path, design: dict, flown_json) -> None:
    """Write ``out/design.json``, ``report.md`` and figures atomically."""
    spec = result.spec
    loop = Loop.of(result.controller, spec.delay, spec.plant)
    start = Loop.of(spec.controller(), spec.delay, spec.plant)
    ref = OpenLoop(spec.plant)
    m_all = {f"tuned ({spec.name})": result.validation.metrics,
             "initial (spec)": analyze(start, ref, simulate=False, spec_hz=spec.disturbance_hz)}
    with results_dir(out, "tune", spec.name, spec.path) as tmp:
        if result.flown is not None:
            (tmp / "coefficients.csv").write_text(coefficients_csv(result.flown.realization))
            (tmp / "coefficients.h").write_text(coefficients_header(result.flown.realization,
                                                                    spec.name))
        write_json(tmp / "design.json", design)
        write_json(tmp / "timings.json", {k: float(v) for k, v in result.timings.items()})
        figs = write_plant_figures(spec, {"tuned": loop, "initial": start}, tmp)
        (tmp / "report.md").write_text(_text(result, m_all, figs))


def write_plant_figures(spec, loops: dict[str, Loop], tmp: Path) -> list[str]:
    """The figures of a plant that is not the HST (its own frequency range and units;
    the open loop's y/d; the spec's [scenario] when it has one): the file names."""
    figs, jobs = plant_figure_jobs(spec, loops, tmp)
    draw_figures(jobs)  # on the command's helper, if any (hsttune.show.figserver)
    return figs


def plant_figure_jobs(spec, loops: dict[str, Loop], tmp: Path) -> tuple[list[str], list]:
    """:func:`write_plant_figures`' file names and figure jobs, not drawn."""
    lo, hi = spec.plant.f_range_hz
    curves_l, curves_d = {}, {}
    for name, lp in loops.items():
        f = analysis_grid_hz(lp, n_log=3000, n_per_resonance=41)
        r = lp.responses(f)
        curves_l[name], curves_d[name] = (f, r["L"]), (f, r["theta_d"])
    f = next(iter(curves_d.values()))[0]
    curves_d["open loop"] = (f, OpenLoop(spec.plant).responses(f)["theta_d"])
    margins = next((q for q in spec.requirements if q.kind == "margins"), None)
    jobs = [("bode_loop", (curves_l, tmp / "bode_loop.png"),
             {"band_hz": None, "xlim": (lo, hi), "ylim": None}),
            ("disturbance_response", (curves_d, tmp / "disturbance_response.png"),
             {"lines_hz": spec.disturbance_hz or (), "scale": 1.0,
              "ylabel": "|y/d| (dB, plant units)", "title": "Disturbance to output",
              "xlim": (lo, hi), "ylim": None}),
            ("nichols", (curves_l, tmp / "nichols.png",
                         (margins.pm_deg, margins.gm_db) if margins else None), {})]
    figs = ["bode_loop.png", "disturbance_response.png", "nichols.png"]
    if spec.scenario is not None:
        jobs.append(_time_job(spec, loops, tmp))
        figs.append("time_response.png")
    return figs, jobs

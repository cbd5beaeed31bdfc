"""Pareto outputs: per sweep JSON, CSV and figure, the knee design, and the README.

Show layer: data in, files out; ``run_cli`` is ``hsttune pareto``.
"""

from __future__ import annotations

import csv
import time
from pathlib import Path
from typing import Any

import numpy as np

from hsttune.judge.analysis import Metrics, published_metrics
from hsttune.judge.fmt import fmt
from hsttune.judge.front import (ON_FRONT_REL, Front, Placement, Solve, make_front, metric,
                                 place, published_fails, xy_of)
from hsttune.model.designs import published
from hsttune.model.loop import Loop
from hsttune.show.outputs import OutError, preflight, results_dir, say, write_json
from hsttune.show.figserver import draw_figures
from hsttune.show.plantreport import plant_figure_jobs
from hsttune.show.report import figure_data, figure_jobs
from hsttune.show.tunereport import design_json
from hsttune.solve.sweeps import solve_sweeps
from hsttune.spec.reader import SpecError
from hsttune.spec.specfile import Spec, load_spec
from hsttune.spec.sweeps import Sweep, parse_pareto

# --------------------------------------------------------------------------
# output: OUT/pareto/{<sweep>.json, <sweep>.csv, <sweep>.png, knee-<sweep>/, README.md}
# --------------------------------------------------------------------------

def point_json(sweep: Sweep, s: Solve) -> dict:
    """design.json of the point (``design_json``) plus its place in the sweep."""
    d = design_json(s.result)
    x, y = xy_of(sweep, s.result.validation.metrics, s.value)
    d["pareto"] = {"sweep": sweep.name, "bound": sweep.bound, "value": s.value,
                   "objective": sweep.objective, "x": {"metric": sweep.x.metric, "value": _j(x)},
                   "y": {"metric": sweep.y.metric, "value": _j(y)}, "how": s.how,
                   "shared": s.shared, "time_s": s.time_s, "attempts": s.attempts}
    return d


def _j(x: float) -> float | str | None:
    if np.isnan(x):
        return None
    return float(x) if np.isfinite(x) else ("inf" if x > 0 else "-inf")


def sweep_json(fr: Front, pubs: dict[str, Metrics], places: dict[str, Placement],
               fails: dict[str, list[str]]) -> dict:
    sw = fr.sweep
    front = fr.front()
    return {
        "sweep": {"name": sw.name, "title": sw.title, "bound": sw.bound, "values": list(sw.values),
                  "objective": sw.objective,
                  "x": {"metric": sw.x.metric, "better": sw.x.better, "label": sw.x.label},
                  "y": {"metric": sw.y.metric, "better": sw.y.better, "label": sw.y.label}},
        "points": [point_json(sw, s) for s in front],
        "knee": fr.knee if front else None,
        "knee_bulge": fr.bulge,
        "dominated": [point_json(sw, s) for s in fr.dominated()],
        "duplicates": [{"value": s.value, "same_design_as": v, "how": s.how}
                       for s, v in fr.duplicates()],
        "dropped": [{"value": s.value, "how": s.how, "attempts": s.attempts, "failure": s.failure,
                     "time_s": s.time_s} for s in fr.dropped()],
        "published": {n: {"x": _j(xy_of(sw, m)[0]), "y": _j(xy_of(sw, m)[1]),
                          "status": places[n].status, "dy": _j(places[n].dy),
                          "dx": _j(places[n].dx), "text": places[n].text,
                          "fails_other_requirements": fails[n]} for n, m in pubs.items()},
    }


def _flat(prefix: str, v: Any, row: dict) -> None:
    if isinstance(v, dict):
        for k, x in v.items():
            _flat(f"{prefix}[{k}]", x, row)
    elif not isinstance(v, list):
        row[prefix] = v


def csv_rows(fr: Front) -> list[dict]:
    """One row per validated point: swept value, front flag, every scalar metric, parameters."""
    sw, rows = fr.sweep, []
    knee = fr.front()[fr.knee] if fr.front() else None
    on = {id(s) for s in fr.front()}
    dup = {id(s): v for s, v in fr.duplicates()}
    for s in fr.validated():
        m = s.result.validation.metrics
        x, y = xy_of(sw, m, s.value)
        row = {"sweep": sw.name, "bound": sw.bound, "value": s.value, "on_front": id(s) in on,
               "knee": s is knee, "same_design_as": dup.get(id(s), ""), "how": s.how,
               "shared": s.shared,
               "time_s": round(s.time_s, 3),
               "x_" + sw.x.metric: x, "y_" + sw.y.metric: y,
               "objective_db": s.result.validation.objective_db}
        for k, v in m.to_json().items():
            _flat(k, v, row)
        row["attenuation_worst_db"] = metric(m, "attenuation_worst_db")
        rv = s.result.robust
        if rv is not None:  # the point's own set, the judge's own sample
            row.update({"robust_ok": rv.ok, "robust_mc_met": rv.n_samples_ok,
                        "robust_mc_samples": rv.n_samples,
                        "robust_flown_mc_met": rv.flown.n_samples_ok if rv.flown else None})
        row.update({f"param[{k}]": v for k, v in s.result.values.items()})
        rows.append(row)
    return rows


def write_csv(path: Path, rows: list[dict]) -> None:
    cols: list[str] = []
    for r in rows:
        cols += [k for k in r if k not in cols]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        w.writerows(rows)


def write_pareto(spec: Spec, fronts: list[Front], out: Path, timing: dict) -> None:
    """Everything under ``OUT/pareto``, atomically (:func:`~hsttune.show.outputs.results_dir`)."""
    hst = spec.plant.is_hst  # the published designs are the HST's: compared on it only
    pubs = published_metrics(spec.delay, ("classical", "hinf")) if hst else {}
    rows, jobs = [], []  # every figure drawn at the end, on forked workers (figserver)
    margins = next((q for q in spec.requirements if q.kind == "margins"), None)
    # the published designs' figure data, the same in every knee folder: computed once
    ref = figure_data({n: Loop.of(published(n), spec.delay)
                       for n in ("classical", "hinf", "original")}) if hst else {}
    with results_dir(out, "pareto", spec.name, spec.path) as tmp:
        for fr in fronts:
            sw, front = fr.sweep, fr.front()
            fxy = np.array([xy_of(sw, s.result.validation.metrics, s.value) for s in front])
            places = {n: place(sw, fxy, xy_of(sw, m)) for n, m in pubs.items()}
            fails = published_fails(spec, sw) if hst else {}
            write_json(tmp / f"{sw.name}.json", sweep_json(fr, pubs, places, fails))
            write_csv(tmp / f"{sw.name}.csv", csv_rows(fr))
            jobs.append(("plot_front", (tmp / f"{sw.name}.png", fr, pubs), {}))
            knee = front[fr.knee]
            kd = tmp / f"knee-{sw.name}"
            kd.mkdir()
            write_json(kd / "design.json", point_json(sw, knee))
            if hst:
                data = {**figure_data({"knee": Loop.of(knee.result.controller, spec.delay)}),
                        **ref}
                jobs += figure_jobs(data, kd, (margins.pm_deg, margins.gm_db)
                                    if margins else None)[1]
            else:
                jobs += plant_figure_jobs(spec, {
                    "knee": Loop.of(knee.result.controller, spec.delay, spec.plant),
                    "initial": Loop.of(spec.controller(), spec.delay, spec.plant)}, kd)[1]
            rows.append((fr, places, fails, pubs))
        draw_figures(jobs)
        (tmp / "README.md").write_text(readme_text(spec, rows, timing))


def _counts(fr: Front) -> str:
    return (f"{len(fr.solves)} solved, {len(fr.validated())} validated, "
            f"{len(fr.dropped())} dropped; of the validated, {len(fr.duplicates())} repeat the "
            f"design of another value, {len(fr.dominated())} are dominated (removed), "
            f"**{len(fr.front())} on the front**")


def _timing(fr: Front) -> str:
    by: dict[str, list[float]] = {}
    own = [s for s in fr.solves if not s.shared]
    for s in own:
        by.setdefault(s.how, []).append(s.time_s)
    tot = sum(s.time_s for s in own)
    parts = [f"{h} {len(t)} × {np.mean(t):.1f} s" for h, t in sorted(by.items())]
    shared = len(fr.solves) - len(own)
    if not own:
        return f"none of its own: all {shared} solves shared with an earlier sweep"
    return (f"{tot:.0f} s for {len(own)} solves, {tot / max(len(own), 1):.1f} s per point "
            f"({', '.join(parts)})"
            + (f"; {shared} shared with an earlier sweep" if shared else ""))


def _ranges(front: list[Solve]) -> str:
    """Min-max of the figures a reader checks, over the front's designs."""
    out = []
    for key, label, unit, f in (("phase_margin_deg", "PM", " deg", ".1f"),
                                ("gain_margin_db", "GM", " dB", ".2f"),
                                ("ms_db", "Ms", " dB", ".2f"),
                                ("suppression_db", "10-16 Hz suppression", " dB", ".1f"),
                                ("peak_pointing_arcsec", "eq. (9) peak error", " arcsec", ".4f"),
                                ("settle_below_req_s", "below 0.007 arcsec after", " s", ".1f")):
        v = [metric(s.result.validation.metrics, key) for s in front]
        if not np.any(np.isfinite(v)):  # not this plant's figure (eq. (9) off the HST)
            continue
        out.append(f"{label} {np.nanmin(v):{f}}-{np.nanmax(v):{f}}{unit}")
    return ", ".join(out)


def readme_text(spec: Spec, rows: list, timing: dict) -> str:
    hst = spec.plant.is_hst
    lines = [
        f"# Pareto fronts of `{spec.name}`",
        "",
        (f"Spec `{spec.path}` (sha256 `{spec.sha256[:12]}`), `[pareto]` section. "
        f"Regenerate with `make pareto SPEC={spec.name}` "
        f"({timing['total_s']:.0f} s on the machine that wrote this, "
        f"{timing['solves']} distinct solves)."),
        "",
        ("**How to read a front.** Each point is one validated design: the best the optimizer "
         "found for one value of the swept bound. Along the front one objective can only be "
         "bought with the other; a design off the front toward the *better* corner (legend, "
         "arrow) does not exist among the points found, one toward the worse corner is "
         "dominated: some front design is at least as good on both axes. The knee is where "
         "the trade turns steep"
         + ("; the published designs are marked for comparison." if hst else ".")),
        "",
        ("Each sweep is the epsilon-constraint method: the swept bound, made hard, is set to "
         "each value in turn and the objective is minimized under it and every other hard "
         "requirement (the spec's soft goals are dropped unless `keep_soft`). Each point "
         "starts from its solved neighbour, falls back to the spec's multi-start, and counts "
         "only if the independent analysis validates it (dense grid, closed-loop poles"
         + (", eq. (9) simulation" if hst else "") + "). A design reached at several values "
         "counts once; dominated points are removed from the front; values no design was "
         "validated for are dropped and counted. `how`: anchor = first point, multi-start; "
         "warm = a start from the neighbour (with the sweep's `starts` > 1, plus spread "
         "starts); fallback = multi-start after a failed warm start (stopped after its first "
         "starts when they and the warm start all end infeasible short of the same "
         "requirement: *proven infeasible*); relaxation = dropped without a multi-start: "
         "the warm start's NLP was infeasible, and the least relaxation of the swept bound "
         "alone, searched from the neighbour and from two other validated designs of the "
         "sweep, is positive from each (*proven infeasible*, by how much named); relaxed = "
         "tuned from the design at which that relaxation reached zero; repair = re-solved from "
         "a better neighbour; inherited = a tighter point's design, better than the re-solve "
         "and validated against this value's spec; skipped = not solved, tighter than a "
         "value proven infeasible."),
        "",
    ]
    if hst:
        lines += [
            (f"A published design is *on* the front when it lies within {100 * ON_FRONT_REL:g} "
             "% of the front's span of it (piecewise linear between points), *inside* when the "
             "front does better (it is dominated), *outside* when it does better than the "
             "front. Its last column lists the requirements of the sweep's problem it does "
             "not meet itself."),
            ""]
    for fr, places, fails, pubs in rows:
        sw, front = fr.sweep, fr.front()
        kn = front[fr.knee]
        kx, ky = xy_of(sw, kn.result.validation.metrics, kn.value)
        lines += [
            f"## `{sw.name}`: {sw.title}",
            "",
            (f"Swept `{sw.bound}` over {fmt(sw.values[0])} … {fmt(sw.values[-1])} "
            f"({len(sw.values)} values), minimizing `{sw.objective}`. Front: **{sw.y.label}, "
            f"{sw.y.better} is better** against **{sw.x.label}, {sw.x.better} is better**."),
            "",
            (f"Points: {_counts(fr)}. Time: {_timing(fr)}."),
            "",
            f"![{sw.name}.png]({sw.name}.png)",
            "",
            f"Along the front: {_ranges(front)}.",
            "",
        ]
        if pubs:
            lines += ["| published design | " + sw.x.metric + " | " + sw.y.metric +
                      " | position | by how much | fails other requirements of this sweep |",
                      "|---|---|---|---|---|---|"]
        for n, m in pubs.items():
            px, py = xy_of(sw, m)
            p = places[n]
            lines.append(f"| {n} | {fmt(px)} | {fmt(py)} | **{p.status}** | {p.text} | "
                         f"{'; '.join(fails[n]) or 'none'} |")
        lines += [
            "",
            (f"Knee (farthest from the chord joining the front's ends toward the better corner, "
             f"both axes normalized to the front's span; bulge {fr.bulge:.3f}"
             + (", i.e. no clear knee: the front is nearly straight" if fr.bulge < 0.05 else "")
             + f"): `{sw.bound}` = {kn.value:.4g}, {sw.x.metric} = {fmt(kx)}, "
             f"{sw.y.metric} = {fmt(ky)}; exported as "
             f"[`knee-{sw.name}/design.json`](knee-{sw.name}/design.json) with figures."),
            "",
            (f"| {sw.bound} | {sw.x.metric} | {sw.y.metric} | PM (deg) | GM (dB) | "
             "bandwidth (Hz) | " + ("suppression (dB) | peak error (arcsec) | settle (s) | "
                                    if hst else "") + "how |"),
            "|---|---|---|---|---|---|---|" + ("---|---|---|" if hst else ""),
        ]
        blank = "| | | | | | | |" if hst else "| | | | |"  # empty cells up to `how`
        for s in front:
            m = s.result.validation.metrics
            x, y = xy_of(sw, m, s.value)
            hst_cols = (f"{m.suppression_db:.2f} | {m.peak_pointing_arcsec:.4f} | "
                        f"{m.settle_below_req_s:.2f} | " if hst else "")
            lines.append(f"| {s.value:.4g} | {fmt(x)} | {fmt(y)} | {m.phase_margin_deg:.2f} | "
                         f"{m.gain_margin_db:.2f} | {m.bandwidth_hz:.4f} | {hst_cols}"
                         f"{s.how}{' (shared)' * s.shared} |")
        for s, v in fr.duplicates():
            lines.append(f"| {s.value:.4g} | same design as {v:.4g} {blank} {s.how} |")
        for s in fr.dropped():
            lines.append(f"| {s.value:.4g} | dropped {blank} {s.failure} |")
        lines.append("")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------
# command line
# --------------------------------------------------------------------------

def run_cli(spec_path: str, out: Path | None, on_event=None) -> int:
    """``hsttune pareto SPEC.toml``: solve every sweep, write ``OUT/pareto/``.

    Exit status 0; 1 when a sweep produced no validated point (existing
    results are left as they were); 2 for a bad spec, [pareto] section or ``--out``.
    """
    try:
        spec = load_spec(spec_path)
        ps = parse_pareto(spec)
    except SpecError as e:
        say(str(e), err=True)
        return 2
    out = Path(out) if out is not None else Path("results") / spec.name
    try:
        with preflight(out, "pareto", spec.name, spec.path):  # before any solving
            return _sweep_and_write(spec_path, spec, ps, out, on_event)
    except OutError as e:
        say(str(e), err=True)
        return 2


def _sweep_and_write(spec_path: str, spec: Spec, ps, out: Path, on_event) -> int:
    t0 = time.perf_counter()
    fronts, lines = [], []
    solved, n_solves = solve_sweeps(spec, list(ps.sweeps), ps.fallback_starts, on_event)
    for sw, sols in zip(ps.sweeps, solved):
        fr = make_front(sw, sols)
        fronts.append(fr)
        lines.append(f"{sw.name}: {_counts(fr).replace('**', '')} "
                     f"({sum(s.time_s for s in sols if not s.shared):.1f} s of solves)")
    empty = [f.sweep.name for f in fronts if not f.validated()]
    if empty:
        for line in lines:
            say(line)
        say(f"{spec_path}: sweep(s) {', '.join(empty)} produced no validated point; "
            f"{out}/pareto/ left as it was", err=True)
        return 1
    timing = {"total_s": time.perf_counter() - t0, "solves": n_solves}
    write_pareto(spec, fronts, out, timing)  # written before anything is printed
    for line in lines:
        say(line)
    say(f"wrote {out}/pareto/ ({timing['total_s']:.0f} s in all, {n_solves} distinct solves)")
    return 0

"""The reproduction of the paper's figures, and the published-designs report.

Data in (metrics from :mod:`hsttune.judge.analysis`), markdown and figures out.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hsttune.judge.analysis import (Metrics, TimeResponse, analysis_grid_hz, published_metrics,
                                   time_response)
from hsttune.judge.timeresponse import scenario_response
from hsttune.model.scenario import DISTURBANCE_HZ
from hsttune.judge.fmt import fmt
from hsttune.model.designs import FIR_A, PUBLISHED, published
from hsttune.model.loop import Loop
from hsttune.show.figserver import draw_figures
from hsttune.show.outputs import results_dir, write_json


@dataclass(frozen=True)
class Check:
    """One figure the paper reports: its value, ours, and the tolerance."""

    design: str
    quantity: str
    paper: str
    ours: float
    lo: float
    hi: float
    source: str

    @property
    def ok(self) -> bool:
        return bool(self.lo <= self.ours <= self.hi)

    @property
    def tolerance(self) -> str:
        if np.isinf(self.hi):
            return f">= {self.lo:g}"
        if np.isinf(self.lo):
            return f"<= {self.hi:g}"
        return f"[{self.lo:g}, {self.hi:g}]"


def _att(m: Metrics, f: str) -> float:
    v = m.attenuation_exact_db[f]
    return float("inf") if v == "inf" else float(v)


def reproduction_checks(m: dict[str, Metrics]) -> list[Check]:
    """Every figure the paper reports, with the tolerance of the foundation issue."""
    inf = float("inf")
    o, c, cp, h = m["original"], m["classical"], m["classical-pid"], m["hinf"]
    rows = [
        Check("original", "bandwidth (Hz)", "1.03", o.bandwidth_hz, 0.98, 1.08, "Sec. II, Fig. 3"),
        Check("original", "13.2 Hz mode loop peak (dB)", "-2.3", o.mode_peaks_db["13.201"],
              -2.6, -2.0, "Sec. II"),
        Check("original", "peak pointing jitter (arcsec)", "0.1", o.peak_pointing_arcsec,
              0.07, 0.13, "Sec. II"),
        Check("classical-pid", "bandwidth (Hz)", "1.5", cp.bandwidth_hz, 1.44, 1.56, "Sec. III"),
        Check("classical-pid", "phase margin (deg)", ">= 20",
              cp.phase_margin_deg, 20, inf, "Sec. III"),
        Check("classical-pid", "gain margin (dB)", ">= 5", cp.gain_margin_db, 5, inf, "Sec. III"),
        Check("classical-pid", "14 Hz suppression (dB)", "< 6 (phase-stabilized)",
              cp.suppression_db, -inf, 6, "Sec. III"),
        Check("classical-pid", "closed-loop stable (1 = yes)", "stable", float(cp.stable), 1, 1,
              "Sec. III"),
    ]
    for name, mm, pm, gm, sup, src in (("classical", c, 38, 7.1, 12, "Sec. III, Figs. 4-6"),
                                       ("hinf", h, 37, 5.1, 21, "Sec. IV, Figs. 7-9")):
        rows += [
            Check(name, "bandwidth (Hz)", "1.5", mm.bandwidth_hz, 1.45, 1.55, src),
            Check(name, "phase margin (deg)", f"{pm}",
                  mm.phase_margin_deg, pm - 1.5, pm + 1.5, src),
            Check(name, "gain margin (dB)", f"{gm}", mm.gain_margin_db, gm - 0.4, gm + 0.4, src),
            Check(name, "14 Hz suppression (dB)", f"{sup}",
                  mm.suppression_db, sup - 1.5, sup + 1.5, src),
            Check(name, "attenuation vs original at 0.12 Hz (dB)", "40",
                  _att(mm, "0.12"), 40, inf, src),
            Check(name, "attenuation vs original at 0.66 Hz (dB)", "40",
                  _att(mm, "0.66"), 40, inf, src),
            Check(name, "peak torque (N m)", "< 2.5", mm.peak_torque_nm, 0, 2.5, src),
            Check(name, "closed-loop stable (1 = yes)", "stable", float(mm.stable), 1, 1, src),
        ]
    return rows


def checks_table(rows: list[Check]) -> str:
    out = ["| design | quantity | paper | ours | tolerance | result | source |",
           "|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r.design} | {r.quantity} | {r.paper} | {fmt(r.ours)} | {r.tolerance} | "
                   f"{'pass' if r.ok else 'FAIL'} | {r.source} |")
    return "\n".join(out)


METRIC_ROWS = (
    ("bandwidth_hz", "bandwidth (Hz)"),
    ("phase_margin_deg", "phase margin (deg)"),
    ("gain_margin_db", "upper gain margin (dB)"),
    ("lower_gain_margin_db", "lower gain margin (dB)"),
    ("ms_db", "Ms (dB)"),
    ("mt_db", "Mt (dB)"),
    ("disk_gain_margin_db", "disk gain margin (dB)"),
    ("disk_phase_margin_deg", "disk phase margin (deg)"),
    ("suppression_db", "10-16 Hz suppression (dB)"),
    ("wt_hinf", "‖W T‖∞, W of eq. (13)"),
    ("peak_pointing_arcsec", "peak pointing error (arcsec)"),
    ("residual_after_150s_arcsec", "residual after 150 s (arcsec)"),
    ("settle_below_req_s", "stays below 0.007 arcsec after (s)"),
    ("peak_torque_nm", "peak torque (N m)"),
    ("max_pole_real", "slowest closed-loop pole, Re (1/s)"),
)


def metrics_table(m: dict[str, Metrics]) -> str:
    names = list(m)
    out = ["| metric | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for key, label in METRIC_ROWS:
        out.append(f"| {label} | " + " | ".join(fmt(getattr(m[n], key)) for n in names) + " |")
    keys = list(dict.fromkeys(k for n in names for k in m[n].attenuation_db)) or ["0.12", "0.66"]
    for f in keys:  # the spec's disturbance frequencies (eq. (3)'s on the HST by default)
        out.append(f"| attenuation vs original, worst over ±2 % at {f} Hz (dB) | "
                   + " | ".join(fmt(m[n].attenuation_db.get(f, float("nan"))) for n in names)
                   + " |")
        out.append(f"| attenuation vs original, exactly at {f} Hz (dB) | "
                   + " | ".join(fmt(m[n].attenuation_exact_db.get(f, float("nan"))) for n in names)
                   + " |")
    out.append("| stable | " + " | ".join(str(m[n].stable) for n in names) + " |")
    return "\n".join(out)


def write_figures(loops: dict[str, Loop], out: Path, exclusion=None, scenario=None,
                  lines_hz=DISTURBANCE_HZ) -> list[str]:
    """Figs. 3-9 analogues for a set of loops; returns the file names.  ``scenario``: the
    spec's [scenario] instead of eq. (9) in time_response.png; ``lines_hz``: the spec's
    disturbance frequencies (eq. (3)'s by default) on disturbance_response.png."""
    names, jobs = figure_jobs(figure_data(loops, scenario), out, exclusion, scenario, lines_hz)
    draw_figures(jobs)
    return names


EQ9_SHOWN_S = 60.0  # time_response.png shows eq. (9)'s first minute


@dataclass(frozen=True)
class FigureData:
    """What the figures draw of one loop: L and theta/d on its analysis grid, and its time
    response (eq. (9), or the spec's [scenario]) as far as time_response.png shows it."""

    f_hz: np.ndarray
    loop: np.ndarray
    theta_d: np.ndarray
    time: TimeResponse


def figure_data(loops: dict[str, Loop], scenario=None) -> dict[str, FigureData]:
    """:class:`FigureData` per loop (``scenario``: the spec's [scenario], else eq. (9))."""
    data = {}
    for name, loop in loops.items():
        f = analysis_grid_hz(loop, n_log=3000, n_per_resonance=41)
        r = loop.responses(f)
        if scenario is None:
            tr, shown = time_response(loop), EQ9_SHOWN_S
        else:
            sr = scenario_response(loop, scenario)
            tr, shown = TimeResponse(sr.t_s, sr.error, sr.u, sr.input), scenario.duration_s
        sel = tr.t_s <= shown  # the figure's own selection: what it draws is unchanged
        tr = TimeResponse(tr.t_s[sel], tr.theta_arcsec[sel], tr.torque_nm[sel],
                          tr.disturbance_nm[sel])
        data[name] = FigureData(f, r["L"], r["theta_d"], tr)
    return data


def figure_jobs(data: dict[str, FigureData], out: Path, exclusion=None, scenario=None,
                lines_hz=DISTURBANCE_HZ) -> tuple[list[str], list]:
    """:func:`write_figures`' figures of ``data`` (in its order), as jobs for
    :mod:`hsttune.show.figserver` (drawn on its warm helper if the command started one,
    else one per forked worker; the same bytes as drawn here: tested), and their names."""
    curves_l = {n: (d.f_hz, d.loop) for n, d in data.items()}
    curves_td = {n: (d.f_hz, d.theta_d) for n, d in data.items()}
    trs = {n: d.time for n, d in data.items()}
    tr_args = ((EQ9_SHOWN_S,) if scenario is None else
               (scenario.duration_s, ("θ (arcsec)", "u (N·m)",
                                      f"[scenario]: {scenario.kind} at the {scenario.input}")))
    jobs = [("bode_loop", (curves_l, out / "bode_loop.png"), {}),
            ("disturbance_response", (curves_td, out / "disturbance_response.png"),
             {"lines_hz": lines_hz}),
            ("time_responses", (trs, out / "time_response.png") + tr_args, {}),
            ("nichols", (curves_l, out / "nichols.png", exclusion), {})]
    return ["bode_loop.png", "disturbance_response.png", "time_response.png",
            "nichols.png"], jobs


def write_published(out: Path, delay: str = "paper") -> list[Check]:
    """``results/published/``: metrics.json, report.md and the figures."""
    m = published_metrics(delay)
    rows = reproduction_checks(m)
    with results_dir(out, "analyze") as tmp:
        write_json(tmp / "metrics.json", {n: mm.to_json() for n, mm in m.items()})
        figs = write_figures({n: Loop.of(published(n), delay) for n in PUBLISHED}, tmp)
        alt = {d: published_metrics(d) for d in ("eq45", "exact")}
        text = [
            "# The paper's designs under hsttune's independent analysis",
            "",
            f"Delay model: `{delay}`. FIR of the original controller: [a, 1-2a, a] at 40 Hz, "
            f"a = {FIR_A}. Regenerate with `make analyze`.",
            "",
            "## Reproduction of every figure the paper reports",
            "",
            checks_table(rows),
            "",
            f"{sum(r.ok for r in rows)} of {len(rows)} checks pass.",
            "",
            "## All metrics",
            "",
            metrics_table(m),
            "",
            "## The delay model decides the margins",
            "",
            delay_model_table({delay: m, **alt}),
            "",
            "## Figures",
            "",
        ] + [f"![{f}]({f})" for f in figs]
        (tmp / "report.md").write_text("\n".join(text) + "\n")
    return rows


def delay_model_table(by_model: dict[str, dict[str, Metrics]]) -> str:
    """Margins of the classical and H-inf designs per delay model, against the paper."""
    paper = {"classical": (38, 7.1, 12), "hinf": (37, 5.1, 21)}
    out = ["| design | delay model | PM (deg) | GM (dB) | suppression (dB) |",
           "|---|---|---|---|---|"]
    for name, (pm, gm, sup) in paper.items():
        out.append(f"| {name} | paper's text | {pm} | {gm} | {sup} |")
        for model, m in by_model.items():
            mm = m[name]
            out.append(f"| {name} | `{model}` | {mm.phase_margin_deg:.1f} | "
                       f"{mm.gain_margin_db:.2f} | {mm.suppression_db:.1f} |")
    return "\n".join(out)

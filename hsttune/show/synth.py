"""``hsttune synth``: the rebuilt H-infinity design's design.json, report and figures.

Show layer: runs :mod:`hsttune.solve.synth`, judges with the independent analysis,
writes the results folder.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from hsttune.solve.synth import (GAMMA_REL_TOL, STATE_NAMES, FormError, GammaError, HinfDesign,
                                 compare_factors, comparison_grid_rad_s, match_roots,
                                 response_error_db, synthesize)
from hsttune.judge.analysis import analyze
from hsttune.model.designio import controller_from_zpk_json, zpk_json
from hsttune.model.designs import published
from hsttune.model.loop import Loop
from hsttune.show.outputs import OutError, preflight, results_dir, say, write_json
from hsttune.show.report import metrics_table, write_figures
from hsttune.spec.reader import text_hash
from hsttune.judge.flown import flown_check
from hsttune.spec.specfile import load_spec, shipped_spec
from hsttune.spec.synthspec import load_synth_spec, spec_path

FACTOR_HEADER = ("| factor | parameter | ours | paper | rel. error | printed rounding "
                 "| within rounding |")
REPORT_NOTES = {
    "factors": ("The 9-state central controller is the final K(s). Its integrator and dipole "
                "poles carry the artificial damping (residuals below); the paper's form puts "
                "them on the axis."),
    "rounding": ("\"printed rounding\" is half a unit of the last printed digit, relative; "
                 "\"no\" marks a factor that differs from the printed one by more than that."),
    "analysis": ("The paper's text (Sec. IV): 1.5 Hz crossover, 37 deg phase margin, 5.1 dB gain "
                 "margin, about 21 dB suppression at 14 Hz, 40 dB more attenuation at 0.12 and "
                 "0.66 Hz than the original. \"central\" is the synthesized controller as it is, "
                 "with the artificially damped poles; the exact attenuation at 0.12 and 0.66 Hz "
                 "is finite for it and for eq. (14), whose printed poles 0.754 and 4.147 rad/s "
                 "miss 2 pi 0.12 and 2 pi 0.66 by 2e-5 relative."),
}


def report_text(design: HinfDesign, metrics: dict, roots: dict, db_err: float,
                figures: list[str]) -> str:
    """report.md of ``run_cli``: factors, poles/zeros and the full analysis, against the paper."""
    sp, c = design.spec, design.central
    head = (f"Spec `{sp.name}`; gamma = {design.gamma:g} (paper 4.39), optimum gamma_opt = "
            f"{design.gamma_opt:.5g} (bisection, rel. tol {GAMMA_REL_TOL:g}); achieved "
            f"||T_zw||_inf = {c.closed_loop_norm:.5g}. Artificial damping "
            f"{sp.artificial_damping:g}. Regenerate with `hsttune synth hinf`.")
    lines = ["# Full-order H-infinity synthesis of Sec. IV, rebuilt", "", head, "",
             "## Factors against eqs. (14)-(16)", "", REPORT_NOTES["factors"], "",
             FACTOR_HEADER, "|---|---|---|---|---|---|---|"]
    for r in compare_factors(design.form):
        unit = f" ({r.unit})" if r.unit else ""
        ok = "yes" if abs(r.rel_error) <= r.rounding else "no"
        lines.append(f"| {r.label}{unit} | `{r.key}` | {r.ours:.6g} | {r.paper:g} | "
                     f"{r.rel_error:+.2e} | {r.rounding:.1e} | {ok} |")
    resid = ", ".join(f"{k} = {v:.3g}" for k, v in design.form.residual.items())
    lines += ["", REPORT_NOTES["rounding"], "", f"Residuals of the central controller: {resid}.",
              "", "## Poles and zeros (rad/s) against the published K(s)", "",
              "| | ours | published | relative error |", "|---|---|---|---|"]
    for kind, pairs in roots.items():
        for a, b in pairs:
            err = abs(a - b) / (abs(b) if b != 0 else 1)
            lines.append(f"| {kind} | {a.real + 0:.5g} {a.imag:+.5g}j | "
                         f"{b.real + 0:.5g} {b.imag:+.5g}j | {err:.2e} |")
    db = (f"Largest |20 log10 |K_ours / K_paper|| over 0.01-100 rad/s (outside +-1 % of the "
          f"dipole poles): {db_err:.3g} dB.")
    lines += ["", db, "", "## Analysis (delay model `paper`, full flexible plant)", "",
              REPORT_NOTES["analysis"], "", metrics_table(metrics), "", "## Figures", ""]
    lines += [f"![{f}]({f})" for f in figures]
    return "\n".join(lines) + "\n"


def run_cli(name: str, out: Path, gamma: float | None = None, figures: bool = True) -> int:
    """``hsttune synth NAME``: synthesize, write ``out/design.json`` and ``out/report.md``.

    Returns the exit status: 0 written; 1 no admissible controller at
    ``gamma``, or one not of the paper's form (``out`` left as it was);
    2 bad input (spec file, key or value, ``--gamma``, ``--out``).
    """
    if gamma is not None and not (math.isfinite(gamma) and 0 < gamma < 1e6):
        say(f"hsttune synth {name}: --gamma: is {gamma:g} (expected a positive number below "
            "1e+06)", err=True)
        return 2
    try:
        path = spec_path(name)
        spec = load_synth_spec(path)
    except ValueError as e:
        say(str(e), err=True)
        return 2
    try:
        with preflight(Path(out), "synth", spec.name, str(path)):  # before any solving
            return _synth_and_write(name, spec, Path(out), gamma, figures)
    except OutError as e:
        say(str(e), err=True)
        return 2


def _synth_and_write(name: str, spec, out: Path, gamma: float | None, figures: bool) -> int:
    try:
        design = synthesize(spec, gamma)
    except (GammaError, FormError) as e:
        say(f"hsttune synth {name}: {e}; {out}/ left as it was", err=True)
        return 1
    except ValueError as e:
        say(str(e), err=True)
        return 2
    zpk = zpk_json(*design.form.controller.zpk())
    ours = controller_from_zpk_json(zpk)
    pub = published("hinf")
    ref = Loop.of(published("original"))
    raw = design.central.zpk()
    loops = {"H-inf rebuilt": Loop.of(ours), "H-inf published (eqs. 14-16)": Loop.of(pub),
             "central (damped poles)": Loop.of(controller_from_zpk_json(zpk_json(*raw)))}
    metrics = {k: analyze(lp, ref) for k, lp in loops.items()}
    zo, po, _ = ours.zpk()
    zp, pp, _ = pub.zpk()
    roots = {"zero": match_roots(zo, zp), "pole": match_roots(po, pp)}
    w = comparison_grid_rad_s(spec.f_dist_hz)
    db_err = float(np.abs(response_error_db(ours, pub, w)).max())
    # the Sec. II requirements; realized from its blocks (pid, dipoles, notch, roll-off) as
    # the tuned and published designs are
    flown = flown_check(load_spec(shipped_spec("hinf")), design.form.controller)
    with results_dir(out, "synth") as tmp:
        write_json(tmp / "design.json", {
            "spec": {"name": spec.name, "sha256": text_hash(spec.text)},
            "parameters": design.form.controller.values(),
            "controller": {"zpk": zpk, "discrete": flown.realization.to_json()},
            # the paper's controller as flown (40 Hz, matched sections, float32): judged
            # against the Sec. II requirements (hsttune.judge.flown), reported, not tuned
            "flown": {"metrics": flown.metrics.to_json(), "ok": bool(flown.ok),
                      "requirements": {v.name: {"met": bool(v.met), "worst_slack": float(v.slack),
                                                "unit": v.unit, "detail": v.detail}
                                       for v in flown.verdicts}},
            "gamma": design.gamma,
            "gamma_opt": design.gamma_opt,
            "metrics": metrics["H-inf rebuilt"].to_json(),
            "synthesis": {"central_zpk": zpk_json(*raw),
                          "closed_loop_hinf_norm": design.central.closed_loop_norm,
                          "residual": design.form.residual,
                          "states": list(STATE_NAMES)},
        })
        figs = write_figures({k: loops[k] for k in list(loops)[:2]} | {"original": ref}, tmp) \
            if figures else []
        text = report_text(design, metrics, roots, db_err, figs)
        fm = flown.metrics
        text += ("\n## As flown\n\nThe rebuilt controller realized at 40 Hz (matched second-order "
                 "sections, float32 coefficients as stored in `design.json` `controller.discrete`) "
                 "in the exact sampled-data loop, judged against the Sec. II requirements of "
                 f"`specs/hinf.toml`: PM {fm.phase_margin_deg:.2f} deg, GM "
                 f"{fm.gain_margin_db:.2f} dB, suppression {fm.suppression_db:.2f} dB, "
                 f"bandwidth {fm.bandwidth_hz:.4f} Hz; "
                 + ("every requirement met.\n" if flown.ok else "fails: " + "; ".join(
                     v.detail for v in flown.failing()) + ".\n"))
        (tmp / "report.md").write_text(text)
    say(f"wrote {out}/design.json and report.md (gamma {design.gamma:g}, "
        f"gamma_opt {design.gamma_opt:.5g})")
    return 0

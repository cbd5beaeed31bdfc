"""Aggregate the bench's raw job results and write them up (markdown, plot)."""

from __future__ import annotations

from collections import Counter

import numpy as np
from util import quartiles, summary

GOAL_TUNE_S, GOAL_SPEEDUP, GOAL_STARTS, GOAL_PARETO_S = 0.3, 20.0, 0.95, 10.0
GOAL_MAKE_PARETO_S = 30.0
GOAL_ROBUST_S = 60.0
GOAL_CLI_S = 1.5  # the `hsttune tune specs/classical.toml` process (issue 16)
GOAL_TUNE2_S = 0.15  # a second tune in the same process (issue 16)


def _ok(rows):
    return [r for r in rows if "error" not in r]


def _errors(raw) -> list[str]:
    out = []
    for sec, d in raw.items():
        for key, rows in d.items():
            out += [f"{sec} {key}: {r['error']}" for r in rows if "error" in r]
    return out


def _fit(x, y) -> float | None:
    x, y = np.asarray(x, float), np.asarray(y, float)
    m = (x > 0) & (y > 0) & np.isfinite(y)
    if m.sum() < 2:
        return None
    return float(np.polyfit(np.log(x[m]), np.log(y[m]), 1)[0])


# --------------------------------------------------------------------------
# aggregation
# --------------------------------------------------------------------------

def _tune(rows) -> dict:
    rows = _ok(rows)
    if not rows:
        return {}
    st = [r["stats"] for r in rows]
    return {
        "wall": summary(r["wall_s"] for r in rows),
        "cpu": summary(r["cpu_s"] for r in rows),
        "load": summary(r["load_s"] for r in rows),
        "build": summary(s["build_s"] for s in st),
        "solve": summary(s["solve_s"] for s in st),
        "validate": summary(s["validate_s"] for s in st),
        "iterations": sorted({s["iterations"] for s in st}),
        "refinement_rounds": sorted({s["refinement_rounds"] for s in st}),
        "grid_points": sorted({s["grid_points"] for s in st}),
        "grid_points_added": sorted({s["grid_points_added"] for s in st}),
        "starts": f"{st[0]['starts_validated']} of {st[0]['starts_tried']}",
        "starts_ahead": sorted({s.get("starts_ahead", 0) for s in st}),
        "workers": rows[0].get("workers", 1),
        "success": all(r["success"] for r in rows),
        "objective_db": rows[0]["objective_db"],
        "per_start": [(s["iterations"], s["rounds"], s["validated"], s["objective_db"])
                      for s in rows[0]["starts"]],
    }


def _random(rows, planned: int) -> dict:
    rows = sorted(_ok(rows), key=lambda r: r["index"])
    if not rows:
        return {"n_planned": planned, "n": 0}
    val = [r for r in rows if r["validated"]]
    fail = [r for r in rows if not r["validated"]]
    return {
        "n_planned": planned, "n": len(rows), "validated": len(val),
        "share": len(val) / len(rows),
        "objective_db": quartiles(r["objective_db"] for r in val),
        "wall": summary(r["wall_s"] for r in rows), "cpu": summary(r["cpu_s"] for r in rows),
        "wall_validated": summary(r["wall_s"] for r in val),
        "wall_failed": summary(r["wall_s"] for r in fail),
        "mean_wall_s": float(np.mean([r["wall_s"] for r in rows])),
        "iterations": quartiles(r["iterations"] for r in rows),
        "rounds": dict(Counter(r["rounds"] for r in rows)),
        "status": dict(Counter(r["status"] for r in rows)),
        "build_share": float(sum(r["build_s"] for r in rows) / sum(r["wall_s"] for r in rows)),
        "by_index": {int(r["index"]): (bool(r["validated"]), float(r["wall_s"])) for r in rows},
    }


def _baseline(raw: dict) -> dict:
    out = {}
    for m, rows in raw.items():
        rows = sorted(_ok(rows), key=lambda r: r["index"])
        if not rows:
            continue
        val = [r for r in rows if r["validated"]]
        out[m] = {"n": len(rows), "validated": len(val), "share": len(val) / len(rows),
                  "solve": summary(r["wall_s"] for r in rows),
                  "solve_total_s": float(sum(r["wall_s"] for r in rows)),
                  "build_s": next((r["build_s"] for r in rows if r["build_s"] is not None), None),
                  "iterations": quartiles(r["iterations"] for r in rows),
                  "objective_db": quartiles(r["objective_db"] for r in val),
                  "per_start": [(r["index"], r["validated"], r["iterations"], r["wall_s"],
                                 r["objective_db"]) for r in rows]}
    ref = out.get("ipopt")
    if ref:
        n = ref["n"]
        for m, d in out.items():
            d["time_ratio_median"] = d["solve"]["median"] / ref["solve"]["median"]
            b = (d["build_s"] or 0.0)
            d["total_s"] = d["solve_total_s"] + b
            d["time_ratio_total"] = d["total_s"] / (ref["solve_total_s"] + (ref["build_s"] or 0))
            d["time_ratio_per_validated"] = (
                (d["total_s"] / d["validated"]) / ((ref["solve_total_s"] + (ref["build_s"] or 0))
                                                   / max(ref["validated"], 1))
                if d["validated"] else None)
            d["comparable"] = d["n"] == n
    return out


def _pareto(raw: dict) -> dict:
    out = {}
    for mode, rows in raw.items():
        rows = _ok(rows)
        if not rows:
            continue
        r = rows[0]
        pts = r["points"]
        out[mode] = {"n_points": len(pts), "validated": sum(p["validated"] for p in pts),
                     "total_s": r["wall_s"], "per_point": summary(p["wall_s"] for p in pts),
                     "per_point_mean_s": r["wall_s"] / max(len(pts), 1),
                     # the first point (module: the multi-start anchor) once, then
                     # 24 points at the mean of the others (sweep overhead spread over them)
                     "first_point_s": float(pts[0]["wall_s"]) if pts else 0.0,
                     "slowest": max(pts, key=lambda q: q["wall_s"]) if pts else {},
                     "est_25_points_s": (float(pts[0]["wall_s"])
                                         + 24 * (r["wall_s"] - pts[0]["wall_s"])
                                         / max(len(pts) - 1, 1)) if pts else 0.0,
                     # module: every tune's builds, fallbacks and repairs included (newer
                     # bench runs record them; older ones have none: "-")
                     "build_s": (r.get("build_s") if mode == "module" else
                                 float(sum(p.get("build_s", 0.0) for p in pts))),
                     "iterations": [p.get("iterations") for p in pts],
                     "how": dict(Counter(p.get("how", mode) for p in pts)),
                     "points": pts}
    return out


TIMES = ("transcription_s", "nlpsol_s", "solve_s", "fevals_s", "total_s")


def _median_row(reps: list[dict]) -> dict:
    """One row per size: the median of each time over the repeats, total's spread."""
    r = dict(reps[0])
    for k in TIMES:
        r[k] = float(np.median([x[k] for x in reps]))
    r["total"] = summary(x["total_s"] for x in reps)
    r["iterations"] = sorted({x["iterations"] for x in reps})
    return r


def _scaling(raw: dict, xkey: str) -> dict:
    rows = [_median_row(_ok(v)) for v in raw.values() if _ok(v)]
    rows.sort(key=lambda r: (r["graph"], r[xkey]))
    series: dict = {}
    for r in rows:
        name = r["graph"] + (f", {r['grid']} grid" if "grid" in r else "")
        series.setdefault(name, []).append(r)
    fits = {}
    for name, rs in series.items():
        x = [r[xkey] for r in rs]
        fits[name] = {k: _fit(x, [r[k] for r in rs]) for k in
                      ("total_s", "solve_s", "nlpsol_s", "transcription_s")}
        if xkey == "n_modes":
            fits[name]["grid_points"] = _fit(x, [r["grid_points"] for r in rs])
        if len(rs) >= 2:  # local slope over the two largest sizes
            fits[name]["total_tail"] = _fit(x[-2:], [r["total_s"] for r in rs[-2:]])
            fits[name]["tail_from"] = rs[-2][xkey]
    return {"series": series, "fits": fits}


SCENARIO_TIMES = ("transcription_s", "sqp_build_s", "solve_s", "per_iteration_s", "qp_s",
                  "jacobian_s", "total_s")


def _scenarios(raw: dict) -> dict:
    """Rows per number of scenario models (the median of each time), and the exponents of
    each time against the number of models and against the NLP's rows."""
    rows = []
    for v in raw.values():
        ok = _ok(v)
        if ok:
            r = dict(ok[0])
            r.update({k: float(np.median([x.get(k, np.nan) for x in ok])) for k in SCENARIO_TIMES})
            rows.append(r)
    rows.sort(key=lambda r: r["n_models"])
    n = [r["n_models"] for r in rows]
    m = [r["rows"] for r in rows]
    fits = {k: {"models": _fit(n, [r[k] for r in rows]), "rows": _fit(m, [r[k] for r in rows])}
            for k in SCENARIO_TIMES}
    if len(rows) >= 2:
        fits["tail"] = _fit(m[-2:], [r["per_iteration_s"] for r in rows[-2:]])
    return {"rows": rows, "fits": fits}


def aggregate(raw: dict, c: dict, info: dict, sched: dict, total_s: float) -> dict:
    d = {"config": c, "machine": info, "schedule": sched, "total_s": total_s,
         "errors": _errors(raw),
         "section_job_s": {sec: float(sum(r.get("job_s", 0.0) for rows in dd.values()
                                          for r in rows))
                           for sec, dd in raw.items() if sec != "solo"}}
    d["tune"] = {k: _tune(v) for k, v in raw.get("tune", {}).items()}
    d["solo"] = _tune(raw["solo"]["classical 1 start"])
    d["solo_default"] = {k: _tune(raw["solo"].get(f"classical default{k}", []))
                         for k in ("", ", second in process")}
    lane = d["tune"].get("classical 1 start", {})
    if lane and d["solo"]:
        d["lane_factor"] = lane["wall"]["median"] / d["solo"]["wall"]["median"]
    d["cli"] = {k: {"wall": summary(r["wall_s"] for r in _ok(v)),
                    "cpu": summary(r["cpu_s"] for r in _ok(v)),
                    "tune": summary(r.get("tune_s") for r in _ok(v)),
                    "rest": summary(r["wall_s"] - r["tune_s"] for r in _ok(v)
                                    if r.get("tune_s") is not None),
                    "returncodes": sorted({r["returncode"] for r in _ok(v)})}
                for k, v in raw.get("cli", {}).items()}
    alone_cli = _ok(raw["solo"].get("cli classical", []))  # before the lanes, nothing beside it
    d["cli_alone"] = ({"wall": summary(r["wall_s"] for r in alone_cli),
                       "tune": summary(r.get("tune_s") for r in alone_cli),
                       "returncodes": sorted({r["returncode"] for r in alone_cli})}
                      if alone_cli else {})
    imp = raw.get("imports", {})
    d["imports"] = {k: summary(r["wall_s"] for r in _ok(v)) for k, v in imp.items()
                    if k != "importtime"}
    it = _ok(imp.get("importtime", []))
    d["importtime"] = {"n": len(it), "total": summary(r["total_s"] for r in it),
                       "packages_s": {k: float(np.median([r["packages_s"].get(k, np.nan)
                                                          for r in it]))
                                      for k in (it[0]["packages_s"] if it else {})}}
    d["random"] = _random(raw.get("random", {}).get("classical", []), c["random_starts"])
    d["random_nocont"] = _random(raw.get("random", {}).get("classical, no continuation", []),
                                   c.get("nocont_starts", 0))
    d["baseline"] = _baseline(raw.get("baseline", {}))
    d["pareto"] = _pareto(raw.get("pareto", {}))
    d["grid"] = _scaling(raw.get("grid", {}), "grid_points")
    d["plant"] = _scaling(raw.get("plant", {}), "n_modes")
    d["scenarios"] = _scenarios(raw.get("scenarios", {}))
    d["scenarios_design"] = _scenarios(raw.get("scenarios_design", {}))
    d["graph"] = {k: _ok(v)[0] for k, v in raw.get("graph", {}).items() if _ok(v)}
    d["codegen"] = {k: _ok(v)[0] for k, v in raw.get("codegen", {}).items() if _ok(v)}
    w = _ok(raw.get("warm", {}).get("rolloff", []))
    d["warm"] = w[0] if w else {}
    d["scaling"] = {k: _ok(v)[0] for k, v in raw.get("scaling", {}).items() if _ok(v)}
    d["default_graph"] = next((r.get("graph") for r in _ok(raw.get("tune", {}).get(
        "classical default", [])) if r.get("graph")), "SX")
    d["alt_graph"] = "SX" if d["default_graph"] == "MX" else "MX"
    d["robust"] = _robust(raw.get("robust", {}).get("check", []))
    d["robust"]["tune"] = _ok(raw.get("robust", {}).get("tune", []))
    d["pareto_cli"] = _ok(raw.get("pareto_cli", {}).get("classical", []))
    d["goals"] = goals(d)
    return d


def _robust(rows: list[dict]) -> dict:
    """The robust check, sequential against forked workers (alternating, run alone)."""
    ok = _ok(rows)
    by = {}
    for w in sorted({r["workers"] for r in ok}):
        rs = [r for r in ok if r["workers"] == w]
        by[w] = {"wall": summary(r["wall_s"] for r in rs), "checked": rs[0]["checked"],
                 "met": rs[0]["met"], "flown_met": rs[0]["flown_met"], "ok": rs[0]["ok"],
                 "worst_slack": rs[0]["worst_slack"], "scale": rs[0]["scale"]}
    same = len({(v["met"], v["flown_met"], tuple(sorted(v["worst_slack"].items())))
                for v in by.values()}) <= 1
    return {"by_workers": by, "same_verdicts": same}


def goals(d: dict) -> list[dict]:
    g = []
    t = d["tune"].get("classical default", {})
    t1 = d["tune"].get("classical 1 start", {})
    t2 = d["tune"].get("classical default, second in process", {})
    a1, a2 = (d.get("solo_default", {}).get(k, {}) for k in ("", ", second in process"))

    def alone(a: dict) -> str:
        return (f"{a['wall']['median']:.2f} s [{a['wall']['min']:.2f}, {a['wall']['max']:.2f}] "
                f"alone with {a['workers']} workers (median of {a['wall']['n']}; starts on "
                f"children: {', '.join(map(str, sorted(set(a['starts_ahead']))))}); "
                if a else "")

    # the goal is a user's process: alone, with the machine's workers, when measured
    if t or a1:
        w = (a1 or t)["wall"]["median"]
        g.append({"goal": f"median in-process tune of classical <= {GOAL_TUNE_S} s",
                  "measured": alone(a1)
                  + (f"{t['wall']['median']:.2f} s in a lane with one worker "
                     f"({t['starts']} starts validated)" if t else "")
                  + (f"; {t1['wall']['median']:.2f} s for one start" if t1 else ""),
                  "met": w <= GOAL_TUNE_S})
    if t2 or a2:
        w = (a2 or t2)["wall"]["median"]
        g.append({"goal": f"second in-process tune of classical <= {GOAL_TUNE2_S} s",
                  "measured": alone(a2)
                  + (f"{t2['wall']['median']:.2f} s in a lane with one worker (NLP build "
                     f"{t2['build']['median']:.2f} s)" if t2 else ""),
                  "met": w <= GOAL_TUNE2_S})
    ca, cl = d.get("cli_alone", {}), d["cli"].get("classical", {})
    if ca or cl:
        w = (ca or cl)["wall"]["median"]
        g.append({"goal": f"`hsttune tune specs/classical.toml` process <= {GOAL_CLI_S} s",
                  "measured": (f"{w:.2f} s alone (median of {ca['wall']['n']}"
                               + (f"; the tune inside it {ca['tune']['median']:.2f} s"
                                  if ca["tune"].get("median") is not None else "")
                               + "); " if ca else "")
                  + (f"{cl['wall']['median']:.2f} s in a lane (its figure helper and the "
                     "tune's second start share the other lane's core)" if cl else ""),
                  "met": w <= GOAL_CLI_S})
    b = d["baseline"]
    if "tuner" in b and "slsqp" in b:
        s, i = b["slsqp"], b["tuner"]
        up = s["solve"]["median"] / i["solve"]["median"]
        ip = b.get("ipopt")
        alone = (f" (Ipopt alone: {ip['validated']}/{ip['n']}, "
                 f"{s['solve']['median'] / ip['solve']['median']:.2f}x)" if ip else "")
        g.append({"goal": f">= {GOAL_SPEEDUP:.0f}x faster than SLSQP (FD) with a higher "
                          "success rate",
                  "measured": f"SLSQP time / the tuner's solve time (SQP first, Ipopt "
                              f"fallback), median per start: {up:.2f}x; validated "
                              f"{i['validated']}/{i['n']} tuner vs {s['validated']}/{s['n']} "
                              f"SLSQP" + alone,
                  "met": up >= GOAL_SPEEDUP and i["share"] > s["share"]})
    elif "ipopt" in b and "slsqp" in b:
        s, i = b["slsqp"], b["ipopt"]
        g.append({"goal": f">= {GOAL_SPEEDUP:.0f}x faster than SLSQP (FD) with a higher "
                          "success rate",
                  "measured": f"speed-up of Ipopt (the tuner) over SLSQP = SLSQP time / Ipopt "
                              f"time: {s['time_ratio_median']:.2f}x per start (median), "
                              f"{s['time_ratio_total']:.2f}x in total with builds; validated "
                              f"{i['validated']}/{i['n']} Ipopt vs {s['validated']}/{s['n']} SLSQP",
                  "met": s["time_ratio_median"] >= GOAL_SPEEDUP and i["share"] > s["share"]})
    r = d["random"]
    if r.get("n"):
        short = r["n"] < 100  # the goal is over 100 starts: fewer (a budget cut) prove nothing
        g.append({"goal": f">= {GOAL_STARTS * 100:.0f} of 100 random starts validated",
                  "measured": f"{r['validated']} of {r['n']} ({100 * r['share']:.0f} %)"
                              + (f"; only {r['n']} of the 100 ran (of {r['n_planned']} "
                                 "planned), so the goal is not judged" if short else ""),
                  "met": r["share"] >= GOAL_STARTS and not short})
    p = d["pareto"].get("module") or d["pareto"].get("warm")
    if p:  # with 25 points the goal's sweep run whole (its estimate is its total)
        how = (f"{p['total_s']:.1f} s for the whole sweep (first point "
               f"{p['first_point_s']:.1f} s; median per point {p['per_point']['median']:.2f} s; "
               f"the slowest, {p['slowest']['value']:g}, {p['slowest']['wall_s']:.1f} s)"
               if p["n_points"] == 25 else
               f"{p['est_25_points_s']:.0f} s (estimated: first point {p['first_point_s']:.1f} s "
               f"+ 24 x the mean of the other {p['n_points'] - 1} measured points; median per "
               f"point {p['per_point']['median']:.2f} s)")
        g.append({"goal": f"25-point Pareto sweep <= {GOAL_PARETO_S:.0f} s", "measured": how,
                  "met": p["est_25_points_s"] <= GOAL_PARETO_S})
    pc = [r for r in d.get("pareto_cli", []) if r.get("returncode") == 0]
    if pc:
        w = float(np.median([r["wall_s"] for r in pc]))
        g.append({"goal": f"`make pareto SPEC=classical` <= {GOAL_MAKE_PARETO_S:.0f} s",
                  "measured": f"{w:.0f} s as a process, alone (median of {len(pc)}; its sweeps "
                              f"{pc[0]['sweeps_s']:.0f} s on the default workers, "
                              f"{pc[0]['solves']} distinct solves)",
                  "met": w <= GOAL_MAKE_PARETO_S})
    rb = d.get("robust", {}).get("by_workers", {})
    if len(rb) >= 2:
        (w1, s1), (wn, sn) = sorted(rb.items())[0], sorted(rb.items())[-1]
        tunes = d["robust"].get("tune", [])
        if tunes:
            t = tunes[0]["timings"]
            tuned = (f"{summary(r['wall_s'] for r in tunes)['median']:.0f} s here (median of "
                     f"{len(tunes)}; of it {t.get('robust_search_s', float('nan')):.0f} s the "
                     f"worst-case search, {t.get('solve_s', float('nan')):.0f} s solving, "
                     f"{t.get('flown_s', float('nan')):.0f} s the flown checks, "
                     f"{t.get('robust_check_s', float('nan')):.0f} s the judge's check; "
                     f"{tunes[0]['met']}/{tunes[0]['samples']} continuous and "
                     f"{tunes[0]['flown_met']}/{tunes[0]['samples']} as flown, "
                     f"{tunes[0]['checked']} models)")
        else:
            tuned = "not run here (BENCH_QUICK)"
        g.append({"goal": f"robust tune (specs/robust.toml) <= {GOAL_ROBUST_S:.0f} s",
                  "measured": f"full-set tune {tuned}; its judge's check alone "
                              f"(scale {s1['scale']:g}, "
                              f"{s1['checked']} models continuous and as flown) takes "
                              f"{s1['wall']['median']:.1f} s in one process, "
                              f"{sn['wall']['median']:.1f} s on {wn} workers "
                              f"(x{s1['wall']['median'] / sn['wall']['median']:.2f}; verdicts "
                              f"{'identical' if d['robust']['same_verdicts'] else 'DIFFER'})",
                  "met": bool(tunes) and summary(r["wall_s"] for r in tunes)["median"]
                  <= GOAL_ROBUST_S and all(r["ok"] for r in tunes)})
    dg, ag = d["default_graph"], d["alt_graph"]
    fx = d["grid"]["fits"].get(dg, {})
    if fx.get("total_s") is not None:
        fm = d["grid"]["fits"].get(ag, {}).get("total_s")
        g.append({"goal": "cost no worse than linear in grid size",
                  "measured": f"exponent {fx['total_s']:.2f} for build + 15 Ipopt iterations "
                              f"({dg}, the tuner's graph; Ipopt alone {_f(fx['solve_s'])}; "
                              f"{_f(fx.get('total_tail'))} above {fx.get('tail_from')} points)"
                              + (f"; {fm:.2f} with {ag}" if fm is not None else ""),
                  "met": fx["total_s"] <= 1.1 and (fx.get("total_tail") or 0) <= 1.2
                  or ("partly" if fx["total_s"] <= 1.1 else False)})
    sc, sd = d.get("scenarios", {"rows": []}), d.get("scenarios_design", {"rows": []})
    if sd["rows"] or sc["rows"]:
        # judged from the committed design, where the tuner's large-set solves are (its
        # rounds add models and resume near a design); from the spec's start for reference
        main = sd if sd["rows"] else sc
        f = main["fits"]
        a, tail = f["per_iteration_s"]["rows"], f.get("tail")
        where = "from the committed design" if sd["rows"] else "from the spec's start"
        ref = ""
        if sd["rows"] and sc["rows"]:
            fs = sc["fits"]
            ref = (f"; from the spec's initial values {_f(fs['per_iteration_s']['rows'])} "
                   f"({_f(fs['per_iteration_s']['models'])} against the models), where the "
                   "SQP's iterates can leave the region the tuner works in")
        g.append({"goal": "cost no worse than linear in scenario models",
                  "measured": f"exponent {_f(a)} for an SQP iteration against the NLP's rows "
                              f"{where} ({_f(f['per_iteration_s']['models'])} against the "
                              f"number of models, {main['rows'][0]['n_models']}-"
                              f"{main['rows'][-1]['n_models']}; {_f(tail)} between the two "
                              f"largest){ref}; build {_f(f['transcription_s']['models'])}, "
                              f"SQP build {_f(f['sqp_build_s']['models'])} against the models",
                  "met": a is not None and a <= 1.1 and (tail or 0) <= 1.2
                  or ("partly" if a is not None and a <= 1.2 else False)})
    return g


# --------------------------------------------------------------------------
# markdown
# --------------------------------------------------------------------------

def _s(st: dict, fmt: str = ".2f", unit: str = " s") -> str:
    if not st or not st.get("n"):
        return "-"
    if st["n"] == 1:
        return f"{st['median']:{fmt}}{unit} (1 run)"
    return f"{st['median']:{fmt}}{unit} [{st['min']:{fmt}}, {st['max']:{fmt}}] (n={st['n']})"


def _q(q: dict, fmt: str = ".3f") -> str:
    if not q or not q.get("n"):
        return "-"
    return (f"{q['median']:{fmt}} (quartiles {q['q1']:{fmt}}-{q['q3']:{fmt}}, "
            f"range {q['min']:{fmt}}-{q['max']:{fmt}})")


def _f(x, fmt=".2f", none="-"):
    return none if x is None else f"{x:{fmt}}"


def markdown(d: dict) -> str:
    L: list[str] = []
    _m, c = d["machine"], d["config"]
    L += ["# hsttune benchmark (issue 6)", "",
          ("Generated by `make bench` (`.venv/bin/python bench/run.py`); raw numbers in "
          "`results/bench.json`, scaling plot `results/bench_scaling.png`."), ""]
    if c["quick"]:
        L += ["**QUICK RUN (BENCH_QUICK=1): small counts, not for quoting.**", ""]
    L += _headline(d)
    L += _machine(d)
    L += _section_tune(d)
    L += _section_random(d)
    L += _section_baseline(d)
    L += _section_pareto(d)
    L += _section_scaling(d)
    L += _section_options(d)
    if d["errors"]:
        L += ["## Errors", ""] + [f"- {e}" for e in d["errors"]] + [""]
    return "\n".join(L) + "\n"


def _headline(d: dict) -> list[str]:
    L = ["## Headline", "",
         ("Numbers for the README, each a median [min, max] over repeated runs in this run; "
         "regenerate with `make bench` on a quiet machine."), "",
         "| goal | measured | met |", "|---|---|---|"]
    for g in d["goals"]:
        met = g["met"] if isinstance(g["met"], str) else ("yes" if g["met"] else "**no**")
        L.append(f"| {g['goal']} | {g['measured']} | {met} |")
    t = d["tune"]
    L += [""]
    for k in ("classical default", "hinf default", "classical 1 start", "hinf 1 start",
              "classical default, second in process", "hinf default, second in process"):
        if t.get(k):
            L.append(f"- `tune` {k}: {_s(t[k]['wall'])}; NLP build {_s(t[k]['build'])}, "
                     f"solve (SQP, Ipopt fallback) {_s(t[k]['solve'])}, "
                     f"validation {_s(t[k]['validate'])}.")
    for k, v in d["cli"].items():
        L.append(f"- `hsttune tune specs/{k}.toml` process: {_s(v['wall'])}.")
    r = d["random"]
    if r.get("n"):
        L.append(f"- Random starts inside the bounds: {r['validated']} of {r['n']} validated; "
                 f"{r['mean_wall_s']:.1f} s per start on average.")
    b = d["baseline"]
    if b:
        L.append("- Same NLP, same starts, one solve each: "
                 + "; ".join(f"{k} {v['validated']}/{v['n']} validated in "
                             f"{v['solve']['median']:.2f} s per start (median)"
                             for k, v in b.items()) + ".")
    p = d["pareto"]
    if p:
        L.append("- Pareto sweep (rolloff, "
                 f"{next(iter(p.values()))['n_points']} points): "
                 + "; ".join(f"{k} {v['total_s']:.0f} s ({v['validated']} validated)"
                             for k, v in p.items()) + ".")
    fits = d["grid"]["fits"]
    if fits:
        L.append("- Cost against grid size (build + 15 iterations): exponent "
                 + ", ".join(f"{k} {_f(v['total_s'])} (Ipopt alone {_f(v['solve_s'])})"
                             for k, v in fits.items()) + ".")
    ag, dg = d["alt_graph"], d["default_graph"]
    mx, sx = d["tune"].get(f"classical default, {ag} graph"), d["tune"].get("classical default")
    m1, s1 = d["tune"].get(f"classical 1 start, {ag} graph"), d["tune"].get("classical 1 start")
    if mx and sx and m1 and s1:
        L.append(f"- Graph type: the tuner builds its NLP in {dg}; with {ag} symbols the "
                 f"classical single start takes {m1['wall']['median']:.2f} s instead of "
                 f"{s1['wall']['median']:.2f} s (objective {_f(m1['objective_db'], '.4f')} vs "
                 f"{_f(s1['objective_db'], '.4f')} dB) and the default multi-start "
                 f"{mx['wall']['median']:.1f} s instead of {sx['wall']['median']:.1f} s "
                 "(section 6).")
    L += ["", ("Command: `make bench` (about 8 minutes on 2 quiet cores; `BENCH_QUICK=1` for a "
          "short development run, `BENCH_STARTS=100` for the goal's 100 random starts).")]
    return L + [""]


def _machine(d: dict) -> list[str]:
    m, c, s = d["machine"], d["config"], d["schedule"]
    v = m["versions"]
    L = ["## Machine and protocol", "",
         f"- {m['cpu_model']}, {m['cores']} cores; {m['platform']}",
         (f"- Python {m['python']}; casadi {v['casadi']}, numpy {v['numpy']}, scipy {v['scipy']}, "
         f"control {v['control']}, matplotlib {v['matplotlib']}"),
         f"- {m['date_utc']}; git {m['git'].get('commit', '?')}"
         + (f" with uncommitted changes in {', '.join(m['git']['modified'])}"
            if m["git"].get("modified") else ""),
         (f"- load average (1, 5, 15 min) at start "
         f"{', '.join(f'{x:.2f}' for x in m['load_avg_start'])}"
         f", at end {', '.join(f'{x:.2f}' for x in m['load_avg_end'])} (a quiet machine is near 0 "
         "before the bench starts)"),
         (f"- {s['lanes']} lanes (worker processes, one job each at a time, BLAS/OpenMP threads "
         f"= 1); total {d['total_s']:.0f} s."), ]
    if d.get("lane_factor"):
        L.append(f"- Lane interference: the classical single-start tune took "
                 f"{d['solo']['wall']['median']:.2f} s alone and "
                 f"{d['tune']['classical 1 start']['wall']['median']:.2f} s "
                 f"in a lane beside another busy lane (x{d['lane_factor']:.2f}).")
    if s["dropped"]:
        L.append(f"- Budget ({c['budget_s']:.0f} s): {len(s['dropped'])} optional jobs dropped: "
                 + ", ".join(s["dropped"][:8]) + (" ..." if len(s["dropped"]) > 8 else ""))
    L.append("- Wall time everywhere (`time.perf_counter`); CPU time in `results/bench.json`.")
    L.append("- Lane time by section (sum of job wall times): "
             + ", ".join(f"{k} {v:.0f} s" for k, v in sorted(d["section_job_s"].items(),
                                                            key=lambda kv: -kv[1])) + ".")
    return L + [""]


def _section_tune(d: dict) -> list[str]:
    L = ["## 1. Tune time", "",
         ("In-process: `load_spec` then `tune(spec)` in a fresh process state (no NLP cache), "
         "spec loaded -> validated design. `default` = the spec's multi-start "
         "(`[solver] starts`), as `hsttune tune` runs it; `second in process`: the same "
         "`load_spec` + `tune` again in the same process after an untimed first (the NLPs "
         "from the tuner's cache, `hsttune.solve.nlpcache`)."), "",
         ("| run | total | NLP build | solve (SQP, Ipopt fallback) | validation | "
         "solver iterations | refinement rounds | grid points (+added) | starts validated | "
         "objective (dB) |"),
         "|---|---|---|---|---|---|---|---|---|---|"]
    for k, t in d["tune"].items():
        if not t:
            continue
        L.append(f"| {k} | {_s(t['wall'])} | {_s(t['build'])} | {_s(t['solve'])} | "
                 f"{_s(t['validate'])} | {', '.join(map(str, t['iterations']))} | "
                 f"{', '.join(map(str, t['refinement_rounds']))} | "
                 f"{', '.join(map(str, t['grid_points']))} "
                 f"(+{', '.join(map(str, t['grid_points_added']))}) | {t['starts']} | "
                 f"{_f(t['objective_db'], '.4f')} |")
    t = d["tune"].get("classical default")
    if t:
        L += ["", "Per start of the classical default tune (iterations, refinement rounds, "
              "validated): " + "; ".join(f"{i}/{r}/{'yes' if v else 'no'}"
                                        for i, r, v, _ in t["per_start"]) + "."]
    L += ["", ("Whole process `python -m hsttune.show.cli tune SPEC --out <tmp> --quiet`; the "
               "tune's share is the `time_s` it prints in its summary, the rest is interpreter "
               "start-up, imports, spec loading, report and figures:"), "",
          "| spec | process wall | tune inside the process | rest of the process |",
          "|---|---|---|---|"]
    for k, v in d["cli"].items():
        L.append(f"| {k} | {_s(v['wall'])} | {_s(v['tune'])} | {_s(v['rest'])} |")
    im = d["imports"]
    L += ["", (f"Imports: bare interpreter `python -c pass` {_s(im.get('python', {}))}; "
          f"`python -c 'import hsttune.solve.tuner'` {_s(im.get('hsttune.solve.tuner', {}))}.")]
    it = d["importtime"]
    if it.get("n"):
        L += [f"`python -X importtime` of the modules `hsttune tune` imports: "
              f"{_s(it['total'])} in all; by package (median self time of its modules): "
              + ", ".join(f"{k} {v:.2f} s" for k, v in it["packages_s"].items()) + "."]
    return L + [""]


def _section_random(d: dict) -> list[str]:
    r = d["random"]
    L = ["## 2. Success from random starts", ""]
    if not r.get("n"):
        return L + ["Not run.", ""]
    L += [(f"N = {r['n']} starts (planned {r['n_planned']}; the goal's 100 do not fit the "
           "10-minute "
          f"budget at {r['mean_wall_s']:.1f} s per start: `BENCH_STARTS=100 make bench` runs them, "
          f"about {100 * r['mean_wall_s'] / max(d['schedule']['lanes'], 1) / 60:.0f} min more on "
          f"{d['schedule']['lanes']} lanes). Each start: every free parameter drawn uniformly "
          "inside its bounds (log-uniform for log-scaled ones; seed "
          "20240613, draw i identical for every N), then "
          "`tune(spec, starts=1, init=draw)` on specs/classical.toml; NLPs shared between "
          "the starts of a lane (as the tuner's multi-start shares them), so a start's time "
          "is its solves, refinement and validation."), "",
          "| quantity | value |", "|---|---|",
          f"| validated designs | **{r['validated']} of {r['n']} ({100 * r['share']:.0f} %)** |",
          f"| objective Ms of validated designs (dB) | {_q(r['objective_db'])} |",
          f"| time per start | {_s(r['wall'])} |",
          (f"| time per validated / failed start | {_s(r['wall_validated'])} / "
          f"{_s(r['wall_failed'])} |"),
          f"| solver iterations per start (all rounds) | {_q(r['iterations'], '.0f')} |",
          f"| refinement rounds (rounds: starts) | {r['rounds']} |",
          f"| last Ipopt status (status: starts) | {r['status']} |",
          ("| share of time in NLP builds (merged-grid rebuilds) | "
           f"{100 * r['build_share']:.0f} % |")]
    q = d.get("random_nocont", {})
    if q.get("n"):
        L += ["", (f"The same first {q['n']} draws with `[solver] continuation = false` (what "
                   f"the continuation buys on random starts): {q['validated']} of {q['n']} "
                   f"validated, {_s(q['wall'])} per start (mean {q['mean_wall_s']:.1f} s); "
                   f"last status {q['status']}.")]
        common = sorted(set(q["by_index"]) & set(r["by_index"]))
        L += [(f"On those {len(common)} draws the tuner as is validated "
               f"{sum(r['by_index'][i][0] for i in common)}, spending "
               f"{sum(r['by_index'][i][1] for i in common):.0f} s against "
               f"{sum(q['by_index'][i][1] for i in common):.0f} s without continuation.")]
    return L + [""]


def _section_baseline(d: dict) -> list[str]:
    b = d["baseline"]
    L = ["## 3. Baselines on the same constraints and grid", ""]
    if not b:
        return L + ["Not run.", ""]
    n = b.get("ipopt", next(iter(b.values())))["n"]
    L += [(f"One NLP solve per start on the tuner's base grid (no refinement), from the "
          f"tuner's own start point (`session.start_point`), for {n} starts (the spec's "
          "initial values and the first random draws of section 2), judged by the same `validate`. "
          "SLSQP: `scipy.optimize.minimize(method='SLSQP')`, objective and constraints as numeric "
          "callbacks of the NLP's `f` and `Transcription.constraint_function()`, finite-difference "
          "gradients (scipy's default), maxiter = the spec's max_iter. `tuner`: the tuner's "
          "own solve (`session.solve_nlp`: CasADi's SQP with qpOASES and L-BFGS, Ipopt cold "
          "when it does not converge), its build the Problem with both solvers. Ratios are to "
          "Ipopt with the exact Hessian."), "",
          ("| method | validated | solve time per start | time ratio to Ipopt (median) | build "
           "| total "
          "(build + all solves) | ratio (total) | ratio per validated design | iterations | "
          "objective of validated (dB) |"), "|---|---|---|---|---|---|---|---|---|---|"]
    for k, v in b.items():
        L.append(f"| {k} | {v['validated']}/{v['n']} | {_s(v['solve'])} | "
                 f"{_f(v.get('time_ratio_median'))}x | {_f(v['build_s'])} s | "
                 f"{_f(v.get('total_s'), '.1f')} s | {_f(v.get('time_ratio_total'))}x | "
                 f"{_f(v.get('time_ratio_per_validated'))}x | "
                 f"{_q(v['iterations'], '.0f')} | {_q(v['objective_db'])} |")
    L += ["", "Per start (start: validated, iterations, seconds): "]
    for k, v in b.items():
        L.append(f"- {k}: " + "; ".join(f"{i}: {'yes' if ok else 'no'}, {it}, {t:.2f}"
                                        for i, ok, it, t, _ in v["per_start"]))
    return L + [""]


def _section_pareto(d: dict) -> list[str]:
    p = d["pareto"]
    L = ["## 4. Pareto sweep", ""]
    if not p:
        return L + ["Not run.", ""]
    n = next(iter(p.values()))["n_points"]
    L += [(f"The spec's `rolloff` sweep (rolloff.min_db over its declared range) with {n} points. "
          "`module`: `hsttune.solve.sweeps.solve_sweep` as is (warm start from the solved "
          "neighbour, multi-start fallback stopped early at a point proven infeasible, repair "
          "pass); `cold`: `tune(point, starts=1)` from "
          "the spec's initial values at every point; `warm`: a chain "
          "`tune(point, starts=1, init=previous validated values)`, no fallback. All with the "
          "tuner as is, `warm` resuming the neighbour's Ipopt primal-dual point "
          "(`TuneResult.warm`) as the module's warm step does; per-point times of `module` "
          "include its fallbacks and repairs.  Est. 25 points: the first point (`module`: the "
          "multi-start anchor) plus 24 times the mean of the others (with 25 points, the "
          "total itself)."), "",
          ("| mode | total | per point | est. 25 points | validated | NLP build (sum) | "
          "how points were solved |"), "|---|---|---|---|---|---|---|"]
    for k, v in p.items():
        L.append(f"| {k} | {v['total_s']:.1f} s | {_s(v['per_point'])} | "
                 f"{v['est_25_points_s']:.0f} s | {v['validated']}/{v['n_points']} | "
                 f"{_f(v['build_s'], '.1f')} s | {v['how']} |")
    return L + [""]


def _section_scaling(d: dict) -> list[str]:
    L = ["## 5. Cost growth", "",
         ("Fixed iteration budget: NLP build + Ipopt limited to `max_iter_fixed` iterations "
         f"({d['config']['max_iter_fixed']}) from the spec's initial values; the same "
         f"transcription with SX and with MX symbols (the tuner uses {d['default_graph']}). "
         "Grid: `n_log` and "
         "`n_per_mode` both scaled by k (n_log alone cannot go below the 328 clustered points). "
         "Each time is the median over the repeats; total shows [min, max]."),
         "", ("| graph | k | grid points | constraint rows | transcription | nlpsol | "
         "Ipopt | total | Ipopt time in f/g/derivative evaluation |"),
         "|---|---|---|---|---|---|---|---|---|"]
    for name, rs in d["grid"]["series"].items():
        for r in rs:
            L.append(f"| {name} | {r['k']} | {r['grid_points']} | {r['rows']} | "
                     f"{r['transcription_s']:.2f} s | {r['nlpsol_s']:.2f} s | {r['solve_s']:.2f} s "
                     f"| {_s(r['total'])} | {100 * r['fevals_s'] / r['solve_s']:.0f} % |")
    L += ["", "Fitted exponents (time ~ grid points^a, least squares in log-log):", ""]
    for name, f in d["grid"]["fits"].items():
        L.append(f"- {name}: total {_f(f['total_s'])} (between the two largest grids "
                 f"{_f(f.get('total_tail'))}), Ipopt {_f(f['solve_s'])}, "
                 f"nlpsol {_f(f['nlpsol_s'])}, transcription {_f(f['transcription_s'])}")
    L += ["", ("Plant size: synthetic plants (Table 1 repeated, each copy 1.3 % higher, gains "
          "divided by the copies) in the transcription. `own grid`: the NLP grid clusters "
          "points at every mode of that plant; `fixed grid`: the HST grid, only the plant "
          "response changes."), "",
          "| graph, grid | modes | grid points | rows | build | Ipopt | total |",
          "|---|---|---|---|---|---|---|"]
    for name, rs in d["plant"]["series"].items():
        for r in rs:
            L.append(f"| {name} | {r['n_modes']} | {r['grid_points']} | {r['rows']} | "
                     f"{r['transcription_s'] + r['nlpsol_s']:.2f} s | {r['solve_s']:.2f} s | "
                     f"{_s(r['total'])} |")
    L += ["", "Fitted exponents against the number of modes:", ""]
    for name, f in d["plant"]["fits"].items():
        L.append(f"- {name}: total {_f(f['total_s'])}, grid points {_f(f.get('grid_points'))}")
    for key, start in (("scenarios", "from the spec's initial values, where the SQP's "
                        "iterates can leave the region the tuner works in (the status and "
                        "the rows not finite at the last iterate say where they ended; "
                        "`bench/qp_screen_measure.py` solves their QPs)"),
                       ("scenarios_design", "from the committed design "
                        "(`results/robust/design.json`), where the tuner's large-set solves "
                        "are: its rounds add models and resume near a design")):
        sc = d.get(key, {"rows": []})
        if not sc["rows"]:
            continue
        L += ["", ("Scenario models: `specs/robust.toml`'s NLP with n scenario slots, every "
                   "one filled (the set's corners, then members drawn with seed 7), built as "
                   "the tuner builds it (transcription and function, then its SQP instance), "
                   f"then {d['config']['max_iter_fixed']} SQP iterations {start} "
                   "(`bench/measure.py: scenario_scaling_job`)."), "",
              ("| scenario models | rows | transcription | SQP build | SQP iterations | "
               "per iteration | of it the QP | of it the Jacobian | total | status | "
               "rows not finite at the end |"),
              "|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in sc["rows"]:
            it = max(r["iterations"], 1)
            L.append(f"| {r['n_models']} | {r['rows']} | {r['transcription_s']:.2f} s | "
                     f"{r['sqp_build_s']:.2f} s | {r['iterations']} | "
                     f"{1e3 * r['per_iteration_s']:.1f} ms | {1e3 * r['qp_s'] / it:.1f} ms | "
                     f"{1e3 * r['jacobian_s'] / it:.1f} ms | {r['total_s']:.2f} s | "
                     f"{r.get('status', '-')} | {r.get('rows_not_finite', '-')} |")
        f = sc["fits"]
        L += ["", "Fitted exponents (time ~ x^a) against the number of scenario models / the "
              "NLP's rows:", ""]
        for k, what in (("per_iteration_s", "an SQP iteration"), ("qp_s", "its QP"),
                        ("jacobian_s", "its constraint Jacobian"),
                        ("transcription_s", "transcription"), ("sqp_build_s", "SQP build"),
                        ("total_s", "total")):
            L.append(f"- {what}: {_f(f[k]['models'])} / {_f(f[k]['rows'])}")
        L.append(f"- an SQP iteration between the two largest: {_f(f.get('tail'))} against rows")
    L += ["", "![cost growth](bench_scaling.png)"]
    return L + [""]


def _section_options(d: dict) -> list[str]:
    L = ["## 6. Speed options (measured, source unchanged)", ""]
    g = d["graph"]
    if g:
        L += [("Graph type, classical base grid; solve from the spec's initial values "
              "(median of the repeats) and from random draws:"), "",
              ("| graph | transcription | nlpsol | solve from spec init | of which f/g/derivatives "
              "| iterations (spec init; draws) | objective t (spec init) |"),
              "|---|---|---|---|---|---|---|"]
        for k, v in g.items():
            r0 = v["runs"][0]
            L.append(f"| {v['graph']} | {v['transcription_s']:.2f} s | {v['nlpsol_s']:.2f} s | "
                     f"{np.median(r0['wall_s']):.2f} s | {np.median(r0['fevals_s']):.2f} s | "
                     f"{r0['iterations']}; {', '.join(str(r['iterations']) for r in v['runs'][1:])}"
                     f" | {r0['f']:.10f} |")
    cg = d["codegen"]
    if cg:
        L += ["", ("Code generation (`solver.generate_dependencies` + gcc, loaded with "
              "`nlpsol(..., 'nlp.so')`); SX code generation is not tried: its C file is "
              "65 MB and gcc -O1 did not finish in 6 minutes (probe during development)."), "",
              ("| graph, flags | generate | compile | C size | solve interpreted | solve compiled "
              "| f/g/derivatives interpreted -> compiled |"), "|---|---|---|---|---|---|---|"]
        for k, v in cg.items():
            comp = v["compiled"]
            L.append(f"| {k} | {v['generate_s']:.2f} s | {v['compile_s']:.1f} s"
                     f"{' (' + v['error'] + ')' if v.get('error') else ''} | "
                     f"{v['c_bytes'] / 1e6:.1f} MB | {v['interpreted']['wall_s']:.2f} s | "
                     f"{_f(np.median(comp['wall_s']) if comp['wall_s'] else None)} s | "
                     f"{v['interpreted']['fevals_s']:.2f} -> "
                     f"{_f(np.median(comp['fevals_s']) if comp['fevals_s'] else None)} s |")
    w = d["warm"]
    if w and w.get("points"):
        pts = w["points"]
        L += ["", ("Warm starts between neighbouring Pareto points (rolloff.min_db), MX graph: "
              "iterations (seconds) to solve point i from point i-1's solution:"), "",
              ("| min_db | x only (the tuner) | full x (t, slacks kept) | x + multipliers, "
              "warm_start_init_point |"), "|---|---|---|---|"]
        tot = {"x_only": [0, 0.0], "full_x": [0, 0.0], "x_and_multipliers": [0, 0.0]}
        for p in pts:
            if "cold" in p:
                L.append(f"| {p['value']:.1f} | cold: {p['cold']['iterations']} "
                         f"({p['cold']['wall_s']:.2f} s) | | |")
                continue
            cells = []
            for k, acc in tot.items():
                acc[0] += p[k]["iterations"]
                acc[1] += p[k]["wall_s"]
                ok = p[k]["status"] == "Solve_Succeeded"
                cells.append(f"{p[k]['iterations']} ({p[k]['wall_s']:.2f} s)"
                             + ("" if ok else f" {p[k]['status']}"))
            L.append(f"| {p['value']:.1f} | " + " | ".join(cells) + " |")
        L.append("| sum | " + " | ".join(f"{v[0]} ({v[1]:.2f} s)" for v in tot.values()) + " |")
    sc = d["scaling"]
    if sc:
        L += ["", ("Scaling (Ipopt options; or the free x mapped to [0, 1] over their bounds), "
              "MX graph, from the spec's initial values and random draws:"), "",
              "| variant | iterations per start | total solve time | validated |",
              "|---|---|---|---|"]
        for k, v in sc.items():
            rs = v["runs"]
            L.append(f"| {k} | {', '.join(str(r['iterations']) for r in rs)} | "
                     f"{sum(r['wall_s'] for r in rs):.2f} s | "
                     f"{sum(r['validated'] for r in rs)}/{len(rs)} |")
    t, dg, ag = d["tune"], d["default_graph"], d["alt_graph"]
    a, b = t.get("classical default"), t.get(f"classical default, {ag} graph")
    if a and b:
        L += ["", (f"Whole tune, the tuner's graph ({dg}) against {ag}: classical default "
                   f"{_s(a['wall'])} vs {_s(b['wall'])} (build {_s(a['build'])} vs "
                   f"{_s(b['build'])}); objective {_f(a['objective_db'], '.6f')} vs "
                   f"{_f(b['objective_db'], '.6f')} dB."), "",
              (f"| start | {dg}: iterations, rounds, objective (dB) | {ag}: iterations, rounds, "
               "objective (dB) |"), "|---|---|---|"]
        for i, (u, v) in enumerate(zip(a["per_start"], b["per_start"])):
            L.append(f"| {i} | {u[0]}, {u[1]}, {_f(u[3], '.4f')} | {v[0]}, {v[1]}, "
                     f"{_f(v[3], '.4f')} |")
        L += ["", ("SX and MX evaluate the same formulas in a different order, so round-off "
                   "differs; short solves reach the same point, long non-convex ones may part, "
                   "and the multi-start's pick (objective plus soft-goal penalty) may change.")]
    a, b = t.get("classical 1 start"), t.get(f"classical 1 start, {ag} graph")
    if a and b:
        L += ["", (f"Single start, {dg} vs {ag}: {_s(a['wall'])} vs {_s(b['wall'])} (build "
                   f"{_s(a['build'])} vs {_s(b['build'])}); objective "
                   f"{_f(a['objective_db'], '.6f')} vs {_f(b['objective_db'], '.6f')} dB.")]
    return L + [""]


# --------------------------------------------------------------------------
# plot
# --------------------------------------------------------------------------

def plot_scaling(d: dict, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FuncFormatter, NullFormatter

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.4))
    panels = ((axes[0], "grid", "grid_points", "NLP grid points",
               [250, 500, 1000, 2000, 4000, 8000]),
              (axes[1], "plant", "n_modes", "plant modes", [9, 18, 36, 63, 90]))
    for ax, key, xk, xl, ticks in panels:
        for i, (name, rs) in enumerate(d[key]["series"].items()):
            x = np.array([r[xk] for r in rs], float)
            if len(x) == 0:
                continue
            fit = d[key]["fits"][name]
            for yk, style, what in (("total_s", "o-", "build + Ipopt"),
                                    ("solve_s", "s--", "Ipopt")):
                y = np.array([r[yk] for r in rs], float)
                a = fit.get(yk)
                ax.loglog(x, y, style, color=f"C{i}", ms=4,
                          label=f"{name}: {what}" + (f" (slope {a:.2f})" if a is not None else ""))
        if key == "grid":
            x0 = np.array([250.0, 8000.0])
            ax.loglog(x0, 0.3 * x0 / x0[0], "k:", lw=1, label="slope 1 (linear)")
        ax.set_xticks(ticks)
        ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.yaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel(xl)
        ax.set_ylabel(f"seconds (NLP build + {d['config']['max_iter_fixed']} Ipopt iterations)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    axes[0].set_title("cost against grid size (classical spec)")
    axes[1].set_title("cost against plant size (synthetic plants)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


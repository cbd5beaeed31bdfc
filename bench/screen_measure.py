"""Measure the vectorized screen (hsttune.judge.screen) against the exact member judge.

One process, sequential (HSTTUNE_WORKERS is irrelevant: member_verdicts is called
directly).  For the committed robust design and for the design with pid.kp scaled
by 0.8 and 1.2: time per member of both, per-requirement error of the screen's
slack, rank recall of the exact 10 worst among the screen's worst max(30, 10 %),
and whether a screen margin flags every exactly failing member.

    PYTHONPATH=. python bench/screen_measure.py [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from hsttune.judge.robust import member_requirements, member_verdicts, peak_members
from hsttune.judge.screen import KINDS, screen_slacks
from hsttune.spec.specfile import load_spec

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]
SPEC = ROOT / "specs" / "robust.toml"
DESIGN = ROOT / "results" / "robust" / "design.json"


def exact_slacks(spec, ctl, uset, members, names):
    out = np.full((len(members), len(names)), np.nan)
    units = np.full((len(members), len(names)), "", dtype=object)
    times = []
    unstable = np.zeros(len(members), dtype=bool)
    for i, m in enumerate(members):
        t0 = time.perf_counter()
        j = member_verdicts(spec, ctl, uset, m)
        times.append(time.perf_counter() - t0)
        d = {v.name: v.slack for v in j.verdicts}
        units[i] = [next((v.unit for v in j.verdicts if v.name == n), "") for n in names]
        unstable[i] = not j.stable
        out[i] = [(-np.inf if not j.stable else d.get(n, np.nan)) for n in names]
    return out, np.array(times), unstable, units


def measure(spec, params, uset, label, margin=1.0, repeats=5):
    ctl = spec.controller(params)
    members = uset.corners() + peak_members(spec, ctl, uset) + uset.sample(500, 7)
    reqs = [r for r in member_requirements(spec, uset, uset.nominal_plant) if r.kind in KINDS]
    names = [r.name for r in reqs]
    n = len(members)
    ex, t_ex, unstable, units = exact_slacks(spec, ctl, uset, members, names)
    t_sc, t_sc_ns = [], []
    det = {}
    screen_slacks(spec, ctl, uset, members, reqs, detail=det)  # the PM / GM parts, untimed
    for _ in range(repeats):
        t0 = time.perf_counter()
        sc = screen_slacks(spec, ctl, uset, members, reqs)
        t_sc.append((time.perf_counter() - t0) / n)
        t0 = time.perf_counter()
        screen_slacks(spec, ctl, uset, members, reqs, stability=False)
        t_sc_ns.append((time.perf_counter() - t0) / n)
    res = {"design": label, "members": n, "exact_unstable": int(unstable.sum()),
           "screen_unstable": int(np.isinf(sc).all(axis=1).sum()),
           "time_exact_ms_median": 1e3 * float(np.median(t_ex)),
           "time_screen_ms_per_member_median": 1e3 * float(np.median(t_sc)),
           "time_screen_nostab_ms_per_member_median": 1e3 * float(np.median(t_sc_ns)),
           "requirements": {}}
    k = max(30, int(np.ceil(0.1 * n)))
    fail_any = unstable | (ex < 0).any(axis=1)
    flag_any = (sc < margin).any(axis=1)
    for j, name in enumerate(names):
        fin = np.isfinite(ex[:, j]) & np.isfinite(sc[:, j])
        err = np.abs(sc[fin, j] - ex[fin, j])
        worst_ex = np.argsort(ex[:, j], kind="stable")[:10]
        worst_sc = set(np.argsort(sc[:, j], kind="stable")[:k].tolist())
        fail = ex[:, j] < 0
        d = {"unit": "deg/dB" if name == "margins" else "dB",
             "max_abs_err": float(err.max()), "p99_abs_err": float(np.percentile(err, 99)),
             "median_abs_err": float(np.median(err)),
             "worst_member_err": float(sc[np.argmin(ex[:, j]), j] - ex[np.argmin(ex[:, j]), j]),
             "exact_min": float(ex[fin, j].min()) if fin.any() else float("nan"),
             "screen_min": float(sc[fin, j].min()) if fin.any() else float("nan"),
             "recall10_in_topk": int(sum(i in worst_sc for i in worst_ex)), "topk": k,
             "exact_failing": int(fail.sum()),
             "failing_flagged_margin": int((fail & (sc[:, j] < margin)).sum()),
             "max_screen_slack_of_failing": float(sc[fail, j].max()) if fail.any() else None,
             "flagged": int((sc[:, j] < margin).sum())}
        near = fin & (np.abs(ex[:, j]) < 3.0)
        d["near_failing_n"] = int(near.sum())  # |exact slack| < 3 (dB or deg)
        d["near_failing_max_abs_err"] = float(err[near[fin]].max()) if near.any() else None
        d["false_alarms_at_0"] = int(((sc[:, j] < 0) & (ex[:, j] >= 0)).sum())
        if f"{name}.pm" in det:  # margins: the screen's value in the exact verdict's unit
            same = np.where(units[:, j] == "deg", det[f"{name}.pm"], det[f"{name}.gm"])
            e2 = np.abs(same - ex[:, j])[fin]
            d["same_unit_max_abs_err"] = float(e2.max())
            d["same_unit_p99_abs_err"] = float(np.percentile(e2, 99))
            d["unit_choice_differs"] = int(np.sum(fin & (np.abs(sc[:, j] - same) > 1e-12)))
        res["requirements"][name] = d
    res["any_failing"] = int(fail_any.sum())
    res["any_failing_flagged"] = int((fail_any & flag_any).sum())
    res["any_flagged"] = int(flag_any.sum())
    # the largest error rows for the report
    j = names.index("margins") if "margins" in names else 0
    fin = np.isfinite(ex[:, j]) & np.isfinite(sc[:, j])
    idx = np.argsort(-np.where(fin, np.abs(sc[:, j] - ex[:, j]), -1))[:3]
    res["margins_largest_err"] = [{"i": int(i), "label": members[i].label,
                                   "exact": float(ex[i, j]), "screen": float(sc[i, j])}
                                  for i in idx]
    return res


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--json")
    ap.add_argument("--margin", type=float, default=1.0)
    a = ap.parse_args()
    spec = load_spec(SPEC)
    uset = spec.uncertainty.build(spec.plant)
    with open(DESIGN) as fh:
        params = json.load(fh)["parameters"]
    out = []
    for scale in (1.0, 0.8, 1.2):
        p = dict(params)
        p["pid.kp"] = params["pid.kp"] * scale
        r = measure(spec, p, uset, f"committed, pid.kp x {scale:g}", a.margin)
        print(json.dumps(r, indent=1), flush=True)
        out.append(r)
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()

"""``make bench``: timings of hsttune -> results/bench.md, results/bench.json,
results/bench_scaling.png (issue 6).

Every measurement is an independent job run in a worker process; the jobs
are spread over ``BENCH_WORKERS`` lanes (default: up to 2, the machine's
cores), longest first (the robust judge's check, the full-set robust tune and
``make pareto SPEC=classical``, about 4 min, run alone before the lanes).  Each lane is
one single-threaded process (BLAS/OpenMP threads pinned to 1), so a job's
timing is that of a single-threaded run; the lane interference is measured
(the same tune alone vs. beside a busy lane) and reported.

Environment:
  BENCH_QUICK=1     small counts, for development (about 4 minutes)
  BENCH_STARTS=N    random starts for the success rate (default 24; goal 100)
  BENCH_WORKERS=W   parallel lanes (default min(2, cores))
  BENCH_BUDGET_S=S  soft limit: random-start and baseline jobs not started by
                    then are dropped, and the report says how many ran (default 480)

``bench/run.py --rewrite`` renders results/bench.md and the plot again from
the raw numbers in results/bench.json, without measuring.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import json
import multiprocessing as mp
import sys
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field

import measure as M
import writeup
from util import ROOT, default_graph, machine, uniform_draws

CLASSICAL, HINF = "specs/classical.toml", "specs/hinf.toml"
ROBUST = "specs/robust.toml"
DRAW_SEED = 20240613  # the random starts: draw i is the same for every N > i


def config() -> dict:
    quick = os.environ.get("BENCH_QUICK", "") not in ("", "0")
    c = {
        "quick": quick,
        "workers": int(os.environ.get("BENCH_WORKERS", str(min(2, os.cpu_count() or 1)))),
        "budget_s": float(os.environ.get("BENCH_BUDGET_S", "480")),
        "tune_repeats": {"classical": 3, "hinf": 2}, "single_repeats": 3,
        "cli_repeats": {"classical": 2, "hinf": 2},
        "import_repeats": 5, "solo_repeats": 3, "alt_tune_repeats": 2, "robust_repeats": 1,
        # the in-process tunes alone: ~0.2-0.4 s each, whose medians a loaded machine
        # moves by tens of ms (three samples of the second tune spanned 0.175-0.247 s)
        "solo_tune_repeats": 7,
        "pareto_cli_repeats": 1,
        "random_starts": int(os.environ.get("BENCH_STARTS", "24")),
        "baseline_starts": 5,  # the spec's initial values + the first 4 random draws
        "nocont_starts": 10,  # at most random_starts: the same draws, continuation off
        "pareto_points": 25, "warm_points": 6,  # 25: the goal's sweep, measured whole
        "grid_k_mx": [0.47, 1.0, 2.0, 4.0, 8.0, 15.5], "grid_k_sx": [0.47, 1.0, 2.0, 4.0],
        "plant_modes": [9, 18, 36, 63, 90], "max_iter_fixed": 15,
        "scenario_models": [1, 2, 4, 8, 16],
        "scaling_repeats": {"MX": 3, "SX": 2},
        "graph_solves": 3, "graph_draws": 1, "scaling_draws": 1,
        "codegen": [("MX", "-O0")], "codegen_timeout_s": 90.0,
    }
    if quick:
        c.update({"tune_repeats": {"classical": 1, "hinf": 0}, "single_repeats": 1,
                  "cli_repeats": {"classical": 1, "hinf": 0}, "import_repeats": 2,
                  "solo_repeats": 1, "solo_tune_repeats": 1, "alt_tune_repeats": 1,
                  "robust_repeats": 0,
                  "pareto_cli_repeats": 0,
                  "random_starts": int(os.environ.get("BENCH_STARTS", "4")),
                  "baseline_starts": 2, "nocont_starts": 2, "pareto_points": 2, "warm_points": 3,
                  "grid_k_mx": [0.47, 1.0, 2.0], "grid_k_sx": [0.47, 1.0],
                  "plant_modes": [9, 18], "scaling_repeats": {"MX": 1, "SX": 1},
                  "scenario_models": [1, 4],
                  "graph_solves": 1, "graph_draws": 1,
                  "scaling_draws": 1, "codegen": [("MX", "-O0")], "codegen_timeout_s": 60.0})
    return c


@dataclass
class Job:
    section: str
    key: str
    fn: object
    args: tuple
    est_s: float  # rough single-lane cost, for longest-first ordering
    optional: bool = False  # dropped when not started within the budget
    result: dict = field(default_factory=dict)


def jobs(c: dict) -> list[Job]:
    spec = M.spec_of(CLASSICAL)
    draws = uniform_draws(spec, max(c["random_starts"], c["baseline_starts"]), DRAW_SEED)
    J: list[Job] = []
    for sp, est in ((CLASSICAL, 45), (HINF, 25)):
        name = sp.split("/")[1].split(".")[0]
        J += [Job("tune", f"{name} default", M.tune_job, (sp, None), est)
              for _ in range(c["tune_repeats"][name])]
        J += [Job("tune", f"{name} 1 start", M.tune_job, (sp, 1), est / 8)
              for _ in range(c["single_repeats"])]
        J += [Job("tune", f"{name} default, second in process", M.tune_job,
                  (sp, None, None, True), est * 1.5) for _ in range(c["tune_repeats"][name])]
        J += [Job("cli", f"{name}", M.cli_job, (sp,), est + 4)
              for _ in range(c["cli_repeats"][name])]
    alt = "SX" if default_graph() == "MX" else "MX"  # the other graph type, for section 6
    J += [Job("tune", f"classical default, {alt} graph", M.tune_job, (CLASSICAL, None, alt), 60)
          for _ in range(c["alt_tune_repeats"])]
    J += [Job("tune", f"classical 1 start, {alt} graph", M.tune_job, (CLASSICAL, 1, alt), 6)
          for _ in range(c["single_repeats"])]
    J += [Job("imports", w, M.import_job, (w,), 1) for w in ("python", "hsttune.solve.tuner")
          for _ in range(c["import_repeats"])]
    J += [Job("imports", "importtime", M.importtime_job, (), 1)
          for _ in range(c["import_repeats"])]
    for mode, est in (("module", 150), ("cold", 40), ("warm", 30)):
        J.append(Job("pareto", mode, M.pareto_job, (CLASSICAL, mode, c["pareto_points"]),
                     est * c["pareto_points"] / 10))
    for graph, ks, est in (("MX", c["grid_k_mx"], lambda k: 0.2 * k**1.7),
                           ("SX", c["grid_k_sx"], lambda k: 4 * k)):
        for k in ks:
            J += [Job("grid", f"{graph} {k}", M.grid_scaling_job,
                      (CLASSICAL, k, graph, c["max_iter_fixed"]), est(k))
                  for _ in range(c["scaling_repeats"][graph])]
    for n in c["plant_modes"]:
        for grid in ("own", "fixed"):
            J += [Job("plant", f"MX {n} {grid}", M.plant_scaling_job,
                      (CLASSICAL, n, "MX", c["max_iter_fixed"], grid), 1 + n / 30)
                  for _ in range(c["scaling_repeats"]["MX"])]
    J += [Job(sec, f"{n}", M.scenario_scaling_job, (ROBUST, n, c["max_iter_fixed"], start),
              1 + 0.7 * n) for n in c["scenario_models"]
          for sec, start in (("scenarios", "spec"), ("scenarios_design", "design"))]
    gd = draws[:c["graph_draws"]]
    for graph, expand, est in (("SX", False, 12), ("MX", False, 6), ("MX", True, 12)):
        J.append(Job("graph", f"{graph}{' expand' if expand else ''}", M.graph_job,
                     (CLASSICAL, graph, expand, c["graph_solves"], gd), est))
    for graph, flags in c["codegen"]:
        J.append(Job("codegen", f"{graph} {flags}", M.codegen_job,
                     (CLASSICAL, graph, flags, c["graph_solves"], c["codegen_timeout_s"]),
                     30 if flags == "-O0" else 90))
    J.append(Job("warm", "rolloff", M.warm_job, (CLASSICAL, c["warm_points"]), 15))
    sd = draws[:c["scaling_draws"]]
    for v in list(M.SCALING_VARIANTS) + ["x normalized to bounds"]:
        J.append(Job("scaling", v, M.scaling_job, (CLASSICAL, v, sd), 10))
    J.sort(key=lambda j: -j.est_s)
    # optional jobs last, in index order, so a budget cut keeps a prefix of the draws
    for i in range(c["baseline_starts"]):
        d = None if i == 0 else draws[i - 1]
        for m in M.METHODS:
            J.append(Job("baseline", m, M.baseline_job, (CLASSICAL, i, d, m), 8, True))
    for i in range(c["random_starts"]):
        J.append(Job("random", "classical", M.random_start_job, (CLASSICAL, i, draws[i]), 15,
                     True))
    for i in range(min(c["nocont_starts"], c["random_starts"])):
        J.append(Job("random", "classical, no continuation", M.random_start_job,
                     (CLASSICAL, i, draws[i], False), 5, True))
    return J


def solo_tunes(c: dict) -> dict[str, list[dict]]:
    """With nothing else of the bench running (before the lanes start): the classical
    single-start tune (the reference for lane interference), the ``hsttune tune`` process
    of the classical spec, and the default classical tune, first and second in its
    process, with the machine's workers (its next starts run ahead on a forked child, as
    in ``make tune``; a lane's tunes have one worker)."""
    n = min(M.os.cpu_count() or 1, 4)
    k = c["solo_tune_repeats"]
    return {"classical 1 start": [M.tune_job(CLASSICAL, 1) for _ in range(k)],
            # the whole `hsttune tune` process, as a user runs it: its figure helper and
            # the tune's forked start use the other core, which a lane shares
            "cli classical": [M.cli_job(CLASSICAL) for _ in range(c["solo_repeats"])],
            "classical default": [M.tune_job(CLASSICAL, None, None, False, n)
                                  for _ in range(k)],
            "classical default, second in process": [
                M.tune_job(CLASSICAL, None, None, True, n) for _ in range(k)]}


def solo_robust(c: dict) -> list[dict]:
    """The robust judge's check, sequential and on forked workers, alternating (alone:
    the workers need the cores)."""
    n = M.os.cpu_count() or 1
    return [M.robust_check_job(w) for _ in range(c["robust_repeats"]) for w in (1, min(n, 4))]


def solo_robust_tune(c: dict) -> list[dict]:
    """The full-set robust tune, alone (issue 16's 60 s goal)."""
    return [M.robust_tune_job() for _ in range(c["robust_repeats"])]


def solo_pareto(c: dict) -> list[dict]:
    """``make pareto SPEC=classical`` as a process, alone (its sweeps use the cores)."""
    return [M.pareto_cli_job(CLASSICAL) for _ in range(c["pareto_cli_repeats"])]


def run_jobs(c: dict, todo: list[Job], t_start: float) -> dict:
    ctx = mp.get_context("fork")
    stats = {"dropped": [], "lanes": c["workers"]}
    with ProcessPoolExecutor(c["workers"], mp_context=ctx, initializer=M.warm_up) as pool:
        fut = {pool.submit(j.fn, *j.args): j for j in todo}
        pending = set(fut)
        while pending:
            done, pending = wait(pending, timeout=5.0, return_when=FIRST_COMPLETED)
            for f in done:
                if not f.cancelled():
                    fut[f].result = f.result()
            late = time.perf_counter() - t_start > c["budget_s"]
            if late:
                for f in list(pending):
                    if fut[f].optional and f.cancel():
                        pending.discard(f)
                        stats["dropped"].append(f"{fut[f].section} {fut[f].key} "
                                                f"#{fut[f].args[1]}")
            if done and sys.stderr.isatty():
                n_done = sum(1 for j in todo if j.result)
                print(f"\r  bench: {n_done}/{len(todo)} jobs, "
                      f"{time.perf_counter() - t_start:.0f} s", end="", file=sys.stderr, flush=True)
    if sys.stderr.isatty():
        print(file=sys.stderr)
    return stats


def rewrite() -> int:
    """``bench/run.py --rewrite``: results/bench.md and the plot again from
    results/bench.json's raw numbers (no measuring)."""
    d = json.loads((ROOT / "results" / "bench.json").read_text())
    s, raw = d["summary"], d["raw"]
    data = writeup.aggregate(raw, s["config"], s["machine"], s["schedule"], s["total_s"])
    (ROOT / "results" / "bench.json").write_text(json.dumps({"summary": data, "raw": raw},
                                                            indent=1, default=_json) + "\n")
    writeup.plot_scaling(data, ROOT / "results" / "bench_scaling.png")
    (ROOT / "results" / "bench.md").write_text(writeup.markdown(data))
    print("rewrote results/bench.md, results/bench.json, results/bench_scaling.png")
    return 0


def main() -> int:
    if "--rewrite" in sys.argv[1:]:
        return rewrite()
    t_start = time.perf_counter()
    c = config()
    info = machine()
    print(f"bench: {'QUICK ' if c['quick'] else ''}{c['workers']} lanes, "
          f"{c['random_starts']} random starts", file=sys.stderr)
    M.warm_up()
    solo = solo_tunes(c)
    robust = solo_robust(c)
    robust_tune = solo_robust_tune(c)
    pareto_cli = solo_pareto(c)
    todo = jobs(c)
    sched = run_jobs(c, todo, t_start)
    info["load_avg_end"] = list(os.getloadavg())
    raw: dict = {}
    for j in todo:
        if j.result:
            raw.setdefault(j.section, {}).setdefault(j.key, []).append(j.result)
    raw["solo"] = solo
    raw["robust"] = {"check": robust, "tune": robust_tune}
    raw["pareto_cli"] = {"classical": pareto_cli}
    total = time.perf_counter() - t_start
    (ROOT / "results").mkdir(exist_ok=True)
    try:
        data = writeup.aggregate(raw, c, info, sched, total)
    except Exception:  # a measured run is never lost to a writeup bug: keep its raw numbers
        keep = ROOT / "results" / "bench.raw-unwritten.json"
        keep.write_text(json.dumps({"raw": raw, "config": c, "machine": info,
                                    "schedule": sched, "total_s": total}, default=_json))
        print(f"bench: writeup failed; the raw numbers are in {keep}", file=sys.stderr)
        raise
    (ROOT / "results" / "bench.json").write_text(json.dumps({"summary": data, "raw": raw},
                                                            indent=1, default=_json) + "\n")
    writeup.plot_scaling(data, ROOT / "results" / "bench_scaling.png")
    (ROOT / "results" / "bench.md").write_text(writeup.markdown(data))
    print(f"wrote results/bench.md, results/bench.json, results/bench_scaling.png "
          f"({total:.0f} s)")
    return 0


def _json(o):
    import numpy as np

    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


if __name__ == "__main__":
    sys.exit(main())

"""Shared helpers of the benchmark: statistics, machine record, start draws,
and the two bench-only patches (SX or MX transcription, NLP cache across calls).

Nothing here edits ``hsttune``: the patches swap module attributes inside a
``with`` block and restore them on exit.
"""

from __future__ import annotations

import contextlib
import datetime
import os
import platform
import subprocess
import sys
import time
import types
from importlib import metadata
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def summary(values) -> dict:
    """Median, min, max and count of finite values (seconds or any unit)."""
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=float)
    if len(v) == 0:
        return {"n": 0, "median": None, "min": None, "max": None}
    return {"n": len(v), "median": float(np.median(v)), "min": float(v.min()),
            "max": float(v.max())}


def quartiles(values) -> dict:
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=float)
    if len(v) == 0:
        return {"n": 0}
    q = np.percentile(v, [0, 25, 50, 75, 100])
    return {"n": len(v), "min": float(q[0]), "q1": float(q[1]), "median": float(q[2]),
            "q3": float(q[3]), "max": float(q[4])}


class Clock:
    """Wall and process-CPU time of a block: ``with Clock() as c: ...; c.wall, c.cpu``."""

    def __enter__(self):
        self.w0, self.c0 = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc):
        self.wall = time.perf_counter() - self.w0
        self.cpu = time.process_time() - self.c0
        return False


def machine() -> dict:
    """CPU model, cores, Python and library versions, date, load, git state."""
    cpu = platform.processor() or "unknown"
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    versions = {}
    for pkg in ("casadi", "numpy", "scipy", "control", "matplotlib"):
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = "not installed"
    git = {}
    with contextlib.suppress(OSError, subprocess.SubprocessError):
        git["commit"] = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                                       capture_output=True, text=True, check=False).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "hsttune", "specs"], cwd=ROOT,
                               capture_output=True, text=True, check=False).stdout.split("\n")
        git["modified"] = [d[3:] for d in dirty if d.strip()]
    return {
        "cpu_model": cpu,
        "cores": os.cpu_count(),
        "python": sys.version.split()[0],
        "implementation": platform.python_implementation(),
        "platform": platform.platform(),
        "versions": versions,
        "date_utc": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "load_avg_start": list(os.getloadavg()),
        "threads_env": {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                                                       "MKL_NUM_THREADS")},
        "git": git,
    }


def uniform_draws(spec, n: int, seed: int) -> list[dict[str, float]]:
    """``n`` starts drawn uniformly inside the parameter bounds (the tuner's own)."""
    from hsttune.solve.tuner import uniform_starts

    return uniform_starts(spec, n, seed)


# --------------------------------------------------------------------------
# bench-only patches
# --------------------------------------------------------------------------

def default_graph() -> str:
    """The symbol type the tuner's transcription uses as is: "SX" or "MX"."""
    from hsttune.solve import transcription as constraints

    sym = getattr(constraints, "SYM", None)  # since 2e98e9a: a module constant
    return "MX" if sym is not None and sym.__name__ == "MX" else "SX"


@contextlib.contextmanager
def graph_transcription(kind: str | None):
    """Build :class:`hsttune.solve.transcription.Transcription` with ``casadi.SX`` or
    ``casadi.MX`` symbols (``None``: as the source has it).

    Newer source picks the type by ``constraints.SYM``; older source calls
    ``ca.SX`` directly, so there ``ca`` is swapped for a namespace whose
    ``SX`` is ``MX``.  The tuner's own ``nlpsol`` call is untouched.
    """
    import casadi as ca

    from hsttune.solve import transcription as constraints

    if kind is None or kind == default_graph():
        yield
        return
    target = getattr(ca, kind)
    if hasattr(constraints, "SYM"):
        saved = constraints.SYM
        constraints.SYM = target
        try:
            yield
        finally:
            constraints.SYM = saved
        return
    shim = types.SimpleNamespace(**{k: getattr(ca, k) for k in dir(ca) if not k.startswith("__")})
    shim.SX = target
    saved = constraints.ca
    constraints.ca = shim
    try:
        yield
    finally:
        constraints.ca = saved


_SHARED: dict = {}


def fresh_nlp_cache() -> None:
    """Empty the tuner's own NLP cache (``hsttune.solve.nlpcache``, where the source has
    one) and the bench's :func:`shared_nlp_cache`: the next tune builds as a new process."""
    import importlib

    _SHARED.clear()
    with contextlib.suppress(ImportError):
        importlib.import_module("hsttune.solve.nlpcache").clear()


@contextlib.contextmanager
def shared_nlp_cache():
    """Let every :func:`hsttune.solve.tuner.tune` call inside reuse NLPs built by earlier calls.

    Source with its own process-wide cache (``hsttune.solve.nlpcache``) does so
    already: nothing is patched.  Older source cached built NLPs per grid within
    one call; there this extends the cache to the whole process (keyed by the
    spec object, the grid and the Ipopt options), as a long-lived tuner object
    would.  There it shares the SQP instance too, whose qpOASES hot start carries
    state from one solve to the next (``hsttune.solve.session.Built``), so a start's
    result may depend on the starts the lane ran before it; the source's own cache
    builds the SQP instance per tune.
    """
    import importlib.util

    if importlib.util.find_spec("hsttune.solve.nlpcache") is not None:
        yield
        return
    from hsttune.solve import tuner as tuner

    base = tuner.Problem

    class Shared(base):  # type: ignore[misc, valid-type]
        def __init__(self, spec, opts):
            super().__init__(spec, opts)
            self._built = _SHARED.setdefault((id(spec), repr(sorted(opts.items()))), {})
            _SHARED.setdefault("_keep", []).append(spec)  # keep id(spec) unique

    tuner.Problem = Shared
    try:
        yield
    finally:
        tuner.Problem = base


@contextlib.contextmanager
def quiet_numerics():
    """Unstable candidates overflow the eq. (9) simulation: silence numpy there."""
    import warnings

    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        yield

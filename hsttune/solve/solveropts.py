"""The solvers' options, and a call with its output silenced: Ipopt (cold and warm) and
CasADi's ``sqpmethod`` with qpOASES, as :mod:`hsttune.solve.session` builds them."""

from __future__ import annotations

import contextlib
import io
import os
import sys

from hsttune.spec.specfile import Spec


def ipopt_options(spec: Spec, verbose: bool = False) -> dict:
    """Ipopt's options; ``verbose`` shows Ipopt's own iteration log."""
    return {
        "print_time": verbose,
        "ipopt.print_level": 5 if verbose else 0,
        "ipopt.sb": "yes",
        "ipopt.max_iter": spec.solver.max_iter,
        "ipopt.tol": spec.solver.tol,
        "ipopt.constr_viol_tol": 1e-8,
        # MUMPS' work-space estimate +1000 % (Ipopt's default) costs time at
        # every factorization; +10 % suffices for these KKT systems (Ipopt
        # raises it if MUMPS runs short): one classical start's Ipopt time
        # 1.05 s -> 0.80 s, same iterates
        "ipopt.mumps_mem_percent": 10,
        # MUMPS's ordering: QAMD, for the KKT matrix's quasi-dense rows (the Jacobian's
        # columns of the few parameters, one entry per constraint row).  Its automatic
        # choice picked the same up to ~15,000 rows (every committed result the same but
        # robust-paper's, 1e-13) and another above: the symbolic factorization of the
        # 29,103-row NLP (the classical grid x 15.5) took 2.8 s instead of 0.1 s, and 15
        # Ipopt iterations 6.1 s instead of 3.3 s (exponent against the grid 1.12 -> 0.97)
        "ipopt.mumps_pivot_order": 6,
        "ipopt.max_wall_time": spec.solver.ipopt_max_wall_s,
    }


def sqp_options(spec: Spec) -> dict:
    """CasADi's ``sqpmethod`` with qpOASES and a limited-memory Hessian, silent.

    On start 0 of specs/classical.toml it reaches Ipopt's optimum (Ms 4.374006 dB)
    in ~70 iterations and ~0.1 s against Ipopt's ~0.5 s; it validates fewer poor
    starts alone, so Ipopt (warm, then cold) stays the fallback when it fails.
    """
    return {"qpsol": "qpoases", "hessian_approximation": "limited-memory",
            "max_iter": spec.solver.sqp_max_iter, "tol_pr": 1e-8, "tol_du": spec.solver.tol,
            "print_header": False, "print_iteration": False, "print_time": False,
            "print_status": False, "error_on_fail": False,
            "qpsol_options": {"printLevel": "none", "error_on_fail": False}}


def silenced(fn, *args, **kw):
    """Call ``fn`` with its output discarded: qpOASES prints its licence banner on first
    use, whatever its print level, and an SQP attempt that meets a non-finite point
    prints CasADi warnings that do not matter (Ipopt takes over; the judge decides).
    CasADi's Python build writes through ``sys.stdout``/``sys.stderr``, C code to
    fds 1 and 2: both are silenced."""
    for stream in (sys.stdout, sys.stderr):  # None when the process started without it
        with contextlib.suppress(OSError, ValueError, AttributeError):
            stream.flush()
    saved = []
    for fd in (1, 2):
        try:
            saved.append(os.dup(fd))
        except OSError:  # closed (`hsttune tune ... >&-`): it stays on the null device
            saved.append(None)
    null = os.open(os.devnull, os.O_WRONLY)
    sink = io.StringIO()
    try:
        os.dup2(null, 1)
        os.dup2(null, 2)
        with contextlib.redirect_stdout(sink), contextlib.redirect_stderr(sink):
            return fn(*args, **kw)
    finally:
        for fd, s in zip((1, 2), saved):
            if s is not None:
                os.dup2(s, fd)
                os.close(s)
        os.close(null)


def warm_options(opts: dict) -> dict:
    """Resume from a primal-dual point: a re-solve after a grid refinement or
    from a neighbouring Pareto point takes 15-30 iterations instead of 70-140
    (a cold start begins at barrier parameter 0.1 and leaves the optimum
    first); barrier 1e-3 and pushes 1e-4 kept the rolloff front's optima,
    1e-4 and 1e-6 ended at worse local optima (results/bench.md, section 4)."""
    push = 1e-4
    return {**opts, "ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-3,
            "ipopt.warm_start_bound_push": push, "ipopt.warm_start_bound_frac": push,
            "ipopt.warm_start_slack_bound_push": push,
            "ipopt.warm_start_slack_bound_frac": push,
            "ipopt.warm_start_mult_bound_push": push}

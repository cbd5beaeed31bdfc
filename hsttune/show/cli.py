"""Command line: ``hsttune analyze``, ``tune``, ``synth``, ``pareto`` (also ``python -m hsttune``).

Exit status: 0 success; 1 the problem is infeasible (no validated design);
2 bad input (spec file, key or value); 130 interrupted.
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

from hsttune.show.outputs import say


class UserError(Exception):
    """Bad input: printed as one line, exit status 2."""


def _analyze(args: argparse.Namespace) -> int:
    from hsttune.show import figserver
    from hsttune.show.outputs import preflight

    try:
        with preflight(Path(args.out), "analyze") as lock:
            from hsttune.show.report import write_published

            figserver.start(close_fds=(lock.fd,))  # warms up while the metrics are computed
            rows = write_published(Path(args.out), args.delay)
    finally:
        figserver.stop()
    bad = [r for r in rows if not r.ok]  # written before anything is printed
    say(f"{args.out}: {len(rows) - len(bad)} of {len(rows)} reproduction checks pass")
    for r in bad:
        say(f"  FAIL {r.design}: {r.quantity}: paper {r.paper}, ours {r.ours:.4g}")
    return 0


def _tune(args: argparse.Namespace) -> int:
    from hsttune.spec.specfile import SpecError, load_spec

    try:
        spec = load_spec(args.spec)  # before importing casadi: bad input reports fast
    except SpecError as e:
        raise UserError(str(e)) from None
    if args.seed is not None and args.seed < 0:
        raise UserError(f"{args.spec}: --seed: is {args.seed} (expected an integer >= 0)")
    if spec.pareto:  # not the tune's, but said now: only `hsttune pareto` reported it
        from hsttune.spec.sweeps import parse_pareto

        try:
            parse_pareto(spec)
        except SpecError as e:
            say(f"warning: {e} (hsttune pareto will refuse it; this tune goes on)", err=True)
    out = Path(args.out) if args.out else Path("results") / spec.name
    from hsttune.show import figserver
    from hsttune.show.outputs import preflight

    try:
        with preflight(out, "tune", spec.name, spec.path) as lock:  # before any solving
            # forked before the judge's and the solver's imports (scipy among them: ~0.3 s),
            # which the helper does not need (casadi is imported already, by the interrupt
            # handling): while this process imports them, tunes and computes the published
            # designs' part of the report, the helper imports (and warms up) matplotlib
            figserver.start((lock.fd,))
            from hsttune.show.tunereport import write_tune_results
            from hsttune.solve.tuner import tune

            result = tune(spec, seed=args.seed, on_event=None if args.quiet else args.progress,
                          verbose=args.verbose)
            if result.success:  # the design is written before anything is printed
                write_tune_results(result, out)
    finally:
        figserver.stop()
    args.progress.end_line()
    say(result.summary())
    if not result.success:
        say(f"{args.spec}: no validated design; {out}/ left as it was", err=True)
        return 1
    say(f"wrote {out}/design.json and report.md")
    return 0


def _synth(args: argparse.Namespace) -> int:
    from hsttune.show.synth import run_cli

    return run_cli(args.name, Path(args.out), args.gamma)


def _pareto(args: argparse.Namespace) -> int:
    from hsttune.show.pareto import run_cli

    return run_cli(args.spec, Path(args.out) if args.out else None,
                   None if args.quiet else args.progress)


class _Parser(argparse.ArgumentParser):
    """Bad arguments: one line, exit 2, as bad input anywhere else (argparse printed its
    usage line first); ``--help`` still shows the usage."""

    def error(self, message: str):
        say(f"{self.prog}: {message} (expected: {self.prog} --help)", err=True)
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    from hsttune import __version__

    parser = _Parser(
        prog="hsttune", description=__doc__.splitlines()[0],
        epilog="Exit status: 0 done; 1 infeasible (no validated design); 2 bad input; "
               "130 interrupted.")
    parser.add_argument("--version", action="version", version=f"hsttune {__version__}")
    sub = parser.add_subparsers(dest="cmd", required=True, metavar="COMMAND")
    a = sub.add_parser("analyze", help="analyse the paper's published designs",
                       description="The paper's designs under the independent analysis: "
                                   "every reported figure, ours, the tolerance.")
    a.add_argument("--out", default="results/published",
                   help="results folder (default: %(default)s)")
    a.add_argument("--delay", default="paper", choices=["paper", "exact", "eq45"],
                   help="delay and sampling model (default: %(default)s; README)")
    a.set_defaults(func=_analyze)
    t = sub.add_parser("tune", help="tune a controller to a spec",
                       description="Seeded multi-start Ipopt tune of a spec; the independent "
                                   "analysis validates every candidate.")
    t.add_argument("spec", help="spec file (TOML, e.g. specs/classical.toml)")
    t.add_argument("--out", help="results folder (default: results/<spec name>)")
    t.add_argument("--seed", type=int, default=None,
                   help="multi-start seed (default: the spec's [solver] seed)")
    t.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    t.add_argument("--verbose", action="store_true", help="show Ipopt's own iteration log")
    t.set_defaults(func=_tune)
    y = sub.add_parser("synth", help="full-order H-infinity synthesis from the paper's weights",
                       description="Glover-Doyle synthesis of Sec. IV, factored into the "
                                   "paper's form of eqs. (14)-(16).")
    y.add_argument("name", help="'hinf' (the shipped synthesis spec) or a synthesis spec file")
    y.add_argument("--out", default="results/hinf-synthesis",
                   help="results folder (default: %(default)s)")
    y.add_argument("--gamma", type=float, default=None,
                   help="design bound gamma of eq. (B20) (default: the spec's gamma)")
    y.set_defaults(func=_synth)
    q = sub.add_parser("pareto", help="Pareto fronts of a spec's [pareto] sweeps",
                       description="Epsilon-constraint sweeps of the spec's [pareto] section; "
                                   "writes OUT/pareto/.")
    q.add_argument("spec", help="spec file with a [pareto] section")
    q.add_argument("--out", default=None,
                   help="results folder holding pareto/ (default: results/<spec name>)")
    q.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    q.set_defaults(func=_pareto)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "out", None) == "":  # was taken as no --out: the default folder written
        say(f"hsttune {args.cmd}: --out: is empty (expected a folder path)", err=True)
        return 2
    from hsttune.show.progress import Progress

    args.progress = Progress()
    from hsttune.solve.interrupt import on_signal, reset

    reset()
    signal.signal(signal.SIGTERM, on_signal)
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        signal.signal(signal.SIGINT, on_signal)  # an inherited "ignore" is respected
    from hsttune.show.outputs import COMMITTED, OutError

    done = len(COMMITTED)
    try:
        return args.func(args)
    except (UserError, OutError) as e:
        args.progress.end_line()
        say(str(e), err=True)
        return 2
    except KeyboardInterrupt:
        args.progress.end_line()
        written = COMMITTED[done:]  # the swap is the commit point: say what it means
        say("hsttune: interrupted; " + (f"{', '.join(written)} already written (complete)"
                                         if written else "existing results left as they were"),
             err=True)
        return 130


def _standard_fds() -> None:
    """A process started with stdin, stdout or stderr closed (``2>&-``) has the null
    device put there: else the first file it opened took fd 2, and what was meant for
    stderr went into it (a tune with stderr closed wrote nothing and exited 1)."""
    import os

    for fd, name in ((0, "stdin"), (1, "stdout"), (2, "stderr")):
        try:
            os.fstat(fd)
        except OSError:
            os.open(os.devnull, os.O_RDONLY if fd == 0 else os.O_WRONLY)  # the lowest: fd
        if getattr(sys, name) is None:  # Python left it None: a stream on the null device
            setattr(sys, name, open(fd, "r" if fd == 0 else "w", closefd=False))


def run() -> None:
    """The ``hsttune`` program: :func:`main` on ``sys.argv``, then exit at once.

    Tearing the interpreter down after a tune (freeing casadi's functions, numpy's and
    scipy's modules, ...) took 0.12-0.2 s.  By the time :func:`main` returns every file
    is written and closed, the lock released and the figure helper reaped; so the
    streams are flushed, logging is shut down and the process exits with main's status
    without that teardown.
    """
    import os

    _standard_fds()
    code = main()
    from hsttune.show import figserver

    figserver.stop()  # (already stopped by the commands that start it)
    if "logging" in sys.modules:
        sys.modules["logging"].shutdown()
    for stream in (sys.stdout, sys.stderr):  # None: the process started without it
        try:
            stream.flush()
        except (OSError, ValueError, AttributeError):
            pass
    os._exit(code)


if __name__ == "__main__":
    run()

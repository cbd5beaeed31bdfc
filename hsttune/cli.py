"""Command line: ``hsttune analyze``, ``hsttune tune``, ``hsttune synth``.

Exit status: 0 success; 1 the problem is infeasible (no validated design);
2 bad input (spec file, key or value); 130 interrupted.
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path


class UserError(Exception):
    """Bad input: printed as one line, exit status 2."""


def _analyze(args: argparse.Namespace) -> int:
    from .report import write_published

    _check_out(Path(args.out), marker="metrics.json")
    rows = write_published(Path(args.out), args.delay)
    bad = [r for r in rows if not r.ok]
    print(f"{args.out}: {len(rows) - len(bad)} of {len(rows)} reproduction checks pass")
    for r in bad:
        print(f"  FAIL {r.design}: {r.quantity}: paper {r.paper}, ours {r.ours:.4g}")
    return 0


def _check_out(out: Path, marker: str = "design.json") -> None:
    """Refuse to replace something that is not a results folder of ours."""
    if out.exists() and (not out.is_dir() or (any(out.iterdir()) and not (out / marker).exists())):
        raise UserError(f"{out}: --out: exists and is not a results folder (expected a new "
                        f"folder or one holding {marker})")


def _tune(args: argparse.Namespace) -> int:
    from .specs import SpecError, load_spec

    try:
        spec = load_spec(args.spec)  # before importing casadi: bad input reports fast
    except SpecError as e:
        raise UserError(str(e)) from None
    if args.seed is not None and args.seed < 0:
        raise UserError(f"{args.spec}: --seed: is {args.seed} (expected an integer >= 0)")
    out = Path(args.out) if args.out else Path("results") / spec.name
    _check_out(out)
    from .tuner import tune
    from .tunereport import write_tune_results

    result = tune(spec, seed=args.seed, progress=not args.quiet)
    print(result.summary())
    if result.success:
        write_tune_results(result, out)
    if not result.success:
        print(f"{args.spec}: no validated design; {out}/ left as it was", file=sys.stderr)
        return 1
    print(f"wrote {out}/design.json and report.md")
    return 0


def _synth(args: argparse.Namespace) -> int:
    from .synth import run_cli

    return run_cli(args.name, Path(args.out), args.gamma)


def _pareto(args: argparse.Namespace) -> int:
    from .pareto import run_cli

    return run_cli(args.spec, Path(args.out) if args.out else None)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="hsttune", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="cmd", required=True)
    a = sub.add_parser("analyze", help="analyse the paper's published designs")
    a.add_argument("--out", default="results/published")
    a.add_argument("--delay", default="paper", choices=["paper", "exact", "eq45"])
    a.set_defaults(func=_analyze)
    t = sub.add_parser("tune", help="tune a controller to a spec")
    t.add_argument("spec")
    t.add_argument("--out")
    t.add_argument("--seed", type=int, default=None)
    t.add_argument("--quiet", action="store_true")
    t.set_defaults(func=_tune)
    y = sub.add_parser("synth", help="full-order H-infinity synthesis from the paper's weights")
    y.add_argument("name", help="'hinf' (specs/hinf-synthesis.toml) or a synthesis spec file")
    y.add_argument("--out", default="results/hinf-synthesis")
    y.add_argument("--gamma", type=float, default=None, help="default: the spec's gamma")
    y.set_defaults(func=_synth)
    q = sub.add_parser("pareto", help="Pareto fronts of a spec's [pareto] sweeps")
    q.add_argument("spec")
    q.add_argument("--out", default=None, help="default results/<spec name>/")
    q.set_defaults(func=_pareto)
    args = parser.parse_args(argv)
    from .interrupt import on_signal

    signal.signal(signal.SIGTERM, on_signal)
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        signal.signal(signal.SIGINT, on_signal)  # an inherited "ignore" is respected
    try:
        return args.func(args)
    except UserError as e:
        print(e, file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("hsttune: interrupted; existing results left as they were", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

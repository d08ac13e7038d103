"""`nullimpact` command line: codegen, run, reproduce, bench, sweep, study."""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

from symbolic.errors import NullimpactError


def _cmd_codegen(args: argparse.Namespace) -> int:
    from symbolic.codegen import ensure_built
    from symbolic.manifest import BuildOptions
    from symbolic.robot import resolve_robot

    spec = resolve_robot(args.robot)
    options = BuildOptions(substeps=args.substeps, compiler=args.cc)
    result = ensure_built(spec, options, args.root)
    state = "built" if result.built else "up to date (no-op)"
    print(f"{spec.name} (n={spec.n}): {result.directory} {state} in {result.seconds:.2f} s")
    return 0


def _scenario(args: argparse.Namespace):
    from symbolic.errors import ConfigError

    from .scenario import STRATEGIES, Scenario, load_scenario, parse_q0

    sc = load_scenario(args.config) if args.config else Scenario()
    if getattr(args, "alpha", None) is not None:
        if not -90 < args.alpha < 90:
            raise ConfigError(f"--alpha = {args.alpha:g}: expected an angle in (-90, 90) degrees")
        sc = replace(sc, trajectory=replace(sc.trajectory, alpha_deg=args.alpha))
    if getattr(args, "strategy", None) is not None:
        sc = replace(sc, strategy=args.strategy)
    if getattr(args, "q0", None) is not None:
        value = args.q0
        if value not in ("optimal", "paper"):
            try:
                value = [float(x) for x in value.split(",")]
            except ValueError:
                raise ConfigError(f"--q0 = {args.q0!r}: expected optimal, paper or comma-separated angles") from None
        sc = replace(sc, q0=parse_q0(value, sc.robot.n, "command line", "--q0"))
    if getattr(args, "duration", None) is not None:
        if not args.duration > 0:
            raise ConfigError(f"--duration = {args.duration:g}: expected a positive number of seconds")
        sc = replace(sc, timing=replace(sc.timing, duration=args.duration))
    assert sc.strategy in STRATEGIES
    return sc


def _cmd_run(args: argparse.Namespace) -> int:
    from .experiment import run_scenario
    from .outputs import prepare_out_dir
    from .run_files import RUN_FILES, format_summary, write_run
    from .scenario import default_toml

    if args.print_config:
        print(default_toml())
        return 0
    sc = _scenario(args)
    out = prepare_out_dir(Path(args.out), RUN_FILES, args.force)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = run_scenario(sc)
    for w in caught:
        print(f"warning: {w.message}", file=sys.stderr)
    summary = write_run(result, out, figure=not args.no_plot)
    print(format_summary(summary))
    print(f"wrote {', '.join(sorted(RUN_FILES if not args.no_plot else RUN_FILES - {'run.png'}))} to {out}/")
    return 0 if summary["status"] == "ok" else 1


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from .reproduce import reproduce

    base = _scenario(args)
    _, claims = reproduce(Path(args.out), base, force=args.force)
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from .bench import run_bench
    from .outputs import write_json

    record = run_bench(rounds=args.rounds, duration=args.duration)
    if args.json:
        write_json(Path(args.json), record)
        print(f"wrote {args.json}")
    return 0


def _add_scenario_args(p: argparse.ArgumentParser, single: bool) -> None:
    from .scenario import STRATEGIES

    p.add_argument("--config", metavar="FILE.toml", help="scenario TOML (see --print-config); default: the paper's")
    if single:
        p.add_argument("--alpha", type=float, metavar="DEG", help="misalignment α in degrees, in (-90, 90)")
        p.add_argument("--strategy", choices=STRATEGIES, help="null-motion strategy (default velocity+force)")
        p.add_argument("--q0", metavar="optimal|paper|a,b,c", help="initial configuration")
        p.add_argument("--duration", type=float, metavar="S", help="simulated time in seconds")
    p.add_argument("--force", action="store_true", help="write into an output directory that holds other files")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="nullimpact",
        description="Impact reduction on unknown walls by null-space motion of a redundant arm.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("codegen", help="generate and compile the C library (cached by hash)")
    p.add_argument("--robot", default=None, help="robot TOML file (default: DDArm-II, Table 1)")
    p.add_argument("--substeps", type=int, default=5, help="RK4 substeps per control period")
    p.add_argument("--cc", default=None, help="C compiler (default: $NULLIMPACT_CC or gcc)")
    p.add_argument("--root", default=None, help="build cache directory (default: generated/)")
    p.set_defaults(func=_cmd_codegen)

    p = sub.add_parser("run", help="simulate one scenario; writes summary.json, trajectory.csv, run.png")
    _add_scenario_args(p, single=True)
    p.add_argument("--out", default="results/run", metavar="DIR", help="output directory (default results/run)")
    p.add_argument("--no-plot", action="store_true", help="skip run.png")
    p.add_argument("--print-config", action="store_true", help="print the default scenario TOML and exit")
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser("reproduce", help="the paper's study: 4 angles x 4 strategies, figures, report")
    _add_scenario_args(p, single=False)
    p.add_argument("--out", default="results", metavar="DIR", help="output directory (default results)")
    p.set_defaults(func=_cmd_reproduce)

    p = sub.add_parser("bench", help="time the simulation against a C floor, CasADi calls and NumPy")
    p.add_argument("--json", metavar="FILE", help="write the measurements as JSON (e.g. bench.json)")
    p.add_argument("--rounds", type=int, default=7, help="interleaved timing rounds after one warm-up")
    p.add_argument("--duration", type=float, default=1.5, help="simulated seconds per run")
    p.set_defaults(func=_cmd_bench)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except NullimpactError as exc:
        print(f"nullimpact {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        detail = f": {exc}" if str(exc) else ""
        print(f"nullimpact {args.command}: interrupted{detail}", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

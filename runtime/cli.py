"""`nullimpact` command line: codegen, run, reproduce, bench, sweep, study."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence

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
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except NullimpactError as exc:
        print(f"nullimpact {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"nullimpact {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

"""`nullimpact export`: the controller as a self-contained C99 package for a real-time loop.

Also the bridge between a simulated run and the package: the scenario's `ni_params` and the
per-sample inputs (t, q, q̇, the force at the sample, the sensor's noise samples) that
`example_replay` and `bench_step` read.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from nullimpact.errors import ConfigError
from nullimpact.vocab import RobotKind

if TYPE_CHECKING:  # the CLI imports this module to build its parser: keep that light

    from nullimpact.description.robot import Robot
    from nullimpact.description.scenario import Scenario

def resolve_export_robot(value: str | None, sc: Scenario) -> Robot:
    """--robot: a built-in name, a planar robot TOML or a .urdf; without it, the scenario's robot."""
    from nullimpact.description.builtin import is_spatial_robot
    from nullimpact.description.robot import PLANAR_ROBOTS, load_robot, robot_names

    if value is None:
        return sc.robot
    known = value.lower() in PLANAR_ROBOTS or is_spatial_robot(value)
    if not known and Path(value).suffix != ".toml" and not Path(value).exists():
        raise ConfigError(f"--robot = {value!r}: not a built-in robot ({robot_names()}), a robot TOML nor a .urdf file")
    return load_robot(value)


PACKAGE_MARKER = "README.md"
"""The package file moved in last: while it is present, the files beside it are of one export."""


def write_package(spec: Robot, out: Path, params: dict[str, object], source: str, names: set[str]) -> list[str]:
    """Write the package into a staging directory inside `out`, then move it into place as a whole.

    A write that fails (a full disk, a quota) leaves the previous package, or nothing, in `out`,
    never a truncated `ni_kernels.c` beside an old header; the failure is one OutputWriteError line.
    The package's own files replace the set `names` (stale built programs of an older package go).
    """
    from nullimpact.reports.outputs import OutputWriteError, file_set
    from nullimpact.symbolic.export import export_package

    try:
        with file_set(out, names, PACKAGE_MARKER) as staging:
            files = export_package(spec, staging, params, source)
    except OSError as exc:
        raise OutputWriteError(f"cannot write the exported package to {out}: {exc.strerror or exc}; "
                               "the previous contents of the directory are unchanged") from None
    return files


def _cmd_export(args: argparse.Namespace) -> int:
    from nullimpact.description.scenario import default_scenario, load_scenario
    from nullimpact.export import package_params
    from nullimpact.reports.outputs import prepare_out_dir
    from nullimpact.symbolic.export import PACKAGE_FILES

    sc = load_scenario(args.config) if args.config else default_scenario()
    spec = resolve_export_robot(args.robot, sc)
    out = prepare_out_dir(Path(args.out), set(PACKAGE_FILES), args.force)
    if args.config:
        if spec.kind != sc.robot.kind or (spec.kind is RobotKind.SPATIAL and spec.name != sc.robot.name):
            raise ConfigError(f"--config {args.config}: its robot is {sc.robot.name}, not --robot {spec.name}")
        source = f"scenario {args.config}"
    elif spec.kind is RobotKind.PLANAR:
        source = "the default scenario (the paper's section 5)"
    else:
        sc = default_scenario(spec)
        source = f"the default {spec.name} scenario (`nullimpact run --robot {spec.name}`)"
    files = write_package(spec, out, package_params(sc), source, set(PACKAGE_FILES))
    print(f"{spec.name} (n={spec.n}): wrote {len(files)} files to {out}/; build with: make -C {out}")
    return 0


def add_export_parser(sub: argparse._SubParsersAction) -> None:
    """Register `nullimpact export` on the CLI's subparsers."""
    p = sub.add_parser("export", help="write the controller as a self-contained C99 package (make -C DIR builds it)")
    p.add_argument("--robot", default=None,
                   help="built-in robot (DDArm-II, panda, iiwa14), planar robot TOML or .urdf (default: the scenario's)")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory for the package")
    p.add_argument("--config", metavar="FILE.toml",
                   help="scenario whose parameters go into example_params.txt (default: the robot's default scenario)")
    p.add_argument("--force", action="store_true", help="write into a directory that holds other files")
    p.set_defaults(func=_cmd_export)

"""`nullimpact export`: the controller as a self-contained C99 package for a real-time loop.

Also the bridge between a simulated run and the package: the scenario's `ni_params` and the
per-sample inputs (t, q, q̇, sensed force) that `example_replay` and `bench_step` read.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from symbolic.errors import ConfigError
from symbolic.robot import DDARM_II, RobotSpec, load_robot

if TYPE_CHECKING:  # the CLI imports this module to build its parser: keep that light
    import numpy as np

    from runtime.experiment.run import RunResult
    from runtime.experiment.scenario import Scenario

PLANAR_ROBOTS: dict[str, RobotSpec] = {DDARM_II.name.lower(): DDARM_II}
"""Planar robots `--robot` accepts by name (case-insensitive)."""


def robot_names() -> str:
    from symbolic.models.spatial_robot import BUILTIN_ROBOTS

    return ", ".join([s.name for s in PLANAR_ROBOTS.values()] + list(BUILTIN_ROBOTS))


def resolve_export_robot(value: str | None, sc: Scenario):
    """--robot: a built-in name, a planar robot TOML or a .urdf; without it, the scenario's robot."""
    from symbolic.models.spatial_robot import is_spatial_robot, resolve_chain

    if value is None:
        return sc.robot
    if value.lower() in PLANAR_ROBOTS:
        return PLANAR_ROBOTS[value.lower()]
    if is_spatial_robot(value):
        return resolve_chain(value)
    path = Path(value)
    if not path.suffix == ".toml" and not path.exists():
        raise ConfigError(f"--robot = {value!r}: not a built-in robot ({robot_names()}), a robot TOML nor a .urdf file")
    return load_robot(path)


def scenario_params(sc: Scenario) -> dict[str, object]:
    """The `ni_params` values of a scenario (the exported controller's parameter struct)."""
    return {
        "start": list(sc.trajectory.start),
        "direction": sc.direction.tolist(),
        "speed": sc.trajectory.speed,
        "ramp_time": sc.trajectory.ramp_time,
        "kp": list(sc.gains.kp),
        "kd": list(sc.gains.kd),
        "kn": sc.gains.kn,
        "kappa": sc.gains.kappa,
        # a name of kdjsd.NULL_FLOWS; scenarios gain gains.null_flow with the stable flow (issue 11)
        "null_flow": getattr(sc.gains, "null_flow", "paper"),
        "impact_threshold": sc.impact_threshold,
        "strategy": sc.strategy,
        "wall_normal": list(sc.wall.normal),
        "dt": sc.timing.dt,
        "max_condition": sc.limits.max_condition,
    }


def control_samples(result: RunResult) -> np.ndarray:
    """One row per control period of a run: t, q, q̇, sensed force at the sample.

    t is the controller's own clock (the memory's t, accumulated in steps of dt), and the
    state and force are the first substep row of each period: exactly what `period` saw.
    """
    import numpy as np

    from runtime.experiment.run import model_for

    model = model_for(result.scenario)
    raw = result.raw
    offs = model.substep_layout.offsets()
    rows = raw.sub[:: model.substeps]
    t = np.concatenate([[0.0], raw.z[:-1, model.memory_layout.offsets()["t"][0]]])
    cols = [rows[:, slice(*offs[name])] for name in ("q", "qd", "force")]
    return np.column_stack([t, *cols])


def write_samples_csv(path: Path, samples: np.ndarray, n: int, m: int) -> None:
    """The example programs' input CSV, printed with %.17g (bit-exact)."""
    import numpy as np

    header = ["t", *[f"q_{i + 1}" for i in range(n)], *[f"qd_{i + 1}" for i in range(n)],
              *[f"f_{i + 1}" for i in range(m)]]
    np.savetxt(path, samples, fmt="%.17g", delimiter=",", header=",".join(header), comments="")


def _cmd_export(args: argparse.Namespace) -> int:
    from symbolic.export import PACKAGE_FILES, export_package

    from runtime.experiment.scenario import default_scenario, load_scenario
    from runtime.reports.outputs import prepare_out_dir

    sc = load_scenario(args.config) if args.config else default_scenario()
    spec = resolve_export_robot(args.robot, sc)
    out = prepare_out_dir(Path(args.out), set(PACKAGE_FILES), args.force)
    if args.config:
        planar = isinstance(spec, RobotSpec)
        if planar != isinstance(sc.robot, RobotSpec) or (not planar and spec.name != sc.robot.name):
            raise ConfigError(f"--config {args.config}: its robot is {sc.robot.name}, not --robot {spec.name}")
        source = f"scenario {args.config}"
    elif isinstance(spec, RobotSpec):
        source = "the default scenario (the paper's section 5)"
    else:
        sc = default_scenario(spec)
        source = f"the default {spec.name} scenario (`nullimpact run --robot {spec.name}`)"
    files = export_package(spec, out, scenario_params(sc), source)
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

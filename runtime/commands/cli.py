"""`nullimpact` command line: codegen, run, reproduce, compare-plants, bench, sweep, study, safety, export."""

from __future__ import annotations

import argparse
import errno
import os
import re
import signal
import sys
import warnings
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any, TextIO, cast

from nullimpact.description import validation as v
from nullimpact.errors import ConfigError, NullimpactError, interrupt_behind
from nullimpact.vocab import PlantKind, Status


def _option(option: str) -> str:
    return f"option {option}"


def _count(option: str, value: int, low: int, high: int) -> int:
    """An integer option without a TOML key (--rounds, --workers)."""
    return v.integer(value, _option(option), option.lstrip("-"), ge=low, le=high)


def _budget(args: argparse.Namespace) -> None:
    """--max-memory GB: the budget for this command and its workers (nullimpact.budget)."""
    if getattr(args, "max_memory", None) is not None:
        from nullimpact.budget import set_budget

        set_budget(args.max_memory)


def _cmd_codegen(args: argparse.Namespace) -> int:
    import time

    from nullimpact.build.cache import cache_roots, find_build
    from nullimpact.build.key import BuildOptions, build_key, key_hash
    from nullimpact.build.manifest import CorruptBuild
    from nullimpact.description.robot import load_robot
    from nullimpact.description.scenario import check_field

    start = time.perf_counter()
    substeps = check_field("timing.substeps", args.substeps, _option("--substeps"))
    spec = load_robot(args.robot)
    options = BuildOptions(substeps=substeps, compiler=args.cc or None)
    digest = key_hash(build_key(spec, options))
    try:  # a no-op never imports CasADi (the build-time world)
        directory, _ = find_build(cache_roots(args.root), digest)
        state = "up to date (no-op)"
    except CorruptBuild:
        from nullimpact.symbolic.codegen import ensure_built

        result = ensure_built(spec, options, args.root)
        directory, state = result.directory, "built" if result.built else "up to date (no-op)"
    print(f"{spec.name} (n={spec.n}): {directory} {state} in {time.perf_counter() - start:.2f} s")
    return 0


SCENARIO_OPTIONS = (("alpha", "--alpha", "trajectory.alpha_deg"), ("strategy", "--strategy", "strategy"),
                    ("q0", "--q0", "q0"), ("duration", "--duration", "timing.duration"),
                    ("null_flow", "--null-flow", "gains.null_flow"))
"""Scenario options and the TOML key each one sets: validated by the scenario's own checks."""


def _scenario(args: argparse.Namespace):
    from nullimpact.description.scenario import Scenario, load_scenario, with_values

    _budget(args)
    sc = load_scenario(args.config) if args.config else Scenario()
    if getattr(args, "robot", None) is not None:
        sc = _robot_scenario(args)
    for attr, option, path in SCENARIO_OPTIONS:
        value = getattr(args, attr, None)
        if value is None:
            continue
        if attr == "q0" and value not in ("optimal", "paper"):
            try:
                value = [float(x) for x in value.split(",")]
            except ValueError:
                raise ConfigError(f"--q0 = {v.show(value)}: expected optimal, paper or comma-separated angles") from None
        sc = with_values(sc, {path: value}, _option(option))
    return _plant_options(sc, args)


def _robot_scenario(args: argparse.Namespace):
    """`--robot`: that robot's default scenario (spatial_setup for panda, iiwa14, a .urdf)."""
    from nullimpact.description.robot import load_robot
    from nullimpact.description.scenario import default_scenario

    if getattr(args, "config", None):
        raise ConfigError("--robot and --config: give the robot in the scenario file (robot = ...), not both")
    return default_scenario(load_robot(args.robot))


def _plant_options(sc, args: argparse.Namespace):
    """--plant and --wall-model on top of the scenario; MuJoCo refused up front if it is missing."""
    from nullimpact.description.scenario import check_plant
    from nullimpact.plants import require_mujoco

    if getattr(args, "plant", None) is not None:
        sc = replace(sc, plant=args.plant)
    if getattr(args, "wall_model", None) is not None:
        sc = replace(sc, wall=replace(sc.wall, model=args.wall_model))
    check_plant(sc.plant, sc.wall.model, "command line", spatial=sc.spatial)
    if sc.plant == PlantKind.MUJOCO:
        require_mujoco()
    return sc


def _cmd_run(args: argparse.Namespace) -> int:
    if args.print_config:  # the descriptions only: never loads a library
        from nullimpact.description.scenario import default_toml

        print(default_toml(_robot_scenario(args), args.robot) if args.robot else default_toml())
        return 0
    from nullimpact.experiment.run import run_scenario
    from nullimpact.reports.outputs import prepare_out_dir
    from nullimpact.reports.run_files import RUN_FILES, format_summary, write_run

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
    return 0 if summary["status"] == Status.OK else 1


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from nullimpact.studies.paper import reproduce

    reproduce(Path(args.out), _paper_drives_unless_configured(_paper_flow_unless_asked(_scenario(args), args), args),
              force=args.force)
    return 0


def _paper_drives_unless_configured(sc, args: argparse.Namespace):
    """reproduce --robot keeps the paper's idealised drives (no torque limit, no speed caps or
    faults), as the planar study does; a --config file says what it wants itself."""
    from nullimpact.vocab import Drives

    if sc.spatial and not getattr(args, "config", None):
        sc = replace(sc, limits=replace(sc.limits, drives=Drives.IDEAL, clip_torques=False))
    return sc


def _paper_flow_unless_asked(sc, args: argparse.Namespace):
    """reproduce and compare-plants are about the paper's method: eq. 17's flow unless --null-flow."""
    if getattr(args, "null_flow", None) is None:
        sc = replace(sc, gains=replace(sc.gains, null_flow="paper"))
    return sc


def _cmd_safety(args: argparse.Namespace) -> int:
    """`safety`: ISO/TS 15066 permissible speeds per body region and strategy (docs/safety.md)."""
    from nullimpact.description.scenario import check_field
    from nullimpact.reports.outputs import prepare_out_dir, save_figure, write_json
    from nullimpact.reports.safety_plots import format_table, plot_safety_speeds
    from nullimpact.studies.safety_speeds import body_model_of, region_names, safety_speeds

    cone = None if args.cone_deg is None else check_field("safety.cone_deg", args.cone_deg, _option("--cone-deg"))
    if args.json:
        _check_json_path(Path(args.json), args.json, "safety.json")
    sc = _robot_scenario(args) if args.robot is not None else _scenario(args)
    model = body_model_of(sc, args.config or "scenario")
    regions = region_names(model, args.region)
    out = prepare_out_dir(Path(args.out), {SAFETY_FIGURE}, args.force)
    study = safety_speeds(sc, model, regions, cone)
    for note in study.warnings:
        print(f"warning: {note}", file=sys.stderr)
    records = [r.to_dict() for r in study.records]
    print(f"{study.robot}: {study.body_model}")
    print(format_table(records))
    save_figure(plot_safety_speeds(records, robot=study.robot).figure, out / SAFETY_FIGURE)
    if args.json:
        write_json(Path(args.json), records)
    print(f"wrote {out / SAFETY_FIGURE}" + (f" and {args.json}" if args.json else ""))
    return 0


SAFETY_FIGURE = "safety_speeds.png"


def _robots(text: str) -> tuple[int, ...]:
    """Parse --robots: comma-separated link counts within the supported range."""
    from nullimpact.description.planar import MAX_LINKS, MIN_LINKS

    try:
        counts = tuple(int(part) for part in text.split(","))
    except ValueError:
        counts = ()
    if not counts or any(not MIN_LINKS <= n <= MAX_LINKS for n in counts):
        raise ConfigError(f"--robots = {text!r}: expected comma-separated link counts from {MIN_LINKS} to {MAX_LINKS}")
    repeated = next((n for i, n in enumerate(counts) if n in counts[:i]), None)
    if repeated is not None:
        raise ConfigError(f"--robots = {text!r}: {repeated} is listed twice; each link count is one scaling row")
    return counts


def _cmd_compare_plants(args: argparse.Namespace) -> int:
    from nullimpact.plants import require_mujoco
    from nullimpact.studies.plant_comparison import compare_plants

    require_mujoco()
    models = ("penalty", "mujoco") if args.walls == "both" else (args.walls,)
    compare_plants(Path(args.out), _paper_flow_unless_asked(_scenario(args), args), wall_models=models, force=args.force)
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from nullimpact.bench.planar import finite_record, run_bench
    from nullimpact.description.scenario import Scenario, with_values
    from nullimpact.reports.outputs import write_json

    _count("--rounds", args.rounds, 1, 1000)
    with_values(Scenario(), {"timing.duration": args.duration}, _option("--duration"))
    _budget(args)
    robots = _robots(args.robots)
    if args.json:  # fail now, not after minutes of timing
        _check_json_path(Path(args.json), args.json)
    if len(robots) < 2:
        print(f"note: --robots = {args.robots!r} is one size: no period_exponent fit (null in the JSON)", file=sys.stderr)
    record = run_bench(rounds=args.rounds, duration=args.duration, robots=robots)
    if args.json:
        notes: list[str] = []
        record = finite_record(record, notes)
        if notes:
            record["notes"] = notes
        write_json(Path(args.json), record)
        print(f"wrote {args.json}")
    return 0


def _check_json_path(path: Path, text: str, example: str = "bench.json") -> None:
    """--json FILE: a file that can be written (its directory exists or can be made, and is writable)."""
    from nullimpact.reports.outputs import ensure_writable_dir

    if path.is_dir() or text.endswith(("/", os.sep)):
        raise ConfigError(f"--json = {text!r} is a directory: give a file name, e.g. {os.path.join(text, example)}")
    if path.exists() and not os.access(path, os.W_OK):
        raise ConfigError(f"--json = {text!r}: the file exists and cannot be written")
    ensure_writable_dir(path.parent)


ROBOT_HELP = "robot TOML file (planar links, or a spatial [robot] table), a spatial built-in (panda, iiwa14) or a .urdf file"


def max_workers() -> int:
    """More local worker processes than 4 per core (at least 8) is a typo: each holds ~100 MB."""
    return max(8, 4 * (os.cpu_count() or 1))


SCHEDULER_ADDRESS = re.compile(r"^([a-z]+://)?(\[[0-9a-fA-F:.]+\]|[^\s/:\[\]]+):\d{1,5}$")
"""A Dask scheduler address: [protocol://]host:port."""


def _check_execution(args: argparse.Namespace) -> None:
    """--workers and --scheduler, checked before any run."""
    if args.workers is not None:
        _count("--workers", args.workers, 1, max_workers())
    if args.scheduler is not None and not SCHEDULER_ADDRESS.match(args.scheduler):
        raise ConfigError(f"--scheduler = {args.scheduler!r}: expected an address like tcp://host:8786")


def _sweep_and_report(spec, args: argparse.Namespace) -> int:
    from nullimpact.studies.sweep_report import sweep_and_report

    _check_execution(args)
    print(sweep_and_report(spec, Path(args.out), workers=args.workers, scheduler=args.scheduler, resume=args.resume,
                           progress=not args.no_progress, table_format=args.format, force=args.force))
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from nullimpact.sweeps.spec import load_sweep

    _budget(args)
    return _sweep_and_report(_with_null_flows(load_sweep(args.config), args.null_flow), args)


UNKNOWN_WALL_SAMPLES = 2500
STUDY_OUT = {"unknown-wall": "results/study", "robustness": "results/robustness", "safety": "results/study-safety"}


def _cmd_study(args: argparse.Namespace) -> int:
    _budget(args)
    if args.out is None:
        args.out = STUDY_OUT[args.name]
    _check_study_options(args)
    base = _robot_scenario(args) if args.robot is not None else None
    if args.name == "robustness":
        return _cmd_robustness(args, base)
    if args.name == "safety":
        return _cmd_safety_study(args, base)
    from nullimpact.studies.unknown_wall import unknown_wall_spec

    samples = _study_samples(args, UNKNOWN_WALL_SAMPLES)
    return _sweep_and_report(_with_null_flows(unknown_wall_spec(samples, args.seed, base), args.null_flow), args)


def _study_samples(args: argparse.Namespace, default: int) -> int:
    samples = default if args.samples is None else args.samples
    if samples < 2:  # the study's statistics need two; the upper bound is sweep.samples's
        raise ConfigError(f"option --samples: sweep.samples = {v.show(samples)}: expected an integer >= 2")
    return samples


def _cmd_robustness(args: argparse.Namespace, base) -> int:
    """`study robustness`: both null flows unless --null-flow says otherwise (docs/sweeps-and-studies.md)."""
    from nullimpact.studies.robustness import default_samples, robustness_design
    from nullimpact.studies.robustness_report import robustness_and_report

    _check_execution(args)
    design = robustness_design(_study_samples(args, default_samples(base)), args.seed, base)
    design = replace(design, spec=replace(design.spec, null_flows=_flow_list(args.null_flow or "both")))
    print(robustness_and_report(design, Path(args.out), workers=args.workers, scheduler=args.scheduler,
                                resume=args.resume, progress=not args.no_progress, table_format=args.format,
                                force=args.force))
    return 0


SAFETY_STUDY_OPTIONS = (("region", "--region"), ("cruise_speed", "--cruise-speed"), ("limited_duration", "--limited-duration"))


def _check_study_options(args: argparse.Namespace) -> None:
    """The safety study's own options belong to it alone."""
    if args.name != "safety":
        for attr, option in SAFETY_STUDY_OPTIONS:
            if getattr(args, attr, None) is not None:
                raise ConfigError(f"option {option}: only `study safety` takes it")
    elif args.null_flow is not None:
        raise ConfigError("option --null-flow: `study safety` runs the scenario's flow (the default, stable)")


def _cmd_safety_study(args: argparse.Namespace, base) -> int:
    """`study safety`: the unknown walls as ISO/TS 15066 body regions (docs/safety.md, "The safety study")."""
    from nullimpact.description.scenario import check_field
    from nullimpact.studies.safety_report import safety_study_and_report
    from nullimpact.studies.safety_speeds import body_model_of
    from nullimpact.studies.safety_study import default_samples, safety_design, transient_regions

    _check_execution(args)
    samples = _study_samples(args, default_samples(base))
    cruise = None if args.cruise_speed is None else check_field("trajectory.speed", args.cruise_speed,
                                                                   _option("--cruise-speed"))
    duration = None if args.limited_duration is None else check_field("timing.duration", args.limited_duration,
                                                                          _option("--limited-duration"))
    from nullimpact.description.scenario import Scenario

    model = body_model_of(base or Scenario())
    regions = transient_regions(model, args.region)
    design = safety_design(samples, args.seed, base, model, regions, cruise=cruise, duration=duration)
    print(safety_study_and_report(design, Path(args.out), workers=args.workers, scheduler=args.scheduler,
                                  resume=args.resume, progress=not args.no_progress, table_format=args.format,
                                  force=args.force))
    return 0


PAIRED_FLOWS = ("paper", "stable")
"""What `--null-flow both` runs: the paper's flow and the default one, paired on every sample."""


def _with_null_flows(spec, choice: str | None):
    """--null-flow on a sweep: one flow for every run, `both`, or a comma-separated list (each
    sample runs every flow listed, paired)."""
    if choice is None:
        return spec
    return replace(spec, null_flows=_flow_list(choice))


def _flow_list(choice: str) -> tuple[str, ...]:
    from nullimpact.description.scenario import NULL_FLOWS

    flows = PAIRED_FLOWS if choice == "both" else tuple(part.strip() for part in choice.split(","))
    for flow in flows:
        if flow not in NULL_FLOWS:
            raise ConfigError(f"option --null-flow: {flow!r}: expected one of {', '.join(NULL_FLOWS)}, "
                              "both, or a comma-separated list of them")
    return flows


def _add_null_flow_arg(p: argparse.ArgumentParser, both: bool) -> None:
    from nullimpact.description.scenario import NULL_FLOWS

    if not both:
        p.add_argument("--null-flow", choices=NULL_FLOWS,
                       help="null-space flow: stable (the default: bounded rate along the flow and step), "
                            "paper (eq. 17) or stable-exact (the first stable flow, bounded in every direction)")
        return
    p.add_argument("--null-flow", metavar="FLOWS",
                   help=f"null-space flow(s): one of {', '.join(NULL_FLOWS)}; both = paper,stable; or a "
                        "comma-separated list: every sample runs with each flow, paired")


def _add_execution_args(p: argparse.ArgumentParser, default_out: str | None, out_help: str | None = None) -> None:
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, metavar="N", help="local worker processes (default: core count)")
    where.add_argument("--scheduler", metavar="ADDRESS", help="Dask scheduler, e.g. tcp://host:8786 (pip install '.[cluster]')")
    p.add_argument("--out", default=default_out, metavar="DIR", help=f"output directory (default {out_help or default_out})")
    p.add_argument("--resume", action="store_true", help="continue an interrupted sweep in DIR, skipping finished runs")
    p.add_argument("--force", action="store_true", help="write into a directory that holds other files")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--format", choices=("parquet", "csv"), default="parquet",
                   help="runs table: runs.parquet (typed, with metadata; default) or runs.csv")
    _add_budget_arg(p)


def _add_budget_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--max-memory", type=float, metavar="GB",
                   help="memory budget: refuse runs estimated to need more (default 2 GB, or $NULLIMPACT_MAX_MEMORY)")


def _add_scenario_args(p: argparse.ArgumentParser, single: bool) -> None:
    from nullimpact.description.scenario import PLANTS, STRATEGIES, WALL_MODELS

    p.add_argument("--config", metavar="FILE.toml", help="scenario TOML (see --print-config); default: the paper's")
    p.add_argument("--robot", metavar="ROBOT", help=ROBOT_HELP + "; its default scenario")
    p.add_argument("--plant", choices=PLANTS, help="who integrates the arm (default embedded; mujoco needs the [mujoco] extra)")
    p.add_argument("--wall-model", choices=WALL_MODELS, help="MuJoCo plant: the project's spring wall (penalty) or MuJoCo contact")
    if single:
        p.add_argument("--alpha", type=float, metavar="DEG", help="misalignment α in degrees, in (-90, 90)")
        p.add_argument("--strategy", choices=STRATEGIES, help="null-motion strategy (default velocity+force)")
        p.add_argument("--q0", metavar="optimal|paper|a,b,c", help="initial configuration (angles: --q0=-0.6,2.2,1.5)")
        p.add_argument("--duration", type=float, metavar="S", help="simulated time in seconds")
    _add_null_flow_arg(p, both=False)
    p.add_argument("--force", action="store_true", help="write into an output directory that holds other files")
    _add_budget_arg(p)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="nullimpact",
        description="Impact reduction on unknown walls by null-space motion of a redundant arm.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("codegen", help="generate and compile the C library (cached by hash)")
    p.add_argument(
        "--robot",
        default=None,
        help="robot TOML file, a spatial built-in (panda, iiwa14) or a .urdf file (default: DDArm-II, Table 1)",
    )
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

    p = sub.add_parser("compare-plants", help="the paper's study on the embedded plant and on MuJoCo, side by side")
    p.add_argument("--config", metavar="FILE.toml", help="scenario TOML (see --print-config); default: the paper's")
    p.add_argument("--robot", metavar="ROBOT", help=ROBOT_HELP + "; its default scenario")
    p.add_argument("--wall-model", dest="walls", choices=("penalty", "mujoco", "both"), default="both",
                   help="MuJoCo wall model(s) to compare (default both)")
    p.add_argument("--out", default="results/compare", metavar="DIR", help="output directory (default results/compare)")
    p.add_argument("--force", action="store_true", help="write into an output directory that holds other files")
    p.set_defaults(func=_cmd_compare_plants)

    p = sub.add_parser("bench", help="time the simulation against a C floor, CasADi calls and NumPy")
    p.add_argument("--json", metavar="FILE", help="write the measurements as JSON (e.g. bench.json)")
    p.add_argument("--rounds", type=int, default=7, help="interleaved timing rounds after one warm-up")
    p.add_argument("--duration", type=float, default=1.5, help="simulated seconds per run")
    p.add_argument("--robots", default="3,5,8,12", metavar="N,N,...",
                   help="link counts of the scaling rows (tapered 1 m, 14 kg arms; default 3,5,8,12)")
    _add_budget_arg(p)
    p.set_defaults(func=_cmd_bench)

    p = sub.add_parser("sweep", help="many runs over a parameter grid or random samples, in parallel")
    p.add_argument("--config", required=True, metavar="SWEEP.toml", help="sweep file (docs/sweeps-and-studies.md)")
    _add_null_flow_arg(p, both=True)
    _add_execution_args(p, "results/sweep")
    p.set_defaults(func=_cmd_sweep)

    p = sub.add_parser("study", help="built-in studies; unknown-wall: random walls the controller does not know; "
                                     "robustness: the same walls with real sensors, latency, friction, walls and drives; "
                                     "safety: the same walls as ISO/TS 15066 body regions, with and without the speed limit")
    p.add_argument("name", choices=["unknown-wall", "robustness", "safety"], help="which study")
    p.add_argument("--samples", type=int, default=None,
                   help="random walls (unknown-wall: default 2500, each runs all four strategies; robustness: walls "
                        "per case, default 100 planar, 30 spatial; safety: default 30 planar, 20 spatial)")
    p.add_argument("--region", nargs="+", metavar="NAME",
                   help="safety: body regions (default: every region where transient contact is permitted)")
    p.add_argument("--cruise-speed", type=float, metavar="M/S",
                   help="safety: the speed-limited runs' cruise speed (default 1.5)")
    p.add_argument("--limited-duration", type=float, metavar="S",
                   help="safety: the speed-limited runs' duration (default 1.2 planar, 1.0 spatial)")
    p.add_argument("--seed", type=int, default=None, help="sampling seed (default 2026)")
    p.add_argument("--robot", metavar="ROBOT", help=ROBOT_HELP + " (spatial: random planes and β)")
    _add_null_flow_arg(p, both=True)
    _add_execution_args(p, None, "results/study; robustness: results/robustness; safety: results/study-safety")
    p.set_defaults(func=_cmd_study)

    p = sub.add_parser("safety", help="ISO/TS 15066 permissible speeds per body region and strategy, "
                                      "from the reflected mass at contact, and the clamped quasi-static check")
    p.add_argument("--config", metavar="FILE.toml", help="scenario TOML; its [safety] body_model and cone_deg")
    p.add_argument("--robot", metavar="ROBOT", help=ROBOT_HELP + "; its default scenario")
    p.add_argument("--region", nargs="+", metavar="NAME",
                   help="body regions (default: all of the body model); case and hyphens or underscores do not matter")
    p.add_argument("--cone-deg", type=float, metavar="D",
                   help="half-angle of the possible contact normals around the path, in (0, 90) (default safety.cone_deg)")
    p.add_argument("--json", metavar="FILE", help="write the records (one per region and strategy) as JSON")
    p.add_argument("--out", default="results/safety", metavar="DIR",
                   help=f"directory of the figure {SAFETY_FIGURE} (default results/safety)")
    p.add_argument("--force", action="store_true", help="write into an output directory that holds other files")
    p.set_defaults(func=_cmd_safety)

    from nullimpact.commands.export import add_export_parser

    add_export_parser(sub)
    return parser


BROKEN_PIPE_EXIT = 141
"""Exit code when the reader of stdout went away (`nullimpact codegen | true`): 128 + SIGPIPE, as shells do."""


def _tolerant_streams() -> None:
    """stdout and stderr that never raise on a character the locale cannot encode (α, × under
    LC_ALL=C): such a character is written as a backslash escape instead."""
    for stream in (sys.stdout, sys.stderr):
        reconfigure = getattr(stream, "reconfigure", None)
        if reconfigure is not None:
            try:
                reconfigure(errors="backslashreplace")
            except (ValueError, OSError):  # a closed or detached stream: nothing to protect
                pass


class StdoutError(OSError):
    """Standard output could not be written: its reader went away or its disk is full."""


class _GuardedStdout:
    """sys.stdout for the duration of a command: an OSError while writing or flushing it becomes a
    StdoutError, so `main` tells a broken stdout from any other OSError."""

    def __init__(self, stream: TextIO) -> None:
        self._stream = stream

    def write(self, text: str) -> int:
        try:
            return self._stream.write(text)
        except OSError as exc:
            raise StdoutError(exc.errno, exc.strerror) from exc

    def flush(self) -> None:
        try:
            self._stream.flush()
        except OSError as exc:
            raise StdoutError(exc.errno, exc.strerror) from exc

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stream, name)


def _drop_stdout(stream: TextIO) -> None:
    """Point stdout at /dev/null so the interpreter's flush at exit does not fail a second time."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, stream.fileno())
        os.close(devnull)
    except (OSError, ValueError):  # not a real file (a test's capture): nothing is flushed at exit
        pass


def main(argv: Sequence[str] | None = None) -> int:
    _tolerant_streams()
    stdout = sys.stdout
    sys.stdout = cast(TextIO, _GuardedStdout(stdout))
    command = "nullimpact"
    try:
        args = build_parser().parse_args(argv)  # --help writes to stdout too
        command = f"nullimpact {args.command}"
        code = int(args.func(args) or 0)
        sys.stdout.flush()  # a broken stdout fails here, inside the handlers, not at exit
        return code
    except NullimpactError as exc:
        print(f"{command}: error: {exc}", file=sys.stderr)
        return 2
    except StdoutError as exc:
        _drop_stdout(stdout)
        if exc.errno == errno.EPIPE:
            return BROKEN_PIPE_EXIT
        print(f"{command}: error: cannot write to standard output: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except BaseException as exc:
        interrupt = interrupt_behind(exc)  # also one that CasADi re-raised as a SystemError
        if interrupt is None:
            raise
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # later Ctrl-Cs: as quiet as the first
        detail = f": {interrupt}" if str(interrupt) else ""
        print(f"{command}: interrupted{detail}", file=sys.stderr)
        return 130
    finally:
        sys.stdout = stdout


if __name__ == "__main__":
    sys.exit(main())

"""`make bench`: the full paper scenario timed against its references, side by side.

Implementations, interleaved A B C D A B C D … in one process after a warm-up:

- project: `EmbeddedPlant.run` (the chunked loop, guards and log copy included);
- c_floor: the same generated `period` driven by C alone, as one whole-trajectory
  call (`chunk` with K = all periods), timed around the bare call;
- casadi_call: a Python loop calling the CasADi `period` Function with numpy arrays;
- numpy: the independent NumPy implementation (`nullimpact.oracle.numpy_reference`).

Also measured: `nullimpact codegen` from clean and as a no-op, and the peak RSS of
`nullimpact run`, each in a subprocess; the same run on the MuJoCo plant, both
wall models (runtime/plants/, when the [mujoco] extra is installed); and how the cost scales
with the robot: for each n in `robots`, a tapered planar arm of 1 m and 14 kg
(`nullimpact.description.planar.tapered_arm`) is built from clean in a subprocess, one bare `period` call is
timed on bound buffers, and the paper's scenario is run on it (median of 3 runs) with
strategy `none` (κ = 0 is a runtime parameter, so every kernel still runs; with the paper's κ
the null flow of the lighter tapered arms is too stiff for dt = 1 ms and the run would stop
early). `period_exponent` is the least-squares k of period_us ∝ n^k; and the exported C
controller (`export_bench`): single `ni_step` calls timed in C, with the static library's size.
"""

from __future__ import annotations

import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any, cast

import numpy as np

from nullimpact.bench.export import export_bench
from nullimpact.bench.flow_cost import (
    SENSING_OVERHEAD_TARGET,
    SPEED_LIMIT_OVERHEAD_TARGET,
    flow_cost_row,
    flow_periods_us,
    sensing_cost_row,
    speed_limit_cost_row,
)
from nullimpact.bench.spatial import format_spatial, spatial_row
from nullimpact.build.key import BuildOptions
from nullimpact.description.planar import RobotSpec, tapered_arm
from nullimpact.description.scenario import PAPER_SCENARIO
from nullimpact.experiment.parameters import initial_memory, scenario_theta
from nullimpact.experiment.run import model_for, resolve_q0
from nullimpact.loader import load_model
from nullimpact.plants.embedded import EmbeddedPlant

DEFAULT_ROBOTS = (3, 5, 8, 12)
"""Link counts of the scaling rows."""

TARGETS = {
    "project_ms": ("<=", 3.5),
    "ratio_c_floor": ("<=", 1.3),
    "speedup_numpy": (">=", 150.0),
    "speedup_casadi_call": (">=", 10.0),
    "codegen_clean_s": ("<=", 20.0),
    "codegen_noop_s": ("<=", 1.0),
    "run_peak_rss_mb": ("<=", 200.0),
    "period_exponent": ("<=", 2.0),
}
SCALING_TARGETS = {8: 20.0, 12: 40.0}
"""Codegen from clean (s) for the tapered n-link arm, where n is among the scaling rows."""


def machine() -> dict:
    cpu = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text(encoding="utf-8", errors="replace").splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform()}


class _Case:
    """Shared set-up of the α = 45°, velocity+force scenario (DDArm-II unless `robot`)."""

    def __init__(self, duration: float, robot: RobotSpec | None = None, root: Path | None = None) -> None:
        base = PAPER_SCENARIO  # the NumPy reference implements eq. 17 (the paper flow)
        if robot is not None:  # strategy none: the same kernels run (κ is a parameter), the run cannot diverge
            base = replace(base, robot=robot, strategy="none")
        self.sc = replace(base, timing=replace(base.timing, duration=duration))
        self.model = model_for(self.sc) if root is None else load_model(robot, root=root, build=False)
        self.q0 = resolve_q0(self.model, self.sc)
        self.theta = scenario_theta(self.model, self.sc)
        self.x0 = np.concatenate([self.q0, np.zeros(self.model.n)])
        self.z0 = initial_memory(self.model, self.sc)
        self.periods = self.sc.timing.n_periods


def _project(case: _Case):
    sim = EmbeddedPlant(case.model)

    def once() -> tuple[float, np.ndarray]:
        t = time.perf_counter()
        raw = sim.run(case.theta, case.x0, case.z0, case.periods, case.sc)
        return time.perf_counter() - t, raw.sub

    return once


def _c_floor(case: _Case):
    whole = load_model(case.sc.robot, options=BuildOptions(substeps=case.sc.timing.substeps, chunk=case.periods))
    fn = whole.library["chunk"]

    def once() -> tuple[float, np.ndarray]:
        # its own buffers: when the run is one default-size chunk, this is the EmbeddedPlant's
        # library, whose pointer tables the EmbeddedPlant moved to its logs
        for i, buf in enumerate(fn.inputs):
            fn.bind_input(i, buf.ctypes.data)
        for i, buf in enumerate(fn.outputs):
            fn.bind_output(i, buf.ctypes.data)
        fn.inputs[0][:, 0] = case.x0
        fn.inputs[1][:, 0] = case.z0
        fn.inputs[2][:, 0] = case.theta
        t = time.perf_counter()
        fn.call()
        elapsed = time.perf_counter() - t
        return elapsed, fn.outputs[2].T

    return once


def _casadi_call(case: _Case):
    from nullimpact.symbolic.functions import build_functions

    period = build_functions(case.sc.robot, BuildOptions(substeps=case.sc.timing.substeps), "bench")["period"]
    N, rows = case.model.substeps, case.model.substep_layout.size

    def once() -> tuple[float, np.ndarray]:
        log = np.zeros((case.periods * N, rows))
        t = time.perf_counter()
        x, z, noise = case.x0, case.z0, np.zeros(case.model.task_dim)
        for k in range(case.periods):
            xn, zn, sub, _ = period(x, z, case.theta, noise)
            x, z = np.asarray(xn).ravel(), np.asarray(zn).ravel()
            log[k * N : (k + 1) * N] = np.asarray(sub).T
        return time.perf_counter() - t, log

    return once


def _numpy(case: _Case):
    from nullimpact.oracle import numpy_reference as ref

    robot = cast(RobotSpec, case.sc.robot)  # the NumPy reference is planar
    arm = ref.NumpyArm(robot)

    def once() -> tuple[float, np.ndarray]:
        t = time.perf_counter()
        z0 = case.z0[: ref.IDEAL_MEMORY.size]  # the reference's memory: u, impacted, t
        res = ref.simulate(robot, case.theta, case.x0, z0, case.periods, case.sc.timing.substeps, arm=arm)
        return time.perf_counter() - t, res.log_sub

    return once


PLANT_TARGET_MS = 500.0
"""One planar run on MuJoCo (a validation path, not the hot path): at most 0.5 s."""


def _mujoco_runs(case: _Case, rounds: int) -> dict:
    """Per-run ms of the same scenario on MuJoCo, each wall model (skipped without the extra)."""
    from nullimpact.description.scenario import WALL_MODELS, WallModel
    from nullimpact.errors import ConfigError
    from nullimpact.plants import require_mujoco

    try:
        require_mujoco()
    except ConfigError as exc:
        return {"skipped": str(exc)}
    from nullimpact.plants.mujoco_plant import MujocoPlant

    out = {}
    for wall in WALL_MODELS:
        region = "hands and fingers" if wall == WallModel.BODY else ""  # a body wall needs its region
        sc = replace(case.sc, plant="mujoco", wall=replace(case.sc.wall, model=wall, region=region))
        sim = MujocoPlant(case.model)
        times = []
        for r in range(rounds + 1):  # round 0 is the warm-up
            t = time.perf_counter()
            sim.run(case.theta, case.x0, case.z0, case.periods, sc)
            if r:
                times.append((time.perf_counter() - t) * 1e3)
        out[f"mujoco_{'native' if wall == 'mujoco' else wall}_ms"] = statistics.median(times)
    return out


def _timed_subprocess(cmd: list[str]) -> tuple[float, float, int]:
    """(seconds, peak RSS in MB, exit code) of one child process."""
    t = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    elapsed = time.perf_counter() - t
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        assert proc.stderr is not None  # stderr=PIPE
        raise RuntimeError(f"{' '.join(cmd)} failed: {proc.stderr.read().decode()[-2000:]}")
    return elapsed, usage.ru_maxrss / 1024.0, proc.returncode


def _cli() -> list[str]:
    return [sys.executable, "-m", "nullimpact.commands.cli"]


def _robot_toml(spec: RobotSpec, path: Path) -> Path:
    lines = [f'name = "{spec.name}"']
    for link in spec.links:
        lines += ["", "[[links]]", *(f"{key} = {getattr(link, key)!r}" for key in ("length", "com", "mass", "inertia"))]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def _period_us(model, theta: np.ndarray, x0: np.ndarray, z0: np.ndarray, calls: int = 200) -> float:
    """Median of 5 timings of `calls` bare `period` calls on bound buffers (µs per call)."""
    return flow_periods_us(model, {"": theta}, x0, z0, calls)[""]


STABLE_RATIO_TARGETS = {3: 1.5, 8: 2.0, 12: 3.0, "panda": 2.0, "iiwa14": 2.0}
"""Per-period cost of the stable flow over the paper's, by planar link count or spatial robot."""


def _scaling_row(n: int, duration: float, tmp: Path) -> dict:
    """Clean codegen (subprocess), bare period and one paper-scenario run for the tapered n-link arm."""
    spec = tapered_arm(n)
    root = tmp / f"scaling-{n}"
    clean_s, _, _ = _timed_subprocess(_cli() + ["codegen", "--robot", str(_robot_toml(spec, tmp / f"{spec.name}.toml")),
                                                "--root", str(root)])
    case = _Case(duration, robot=spec, root=root)
    sim = EmbeddedPlant(case.model)
    runs = [sim.run(case.theta, case.x0, case.z0, case.periods, case.sc) for _ in range(4)]  # 1 warm-up
    return {"n": n, "codegen_clean_s": clean_s, "period_us": _period_us(case.model, case.theta, case.x0, case.z0),
            "run_ms": statistics.median(r.wall_time_s for r in runs[1:]) * 1e3, "status": runs[-1].status,
            **flow_cost_row(case.model, case.sc, case.q0), **sensing_cost_row(case.model, case.sc, case.q0),
            **speed_limit_cost_row(case.model, case.sc, case.q0)}


def period_exponent(rows: list[dict]) -> float | None:
    """Least-squares k in period_us ∝ n^k; None with fewer than two sizes (no fit, never a NaN in bench.json)."""
    if len({r["n"] for r in rows}) < 2:
        return None
    logs_n = np.log([r["n"] for r in rows])
    logs_t = np.log([r["period_us"] for r in rows])
    return float(np.polyfit(logs_n, logs_t, 1)[0])


SPATIAL_ROBOTS = ("panda", "iiwa14")


def _spatial_codegen(tmp: Path) -> Callable[[str], tuple[float, float]]:
    def timed(robot: str) -> tuple[float, float]:
        root = tmp / f"cache-{robot}"
        clean_s, _, _ = _timed_subprocess(_cli() + ["codegen", "--robot", robot, "--root", str(root)])
        noop_s, _, _ = _timed_subprocess(_cli() + ["codegen", "--robot", robot, "--root", str(root)])
        return clean_s, noop_s

    return timed


def run_bench(rounds: int = 7, duration: float = 1.5, numpy_duration: float | None = None, echo=print,
              robots: tuple[int, ...] = DEFAULT_ROBOTS,
              export_robots: tuple[str, ...] = ("DDArm-II", "panda", "iiwa14"),
              spatial: tuple[str, ...] = SPATIAL_ROBOTS) -> dict:
    """Measure everything; returns the `bench.json` record (`spatial`: robots of the spatial rows)."""
    case = _Case(duration)
    impls = {"project": _project(case), "c_floor": _c_floor(case), "casadi_call": _casadi_call(case)}
    np_case = case if numpy_duration is None else _Case(numpy_duration)
    impls["numpy"] = _numpy(np_case)
    times: dict[str, list[float]] = {k: [] for k in impls}
    logs = {}
    for r in range(rounds + 1):  # round 0 is the warm-up
        for name, once in impls.items():
            elapsed, log = once()
            if r:
                times[name].append(elapsed)
            logs[name] = log
    ref_log = logs["project"]
    agree = {
        "c_floor_max_abs_diff": float(np.max(np.abs(logs["c_floor"] - ref_log))),
        "casadi_call_max_abs_diff": float(np.max(np.abs(logs["casadi_call"] - ref_log))),
    }
    n_np = logs["numpy"].shape[0]
    scale = np.maximum(np.abs(ref_log[:n_np]), 1.0)
    agree["numpy_max_rel_diff"] = float(np.max(np.abs(logs["numpy"] - ref_log[:n_np]) / scale))
    per_run = {k: [t * 1e3 * (case.periods / np_case.periods if k == "numpy" else 1) for t in v] for k, v in times.items()}
    med = {k: statistics.median(v) for k, v in per_run.items()}
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "cache"
        clean_s, _, _ = _timed_subprocess(_cli() + ["codegen", "--root", str(root)])
        noop_s, _, _ = _timed_subprocess(_cli() + ["codegen", "--root", str(root)])
        _, rss_mb, _ = _timed_subprocess(_cli() + ["run", "--out", str(Path(tmp) / "run"), "--duration", str(duration)])
        scaling = [_scaling_row(n, duration, Path(tmp)) for n in robots]
        spatial_rows = [spatial_row(robot, rounds, duration, _spatial_codegen(Path(tmp))) for robot in spatial]
    record: dict[str, Any] = {
        "machine": machine(),
        "scenario": {"alpha_deg": case.sc.trajectory.alpha_deg, "strategy": case.sc.strategy, "duration_s": duration,
                     "periods": case.periods, "substeps": case.sc.timing.substeps},
        "rounds": rounds,
        "times_ms": per_run,
        "project_ms": med["project"],
        "c_floor_ms": med["c_floor"],
        "numpy_ms": med["numpy"],
        "casadi_call_ms": med["casadi_call"],
        "numpy_extrapolated_from_s": np_case.sc.timing.duration,
        "ratio_c_floor": med["project"] / med["c_floor"],
        "speedup_numpy": med["numpy"] / med["project"],
        "speedup_casadi_call": med["casadi_call"] / med["project"],
        "codegen_clean_s": clean_s,
        "codegen_noop_s": noop_s,
        "run_peak_rss_mb": rss_mb,
        "agreement": agree,
        "scaling": scaling,
        "period_exponent": period_exponent(scaling),
        "plants_ms": {"embedded": med["project"], **_mujoco_runs(case, min(rounds, 3))},
        "spatial": spatial_rows,
    }
    targets = dict(TARGETS)
    for row in scaling:
        if row["n"] in SCALING_TARGETS:
            key = f"codegen_clean_s_n{row['n']}"
            record[key] = row["codegen_clean_s"]
            targets[key] = ("<=", SCALING_TARGETS[row["n"]])
    for row in [*scaling, *spatial_rows]:
        which = row.get("n", row.get("robot"))
        if which in STABLE_RATIO_TARGETS:
            key = f"stable_ratio_{'n' if isinstance(which, int) else ''}{which}"
            record[key] = row["stable_ratio"]
            targets[key] = ("<=", STABLE_RATIO_TARGETS[which])
        if "sensing_overhead" in row and (which == 3 or which == "panda"):
            key = f"sensing_overhead_{'n' if isinstance(which, int) else ''}{which}"
            record[key] = row["sensing_overhead"]
            targets[key] = ("<=", SENSING_OVERHEAD_TARGET)
        if "speed_limit_overhead" in row and which == "panda":
            record["speed_limit_overhead_panda"] = row["speed_limit_overhead"]
            targets["speed_limit_overhead_panda"] = ("<=", SPEED_LIMIT_OVERHEAD_TARGET)
    record["targets"] = {k: _target(record[k], op, lim) for k, (op, lim) in targets.items()}
    if record["period_exponent"] is None:
        record["targets"]["period_exponent"]["note"] = "no fit: the scaling rows need at least two sizes (--robots)"
    record["plant_targets"] = {k: {"target": f"<= {PLANT_TARGET_MS:g}", "value": v, "met": v <= PLANT_TARGET_MS}
                               for k, v in record["plants_ms"].items() if k.startswith("mujoco_")}
    echo(format_bench(record))
    if spatial_rows:
        echo("\n" + format_spatial(spatial_rows))
    record["export"] = export_bench(export_robots, echo=echo)
    return record


def _target(value: float | None, op: str, limit: float) -> dict[str, Any]:
    """A target's record entry; `met` is None when there is no value to compare."""
    met = None if value is None else value <= limit if op == "<=" else value >= limit
    return {"target": f"{op} {limit:g}", "value": value, "met": met}


def finite_record(value: Any, notes: list[str], path: str = "") -> Any:
    """`value` with every NaN or infinity replaced by None (JSON has neither), each one noted in `notes`."""
    if isinstance(value, float) and not math.isfinite(value):
        notes.append(f"{path or 'value'} was {value} (not a finite measurement): written as null")
        return None
    if isinstance(value, dict):
        return {k: finite_record(x, notes, f"{path}.{k}" if path else str(k)) for k, x in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite_record(x, notes, f"{path}[{i}]") for i, x in enumerate(value)]
    return value


def format_bench(rec: dict) -> str:
    m = rec["machine"]
    lines = [f"machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}",
             f"scenario: α = {rec['scenario']['alpha_deg']:g}°, {rec['scenario']['strategy']}, "
             f"{rec['scenario']['duration_s']:g} s = {rec['scenario']['periods']} periods × {rec['scenario']['substeps']} RK4 substeps; "
             f"{rec['rounds']} interleaved rounds after a warm-up",
             "", f"{'implementation':<14} {'median ms':>10} {'min ms':>9} {'max ms':>9} {'× project':>10}"]
    for name in ("project", "c_floor", "casadi_call", "numpy"):
        v = rec["times_ms"][name]
        ratio = statistics.median(v) / rec["project_ms"]
        lines.append(f"{name:<14} {statistics.median(v):>10.3f} {min(v):>9.3f} {max(v):>9.3f} {ratio:>10.2f}")
    if rec["numpy_extrapolated_from_s"] != rec["scenario"]["duration_s"]:
        lines.append(f"(numpy timed on {rec['numpy_extrapolated_from_s']:g} s and scaled to the full duration)")
    plants = rec.get("plants_ms", {})
    lines.append("per-run time by plant: " + ", ".join(
        f"{k.removesuffix('_ms').replace('_', '/')} {v:.1f} ms" if isinstance(v, float) else f"{k}: {v}" for k, v in plants.items()))
    lines.append("")
    for k, t in {**rec["targets"], **rec.get("plant_targets", {})}.items():
        if t["value"] is None:
            lines.append(f"----  {k:<20} {'—':>10}   target {t['target']} ({t.get('note', 'no value')})")
            continue
        lines.append(f"{'PASS' if t['met'] else 'FAIL'}  {k:<20} {t['value']:>10.3f}   target {t['target']}")
    if rec["scaling"]:
        lines += ["", f"{'n':>3} {'codegen clean s':>16} {'period µs':>10} {'run ms':>8}  {'paper µs':>9} {'stable µs':>9} "
                      f"{'stable/paper':>12}  status"]
        for row in rec["scaling"]:
            lines.append(f"{row['n']:>3} {row['codegen_clean_s']:>16.1f} {row['period_us']:>10.2f} {row['run_ms']:>8.2f}  "
                         f"{row['period_paper_us']:>9.2f} {row['period_stable_us']:>9.2f} {row['stable_ratio']:>12.2f}  {row['status']}")
        exponent = rec["period_exponent"]
        lines.append(f"period ∝ n^{exponent:.2f}" if exponent is not None else "period ∝ n^k: no fit from a single size")
    a = rec["agreement"]
    lines.append(f"\nagreement with project log: c_floor max |Δ| = {a['c_floor_max_abs_diff']:.1e}, "
                 f"casadi_call max |Δ| = {a['casadi_call_max_abs_diff']:.1e}, numpy max rel = {a['numpy_max_rel_diff']:.1e}")
    lines.append("floor p99.9: the same machine's tail for a plain loop as long as the median call "
                 "(what interrupts and the scheduler add; a real-time core with isolcpus/nohz_full removes it)")
    return "\n".join(lines)

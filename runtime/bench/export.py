"""`make bench`, section *exported C controller*: single `ni_step` calls of the exported package.

Each robot's package is exported, built with `EXPORT_OPT` and run by its own `bench_step`
(bench_step.c: mlockall, a pre-faulted stack, warm-up calls reported apart, each call timed
alone with CLOCK_MONOTONIC), once as scheduled and once under SCHED_FIFO, pinned to the last
CPU as a real-time loop pins itself. The inputs are the samples of a real runtime run (the
paper's for DDArm-II, the default spatial scenario's for Panda and iiwa14), so the eq. 18
switch is timed on both sides. In the same rounds, bench_step times a plain arithmetic loop
as long as ni_step's median and an empty call: the machine's own tail for work that long.
A third, shorter run (`PACED_CALLS`, SCHED_FIFO) sleeps to each 1 ms tick before the call, as a
1 kHz loop does: there ni_step starts with the caches the sleep left it.
"""

from __future__ import annotations

import os
import subprocess
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

EXPORT_TARGETS_US = {("panda", "paper"): {"median_us": 10.0, "p999_us": 20.0},
                     ("panda", "stable"): {"median_us": 10.0, "p999_us": 40.0}}
"""ni_step budgets (µs) per (robot, null flow): the paper flow's p99.9 ≤ 2% of a 1 kHz period,
the stable flow's ≤ 4%."""

EXPORT_OPT = "-O3 -march=native -ffp-contract=fast"
"""Optimisation the bench builds the package with (the package's default is -O2). FMA
contraction is IEEE arithmetic with one rounding less (not -ffast-math: NaN checks stay);
it cuts Panda's ni_step by ~14% and the replay still agrees with the runtime to ~2e-13."""


PACED_CALLS = 5_000
"""Calls of the paced run: 5 s of a 1 kHz loop."""

MODES = {"normal": (), "fifo": ("rt",), "paced": ("rt", "paced")}
"""bench_step runs per robot: back to back as scheduled, back to back under SCHED_FIFO, and
paced at 1 kHz under SCHED_FIFO (each falls back to normal scheduling where FIFO is denied)."""


FLOWS = ("paper", "stable")
"""Null flows timed per robot (every package carries both); `stable` is the default scenarios'."""


def _export_case(robot: str, flow: str):
    """(scenario, its run) for `robot` with null flow `flow`: the paper's scenario for
    DDArm-II, the default spatial scenario (1.5 s, first contact at ~0.63 s) for a spatial arm."""
    from nullimpact.description.robot import load_robot
    from nullimpact.description.scenario import PAPER_SCENARIO, default_scenario
    from nullimpact.experiment.run import run_scenario

    base = PAPER_SCENARIO if robot == "DDArm-II" else default_scenario(load_robot(robot))
    sc = replace(base, gains=replace(base.gains, null_flow=flow))
    return sc, run_scenario(sc)


def replay_agreement(pkg: Path, result) -> float:
    """example_replay against the run's log: max over periods and joints of |Δτ_i| over the
    run's largest |τ_i| (the torque that acted, after the control delay; the scale of the law's
    terms; tests/integration/test_export.py `_torque_error`)."""

    subprocess.run([str(pkg / "example_replay"), str(pkg / "params.txt"), str(pkg / "samples.csv"),
                    str(pkg / "torques.csv")], check=True, capture_output=True)
    out = np.loadtxt(pkg / "torques.csv", delimiter=",", skiprows=1, ndmin=2)
    tau = result.raw.ctrl[:, slice(*result.model.control_layout.offsets()["tau_applied"])]  # what ni_step returns
    n = tau.shape[1]
    return float(np.max(np.abs(out[:, 1:1 + n] - tau)) / np.max(np.abs(tau)))


def _pinned(cpu: int):
    """preexec_fn: the child runs on `cpu` only (os.sched_setaffinity; a no-op where missing)."""

    def pin() -> None:
        if hasattr(os, "sched_setaffinity"):
            os.sched_setaffinity(0, {cpu})

    return pin


def bench_cpu() -> int:
    """The CPU the bench pins bench_step to: the last one this process may use."""
    return max(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 0


def parse_bench_step(line: str) -> dict[str, float]:
    """bench_step's one line of `key value` pairs."""
    words = line.split()
    return {key: float(value) for key, value in zip(words[::2], words[1::2], strict=False)}


def export_bench(robots: tuple[str, ...] = ("DDArm-II", "panda", "iiwa14"), calls: int = 100_000, echo=print) -> dict:
    """Time `calls` single ni_step calls of the exported package per robot and null flow
    (bench_step.c), and replay each run through example_replay (`agreement_rel`)."""
    from nullimpact.export import control_samples, package_params, write_samples_csv
    from nullimpact.symbolic.export import export_package
    from nullimpact.symbolic.export.package import params_text

    out, cpu = {}, bench_cpu()
    for name in robots:
        with tempfile.TemporaryDirectory() as tmp:
            pkg = Path(tmp) / "pkg"
            for flow in FLOWS:
                sc, result = _export_case(name, flow)
                if not (pkg / "bench_step").exists():
                    export_package(sc.robot, pkg, package_params(sc), "bench")
                    subprocess.run(["make", "-C", str(pkg), f"OPT={EXPORT_OPT}"], check=True, capture_output=True)
                write_samples_csv(pkg / "samples.csv", control_samples(result), sc.robot.n, len(sc.direction))
                (pkg / "params.txt").write_text(params_text(package_params(sc), "bench"), encoding="utf-8")
                row = {"opt": EXPORT_OPT, "cpu": cpu, "flow": flow, "run_status": result.raw.status,
                       "library_bytes": (pkg / "libnullimpact_controller.a").stat().st_size,
                       "agreement_rel": replay_agreement(pkg, result)}
                for mode, words in MODES.items():
                    count = PACED_CALLS if "paced" in words else calls
                    cmd = [str(pkg / "bench_step"), str(pkg / "params.txt"), str(pkg / "samples.csv"), str(count), *words]
                    res = subprocess.run(cmd, check=True, capture_output=True, text=True, preexec_fn=_pinned(cpu))
                    row[mode] = parse_bench_step(res.stdout)
                best = row["fifo"] if row["fifo"]["rt"] else row["normal"]
                row.update(calls=best["calls"], median_us=best["median_us"], p999_us=best["p999_us"],
                           max_us=best["max_us"], floor_p999_us=best["floor_p999_us"], sched_fifo=bool(best["rt"]),
                           paced_median_us=row["paced"]["median_us"], paced_p999_us=row["paced"]["p999_us"])
                targets = EXPORT_TARGETS_US.get((name.lower(), flow), {})
                row["targets"] = {k: {"target": f"<= {lim:g}", "value": row[k], "met": row[k] <= lim}
                                  for k, lim in targets.items()}
                out[name if flow == FLOWS[0] else f"{name}/{flow}"] = row
    echo(format_export_bench(out))
    return out


def format_export_bench(rec: dict) -> str:
    """The section's table: per robot and scheduling, ni_step against the floor of the same run."""
    cpu = next(iter(rec.values()))["cpu"] if rec else 0
    lines = ["", f"exported C controller: single ni_step calls (bench_step.c, CLOCK_MONOTONIC, OPT={EXPORT_OPT}, "
                 f"pinned to CPU {cpu})",
             f"{'robot':<15} {'scheduling':<13} {'calls':>7} {'median µs':>9} {'p99.9 µs':>8} {'max µs':>8} "
             f"{'hit %':>6} │ {'floor p50':>9} {'p99.9':>7} {'hit %':>6} │ {'empty p99.9':>11} "
             f"{'1st µs':>7} {'faults':>6} {'preempt':>7} {'lib KiB':>7}"]
    for name, r in rec.items():
        for mode in MODES:
            t = r[mode]
            label = mode if mode == "normal" or t["rt"] else f"{mode} (no FIFO)"
            lines.append(
                f"{name:<15} {label:<13} {int(t['calls']):>7} {t['median_us']:>9.3f} {t['p999_us']:>8.2f} {t['max_us']:>8.1f} "
                f"{100 * t['slow_frac']:>6.3f} │ {t['floor_median_us']:>9.3f} {t['floor_p999_us']:>7.2f} "
                f"{100 * t['floor_slow_frac']:>6.3f} │ {t['empty_p999_us']:>11.3f} {t['first_us']:>7.1f} "
                f"{int(t['minflt'] + t['majflt']):>6} {int(t['nivcsw']):>7} {r['library_bytes'] / 1024:>7.1f}")
        lines.append(f"{name:<15} replay of the run ({r['run_status']}) against the runtime's τ: "
                     f"max relative difference {r['agreement_rel']:.1e}")
        for k, t in r["targets"].items():
            lines.append(f"{'PASS' if t['met'] else 'FAIL'}  {name} {k:<10} {t['value']:>8.3f}   target {t['target']}")
    lines += [
        "hit %: calls above their median + 5 µs (an interruption landed in them); floor: a plain arithmetic loop",
        "as long as ni_step's median, timed in the same rounds: its tail is what interrupts, the hypervisor and",
        "the scheduler add to any work that long. faults: page faults, preempt: involuntary context switches,",
        "both over the timed rounds; 1st µs: the first (cold) call, a warm-up call not counted. paced: one call",
        f"per 1 ms tick ({PACED_CALLS} calls, FIFO), after a sleep: the caches as a 1 kHz loop leaves them (the",
        "targets are for the back-to-back calls; on a shared core the paced median is the cold-cache cost).",
    ]
    return "\n".join(lines)

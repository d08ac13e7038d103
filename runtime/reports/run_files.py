"""The files of one run: summary.json, trajectory.csv, run.png.

They are replaced as a set (`outputs.file_set`): summary.json, written last, is
present only beside the trajectory and figure of the same run.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from nullimpact.experiment.run import RunResult
from nullimpact.reports.outputs import atomic_write, file_set, save_figure, write_json
from nullimpact.reports.summary import run_summary

RUN_FILES = {"summary.json", "trajectory.csv", "run.png"}


def trajectory_table(result: RunResult) -> tuple[list[str], np.ndarray]:
    """Header and one row per substep: t, q, qd, p, p_d, the true force, then per period (held over
    its substeps) the index value and direction, the force the controller read (`fs`: after the
    sensor's noise, filter and delay) and the torque that acted (`tau_applied`)."""
    model = result.model
    raw = result.raw
    n, N = model.n, model.substeps
    names = ["t"] + [f"q{i + 1}" for i in range(n)] + [f"qd{i + 1}" for i in range(n)]
    axes = "xyz"[: model.task_dim]
    for prefix in ("p", "pd", "f"):
        names += [f"{prefix}{a}" for a in axes]
    names += ["index"] + [f"u{a}" for a in axes] + [f"fs{a}" for a in axes] + [f"tau_applied{i + 1}" for i in range(n)]
    coffs = model.control_layout.offsets()
    per_period = raw.ctrl[:, [coffs["index"][0], *range(*coffs["u"]), *range(*coffs["force_sensed"]),
                              *range(*coffs["tau_applied"])]]
    table = np.column_stack([raw.t_sub, raw.sub, np.repeat(per_period, N, axis=0)])
    return names, table


def write_trajectory_csv(path: Path, result: RunResult) -> None:
    names, table = trajectory_table(result)

    def write(fh):
        buf = io.StringIO()
        np.savetxt(buf, table, delimiter=",", header=",".join(names), comments="", fmt="%.10g")
        fh.write(buf.getvalue())

    atomic_write(path, write)


def write_run(result: RunResult, out: Path, figure: bool = True) -> dict:
    """Write the files of a run into `out`, replacing a previous run's as a set; returns the summary."""
    summary = run_summary(result)
    with file_set(Path(out), RUN_FILES, marker="summary.json") as staging:
        write_trajectory_csv(staging / "trajectory.csv", result)
        if figure:
            from nullimpact.reports import plots

            model = result.model
            if model.spatial:
                from nullimpact.reports.plots3d import plot_run_3d

                save_figure(plot_run_3d(result, model), staging / "run.png")
            else:
                save_figure(plots.plot_run(result, model), staging / "run.png")
        write_json(staging / "summary.json", summary)
    return summary


def format_summary(summary: dict) -> str:
    """A few human lines for the terminal."""
    lines = [
        f"strategy {summary['strategy']}, alpha {summary['alpha_deg']:g} deg, "
        f"q0 = {np.round(summary['q0'], 4).tolist()} ({summary['q0_mode']}), status {summary['status']}"
    ]
    if summary["message"]:
        lines.append(f"  {summary['message']}")
    eps = summary["episodes"]
    if not eps:
        lines.append("  no impact")
    for i, e in enumerate(eps[:5]):
        lines.append(
            f"  impact {i + 1}: t = {e['t_onset']:.4f} s, peak {e['peak_force']:.1f} N, impulse "
            f"{e['impulse']:.4f} N s (eq. 10: {e['predicted_impulse']:.4f}), {e['duration'] * 1e3:.1f} ms"
        )
    if len(eps) > 5:
        lines.append(f"  ... {len(eps) - 5} more episodes")
    speed = summary["pre_impact_speed"]
    lines.append(
        (f"  pre-impact speed {speed:.3f} m/s, " if speed is not None else "  ")
        + f"max force {summary['max_force']:.1f} N, final force {summary['final_force']:.1f} N, "
        f"simulation {summary['wall_time_s'] * 1e3:.2f} ms"
    )
    return "\n".join(lines)

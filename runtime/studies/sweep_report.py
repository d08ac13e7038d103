"""A sweep run to its report: the runs table, the paired statistics, summary.md and the figures.

Shared by `nullimpact sweep` (a sweep file) and `nullimpact study` (a built-in study). The report
files are replaced as one set, summary.md last, so a directory never holds a new table beside an
old report.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from nullimpact.reports.case_stats import case_stats, cases_markdown
from nullimpact.reports.outputs import file_set, prepare_out_dir, save_figure, write_text
from nullimpact.reports.sweep_plots import plot_peak_distributions, plot_peak_vs_misalignment
from nullimpact.reports.sweep_summary import flows_markdown, stats_table, strategy_stats, summary_markdown
from nullimpact.sweeps.runner import run_sweep
from nullimpact.sweeps.spec import SweepSpec

SWEEP_REPORT = ("runs.csv", "runs.meta.json", "runs.parquet", "summary.md", "peaks.png", "misalignment.png")
"""Replaced as one set (summary.md last): never a new table beside an old report."""


def sweep_and_report(spec: SweepSpec, out: Path, *, workers: int | None = None, scheduler: str | None = None,
                     resume: bool = False, progress: bool = True, table_format: str = "parquet",
                     force: bool = False) -> str:
    """Run `spec` into `out` and write its report; returns the table the command prints, and
    the line naming what was written."""
    prepare_out_dir(out, {"chunks", "sweep.json", *SWEEP_REPORT}, force, adopt=resume)
    with file_set(out, SWEEP_REPORT, marker="summary.md") as staging:
        info: dict[str, Any] = run_sweep(spec, out, workers=workers, scheduler=scheduler, resume=resume,
                                         progress=progress, table_format=table_format, table_dir=staging)
        rows = info["rows"]
        flows = spec.flows
        stats = strategy_stats(rows, spec.strategies, seed=spec.seed)
        section = flows_markdown(rows, spec.strategies, flows, seed=spec.seed) if len(flows) > 1 else None
        if spec.cases:  # the cases apart (summary.md's main table pools them)
            case_labels = [c.label for c in spec.cases]
            per_case = cases_markdown(case_stats(rows, case_labels, flows, seed=spec.seed), case_labels, flows)
            section = (section or stats_table(stats)) + "\n" + per_case
        labels, plot_rows = spec.strategies, rows
        if len(flows) > 1:  # one box / curve per (strategy, flow)
            labels = tuple(f"{s} ({f})" for s in spec.strategies for f in flows)
            plot_rows = [{**r, "strategy": f"{r['strategy']} ({r['null_flow']})"} for r in rows]
        figures = {"peaks.png": plot_peak_distributions(plot_rows, labels),
                   "misalignment.png": plot_peak_vs_misalignment(plot_rows, labels, seed=spec.seed)}
        for name, ax in figures.items():
            save_figure(ax.figure, staging / name)
        info["backend"] = f"scheduler {scheduler}" if scheduler else f"{workers or 'all'} local workers"
        write_text(staging / "summary.md", summary_markdown(spec.name, rows, stats, info, list(figures), section))
    table = section if section else stats_table(stats)
    return f"{table}\nwrote {Path(info['table']).name}, summary.md, {', '.join(figures)} to {out}/"

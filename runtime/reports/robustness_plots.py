"""Figures of the robustness study: one line figure per axis, a heatmap per grid.

As in `nullimpact.reports.plots`, every function draws into a given `ax=` (or `fig=`) or into a
new pyplot-free `Figure`, and returns it; nothing selects a backend.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from matplotlib import colors
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from nullimpact.reports.case_stats import CaseStats, Paired

FLOW_COLORS = {"paper": "tab:orange", "stable": "tab:blue", "stable-exact": "tab:green"}
METRICS = {
    "reduction": "velocity+force vs none,\nfirst peak (mean reduction)",
    "switch_benefit": "velocity+force vs velocity,\nsecond peak (eq. 18 benefit)",
}
SHORT_METRICS = {"reduction": "first peak, v+f vs none", "switch_benefit": "second peak, v+f vs velocity (eq. 18)"}


def _axes(ax: Axes | None, size: tuple[float, float] = (4.2, 3.2)) -> Axes:
    return ax if ax is not None else Figure(figsize=size, layout="constrained").add_subplot()


def _label(x: Any) -> str:
    return f"{x:g}" if isinstance(x, (int, float)) and not isinstance(x, bool) else str(x)


def _numeric(values: Sequence[Any]) -> bool:
    return all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in values)


def _positions(values: Sequence[Any], ax: Axes, xlabel: str) -> np.ndarray:
    """x positions: the values on a numeric axis, 0, 1, … with the values as tick labels otherwise."""
    ax.set_xlabel(xlabel)
    if _numeric(values):
        x = np.asarray(values, float)
        ax.set_xticks(x, [f"{v:g}" for v in x])
        return x
    x = np.arange(len(values), dtype=float)
    ax.set_xticks(x, [str(v) for v in values])
    ax.set_xlim(-0.5, len(values) - 0.5)
    return x


def _offsets(x: np.ndarray, count: int) -> np.ndarray:
    """Small horizontal shifts so the error bars of several flows do not overlap."""
    span = float(np.ptp(x)) if x.size > 1 else 1.0
    step = 0.012 * span if span > 0 else 0.05
    return (np.arange(count) - (count - 1) / 2.0) * step


def plot_paired_line(values: Sequence[Any], series: Mapping[str, Sequence[Paired]], ax: Axes | None = None, *,
                     xlabel: str = "", ylabel: str = "mean reduction (%)", title: str = "") -> Axes:
    """Mean paired reduction (%) at each axis value, with its 95% interval, one line per flow."""
    ax = _axes(ax)
    x = _positions(values, ax, xlabel)
    for shift, (flow, points) in zip(_offsets(x, len(series)), series.items(), strict=False):
        mean = np.array([np.nan if p.mean is None else 100 * p.mean for p in points])
        low = np.array([np.nan if p.ci is None else 100 * p.ci[0] for p in points])
        high = np.array([np.nan if p.ci is None else 100 * p.ci[1] for p in points])
        ax.errorbar(x + shift, mean, yerr=np.vstack([mean - low, high - mean]), marker="o", ms=4, capsize=3,
                    color=FLOW_COLORS.get(flow), label=flow)
    ax.axhline(0.0, color="0.3", lw=0.8)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return ax


def plot_ok_share(values: Sequence[Any], series: Mapping[str, Sequence[CaseStats]], ax: Axes | None = None, *,
                  xlabel: str = "", title: str = "runs that end ok") -> Axes:
    """Share of the runs (every strategy) that end `ok` at each axis value, one line per flow."""
    ax = _axes(ax)
    x = _positions(values, ax, xlabel)
    lowest = 100.0
    for shift, (flow, points) in zip(_offsets(x, len(series)), series.items(), strict=False):
        share = np.array([np.nan if s.ok_share is None else 100 * s.ok_share for s in points])
        ax.plot(x + shift, share, marker="o", ms=4, color=FLOW_COLORS.get(flow), label=flow)
        if np.isfinite(share).any():
            lowest = min(lowest, float(np.nanmin(share)))
    ax.set_ylim(max(0.0, lowest - 10.0), 101.0)
    ax.set_ylabel("runs ok (%)")
    ax.set_title(title, fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return ax


def plot_axis(values: Sequence[Any], series: Mapping[str, Sequence[CaseStats]], title: str, xlabel: str,
              fig: Figure | None = None) -> Figure:
    """One axis of the study: the reduction, the switch's benefit and the ok share, side by side."""
    fig = fig if fig is not None else Figure(figsize=(11.0, 3.3), layout="constrained")
    axes = fig.subplots(1, 3)
    for ax, (metric, label) in zip(axes[:2], METRICS.items(), strict=False):
        plot_paired_line(values, {f: [getattr(s, metric) for s in pts] for f, pts in series.items()}, ax,
                         xlabel=xlabel, ylabel="mean paired reduction (%)", title=label)
    plot_ok_share(values, series, axes[2], xlabel=xlabel)
    fig.suptitle(title, fontsize=10)
    return fig


def plot_paired_heatmap(rows: Sequence[Any], columns: Sequence[Any], cells: Sequence[Sequence[Paired]],
                        ax: Axes | None = None, *, row_label: str = "", column_label: str = "", title: str = "",
                        limit: float | None = None) -> Axes:
    """Mean paired reduction (%) over a 2-D grid; a cell whose 95% interval includes 0 is hatched."""
    ax = _axes(ax, (4.6, 3.6))
    mean = np.array([[np.nan if p.mean is None else 100 * p.mean for p in row] for row in cells])
    finite = mean[np.isfinite(mean)]
    vmax = limit if limit is not None else (float(np.abs(finite).max()) if finite.size else 1.0)
    vmax = max(vmax, 1e-9)
    image = ax.imshow(mean, origin="lower", aspect="auto", cmap="RdBu",
                      norm=colors.TwoSlopeNorm(vcenter=0.0, vmin=-vmax, vmax=vmax))
    for i, row in enumerate(cells):
        for j, p in enumerate(row):
            if p.mean is None:
                continue
            zero_in = p.helps is False and (p.ci is not None and p.ci[1] >= 0.0)
            text = f"{100 * p.mean:.1f}"
            ax.text(j, i, text, ha="center", va="center", fontsize=7,
                    color="white" if abs(100 * p.mean) > 0.6 * vmax else "black")
            if zero_in:
                ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1.0, 1.0, fill=False, hatch="//", edgecolor="0.4", lw=0.0))
    ax.set_xticks(range(len(columns)), [_label(c) for c in columns])
    ax.set_yticks(range(len(rows)), [_label(r) for r in rows])
    ax.set_xlabel(column_label)
    ax.set_ylabel(row_label)
    ax.set_title(title, fontsize=9)
    ax.figure.colorbar(image, ax=ax, label="mean paired reduction (%)")
    return ax


def plot_grid(rows: Sequence[Any], columns: Sequence[Any], series: Mapping[str, Sequence[Sequence[CaseStats]]],
              title: str, row_label: str, column_label: str, fig: Figure | None = None) -> Figure:
    """A grid of cases: per flow (rows of panels), the reduction and the switch's benefit."""
    fig = fig if fig is not None else Figure(figsize=(11.0, 3.4 * len(series)), layout="constrained")
    axes = np.atleast_2d(fig.subplots(len(series), 2))
    for k, (flow, grid) in enumerate(series.items()):
        for ax, (metric, label) in zip(axes[k], SHORT_METRICS.items(), strict=False):
            plot_paired_heatmap(rows, columns, [[getattr(s, metric) for s in row] for row in grid], ax,
                                row_label=row_label, column_label=column_label, title=f"{flow}: {label}")
    fig.suptitle(title + " (hatched: the 95% interval includes 0)", fontsize=10)
    return fig

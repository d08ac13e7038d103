"""Figures of a sweep: peak distributions per strategy, and peak against misalignment."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from nullimpact.reports.sweep_summary import INTERVAL_METHOD, mean_ci
from nullimpact.vocab import Status

BAND_RESAMPLES = 999
"""Per-bin bands of a figure: 999 resamples put the band edges within a few percent of
their converged value, finer than the figure shows."""


def _ok_rows(rows: list[dict], strategy: str) -> list[dict]:
    return [r for r in rows if r["strategy"] == strategy and r["status"] == Status.OK and r.get("peak1") is not None]


def _axes(ax: Axes | None, size=(7.0, 4.2)) -> Axes:
    return ax if ax is not None else Figure(figsize=size, layout="constrained").add_subplot()


def plot_peak_distributions(rows: list[dict], strategies: Sequence[str], ax: Axes | None = None) -> Axes:
    """Box plot of the first-impact peak per strategy (ok runs that hit the wall)."""
    ax = _axes(ax)
    data = [[float(r["peak1"]) for r in _ok_rows(rows, s)] for s in strategies]
    keep = [i for i, d in enumerate(data) if d]
    ax.boxplot([data[i] for i in keep], showfliers=True, flierprops={"markersize": 2, "alpha": 0.4})
    ax.set_xticks(range(1, len(keep) + 1), [f"{strategies[i]}\n(n = {len(data[i])})" for i in keep])
    ax.set_ylabel("first-impact peak force (N)")
    ax.set_title("first-impact peak per strategy, unknown walls")
    ax.grid(True, axis="y", alpha=0.3)
    return ax


def plot_peak_vs_misalignment(rows: list[dict], strategies: Sequence[str], ax: Axes | None = None,
                              bins: int = 9, seed: int = 0) -> Axes:
    """Mean first peak against |α| in bins, with BCa bootstrap 95% bands per strategy."""
    ax = _axes(ax)
    rng = np.random.default_rng(seed)
    all_alpha = np.array([abs(float(r["alpha_deg"])) for r in rows]) if rows else np.zeros(1)
    edges = np.linspace(0.0, max(all_alpha.max(), 1e-9), bins + 1)
    centres = 0.5 * (edges[1:] + edges[:-1])
    for s in strategies:
        ok = _ok_rows(rows, s)
        if not ok:
            continue
        a = np.array([abs(float(r["alpha_deg"])) for r in ok])
        p = np.array([float(r["peak1"]) for r in ok])
        which = np.clip(np.digitize(a, edges) - 1, 0, bins - 1)
        mean, lo, hi = (np.full(bins, np.nan) for _ in range(3))
        for b in range(bins):
            sel = p[which == b]
            if sel.size >= 3:
                mean[b] = sel.mean()
                lo[b], hi[b] = mean_ci(sel, rng, n_resamples=BAND_RESAMPLES)
        (line,) = ax.plot(centres, mean, marker="o", ms=3, label=s)
        ax.fill_between(centres, lo, hi, color=line.get_color(), alpha=0.2, lw=0)
    ax.set_xlabel("misalignment |α| between commanded direction and wall normal (deg)")
    ax.set_ylabel("first-impact peak force (N)")
    ax.set_title(f"peak force against misalignment (mean, {INTERVAL_METHOD} bootstrap 95% band)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return ax

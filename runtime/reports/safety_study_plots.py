"""Figures of the safety study (`nullimpact study safety`): per body region and strategy, the
first peak against the transient limit, the paired gain in approach speed over `none`, and the
measured peak against the two-body model's.

As in `nullimpact.reports.plots`, every function draws into a given `ax=` or into a new
pyplot-free `Figure`, and returns the axes; nothing selects a backend.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from nullimpact.reports.safety_stats import Ratio

STRATEGY_COLORS = {"none": "tab:gray", "velocity": "tab:orange", "velocity+force": "tab:blue", "normal": "tab:green"}


def _axes(ax: Axes | None, regions: int) -> Axes:
    return ax if ax is not None else Figure(figsize=(max(6.0, 0.75 * regions + 2.0), 3.8), layout="constrained").add_subplot()


def _region_axis(ax: Axes, regions: Sequence[str]) -> np.ndarray:
    x = np.arange(len(regions), dtype=float)
    ax.set_xticks(x, [r.replace(" and ", " &\n") for r in regions], fontsize=7)
    ax.set_xlim(-0.6, len(regions) - 0.4)
    return x


def _shift(i: int, count: int, width: float = 0.8) -> float:
    return (i - (count - 1) / 2) * width / count


def _strips(ax: Axes, regions: Sequence[str], values: Mapping[str, Sequence[np.ndarray]], seed: int) -> Axes:
    """Per region, each strategy's values as jittered dots with a bar at their median (the seed
    draws the jitter only), side by side in the strategies' colours, one legend entry each."""
    x = _region_axis(ax, regions)
    rng = np.random.default_rng(seed)
    for i, (strategy, per_region) in enumerate(values.items()):
        color = STRATEGY_COLORS.get(strategy)
        for xi, f in zip(x + _shift(i, len(values)), per_region, strict=True):
            if not len(f):
                continue
            ax.scatter(xi + rng.uniform(-0.04, 0.04, len(f)), f, s=6, color=color, alpha=0.5, linewidths=0)
            ax.hlines(np.median(f), xi - 0.08, xi + 0.08, color=color, lw=2)
        ax.scatter([], [], color=color, label=strategy)
    return ax


def plot_peak_fractions(regions: Sequence[str], fractions: Mapping[str, Sequence[np.ndarray]], margin: float,
                        ax: Axes | None = None, title: str = "") -> Axes:
    """Per region, each strategy's first peak / transient limit (one dot per run, a bar at the
    median), with the limit (1) and the controller's aim (1 − margin)."""
    ax = _strips(_axes(ax, len(regions)), regions, fractions, seed=0)
    ax.axhline(1.0, color="tab:red", lw=1, label="transient limit")
    ax.axhline(1.0 - margin, color="tab:red", lw=1, ls="--", label=f"aim, (1 − {margin:g}) × limit")
    ax.set_ylabel("first peak / transient limit")
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=7, ncols=3, loc="lower left")
    if title:
        ax.set_title(title, fontsize=9)
    return ax


def plot_approach_gains(regions: Sequence[str], gains: Mapping[str, Sequence[Ratio]], ax: Axes | None = None,
                        title: str = "") -> Axes:
    """Per region, each strategy's paired mean ratio of mean approach speed over `none`'s, with its
    95% interval (no point where too few walls pair)."""
    ax = _axes(ax, len(regions))
    x = _region_axis(ax, regions)
    for i, (strategy, per_region) in enumerate(gains.items()):
        xs = x + _shift(i, len(gains))
        ok, mean_, lo_, hi_ = [], [], [], []
        for j, g in enumerate(per_region):
            if g.mean is not None and g.ci is not None:
                ok.append(j)
                mean_.append(g.mean)
                lo_.append(g.ci[0])
                hi_.append(g.ci[1])
        mean, lo, hi = np.array(mean_, float), np.array(lo_, float), np.array(hi_, float)
        ax.errorbar(xs[ok], mean, yerr=[mean - lo, hi - mean], fmt="o", ms=4, capsize=2,
                    color=STRATEGY_COLORS.get(strategy), label=strategy)
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_ylabel("mean approach speed / none's")
    ax.legend(fontsize=7)
    if title:
        ax.set_title(title, fontsize=9)
    return ax


def plot_model_agreement(regions: Sequence[str], ratios: Mapping[str, Sequence[np.ndarray]], ax: Axes | None = None,
                         title: str = "") -> Axes:
    """Per region, each strategy's measured first peak over the two-body model's v_n √(μ k) (the
    true reflected mass along the normal at onset): one dot per run, a bar at the median."""
    ax = _strips(_axes(ax, len(regions)), regions, ratios, seed=1)
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_ylabel("measured / two-body peak")
    ax.legend(fontsize=7, ncols=2)
    if title:
        ax.set_title(title, fontsize=9)
    return ax

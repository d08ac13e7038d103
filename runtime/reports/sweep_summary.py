"""Per-strategy statistics of a sweep, paired against `none`, and its summary.md."""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import numpy as np

from nullimpact.experiment.diagnosis import (
    HELD_INPUT_STABILITY_LIMIT,
    NEAR_SINGULAR,
    NEAR_SINGULAR_CONDITION,
    SAMPLED_LOOP_UNSTABLE,
    STIFF_NULL_FLOW,
    SWITCH_RUNAWAY,
)
from nullimpact.vocab import Status, Strategy

BOOTSTRAP = 9999
CONFIDENCE = 0.95
INTERVAL_METHOD = "BCa"
"""Bias-corrected and accelerated bootstrap (scipy.stats.bootstrap): second-order
accurate, where the percentile interval is first-order, which matters for skewed
statistics such as a mean of peak ratios."""
BOOTSTRAP_BATCH_ELEMENTS = 4_000_000
"""Resampled values held in memory at once (32 MB of float64)."""


@dataclass(frozen=True)
class StrategyStats:
    strategy: str
    runs: int
    ok: int
    with_impact: int
    median_peak: float | None
    p90_peak: float | None
    paired: int  # samples where this strategy and `none` both hit the wall
    mean_reduction: float | None  # mean of 1 − peak/peak_none over paired samples
    reduction_ci: tuple[float, float] | None
    share_beats_none: float | None
    median_gap_to_oracle: float | None  # median of peak/peak_normal − 1
    gap_ci: tuple[float, float] | None = None  # distribution-free interval of that median


def _peaks_by_sample(rows: list[dict], strategy: str) -> dict[int, float]:
    return {r["sample"]: float(r["peak1"]) for r in rows
            if r["strategy"] == strategy and r["status"] == Status.OK and r.get("peak1") is not None}


def _interval(data: tuple[np.ndarray, ...], statistic, rng: np.random.Generator, n_resamples: int,
              level: float, paired: bool) -> tuple[np.ndarray, np.ndarray]:
    """scipy.stats.bootstrap's BCa interval along the last axis (leading axes: independent problems)."""
    from scipy.stats import bootstrap

    n = data[0].shape[-1]
    res = bootstrap(data, statistic, paired=paired, vectorized=True, axis=-1, method=INTERVAL_METHOD,
                    n_resamples=n_resamples, confidence_level=level, rng=rng,
                    batch=max(1, BOOTSTRAP_BATCH_ELEMENTS // (n * int(np.prod(data[0].shape[:-1])))))
    return np.asarray(res.confidence_interval.low), np.asarray(res.confidence_interval.high)


def _mean_reduction(peak: np.ndarray, base: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.mean(1.0 - peak / base, axis=axis)


def paired_reduction_ci(peak: np.ndarray, base: np.ndarray, rng: np.random.Generator, n_resamples: int = BOOTSTRAP,
                        level: float = CONFIDENCE) -> tuple[float, float] | tuple[np.ndarray, np.ndarray]:
    """Interval of the mean paired reduction 1 − peak/base: BCa, resampling whole samples
    (both strategies' peaks on one wall stay together). 2-D inputs: one interval per row."""
    peak, base = np.asarray(peak, float), np.asarray(base, float)
    red = 1.0 - peak / base
    if np.ptp(red, axis=-1).max() == 0.0:  # no spread: BCa is undefined, the interval is the point
        m = red.mean(axis=-1)
        lo, hi = m, m
    else:
        lo, hi = _interval((peak, base), _mean_reduction, rng, n_resamples, level, paired=True)
    return (float(lo), float(hi)) if peak.ndim == 1 else (lo, hi)


def mean_ci(values: np.ndarray, rng: np.random.Generator, n_resamples: int = BOOTSTRAP,
            level: float = CONFIDENCE) -> tuple[float, float]:
    """BCa interval of a mean (the bands of the misalignment figure)."""
    values = np.asarray(values, float)
    if np.ptp(values) == 0.0:
        return float(values[0]), float(values[0])
    lo, hi = _interval((values,), np.mean, rng, n_resamples, level, paired=False)
    return float(lo), float(hi)


def median_ci(values: np.ndarray, level: float = CONFIDENCE) -> tuple[float, float] | None:
    """Distribution-free interval of a median: the order statistics X_(l), X_(n−l+1) that the sign
    test inverts (coverage ≥ `level` for any continuous distribution, no resampling; a bootstrap
    of the median, a non-smooth statistic, has no such guarantee). None when n is too small."""
    from scipy.stats import binom

    x = np.sort(np.asarray(values, float))
    low = int(binom.ppf((1.0 - level) / 2.0, x.size, 0.5))  # P(B ≤ low − 1) < (1 − level)/2, B ~ Bin(n, ½)
    if low < 1:
        return None
    return float(x[low - 1]), float(x[x.size - low])


def strategy_stats(rows: list[dict], strategies: tuple[str, ...], seed: int = 0) -> list[StrategyStats]:
    rng = np.random.default_rng(seed)
    base = _peaks_by_sample(rows, "none")
    oracle = _peaks_by_sample(rows, "normal")
    out = []
    for s in strategies:
        mine = _peaks_by_sample(rows, s)
        peaks = np.array(list(mine.values()))
        runs = [r for r in rows if r["strategy"] == s]
        keys = sorted(set(mine) & set(base))
        mine_paired = np.array([mine[k] for k in keys])
        base_paired = np.array([base[k] for k in keys])
        red = 1 - mine_paired / base_paired
        gap_keys = sorted(set(mine) & set(oracle))
        gap = np.array([mine[k] / oracle[k] - 1 for k in gap_keys])
        paired = s != Strategy.NONE and red.size > 1
        out.append(StrategyStats(
            strategy=s,
            runs=len(runs),
            ok=sum(r["status"] == Status.OK for r in runs),
            with_impact=int(peaks.size),
            median_peak=float(np.median(peaks)) if peaks.size else None,
            p90_peak=float(np.quantile(peaks, 0.9)) if peaks.size else None,
            paired=len(keys) if s != Strategy.NONE else 0,
            mean_reduction=float(red.mean()) if paired else None,
            # 1-D inputs: the interval is a pair of floats
            reduction_ci=cast("tuple[float, float]", paired_reduction_ci(mine_paired, base_paired, rng)) if paired else None,
            share_beats_none=float((red > 0).mean()) if paired else None,
            median_gap_to_oracle=float(np.median(gap)) if s != "normal" and gap.size else None,
            gap_ci=median_ci(gap) if s != "normal" and gap.size else None,
        ))
    return out


def ran_line(run_info: dict, rows: int) -> str:
    """How many runs ran, how long, on which backend and how many a resume skipped, then the sampler."""
    return (f"Ran {run_info.get('runs', rows)} runs in {run_info.get('seconds', 0):.1f} s ({run_info.get('backend', '')}); "
            f"{run_info.get('skipped', 0)} were already done. {sampling_line(dict(run_info))}")


def sampling_line(run_info: dict) -> str:
    """Which sampler drew the samples, with its seed (the study states it)."""
    sampler = {"grid": "a full grid", "uniform": "independent uniform draws",
               "lhs": "a Latin hypercube (scipy.stats.qmc.LatinHypercube)",
               "sobol": "a scrambled Sobol sequence (scipy.stats.qmc.Sobol)"}.get(run_info.get("sampling", ""), "")
    seed = f", seed {run_info['seed']}" if run_info.get("sampling") != "grid" and "seed" in run_info else ""
    return f"Samples: {sampler}{seed}." if sampler else ""


def _f(x, spec: str, scale: float = 1.0, suffix: str = "") -> str:
    return "—" if x is None else format(x * scale, spec) + suffix


def _reduction_cell(s: StrategyStats) -> str:
    ci = f" [{s.reduction_ci[0] * 100:.1f}, {s.reduction_ci[1] * 100:.1f}]" if s.reduction_ci else ""
    return _f(s.mean_reduction, ".1f", 100, "%") + ci


def _gap_cell(s: StrategyStats) -> str:
    ci = f" [{s.gap_ci[0] * 100:+.1f}, {s.gap_ci[1] * 100:+.1f}]" if s.gap_ci else ""
    return _f(s.median_gap_to_oracle, "+.1f", 100, "%") + ci


def stats_table(stats: list[StrategyStats]) -> str:
    head = ("strategy", "ok / runs", "median peak 1 (N)", "p90 peak 1 (N)", "reduction vs none (mean, 95% CI)",
            "beats none", "gap to oracle (median, 95% CI)")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for s in stats:
        lines.append("| " + " | ".join([
            s.strategy, f"{s.ok} / {s.runs}", _f(s.median_peak, ".1f"), _f(s.p90_peak, ".1f"),
            _reduction_cell(s), _f(s.share_beats_none, ".1f", 100, "%"), _gap_cell(s),
        ]) + " |")
    return "\n".join(lines) + "\n"


def status_counts(rows: list[dict], by_flow: bool = False) -> dict[str, dict[str, int]]:
    """Status counts per strategy (per "strategy (flow)" with `by_flow`)."""
    out: dict[str, dict[str, int]] = {}
    for r in rows:
        d = out.setdefault(f"{r['strategy']} ({r.get('null_flow')})" if by_flow else r["strategy"], {})
        d[r["status"]] = d.get(r["status"], 0) + 1
    return out


# ---- two null-space flows side by side (`--null-flow both`) ------------------------------


def rows_of_flow(rows: list[dict], flow: str) -> list[dict]:
    return [r for r in rows if r.get("null_flow") == flow]


def flow_stats(rows: list[dict], strategies: tuple[str, ...], flows: tuple[str, ...],
               seed: int = 0) -> dict[str, list[StrategyStats]]:
    """Per-flow statistics, each paired against that flow's own `none` run on the same sample."""
    return {f: strategy_stats(rows_of_flow(rows, f), strategies, seed) for f in flows}


def side_by_side_table(by_flow: dict[str, list[StrategyStats]]) -> str:
    flows = list(by_flow)
    head = ["strategy"]
    for label in ("ok / runs", "reduction vs none (mean, 95% CI)", "beats none", "gap to oracle (median, 95% CI)"):
        head += [f"{label}, {f}" for f in flows]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for i, first in enumerate(by_flow[flows[0]]):
        per = [by_flow[f][i] for f in flows]
        cells = [first.strategy]
        cells += [f"{s.ok} / {s.runs}" for s in per]
        cells += [_reduction_cell(s) for s in per]
        cells += [_f(s.share_beats_none, ".1f", 100, "%") for s in per]
        cells += [_gap_cell(s) for s in per]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def reductions_where_ok(rows: list[dict], strategy: str, flows: tuple[str, ...],
                        reference: str) -> tuple[int, dict[str, float | None]]:
    """Mean paired reduction vs none per flow, on the samples where `reference`'s run ended ok
    and every flow's run and `none` run hit the wall (the test for the default flow)."""
    peaks = {f: {g: _peaks_by_sample(rows_of_flow(rows, f), g) for g in ("none", strategy)} for f in flows}
    common = set(peaks[reference][strategy])
    for f in flows:
        common &= set(peaks[f][strategy]) & set(peaks[f]["none"])
    keys = sorted(common)
    out = {f: (float(np.mean([1 - peaks[f][strategy][k] / peaks[f]["none"][k] for k in keys])) if keys else None)
           for f in flows}
    return len(keys), out


def flows_markdown(rows: list[dict], strategies: tuple[str, ...], flows: tuple[str, ...], seed: int = 0) -> str:
    """summary.md's section comparing the null-space flows (every sample ran each flow)."""
    by_flow = flow_stats(rows, strategies, flows, seed)
    lines = ["## Null-space flows side by side", "",
             "Each sample ran every strategy with each flow; every flow is paired against its own `none` "
             "run (for `paper` eq. 17's law, for `stable` the basis-free projector law).", "",
             side_by_side_table(by_flow)]
    if "paper" in flows:
        lines += ["Mean paired reduction vs none on the samples where `paper` ended ok (and every flow's "
                  "run hit the wall):", "", "| strategy | samples | " + " | ".join(flows) + " |",
                  "|---|---|" + "---|" * len(flows)]
        for s in strategies:
            if s == Strategy.NONE:
                continue
            count, red = reductions_where_ok(rows, s, flows, "paper")
            lines.append(f"| {s} | {count} | " + " | ".join(_f(red[f], ".2f", 100, "%") for f in flows) + " |")
        lines.append("")
    for f in flows:
        lines += [f"### `{f}`", "", stats_table(by_flow[f])]
    return "\n".join(lines)


def summary_markdown(name: str, rows: list[dict], stats: list[StrategyStats], run_info: dict,
                     figures: list[str], flows_section: str | None = None) -> str:
    samples = len({r["sample"] for r in rows})
    flows = sorted({str(r.get("null_flow")) for r in rows})
    per_sample = f"{len(stats)} strategies" + (f" × {len(flows)} null flows" if len(flows) > 1 else "")
    lines = [
        f"# Sweep `{name}`: {samples} samples × {per_sample} = {len(rows)} runs",
        "",
        f"Ran {run_info.get('runs', len(rows))} runs in {run_info.get('seconds', 0):.1f} s "
        f"({run_info.get('backend', '')}); {run_info.get('skipped', 0)} were already done.",
        "",
        sampling_line(run_info),
        "",
        "First-impact peak force per strategy. *Reduction vs none* is the mean over samples of "
        f"1 − peak/peak(none) on the same sample (paired), with a {INTERVAL_METHOD} bootstrap 95% interval "
        f"(scipy.stats.bootstrap, paired resampling of samples, {BOOTSTRAP} resamples); "
        "*beats none* is the share of those samples where the strategy's "
        "peak is lower; *gap to oracle* is the median of peak/peak(normal) − 1, the price of not "
        "knowing the wall, with the distribution-free 95% interval of a median (order statistics, the "
        "sign test inverted). Only runs that ended `ok` and hit the wall count.",
        "",
        flows_section if flows_section else stats_table(stats),
        "## Run status",
        "",
        "| strategy | " + " | ".join(sorted({r['status'] for r in rows})) + " |",
        "|---|" + "---|" * len({r["status"] for r in rows}),
    ]
    statuses = sorted({r["status"] for r in rows})
    for s, counts in status_counts(rows, by_flow=len(flows) > 1).items():
        lines.append(f"| {s} | " + " | ".join(str(counts.get(k, 0)) for k in statuses) + " |")
    lines += ["", "A `diverged` or `singular` run stopped with the time, condition number or joint speed in "
              "its `message` column (runs table).", ""]
    diverged = [r for r in rows if r["status"] == "diverged"]
    if diverged:
        stiff = sum(STIFF_NULL_FLOW in str(r.get("message", "")) for r in diverged)
        lines += [f"Of the {len(diverged)} `diverged` runs, {stiff} ({100 * stiff / len(diverged):.0f}%) were "
                  f"diagnosed as *{STIFF_NULL_FLOW}*: the gradient flow's rate κ·ρ(∂(Zᵀ∇m)/∂q Z) times dt "
                  f"passed {HELD_INPUT_STABILITY_LIMIT:g}, the stability limit of a mode under a torque held for "
                  "one period (docs/results, the null-flow failure modes).", ""]
        runaway = sum(SWITCH_RUNAWAY in str(r.get("message", "")) for r in diverged)
        if runaway:
            lines += [f"{runaway} more were diagnosed as *{SWITCH_RUNAWAY}*: eq. 18 turned u far from the index "
                      "maximum and the paper's flow, whose speed grows with ‖Z‖², ran away.", ""]
        loops = sum(SAMPLED_LOOP_UNSTABLE in str(r.get("message", "")) for r in diverged)
        if loops:
            lines += [f"{loops} ran with gains whose *{SAMPLED_LOOP_UNSTABLE}* (k_n·dt ≥ 2, or the task PD's "
                      "sampled radius ≥ 1): no null-space flow can keep those stable.", ""]
        near = sum(NEAR_SINGULAR in str(r.get("message", "")) for r in diverged)
        if near:
            lines += [f"{near} {'was' if near == 1 else 'were'} *{NEAR_SINGULAR}* (cond ≥ "
                      f"{NEAR_SINGULAR_CONDITION:g} but under limits.max_condition): a lower limit stops "
                      "such runs as `singular` first.", ""]
    for fig in figures:
        lines += [f"![{fig}]({fig})", ""]
    return "\n".join(lines)

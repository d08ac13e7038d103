"""Paired statistics per sweep case (`[sweep.cases]`, the robustness study).

Within a case, strategies pair by sample as in `sweep_summary`: a reduction is the mean over
samples of 1 − peak/peak(reference) on the same wall, with the same BCa bootstrap interval
(`paired_reduction_ci`). Two are reported per case and null flow:

- *reduction*: the first-impact peak of `velocity+force` against `none` (what the method buys);
- *switch benefit*: the second peak of `velocity+force` against `velocity` (what eq. 18's switch
  to the sensed force buys after the first impact; both strategies move alike until then).

Only runs that ended `ok` and have the peak count; `statuses` counts every run of the case.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import cast

import numpy as np

from nullimpact.reports.sweep_summary import paired_reduction_ci
from nullimpact.vocab import STATUSES, Status, Strategy

CASE_COLUMN = "param:case"
"""The runs table's column naming a row's case (nullimpact.sweeps.spec.CASE)."""

MIN_PAIRED = 3
"""Fewer paired samples give no interval (and no mean): BCa needs a spread to correct."""


@dataclass(frozen=True)
class Paired:
    """A mean paired reduction 1 − x/reference over `n` samples, with its 95% BCa interval."""

    n: int
    mean: float | None = None
    ci: tuple[float, float] | None = None

    @property
    def helps(self) -> bool | None:
        """True when the interval lies above 0, False when it reaches 0 or below, None without one."""
        return None if self.ci is None else self.ci[0] > 0.0


@dataclass(frozen=True)
class CaseStats:
    case: str
    flow: str
    runs: int
    statuses: dict[str, int] = field(default_factory=dict)
    reduction: Paired = Paired(0)  # peak 1, velocity+force against none
    switch_benefit: Paired = Paired(0)  # peak 2, velocity+force against velocity

    @property
    def ok(self) -> int:
        return self.statuses.get(Status.OK, 0)

    @property
    def ok_share(self) -> float | None:
        return self.ok / self.runs if self.runs else None


def _peaks(rows: Iterable[dict], strategy: str, column: str) -> dict[int, float]:
    return {int(r["sample"]): float(r[column]) for r in rows
            if r["strategy"] == strategy and r["status"] == Status.OK and r.get(column) is not None
            and np.isfinite(float(r[column])) and float(r[column]) > 0}


def paired(rows: Sequence[dict], strategy: str, reference: str, column: str, rng: np.random.Generator) -> Paired:
    """Mean of 1 − x/x(reference) of `column` over the samples where both runs ended ok with it."""
    mine, ref = _peaks(rows, strategy, column), _peaks(rows, reference, column)
    keys = sorted(set(mine) & set(ref))
    if len(keys) < MIN_PAIRED:
        return Paired(len(keys))
    x = np.array([mine[k] for k in keys])
    base = np.array([ref[k] for k in keys])
    ci = cast("tuple[float, float]", paired_reduction_ci(x, base, rng))  # 1-D: a pair of floats
    return Paired(len(keys), float(np.mean(1.0 - x / base)), ci)


def status_counts(rows: Iterable[dict]) -> dict[str, int]:
    """Runs per status, every known status listed (0 when none ended so), then any other."""
    counts = dict.fromkeys(STATUSES, 0)
    for r in rows:
        counts[str(r["status"])] = counts.get(str(r["status"]), 0) + 1
    return counts


def case_stats(rows: Sequence[dict], cases: Sequence[str], flows: Sequence[str], seed: int = 0) -> dict[tuple[str, str], CaseStats]:
    """Statistics per (case, null flow); each case's rows pair within that case."""
    rng = np.random.default_rng(seed)
    by: dict[tuple[str, str], list[dict]] = {}
    for r in rows:
        by.setdefault((str(r.get(CASE_COLUMN)), str(r.get("null_flow"))), []).append(r)
    out = {}
    for case in cases:
        for flow in flows:
            mine = by.get((case, flow), [])
            out[case, flow] = CaseStats(
                case, flow, len(mine), status_counts(mine),
                paired(mine, Strategy.VELOCITY_FORCE, Strategy.NONE, "peak1", rng),
                paired(mine, Strategy.VELOCITY_FORCE, Strategy.VELOCITY, "peak2", rng),
            )
    return out


def percent_cell(p: Paired) -> str:
    """'23.1% [22.0, 24.2] (n = 98)', or '— (n = 2)' without enough pairs."""
    if p.mean is None or p.ci is None:
        return f"— (n = {p.n})"
    return f"{100 * p.mean:.1f}% [{100 * p.ci[0]:.1f}, {100 * p.ci[1]:.1f}] (n = {p.n})"


def status_cell(s: CaseStats) -> str:
    """'ok 298, diverged 2': the statuses that occurred."""
    return ", ".join(f"{k} {v}" for k, v in s.statuses.items() if v) or "no runs"


def cases_markdown(stats: Mapping[tuple[str, str], CaseStats], cases: Sequence[str], flows: Sequence[str]) -> str:
    """summary.md's section of a sweep with cases: per flow, one row per case."""
    head = ("case", "runs ok", "velocity+force vs none, peak 1 (mean, 95% CI)",
            "velocity+force vs velocity, peak 2 (mean, 95% CI)", "statuses")
    lines = ["## Per case", "",
             "Each case ran every sample; strategies pair within a case, on the same sample (the case's "
             "samples are the sweep's draws, the same at every case).", ""]
    for flow in flows:
        lines += [f"### `{flow}`", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for case in cases:
            s = stats[case, flow]
            share = "—" if s.ok_share is None else f"{s.ok} / {s.runs}"
            lines.append(f"| {case} | {share} | {percent_cell(s.reduction)} | {percent_cell(s.switch_benefit)} | "
                         f"{status_cell(s)} |")
        lines.append("")
    return "\n".join(lines)

"""Statistics of the safety study from its runs table (`nullimpact study safety`, docs/safety.md).

Everything here is a function of the rows alone (one per run: sample, strategy, `param:case`,
peaks, forces, the approach's time and speed, the paced path's speeds), so a report can be
rebuilt from a saved table. Shares count runs; paired gains pair a strategy's run with `none`'s
on the same wall, with the same BCa bootstrap as the sweep summaries (`paired_reduction_ci`).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from nullimpact.description.body_model import BodyRegion
from nullimpact.reports.case_stats import CASE_COLUMN, MIN_PAIRED, status_counts
from nullimpact.reports.sweep_summary import paired_reduction_ci
from nullimpact.vocab import Status, Strategy

BINDS_TOLERANCE = 1e-3
"""The limit binds at contact when the paced path's speed there is below (1 − this) × the cruise speed."""


@dataclass(frozen=True)
class Share:
    """`hits` of `n` runs."""

    hits: int
    n: int

    @property
    def value(self) -> float | None:
        return self.hits / self.n if self.n else None

    def cell(self) -> str:
        """'29 / 30 (97%)', or '—' without runs."""
        return "—" if not self.n else f"{self.hits} / {self.n} ({100 * self.hits / self.n:.0f}%)"


@dataclass(frozen=True)
class Ratio:
    """The mean over walls of x / x(none), paired, with its 95% BCa interval; n pairs."""

    n: int
    mean: float | None = None
    ci: tuple[float, float] | None = None

    def cell(self, percent: bool = False) -> str:
        """'×1.42 [1.38, 1.47] (n = 30)' or '+42% [38, 47] (n = 30)'; '— (n = 2)' with too few pairs."""
        if self.mean is None or self.ci is None:
            return f"— (n = {self.n})"
        if percent:
            return (f"{100 * (self.mean - 1):+.1f}% [{100 * (self.ci[0] - 1):+.1f}, {100 * (self.ci[1] - 1):+.1f}] "
                    f"(n = {self.n})")
        return f"×{self.mean:.3f} [{self.ci[0]:.3f}, {self.ci[1]:.3f}] (n = {self.n})"


def _finite(x: object) -> float | None:
    if x is None or isinstance(x, str):
        return None
    value = float(x)  # type: ignore[arg-type]  # a number of the table
    return value if np.isfinite(value) else None


def by_case(rows: Iterable[dict]) -> dict[tuple[str, str], list[dict]]:
    """Rows by (case, strategy)."""
    out: dict[tuple[str, str], list[dict]] = {}
    for r in rows:
        out.setdefault((str(r.get(CASE_COLUMN)), str(r["strategy"])), []).append(r)
    return out


def first_peak(r: Mapping) -> float | None:
    """The first transient peak (N): the first contact episode's peak, None without contact."""
    return _finite(r.get("peak1"))


def transient_share(rows: Sequence[Mapping], region: BodyRegion, scale: float = 1.0) -> Share:
    """Runs whose first transient peak is within `scale` × the region's transient limit, of the runs
    that touched (a first peak)."""
    limit = region.transient_force
    assert limit is not None, f"{region.name}: no transient limit"
    peaks = [p for p in map(first_peak, rows) if p is not None]
    return Share(sum(p <= scale * limit for p in peaks), len(peaks))


def max_force_share(rows: Sequence[Mapping], region: BodyRegion, scale: float = 1.0) -> Share:
    """Runs whose largest force over the whole run is within `scale` × the transient limit, of those that touched."""
    limit = region.transient_force
    assert limit is not None
    touched = [r for r in rows if first_peak(r) is not None]
    return Share(sum((_finite(r.get("max_force")) or 0.0) <= scale * limit for r in touched), len(touched))


def quasi_static_ok(status: str, final_force: float | None, region: BodyRegion) -> bool:
    """The quasi-static check of a run against the region clamped (`nullimpact safety` and the study):
    it ended ok with its sustained push (the force at its end) within the region's quasi-static limit."""
    return status == Status.OK and final_force is not None and final_force <= region.force


def quasi_static_share(rows: Sequence[Mapping], region: BodyRegion) -> Share:
    """Runs against the region clamped that pass the quasi-static check (`safety_speeds.quasi_static_ok`:
    ended ok with the final push within the quasi-static limit), of all of them."""
    return Share(sum(quasi_static_ok(str(r["status"]), _finite(r.get("final_force")), region) for r in rows), len(rows))


def peak_fractions(rows: Sequence[Mapping], region: BodyRegion) -> np.ndarray:
    """First peak / transient limit of every run that touched."""
    limit = region.transient_force
    assert limit is not None
    return np.array([p / limit for p in map(first_peak, rows) if p is not None], float)


def predicted_peak(r: Mapping, region: BodyRegion) -> float | None:
    """The two-body model's peak v_n √(μ k) for the run's actual normal at onset: v_n the normal speed
    just before the contact, μ from the region's m_H and the true reflected mass 1/m(q; n) there."""
    vn, index = _finite(r.get("pre_impact_normal_speed")), _finite(r.get("index_normal_at_onset"))
    if vn is None or index is None or index <= 0:
        return None
    return region.peak_force(1.0 / index, max(vn, 0.0))


def model_ratios(rows: Sequence[Mapping], region: BodyRegion) -> np.ndarray:
    """Measured first peak / the two-body model's peak, per run that touched."""
    out = []
    for r in rows:
        p, q = first_peak(r), predicted_peak(r, region)
        if p is not None and q is not None and q > 0:
            out.append(p / q)
    return np.array(out, float)


def binds_share(rows: Sequence[Mapping], cruise: float) -> Share:
    """Runs whose paced path was slower than the cruise speed at contact (the limit bound), of those that touched."""
    speeds = [_finite(r.get("path_speed_at_contact")) for r in rows]
    at = [s for s in speeds if s is not None]
    return Share(sum(s < (1 - BINDS_TOLERANCE) * cruise for s in at), len(at))


def mean_of(rows: Sequence[Mapping], column: str) -> tuple[float | None, int]:
    values = [x for x in (_finite(r.get(column)) for r in rows) if x is not None]
    return (float(np.mean(values)) if values else None), len(values)


def paired_ratio(rows: Sequence[Mapping], base: Sequence[Mapping], column: str, rng: np.random.Generator) -> Ratio:
    """Mean over the walls where both runs have `column` of x / x(base), with its BCa interval.

    The interval is that of the mean reduction 1 − x/base (`paired_reduction_ci`, whole walls
    resampled), mapped back: mean(x/base) = 1 − mean(1 − x/base)."""
    mine = {int(r["sample"]): _finite(r.get(column)) for r in rows}
    ref = {int(r["sample"]): _finite(r.get(column)) for r in base}
    keys = sorted(k for k in set(mine) & set(ref) if mine[k] is not None and ref[k])
    if len(keys) < MIN_PAIRED:
        return Ratio(len(keys))
    x = np.array([mine[k] for k in keys], float)
    b = np.array([ref[k] for k in keys], float)
    lo, hi = paired_reduction_ci(x, b, rng)
    return Ratio(len(keys), float(np.mean(x / b)), (1.0 - float(hi), 1.0 - float(lo)))


@dataclass(frozen=True)
class LimitedCell:
    """One region and strategy with the speed limit on."""

    runs: int
    statuses: dict[str, int]
    under_limit: Share  # first peak <= the transient limit
    under_margin: Share  # first peak <= (1 - margin) x the limit
    max_under_limit: Share  # the largest force of the run <= the limit
    fractions: np.ndarray  # first peak / limit
    binds: Share
    time_to_contact: float | None
    approach_speed: float | None
    contact: int  # runs that touched
    speed_gain: Ratio  # mean approach speed over none's
    time_ratio: Ratio  # time to contact over none's
    contact_speed_gain: Ratio  # the paced path's speed at contact over none's
    model: np.ndarray  # measured / two-body peak
    extra: dict[str, float] = field(default_factory=dict)


def limited_cell(rows: Sequence[dict], base: Sequence[dict], region: BodyRegion, margin: float, cruise: float,
                 rng: np.random.Generator) -> LimitedCell:
    tc, n_contact = mean_of(rows, "time_to_contact")
    speed, _ = mean_of(rows, "mean_approach_speed")
    return LimitedCell(
        len(rows), status_counts(rows), transient_share(rows, region), transient_share(rows, region, 1 - margin),
        max_force_share(rows, region), peak_fractions(rows, region), binds_share(rows, cruise), tc, speed, n_contact,
        paired_ratio(rows, base, "mean_approach_speed", rng), paired_ratio(rows, base, "time_to_contact", rng),
        paired_ratio(rows, base, "path_speed_at_contact", rng), model_ratios(rows, region))


def statuses_cell(statuses: Mapping[str, int]) -> str:
    """'ok 28, singular 2'."""
    return ", ".join(f"{k} {v}" for k, v in statuses.items() if v) or "no runs"


def stopped_after_contact(r: Mapping) -> bool:
    """A run that stopped (a status other than ok) after its first contact began."""
    t, end = _finite(r.get("time_to_contact")), _finite(r.get("simulated_s"))
    return r["status"] != Status.OK and t is not None and end is not None and end > t


def is_baseline(strategy: str) -> bool:
    return strategy == Strategy.NONE

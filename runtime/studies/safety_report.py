"""The safety study run to its report: the runs table, report.md with the tables and the classified
exceptions, and the figures; replaced as one set, report.md last (as the other studies do).

The exceptions are the limited runs whose first peak, or largest force, exceeds the share of the
transient limit the controller aims at, (1 − margin) × limit. Each is run again here (the same
scenario, deterministic) and its logs say why: a status other than ok, the force rising again
after the first compression (the controller's push), a second contact peaking higher, the
posture changing during the compression, the normal outside the cone, the paced speed above the
permissible speed of the posture at onset, the tool ahead of its path, the first compression above
the two-body model, damping in the region.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from nullimpact.description.body_model import BodyRegion
from nullimpact.description.scenario import scenario_from_dict
from nullimpact.experiment.episodes import contact_runs
from nullimpact.experiment.reflected_mass import worst_cone_mass
from nullimpact.experiment.run import force_norm, run_scenario
from nullimpact.reports.case_stats import CASE_COLUMN
from nullimpact.reports.outputs import file_set, prepare_out_dir, save_figure, write_text
from nullimpact.reports.safety_stats import (
    LimitedCell,
    Share,
    by_case,
    first_peak,
    limited_cell,
    max_force_share,
    predicted_peak,
    quasi_static_share,
    statuses_cell,
    stopped_after_contact,
    transient_share,
)
from nullimpact.reports.safety_study_plots import plot_approach_gains, plot_model_agreement, plot_peak_fractions
from nullimpact.reports.sweep_summary import BOOTSTRAP, INTERVAL_METHOD, ran_line
from nullimpact.studies.safety_study import CLAMPED, LIMITED, TRANSIENT, SafetyDesign
from nullimpact.sweeps.runner import plan_runs, run_key, run_sweep
from nullimpact.vocab import Status, Strategy

TABLES = ("runs.csv", "runs.meta.json", "runs.parquet")
FIGURES = ("safety-peaks.png", "safety-gains.png", "safety-model.png")
REPORT = "report.md"
HEADLINE_REGION = "hands and fingers"

PUSH_RISE = 1.02  # the episode's peak over its first compression's: the force rose again
POSTURE_CHANGE = 1.05  # the reflected mass at the peak over the one at onset
SPEED_EXCESS = 1.01  # the paced speed at onset over the permissible speed there
AHEAD = 1.02  # the tool's speed at onset over the path's
MODEL_EXCESS = 1.03  # the first compression's peak over the two-body model's


def report_files() -> tuple[str, ...]:
    return (*TABLES, REPORT, *FIGURES)


# ---- the exceptions ----------------------------------------------------------------


@dataclass(frozen=True)
class Exception_:
    """A limited run over (1 − margin) × limit, with what its logs say."""

    region: str
    strategy: str
    sample: int
    first_peak: float
    max_force: float
    limit: float
    aim: float  # (1 - margin) x limit
    status: str
    reasons: tuple[str, ...]

    @property
    def over_limit(self) -> bool:
        return max(self.first_peak, self.max_force) > self.limit


def is_exception(r: Mapping, region: BodyRegion, margin: float) -> bool:
    limit = region.transient_force
    assert limit is not None
    peak = first_peak(r)
    return peak is not None and max(peak, float(r.get("max_force") or 0.0)) > (1 - margin) * limit


def diagnose(row: Mapping, scenario: dict, region: BodyRegion) -> Exception_:
    """Run the exception's scenario again and read its logs (see the module's docstring)."""
    sc = scenario_from_dict(scenario, source=f"study safety sample {row['sample']}")
    res = run_scenario(sc)
    model, n = res.model, res.model.n
    limit = region.transient_force
    assert limit is not None
    margin = sc.safety.margin
    fn = force_norm(res)
    runs = contact_runs(fn, sc.impact_threshold)
    reasons: list[str] = []
    peak1, top = float(row.get("peak1") or 0.0), float(row.get("max_force") or 0.0)
    if not runs:
        return Exception_(region.name, sc.strategy, int(row["sample"]), peak1, top, limit, (1 - margin) * limit,
                          res.raw.status, ("the rerun found no contact",))
    a, b = runs[0]
    rising = np.flatnonzero(np.diff(fn[a:b]) < 0)
    first = a + int(rising[0]) if rising.size else b - 1  # the first compression's peak
    top_episode = a + int(np.argmax(fn[a:b]))
    t = res.raw.t_sub
    inward = -np.asarray(sc.wall.normal, float)
    q_on, q_pk = res.raw.sub[a, :n], res.raw.sub[first, :n]
    m_on, m_pk = 1 / model.index(q_on, inward), 1 / model.index(q_pk, inward)
    if res.raw.status != Status.OK:
        during = res.raw.sub.shape[0] <= b or fn[-1] > 0 and len(runs) == 1
        reasons.append(f"the run stopped `{res.raw.status}` at t = {float(row.get('simulated_s') or t[-1]):.3f} s, "
                       + ("during its first contact (the peak may be cut short)" if during else "after its first contact"))
    if fn[top_episode] > PUSH_RISE * fn[first]:
        reasons.append(f"the controller's push after the impact: the first compression peaked at {fn[first]:.1f} N "
                       f"(t = {t[first]:.4f} s) and the force rose again, in the same contact, to {fn[top_episode]:.1f} N "
                       f"(t = {t[top_episode]:.4f} s)")
    if len(runs) > 1 and top > PUSH_RISE * peak1:
        later = max(runs[1:], key=lambda r: fn[r[0]:r[1]].max())
        reasons.append(f"a later contact (t = {t[later[0]]:.3f} s) peaked at {fn[later[0]:later[1]].max():.1f} N, above the "
                       f"first's {peak1:.1f} N")
    if m_pk > POSTURE_CHANGE * m_on:
        reasons.append(f"the posture changed during the compression: the reflected mass along n rose from {m_on:.3f} kg "
                       f"at onset to {m_pk:.3f} kg at the first peak")
    v = sc.direction
    angle = math.degrees(math.acos(max(-1.0, min(1.0, float(v @ inward)))))
    if angle > sc.safety.cone_deg + 1e-9:
        reasons.append(f"the normal lies {angle:.1f}° from the path, outside the {sc.safety.cone_deg:g}° cone")
    path = res.raw.z[:, model.memory_layout.offsets()["path"][0] + 1]
    k = np.flatnonzero(res.raw.t_ctrl <= t[a])
    speed_on = float(path[k[-1]]) if k.size else 0.0
    cone = worst_cone_mass(model.inverse_task_inertia(q_on), v, sc.safety.cone_deg)
    allowed = region.permissible_speed(cone.mass)
    assert allowed is not None
    allowed *= 1 - margin
    if speed_on > SPEED_EXCESS * allowed:
        reasons.append(f"the paced speed lagged a falling limit: ṡ = {speed_on:.3f} m/s at onset, above the "
                       f"{allowed:.3f} m/s the posture there permits (worst normal {cone.mass:.2f} kg; the "
                       "path's deceleration is bounded)")
    before = max(a - 1, 0)
    tool = float(np.linalg.norm(model.jacobian(res.raw.sub[before, :n]) @ res.raw.sub[before, n:2 * n]))
    if tool > AHEAD * speed_on:
        reasons.append(f"the tool ran ahead of its path: |ṗ| = {tool:.3f} m/s against ṡ = {speed_on:.3f} m/s at onset")
    predicted = predicted_peak(row, region)
    if predicted is not None and fn[first] > MODEL_EXCESS * predicted:
        reasons.append(f"the first compression peaked {100 * (fn[first] / predicted - 1):.0f}% above the two-body model's "
                       f"{predicted:.1f} N (v_n = {float(row['pre_impact_normal_speed']):.3f} m/s, m_R = {m_on:.3f} kg): "
                       "the controller pushes during the compression, the model's robot is a free mass")
    if sc.wall.hc_damping > 0:
        reasons.append(f"the region's damping (wall.hc_damping = {sc.wall.hc_damping:g}) adds to the spring force")
    if not reasons:
        reasons.append(f"no cause found in the logs: the peak follows the two-body model ({predicted or 0:.1f} N "
                       f"predicted) and the pacing kept its speed")
    return Exception_(region.name, sc.strategy, int(row["sample"]), peak1, top, limit, (1 - margin) * limit,
                      res.raw.status, tuple(reasons))


# ---- statistics per region and strategy ----------------------------------------------


@dataclass(frozen=True)
class RegionStats:
    region: BodyRegion
    transient: dict[str, Share]  # at the nominal speed, by strategy
    transient_max: dict[str, Share]
    transient_statuses: dict[str, dict[str, int]]
    quasi_static: dict[str, Share]
    clamped_final: dict[str, tuple[float, float]]  # (median, max) of the clamped push, N
    clamped_statuses: dict[str, dict[str, int]]
    limited: dict[str, LimitedCell]


def region_stats(design: SafetyDesign, rows: Sequence[dict]) -> list[RegionStats]:
    from nullimpact.reports.case_stats import status_counts

    rng = np.random.default_rng(design.spec.seed)
    cells = by_case(rows)
    margin = design.spec.base.safety.margin
    out = []
    for region in design.regions:
        t = {s: cells.get((design.case(TRANSIENT, region), s), []) for s in design.spec.strategies}
        c = {s: cells.get((design.case(CLAMPED, region), s), []) for s in design.spec.strategies}
        lim = {s: cells.get((design.case(LIMITED, region), s), []) for s in design.spec.strategies}
        finals = {s: [float(r["final_force"]) for r in rs if r.get("final_force") is not None] for s, rs in c.items()}
        out.append(RegionStats(
            region,
            {s: transient_share(rs, region) for s, rs in t.items()},
            {s: max_force_share(rs, region) for s, rs in t.items()},
            {s: status_counts(rs) for s, rs in t.items()},
            {s: quasi_static_share(rs, region) for s, rs in c.items()},
            {s: (float(np.median(f)), float(np.max(f))) if f else (math.nan, math.nan) for s, f in finals.items()},
            {s: status_counts(rs) for s, rs in c.items()},
            {s: limited_cell(rs, lim[Strategy.NONE], region, margin, design.cruise_speed, rng) for s, rs in lim.items()},
        ))
    return out


def exceptions(design: SafetyDesign, rows: Sequence[dict]) -> list[Exception_]:
    """Every limited run over (1 − margin) × limit, diagnosed from a rerun of it."""
    margin = design.spec.base.safety.margin
    limited = {design.case(LIMITED, r): r for r in design.regions}
    todo = [r for r in rows if str(r.get(CASE_COLUMN)) in limited and is_exception(r, limited[str(r[CASE_COLUMN])], margin)]
    if not todo:
        return []
    plan = {run_key(p): p for p in plan_runs(design.spec)}
    return [diagnose(r, plan[run_key(r)]["scenario"], limited[str(r[CASE_COLUMN])]) for r in todo]


# ---- markdown -----------------------------------------------------------------------------


def _pct(x: float) -> str:
    return f"{100 * x:.0f}%"


def _fractions_cell(f: np.ndarray) -> str:
    if not f.size:
        return "—"
    return f"{np.median(f):.2f} [{np.percentile(f, 95):.2f}, {f.max():.2f}]"


def _model_cell(f: np.ndarray) -> str:
    if not f.size:
        return "—"
    return f"{np.median(f):.3f} [{f.min():.3f}, {f.max():.3f}]"


def _num(x: float | None, fmt: str = ".3f") -> str:
    return "—" if x is None else format(x, fmt)


def nominal_tables(design: SafetyDesign, stats: Sequence[RegionStats]) -> str:
    strategies = design.spec.strategies
    head = ["region", "transient limit (N)", *strategies]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for s in stats:
        lines.append("| " + " | ".join([s.region.name, f"{s.region.transient_force:g}",
                                        *(s.transient[x].cell() for x in strategies)]) + " |")
    head = ["region", "k (N/mm)", "quasi-static limit (N)", *(f"{x}: passes (push median / max, N)" for x in strategies)]
    qs = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for s in stats:
        qs.append("| " + " | ".join([s.region.name, f"{s.region.stiffness:g}", f"{s.region.force:g}", *(
            f"{s.quasi_static[x].cell()} ({s.clamped_final[x][0]:.1f} / {s.clamped_final[x][1]:.1f})"
            for x in strategies)]) + " |")
    return ("### First transient peak under the transient limit (the region free to recoil)\n\n" + "\n".join(lines)
            + "\n\n### Sustained push under the quasi-static limit (the region clamped)\n\n" + "\n".join(qs) + "\n")


def limited_table(design: SafetyDesign, stats: Sequence[RegionStats]) -> str:
    head = ["region", "strategy", "runs", "peak ≤ limit", "peak ≤ (1 − margin) limit", "max force ≤ limit",
            "peak / limit: median [p95, max]", "limit binds", "time to contact (s)", "mean approach speed (m/s)",
            "approach speed / none's", "time to contact / none's", "path speed at contact / none's",
            "peak / two-body model: median [min, max]"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for s in stats:
        for i, x in enumerate(design.spec.strategies):
            c = s.limited[x]
            base = x == Strategy.NONE
            lines.append("| " + " | ".join([
                s.region.name if i == 0 else "", x, statuses_cell(c.statuses), c.under_limit.cell(), c.under_margin.cell(),
                c.max_under_limit.cell(), _fractions_cell(c.fractions), c.binds.cell(), _num(c.time_to_contact),
                _num(c.approach_speed), "(baseline)" if base else c.speed_gain.cell(),
                "(baseline)" if base else c.time_ratio.cell(), "(baseline)" if base else c.contact_speed_gain.cell(),
                _model_cell(c.model)]) + " |")
    return "\n".join(lines) + "\n"


def status_notes(design: SafetyDesign, rows: Sequence[dict]) -> str:
    """How many runs of each kind stopped early, and when: before their first contact, or after it."""
    kinds = {label: kind for (kind, _region), label in design.cases.items()}
    counts: dict[str, dict[str, int]] = {k: {"before": 0, "after": 0, "never": 0} for k in (TRANSIENT, CLAMPED, LIMITED)}
    for r in rows:
        if r["status"] == Status.OK:
            continue
        kind = kinds.get(str(r.get(CASE_COLUMN)))
        if kind is None:
            continue
        key = "after" if stopped_after_contact(r) else ("never" if r.get("time_to_contact") is None else "before")
        counts[kind][key] += 1
    parts = []
    for kind, c in counts.items():
        total = sum(c.values())
        if total:
            parts.append(f"{kind}: {total} stopped early, {c['after']} of them after their first contact began and "
                         f"{c['never']} before any contact")
    return ("; ".join(parts) + ".") if parts else "Every run ended ok."


def exceptions_markdown(found: Sequence[Exception_]) -> str:
    if not found:
        return "No limited run exceeded (1 − margin) × its region's transient limit.\n"
    head = ("region", "strategy", "sample", "first peak (N)", "max force (N)", "aim / limit (N)", "status", "why (from the logs)")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for e in found:
        lines.append("| " + " | ".join([e.region, e.strategy, str(e.sample), f"{e.first_peak:.1f}", f"{e.max_force:.1f}",
                                        f"{e.aim:.0f} / {e.limit:.0f}" + (" **over**" if e.over_limit else ""), e.status,
                                        "; ".join(e.reasons)]) + " |")
    return "\n".join(lines) + "\n"


def headline(design: SafetyDesign, stats: Sequence[RegionStats]) -> str:
    """The paper's method against `none` for the hand (or where the limit binds, if not for the hand)."""
    robot = design.spec.base.robot.name
    by_region = {s.region.name: s for s in stats}
    hand = by_region.get(HEADLINE_REGION)
    if hand is None:
        return f"(the study did not run {HEADLINE_REGION!r})"
    cell = hand.limited[Strategy.VELOCITY_FORCE]
    base = hand.limited[Strategy.NONE]
    binds = [s.region.name for s in stats if (s.limited[Strategy.NONE].binds.value or 0) > 0.5]
    if (base.binds.value or 0) < 0.5 and (cell.binds.value or 0) < 0.5:
        return (f"At a cruise speed of {design.cruise_speed:g} m/s the limit does not bind for the hand on {robot}: "
                "both strategies approach it at the cruise speed, so the method gains nothing there; it binds for "
                + (", ".join(binds) if binds else "no region") + ".")
    g = cell.speed_gain
    if g.mean is None or g.ci is None:
        return f"Too few paired runs for the hand on {robot} (n = {g.n})."
    return (f"The paper's method (velocity+force) lets the {robot} approach a hand {100 * (g.mean - 1):.1f}% faster "
            f"at equal compliance ({INTERVAL_METHOD} 95% interval {100 * (g.ci[0] - 1):.1f} to {100 * (g.ci[1] - 1):.1f}%, "
            f"n = {g.n} paired walls; mean approach speed {cell.approach_speed:.3f} against {base.approach_speed:.3f} m/s, "
            f"cruise {design.cruise_speed:g} m/s).")


def _design_text(design: SafetyDesign) -> str:
    sc = design.spec.base
    drives = (f" The Panda runs with `limits.drives = \"{design.drives}\"` in every case." if design.drives else "")
    return (
        f"The unknown-wall study's random walls and paths ({design.spec.samples} walls, the same for every strategy and "
        f"case), each a body region of `{design.body_model.name}`. **Transient**: the wall is the region (its spring in "
        f"series with its free mass) at the nominal {design.nominal_speed:g} m/s, the speed limit off. **Clamped**: the "
        f"region clamped (a fixed spring of its k on the same geometry, as `nullimpact safety` reruns it) at the same "
        f"speed; its push at the end of the {sc.timing.duration:g} s run against the quasi-static limit. **Limited**: the "
        f"same body wall with `safety.mode = \"limit\"` at a cruise speed of {design.cruise_speed:g} m/s, "
        f"{design.limited_duration:g} s long; the controller paces the path under (1 − {sc.safety.margin:g}) × the "
        f"transient limit for the worst normal within {sc.safety.cone_deg:g}° of the path.{drives}\n\n"
        "*peak* is the first contact's peak force; *limit binds*: the paced path ran below the cruise speed at contact "
        "(*path speed at contact* is that speed: the permissible speed the posture reached); "
        "*approach speed / none's* and *time to contact / none's* are the means over walls of the paired ratio against "
        f"`none` on the same wall, with {INTERVAL_METHOD} bootstrap 95% intervals ({BOOTSTRAP} resamples) over the "
        "walls where both touched; *two-body model* is v_n √(μ k) with the run's normal speed just before contact and "
        "the true reflected mass 1/m(q; n) at onset."
    )


def safety_markdown(design: SafetyDesign, rows: Sequence[dict], stats: Sequence[RegionStats], found: Sequence[Exception_],
                    info: Mapping[str, Any]) -> str:
    spec = design.spec
    lines = [
        f"# Safety study: {spec.base.robot.name}, {spec.samples} walls × {len(spec.cases)} cases × "
        f"{len(spec.strategies)} strategies = {len(rows)} runs",
        "",
        headline(design, stats),
        "",
        ran_line(dict(info), len(rows)),
        "",
        _design_text(design),
        "",
        f"## At the nominal {design.nominal_speed:g} m/s",
        "",
        nominal_tables(design, stats),
        f"## With the speed limit, cruise {design.cruise_speed:g} m/s",
        "",
        limited_table(design, stats),
        status_notes(design, rows),
        "",
        f"## Exceptions: limited runs over (1 − margin) × limit ({len(found)})",
        "",
        exceptions_markdown(found),
        "## Figures",
        "",
        *(f"![{f}]({f})\n" for f in FIGURES),
    ]
    return "\n".join(lines)


def _figures(design: SafetyDesign, stats: Sequence[RegionStats]) -> dict[str, Any]:
    names = [s.region.name for s in stats]
    strategies = design.spec.strategies
    robot = design.spec.base.robot.name
    margin = design.spec.base.safety.margin
    peaks = {x: [s.limited[x].fractions for s in stats] for x in strategies}
    gains = {x: [s.limited[x].speed_gain for s in stats] for x in strategies if x != Strategy.NONE}
    model = {x: [s.limited[x].model for s in stats] for x in strategies}
    return {
        "safety-peaks.png": plot_peak_fractions(names, peaks, margin,
                                                title=f"first peak / transient limit, speed limit on ({robot})").figure,
        "safety-gains.png": plot_approach_gains(names, gains, title=f"mean approach speed over none's ({robot})").figure,
        "safety-model.png": plot_model_agreement(names, model, title=f"measured / two-body peak ({robot})").figure,
    }


def safety_study_and_report(design: SafetyDesign, out: Path, *, workers: int | None = None, scheduler: str | None = None,
                            resume: bool = False, progress: bool = True, table_format: str = "parquet",
                            force: bool = False) -> str:
    """Run the study into `out` and write its report; returns what the command prints."""
    files = report_files()
    prepare_out_dir(out, {"chunks", "sweep.json", *files}, force, adopt=resume)
    with file_set(out, files, marker=REPORT) as staging:
        info: dict[str, Any] = run_sweep(design.spec, out, workers=workers, scheduler=scheduler, resume=resume,
                                         progress=progress, table_format=table_format, table_dir=staging)
        rows = info["rows"]
        stats = region_stats(design, rows)
        found = exceptions(design, rows)
        for name, fig in _figures(design, stats).items():
            save_figure(fig, staging / name)
        info["backend"] = f"scheduler {scheduler}" if scheduler else f"{workers or 'all'} local workers"
        write_text(staging / REPORT, safety_markdown(design, rows, stats, found, info))
    over = sum(e.over_limit for e in found)
    return (f"{headline(design, stats)}\n{len(found)} limited runs over (1 − margin) × limit, {over} over the limit "
            f"itself\nwrote {Path(info['table']).name}, {REPORT} and {len(FIGURES)} figures to {out}/")

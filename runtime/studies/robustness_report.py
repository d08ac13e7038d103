"""The robustness study run to its report: the runs table, summary.md with the tables and the
sentences saying where the method stops helping, and one figure per axis and per grid.

The files are replaced as one set, summary.md last (as `sweep_report` does for a sweep).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from nullimpact.reports.case_stats import CaseStats, Paired, case_stats, percent_cell, status_cell
from nullimpact.reports.outputs import file_set, prepare_out_dir, save_figure, write_text
from nullimpact.reports.robustness_plots import plot_axis, plot_grid
from nullimpact.reports.sweep_summary import BOOTSTRAP, INTERVAL_METHOD, ran_line
from nullimpact.studies.robustness import (
    DELAYS,
    HC_ALPHA,
    HC_EXPONENT,
    NOMINAL_PENETRATION,
    Axis,
    Design,
    hunt_crossley_values,
)
from nullimpact.sweeps.runner import run_sweep

TABLES = ("runs.csv", "runs.meta.json", "runs.parquet")
OK_SHARE_DROP = 0.02
"""A value whose share of runs ending ok differs this much from the nominal point's is named, with its statuses."""
HARM = 0.01
"""The advice to drop the switch needs its interval below 0 and a mean at least this much below 0."""


def figure_names(design: Design) -> list[str]:
    """The figures the report writes: one per axis, one per grid."""
    names = [f"robustness-{a.name}.png" for a in design.axes]
    return names + ([f"robustness-{design.grid.name}.png"] if design.grid else [])


def report_files(design: Design) -> tuple[str, ...]:
    """Replaced as one set (summary.md last): never a new table beside an old report."""
    return (*TABLES, "summary.md", *figure_names(design))


Stats = Mapping[tuple[str, str], CaseStats]


def _cell(p: Paired) -> str:
    """'23.1% [22.0, 24.2], n = 98' (in a sentence's parentheses)."""
    if p.mean is None or p.ci is None:
        return f"n = {p.n}, too few to tell"
    return f"{100 * p.mean:.1f}% [{100 * p.ci[0]:.1f}, {100 * p.ci[1]:.1f}], n = {p.n}"


def _verdict(axis: Axis, points: Sequence[Paired], claim: str, short: str) -> str:
    """Where `claim` ("lowers the first peak against `none`") holds along the axis: the paired
    reduction's 95% interval lies above 0. `short` is the claim once named ("lowers it")."""
    fails = [i for i, p in enumerate(points) if p.helps is not True]
    if not fails:
        last = len(points) - 1
        return f"{claim} at every value tested ({axis.named([axis.values[last]])}: {_cell(points[last])})"

    def how(p: Paired) -> str:
        if p.ci is None:
            return "cannot be measured"
        return "raises it" if p.ci[1] < 0 else f"no longer {short} measurably"

    first = fails[0]
    if not axis.numeric:
        return f"{claim} except " + "; ".join(
            f"at {axis.named([axis.values[i]])}, where it {how(points[i])} ({_cell(points[i])})" for i in fails)
    if first == 0:
        return f"{claim} not even at {axis.named([axis.values[0]])}: there it {how(points[0])} ({_cell(points[0])})"
    upto = "only at" if first == 1 else "up to"
    text = (f"{claim} {upto} {axis.named([axis.values[first - 1]])} ({_cell(points[first - 1])}) and "
            f"from {axis.named([axis.values[first]])} on {how(points[first])} ({_cell(points[first])})")
    again = [i for i in range(first + 1, len(points)) if points[i].helps is True]
    if again:
        text += f", though it does again at {axis.named([axis.values[i] for i in again])}"
    return text


def _advice(axis: Axis, reduction: Sequence[Paired], switch: Sequence[Paired]) -> str:
    """What a user should do where the switch or the method stops helping."""
    harmful = [axis.values[i] for i, p in enumerate(switch)
               if p.ci is not None and p.ci[1] < 0 and p.mean is not None and p.mean <= -HARM]
    useless = [axis.values[i] for i, p in enumerate(reduction) if p.helps is False]
    out = []
    if harmful:
        out.append(f"at {axis.named(harmful)}, use `velocity` (no switch): the switch raises the second peak there")
    if useless:
        out.append(f"at {axis.named(useless)}, the null motion does not lower the first peak measurably")
    return ("; ".join(out) + ".") if out else ""


def _failures(s: CaseStats) -> str:
    return ", ".join(f"{k} {v}" for k, v in s.statuses.items() if v and k != "ok") or "none failed"


def _ok_note(axis: Axis, stats: Sequence[CaseStats], nominal: CaseStats) -> str:
    """How often the runs end ok along the axis, against the nominal point's share."""
    base = nominal.ok_share
    if base is None:
        return ""
    at_nominal = f"{100 * base:.0f}%" + (f"; {_failures(nominal)}" if base < 1 else "")
    differ: dict[str, list[str]] = {"Fewer": [], "More": []}
    for x, s in zip(axis.values, stats, strict=False):
        if s is not nominal and s.ok_share is not None and abs(s.ok_share - base) > OK_SHARE_DROP:
            differ["Fewer" if s.ok_share < base else "More"].append(
                f"{100 * s.ok_share:.0f}% at {axis.named([x])} ({_failures(s)})")
    if not differ["Fewer"] and not differ["More"]:
        return f"The runs end ok about as often at every value as at the nominal point ({at_nominal})."
    return " ".join(f"{word} runs end ok than at the nominal point ({at_nominal}): " + "; ".join(parts) + "."
                    for word, parts in differ.items() if parts)


def axis_sentences(axis: Axis, stats: Stats, flows: Sequence[str], nominal: str) -> list[str]:
    """One sentence per flow: where the method and where the switch stop helping along `axis`."""
    out = []
    for flow in flows:
        points = [stats[c, flow] for c in axis.cases]
        reduction = [s.reduction for s in points]
        switch = [s.switch_benefit for s in points]
        advice = _advice(axis, reduction, switch)
        out.append(f"**{axis.title}, `{flow}` flow.** "
                   + _verdict(axis, reduction, "velocity+force lowers the first peak against `none`", "lowers it") + "; "
                   + _verdict(axis, switch, "the switch (eq. 18) lowers the second peak against `velocity`",
                              "lowers it") + ". "
                   + (f"In practice: {advice} " if advice else "")
                   + _ok_note(axis, points, stats[nominal, flow]))
    return out


def _grid_row(columns: Sequence[float], cells: Sequence[Paired]) -> tuple[float | None, float | None, float | None]:
    """(the largest μ up to which every cell helps, the first μ that does not, the first μ that hurts)."""
    first = next((i for i, p in enumerate(cells) if p.helps is not True), None)
    hurts = next((columns[i] for i, p in enumerate(cells) if p.ci is not None and p.ci[1] < 0), None)
    if first is None:
        return columns[-1], None, hurts
    return (None if first == 0 else columns[first - 1]), columns[first], hurts


def _listed(items: Sequence[str]) -> str:
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


def grid_sentences(design: Design, stats: Stats, flows: Sequence[str]) -> list[str]:
    """Per flow: up to which μ the switch helps in each row of the grid (rows that agree said once),
    and whether the method lowers the first peak in every cell."""
    grid = design.grid
    if grid is None:
        return []
    out = []
    for flow in flows:
        rows = [_grid_row(grid.columns, [stats[c, flow].switch_benefit for c in row]) for row in grid.cases]

        def said(upto: float | None, stops: float | None, hurts: float | None) -> str:
            if stops is None:
                return f"helps at every μ tested, up to μ = {upto:g}"
            text = "helps at no μ tested" if upto is None else (
                "helps only on a frictionless wall (μ = 0)" if upto == 0 else f"helps up to μ = {upto:g}")
            if hurts is not None and hurts == stops:
                return text + f" and raises the second peak from μ = {hurts:g} on"
            text += f", its interval reaches 0 at μ = {stops:g}"
            return text + (f" and it raises the second peak from μ = {hurts:g} on" if hurts is not None else "")

        groups: dict[tuple[float | None, float | None, float | None], list[str]] = {}
        for name, r in zip(grid.rows, rows, strict=False):
            groups.setdefault(r, []).append(grid.row_say.format(f"{name:g}" if isinstance(name, float) else name))
        if len(groups) == 1:
            text = f"with every {grid.row_title} the switch {said(*rows[0])}"
        else:
            text = "; ".join(f"with {_listed(names)} the switch {said(*r)}" for r, names in groups.items())
        reduction = [stats[c, flow].reduction for row in grid.cases for c in row]
        method = ("velocity+force lowers the first peak against `none` in every cell"
                  if all(p.helps is True for p in reduction) else
                  f"velocity+force does not lower the first peak measurably in {sum(p.helps is not True for p in reduction)} "
                  f"of the {len(reduction)} cells")
        out.append(f"**{grid.title}, `{flow}` flow.** {text[0].upper() + text[1:]}; {method}.")
    return out


def _axis_table(design: Design, stats: Stats, flow: str) -> str:
    head = ("axis", "value", "case", "runs ok", "v+f vs none, peak 1 (mean, 95% CI)",
            "v+f vs velocity, peak 2 (mean, 95% CI)", "statuses")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for axis in design.axes:
        for x, case in zip(axis.values, axis.cases, strict=False):
            s = stats[case, flow]
            share = "—" if s.ok_share is None else f"{s.ok} / {s.runs} ({100 * s.ok_share:.0f}%)"
            lines.append("| " + " | ".join([axis.title, f"{x:g}" if isinstance(x, float) else str(x), case, share,
                                            percent_cell(s.reduction), percent_cell(s.switch_benefit),
                                            status_cell(s)]) + " |")
    return "\n".join(lines) + "\n"


def _grid_table(design: Design, stats: Stats, flow: str, metric: str) -> str:
    grid = design.grid
    assert grid is not None
    head = [f"{grid.row_title} \\ {grid.column_title}", *(f"{c:g}" for c in grid.columns)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r, row in zip(grid.rows, grid.cases, strict=False):
        name = f"{r:g}" if isinstance(r, float) else str(r)
        lines.append("| " + " | ".join([name, *(percent_cell(getattr(stats[c, flow], metric)) for c in row)]) + " |")
    return "\n".join(lines) + "\n"


def _design_text(design: Design) -> str:
    sc = design.spec.base
    hc = hunt_crossley_values(sc.wall.stiffness)
    dt_ms = 1e3 * sc.timing.dt
    drives = ("; ideal drives (the spatial default is the datasheet's: the `drives` line runs them; with them "
              "most runs of a fast task motion fault on it alone, `none` included)"
              if sc.spatial else "; ideal drives (the planar arm has no datasheet)")
    return (
        "The study runs the unknown-wall study's random walls at every case (the same walls at each, so "
        "cases compare wall by wall). The **nominal case** is the ideal world of the unknown-wall study, run "
        f"for run{' with ideal drives' if sc.spatial else ''}: the ideal sensor, no latency, a frictionless linear wall "
        f"(K = {sc.wall.stiffness:g} N/m){drives}. Each line changes one thing from it. The noise lines keep "
        "the other values of their preset (bias, filter, one period of delay, resolution); the delays are "
        f"in control periods, {', '.join(str(d) for d in DELAYS)} = "
        f"{', '.join(f'{d * dt_ms:g}' for d in DELAYS)} ms at dt = {sc.timing.dt:g} s: the *sensing delay* "
        "(`sensor.delay`) late-delivers the force to the switch and the detection only, the *control delay* "
        "(`timing.control_delay`) holds every torque back, so it delays the whole loop, `none` included. The "
        f"Hunt–Crossley wall (n = {HC_EXPONENT:g}) is as stiff as the linear wall at δ₀ = "
        f"{1e3 * NOMINAL_PENETRATION:g} mm (the same force K δ₀ there: k = K δ₀^(1−n) = "
        f"{hc['wall.stiffness']:.4g} N/m^{HC_EXPONENT:g}), with λ = 1.5 α k, α = {HC_ALPHA:g} s/m "
        f"(λ = {hc['wall.hc_damping']:.4g} N s/m^{HC_EXPONENT + 1:g}).\n\n"
        f"*Reduction* is the mean over walls of 1 − peak(velocity+force)/peak(none) of the first impact; the "
        "*switch's benefit* the same of the second peak against `velocity`, which moves as velocity+force "
        "does until eq. 18 switches to the sensed force. Both pair runs on the same wall that ended ok and "
        f"have the peak (n of them in each cell), with {INTERVAL_METHOD} bootstrap 95% intervals "
        f"(scipy.stats.bootstrap, {BOOTSTRAP} resamples). *Stops helping* means the interval reaches 0."
    )


def robustness_markdown(design: Design, rows: list[dict], stats: Stats, info: Mapping[str, Any],
                        figures: Sequence[str]) -> str:
    spec = design.spec
    flows = spec.flows
    walls = spec.samples
    lines = [
        f"# Robustness study: {spec.base.robot.name}, {walls} walls × {len(spec.cases)} cases × "
        f"{len(spec.strategies)} strategies × {len(flows)} null flow{'s' * (len(flows) > 1)} = {len(rows)} runs",
        "",
        ran_line(dict(info), len(rows)),
        "",
        _design_text(design),
        "",
        "## Where the method stops helping",
        "",
    ]
    for axis in design.axes:
        lines += [f"- {s}" for s in axis_sentences(axis, stats, flows, design.nominal)]
    lines += [f"- {s}" for s in grid_sentences(design, stats, flows)]
    lines.append("")
    for flow in flows:
        lines += [f"## Per axis, `{flow}` flow", "", _axis_table(design, stats, flow)]
    if design.grid is not None:
        for flow in flows:
            for metric, title in (("reduction", "v+f vs none, first peak"), ("switch_benefit", "v+f vs velocity, second peak")):
                lines += [f"## {design.grid.title}: {title}, `{flow}` flow", "", _grid_table(design, stats, flow, metric)]
    lines += ["## Figures", ""]
    for fig in figures:
        lines += [f"![{fig}]({fig})", ""]
    return "\n".join(lines)


def _figures(design: Design, stats: Stats) -> dict[str, Any]:
    flows = design.spec.flows
    out: dict[str, Any] = {}
    for axis in design.axes:
        out[f"robustness-{axis.name}.png"] = plot_axis(
            axis.values, {f: [stats[c, f] for c in axis.cases] for f in flows}, f"{axis.title} ({design.spec.base.robot.name})",
            axis.title)
    grid = design.grid
    if grid is not None:
        out[f"robustness-{grid.name}.png"] = plot_grid(
            grid.rows, grid.columns, {f: [[stats[c, f] for c in row] for row in grid.cases] for f in flows},
            f"{grid.title} ({design.spec.base.robot.name})", grid.row_title, grid.column_title)
    return out


def robustness_and_report(design: Design, out: Path, *, workers: int | None = None, scheduler: str | None = None,
                          resume: bool = False, progress: bool = True, table_format: str = "parquet",
                          force: bool = False) -> str:
    """Run the study into `out` and write its report; returns what the command prints."""
    spec = design.spec
    files = report_files(design)
    prepare_out_dir(out, {"chunks", "sweep.json", *files}, force, adopt=resume)
    with file_set(out, files, marker="summary.md") as staging:
        info: dict[str, Any] = run_sweep(spec, out, workers=workers, scheduler=scheduler, resume=resume,
                                         progress=progress, table_format=table_format, table_dir=staging)
        rows = info["rows"]
        stats = case_stats(rows, [c.label for c in spec.cases], spec.flows, seed=spec.seed)
        figures = _figures(design, stats)
        for name, fig in figures.items():
            save_figure(fig, staging / name)
        info["backend"] = f"scheduler {scheduler}" if scheduler else f"{workers or 'all'} local workers"
        write_text(staging / "summary.md", robustness_markdown(design, rows, stats, info, list(figures)))
    sentences = [s for a in design.axes for s in axis_sentences(a, stats, spec.flows, design.nominal)]
    sentences += grid_sentences(design, stats, spec.flows)
    return "\n".join(f"- {s}" for s in sentences) + f"\nwrote {Path(info['table']).name}, summary.md and " \
        f"{len(figures)} figures to {out}/"

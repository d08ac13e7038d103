"""The `nullimpact safety` table and figure, drawn from its JSON records (docs/safety.md).

Both take the records as `SafetyRecord.to_dict` writes them (a list of mappings), so a saved
`--json` file can be printed and drawn again. The figure follows runtime/reports/plots.py: it
draws into `ax=` (or a new pyplot-free Figure) and returns the Axes.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from nullimpact.reports.plots import STRATEGY_COLORS
from nullimpact.vocab import Status, Strategy

Record = Mapping[str, Any]

NOT_PERMITTED = "not permitted"
FIGURE_STRATEGIES: tuple[str, ...] = (Strategy.NONE, Strategy.VELOCITY_FORCE)


def _regions(records: Sequence[Record]) -> list[str]:
    return list(dict.fromkeys(r["region"] for r in records))


def _strategies(records: Sequence[Record]) -> list[str]:
    return list(dict.fromkeys(r["strategy"] for r in records))


def _speed(x: float | None) -> str:
    return NOT_PERMITTED if x is None else f"{x:.3f}"


def _gain(x: float | None) -> str:
    return "" if x is None else f"×{x:.2f}"


def _status(r: Record) -> str:
    runs = [s for s in (r["status"], r["status_clamped"]) if s != Status.OK]
    parts = [] if r["contact"] else ["no contact"]
    return ", ".join(parts + runs) or Status.OK


def table_rows(records: Sequence[Record]) -> tuple[list[str], list[list[str]]]:
    """(header, rows): one row per region and strategy, the region named on its first row."""
    header = ["region", "strategy", "v true (m/s)", "gain", "v cone (m/s)", "gain", "v crude (m/s)",
              "push / limit (N)", "quasi-static", "runs"]
    rows: list[list[str]] = []
    for region in _regions(records):
        for i, r in enumerate(x for x in records if x["region"] == region):
            rows.append([region if i == 0 else "", r["strategy"], _speed(r["v_max_true"]), _gain(r["gain_true"]),
                         _speed(r["v_max_cone"]), _gain(r["gain_cone"]), _speed(r["v_max_crude"]),
                         f"{r['final_force_n']:.1f} / {r['f_quasi_static_limit']:.0f}",
                         "ok" if r["quasi_static_ok"] else "over", _status(r)])
    return header, rows


def masses_line(records: Sequence[Record]) -> str:
    """The masses behind the speeds: the crude one, and per strategy along v and over the cone."""
    first: dict[str, Record] = {}
    for r in records:
        first.setdefault(r["strategy"], r)
    if not first:
        return ""
    any_record = next(iter(first.values()))
    parts = [f"{s} {r['m_reflected_kg']:.3f} / {r['m_reflected_cone_kg']:.3f} (start {r['m_reflected_start_kg']:.3f})"
             for s, r in first.items()]
    return (f"robot mass (kg): crude M/2 = {any_record['m_crude_kg']:.3f}; at contact start, along v / worst "
            f"within {any_record['cone_deg']:g}°: " + "; ".join(parts))


def format_table(records: Sequence[Record], markdown: bool = False) -> str:
    """The regions × strategies table: v_max from each mass, the gains over `none`, the clamped push."""
    header, rows = table_rows(records)
    if markdown:
        lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        lines += ["| " + " | ".join(row) + " |" for row in rows]
        return "\n".join(lines)
    widths = [max(len(h), *(len(row[i]) for row in rows)) if rows else len(h) for i, h in enumerate(header)]
    def line(cells: Sequence[str]) -> str:
        return "  ".join(c.ljust(w) for c, w in zip(cells, widths, strict=True)).rstrip()
    return "\n".join([masses_line(records), line(header), line(["-" * w for w in widths]), *map(line, rows)])


MASS_KINDS: tuple[tuple[str, str], ...] = (("true", "v_max_true"), ("cone", "v_max_cone"))
HATCH = {"true": "", "cone": "///"}


def plot_safety_speeds(records: Sequence[Record], ax: Axes | None = None, *,
                       strategies: Sequence[str] = FIGURE_STRATEGIES, robot: str | None = None) -> Axes:
    """Permissible speed per region: the crude mass's bar, then for each strategy (`none` and
    `velocity+force` by default) the true mass's and the cone's, side by side. Regions without
    transient contact are marked "not permitted"; `robot` goes into the title."""
    if ax is None:
        ax = Figure(figsize=(11.0, 4.6), layout="constrained").add_subplot()
    regions = _regions(records)
    lookup = {(r["region"], r["strategy"]): r for r in records}
    series: list[tuple[str, str | None, str, dict[str, Any]]] = [("crude (M/2)", None, "v_max_crude",
                                                                  {"color": "0.75", "edgecolor": "0.4"})]
    for s in strategies:
        color = STRATEGY_COLORS.get(s, "tab:gray")
        for kind, key in MASS_KINDS:
            series.append((f"{s}: {kind} mass", s, key, {"color": color, "alpha": 1.0 if kind == "true" else 0.55,
                                                          "hatch": HATCH[kind], "edgecolor": "white"}))
    x = np.arange(len(regions))
    width = 0.8 / len(series)
    top = 0.0
    for i, (label, strategy, key, style) in enumerate(series):
        heights = []
        for region in regions:
            r = lookup.get((region, strategy)) if strategy else next((lookup[k] for k in lookup if k[0] == region), None)
            value = None if r is None else r[key]
            heights.append(np.nan if value is None else float(value))
        ax.bar(x + (i - (len(series) - 1) / 2) * width, heights, width, label=label, **style)
        finite = [h for h in heights if np.isfinite(h)]
        top = max([top, *finite])
    for j, region in enumerate(regions):
        r = next((lookup[k] for k in lookup if k[0] == region), None)
        if r is not None and not r["transient_permitted"]:
            ax.text(j, 0.02 * (top or 1.0), NOT_PERMITTED, rotation=90, ha="center", va="bottom", fontsize=8, color="0.3")
    ax.set_xticks(x, regions, rotation=30, ha="right")
    ax.set_ylabel("permissible speed v_max (m/s)")
    cone = next((r["cone_deg"] for r in records), None)
    details = [x for x in (robot, f"cone {cone:g}°" if cone is not None else None) if x]
    ax.set_title("ISO/TS 15066 transient contact: permissible speed per body region"
                 + (f" ({', '.join(details)})" if details else ""))
    ax.set_xlim(-0.6, len(regions) - 0.4)
    ax.grid(axis="y", alpha=0.3)
    ax.set_axisbelow(True)
    ax.legend(fontsize=8, ncols=len(series), loc="upper left")
    ax.set_ylim(0, 1.15 * top if top > 0 else 1.0)
    return ax

"""The robustness study (issue 26) end to end on the planar arm with three walls per case: its
nominal case is the unknown-wall study run for run, every case runs the same walls, the cases'
values reach the runs, and the report holds every axis value, status counts that add up and its
figures."""

from __future__ import annotations

import re
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from nullimpact.commands.cli import main as cli_main
from nullimpact.reports.case_stats import CASE_COLUMN, case_stats
from nullimpact.studies.robustness import NOMINAL, STRATEGIES, robustness_design
from nullimpact.studies.robustness_report import figure_names

WALLS = 3
FLOWS = ("paper", "stable")


def _rows(out: Path) -> list[dict]:
    return pq.read_table(out / "runs.parquet").to_pylist()


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    base = tmp_path_factory.mktemp("robustness")
    out, walls = base / "robustness", base / "unknown-wall"
    assert cli_main(["study", "robustness", "--samples", str(WALLS), "--workers", "1", "--out", str(out),
                     "--no-progress"]) == 0
    assert cli_main(["study", "unknown-wall", "--samples", str(WALLS), "--null-flow", "both", "--workers", "1",
                     "--out", str(walls), "--no-progress"]) == 0
    return out, _rows(out), _rows(walls)


def test_the_nominal_case_is_the_unknown_wall_study_run_for_run(study):
    """σ = 0, μ = 0, no delay, a linear wall: the same walls, scenarios, peaks and statuses."""
    _, rows, walls = study
    nominal = {(r["sample"], r["strategy"], r["null_flow"]): r for r in rows if r[CASE_COLUMN] == NOMINAL}
    reference = {(r["sample"], r["strategy"], r["null_flow"]): r for r in walls if r["strategy"] in STRATEGIES}
    assert set(nominal) == set(reference) and len(nominal) == WALLS * len(STRATEGIES) * len(FLOWS)
    for key, r in reference.items():
        mine = nominal[key]
        assert mine["run_hash"] == r["run_hash"]  # the same sample index and scenario
        for column in ("status", "wall_angle_deg", "wall_distance", "alpha_deg", "peak1", "peak2", "n_episodes"):
            assert mine[column] == r[column], (key, column)


def test_every_case_runs_the_same_walls_and_its_own_values(study):
    _, rows, _ = study
    design = robustness_design(WALLS)
    cases = [c.label for c in design.spec.cases]
    assert len(rows) == WALLS * len(cases) * len(STRATEGIES) * len(FLOWS)
    assert sorted({r[CASE_COLUMN] for r in rows}) == sorted(cases)
    walls: dict[int, tuple[float, float, float]] = {}
    for r in rows:
        wall = (r["wall_angle_deg"], r["wall_distance"], r["alpha_deg"])
        assert walls.setdefault(r["sample"] % WALLS, wall) == wall  # sample c·N + i is wall i at case c
        assert r["sample"] // WALLS == cases.index(r[CASE_COLUMN])
    friction = [r for r in rows if r[CASE_COLUMN] == "μ=1"]
    assert friction and all(r["param:wall.friction"] == 1.0 for r in friction)
    # the sensing delay reaches the switch: velocity+force detects the impact exactly 5 periods later
    late = {(r["sample"] % WALLS, r["null_flow"]): r["first_impact_time"] for r in rows
            if r[CASE_COLUMN] == "sensing delay=5" and r["strategy"] == "velocity+force" and r["status"] == "ok"}
    now = {(r["sample"] % WALLS, r["null_flow"]): r["first_impact_time"] for r in rows
           if r[CASE_COLUMN] == NOMINAL and r["strategy"] == "velocity+force" and r["status"] == "ok"}
    common = set(late) & set(now)
    assert common and all(late[k] - now[k] == pytest.approx(5e-3, abs=1e-9) for k in common)


def test_the_report_holds_every_axis_value_and_counts_every_run(study):
    out, rows, _ = study
    design = robustness_design(WALLS)
    summary = (out / "summary.md").read_text()
    for name in figure_names(design):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
        assert f"![{name}]({name})" in summary
    for flow in FLOWS:
        section = summary.split(f"## Per axis, `{flow}` flow", 1)[1].split("\n## ", 1)[0]
        for axis in design.axes:
            for value, case in zip(axis.values, axis.cases, strict=True):
                shown = f"{value:g}" if isinstance(value, float) else str(value)
                line = next(x for x in section.splitlines() if x.startswith(f"| {axis.title} | {shown} | {case} |"))
                # the statuses cell counts every run of the case: walls × strategies
                counts = [int(n) for n in re.findall(r"[a-z_]+ (\d+)", line.rsplit("|", 2)[1])]
                assert sum(counts) == WALLS * len(STRATEGIES), line
        bullets = [x for x in summary.split("## Where the method stops helping", 1)[1].split("\n## ", 1)[0].splitlines()
                   if x.startswith("- **") and f"`{flow}` flow" in x]
        assert len(bullets) == len(design.axes) + 1  # one per axis and one for the grid
    stats = case_stats(rows, [c.label for c in design.spec.cases], FLOWS)
    for s in stats.values():
        assert s.runs == WALLS * len(STRATEGIES) and sum(s.statuses.values()) == s.runs
        assert set(s.statuses) >= {"ok", "diverged", "singular", "joint_limit", "velocity_limit"}


def test_a_sweep_file_with_cases_reports_each_case(tmp_path, capsys):
    """The recipe for other robustness questions: `[sweep.cases]` in a sweep file, one row per case."""
    sweep = tmp_path / "sweep.toml"
    sweep.write_text('name = "cases"\n[base.timing]\nduration = 0.9\n[sweep]\nsamples = 3\nseed = 7\n'
                     'strategies = ["none", "velocity", "velocity+force"]\n[sweep.parameters]\n'
                     '"wall.angle_deg" = {min = -70.0, max = -20.0}\n"wall.distance" = {min = 0.10, max = 0.16}\n'
                     '[sweep.cases]\nfrictionless = {}\n"mu=0.5" = {"wall.friction" = 0.5}\n'
                     '"jte" = {"sensor.preset" = "joint-torque-estimate", "sensor.delay" = 2}\n', encoding="utf-8")
    out = tmp_path / "out"
    assert cli_main(["sweep", "--config", str(sweep), "--workers", "1", "--out", str(out), "--no-progress"]) == 0
    rows = _rows(out)
    assert len(rows) == 3 * 3 * 3 and {r[CASE_COLUMN] for r in rows} == {"frictionless", "mu=0.5", "jte"}
    assert {r["param:sensor.delay"] for r in rows if r[CASE_COLUMN] == "jte"} == {2}
    summary = (out / "summary.md").read_text()
    assert "## Per case" in summary
    for case in ("frictionless", "mu=0.5", "jte"):
        line = next(x for x in summary.split("## Per case", 1)[1].splitlines() if x.startswith(f"| {case} | "))
        assert sum(int(n) for n in re.findall(r"[a-z_]+ (\d+)", line.rsplit("|", 2)[1])) == 9, line
    assert "## Per case" in capsys.readouterr().out

"""The paper's section-5 claims hold on the reproduction, and `reproduce` writes its files.

Each claim is a physical statement of the paper (or of formulation.md), with the thresholds
of the issue: 1 mm tracking, 0.4 ± 0.04 m/s, strict ordering, ±20% against eq. 10 and
against the spring–mass peak v_n √(K_s m_eff), which are closed-form predictions made
independently of the simulation.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from nullimpact.description.scenario import PAPER_ALPHAS_DEG, PAPER_SCENARIO, STRATEGIES
from nullimpact.studies.paper import FIGURES, check_claims, reproduce, run_grid, tracking_error_before_impact


@pytest.fixture(scope="module")
def grid():
    return run_grid(PAPER_SCENARIO)


def test_every_claim_passes(grid):
    claims = check_claims(grid)
    assert len(claims) == 7
    failing = [f"{c.text} ({c.evidence})" for c in claims if not c.passed]
    assert not failing, failing


def test_claims_can_fail(grid):
    """Swap the paper's method and the baseline: the comparison claims must then fail."""
    swapped = dict(grid)
    for a in PAPER_ALPHAS_DEG:
        swapped[(a, "velocity+force")], swapped[(a, "none")] = grid[(a, "none")], grid[(a, "velocity+force")]
    verdict = {c.text: c.passed for c in check_claims(swapped)}
    assert not verdict["The paper's method lowers the first-impact peak below the `none` baseline at every α."]


def test_pre_impact_state_and_eq10(grid):
    for (alpha, _strategy), res in grid.items():
        first = res.episodes[0]
        assert abs(first.pre_impact_speed - 0.4) < 0.04
        assert tracking_error_before_impact(res) < 1e-3
        # the normal speed is the commanded speed times cos α (the path is straight)
        assert first.pre_impact_normal_speed == pytest.approx(0.4 * np.cos(np.radians(alpha)), rel=0.02)


def test_reproduce_writes_everything(tmp_path):
    lines: list[str] = []
    reproduce(tmp_path, force=False, echo=lines.append)
    names = {p.name for p in tmp_path.iterdir()}
    assert {"summary.json", "table.md", "report.md", *FIGURES} <= names
    summaries = json.loads((tmp_path / "summary.json").read_text())
    assert len(summaries) == len(PAPER_ALPHAS_DEG) * len(STRATEGIES)
    for s in summaries:
        for key in ("alpha_deg", "strategy", "q0", "duration_s", "pre_impact_speed", "episodes", "max_force",
                    "final_force", "wall_time_s"):
            assert key in s
        for e in s["episodes"]:
            assert {"t_onset", "peak_force", "impulse", "duration", "predicted_impulse",
                    "index_normal_at_onset", "index_velocity_at_onset"} <= set(e)
    report = (tmp_path / "report.md").read_text()
    assert report.count("**PASS**") == 7 and "FAIL" not in report
    for fig in FIGURES:
        assert f"]({fig})" in report
        assert (tmp_path / fig).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "velocity+force" in lines[0]


def test_reproduce_without_any_impact(tmp_path):
    """A legitimate outcome, not a crash: a run too short to reach the wall gives no episode,
    and the study still writes every file and says how many runs had no impact."""
    from nullimpact.description.scenario import with_values

    short = with_values(PAPER_SCENARIO, {"timing.duration": 0.05}, "test")
    lines: list[str] = []
    _, claims = reproduce(tmp_path, short, echo=lines.append)
    names = {p.name for p in tmp_path.iterdir()}
    assert {"summary.json", "table.md", "report.md", *FIGURES} <= names
    assert len(json.loads((tmp_path / "summary.json").read_text())) == len(PAPER_ALPHAS_DEG) * len(STRATEGIES)
    report = (tmp_path / "report.md").read_text(encoding="utf-8")
    assert "## Runs without impact" in report and "16 of 16 runs recorded no impact" in report
    assert any("16 of 16 runs recorded no impact" in line for line in lines)
    speed = next(c for c in claims if c.text.startswith("Pre-impact speed"))
    assert not speed.passed and "without impact" in speed.evidence


def test_compare_plants_without_any_impact(tmp_path):
    """compare-plants on the same outcome: every file written, the runs without impact counted."""
    pytest.importorskip("mujoco")
    from nullimpact.description.scenario import with_values
    from nullimpact.studies.plant_comparison import COMPARE_FILES, compare_plants

    short = with_values(PAPER_SCENARIO, {"timing.duration": 0.05}, "test")
    compare_plants(tmp_path, short, wall_models=("mujoco",), echo=lambda _line: None,
                   alphas=(0.0, 45.0), strategies=("none", "velocity+force"))
    assert COMPARE_FILES <= {p.name for p in tmp_path.iterdir()}
    text = (tmp_path / "compare.md").read_text(encoding="utf-8")
    assert "4 of 4 runs without impact" in text and "no run made contact" in text
    assert json.loads((tmp_path / "compare.json").read_text())["mujoco"]["runs"]

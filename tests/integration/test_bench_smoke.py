"""`make bench` cannot rot: one tiny round of every benchmark path (timings are not asserted)."""

from __future__ import annotations

import numpy as np
import pytest

from nullimpact.bench.planar import TARGETS, format_bench, period_exponent, run_bench

pytestmark = pytest.mark.slow

KEYS = ("project_ms", "c_floor_ms", "numpy_ms", "casadi_call_ms", "ratio_c_floor", "speedup_numpy",
        "speedup_casadi_call", "codegen_clean_s", "codegen_noop_s")


def test_bench_runs_and_its_implementations_agree():
    lines: list[str] = []
    rec = run_bench(rounds=1, duration=0.05, numpy_duration=0.02, echo=lines.append, robots=(3, 4),
                    export_robots=("DDArm-II",), spatial=())
    for key in KEYS:
        assert key in rec and rec[key] > 0
    # the n = 3 row has a flow-cost and a sensing-cost target
    assert set(rec["targets"]) == set(TARGETS) | {"stable_ratio_n3", "sensing_overhead_n3"}
    assert all(row["stable_ratio"] > 0 and row["period_stable_us"] > 0 for row in rec["scaling"])
    assert rec["machine"]["cores"] >= 1 and rec["machine"]["cpu"]
    # the four implementations compute the same trajectory (independent NumPy to round-off)
    assert rec["agreement"]["c_floor_max_abs_diff"] == 0.0, "same generated code, same inputs: bit-identical"
    assert rec["agreement"]["casadi_call_max_abs_diff"] < 1e-9
    assert rec["agreement"]["numpy_max_rel_diff"] < 1e-9
    assert "project" in lines[0] and format_bench(rec) == lines[0]
    # one scaling row per requested size, each a fresh build of a tapered arm that ran
    assert [row["n"] for row in rec["scaling"]] == [3, 4]
    for row in rec["scaling"]:
        assert row["codegen_clean_s"] > 0 and row["period_us"] > 0 and row["run_ms"] > 0
        assert row["status"] == "ok"
    assert np.isfinite(rec["period_exponent"])


def test_period_exponent_is_the_log_log_slope():
    rows = [{"n": n, "period_us": 0.5 * n**1.7} for n in (3, 5, 8, 12)]
    exponent = period_exponent(rows)
    assert exponent is not None and abs(exponent - 1.7) < 1e-12
    assert period_exponent(rows[:1]) is None, "one size fits no slope"


def test_spatial_bench_row_runs(panda_model):
    """The spatial row's paths (project, MuJoCo, Pinocchio, control call) on the session's Panda build."""
    from nullimpact.bench.spatial import SPATIAL_TARGETS, format_spatial, spatial_row

    row = spatial_row("panda", rounds=1, duration=0.02, codegen=None, model=panda_model)
    assert row["robot"] == "panda" and row["run_ms"] > 0 and row["control_us"] > 0
    assert row["mujoco_ms"] > 0 and row["pinocchio_ms"] > 0
    assert set(row["targets"]) == set(SPATIAL_TARGETS) - {"codegen_clean_s", "codegen_noop_s"}
    assert "panda" in format_spatial([row])

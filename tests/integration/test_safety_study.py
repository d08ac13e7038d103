"""`nullimpact study safety`: the unknown walls as ISO/TS 15066 body regions (docs/safety.md).

One small study (3 walls, two regions: the hand, light and stiff, and the abdomen, soft, whose
long compression lets the controller push) run to its report once per module; the tests read
its rows and check them against facts counted directly, the sweep's plan and the runs' own logs.
"""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from nullimpact.commands.cli import main
from nullimpact.description.body_model import load_body_model
from nullimpact.description.scenario import Scenario, scenario_from_dict
from nullimpact.experiment.run import run_scenario
from nullimpact.reports.case_stats import CASE_COLUMN
from nullimpact.reports.safety_stats import Ratio, paired_ratio, quasi_static_ok, transient_share
from nullimpact.studies.safety_report import REPORT, exceptions, is_exception, region_stats, safety_study_and_report
from nullimpact.studies.safety_speeds import STRATEGY_ORDER, clamped_scenario
from nullimpact.studies.safety_study import CLAMPED, LIMITED, TRANSIENT, SafetyDesign, safety_design, transient_regions
from nullimpact.sweeps.runner import plan_runs, run_key
from nullimpact.sweeps.spec import apply_parameters
from nullimpact.vocab import Strategy

SAMPLES = 3
REGIONS = ("hands and fingers", "abdomen")
WALL = ("param:wall.angle_deg", "param:wall.distance", "param:trajectory.alpha_deg")


@pytest.fixture(scope="module")
def study(tmp_path_factory, model) -> tuple[SafetyDesign, list[dict], Path]:
    body = load_body_model()
    design = safety_design(SAMPLES, None, None, body, transient_regions(body, REGIONS))
    out = tmp_path_factory.mktemp("safety") / "study"
    safety_study_and_report(design, out, workers=1, progress=False)
    rows = pq.read_table(out / "runs.parquet").to_pylist()
    return design, rows, out


def _case(rows: list[dict], label: str, strategy: str | None = None) -> list[dict]:
    return [r for r in rows if r[CASE_COLUMN] == label and (strategy is None or r["strategy"] == strategy)]


def test_every_strategy_and_case_runs_the_same_walls(study):
    design, rows, _ = study
    assert len(rows) == SAMPLES * len(design.spec.cases) * len(STRATEGY_ORDER)
    walls: dict[int, set] = defaultdict(set)
    for r in rows:  # sample c·N + i is wall i at case c
        walls[r["sample"] % SAMPLES].add(tuple(r[k] for k in WALL))
    assert all(len(w) == 1 for w in walls.values()), walls
    assert len({next(iter(w)) for w in walls.values()}) == SAMPLES  # three different walls
    for case in design.spec.cases:
        per = {s: sorted(r["sample"] for r in _case(rows, case.label, s)) for s in STRATEGY_ORDER}
        assert all(v == per[Strategy.NONE] and len(v) == SAMPLES for v in per.values()), per


def test_the_clamped_case_is_the_safety_commands_clamped_scenario(study):
    design, _, _ = study
    base = design.spec.base
    body = load_body_model()
    for name in REGIONS:
        region = body.region(name)
        case = next(c for c in design.spec.cases if c.label == design.case(CLAMPED, name))
        assert apply_parameters(base.to_dict(), dict(case.values)).digest() == clamped_scenario(base, region).digest()


def test_a_limited_run_never_paces_faster_than_the_cruise_speed(study):
    design, rows, _ = study
    limited = [r for name in REGIONS for r in _case(rows, design.case(LIMITED, name))]
    assert limited and all(r["path_speed_max"] is not None for r in limited)
    assert max(r["path_speed_max"] for r in limited) <= design.cruise_speed
    # the limit binds: every run was below the cruise speed when it touched
    assert all(r["path_speed_at_contact"] < 0.999 * design.cruise_speed for r in limited)
    # and the table's speed is the controller's memory: one run read directly
    plan = {run_key(p): p for p in plan_runs(design.spec)}
    row = limited[0]
    res = run_scenario(scenario_from_dict(plan[run_key(row)]["scenario"]))
    speed = res.raw.z[:, res.model.memory_layout.offsets()["path"][0] + 1]
    assert float(speed.max()) == row["path_speed_max"]
    # the runs at the nominal speed are not paced
    nominal = _case(rows, design.case(TRANSIENT, REGIONS[0]))
    assert all(r["path_speed_max"] is None for r in nominal)


def test_shares_match_a_direct_count(study):
    design, rows, _ = study
    body = load_body_model()
    stats = {s.region.name: s for s in region_stats(design, rows)}
    for name in REGIONS:
        region = body.region(name)
        limit = region.transient_force
        assert limit is not None
        for strategy in STRATEGY_ORDER:
            mine = _case(rows, design.case(TRANSIENT, name), strategy)
            touched = [r for r in mine if r["peak1"] is not None]
            share = stats[name].transient[strategy]
            assert (share.hits, share.n) == (sum(r["peak1"] <= limit for r in touched), len(touched))
            clamped = _case(rows, design.case(CLAMPED, name), strategy)
            qs = stats[name].quasi_static[strategy]
            direct = sum(r["status"] == "ok" and r["final_force"] <= region.force for r in clamped)
            assert (qs.hits, qs.n) == (direct, SAMPLES)
            lim = _case(rows, design.case(LIMITED, name), strategy)
            cell = stats[name].limited[strategy]
            assert cell.under_margin.hits == sum(r["peak1"] <= 0.9 * limit for r in lim if r["peak1"] is not None)
            np.testing.assert_allclose(np.sort(cell.fractions), np.sort([r["peak1"] / limit for r in lim]))
    assert transient_share([], body.region("chest")).value is None


def test_paired_gains_are_the_mean_ratio_with_an_interval_around_it(study):
    design, rows, _ = study
    rng = np.random.default_rng(0)
    for name in REGIONS:
        label = design.case(LIMITED, name)
        base = _case(rows, label, Strategy.NONE)
        mine = _case(rows, label, Strategy.VELOCITY_FORCE)
        gain = paired_ratio(mine, base, "mean_approach_speed", rng)
        by = {r["sample"]: r["mean_approach_speed"] for r in base}
        direct = np.mean([r["mean_approach_speed"] / by[r["sample"]] for r in mine])
        assert gain.n == SAMPLES and gain.mean is not None and gain.mean == pytest.approx(direct, rel=1e-12)
        assert gain.ci is not None and gain.ci[0] <= gain.mean <= gain.ci[1]


def test_bca_interval_contains_the_paired_mean_on_spread_data():
    rng = np.random.default_rng(5)
    x = rng.uniform(1.0, 2.0, 40)
    rows = [{"sample": i, "v": float(v)} for i, v in enumerate(x)]
    base = [{"sample": i, "v": 1.0} for i in range(40)]
    r = paired_ratio(rows, base, "v", rng)
    assert r.ci is not None and r.ci[0] < r.mean < r.ci[1]  # type: ignore[operator]
    assert r.mean == pytest.approx(x.mean())
    assert paired_ratio(rows[:2], base, "v", rng) == Ratio(2)  # too few pairs: no interval


def test_every_exception_is_listed_with_a_reason(study):
    design, rows, out = study
    body = load_body_model()
    found = exceptions(design, rows)
    limits = {name: body.region(name).transient_force or math.inf for name in REGIONS}
    expected = sorted((r["strategy"], r["sample"]) for name in REGIONS for r in _case(rows, design.case(LIMITED, name))
                      if max(r["peak1"], r["max_force"]) > 0.9 * limits[name])
    assert sorted((e.strategy, e.sample) for e in found) == expected
    assert all(e.reasons for e in found)
    assert is_exception({"peak1": 200.0, "max_force": 200.0}, body.region("abdomen"), 0.1)  # 200 > 0.9 x 220
    assert not is_exception({"peak1": 190.0, "max_force": 190.0}, body.region("abdomen"), 0.1)
    text = (out / REPORT).read_text(encoding="utf-8")
    assert f"## Exceptions: limited runs over (1 − margin) × limit ({len(found)})" in text


def test_the_report_and_its_figures_are_written_and_a_resume_runs_nothing(study, capsys):
    design, rows, out = study
    for name in (REPORT, "safety-peaks.png", "safety-gains.png", "safety-model.png", "runs.parquet"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    text = (out / REPORT).read_text(encoding="utf-8")
    assert "hands and fingers" in text and "approach a hand" in text
    printed = safety_study_and_report(design, out, workers=1, progress=False, resume=True)
    assert f"{len(rows)} already done" in capsys.readouterr().out
    assert "wrote runs.parquet" in printed


def test_quasi_static_check_is_the_safety_commands():
    chest = load_body_model().region("chest")
    assert quasi_static_ok("ok", 139.9, chest) and not quasi_static_ok("ok", 140.1, chest)
    assert not quasi_static_ok("singular", 10.0, chest) and not quasi_static_ok("ok", None, chest)


@pytest.mark.parametrize(("argv", "says"), [
    (["--samples", "0"], "--samples"),
    (["--robot", "no-such-robot"], "no-such-robot"),
    (["--region", "hands and fingers", "face"], "transient contact is not permitted there"),
    (["--region", "elbow"], "no such region"),
    (["--cruise-speed", "-1"], "--cruise-speed"),
])
def test_bad_input_is_refused_in_one_line(argv, says, capsys, tmp_path):
    code = main(["study", "safety", "--out", str(tmp_path / "out"), *argv])
    err = capsys.readouterr().err
    assert code == 2
    assert says in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert not (tmp_path / "out").exists()


def test_the_safety_options_belong_to_the_safety_study(capsys, tmp_path):
    assert main(["study", "unknown-wall", "--region", "chest", "--out", str(tmp_path / "o")]) == 2
    assert "only `study safety` takes it" in capsys.readouterr().err


def test_regions_default_to_those_where_transient_contact_is_permitted():
    body = load_body_model()
    names = [r.name for r in transient_regions(body, None)]
    assert len(names) == 10 and "face" not in names and "skull and forehead" not in names
    assert math.isfinite(Scenario().trajectory.speed)

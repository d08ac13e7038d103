"""What a study leaves behind (issue 15): typed runs.parquet with metadata, csv on request,
qmc samplers, BCa intervals that cover, load_study, and outputs that match the shipped
JSON Schemas."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path
from typing import cast

import jsonschema
import numpy as np
import pyarrow.parquet as pq
import pytest

from nullimpact import load_study
from nullimpact.commands.cli import main as cli_main
from nullimpact.reports.outputs import OWNER_MARKER
from nullimpact.reports.schema import METADATA_KEY, SCHEMA_VERSION, json_schema
from nullimpact.reports.study_loader import StudyLoadError
from nullimpact.reports.sweep_summary import median_ci, paired_reduction_ci, strategy_stats
from nullimpact.sweeps.runner import COLUMNS, run_sweep
from nullimpact.sweeps.spec import load_sweep, sample_parameters, sweep_from_dict

ROOT = Path(__file__).resolve().parents[2]
STRATEGIES = ("none", "normal", "velocity", "velocity+force")


def _study(out: Path, seed: int, fmt: str = "parquet") -> Path:
    code = cli_main(["study", "unknown-wall", "--samples", "6", "--seed", str(seed), "--workers", "1",
                     "--out", str(out), "--no-progress", "--format", fmt])
    assert code == 0
    return out


@pytest.fixture(scope="module")
def studies(tmp_path_factory):
    base = tmp_path_factory.mktemp("studies")
    return {"a": _study(base / "a", 4), "b": _study(base / "b", 5), "a_csv": _study(base / "a_csv", 4, "csv")}


def test_runs_parquet_is_typed_and_carries_its_metadata(studies):
    table = pq.read_table(studies["a"] / "runs.parquet")
    types = {f.name: str(f.type) for f in table.schema}
    assert types["sample"] == "int64" and types["n_episodes"] == "int64" and types["schema_version"] == "int64"
    assert types["strategy"] == types["status"] == types["message"] == "string"
    assert types["peak1"] == types["alpha_deg"] == types["param:wall.distance"] == "double"
    meta = json.loads(table.schema.metadata[METADATA_KEY])
    assert meta["schema_version"] == SCHEMA_VERSION and meta["seed"] == 4 and meta["sampling"] == "uniform"
    assert meta["sweep"]["samples"] == 6 and meta["code_version"]
    # the build key names the library that ran: generated/ni_<hash[:16]>/manifest.json holds that hash
    (key,) = meta["build_keys"]
    manifest = json.loads((ROOT / "generated" / f"ni_{key[:16]}" / "manifest.json").read_text())
    assert manifest["hash"] == key
    assert not (studies["a"] / "runs.csv").exists()
    assert "Samples: independent uniform draws, seed 4." in (studies["a"] / "summary.md").read_text()


def test_csv_format_loads_to_the_same_frame(studies):
    import pandas as pd

    a, a_csv = load_study(studies["a"]), load_study(studies["a_csv"])
    assert (studies["a_csv"] / "runs.csv").exists() and not (studies["a_csv"] / "runs.parquet").exists()
    pd.testing.assert_frame_equal(a.runs[sorted(a.runs.columns)], a_csv.runs[sorted(a_csv.runs.columns)])
    assert a_csv.metadata["seed"] == 4


def test_two_studies_concatenate(studies):
    import pandas as pd

    a, b = load_study(studies["a"]), load_study(studies["b"])
    both = pd.concat([a.runs, b.runs], keys=["a", "b"], names=["study"])
    assert len(both) == 2 * 6 * 4 and dict(both.dtypes) == dict(a.runs.dtypes) == dict(b.runs.dtypes)
    assert both.groupby("study")["sample"].nunique().to_dict() == {"a": 6, "b": 6}
    assert a.metadata["seed"] != b.metadata["seed"]
    assert not a.runs["wall_distance"].equals(b.runs["wall_distance"]), "two seeds, two sets of walls"


def test_the_readme_snippet_reproduces_the_main_table(studies, capsys):
    readme = (ROOT / "README.md").read_text()
    match = re.search(r"<!-- snippet: main table -->\n```python\n(.*?)```", readme, re.S)
    assert match is not None
    code = match[1]
    assert len(code.strip().splitlines()) == 5
    scope: dict = {}
    exec(code.replace('"results/study"', repr(str(studies["a"]))), scope)  # noqa: S102 - our own README
    assert "reduction" in capsys.readouterr().out
    ok, red = scope["ok"], scope["red"]
    rows = pq.read_table(studies["a"] / "runs.parquet").to_pylist()
    for s in strategy_stats(rows, STRATEGIES, seed=4):  # numpy on the rows against pandas on the frame
        assert ok[s.strategy].median() == pytest.approx(s.median_peak, rel=1e-12)
        assert ok[s.strategy].quantile(0.9) == pytest.approx(s.p90_peak, rel=1e-12)
        assert int(ok[s.strategy].count()) == s.with_impact
        if s.mean_reduction is not None:
            assert red[s.strategy].mean() == pytest.approx(s.mean_reduction, rel=1e-12)
            assert red[s.strategy].gt(0).where(red[s.strategy].notna()).mean() == pytest.approx(s.share_beats_none)


def test_summary_gives_the_gap_with_its_order_statistic_interval(studies):
    rows = pq.read_table(studies["a"] / "runs.parquet").to_pylist()
    peaks = {(r["sample"], r["strategy"]): r["peak1"] for r in rows if r["status"] == "ok" and r["peak1"] is not None}
    gap = sorted(peaks[k, "velocity+force"] / peaks[k, "normal"] - 1
                 for k in {s for s, _ in peaks} if (k, "velocity+force") in peaks and (k, "normal") in peaks)
    assert len(gap) == 6  # n = 6: the 95% interval is (min, max), coverage 1 − 2/2⁶
    row = next(line for line in (studies["a"] / "summary.md").read_text().splitlines()
               if line.startswith("| velocity+force |"))
    assert row.endswith(f"{100 * np.median(gap):+.1f}% [{100 * gap[0]:+.1f}, {100 * gap[-1]:+.1f}] |"), row


def test_without_pandas_the_loader_says_how_to_install(studies, monkeypatch):
    monkeypatch.setitem(sys.modules, "pandas", None)
    with pytest.raises(StudyLoadError, match=r"pip install 'nullimpact\[data\]'"):
        load_study(studies["a"])


def test_a_table_of_another_schema_version_is_refused(studies, tmp_path):
    table = pq.read_table(studies["a"] / "runs.parquet")
    meta = json.loads(table.schema.metadata[METADATA_KEY])
    newer = table.replace_schema_metadata({METADATA_KEY: json.dumps({**meta, "schema_version": 99}).encode()})
    pq.write_table(newer, tmp_path / "runs.parquet")
    with pytest.raises(StudyLoadError, match=rf"schema_version 99; this nullimpact reads version {SCHEMA_VERSION}"):
        load_study(tmp_path)
    with pytest.raises(StudyLoadError, match=r"holds no runs\.parquet or runs\.csv"):
        load_study(tmp_path / "nothing")


def test_import_runtime_imports_neither_pandas_nor_casadi():
    out = subprocess.run([sys.executable, "-c", "import sys, runtime; print('pandas' in sys.modules, 'casadi' in sys.modules)"],
                         capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.split() == ["False", "False"]


# ---- schemas against real outputs ----------------------------------------------


def test_sweep_rows_match_the_shipped_schema(studies):
    schema = json_schema("sweep_row")
    jsonschema.Draft202012Validator.check_schema(schema)
    rows = pq.read_table(studies["a"] / "runs.parquet").to_pylist()
    for row in rows:
        jsonschema.validate(row, schema)
    csv_rows = load_study(studies["a_csv"]).runs.to_dict("records")
    for row in csv_rows:
        jsonschema.validate({k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in row.items()}, schema)
    assert set(schema["properties"]) == set(COLUMNS) | {"schema_version"}, "the schema documents every column"
    bad = {**rows[0], "sample": "3"}
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, schema)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({**rows[0], "peak_1": 1.0}, schema)  # an undocumented column


def test_run_summary_matches_the_shipped_schema(tmp_path):
    schema = json_schema("summary")
    jsonschema.Draft202012Validator.check_schema(schema)
    assert cli_main(["run", "--q0", "paper", "--alpha", "30", "--out", str(tmp_path), "--no-plot"]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    jsonschema.validate(summary, schema)
    assert summary["schema_version"] == SCHEMA_VERSION and summary["episodes"], "a run that hit the wall"
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({**summary, "status": "fine"}, schema)


# ---- samplers ------------------------------------------------------------------


def _unit(sampling: str, n: int, seed: int) -> np.ndarray:
    spec = sweep_from_dict({"sweep": {"sampling": sampling, "samples": n, "seed": seed, "parameters": {
        "gains.kappa": {"min": 0.0 + 1e-9, "max": 1.0}, "gains.kn": {"min": 1.0, "max": 2.0},
        "wall.stiffness": {"min": 1e5, "max": 2e5}}}})
    p = sample_parameters(spec)
    return np.array([[x["gains.kappa"], x["gains.kn"] - 1.0, x["wall.stiffness"] / 1e5 - 1.0] for x in p])


def test_sobol_is_balanced_at_powers_of_two_and_more_even_than_uniform():
    from scipy.stats import qmc

    u = _unit("sobol", 64, 3)
    for d in range(3):  # a (0, m, s)-net: each 1/64 interval of every coordinate holds one point
        assert sorted(np.floor(u[:, d] * 64).astype(int)) == list(range(64))
    rand = np.median([qmc.discrepancy(_unit("uniform", 64, s)) for s in range(5)])
    assert qmc.discrepancy(u) < 0.5 * rand, "a space-filling sequence: well under half the random discrepancy"
    assert np.array_equal(u, _unit("sobol", 64, 3)) and not np.array_equal(u, _unit("sobol", 64, 4))


def test_lhs_by_qmc_is_stratified_and_seeded():
    u = _unit("lhs", 40, 8)
    for d in range(3):
        assert sorted(np.floor(u[:, d] * 40).astype(int)) == list(range(40))
    assert np.array_equal(u, _unit("lhs", 40, 8))


def test_sobol_sweep_file_and_its_text_reach_the_metadata(tmp_path):
    text = ('name = "sobol-check"\n[base]\nq0 = "paper"\n[base.timing]\nduration = 0.6\n[sweep]\nsampling = "sobol"\n'
            'samples = 4\nseed = 9\nstrategies = ["none"]\n[sweep.parameters]\n"trajectory.alpha_deg" = {min = -30.0, max = 30.0}\n')
    (tmp_path / "s.toml").write_text(text)
    run_sweep(load_sweep(tmp_path / "s.toml"), tmp_path / "out", workers=1, progress=False, echo=lambda *_: None)
    meta = load_study(tmp_path / "out").metadata
    assert meta["sweep_file"] == {"path": str(tmp_path / "s.toml"), "text": text} and meta["sampling"] == "sobol"


# ---- intervals -----------------------------------------------------------------


def test_bca_interval_covers_the_known_mean_95_percent_of_the_time():
    """1,000 synthetic studies of n = 100 paired walls with a known mean reduction.

    The reduction r ~ Beta(2, 5) (mean 2/7, right-skewed like peak ratios) on walls whose
    `none` peak varies threefold; the interval must cover 2/7 in 95% ± 2% of them. The
    binomial standard error of a 1,000-study coverage is 0.7%, so ±2% is about 3 of them
    (measured over 5,000 studies: 94.4%). 999 resamples per study, all 1,000 studies in one
    vectorised call (leading axis): the coverage is a property of the method, and 999 BCa
    resamples move the endpoints by well under the interval width.
    """
    rng = np.random.default_rng(2026)
    r = rng.beta(2.0, 5.0, size=(1000, 100))
    base = rng.uniform(150.0, 550.0, size=(1000, 100))
    lo, hi = paired_reduction_ci(base * (1 - r), base, rng, n_resamples=999)
    coverage = np.mean((lo <= 2 / 7) & (2 / 7 <= hi))
    assert 0.93 <= coverage <= 0.97, coverage


def test_median_interval_uses_the_textbook_order_statistics():
    # Conover's table (and 50 ± 1.96·√100/2): n = 100 gives X_(40), X_(61), coverage 0.9648.
    x = np.arange(1.0, 101.0)[::-1].copy()  # order of the input must not matter
    assert median_ci(x) == (40.0, 61.0)
    assert median_ci(np.arange(1.0, 6.0)) is None  # n = 5: even (X_(1), X_(5)) covers only 93.75%
    assert median_ci(np.arange(1.0, 7.0)) == (1.0, 6.0)  # n = 6: 1 − 2/64 = 96.9%


def test_median_interval_covers_the_known_median_of_a_skewed_distribution():
    """2,000 synthetic studies of n = 100 gaps, lognormal (skewed like peak ratios) with a known
    median; the exact coverage of (X_(40), X_(61)) for any continuous distribution is
    1 − 2·P(Bin(100, ½) ≤ 39) = 0.9648, and 2,000 studies estimate it with a standard error of 0.4%:
    the simulated coverage must be within 1.2% (3 SE) of it."""
    from scipy.stats import binom

    rng = np.random.default_rng(11)
    gaps = np.exp(rng.normal(-3.0, 0.8, size=(2000, 100))) - 0.02
    truth = np.exp(-3.0) - 0.02
    hits = [lo <= truth <= hi for lo, hi in cast("list[tuple[float, float]]", list(map(median_ci, gaps)))]  # n = 100: never None
    exact = 1 - 2 * binom.cdf(39, 100, 0.5)
    assert abs(np.mean(hits) - exact) <= 0.012, (np.mean(hits), exact)


def test_paired_interval_of_an_exact_ratio_is_a_point():
    base = np.array([100.0, 300.0, 500.0, 250.0])
    assert paired_reduction_ci(0.8 * base, base, np.random.default_rng(0)) == pytest.approx((0.2, 0.2))


def test_table_and_report_are_replaced_as_one_set(studies, tmp_path):
    import shutil

    out = tmp_path / "again"
    shutil.copytree(studies["a"], out)
    (out / "summary.md").write_text("stale report")
    code = cli_main(["study", "unknown-wall", "--samples", "6", "--seed", "4", "--workers", "1", "--out", str(out),
                     "--no-progress", "--format", "csv", "--resume"])
    assert code == 0
    names = {p.name for p in out.iterdir() if p.name not in (".sweep.lock", OWNER_MARKER)}  # the lock stays, as filelock's do
    assert names == {"chunks", "sweep.json", "runs.csv", "runs.meta.json", "summary.md", "peaks.png", "misalignment.png"}
    assert "0 were already done" not in (out / "summary.md").read_text() and "stale" not in (out / "summary.md").read_text()


def test_summary_counts_the_diverged_runs_by_their_diagnosed_cause():
    from nullimpact.experiment.diagnosis import NEAR_SINGULAR, SAMPLED_LOOP_UNSTABLE, STIFF_NULL_FLOW
    from nullimpact.reports.sweep_summary import summary_markdown

    causes = [STIFF_NULL_FLOW, STIFF_NULL_FLOW, NEAR_SINGULAR, SAMPLED_LOOP_UNSTABLE, "no known cause"]
    rows: list[dict] = [{"sample": i, "strategy": "velocity", "status": "diverged", "peak1": None,
             "message": f"diverged at substep 9 (t = 0.1 s): qd[1] = 2e3; cause: {c}: details"} for i, c in enumerate(causes)]
    rows.append({"sample": 9, "strategy": "velocity", "status": "ok", "peak1": 200.0, "message": ""})
    text = summary_markdown("s", rows, strategy_stats(rows, ("velocity",)), {}, [])
    assert "Of the 5 `diverged` runs, 2 (40%) were diagnosed as" in text
    assert f"1 was *{NEAR_SINGULAR}*" in text and f"1 ran with gains whose *{SAMPLED_LOOP_UNSTABLE}*" in text

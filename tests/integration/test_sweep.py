"""Sweeps: sampling, determinism across workers and backends (a real Dask cluster),
resume without loss or repetition, and failures recorded instead of raised."""

from __future__ import annotations

import shutil
import sys

import numpy as np
import pytest

from nullimpact.errors import ConfigError, NullimpactError
from nullimpact.sweeps.runner import run_sweep
from nullimpact.sweeps.spec import load_sweep, sample_parameters, sweep_from_dict


def small_spec(samples: int = 6, chunk: int = 2, extra: dict | None = None):
    params = {
        "wall.angle_deg": {"min": -70.0, "max": -20.0},
        "wall.distance": {"min": 0.10, "max": 0.16},
        "trajectory.alpha_deg": {"min": -30.0, "max": 30.0},
        **(extra or {}),
    }
    return sweep_from_dict({
        "name": "small",
        "base": {"timing": {"duration": 0.9}},
        "sweep": {"sampling": "uniform", "samples": samples, "seed": 7, "chunk": chunk, "parameters": params},
    }, source="small.toml")


def _rows(info):
    return [{k: v for k, v in r.items()} for r in info["rows"]]


@pytest.fixture(scope="module")
def local_rows(tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    return out, run_sweep(small_spec(), out, workers=2, progress=False, echo=lambda *_: None)


def test_rows_are_paired_sorted_and_complete(local_rows):
    _, info = local_rows
    rows = info["rows"]
    assert len(rows) == 6 * 4 and info["runs"] == 24
    assert [r["strategy"] for r in rows[:4]] == ["none", "normal", "velocity", "velocity+force"]
    assert len({r["run_hash"] for r in rows}) == 24
    # paired: the four runs of a sample share the wall and the direction
    for s in range(6):
        group = [r for r in rows if r["sample"] == s]
        assert len({(r["wall_angle_deg"], r["wall_distance"], r["alpha_deg"]) for r in group}) == 1
    hit = [r for r in rows if r["status"] == "ok"]
    assert hit and all(r["peak1"] > 0 for r in hit)


def test_same_seed_same_rows_for_one_and_two_workers(local_rows, tmp_path):
    _, info2 = local_rows
    info1 = run_sweep(small_spec(), tmp_path / "one", workers=1, progress=False, echo=lambda *_: None)
    assert _rows(info1) == _rows(info2)


def test_dask_cluster_gives_the_local_rows(local_rows, tmp_path):
    distributed = pytest.importorskip("distributed")
    _, info = local_rows
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  host="127.0.0.1") as cluster:
        dask_info = run_sweep(small_spec(), tmp_path / "dask", scheduler=cluster.scheduler_address,
                              progress=False, echo=lambda *_: None)
    assert _rows(dask_info) == _rows(info)


def test_resume_runs_only_what_is_missing(local_rows, tmp_path):
    src, info = local_rows
    out = tmp_path / "resumed"
    (out / "chunks").mkdir(parents=True)
    kept = sorted((src / "chunks").glob("chunk-*.csv"))[:2]  # as if interrupted after two chunks
    for path in kept:
        shutil.copy(path, out / "chunks" / path.name)
    shutil.copy(src / "sweep.json", out / "sweep.json")
    with pytest.raises(NullimpactError, match="--resume"):
        run_sweep(small_spec(), out, workers=1, progress=False, echo=lambda *_: None)
    again = run_sweep(small_spec(), out, workers=1, resume=True, progress=False, echo=lambda *_: None)
    assert again["skipped"] == 2 * 2 * 4 and again["runs"] == 24 - 16
    assert _rows(again) == _rows(info), "nothing lost, nothing done twice"
    done = run_sweep(small_spec(), out, workers=1, resume=True, progress=False, echo=lambda *_: None)
    assert done["runs"] == 0


def test_a_failing_run_is_recorded_and_the_sweep_goes_on(tmp_path):
    spec = sweep_from_dict({
        "base": {"timing": {"duration": 0.3}},
        "sweep": {"sampling": "grid", "strategies": ["none", "velocity"],
                  "parameters": {"trajectory.start[0]": [0.0, 0.95]}},  # 0.95 m is beyond the reach
    })
    info = run_sweep(spec, tmp_path, workers=1, progress=False, echo=lambda *_: None)
    status = {(r["sample"], r["strategy"]): r["status"] for r in info["rows"]}
    assert status[(0, "none")] == "ok" and status[(1, "none")] == "failed"
    bad = [r for r in info["rows"] if r["status"] == "failed"]
    assert all("outside the workspace" in r["message"] for r in bad)


def test_sampling_is_deterministic_and_lhs_is_stratified():
    spec = sweep_from_dict({"sweep": {"sampling": "lhs", "samples": 50, "seed": 3,
                                      "parameters": {"gains.kappa": {"min": 10.0, "max": 40.0},
                                                     "wall.stiffness": {"min": 1e5, "max": 3e5}}}})
    a, b = sample_parameters(spec), sample_parameters(spec)
    assert a == b
    for path, lo, hi in (("gains.kappa", 10.0, 40.0), ("wall.stiffness", 1e5, 3e5)):
        strata = np.floor((np.array([p[path] for p in a]) - lo) / (hi - lo) * 50).astype(int)
        assert sorted(strata) == list(range(50)), "one sample per stratum in every dimension"
    grid = sweep_from_dict({"sweep": {"sampling": "grid", "parameters": {
        "trajectory.alpha_deg": [0.0, 30.0], "gains.kn": {"min": 10.0, "max": 50.0, "num": 3}}}})
    assert len(sample_parameters(grid)) == 6


@pytest.mark.parametrize("data, match", [
    ({"sweep": {"parameters": {"wall.stifness": {"min": 1, "max": 2}}}}, r"unknown sweep parameter 'wall\.stifness'"),
    ({"sweep": {"parameters": {"nonsense": [1]}}}, r"unknown sweep parameter 'nonsense'"),
    ({"sweep": {"sampling": "halton"}}, r"sweep\.sampling = 'halton'"),
    ({"sweep": {"sampling": "grid", "parameters": {"gains.kn": {"min": 1.0, "max": 2.0}}}}, r"for grid sampling"),
    ({"sweep": {"parameters": {"gains.kn": {"min": 2.0, "max": 1.0}}}}, r"max = 1\.0: expected a number > min"),
    ({"sweep": {"parameters": {"gains.kn": [-5.0]}}}, r"gains\.kn = -5\.0: expected a finite number > 0"),
    ({"sweep": {"strategies": ["velocity", "magic"]}}, r"sweep\.strategies\[1\] = 'magic'"),
    ({"sweep": {"samples": 0}}, r"sweep\.samples = 0"),
    ({"sweep": {"sample": 10}}, r"unknown key 'sweep\.sample'"),
    ({"sweep": {"parameters": {"strategy": ["none"]}}}, r"list them in sweep\.strategies"),
    ({"sweep": {"strategies": ["velocity", "normal", "velocity"]}},
     r"sweep\.strategies\[2\] = 'velocity' repeats sweep\.strategies\[0\]"),
])
def test_bad_sweep_files_name_the_key(data, match):
    with pytest.raises(ConfigError, match=match):
        sweep_from_dict(data, source="bad.toml")


def test_a_repeated_null_flow_is_refused_before_any_run(tmp_path):
    """The flows are the third column of the runs table's key: a repeated one is refused when the
    spec is made, not after every run with "planned runs have no row"."""
    from dataclasses import replace

    with pytest.raises(ConfigError, match=r"null flows \(--null-flow\)\[1\] = 'stable' repeats"):
        replace(small_spec(samples=2), null_flows=("stable", "stable"))


def test_sweep_file_with_base_path(tmp_path):
    (tmp_path / "base.toml").write_text("strategy = 'velocity'\n[timing]\nduration = 0.5\n")
    (tmp_path / "sweep.toml").write_text('base = "base.toml"\n[sweep]\nsampling = "grid"\n'
                                         '[sweep.parameters]\n"trajectory.alpha_deg" = [0.0, 30.0]\n')
    spec = load_sweep(tmp_path / "sweep.toml")
    assert spec.base.strategy == "velocity" and spec.base.timing.duration == 0.5


def test_scheduler_without_dask_says_how_to_install(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(NullimpactError, match=r"pip install 'nullimpact\[cluster\]'"):
        run_sweep(small_spec(samples=2), tmp_path, scheduler="tcp://127.0.0.1:1", progress=False, echo=lambda *_: None)


def test_study_with_both_null_flows_pairs_them(tmp_path, capsys):
    """`study --null-flow both`: every sample runs every strategy with each flow on the same wall;
    the runs table has a null_flow column and summary.md shows the flows side by side."""
    import re

    from nullimpact.commands.cli import main
    from nullimpact.sweeps.runner import read_rows_csv

    out = tmp_path / "study"
    assert main(["study", "unknown-wall", "--samples", "3", "--null-flow", "both", "--workers", "1",
                 "--out", str(out), "--no-progress"]) == 0
    match = re.search(r"; table (\S+)", capsys.readouterr().out)
    assert match is not None
    named = match[1]  # the staged table moved: name where it is
    assert (out / "runs.parquet").exists() or (out / "runs.csv").exists()
    assert named in (str(out / "runs.parquet"), str(out / "runs.csv")), named
    table = out / "runs.parquet"
    if table.exists():
        import pyarrow.parquet as pq
        rows = pq.read_table(table).to_pylist()
    else:
        rows = read_rows_csv(out / "runs.csv")
    assert len(rows) == 3 * 4 * 2 and {r["null_flow"] for r in rows} == {"paper", "stable"}
    for s in range(3):
        group = [r for r in rows if r["sample"] == s]
        assert len({(r["wall_angle_deg"], r["wall_distance"], r["alpha_deg"]) for r in group}) == 1
        none = {r["null_flow"]: r["peak1"] for r in group if r["strategy"] == "none" and r["status"] == "ok"}
        if len(none) == 2:  # both none laws keep Pq̇ = 0; they differ by O(ν) only (docs/theory/formulation.md)
            assert none["paper"] == pytest.approx(none["stable"], rel=1e-3)
    summary = (out / "summary.md").read_text()
    assert "## Null-space flows side by side" in summary and "ok / runs, stable" in summary
    assert "| velocity+force (stable) |" in summary  # status counts per strategy and flow


def test_mujoco_sweep_without_mujoco_is_refused_before_any_run(monkeypatch, tmp_path):
    """A sweep on the MuJoCo plant with MuJoCo missing stops with one ConfigError up front
    (not one failed row per run), and leaves no chunk behind."""
    from dataclasses import replace

    monkeypatch.setitem(sys.modules, "mujoco", None)  # `import mujoco` raises ImportError
    spec = small_spec(samples=2)
    spec = replace(spec, base=replace(spec.base, plant="mujoco"))
    with pytest.raises(ConfigError, match=r"plant = 'mujoco' needs the MuJoCo Python package"):
        run_sweep(spec, tmp_path / "out", workers=1, progress=False, echo=lambda *_: None)
    assert not list((tmp_path / "out" / "chunks").glob("chunk-*"))

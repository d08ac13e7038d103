"""`--resume` never loses, repeats or mixes runs (issue 9, items 1 and 2).

The sweeps here run in-process (`_execute_local` replaced by a serial loop that can
be cut after any chunk, the way a Ctrl-C cuts the pool): the bookkeeping is the
same, and each run of 0.6 s simulated time costs about 2 ms, so the property can try
many specs. The pool itself is tested in tests/integration/test_interrupts.py.
"""

from __future__ import annotations

import json

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nullimpact.description.planar import DDARM_II
from nullimpact.sweeps import runner
from nullimpact.sweeps.identity import SweepMismatch
from nullimpact.sweeps.runner import SweepTableError, plan_runs, run_sweep
from nullimpact.sweeps.spec import sweep_from_dict

BASE = {"q0": "paper", "timing": {"duration": 0.6}}


def spec_of(sweep: dict, base: dict | None = None):
    return sweep_from_dict({"name": "resume", "base": base or BASE, "sweep": sweep}, source="resume.toml")


def heavier_first_link() -> dict:
    robot = DDARM_II.to_dict()
    robot["links"][0] = {**robot["links"][0], "mass": robot["links"][0]["mass"] + 1.0}
    return robot


def quiet(*_):
    pass


@pytest.fixture
def serial(monkeypatch):
    """Run chunks in this process; `serial.stop_after = k` interrupts after k chunks."""

    class Serial:
        stop_after: int | None = None

        def __call__(self, tasks, workers, on_done):
            for i, task in enumerate(tasks):
                if self.stop_after is not None and i == self.stop_after:
                    raise KeyboardInterrupt
                on_done(runner.run_chunk(task))

    s = Serial()
    monkeypatch.setattr(runner, "_execute_local", s)
    return s


def interrupted_then_resumed(spec, out, serial, stop_after: int) -> dict:
    serial.stop_after = stop_after
    with pytest.raises(KeyboardInterrupt, match="--resume"):
        run_sweep(spec, out, workers=1, progress=False, echo=quiet)
    serial.stop_after = None
    return run_sweep(spec, out, workers=1, resume=True, progress=False, echo=quiet)


def test_repeated_grid_values_are_distinct_runs(tmp_path, serial):
    # the grid repeats kn = 50: samples 0 and 2 are the same scenario, yet two runs each
    spec = spec_of({"sampling": "grid", "strategies": ["none", "velocity"], "chunk": 1,
                    "parameters": {"gains.kn": [50.0, 80.0, 50.0]}})
    runs = plan_runs(spec)
    assert runs[0]["scenario"] == runs[4]["scenario"]
    assert len({r["run_hash"] for r in runs}) == len(runs) == 6
    info = interrupted_then_resumed(spec, tmp_path, serial, stop_after=1)
    assert [(r["sample"], r["strategy"]) for r in info["rows"]] == [(s, k) for s in range(3) for k in ("none", "velocity")]
    assert info["runs"] == 4 and info["skipped"] == 2
    # the repeated sample gave the same physics: the rows differ only in sample and run hash
    strip = lambda r: {k: v for k, v in r.items() if k not in ("sample", "run_hash")}  # noqa: E731
    assert strip(info["rows"][0]) == strip(info["rows"][4])


RESUME_CASES = [
    ({"seed": 12}, r"seed: 11 -> 12"),
    ({"samples": 5}, r"samples: 4 -> 5"),
    ({"parameters": {"trajectory.alpha_deg": {"min": -20.0, "max": 30.0}}}, r"parameters\[0\]\.low: -30\.0 -> -20\.0"),
    ({"strategies": ["none", "normal"]}, r"strategies"),
    ({"sampling": "lhs"}, r"sampling: \"uniform\" -> \"lhs\""),
]


@pytest.mark.parametrize("change, match", RESUME_CASES)
def test_resume_of_another_sweep_is_refused_naming_the_difference(tmp_path, serial, change, match):
    sweep = {"sampling": "uniform", "samples": 4, "seed": 11, "chunk": 1, "strategies": ["none", "velocity"],
             "parameters": {"trajectory.alpha_deg": {"min": -30.0, "max": 30.0}}}
    serial.stop_after = 2
    with pytest.raises(KeyboardInterrupt):
        run_sweep(spec_of(sweep), tmp_path, workers=1, progress=False, echo=quiet)
    before = sorted(p.name for p in (tmp_path / "chunks").iterdir())
    with pytest.raises(SweepMismatch, match=match):
        run_sweep(spec_of({**sweep, **change}), tmp_path, workers=1, resume=True, progress=False, echo=quiet)
    assert sorted(p.name for p in (tmp_path / "chunks").iterdir()) == before, "a refused resume writes nothing"


@pytest.mark.parametrize("base, match", [
    ({**BASE, "timing": {"duration": 0.5}}, r"base\.timing\.duration: 0\.6 -> 0\.5"),
    ({**BASE, "robot": heavier_first_link()}, r"robot\.links.*mass"),
])
def test_resume_with_another_base_or_robot_is_refused(tmp_path, serial, base, match):
    sweep = {"sampling": "grid", "chunk": 1, "strategies": ["none"], "parameters": {"gains.kn": [40.0, 60.0]}}
    serial.stop_after = 1
    with pytest.raises(KeyboardInterrupt):
        run_sweep(spec_of(sweep), tmp_path, workers=1, progress=False, echo=quiet)
    with pytest.raises(SweepMismatch, match=match):
        run_sweep(spec_of(sweep, base), tmp_path, workers=1, resume=True, progress=False, echo=quiet)


def test_resume_of_a_sweep_with_a_robot_table_gives_the_clean_rows(tmp_path, serial):
    """The robot's and the base's tuples (gravity, q0, wall vectors) read back from sweep.json as lists:
    the identity compares them as JSON, so resuming the same sweep is never refused."""
    base = {**BASE, "robot": heavier_first_link()}
    sweep = {"sampling": "uniform", "samples": 3, "seed": 7, "chunk": 1, "strategies": ["none", "velocity"],
             "parameters": {"gains.kn": [40.0, 60.0]}}
    clean = run_sweep(spec_of(sweep, base), tmp_path / "clean", workers=1, progress=False, echo=quiet)
    resumed = interrupted_then_resumed(spec_of(sweep, base), tmp_path / "cut", serial, stop_after=2)
    assert resumed["skipped"] == 4 and resumed["rows"] == clean["rows"]


def test_a_chunk_of_another_sweep_is_never_merged(tmp_path, serial):
    """Even past the identity check (a hand-copied chunk): the table refuses unplanned runs."""
    sweep = {"sampling": "grid", "chunk": 1, "strategies": ["none"], "parameters": {"gains.kn": [40.0, 60.0]}}
    run_sweep(spec_of(sweep), tmp_path / "a", workers=1, progress=False, echo=quiet)
    other = {**sweep, "parameters": {"gains.kn": [40.0, 70.0]}}
    run_sweep(spec_of(other), tmp_path / "b", workers=1, progress=False, echo=quiet)
    (tmp_path / "b" / "chunks" / "chunk-000001.csv").rename(tmp_path / "a" / "chunks" / "chunk-000009.csv")
    with pytest.raises(SweepTableError, match=r"not in this sweep \(sample 1, strategy none"):
        run_sweep(spec_of(sweep), tmp_path / "a", workers=1, resume=True, progress=False, echo=quiet)


def test_a_key_written_twice_appears_once(tmp_path, serial):
    sweep = {"sampling": "grid", "chunk": 1, "strategies": ["none", "normal"], "parameters": {"gains.kn": [40.0, 60.0]}}
    first = run_sweep(spec_of(sweep), tmp_path, workers=1, progress=False, echo=quiet)
    chunk = tmp_path / "chunks" / "chunk-000000.csv"
    chunk.with_name("chunk-000005.csv").write_bytes(chunk.read_bytes())  # two writers did sample 0
    again = run_sweep(spec_of(sweep), tmp_path, workers=1, resume=True, progress=False, echo=quiet)
    assert again["rows"] == first["rows"] and len(again["rows"]) == 4


def test_duplicate_keys_never_reach_the_table(tmp_path):
    row = {"sample": 0, "strategy": "none", "run_hash": "x", "status": "ok"}
    with pytest.raises(SweepTableError, match=r"duplicate run \(sample 0, strategy none\)"):
        runner.write_table(tmp_path, [row, dict(row)])
    assert not list(tmp_path.iterdir())


def test_sweep_json_records_the_identity(tmp_path, serial):
    sweep = {"sampling": "uniform", "samples": 3, "seed": 5, "strategies": ["none"],
             "parameters": {"gains.kappa": [10.0, 30.0]}}
    run_sweep(spec_of(sweep), tmp_path, workers=1, progress=False, echo=quiet)
    ident = json.loads((tmp_path / "sweep.json").read_text())
    assert (ident["seed"], ident["samples"], ident["sampling"]) == (5, 3, "uniform")
    assert ident["parameters"] == [{"path": "gains.kappa", "values": [10.0, 30.0], "low": None, "high": None}]
    assert ident["base"]["timing"]["duration"] == 0.6 and ident["robot"]["name"] == "DDArm-II"


# ---- the property -------------------------------------------------------------


@st.composite
def sweep_specs(draw):
    """Random small sweeps: list parameters with repeated values, ranges, grids, strategies."""
    sampling = draw(st.sampled_from(["grid", "uniform", "lhs"]))
    params: dict = {}
    kn_values = draw(st.lists(st.sampled_from([40.0, 50.0, 80.0]), min_size=1, max_size=3))  # repeats allowed
    params["gains.kn"] = kn_values
    if draw(st.booleans()):
        params["gains.kappa"] = draw(st.lists(st.sampled_from([10.0, 30.0]), min_size=1, max_size=2))
    if sampling == "grid":
        if draw(st.booleans()):
            params["trajectory.alpha_deg"] = {"min": -30.0, "max": 30.0, "num": draw(st.integers(2, 3))}
    else:
        params["trajectory.alpha_deg"] = {"min": -30.0, "max": 30.0}
    strategies = draw(st.lists(st.sampled_from(["none", "normal", "velocity"]), min_size=1, max_size=2, unique=True))
    sweep = {"sampling": sampling, "samples": draw(st.integers(1, 6)), "seed": draw(st.integers(0, 99)),
             "chunk": draw(st.integers(1, 3)), "strategies": strategies, "parameters": params}
    return spec_of(sweep)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(spec=sweep_specs(), cut=st.floats(0.0, 1.0))
def test_interrupt_at_any_chunk_then_resume_gives_the_clean_rows(tmp_path_factory, serial, spec, cut):
    serial.stop_after = None
    clean = run_sweep(spec, tmp_path_factory.mktemp("clean"), workers=1, progress=False, echo=quiet)
    n_chunks = -(-len(clean["rows"]) // (spec.chunk * len(spec.strategies)))
    resumed = interrupted_then_resumed(spec, tmp_path_factory.mktemp("cut"), serial, min(int(cut * n_chunks), n_chunks - 1))
    assert resumed["rows"] == clean["rows"]
    keys = [(r["sample"], r["strategy"]) for r in resumed["rows"]]
    assert len(keys) == len(set(keys)) == len(plan_runs(spec))


@pytest.mark.parametrize("damage", ["cut", "random", "directory", "empty", "extra_field"])
def test_a_damaged_chunk_is_set_aside_and_its_runs_run_again(tmp_path, serial, damage):
    """A chunk damaged from outside (chunks are written atomically): the resume says so in one
    line, keeps it as chunk-N.csv.damaged and runs its runs again, giving the clean rows."""
    sweep = {"sampling": "grid", "chunk": 1, "strategies": ["none", "velocity"], "parameters": {"gains.kn": [40.0, 60.0, 80.0]}}
    clean = run_sweep(spec_of(sweep), tmp_path / "clean", workers=1, progress=False, echo=quiet)
    out = tmp_path / "cut"
    run_sweep(spec_of(sweep), out, workers=1, progress=False, echo=quiet)
    chunk = out / "chunks" / "chunk-000001.csv"
    raw = chunk.read_bytes()
    if damage == "cut":
        chunk.write_bytes(raw[: len(raw) // 2])
    elif damage == "random":
        chunk.write_bytes(bytes(range(256)) * 3)
    elif damage == "directory":
        chunk.unlink()
        chunk.mkdir()
    elif damage == "empty":
        chunk.write_bytes(b"")
    else:
        lines = raw.decode().splitlines()
        chunk.write_text("\n".join([lines[0], lines[1] + ",surplus", *lines[2:]]) + "\n")
    said: list[str] = []
    again = run_sweep(spec_of(sweep), out, workers=1, resume=True, progress=False, echo=said.append)
    warnings = [line for line in said if line.startswith("warning: damaged chunk")]
    assert len(warnings) == 1 and "chunk-000001.csv" in warnings[0] and "\n" not in warnings[0]
    assert (out / "chunks" / "chunk-000001.csv.damaged").exists()
    assert again["rows"] == clean["rows"] and again["runs"] == 2

"""`load_study` on a damaged study: it returns the study or raises StudyLoadError, nothing else.

A real small study (parquet and csv) is written once; each example copies it, damages one of its
files (truncate, overwrite with random bytes, delete, replace by a directory) and loads it.
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nullimpact import load_study
from nullimpact.reports.study_loader import StudyLoadError
from nullimpact.sweeps.runner import run_sweep
from nullimpact.sweeps.spec import sweep_from_dict

FILES = {"parquet": ("runs.parquet",), "csv": ("runs.csv", "runs.meta.json")}


@pytest.fixture(scope="module")
def studies(tmp_path_factory) -> dict[str, Path]:
    spec = sweep_from_dict({"name": "damage", "base": {"q0": "paper", "timing": {"duration": 0.3}},
                            "sweep": {"sampling": "uniform", "samples": 2, "seed": 3, "strategies": ["none", "velocity"],
                                      "parameters": {"gains.kn": [40.0, 60.0]}}}, source="damage.toml")
    out = {}
    for fmt in FILES:
        out[fmt] = tmp_path_factory.mktemp(fmt)
        run_sweep(spec, out[fmt], workers=1, progress=False, table_format=fmt, echo=lambda *_: None)
        assert len(load_study(out[fmt]).runs) == 4
    return out


def damage(path: Path, how: str, data: st.DataObject) -> None:
    if how == "delete":
        path.unlink()
    elif how == "directory":
        path.unlink()
        path.mkdir()
        (path / "inside").write_bytes(b"x")
    elif how == "truncate":
        size = path.stat().st_size
        keep = data.draw(st.integers(0, max(size - 1, 0)), label="keep")
        with path.open("r+b") as fh:
            fh.truncate(keep)
    elif how == "random":
        path.write_bytes(data.draw(st.binary(max_size=2048), label="bytes"))
    else:  # flip: random bytes written over part of the file
        raw = bytearray(path.read_bytes())
        at = data.draw(st.integers(0, max(len(raw) - 1, 0)), label="at")
        patch = data.draw(st.binary(min_size=1, max_size=64), label="patch")
        raw[at:at + len(patch)] = patch
        path.write_bytes(bytes(raw))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(fmt=st.sampled_from(sorted(FILES)), how=st.sampled_from(["truncate", "random", "delete", "directory", "flip"]),
       data=st.data())
def test_a_damaged_study_loads_or_raises_study_load_error(studies, fmt, how, data):
    name = data.draw(st.sampled_from(FILES[fmt]), label="file")
    with tempfile.TemporaryDirectory() as tmp:
        copy = Path(tmp) / "study"
        shutil.copytree(studies[fmt], copy)
        damage(copy / name, how, data)
        try:
            load_study(copy)
        except StudyLoadError as exc:
            assert "\n" not in str(exc)
            assert str(copy) in str(exc)


@pytest.mark.parametrize("name, content, match", [
    ("runs.meta.json", b"", r"runs\.meta\.json"),
    ("runs.meta.json", b"[1, 2]", r"runs\.meta\.json: expected a JSON object"),
    ("runs.csv", b"", r"cannot read .*runs\.csv"),
    ("runs.csv", b"sample,strategy\nx,none\n", r"cannot read .*runs\.csv"),
])
def test_each_damaged_csv_study_file_is_named(studies, tmp_path, name, content, match):
    copy = tmp_path / "study"
    shutil.copytree(studies["csv"], copy)
    (copy / name).write_bytes(content)
    with pytest.raises(StudyLoadError, match=match):
        load_study(copy)

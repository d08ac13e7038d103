"""Files read from the build cache and from result directories are refused unread when they are
not regular files (a FIFO would block the reader forever, /dev/zero never ends)."""

from __future__ import annotations

import os
import signal
from collections.abc import Iterator
from pathlib import Path

import pytest

from nullimpact.build.manifest import CorruptBuild, verify_build
from nullimpact.description import chain_store
from nullimpact.paths import NotRegularFile, read_regular_bytes
from nullimpact.reports.study_loader import StudyLoadError, load_study
from nullimpact.sweeps.identity import SweepMismatch, check_identity
from nullimpact.sweeps.runner import DamagedChunk, read_chunk


@pytest.fixture(autouse=True)
def no_hang() -> Iterator[None]:
    """Fail instead of hanging when a reader opens a FIFO blindly."""
    def hung(signum: int, frame: object) -> None:
        raise TimeoutError("the reader blocked on a special file")

    old = signal.signal(signal.SIGALRM, hung)
    signal.alarm(10)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, old)


def test_helper_names_the_kind(tmp_path: Path) -> None:
    fifo = tmp_path / "f"
    os.mkfifo(fifo)
    with pytest.raises(NotRegularFile, match=r"^thing .*/f is a FIFO, not a regular file"):
        read_regular_bytes(fifo, "thing")
    with pytest.raises(NotRegularFile, match="is a directory"):
        read_regular_bytes(tmp_path, "thing")
    big = tmp_path / "big"
    big.write_bytes(b"x" * 11)
    with pytest.raises(NotRegularFile, match="more than the 10"):
        read_regular_bytes(big, "thing", limit=10)
    assert read_regular_bytes(big, "thing", limit=11) == b"x" * 11
    if Path("/dev/zero").exists():
        with pytest.raises(NotRegularFile, match="a device"):
            read_regular_bytes("/dev/zero", "thing")


def test_manifest_directory_is_a_corrupt_build(tmp_path: Path) -> None:
    (tmp_path / "manifest.json").mkdir()
    with pytest.raises(CorruptBuild, match="directory, not a regular file"):
        verify_build(tmp_path)


def test_chain_store_fifo_is_ignored(tmp_path: Path) -> None:
    entry = tmp_path / "entry.json"
    os.mkfifo(entry)
    assert chain_store._read(entry, None) is None  # damaged: the URDF is read again


def test_sweep_identity_fifo(tmp_path: Path) -> None:
    os.mkfifo(tmp_path / "sweep.json")
    with pytest.raises(SweepMismatch, match="a FIFO, not a regular file"):
        check_identity(tmp_path, {})


def test_chunk_fifo_is_damaged(tmp_path: Path) -> None:
    chunk = tmp_path / "chunk-0.csv"
    os.mkfifo(chunk)
    with pytest.raises(DamagedChunk, match="a FIFO"):
        read_chunk(chunk)


def test_study_files_fifo(tmp_path: Path) -> None:
    (tmp_path / "runs.csv").write_text("sample,strategy\n0,none\n", encoding="utf-8")
    os.mkfifo(tmp_path / "runs.meta.json")
    with pytest.raises(StudyLoadError, match="runs.meta.json.*a FIFO"):
        load_study(tmp_path)
    other = tmp_path / "other"
    other.mkdir()
    os.mkfifo(other / "runs.csv")
    with pytest.raises(StudyLoadError, match="runs.csv.*a FIFO"):
        load_study(other)


def test_scenario_fifo(tmp_path: Path) -> None:
    from nullimpact.description.validation import read_toml
    from nullimpact.errors import ConfigError

    fifo = tmp_path / "s.toml"
    os.mkfifo(fifo)
    with pytest.raises(ConfigError, match="is not a regular file"):
        read_toml(fifo, "sweep")
    ok = tmp_path / "x.toml"
    ok.write_text("a = 1", encoding="utf-8")
    assert read_toml(ok, "sweep") == {"a": 1}

"""`nullimpact export` writes its package as a whole: a disk that fills up halfway leaves the
previous package (or nothing) in place and says so in one line."""

from __future__ import annotations

import errno
import shutil
from pathlib import Path

import pytest

from nullimpact.commands.cli import main


def _contents(path: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(path.iterdir()) if p.is_file()}


def _full_disk_after_kernels(monkeypatch: pytest.MonkeyPatch) -> None:
    """The template copies (written after ni_kernels.c and ni_config.h) fail with ENOSPC."""
    import nullimpact.symbolic.export.package as package

    def copyfile(src: object, dst: object, **kwargs: object) -> object:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(package.shutil, "copyfile", copyfile)


def test_full_disk_keeps_the_previous_package(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "pkg"
    assert main(["export", "--out", str(out)]) == 0
    before = _contents(out)
    capsys.readouterr()
    _full_disk_after_kernels(monkeypatch)
    assert main(["export", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "No space left on device" in err and str(out) in err
    assert _contents(out) == before
    assert sorted(p.name for p in out.iterdir()) == sorted(before)  # no staging directory left behind


def test_full_disk_on_a_new_directory_leaves_no_package(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "new"
    _full_disk_after_kernels(monkeypatch)
    assert main(["export", "--out", str(out)]) == 2
    assert "cannot write the exported package" in capsys.readouterr().err
    assert not any(p.suffix in (".c", ".h") for p in out.rglob("*"))
    shutil.rmtree(out, ignore_errors=True)

"""Atomic result files: write to a temporary sibling, fsync, then rename.

An interrupted write leaves the previous complete file or none, never half a file.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

from symbolic.errors import NullimpactError
from symbolic.paths import write_error


class OutputDirError(NullimpactError):
    """The output directory cannot be used: it holds other files (and no --force), or cannot be written."""


class OutputWriteError(NullimpactError):
    """A result file could not be written (disk full, permissions); the previous file is intact."""


def ensure_writable_dir(path: Path) -> Path:
    """Create `path` if needed and prove that files can be created in it."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputDirError(f"output path {path} exists and is not a directory")
    exc = write_error(path)
    if exc is not None:
        raise OutputDirError(f"cannot write to output directory {path}: {exc.strerror or exc}")
    return path


def atomic_write(path: Path, write: Callable[[IO], None], mode: str = "w") -> None:
    """Call `write(fh)` on a temporary file next to `path`, then rename it over `path`."""
    path = Path(path)
    ensure_writable_dir(path.parent)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, mode) as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        if isinstance(exc, OSError):
            raise OutputWriteError(f"cannot write {path}: {exc.strerror or exc}") from None
        raise


def write_json(path: Path, data: Any) -> None:
    atomic_write(path, lambda fh: json.dump(data, fh, indent=2, allow_nan=False))


def write_text(path: Path, text: str) -> None:
    atomic_write(path, lambda fh: fh.write(text))


def save_figure(fig: Any, path: Path, dpi: int = 110) -> None:
    """Save a matplotlib figure atomically (PNG)."""
    atomic_write(path, lambda fh: fig.savefig(fh, format="png", dpi=dpi), mode="wb")


def prepare_out_dir(path: Path, expected: set[str], force: bool) -> Path:
    """Create `path`; refuse a non-empty one holding files we would not write, unless forced."""
    path = ensure_writable_dir(path)
    if not force:
        others = sorted(p.name for p in path.iterdir() if p.name not in expected and not p.name.startswith("."))
        if others:
            shown = ", ".join(others[:5]) + (" …" if len(others) > 5 else "")
            raise OutputDirError(
                f"output directory {path} already holds other files ({shown}); "
                "choose another --out or pass --force"
            )
    return path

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


class OutputDirError(NullimpactError):
    """The output directory holds other files and --force was not given."""


def atomic_write(path: Path, write: Callable[[IO], None], mode: str = "w") -> None:
    """Call `write(fh)` on a temporary file next to `path`, then rename it over `path`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, mode) as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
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
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputDirError(f"output path {path} exists and is not a directory")
    if path.is_dir() and not force:
        others = sorted(p.name for p in path.iterdir() if p.name not in expected and not p.name.startswith("."))
        if others:
            shown = ", ".join(others[:5]) + (" …" if len(others) > 5 else "")
            raise OutputDirError(
                f"output directory {path} already holds other files ({shown}); "
                "choose another --out or pass --force"
            )
    path.mkdir(parents=True, exist_ok=True)
    return path

"""Filesystem checks shared by the build cache and the result directories (no CasADi)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def write_error(path: Path, prefix: str = ".write-probe-") -> OSError | None:
    """Create `path` if needed and prove a file can be created in it; the OSError if not.

    Tried for real, because os.access is wrong for root and for read-only mounts.
    """
    try:
        path.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=path, prefix=prefix)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        return exc
    return None

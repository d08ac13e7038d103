"""The load check: a candidate build is loaded and its probe run before the build is cached.

A compiler that exits 0 but writes garbage, or code that computes the wrong numbers, is never
installed. The check runs in a child process (`python -m nullimpact.build.load_check DIR`, see
`command`), so a library that crashes on load takes down the check, not the builder.
"""

from __future__ import annotations

import sys
from pathlib import Path

from nullimpact.build.library import Library
from nullimpact.build.manifest import verify_build
from nullimpact.errors import NullimpactError


def command(directory: Path) -> list[str]:
    """The child's command line that checks the build in `directory`."""
    return [sys.executable, "-m", __spec__.name if __spec__ else "nullimpact.build.load_check", str(directory)]


def check_build(directory: str | Path) -> None:
    """Verify and load a build, running its probe; exit non-zero with one line on failure.

    Run (through `command`) by `nullimpact.symbolic.codegen` in a child process before a build is installed into the cache.
    """
    try:
        directory = Path(directory)
        Library(directory, verify_build(directory))
    except NullimpactError as exc:
        sys.exit(f"{type(exc).__name__}: {exc}")


if __name__ == "__main__":
    check_build(sys.argv[1])

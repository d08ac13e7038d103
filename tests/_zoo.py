"""The zoo: real serial arms from the `example-robot-data` package (the `zoo` extra).

Each arm is a small robot TOML under tests/zoo/ whose `urdf` starts with `@example-robot-data/`,
the package's data folder wherever it is installed; `zoo_robot` writes the TOML with that
prefix resolved, so the files are used unmodified from the package.
"""

from __future__ import annotations

from importlib import metadata
from pathlib import Path

ZOO = Path(__file__).resolve().parent / "zoo"
ARMS = tuple(sorted(p.stem for p in ZOO.glob("*.toml")))
PREFIX = "@example-robot-data/"


def data_root() -> Path | None:
    """The installed package's data folder (None when the zoo extra is not installed)."""
    try:
        dist = metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError:
        return None
    root = Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data")))
    return root if root.is_dir() else None


def zoo_robot(name: str, out: Path) -> Path:
    """tests/zoo/<name>.toml with its URDF path resolved, written into `out`."""
    root = data_root()
    assert root is not None, "example-robot-data is not installed (pip install '.[zoo]')"
    text = (ZOO / f"{name}.toml").read_text(encoding="utf-8").replace(PREFIX, str(root) + "/")
    path = out / f"{name}.toml"
    path.write_text(text, encoding="utf-8")
    return path

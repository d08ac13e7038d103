"""The project installs as one package, `nullimpact`, whose subpackages are its folders."""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _config() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]


def _folder_packages() -> set[str]:
    """Every folder with an `__init__.py`, by the import name package-dir gives it."""
    found = set()
    for top, name in (("runtime", "nullimpact"), ("symbolic", "nullimpact.symbolic")):
        for init in (ROOT / top).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT / top).parts
            found.add(".".join((name, *rel)))
    return found


def test_every_package_folder_is_in_the_wheel_and_nothing_else():
    assert set(_config()["packages"]) == _folder_packages()


def test_the_folders_map_to_one_top_level_name():
    mapping = _config()["package-dir"]
    assert mapping == {"nullimpact": "runtime", "nullimpact.symbolic": "symbolic"}
    assert {p.split(".")[0] for p in _config()["packages"]} == {"nullimpact"}


def test_pytest_is_not_a_runtime_dependency():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert not any(d.split(">")[0].split("=")[0].strip() == "pytest" for d in project["dependencies"])
    assert any(d.startswith("pytest") for d in project["optional-dependencies"]["dev"])


@pytest.mark.slow
def test_a_wheel_installs_only_nullimpact(tmp_path):
    """`pip install .` into a fresh environment (no dependencies: they are not what is tested)
    puts exactly one top-level name into site-packages, and it imports from anywhere."""
    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=True)
    py = env_dir / "bin" / "python"
    subprocess.run([str(py), "-m", "pip", "install", "--quiet", "--no-deps", str(ROOT)],
                   check=True, capture_output=True, env={**os.environ, "PIP_DISABLE_PIP_VERSION_CHECK": "1"})
    site = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          check=True, capture_output=True, text=True).stdout.strip()
    top = {p.name.split("-")[0].split(".")[0] for p in Path(site).iterdir()
           if not p.name.endswith((".dist-info", ".pth")) and p.name not in ("__pycache__", "_distutils_hack")}
    assert top - {"pip", "setuptools", "pkg_resources", "wheel"} == {"nullimpact"}
    code = "import nullimpact, nullimpact.symbolic; print(nullimpact.__file__)"
    out = subprocess.run([str(py), "-c", code], check=True, capture_output=True, text=True, cwd=tmp_path)
    assert out.stdout.strip().startswith(site), "imported from the installed wheel, not the checkout"
    assert sys.prefix not in out.stdout

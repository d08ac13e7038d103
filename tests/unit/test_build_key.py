"""The build key covers what shapes the generated C and nothing else (`nullimpact.build.key`).

A docstring, a comment, the layout of a line or the message of a raised error cannot change
the C, so touching them must not make every library stale; a changed number must.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from nullimpact.build.key import SHAPING_MODULES, sources_on_disk_digest

ROOT = Path(__file__).resolve().parents[2]


def _tree(tmp_path: Path) -> Path:
    tree = tmp_path / "symbolic"
    shutil.copytree(ROOT / "symbolic", tree, ignore=shutil.ignore_patterns("__pycache__"))
    return tree


def _edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text, f"{path.name} no longer holds {old!r}: pick another line for this test"
    path.write_text(text.replace(old, new, 1))


def test_docstrings_comments_and_error_messages_do_not_change_the_key(tmp_path):
    tree = _tree(tmp_path)
    before = sources_on_disk_digest(tree)
    codegen = tree / "codegen.py"
    _edit(codegen, '"""', '"""A docstring edited by a test. ')
    _edit(codegen, "raise BuildError(", "raise BuildError(\n            'an error message edited by a test ' +")
    _edit(codegen, "\n", "\n# a comment added by a test\n")
    assert sources_on_disk_digest(tree) == before


def test_a_changed_number_changes_the_key(tmp_path):
    tree = _tree(tmp_path)
    before = sources_on_disk_digest(tree)
    _edit(tree / "kdjsd.py", "STABLE_STEP = ", "STABLE_STEP = 1.0000001 * ")
    assert sources_on_disk_digest(tree) != before


def test_the_casadi_free_modules_the_build_reads_are_hashed():
    package = ROOT / "runtime"
    assert all((package / rel).is_file() for rel in SHAPING_MODULES)

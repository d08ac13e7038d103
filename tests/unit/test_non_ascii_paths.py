"""A valid URDF under a non-ASCII directory is read under a POSIX locale (ASCII file-system encoding),
whether its path comes from the command line or from a UTF-8 robot TOML."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

from nullimpact.description.builtin import builtin_urdf

SCRIPT = """
import sys
from nullimpact.description.robot import load_robot
assert sys.getfilesystemencoding() == "ascii", sys.getfilesystemencoding()
for _ in range(2):  # the second time through the chain store
    robot = load_robot(sys.argv[1])
    print(robot.name, robot.n)
"""


def _posix_locale_run(target: str, cache: Path) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("LC_")}
    env.update(LC_ALL="C", LANG="C", PYTHONUTF8="0", PYTHONCOERCECLOCALE="0", PYTHONIOENCODING="utf-8", NULLIMPACT_CACHE=str(cache))
    return subprocess.run([sys.executable, "-c", SCRIPT, target], capture_output=True, text=True, env=env,
                          encoding="utf-8", errors="surrogateescape", timeout=120)


def test_robot_toml_naming_a_non_ascii_urdf_path(tmp_path: Path) -> None:
    folder = tmp_path / "ärm"
    folder.mkdir()
    shutil.copyfile(builtin_urdf("panda"), folder / "arm.urdf")
    toml = tmp_path / "robot.toml"
    toml.write_text(f'[robot]\nurdf = "{folder / "arm.urdf"}"\nbase_link = "panda_link0"\n'
                    'tool_link = "panda_hand_tcp"\ntask_joints = [3, 4, 6]\nname = "ärm"\n', encoding="utf-8")
    proc = _posix_locale_run(str(toml), tmp_path / "cache")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["ärm", "7", "ärm", "7"]


def test_relative_non_ascii_urdf_next_to_its_toml(tmp_path: Path) -> None:
    folder = tmp_path / "bräcket"
    folder.mkdir()
    shutil.copyfile(builtin_urdf("panda"), folder / "ärm.urdf")
    toml = folder / "robot.toml"
    toml.write_text('[robot]\nurdf = "ärm.urdf"\nbase_link = "panda_link0"\ntool_link = "panda_hand_tcp"\n'
                    'task_joints = [3, 4, 6]\n', encoding="utf-8")
    proc = _posix_locale_run(str(toml), tmp_path / "cache")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split()[1::2] == ["7", "7"]

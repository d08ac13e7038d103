"""`run --print-config` prints a scenario that reads back as the same scenario, for every robot kind:
the planar default, a planar robot TOML, a built-in spatial arm, a URDF path and a robot TOML whose
`[robot]` table names a URDF. The text is parsed from another directory, so a relative path in it
would be caught."""

from __future__ import annotations

import shutil
import tomllib
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nullimpact.commands.cli import main
from nullimpact.description.robot import load_robot
from nullimpact.description.scenario import Scenario, default_scenario, scenario_from_dict

ROBOTS = Path(__file__).resolve().parents[2] / "runtime" / "description" / "robots"


def planar_toml(path: Path, links: list[tuple[float, float, float, float]], name: str = "mine") -> Path:
    text = f'name = "{name}"\n' + "".join(
        f"[[links]]\nlength = {a!r}\ncom = {c!r}\nmass = {m!r}\ninertia = {i!r}\n" for a, c, m, i in links)
    path.write_text(text, encoding="utf-8")
    return path


def printed(capsys, *robot: str) -> str:
    assert main(["run", *(("--robot", robot[0]) if robot else ()), "--print-config"]) == 0
    return capsys.readouterr().out


def read_back(text: str, elsewhere: Path) -> Scenario:
    return scenario_from_dict(tomllib.loads(text), source="printed", base_dir=elsewhere)


@pytest.fixture
def workdir(tmp_path, monkeypatch):
    """The user's directory (robot files given relative to it) and another one to read back from."""
    (tmp_path / "user" / "urdf").mkdir(parents=True)
    (tmp_path / "elsewhere").mkdir()
    shutil.copy(ROBOTS / "panda.urdf", tmp_path / "user" / "urdf" / "arm.urdf")
    monkeypatch.chdir(tmp_path / "user")
    return tmp_path


def test_the_planar_default_reads_back(capsys, workdir):
    assert read_back(printed(capsys), workdir / "elsewhere") == Scenario()


def test_a_builtin_spatial_arm_reads_back(capsys, workdir):
    assert read_back(printed(capsys, "panda"), workdir / "elsewhere") == default_scenario(load_robot("panda"))


def test_a_relative_urdf_path_reads_back(capsys, workdir):
    shutil.copy(ROBOTS / "iiwa14.urdf", workdir / "user" / "urdf" / "iiwa.urdf")
    expected = default_scenario(load_robot("urdf/iiwa.urdf"))
    assert read_back(printed(capsys, "urdf/iiwa.urdf"), workdir / "elsewhere") == expected


def test_a_robot_toml_with_a_urdf_table_reads_back(capsys, workdir):
    (workdir / "user" / "tool.toml").write_text('[robot]\nurdf = "urdf/arm.urdf"\ntool_link = "panda_hand_tcp"\n',
                                                encoding="utf-8")
    expected = default_scenario(load_robot("tool.toml"))
    text = printed(capsys, "tool.toml")
    assert "[robot]" in text and str(workdir / "user" / "urdf" / "arm.urdf") in text
    assert read_back(text, workdir / "elsewhere") == expected


@settings(max_examples=15, deadline=None)
@given(links=st.lists(st.tuples(st.floats(0.1, 0.6), st.floats(0.05, 0.09), st.floats(0.5, 10.0), st.floats(0.01, 0.2)),
                      min_size=3, max_size=6),
       name=st.text("abcxyz-_ ", min_size=1, max_size=12))
def test_a_planar_robot_toml_reads_back(tmp_path_factory, links, name):
    tmp = tmp_path_factory.mktemp("planar")
    path = planar_toml(tmp / "arm.toml", links, name)
    import contextlib
    import io

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["run", "--robot", str(path), "--print-config"]) == 0
    text = out.getvalue()
    assert read_back(text, tmp_path_factory.mktemp("elsewhere")) == default_scenario(load_robot(str(path)))

"""Bad robot and scenario files are rejected with the file, the key path, the value and
what was expected; a typo never falls back to a default."""

from __future__ import annotations

import math
import textwrap

import pytest

from nullimpact.description.planar import DDARM_II, load_planar_robot, robot_from_dict
from nullimpact.description.scenario import Scenario, load_scenario, scenario_from_dict
from nullimpact.errors import ConfigError


def _robot(**link_changes):
    links = [dict(length=0.35, com=0.141, mass=7.86, inertia=0.112) for _ in range(3)]
    links[1].update(link_changes)
    return {"name": "r", "links": links}


@pytest.mark.parametrize(
    "change, match",
    [
        ({"length": 0.0}, r"links\[1\]\.length = 0\.0: expected a finite number >= 0\.001 and <= 100 m"),
        ({"length": -0.3}, r"links\[1\]\.length = -0\.3"),
        ({"mass": 0}, r"links\[1\]\.mass = 0: expected a finite number >= 1e-06 and <= 1e\+06 kg"),
        ({"inertia": -1e-3}, r"links\[1\]\.inertia = -0\.001: expected a finite number >= 0"),
        ({"com": 0.5}, r"links\[1\]\.com = 0\.5: expected a finite number >= 0 and <= 0\.35"),
        ({"com": -0.01}, r"links\[1\]\.com = -0\.01"),
        ({"mass": math.nan}, r"links\[1\]\.mass = nan: expected a finite number"),
        ({"length": math.inf}, r"links\[1\]\.length = inf"),
        ({"mass": "heavy"}, r"links\[1\]\.mass = 'heavy': expected a finite number"),
        ({"mass": True}, r"links\[1\]\.mass = True"),
        ({"masss": 1.0}, r"unknown key 'links\[1\]\.masss'"),
    ],
)
def test_bad_link_is_rejected_with_key_path(change, match):
    with pytest.raises(ConfigError, match=match):
        robot_from_dict(_robot(**change), source="robot.toml")


def test_fewer_than_three_links():
    data = _robot()
    data["links"] = data["links"][:2]
    with pytest.raises(ConfigError, match=r"links = '2 links': expected at least 3 links"):
        robot_from_dict(data, source="robot.toml")


def test_robot_file_names_the_file(tmp_path):
    path = tmp_path / "arm.toml"
    path.write_text("name = 'x'\n" + "[[links]]\nlength = 0.3\ncom = 0.1\nmass = -2.0\ninertia = 0.1\n" * 3)
    with pytest.raises(ConfigError, match=rf"{path}: links\[0\]\.mass = -2\.0"):
        load_planar_robot(path)


def test_default_robot_roundtrips():
    assert robot_from_dict(DDARM_II.to_dict()) == DDARM_II


@pytest.mark.parametrize(
    "data, match",
    [
        ({"wall": {"normal": [0.0, 0.0]}}, r"wall\.normal = \[0\.0, 0\.0\]: expected a non-zero 2-vector"),
        ({"wall": {"normal": [math.nan, 1.0]}}, r"wall\.normal = \[nan, 1\.0\]"),
        ({"wall": {"stiffness": 0}}, r"wall\.stiffness = 0: expected a finite number > 0"),
        ({"wall": {"damping": -1}}, r"wall\.damping = -1"),
        ({"wall": {"stifness": 1e5}}, r"unknown key 'wall\.stifness'"),
        ({"timing": {"dt": 0}}, r"timing\.dt = 0: expected a finite number >= 1e-07 and <= 1 s"),
        ({"timing": {"dt": -1e-3}}, r"timing\.dt = -0\.001"),
        ({"timing": {"duration": 0.0}}, r"timing\.duration = 0\.0"),
        ({"timing": {"substeps": 0}}, r"timing\.substeps = 0: expected an integer >= 1"),
        ({"timing": {"substeps": 2.5}}, r"timing\.substeps = 2\.5: expected an integer"),
        ({"gains": {"kp": [150.0, 0.0]}}, r"gains\.kp = \[150\.0, 0\.0\]: expected a list of 2 finite numbers > 0"),
        ({"gains": {"kd": [30.0]}}, r"gains\.kd = \[30\.0\]"),
        ({"gains": {"kn": -50}}, r"gains\.kn = -50: expected a finite number > 0"),
        ({"gains": {"kappa": 0}}, r"gains\.kappa = 0"),
        ({"gains": {"null_flow": "fast"}}, r"gains\.null_flow = .fast.: expected one of .paper., .stable."),
        ({"strategy": "velocity+torque"}, r"strategy = 'velocity\+torque': expected one of 'none', 'normal'"),
        ({"trajectory": {"alpha_deg": 90.0}}, r"trajectory\.alpha_deg = 90\.0: expected a finite number > -90 and < 90"),
        ({"trajectory": {"speed": "fast"}}, r"trajectory\.speed = 'fast'"),
        ({"impact": {"threshold": 0}}, r"impact\.threshold = 0"),
        ({"q0": "best"}, r"q0 = 'best': expected one of 'optimal', 'paper'"),
        ({"q0": [0.1, 0.2]}, r"q0 = \[0\.1, 0\.2\]: expected a list of 3 finite numbers"),
        ({"wal": {}}, r"unknown key 'wal'"),
        ({"wall": 3}, r"wall = 3: expected a table"),
    ],
)
def test_bad_scenario_is_rejected_with_key_path(data, match):
    with pytest.raises(ConfigError, match=match):
        scenario_from_dict(data, source="scenario.toml")


def test_scenario_file_names_the_file_and_reads_robot_relative(tmp_path):
    (tmp_path / "arm.toml").write_text(
        "name = 'four'\n" + "[[links]]\nlength = 0.25\ncom = 0.1\nmass = 2.0\ninertia = 0.02\n" * 4
    )
    good = tmp_path / "good.toml"
    good.write_text(textwrap.dedent("""
        robot = "arm.toml"
        strategy = "velocity"
        [trajectory]
        alpha_deg = 30.0
    """))
    sc = load_scenario(good)
    assert sc.robot.n == 4 and sc.strategy == "velocity" and sc.trajectory.alpha_deg == 30.0
    assert sc.wall == Scenario().wall  # untouched sections keep the defaults
    bad = tmp_path / "bad.toml"
    bad.write_text("[timing]\nsubsteps = 0\n")
    with pytest.raises(ConfigError, match=rf"{bad}: timing\.substeps = 0"):
        load_scenario(bad)
    broken = tmp_path / "broken.toml"
    broken.write_text("[timing\n")
    with pytest.raises(ConfigError, match=rf"{broken}: not valid TOML"):
        load_scenario(broken)
    with pytest.raises(ConfigError, match="does not exist"):
        load_scenario(tmp_path / "missing.toml")


def test_defaults_roundtrip_through_print_config():
    import tomllib

    from nullimpact.description.scenario import default_toml

    assert scenario_from_dict(tomllib.loads(default_toml())) == Scenario()

"""A derived wall parameter of the other robot kind is refused naming the parameter the user wrote
(never the wall.normal it would have produced)."""

from __future__ import annotations

import pytest

from nullimpact.description.robot import load_robot
from nullimpact.description.scenario import default_scenario
from nullimpact.errors import ConfigError
from nullimpact.sweeps.spec import apply_parameters, sweep_from_dict


def test_tilt_on_a_planar_base_names_tilt() -> None:
    with pytest.raises(ConfigError) as info:
        sweep_from_dict({"sweep": {"samples": 2, "parameters": {"wall.tilt_deg": {"min": 0.0, "max": 30.0}}}},
                        source="sw.toml")
    assert str(info.value) == ("sw.toml: sweep parameter wall.tilt_deg: a spatial parameter; a planar arm's wall is "
                               "set by wall.angle_deg")


def test_azimuth_on_a_planar_base_names_azimuth() -> None:
    with pytest.raises(ConfigError, match=r"^sweep: sweep parameter wall.azimuth_deg: a spatial parameter"):
        apply_parameters(default_scenario().to_dict(), {"wall.azimuth_deg": 40.0, "wall.distance": 0.1})


def test_angle_on_a_spatial_base_names_angle() -> None:
    base = default_scenario(load_robot("panda")).to_dict()
    with pytest.raises(ConfigError) as info:
        apply_parameters(base, {"wall.angle_deg": -30.0}, source="sw.toml")
    assert str(info.value) == ("sw.toml: sweep parameter wall.angle_deg: a planar parameter; a spatial arm's wall is "
                               "set by wall.tilt_deg and wall.azimuth_deg")
    assert "wall.normal" not in str(info.value)


def test_each_kind_keeps_its_own_parameters() -> None:
    planar = apply_parameters(default_scenario().to_dict(), {"wall.angle_deg": -30.0, "wall.distance": 0.05})
    assert len(planar.wall.normal) == 2
    spatial = apply_parameters(default_scenario(load_robot("panda")).to_dict(), {"wall.tilt_deg": 10.0, "wall.distance": 0.1})
    assert len(spatial.wall.normal) == 3

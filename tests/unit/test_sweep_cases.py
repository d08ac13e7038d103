"""Sweep parameters of every kind the robustness study varies (string, integer, preset, drives), and
sweep cases: the same draws at every case, each labelled, part of the sweep's identity."""

from __future__ import annotations

from dataclasses import replace

import pytest

from nullimpact.description.robot import load_robot
from nullimpact.description.scenario import Scenario, default_scenario, with_values
from nullimpact.errors import ConfigError
from nullimpact.studies.robustness import NOMINAL, hunt_crossley_values, robustness_design
from nullimpact.sweeps.identity import sweep_identity
from nullimpact.sweeps.spec import CASE, Case, apply_parameters, sample_parameters, sweep_from_dict

WALLS = {"wall.angle_deg": {"min": -80.0, "max": -10.0}, "wall.distance": {"min": 0.10, "max": 0.25}}


def test_a_swept_preset_brings_its_values_as_a_scenario_file_does() -> None:
    base = Scenario().to_dict()
    swept = apply_parameters(base, {"sensor.preset": "joint-torque-estimate"})
    assert swept.sensor == with_values(Scenario(), {"sensor.preset": "joint-torque-estimate"}, "test").sensor
    assert swept.sensor.noise_std == 1.0 and swept.sensor.bias == (2.0, 2.0) and swept.sensor.cutoff_hz == 30.0
    # another sensor key of the same sample overrides the preset, whatever the order of the keys
    assert apply_parameters(base, {"sensor.noise_std": 5.0, "sensor.preset": "wrist-ft"}).sensor.noise_std == 5.0
    assert apply_parameters(base, {"sensor.preset": "wrist-ft", "sensor.bias[1]": 3.0}).sensor.bias == (0.1, 3.0)
    with pytest.raises(ConfigError, match=r"sensor.preset = 'bogus': expected one of"):
        apply_parameters(base, {"sensor.preset": "bogus"})


def test_string_and_integer_keys_sweep() -> None:
    base = Scenario().to_dict()
    assert apply_parameters(base, {"wall.model": "hunt-crossley"}).wall.model == "hunt-crossley"
    assert apply_parameters(base, {"sensor.delay": 2}).sensor.delay == 2
    assert apply_parameters(base, {"timing.control_delay": 5.0}).timing.control_delay == 5  # a grid's integral float
    with pytest.raises(ConfigError, match=r"sensor.delay = 2.5: expected an integer"):
        apply_parameters(base, {"sensor.delay": 2.5})
    grid = sweep_from_dict({"sweep": {"sampling": "grid", "parameters": {
        "sensor.delay": {"min": 0, "max": 5, "num": 6}, "wall.model": ["penalty", "hunt-crossley"]}}})
    drawn = sample_parameters(grid)
    assert len(drawn) == 12 and {p["wall.model"] for p in drawn} == {"penalty", "hunt-crossley"}
    assert {apply_parameters(base, p).sensor.delay for p in drawn} == {0, 1, 2, 3, 4, 5}
    # a random range of an integer key draws integers, every one of [min, max]
    ranged = sweep_from_dict({"sweep": {"samples": 200, "parameters": {"timing.control_delay": {"min": 0, "max": 5}}}})
    values = [p["timing.control_delay"] for p in sample_parameters(ranged)]
    assert all(type(x) is int for x in values) and set(values) == {0, 1, 2, 3, 4, 5}
    with pytest.raises(ConfigError, match=r"a range that holds an integer"):
        sweep_from_dict({"sweep": {"parameters": {"sensor.delay": {"min": 0.2, "max": 0.7}}}})


def test_drives_sweep_on_a_spatial_arm_and_are_refused_on_a_planar_one() -> None:
    panda = default_scenario(load_robot("panda")).to_dict()
    ideal = apply_parameters(panda, {"limits.drives": "ideal"}).limits
    assert ideal.drives == "ideal" and ideal.clip_torques is False  # the clipping follows the drives
    assert apply_parameters(panda, {"limits.drives": "datasheet"}).limits.clip_torques is True
    with pytest.raises(ConfigError, match=r"no key 'drives' in \[limits\]; it is a spatial arm's key"):
        apply_parameters(Scenario().to_dict(), {"limits.drives": "datasheet"})


def test_cases_run_the_same_draws_labelled() -> None:
    spec = sweep_from_dict({"sweep": {"samples": 4, "seed": 3, "parameters": WALLS,
                                      "cases": {"nominal": {}, "mu": {"wall.friction": 0.5}}}})
    plain = sample_parameters(replace(spec, cases=()))
    drawn = sample_parameters(spec)
    assert len(drawn) == 8
    assert [p[CASE] for p in drawn] == ["nominal"] * 4 + ["mu"] * 4
    for i in range(4):  # sample c·N + i is draw i at case c
        assert {k: drawn[i][k] for k in WALLS} == {k: drawn[4 + i][k] for k in WALLS} == plain[i]
    sc = apply_parameters(spec.base.to_dict(), drawn[5])
    assert sc.wall.friction == 0.5
    assert apply_parameters(spec.base.to_dict(), drawn[1]).digest() == apply_parameters(spec.base.to_dict(), plain[1]).digest()
    # the cases are part of what the sweep is (a resume with other cases is refused), and absent without them
    identity = sweep_identity(spec, 8)
    assert identity["cases"] == [["nominal", {}], ["mu", {"wall.friction": 0.5}]]
    assert "cases" not in sweep_identity(replace(spec, cases=()), 4)


@pytest.mark.parametrize(("cases", "match"), [
    ({}, r"a non-empty table"),
    ({"a": {"wall.distance": 0.2}}, r"also in sweep.parameters"),
    ({"a": {"strategy": "none"}}, r"not strategy or case"),
    ({"a": 0.5}, r'a table of "section.key" = value'),
    ({"a": {"wall.nonsense": 1.0}}, r"unknown sweep parameter 'wall.nonsense'"),
    ({"a": {"wall.friction": -1.0}}, r"wall.friction = -1"),
])
def test_bad_cases_name_the_key(cases: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        sweep_from_dict({"sweep": {"samples": 2, "parameters": WALLS, "cases": cases}}, source="sw.toml")


def test_repeated_case_labels_are_refused() -> None:
    spec = sweep_from_dict({"sweep": {"samples": 2, "parameters": WALLS}})
    with pytest.raises(ConfigError, match=r"sweep.cases\[1\] = 'a' repeats"):
        replace(spec, cases=(Case("a"), Case("a", (("wall.friction", 0.2),))))


def test_robustness_design_cases_are_distinct_scenarios() -> None:
    design = robustness_design(2)
    base = design.spec.base.to_dict()
    digests = [apply_parameters(base, dict(c.values)).digest() for c in design.spec.cases]
    assert len(set(digests)) == len(digests) and design.spec.cases[0] == Case(NOMINAL)
    for axis in design.axes:  # every value names a case; a value equal to the nominal point is the nominal case
        assert len(axis.values) == len(axis.cases) and set(axis.cases) <= {c.label for c in design.spec.cases}
    friction = next(a for a in design.axes if a.name == "friction")
    assert friction.cases[0] == NOMINAL and friction.named([0.5, 1.0]) == "μ = 0.5 and 1"
    assert "drives" not in {a.name for a in design.axes}  # planar: no datasheet
    spatial = robustness_design(2, base=default_scenario(load_robot("panda")))
    drives = next(a for a in spatial.axes if a.name == "drives")
    # the ideal world: ideal drives, though a spatial arm's default drives are the datasheet's
    assert spatial.spec.base.limits.drives == "ideal" and not spatial.spec.base.limits.clip_torques
    assert drives.cases == (NOMINAL, "drives=datasheet")


def test_hunt_crossley_wall_matches_the_linear_one_at_the_nominal_penetration() -> None:
    hc = hunt_crossley_values(2.0e5)
    delta = 1e-3
    assert hc["wall.stiffness"] * delta ** hc["wall.hc_exponent"] == pytest.approx(2.0e5 * delta)  # 200 N at 1 mm
    assert hc["wall.hc_damping"] == pytest.approx(1.5 * 0.2 * hc["wall.stiffness"])

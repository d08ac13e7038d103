"""Bad `[wall]` body-region and `[safety]` input: one line naming the key, the value and why.

Through the scenario loader and through `nullimpact run --config` (exit code 2, no traceback,
nothing written).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from nullimpact.commands.cli import main
from nullimpact.description.body_model import SHIPPED
from nullimpact.description.scenario import load_scenario, scenario_from_dict
from nullimpact.errors import ConfigError


def _model_file(tmp_path: Path, old: str, new: str) -> Path:
    """The shipped body model with `old` replaced by `new` (once)."""
    text = SHIPPED.read_text(encoding="utf-8")
    assert old in text
    out = tmp_path / "model.toml"
    out.write_text(text.replace(old, new, 1), encoding="utf-8")
    return out


CASES = [
    ({"wall": {"model": "body"}}, r"wall\.region = '': expected a body region"),
    ({"wall": {"model": "body", "region": "elbow"}}, r"wall\.region = 'elbow': no such region .*known: skull and forehead"),
    ({"wall": {"region": "chest"}}, r"wall\.region = 'chest': expected \"\" with wall\.model = \"penalty\""),
    ({"wall": {"model": "body", "region": "chest", "damping": 5.0}}, r"wall\.damping = 5\.0: expected 0 with wall\.model = \"body\""),
    ({"safety": {"mode": "limit"}}, r"safety\.region = '': expected a body region with safety\.mode = \"limit\""),
    ({"safety": {"mode": "limit", "region": "face"}}, r"safety\.region = 'face': expected a region where transient contact is "
                                                      r"permitted \(ISO/TS 15066 allows none for the skull, forehead and face"),
    ({"wall": {"model": "body", "region": "Skull-and-forehead"}, "safety": {"mode": "limit"}},
     r"safety\.region = 'skull and forehead': expected a region where transient contact is permitted"),
    ({"safety": {"cone_deg": 0.0}}, r"safety\.cone_deg = 0\.0: expected a finite number > 0 and < 90 degrees"),
    ({"safety": {"cone_deg": 90.0}}, r"safety\.cone_deg = 90\.0: expected a finite number > 0 and < 90 degrees"),
    ({"safety": {"cone_deg": -5}}, r"safety\.cone_deg = -5: expected a finite number > 0 and < 90"),
    ({"safety": {"margin": 1.0}}, r"safety\.margin = 1\.0: expected a finite number >= 0 and < 1"),
    ({"safety": {"mode": "fast"}}, r"safety\.mode = 'fast': expected one of 'off', 'limit'"),
    ({"safety": {"region": 3}}, r"safety\.region = 3: expected a string"),
    ({"safety": {"speed": 1}}, r"safety: unknown key 'speed'|safety\.speed"),
]


@pytest.mark.parametrize("data, match", CASES, ids=[m[:40] for _, m in CASES])
def test_bad_safety_input_is_one_line_naming_the_key(data, match):
    with pytest.raises(ConfigError, match=match) as err:
        scenario_from_dict(data, source="s.toml")
    assert "\n" not in str(err.value) and str(err.value).startswith("s.toml: ")


@pytest.mark.parametrize(
    "old, new, match",
    [
        ("stiffness = 75.0", "stiffness = -75.0", r"wall\.body_model: .*regions\[1\]\.stiffness = -75\.0: expected a finite "
                                                   r"number > 0 .*N/mm"),
        ("mass = 0.6", "", r"wall\.body_model: .*regions\[9\]\.mass is missing \(kg"),
        ("force = 140.0", "force = \"140\"", r"wall\.body_model: .*regions\[4\]\.force = '140': expected a finite number"),
    ],
    ids=["negative-k", "missing-mass", "force-string"],
)
def test_a_bad_body_model_file_names_its_key(tmp_path, old, new, match):
    model = _model_file(tmp_path, old, new)
    scenario = tmp_path / "s.toml"
    scenario.write_text(f'[wall]\nmodel = "body"\nregion = "hands and fingers"\nbody_model = "{model.name}"\n')
    with pytest.raises(ConfigError, match=match):
        load_scenario(scenario)


def test_the_cli_refuses_in_one_line_and_writes_nothing(tmp_path, capsys):
    scenario = tmp_path / "s.toml"
    scenario.write_text('[safety]\nmode = "limit"\nregion = "face"\n')
    out = tmp_path / "out"
    code = main(["run", "--config", str(scenario), "--out", str(out), "--no-plot"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err
    assert "safety.region = 'face'" in err and "transient contact is permitted" in err
    assert not out.exists()


def test_a_body_model_path_is_relative_to_the_scenario_file(tmp_path):
    model = _model_file(tmp_path, "mass = 0.6", "mass = 0.7")
    (tmp_path / "sub").mkdir()
    scenario = tmp_path / "sub" / "s.toml"
    scenario.write_text(f'[wall]\nmodel = "body"\nregion = "hands_and_fingers"\nbody_model = "../{model.name}"\n')
    region = load_scenario(scenario).contact_region
    assert region is not None and region.mass == 0.7

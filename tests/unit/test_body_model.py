"""The body model of ISO/TS 15066 Annex A and the two-body permissible speed (issue 27, part 1)."""

from __future__ import annotations

import math

import pytest

from nullimpact.description.body_model import body_model_from_dict, load_body_model
from nullimpact.errors import ConfigError

TWELVE = ("skull and forehead", "face", "neck", "back and shoulders", "chest", "abdomen", "pelvis",
          "upper arms and elbows", "lower arms and wrists", "hands and fingers", "thighs and knees", "lower legs")


def test_the_shipped_model_has_the_twelve_regions_with_the_tables_values():
    model = load_body_model()
    assert tuple(r.name for r in model.regions) == TWELVE
    hand, chest, arm = (model.region(n) for n in ("hands and fingers", "chest", "lower arms and wrists"))
    # the figures the issue quotes from Tables A.2/A.3: k (N/mm), m_H (kg), F quasi-static (N)
    assert (hand.stiffness, hand.mass, hand.force) == (75.0, 0.6, 140.0)
    assert (chest.stiffness, chest.mass, chest.force) == (25.0, 40.0, 140.0)
    assert (arm.stiffness, arm.mass, arm.force) == (40.0, 2.0, 160.0)
    assert sum(len(r.areas) for r in model.regions) == 25  # the areas the open sources list (of the 29)
    for r in model.regions:
        assert (r.transient_force is None) == (r.name in ("skull and forehead", "face"))


@pytest.mark.parametrize("spelling", ["Hands and Fingers", "hands-and-fingers", "HANDS_AND_FINGERS", " hands  and fingers "])
def test_region_names_match_case_insensitively_with_hyphens_or_underscores(spelling):
    assert load_body_model().region(spelling).name == "hands and fingers"


def test_the_permissible_speed_is_where_the_two_body_energy_reaches_the_transient_limit():
    """½ μ v² = F²/(2k) at v = v_max and F = 2 F_qs: computed here from the energy balance, not from
    the module's formula, for a light and a heavy robot and an infinitely heavy one (μ = m_H)."""
    hand = load_body_model().region("hands and fingers")
    k = 75.0e3  # N/m
    for m_robot in (2.0, 15.0, math.inf):
        mu = 1.0 / (1.0 / 0.6 + (0.0 if math.isinf(m_robot) else 1.0 / m_robot))
        energy = (2 * 140.0) ** 2 / (2 * k)  # J at the transient limit
        v_energy = math.sqrt(2 * energy / mu)
        assert hand.permissible_speed(m_robot) == pytest.approx(v_energy, rel=1e-12)
        assert hand.peak_force(m_robot, v_energy) == pytest.approx(280.0, rel=1e-12)
    # a lighter robot may go faster; no robot may hit a face in transient contact
    light, heavy = hand.permissible_speed(2.0), hand.permissible_speed(15.0)
    assert light is not None and heavy is not None and light > heavy
    assert load_body_model().region("face").permissible_speed(2.0) is None


@pytest.mark.parametrize("data, match", [
    ({"regions": []}, r"regions = \[\]: expected a non-empty array"),
    ({"regions": [{"name": "hand", "stiffness": 75.0, "mass": 0.6}]}, r"regions\[0\]\.force is missing \(N\)"),
    ({"regions": [{"name": "hand", "stiffness": -1.0, "mass": 0.6, "force": 140.0}]}, r"regions\[0\]\.stiffness = -1\.0: .*N/mm"),
    ({"regions": [{"name": "hand", "stiffness": 75.0, "mass": 0.6, "force": 140.0, "spring": 1}]}, r"spring"),
    ({"regions": [{"name": "hand", "stiffness": 75.0, "mass": 0.6, "force": 140.0,
                   "areas": [{"name": "palm", "pressure": 0}]}]}, r"regions\[0\]\.areas\[0\]\.pressure = 0: .*N/cm²"),
    ({"regions": [{"name": "hand", "stiffness": 75.0, "mass": 0.6, "force": 140.0},
                  {"name": "Hand", "stiffness": 75.0, "mass": 0.6, "force": 140.0}]}, r"regions\[1\]\.name = 'Hand'"),
])
def test_a_user_body_model_is_validated_key_by_key(data, match):
    with pytest.raises(ConfigError, match=match) as err:
        body_model_from_dict(data, "mine.toml")
    assert str(err.value).startswith("mine.toml") and "\n" not in str(err.value)


def test_an_unknown_region_names_the_known_ones():
    with pytest.raises(ConfigError, match=r"safety.region = 'elbow': no such region .*hands and fingers"):
        load_body_model().region("elbow", "safety.region")


def test_a_user_file_in_the_shipped_format_loads(tmp_path):
    path = tmp_path / "koros.toml"
    path.write_text('name = "mine"\n[[regions]]\nname = "hands and fingers"\nstiffness = 75.0\nmass = 0.6\n'
                    'force = 510.0\n', encoding="utf-8")
    model = load_body_model(path)
    assert model.region("hands and fingers").transient_force == 1020.0

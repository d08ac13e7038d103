"""A sweep's identity compares equal to itself read back from sweep.json (tuples are lists in JSON)."""

from __future__ import annotations

import json

from nullimpact.description.robot import load_robot
from nullimpact.description.scenario import default_scenario
from nullimpact.studies.unknown_wall import unknown_wall_spec
from nullimpact.sweeps.identity import IDENTITY_FILE, canonical, check_identity, record_identity, sweep_identity


def test_spatial_identity_survives_its_json_round_trip(tmp_path):
    spec = unknown_wall_spec(2, None, default_scenario(load_robot("panda")))
    identity = sweep_identity(spec, 2)
    record_identity(tmp_path, identity)
    assert json.loads((tmp_path / IDENTITY_FILE).read_text(encoding="utf-8")) == identity
    check_identity(tmp_path, identity)  # no SweepMismatch
    check_identity(tmp_path, {**identity, "robot": {**identity["robot"], "gravity": (0.0, 0.0, -9.81)}})


def test_canonical_turns_every_tuple_into_a_list():
    assert canonical({"a": (1, (2.0, "x")), "b": [()]}) == {"a": [1, [2.0, "x"]], "b": [[]]}

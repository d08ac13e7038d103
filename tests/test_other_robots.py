"""Issue 11's other robots: with the stable flow none of them diverges at the paper's gains.

The paper's α = 45° scenario (κ = 30, kn = 50, dt = 1 ms) moved to a start point that every
arm reaches, (0, 0.45) m, with the wall 0.18 m ahead along the paper's normal. With the paper's
flow the 5-link arm diverges at its optimal q0 (ρ·dt = 2.73) and the 6-, 7- and 8-link arms
within 10 ms; the stable flow's rate bound keeps ρ_eff·dt < 0.5 whatever the arm, so each run
must end `ok`, or stop on cond(J M⁻¹ Jᵀ) at the workspace boundary, never `diverged`. A run that
ends `ok` must also have hit the wall (else the test would say nothing about the contact).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from conftest import SPATIAL_TEST_FLAGS
from runtime import load_model
from runtime.experiment.run import run_scenario, use_model
from runtime.experiment.scenario import Gains, Scenario, Trajectory, Wall
from symbolic.manifest import BuildOptions
from symbolic.robot import robot_from_dict

START = np.array([0.0, 0.45])
WALL_AHEAD = 0.18  # m


def _arm(name: str, lengths: list[float], masses: list[float]):
    """Links with the COM at mid-length and the inertia of a slender rod."""
    return robot_from_dict({"name": name, "links": [
        {"length": l, "com": l / 2, "mass": m, "inertia": m * l * l / 12} for l, m in zip(lengths, masses)]})


def _equal_arm(n: int):
    """1 m and 14 kg in all: equal links, masses ∝ n, n − 1, …, 1 from the base."""
    weights = range(n, 0, -1)
    return _arm(f"equal-{n}", [1.0 / n] * n, [14.0 * w / sum(weights) for w in weights])


ROBOTS = {
    "five-link": _arm("five-link", [0.25, 0.2, 0.15, 0.1, 0.08], [2.0, 1.5, 1.0, 0.6, 0.4]),
    **{f"equal-{n}": _equal_arm(n) for n in range(4, 9)},
}


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("other_robots")


@pytest.mark.parametrize("name", list(ROBOTS))
def test_stable_flow_never_diverges_on_other_robots(name, cache):
    spec = ROBOTS[name]
    model = load_model(spec, options=BuildOptions(flags=SPATIAL_TEST_FLAGS), root=cache)  # -O0: seconds of gcc
    use_model(model)
    normal = np.array(Wall().normal)
    statuses = {}
    for strategy in ("normal", "velocity", "velocity+force"):
        sc = Scenario(robot=spec, strategy=strategy, trajectory=Trajectory(start=tuple(START), alpha_deg=45.0),
                      wall=Wall(point=tuple(START - WALL_AHEAD * normal)), gains=replace(Gains(), null_flow="stable"))
        result = run_scenario(sc)
        status = result.raw.status
        statuses[strategy] = status
        assert status in ("ok", "singular"), (name, strategy, status, result.raw.message)
        if status == "singular":  # only where J M⁻¹ Jᵀ itself is ill-conditioned, never on J_a
            assert "cond(J M^-1 J^T)" in result.raw.message, result.raw.message
        else:
            assert result.episodes, (name, strategy, "no impact: the scenario does not reach the wall")
    assert "ok" in statuses.values(), statuses

"""Issue 11's other robots: with the stable flow none of them diverges at the paper's gains.

The paper's α = 45° scenario (κ = 30, kn = 50, dt = 1 ms) moved to a start point that every
arm reaches, (0, 0.45) m, with the wall 0.18 m ahead along the paper's normal. With the paper's
flow the 5-link arm diverges at its optimal q0 (ρ·dt = 2.73) and the 6-, 7- and 8-link arms
within 10 ms; the stable flow's rate bound keeps ρ_eff·dt < β = 0.8 whatever the arm, so each run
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


def test_stable_flow_beyond_its_limit_is_refused_with_the_limit(cache):
    """One joint past STABLE_MAX_JOINTS the library carries the paper flow only, and a scenario
    asking for the stable one gets one ConfigError that names the key, the value and the limit."""
    from runtime.simulate import scenario_theta
    from symbolic.errors import ConfigError
    from symbolic.robot import STABLE_MAX_JOINTS, tapered_arm

    spec = tapered_arm(STABLE_MAX_JOINTS + 1)
    model = load_model(spec, options=BuildOptions(flags=SPATIAL_TEST_FLAGS), root=cache)
    assert "null_paper" in model.library.functions and "null_stable" not in model.library.functions
    sc = Scenario(robot=spec, gains=replace(Gains(), null_flow="stable"))
    with pytest.raises(ConfigError, match=rf"gains\.null_flow = 'stable'.*up to {STABLE_MAX_JOINTS} joints"):
        scenario_theta(model, sc)
    scenario_theta(model, replace(sc, gains=replace(sc.gains, null_flow="paper")))  # the paper flow runs


def test_largest_stable_arm_builds_and_its_flow_matches_the_definition(cache):
    """The planar STABLE_MAX_JOINTS-link arm's library carries the stable flow, and its compiled
    kernels agree with the flow's definition as one inlined graph (CasADi's interpreter)."""
    import casadi as ca

    from symbolic import kdjsd
    from symbolic.functions import NULL_OUTPUTS, _null_outputs, model_kit
    from symbolic.robot import STABLE_MAX_JOINTS, tapered_arm

    spec = tapered_arm(STABLE_MAX_JOINTS)
    model = load_model(spec, options=BuildOptions(flags=SPATIAL_TEST_FLAGS), root=cache)
    kit = model_kit(spec)
    arm = kit.model
    u, kappa, dt = ca.SX.sym("u", 2), ca.SX.sym("kappa"), ca.SX.sym("dt")
    inlined = ca.Function("inlined", [arm.q, arm.qd, u, kappa, dt],
                          _null_outputs(kdjsd.stable_null_terms(arm, kit.dec, u, kappa, dt), arm.n))
    compiled = model.function("null_stable")
    rng = np.random.default_rng(11)
    for _ in range(2):
        q, qd = rng.uniform(-1.0, 1.0, spec.n), rng.uniform(-1.0, 1.0, spec.n)
        args = (q, qd, np.array([0.6, 0.8]), 30.0, 0.01)
        for name, a, b in zip(NULL_OUTPUTS, compiled(*args), inlined(*args)):
            b = np.asarray(b).ravel()
            assert np.all(np.isfinite(b))
            # ~10⁶ operations in another order; entries O(1): 1e-9 relative to the largest entry
            assert np.abs(np.asarray(a).ravel() - b).max() <= 1e-9 * max(np.abs(b).max(), 1e-12), name

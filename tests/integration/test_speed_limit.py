"""The speed-limited approach (`[safety] mode = "limit"`, symbolic/pacing.py).

- The controller's worst reflected mass in the cone is a closed-form lower bound of
  min nᵀ Λ⁻¹ n over the cone: checked against brute-force sampling of the cone (exact in 2-D,
  never above the sampled minimum in 3-D), and equal to vᵀ Λ⁻¹ v as θ → 0.
- A run with the limit on never moves the path faster than the nominal speed, and its measured
  transient peak against the region stays under the region's limit where the nominal run's did not.
- Off, the limit changes nothing: the nominal run's numbers, bit for bit.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from nullimpact.description.scenario import Scenario, with_values
from nullimpact.experiment.parameters import speed_limit_params
from nullimpact.experiment.run import approach, force_norm, run_scenario
from nullimpact.symbolic import pacing


def _bound(m: int) -> ca.Function:
    a, v, cone = ca.SX.sym("a", m, m), ca.SX.sym("v", m), ca.SX.sym("cone")
    return ca.Function("bound", [a, v, cone], [pacing.worst_inverse_mass(a, v, cone)])


def _spd(rng: np.random.Generator, m: int) -> np.ndarray:
    b = rng.normal(size=(m, m))
    return b @ b.T + 0.05 * np.eye(m)


def _cone_samples(v: np.ndarray, cone: float, k: int) -> np.ndarray:
    """Unit vectors on a polar grid of the cone around v (3-D): k angles α × 2k azimuths ψ."""
    w1 = np.cross(v, [1.0, 0.0, 0.0] if abs(v[0]) < 0.9 else [0.0, 1.0, 0.0])
    w1 /= np.linalg.norm(w1)
    w2 = np.cross(v, w1)
    alpha = np.linspace(0.0, cone, k)[:, None]
    psi = np.linspace(0.0, 2 * np.pi, 2 * k, endpoint=False)[None, :]
    n = (np.cos(alpha)[..., None] * v + np.sin(alpha)[..., None]
         * (np.cos(psi)[..., None] * w1 + np.sin(psi)[..., None] * w2))
    return n.reshape(-1, 3)


def test_planar_bound_is_the_exact_minimum_over_the_arc():
    rng = np.random.default_rng(7)
    bound = _bound(2)
    for _ in range(200):
        a = _spd(rng, 2)
        phi = rng.uniform(0, 2 * np.pi)
        v = np.array([np.cos(phi), np.sin(phi)])
        cone = rng.uniform(0.01, 1.5)
        angles = phi + np.linspace(-cone, cone, 200001)
        n = np.stack([np.cos(angles), np.sin(angles)], axis=1)
        sampled = np.einsum("ij,jk,ik->i", n, a, n).min()
        got = float(bound(a, v, cone))
        # the grid's step is 1.5e-5 rad: the sampled minimum is above the true one by at most
        # ½ λ_max (2 step)² ≈ 1e-9 λ_max
        assert sampled - 1e-8 * np.linalg.eigvalsh(a).max() <= got <= sampled * (1 + 1e-12), (got, sampled)


def test_spatial_bound_never_exceeds_the_sampled_minimum():
    rng = np.random.default_rng(11)
    bound = _bound(3)
    tight = []
    for _ in range(100):
        a = _spd(rng, 3)
        v = rng.normal(size=3)
        v /= np.linalg.norm(v)
        cone = rng.uniform(0.05, 1.5)
        n = _cone_samples(v, cone, 120)
        sampled = np.einsum("ij,jk,ik->i", n, a, n).min()
        got = float(bound(a, v, cone))
        assert 0 < got <= sampled * (1 + 1e-12), (got, sampled)
        assert got >= np.linalg.eigvalsh(a).min() * (1 - 1e-9)  # never below the worst direction of all
        tight.append(got / sampled)
    assert np.median(tight) > 0.5  # a bound, not a triviality


@pytest.mark.parametrize("m", [2, 3])
def test_bound_at_a_vanishing_cone_is_the_mass_along_the_path(m):
    rng = np.random.default_rng(3)
    a, v = _spd(rng, m), rng.normal(size=m)
    v /= np.linalg.norm(v)
    assert float(_bound(m)(a, v, 1e-12)) == pytest.approx(v @ a @ v, rel=1e-9)


FAST = {"trajectory.speed": 1.0, "timing.duration": 0.8, "wall.model": "body", "wall.region": "lower legs"}
"""DDArm-II at 1 m/s into a lower leg (60 N/mm, 75 kg, 260 N transient): at the nominal speed the
peak exceeds the limit with no null motion."""


def test_the_limited_approach_stays_under_the_limit_and_the_nominal_one_does_not():
    peaks, speeds = {}, {}
    for mode in ("off", "limit"):
        sc = with_values(Scenario(), {**FAST, "safety.mode": mode, "strategy": "none"}, "test")
        result = run_scenario(sc)
        assert result.raw.status == "ok", result.raw.message
        peaks[mode] = result.episodes[0].peak_force
        path = result.raw.z[:, slice(*result.model.memory_layout.offsets()["path"])]
        speeds[mode] = path[:, 1].max()
        region = sc.contact_region
        assert region is not None and region.transient_force is not None
        limit = region.transient_force
    assert peaks["off"] > limit  # the nominal approach is unsafe for this region
    assert peaks["limit"] <= (1 - Scenario().safety.margin) * limit
    assert speeds["limit"] <= FAST["trajectory.speed"]  # never faster than the nominal speed


def test_the_limited_path_keeps_its_acceleration_and_jerk_bounds():
    sc = with_values(Scenario(), {**FAST, "safety.mode": "limit"}, "test")
    result = run_scenario(sc)
    mem = result.model.memory_layout.offsets()
    path = result.raw.z[:, slice(*mem["path"])]
    bounds = speed_limit_params(sc)
    dt = sc.timing.dt
    accel = np.diff(np.concatenate([[0.0], path[:, 1]])) / dt
    assert np.abs(accel).max() <= bounds["limit_accel"] * (1 + 1e-9)
    jerk = np.diff(np.concatenate([[0.0], path[:, 2]])) / dt
    assert np.abs(jerk).max() <= bounds["limit_jerk"] * (1 + 1e-6)
    # s is the integral of ṡ (trapezoid, exact for the held acceleration)
    s = np.concatenate([[0.0], path[:, 0]])
    v = np.concatenate([[0.0], path[:, 1]])
    np.testing.assert_allclose(np.diff(s), 0.5 * (v[1:] + v[:-1]) * dt, rtol=0, atol=1e-15)


def test_the_limit_off_changes_nothing():
    base = with_values(Scenario(), {"wall.model": "body", "wall.region": "chest", "timing.duration": 0.9}, "test")
    other_region = with_values(base, {"safety.region": "hands and fingers", "safety.cone_deg": 10.0}, "test")
    a, b = run_scenario(base), run_scenario(other_region)
    np.testing.assert_array_equal(a.raw.sub, b.raw.sub)
    np.testing.assert_array_equal(a.raw.ctrl, b.raw.ctrl)


def test_velocity_force_reaches_the_region_sooner_than_none():
    times = {}
    for strategy in ("none", "velocity+force"):
        sc = with_values(Scenario(), {**FAST, "safety.mode": "limit", "strategy": strategy}, "test")
        result = run_scenario(sc)
        reach = approach(result)
        assert reach is not None and force_norm(result).max() > 0
        times[strategy] = reach.time_to_contact
    assert times["velocity+force"] < times["none"], times


def test_cone_is_in_radians_in_the_parameters():
    sc = with_values(Scenario(), {"safety.cone_deg": 30.0}, "test")
    assert speed_limit_params(sc)["cone"] == pytest.approx(math.pi / 6)


def test_mujoco_paces_the_path_as_the_embedded_plant():
    """The MuJoCo plant runs the same generated controller, pacing included: the first peak within
    1% and the logged reference p_d (from each period's paced arc) within 1 µm of the embedded run's."""
    pytest.importorskip("mujoco")
    runs = {plant: run_scenario(with_values(Scenario(), {**FAST, "safety.mode": "limit", "plant": plant}, "test"))
            for plant in ("embedded", "mujoco")}
    peaks = {k: r.episodes[0].peak_force for k, r in runs.items()}
    assert abs(peaks["mujoco"] / peaks["embedded"] - 1) < 0.01, peaks
    cols = slice(*runs["embedded"].model.substep_layout.offsets()["p_d"])
    gap = np.abs(runs["mujoco"].raw.sub[:, cols] - runs["embedded"].raw.sub[:, cols]).max()
    assert gap < 1e-6, gap

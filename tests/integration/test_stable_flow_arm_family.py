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
from hypothesis import HealthCheck, assume, given, settings
from test_properties import robots

from _common import odd_five_link
from conftest import SPATIAL_TEST_FLAGS
from nullimpact import load_model
from nullimpact.build.key import BuildOptions
from nullimpact.description.planar import robot_from_dict
from nullimpact.description.scenario import Gains, Scenario, Trajectory, Wall
from nullimpact.experiment.initial import InitialConfigError, check_reachable
from nullimpact.experiment.run import run_scenario
from nullimpact.loader import remember

pytestmark = pytest.mark.slow

START = np.array([0.0, 0.45])
WALL_AHEAD = 0.18  # m


def _arm(name: str, lengths: list[float], masses: list[float]):
    """Links with the COM at mid-length and the inertia of a slender rod."""
    return robot_from_dict({"name": name, "links": [
        {"length": l, "com": l / 2, "mass": m, "inertia": m * l * l / 12} for l, m in zip(lengths, masses, strict=False)]})


def _equal_arm(n: int):
    """1 m and 14 kg in all: equal links, masses ∝ n, n − 1, …, 1 from the base."""
    weights = range(n, 0, -1)
    return _arm(f"equal-{n}", [1.0 / n] * n, [14.0 * w / sum(weights) for w in weights])


ROBOTS = {
    "five-link": _arm("five-link", [0.25, 0.2, 0.15, 0.1, 0.08], [2.0, 1.5, 1.0, 0.6, 0.4]),
    **{f"equal-{n}": _equal_arm(n) for n in range(4, 9)},
}


def _scenario(spec, strategy: str, start: np.ndarray = START, ahead: float = WALL_AHEAD) -> Scenario:
    """The paper's α = 45° scenario from `start`, the wall `ahead` m away along the paper's normal."""
    normal = np.array(Wall().normal)
    return Scenario(robot=spec, strategy=strategy, trajectory=Trajectory(start=tuple(start), alpha_deg=45.0),
                    wall=Wall(point=tuple(start - ahead * normal)), gains=replace(Gains(), null_flow="stable"))


def _assert_never_diverges(spec, cache, start: np.ndarray = START, ahead: float = WALL_AHEAD) -> dict[str, str]:
    """Run normal, velocity and velocity+force: each ends ok (having hit the wall) or stops on
    cond(J M⁻¹ Jᵀ) at the workspace boundary, never `diverged`. Returns the statuses."""
    model = load_model(spec, options=BuildOptions(flags=SPATIAL_TEST_FLAGS), root=cache)  # -O0: seconds of gcc
    remember(model)
    statuses = {}
    for strategy in ("normal", "velocity", "velocity+force"):
        result = run_scenario(_scenario(spec, strategy, start, ahead))
        status = result.raw.status
        statuses[strategy] = status
        assert status in ("ok", "singular"), (spec, strategy, status, result.raw.message)
        if status == "singular":  # only where J M⁻¹ Jᵀ itself is ill-conditioned, never on J_a
            assert "cond(J M^-1 J^T)" in result.raw.message, result.raw.message
        else:
            assert result.episodes, (spec, strategy, "no impact: the scenario does not reach the wall")
    return statuses


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("other_robots")


@pytest.mark.parametrize("name", list(ROBOTS))
def test_stable_flow_never_diverges_on_other_robots(name, cache):
    statuses = _assert_never_diverges(ROBOTS[name], cache)
    assert "ok" in statuses.values(), statuses


@settings(max_examples=6, deadline=None, derandomize=True,  # the same 6 robots on every CI run
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(spec=robots())
def test_random_robot_never_diverges_with_the_stable_flow(spec, cache):
    """The same for the bounded random robots of the robot property (n = 3..6, links 0.05–1 m,
    0.1–20 kg): start (0, 0.45 reach), the wall 0.18 m ahead (0.18 reach for arms shorter than
    1 m), the 1 m arms' geometry. Each example builds its own library (-O0, ~3 s), so 6 examples
    here, derandomised so CI always sees the same ones; 40 random ones passed when the test was
    written (`max_examples=40` without `derandomize`)."""
    start, ahead = np.array([0.0, 0.45 * spec.reach]), 0.18 * min(spec.reach, 1.0)
    try:
        check_reachable(spec, start)
    except InitialConfigError:  # inside this robot's inner hole: not a start point in its workspace
        assume(False)
    try:
        _assert_never_diverges(spec, cache, start, ahead)
    except InitialConfigError:  # no certified index maximum to start from: not the flow's failure
        assume(False)


def test_stable_flow_stays_slow_and_contractive_after_the_switch(cache):
    """Just after eq. 18 turns u on the 4-link arm the unscaled flow asks for ~1000 rad/s. The
    trust radius keeps the joints' step per period below Δ, and the flow's rate on the manifold,
    with the scale's own variation included, well below the held-torque limit 2: the eigenvalues
    of Ẑ(∂V/∂q)Z by central differences (h = 1e-7 rad: truncation ~h²·|∂³V| ≪ the 0.1 margin)."""
    from nullimpact.symbolic.kdjsd import STABLE_STEP

    spec = ROBOTS["equal-4"]
    model = load_model(spec, options=BuildOptions(flags=SPATIAL_TEST_FLAGS), root=cache)
    remember(model)
    sc = _scenario(spec, "velocity+force")
    res = run_scenario(sc)
    assert res.raw.status == "ok", res.raw.message
    assert res.first_impact_time is not None
    n, dt, k0 = model.n, sc.timing.dt, int(round(res.first_impact_time / sc.timing.dt))
    u_slice = slice(*model.control_layout.offsets()["u"])
    rates = []
    for k in range(k0, k0 + 10):
        x = res.raw.sub[k * model.substeps]
        q, qd, u = x[:n], x[n : 2 * n], res.raw.ctrl[k, u_slice]
        flow = lambda qq: np.ravel(model.stable_null_terms(qq, qd, u, sc.gains.kappa, dt)["flow"])  # noqa: E731
        assert np.linalg.norm(flow(q)) * dt < STABLE_STEP
        Z, M = np.reshape(model.decomposition(q)["Z"], (n, n - 2)), model.mass_matrix(q)
        Zhat = np.linalg.solve(Z.T @ M @ Z, Z.T @ M)
        h = 1e-7
        D = np.column_stack([(flow(q + h * Z[:, j]) - flow(q - h * Z[:, j])) / (2 * h) for j in range(n - 2)])
        rates.append(np.abs(np.linalg.eigvals(Zhat @ D)).max() * dt)
    assert max(rates) < 1.0, rates  # the previous scale reached 2.25 here


def test_stable_flow_rate_is_basis_free_where_the_partition_is_singular(cache):
    """A random start and wall (one of 100 of a sweep): the 4-link arm, `velocity`, runs into a
    fold where cond(J_a) reaches 2e4. The rate that the diagnosis reads for the stable flow must be
    that of the tracked joint velocity V, ρ(Ẑ(∂V/∂q)Z), here by central differences with Ẑ from
    M; the logged ν_d = ẐV adds (∂Ẑ/∂q)V, which made the run `diverged` with "flow too stiff"
    (rate·dt = 47) while V's own rate·dt stayed under 1. The path leaves the workspace (the run
    warns so at its start) and the arm reaches the singularity of J M⁻¹ Jᵀ at t ≈ 1.12 s: the
    run stops `singular` there, or (the `stable` flow, 3 ms later than `stable-exact`'s stop)
    `diverged` as the joint speeds pass 1000 rad/s in the crossing, without the flow to blame.
    Here V's rate is read with ρ held, as the feed-forward differentiates it."""
    from nullimpact.experiment.diagnosis import null_flow_rates
    from nullimpact.studies.unknown_wall import unknown_wall_spec
    from nullimpact.sweeps.spec import apply_parameters

    spec = ROBOTS["equal-4"]
    model = load_model(spec, options=BuildOptions(flags=SPATIAL_TEST_FLAGS), root=cache)
    remember(model)
    base = replace(Scenario(robot=spec), gains=replace(Gains(), null_flow="stable"))
    sample = {"trajectory.alpha_deg": 40.20570363948778, "wall.angle_deg": -15.92874165132784,
              "wall.distance": 0.20803519945090806, "trajectory.start[0]": -0.2263473139849636,
              "trajectory.start[1]": 0.5728024302936015}
    sc = replace(apply_parameters(unknown_wall_spec(1, None, base).base.to_dict(), sample), strategy="velocity")
    res = run_scenario(sc)
    crossing = res.raw.status == "singular" and "between two control samples" in res.raw.message
    assert crossing or (res.raw.status == "diverged" and "too stiff" not in res.raw.message), res.raw.message
    n, dt, N = model.n, sc.timing.dt, model.substeps
    u_slice = slice(*model.control_layout.offsets()["u"])
    cond_ja = res.raw.ctrl[:, model.control_layout.offsets()["cond_ja"][0]]
    k = int(np.argmax(cond_ja))
    assert cond_ja[k] > 1e3  # the partition is near-singular here, J M⁻¹ Jᵀ is not yet
    q, u = res.raw.sub[k * N, :n], res.raw.ctrl[k, u_slice]
    f = model.library["null_terms_stable"]
    Z, M = np.reshape(model.decomposition(q)["Z"], (n, n - 2)), model.mass_matrix(q)
    Zhat = np.linalg.solve(Z.T @ M @ Z, Z.T @ M)
    flow_dot = f.output_names.index("flow_dot")
    D = np.column_stack([np.ravel(f(q, Z[:, j], u, sc.gains.kappa, dt)[flow_dot]) for j in range(n - 2)])
    want = np.abs(np.linalg.eigvals(Zhat @ D)).max()  # V's rate on the manifold, ρ held (basis-free: Ẑ from M)
    got = float(null_flow_rates(model, res.raw, sc.gains.kappa, range(k, k + 1), "stable", dt)[0])
    assert got == pytest.approx(want, rel=1e-9)
    assert got * dt < 1.0
    nu_d_dot = f.output_names.index("nu_d_dot")
    partition = np.column_stack([np.ravel(f(q, Z[:, j], u, sc.gains.kappa, dt)[nu_d_dot]) for j in range(n - 2)])
    assert np.abs(np.linalg.eigvals(partition)).max() * dt > 2.0  # what the old reading blamed


def test_stable_flow_beyond_its_limit_is_refused_with_the_limit(cache):
    """One joint past STABLE_MAX_JOINTS the library carries the paper flow only, and a scenario
    asking for the stable one gets one ConfigError that names the key, the value and the limit."""
    from nullimpact.description.planar import STABLE_MAX_JOINTS, tapered_arm
    from nullimpact.errors import ConfigError
    from nullimpact.experiment.parameters import scenario_theta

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

    from nullimpact.description.planar import STABLE_MAX_JOINTS, tapered_arm
    from nullimpact.symbolic import kdjsd
    from nullimpact.symbolic.functions import NULL_OUTPUTS, _null_outputs, model_kit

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
        for name, a, b in zip(NULL_OUTPUTS, compiled(*args, 1.0), inlined(*args), strict=False):
            b = np.asarray(b).ravel()
            assert np.all(np.isfinite(b))
            # ~10⁶ operations in another order; entries O(1): 1e-9 relative to the largest entry
            assert np.abs(np.asarray(a).ravel() - b).max() <= 1e-9 * max(np.abs(b).max(), 1e-12), name


def test_a_divergence_next_to_a_fold_is_named_and_a_lower_condition_limit_stops_it(cache):
    """A light, short second and fourth link (0.05 m, 0.5 kg; inside the robot property's bounds):
    with `none`, pushed along an unknown wall the arm folds (q₂ → −π) and, with cond(J M⁻¹ Jᵀ)
    still under the limit of 1000, the held-torque loop blows up. The run must say so, with the
    condition number it reached, and the limit it suggests must turn the run into a `singular` stop."""
    from nullimpact.experiment.diagnosis import NEAR_SINGULAR, NEAR_SINGULAR_CONDITION
    from nullimpact.studies.unknown_wall import unknown_wall_spec
    from nullimpact.sweeps.spec import apply_parameters

    spec = odd_five_link()
    model = load_model(spec, options=BuildOptions(flags=SPATIAL_TEST_FLAGS), root=cache)
    remember(model)
    base = replace(Scenario(robot=spec), gains=replace(Gains(), null_flow="stable"))
    sample = {"wall.angle_deg": -47.10203613156811, "wall.distance": 0.20134588342744347,
              "trajectory.alpha_deg": 6.945975404657929}  # its study's sample 18 (seed 2026)
    sc = replace(apply_parameters(unknown_wall_spec(1, None, base).base.to_dict(), sample), strategy="none")
    res = run_scenario(sc)
    assert res.raw.status == "diverged" and res.diagnosis and res.diagnosis.startswith(NEAR_SINGULAR), res.raw.message
    worst = float(res.diagnosis.split("reached ")[1].split(" at")[0])
    t = float(res.diagnosis.split("at t = ")[1].split(" s")[0])
    k = int(np.argmin(np.abs(res.raw.t_ctrl - t)))
    q = res.raw.sub[k * model.substeps, :spec.n]  # the state at that control sample
    assert np.linalg.cond(model.inverse_task_inertia(q)) == pytest.approx(worst, rel=2e-3)  # numpy, 3 digits shown
    assert NEAR_SINGULAR_CONDITION <= worst < sc.limits.max_condition
    stricter = replace(sc, limits=replace(sc.limits, max_condition=0.5 * worst))
    again = run_scenario(stricter)
    assert again.raw.status == "singular" and "cond(J M^-1 J^T)" in again.raw.message, again.raw.message

"""The divergence diagnosis: the null-space gradient flow against the control period.

The claim in runtime/experiment/diagnosis.py: the self-motion follows ν_d = κZᵀ∇m, a mode of rate
ρ = spectral radius of κ(∂(Zᵀ∇m)/∂q)Z, and under a torque held for dt it stays stable
only while ρ·dt < 2. The independent check is the sampled-data loop itself: the
spectral radius of the Jacobian of the generated one-period map x_k → x_{k+1}
(control law + 5 RK4 substeps), by central differences.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from nullimpact.description.scenario import PAPER_SCENARIO, Scenario, scenario_from_dict
from nullimpact.experiment.diagnosis import HELD_INPUT_STABILITY_LIMIT, STIFF_NULL_FLOW, null_flow_rates
from nullimpact.experiment.parameters import initial_memory, scenario_theta
from nullimpact.experiment.run import NullimpactWarning, run_scenario
from nullimpact.reports.summary import run_summary
from nullimpact.symbolic.kdjsd import STABLE_RATE_MARGIN

# sample 23 of `nullimpact study unknown-wall` (seed 2026): the velocity strategy diverges at
# t = 0.219 s while cond(J_a) is below 11; q0 is the IPOPT maximiser, given so no solver runs
DIVERGING = {
    "strategy": "velocity",
    "q0": [1.9463257494531092, 2.5624467577117027, 2.4727205419505474],
    "wall": {"point": [-0.09805639150543412, 0.30694333046116695], "normal": [0.5298699631776458, -0.84807890088253]},
    "trajectory": {"alpha_deg": -7.508613391647309},
    "gains": {"null_flow": "paper"},
}


@pytest.fixture(scope="module")
def diverging():
    sc = scenario_from_dict(DIVERGING, source="test")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NullimpactWarning)
        return sc, run_scenario(sc)


def _period_map_radius(model, theta: np.ndarray, x: np.ndarray, z: np.ndarray, eps: float = 1e-7) -> float:
    """ρ(∂x_{k+1}/∂x_k) by central differences (truncation ~eps², round-off ~1e-16/eps)."""
    cols = []
    for e in np.eye(x.size):
        plus = np.asarray(model.period(x + eps * e, z, theta)[0], float)
        minus = np.asarray(model.period(x - eps * e, z, theta)[0], float)
        cols.append((plus - minus) / (2 * eps))
    return float(np.abs(np.linalg.eigvals(np.column_stack(cols))).max())


def test_a_stiff_null_flow_divergence_is_diagnosed(diverging):
    sc, res = diverging
    assert res.raw.status == "diverged"
    assert res.diagnosis is not None and res.diagnosis.startswith(STIFF_NULL_FLOW)
    assert "cause: " + STIFF_NULL_FLOW in res.raw.message
    summary = run_summary(res)
    assert summary["diagnosis"] == res.diagnosis and summary["status"] == "diverged"


def test_rate_dt_of_two_is_where_the_sampled_loop_loses_stability(model, diverging):
    sc, res = diverging
    raw, n, N, dt = res.raw, model.n, model.substeps, sc.timing.dt
    theta = scenario_theta(model, sc)
    z0 = initial_memory(model, sc)
    periods = range(0, len(raw.t_ctrl) - 3, 3)  # the last periods are already blowing up
    rate_dt = null_flow_rates(model, raw, sc.gains.kappa, periods) * dt
    radius = np.array([
        _period_map_radius(model, theta, raw.sub[k * N, : 2 * n], raw.z[k - 1] if k else z0) for k in periods
    ])
    slow, fast = rate_dt < 0.9 * HELD_INPUT_STABILITY_LIMIT, rate_dt > 1.1 * HELD_INPUT_STABILITY_LIMIT
    assert slow.sum() >= 10 and fast.sum() >= 2, "the run must cross the limit for this test to mean anything"
    assert radius[slow].max() < 1.0, f"unstable below the limit: {radius[slow].max():.4f}"
    assert radius[fast].min() > 1.0, f"stable above the limit: {radius[fast].min():.4f}"
    # quantitatively: the mode's discrete pole is 1 − ρ·dt (the torque held over the period
    # acts like one explicit Euler step of dν/dt = −ρ ν); 10% covers the coupling to the task modes
    assert np.allclose(radius[fast], rate_dt[fast] - 1.0, rtol=0.1), np.c_[rate_dt[fast], radius[fast]]


def test_the_paper_run_stays_below_the_limit(model):
    sc = PAPER_SCENARIO  # α = 45°, velocity+force, the paper's gains and flow
    res = run_scenario(sc)
    rate_dt = null_flow_rates(model, res.raw, sc.gains.kappa, range(0, len(res.raw.t_ctrl), 10)) * sc.timing.dt
    assert res.raw.status == "ok" and res.diagnosis is None
    assert rate_dt.max() < HELD_INPUT_STABILITY_LIMIT


def test_a_kappa_too_high_at_q0_is_warned_and_then_diagnosed(model):
    base = PAPER_SCENARIO
    res = run_scenario(base)
    u = base.initial_index_direction()
    rate_per_kappa = model.null_flow_rate(res.q0, u, 1.0)
    assert model.null_flow_rate(res.q0, u, 2.0) == pytest.approx(2 * rate_per_kappa, rel=1e-12)  # ν_d ∝ κ
    kappa = 1.5 * HELD_INPUT_STABILITY_LIMIT / (rate_per_kappa * base.timing.dt)
    data = base.to_dict()
    data["gains"]["kappa"] = kappa
    data["q0"] = res.q0.tolist()  # the maximiser does not depend on κ
    stiff = scenario_from_dict(data, source="test")
    with pytest.warns(NullimpactWarning, match=r"too stiff for the control period at q0: rate·dt = 3\.00 > 2"):
        res_stiff = run_scenario(stiff)
    assert res_stiff.raw.status == "diverged"
    assert res_stiff.diagnosis is not None
    assert res_stiff.diagnosis.startswith(STIFF_NULL_FLOW)


# sample 314 (velocity+force): diverges 7 ms after the impact with ρ·dt < 2 throughout
AFTER_SWITCH = {
    "strategy": "velocity+force",
    "q0": [-2.5587413569256428, 2.809634298672014, 1.5009995360143673],
    "wall": {"point": [-0.08703830113959977, 0.20397486811921653], "normal": [0.8498540558833392, -0.5270181056649176]},
    "trajectory": {"alpha_deg": -42.217757371574},
    "gains": {"null_flow": "paper"},
}


def test_a_runaway_after_the_force_switch_is_diagnosed(model):
    """eq. 18 turns u by ~140° at the impact; ν_d jumps ~40× and the paper's flow runs away."""
    from nullimpact.experiment.diagnosis import SWITCH_RUNAWAY

    sc = scenario_from_dict(AFTER_SWITCH, source="test")
    res = run_scenario(sc)
    assert res.raw.status == "diverged" and res.diagnosis is not None and res.diagnosis.startswith(SWITCH_RUNAWAY), res.raw.message
    impact = res.first_impact_time
    assert impact is not None and res.raw.t_ctrl[-1] - impact < 0.02  # within 20 ms of the switch
    rate_dt = null_flow_rates(model, res.raw, sc.gains.kappa, range(0, len(res.raw.t_ctrl) - 1)) * sc.timing.dt
    assert rate_dt.max() < HELD_INPUT_STABILITY_LIMIT  # not the stiff-flow failure
    stable = run_scenario(_stable(AFTER_SWITCH))
    assert stable.raw.status == "ok", stable.raw.message


# ---- the stable flow ---------------------------------------------------------------------

PAPER_DIVERGED_FIRST = {5: "normal", 9: "velocity", 15: "normal", 18: "normal", 23: "velocity", 24: "normal",
                        27: "velocity", 31: "normal", 38: "velocity", 40: "velocity", 48: "normal", 50: "normal",
                        52: "normal", 56: "velocity", 58: "normal", 61: "velocity", 65: "normal", 68: "velocity",
                        71: "normal", 78: "normal"}
"""The first 20 samples of `nullimpact study unknown-wall` (seed 2026) where a `paper` run diverged,
with the first strategy that did (diagnosed as a stiff flow)."""


@pytest.fixture(scope="module")
def study_scenarios():
    from nullimpact.studies.unknown_wall import unknown_wall_spec
    from nullimpact.sweeps.runner import plan_runs

    runs = plan_runs(unknown_wall_spec(max(PAPER_DIVERGED_FIRST) + 1))
    return {r["sample"]: r["scenario"] for r in runs if PAPER_DIVERGED_FIRST.get(r["sample"]) == r["strategy"]}


def _stable(data: dict) -> Scenario:
    data = {**data, "gains": {**data.get("gains", {}), "null_flow": "stable"}}
    return scenario_from_dict(data, source="test")


def _free_motion_radii(model, sc: Scenario, res, points: int = 4) -> np.ndarray:
    """Period-map spectral radius at `points` control samples before the first impact."""
    raw, n, N = res.raw, model.n, model.substeps
    theta = scenario_theta(model, sc)
    free = np.flatnonzero(raw.z[:, 2] < 0.5)
    ks = np.linspace(1, free[-1], points).astype(int)
    return np.array([_period_map_radius(model, theta, raw.sub[k * N, : 2 * n], raw.z[k - 1]) for k in ks])


def test_stable_flow_keeps_the_diverging_sample_stable(model):
    sc = _stable(DIVERGING)
    res = run_scenario(sc)
    assert res.raw.status == "ok", res.raw.message
    scale_rate = [model.stable_null_terms(res.raw.sub[k * model.substeps, :3], np.zeros(3), res.raw.ctrl[k, 3:5],
                                          sc.gains.kappa, sc.timing.dt) for k in range(0, len(res.raw.t_ctrl), 25)]
    assert max(o["scale"] * o["rate_bound"] for o in scale_rate) * sc.timing.dt < STABLE_RATE_MARGIN
    assert _free_motion_radii(model, sc, res).max() < 1.0


def test_stable_flow_at_the_samples_where_paper_diverged_first(model, study_scenarios):
    """Every one of them ends ok, and the sampled loop is contractive along the approach
    (the paper's flow crosses ρ·dt = 2 on each of these paths)."""
    worst = {}
    for sample, data in study_scenarios.items():
        sc = _stable(data)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", NullimpactWarning)
            res = run_scenario(sc)
        assert res.raw.status == "ok", (sample, res.raw.message)
        worst[sample] = float(_free_motion_radii(model, sc, res).max())
    assert max(worst.values()) < 1.0, worst

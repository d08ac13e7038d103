"""Closed-loop behaviour of the KD-JSD controller in free space (formulation.md, control law).

Without contact the exact law gives, in continuous time,

    task:  e'' + Kd e' + Kp e = 0,   e = p_d - p   (Kp = 150, Kd = 30 per axis),
    null:  e_nu' + Kn e_nu = 0,      e_nu = nu_d - nu (Kn = 50),

whatever the null-space strategy, and with kappa = 0 (strategy "none") nu' = -Kn nu, so a start
with nu = 0 stays at nu = 0.

The simulation holds the torque over each 1 ms control period (zero-order hold) while the state
evolves, so the achieved accelerations lag the law by up to one period. That perturbs the
closed-loop solutions at O(dt):

  * task: the hold acts like a delay of ~dt/2 on the commanded acceleration, so
    |e_sim - e_exact| ~ (dt/2) max|e'|; we allow 2 dt max|e'| (observed ~0.75 dt max|e'|);
  * null: the per-period decay factor is 1 - Kn dt + O(dt^2) instead of exp(-Kn dt), plus the
    change of nu_d' within a period; we allow Kn dt |e_nu(0)| (observed ~0.4 Kn dt |e_nu(0)|).

Because the bounds are O(dt) estimates, each test also checks that the deviation really is a
discretisation effect: halving dt (theta's dt is a runtime parameter) halves it (ratio in
[0.4, 0.6]; observed 0.49-0.50). A wrong gain, a missing feed-forward term (nu_d', Jdot qd,
Zhat_dot qd) or a coupling of null motion into the task gives a deviation that does not vanish
with dt, and fails both checks.

The log row of period k (log_ctrl, and substep row 0 of log_sub) is computed at the start of
period k, i.e. at t_k = k dt from the state x_k.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from _common import KD, KN, KP, initial_memory, paper_theta

T_END = 0.5
PERTURBATION = np.array([0.03, -0.04, 0.05])  # rad: puts p about 1 cm off p_d(0)
QD0 = np.array([0.3, -0.2, 0.4])  # rad/s: off-trajectory velocity, nu(0) != nu_d(0)


def simulate(model, q, qd, kappa, dt, t_end=T_END):
    """Iterate model.period from Python; return sample times, e, e', nu, nu_d, cond_ja."""
    n = model.n
    theta = paper_theta(model, wall_stiffness=0.0, wall_damping=0.0, kappa=kappa, force_switch=0.0, dt=dt)
    sub, ctl = model.substep_layout.offsets(), model.control_layout.offsets()
    desired = model.function("desired")
    x = np.concatenate([q, qd])
    z = initial_memory(model, [0.0, 1.0])  # u = v = (0, 1), not impacted, t = 0
    out: dict[str, list[Any]] = {key: [] for key in ("t", "e", "edot", "nu", "nu_d", "cond_ja")}
    for k in range(int(round(t_end / dt))):
        t = z[3]
        assert t == pytest.approx(k * dt, abs=1e-12)
        x_next, z_next, log_sub, log_ctrl = model.period(x, z, theta)
        np.testing.assert_array_equal(log_sub[slice(*sub["q"]), 0], x[:n])  # row 0 is the sample
        pdot_d = desired(t, theta)[1]
        out["t"].append(t)
        out["e"].append(log_sub[slice(*sub["p_d"]), 0] - log_sub[slice(*sub["p"]), 0])
        out["edot"].append(pdot_d - model.jacobian(x[:n]) @ x[n:])
        out["nu"].append(log_ctrl[slice(*ctl["nu"])])
        out["nu_d"].append(log_ctrl[slice(*ctl["nu_d"])])
        out["cond_ja"].append(log_ctrl[slice(*ctl["cond_ja"])][0])
        assert not log_sub[slice(*sub["force"]), :].any()  # free space
        x, z = x_next, z_next
    return {key: np.array(val) for key, val in out.items()}


def task_closed_form(t, e0, edot0, kp=KP, kd=KD):
    """Solution of e'' + kd e' + kp e = 0 (overdamped for the paper's gains: roots -6.3, -23.7)."""
    disc = np.sqrt(kd**2 / 4 - kp)
    r1, r2 = -kd / 2 + disc, -kd / 2 - disc
    b = (edot0 - r1 * e0) / (r2 - r1)
    a = e0 - b
    return np.outer(np.exp(r1 * t), a) + np.outer(np.exp(r2 * t), b)


def task_deviation(run):
    exact = task_closed_form(run["t"], run["e"][0], run["edot"][0])
    return np.abs(run["e"] - exact).max()


def null_deviation(run):
    e_nu = (run["nu_d"] - run["nu"])[:, 0]
    return np.abs(e_nu - e_nu[0] * np.exp(-KN * run["t"])).max(), abs(e_nu[0])


@pytest.fixture(scope="module")
def start(q0):
    return q0 + PERTURBATION, QD0


@pytest.fixture(scope="module")
def runs(model, start):
    q, qd = start
    return {
        (kappa, dt): simulate(model, q, qd, kappa, dt) for kappa in (30.0, 0.0) for dt in (1e-3, 5e-4)
    }


@pytest.mark.parametrize("kappa", [30.0, 0.0])
def test_task_error_follows_second_order_closed_form(runs, kappa):
    run, fine = runs[(kappa, 1e-3)], runs[(kappa, 5e-4)]
    assert run["cond_ja"].max() < 1e3  # well away from the KD-JSD singularity throughout
    e_scale = np.abs(run["e"]).max()
    assert e_scale > 5e-3  # the start really is off the trajectory (about 1 cm)
    dev, dev_fine = task_deviation(run), task_deviation(fine)
    tol = 2 * 1e-3 * np.abs(run["edot"]).max()
    print(f"kappa={kappa}: max|e| {e_scale:.2e} m, deviation {dev:.2e} m (tol {tol:.2e}), "
          f"halved dt ratio {dev_fine / dev:.3f}")
    assert dev <= tol
    assert 0.4 <= dev_fine / dev <= 0.6
    # the tolerance discriminates: the closed form for a 10 % wrong stiffness misses by more
    wrong = np.abs(run["e"] - task_closed_form(run["t"], run["e"][0], run["edot"][0], kp=0.9 * KP)).max()
    assert wrong > 2 * tol


def test_null_velocity_error_decays_at_kn(runs):
    run, fine = runs[(30.0, 1e-3)], runs[(30.0, 5e-4)]
    (dev, e0), (dev_fine, _) = null_deviation(run), null_deviation(fine)
    tol = KN * 1e-3 * e0
    print(f"|e_nu(0)| {e0:.3f} rad/s, deviation {dev:.2e} (tol {tol:.2e}), halved dt ratio {dev_fine / dev:.3f}")
    assert e0 > 0.5  # a real initial null-velocity error
    assert np.abs(run["nu_d"]).max() > 0.5  # kappa = 30 does command null motion
    assert dev <= tol
    assert 0.4 <= dev_fine / dev <= 0.6
    e_nu = (run["nu_d"] - run["nu"])[:, 0]
    assert np.abs(e_nu[run["t"] > 0.2]).max() < 1e-2 * e0  # exp(-50 * 0.2) = 5e-5, plus O(dt)


def test_strategy_none_also_decays_nu_at_kn(runs):
    """kappa = 0: nu_d = 0 exactly, so e_nu = -nu and nu decays as exp(-Kn t) from nu(0) != 0."""
    run, fine = runs[(0.0, 1e-3)], runs[(0.0, 5e-4)]
    assert not run["nu_d"].any()
    (dev, e0), (dev_fine, _) = null_deviation(run), null_deviation(fine)
    assert e0 > 0.05
    assert dev <= KN * 1e-3 * e0
    assert 0.4 <= dev_fine / dev <= 0.6


def test_strategy_none_from_zero_null_velocity_stays_at_zero(model, start):
    """Start with nu = Zhat qd = 0 (qd = J# pdot, Zhat J# = 0): with kappa = 0, nu stays ~0.

    The law commands nu' = 0; only the zero-order hold leaks O(dt) null motion during each
    period, which the Kn loop removes at the next sample. Measured max|nu| ~1.2e-4 rad/s at
    dt = 1 ms, i.e. 1e-4 of the same run with kappa = 30 (nu ~ 1.4 rad/s): we allow 1e-3 rad/s,
    and require the leak to halve with dt.
    """
    q, _ = start
    qd = model.decomposition(q)["Jsharp"] @ np.array([0.05, -0.03])
    assert abs(model.function("null_terms")(q, qd, np.array([0.0, 1.0]), 0.0)[0]) < 1e-15
    run = simulate(model, q, qd, 0.0, 1e-3)
    fine = simulate(model, q, qd, 0.0, 5e-4)
    steered = simulate(model, q, qd, 30.0, 1e-3)
    leak, leak_fine = np.abs(run["nu"]).max(), np.abs(fine["nu"]).max()
    print(f"max|nu| {leak:.2e} (dt/2: {leak_fine:.2e}); with kappa=30: {np.abs(steered['nu']).max():.2f}")
    assert leak <= 1e-3
    assert 0.4 <= leak_fine / leak <= 0.6
    assert np.abs(steered["nu"]).max() > 100 * 1e-3  # the same start does move in the null space
    assert task_deviation(run) <= 2 * 1e-3 * np.abs(run["edot"]).max()

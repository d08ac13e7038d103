"""The paper's wall-impact simulation, generated C vs the independent NumPy oracle.

The paper scenario (formulation.md, section 5, alpha = pi/4): start (0, 0.15), v = (cos psi,
sin psi) with psi = 135 deg - 45 deg, 0.4 m/s after a 0.2 s quintic ramp, the paper's gains,
the wall x - y + 0.4 = 0 with K_s = 2e5 N/m and no damping, the eq. 18 force switch on, 1 kHz
control, RK4 with 5 substeps. It runs for 1.5 s from the paper's q(0), once by iterating the
generated `period` from Python and once through `nullimpact.oracle.numpy_reference.simulate`. The tip
reaches the wall at t = 0.725 s, bounces a few times and ends pressing on it. The per-substep
logs [q, qd, p, p_d, F] and the per-period control logs must agree.

Tolerances (normwise: the max |difference| over a window, divided by the max |value| of
the same quantity over the run):

- Before the first contact: 1e-9. The closed loop is smooth and exponentially stable
  (task error poles at -6.3 and -23.7 1/s, null velocity at -50 1/s). The per-step rounding
  differences of the two implementations (~1e-16 relative) are damped, not amplified, so
  they stay far below 1e-9. The observed worst is ~3e-15. Measured sensitivity: a 1e-6
  relative change of kappa or K_n already moves qd by 5e-8 before the contact. A missing
  or mis-signed term moves it by orders of magnitude more.
- From the first contact on: 1e-6. The wall makes the dynamics stiff and non-smooth.
  omega = sqrt(K_s / m_eff) ~ 430 rad/s (m_eff ~ 1.1 kg), so a disagreement is amplified
  by ~omega in velocity. The force has a kink at gap = 0 inside RK4 stages. The eq. 18
  switch and the |F| > 1 N detection are discrete decisions taken on the sampled force. With K_s = 2e5, a
  1e-12 m difference in penetration is already 2e-7 N. Rounding-level differences can
  therefore grow by a few orders of magnitude over the contact episodes (observed: ~3e-12
  relative for the forces, ~4e-13 for qd). 1e-6 leaves a margin of ~1e5 for that growth,
  and it still resolves physics. Measured: a 1e-6 relative change of K_s changes F by
  1.5e-6, and a 0.1 um shift of the wall changes F by 8e-5. Either fails the test.
- The discrete events must be identical: the same substeps in contact, the same control
  samples with |F| > threshold, the same impact flag and switched index direction.

A second, shorter scenario turns the switch off and adds wall damping (D = 50 N s/m). This
covers the other branch of the period logic and the Kelvin–Voigt clip at zero.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from _common import IDEAL_WORLD, initial_memory
from nullimpact import load_model
from nullimpact.description.planar import DDARM_II, PAPER_Q0, tapered_arm
from nullimpact.experiment.initial import optimal_q0
from nullimpact.oracle.numpy_reference import simulate

pytestmark = pytest.mark.slow

PSI = np.deg2rad(135.0 - 45.0)
V = np.array([np.cos(PSI), np.sin(PSI)])
PAPER = dict(
    start=np.array([0.0, 0.15]),
    direction=V,
    speed=0.4,
    ramp_time=0.2,
    kp=np.array([150.0, 150.0]),
    kd=np.array([30.0, 30.0]),
    kn=50.0,
    kappa=30.0,
    wall_point=np.array([-0.4, 0.0]),  # on the line x - y + 0.4 = 0
    wall_normal=np.array([1.0, -1.0]) / np.sqrt(2.0),
    wall_stiffness=2e5,
    wall_damping=0.0,
    threshold=1.0,
    force_switch=1.0,
    dt=1e-3,
)
RTOL_FREE = 1e-9
RTOL_CONTACT = 1e-6


def _run_generated(model, params: dict, x0: np.ndarray, z0: np.ndarray, n_periods: int):
    theta = model.theta(**{**IDEAL_WORLD, "trust_force": params["threshold"], **params})
    x, z = x0.copy(), initial_memory(model, z0[:2])
    subs, ctrls, xs, zs = [], [], [x], [z]
    for _ in range(n_periods):
        x, z, log_sub, log_ctrl = model.period(x, z, theta)
        subs.append(log_sub.T)  # (layout, substeps) -> rows per substep
        ctrls.append(log_ctrl)
        xs.append(x)
        zs.append(z)
    return np.vstack(subs), np.vstack(ctrls), np.array(xs), np.array(zs)


def _compare(model, params: dict, seconds: float, q0=PAPER_Q0):
    n = model.n
    x0 = np.concatenate([q0, np.zeros(n)])
    z0 = np.array([V[0], V[1], 0.0, 0.0])
    periods = int(round(seconds / params["dt"]))
    gen_sub, gen_ctrl, gen_x, gen_z = _run_generated(model, params, x0, z0, periods)
    start = time.perf_counter()
    ref = simulate(model.robot, params, x0, z0, periods, substeps=model.substeps)
    elapsed = time.perf_counter() - start
    return dict(gen_sub=gen_sub, gen_ctrl=gen_ctrl, gen_x=gen_x, gen_z=gen_z, ref=ref, seconds=elapsed,
                params=params)


@pytest.fixture(scope="module")
def model():
    return load_model(DDARM_II)


@pytest.fixture(scope="module")
def paper_run(model):
    return _compare(model, PAPER, 1.5)


@pytest.fixture(scope="module")
def damped_run(model):
    return _compare(model, dict(PAPER, force_switch=0.0, wall_damping=50.0), 0.9)


def _check_logs(model, run, label: str) -> dict:
    """Compare the substep logs block by block, before and after the first contact."""
    gen, ref = run["gen_sub"], run["ref"].log_sub
    assert gen.shape == ref.shape == (len(run["ref"].t_sub), model.substep_layout.size)
    blocks = model.substep_layout.offsets()
    fa, fb = blocks["force"]
    in_contact_gen = np.any(gen[:, fa:fb] != 0.0, axis=1)
    in_contact_ref = np.any(ref[:, fa:fb] != 0.0, axis=1)
    np.testing.assert_array_equal(in_contact_gen, in_contact_ref, err_msg=f"{label}: contact substeps differ")
    assert in_contact_ref.any(), f"{label}: the arm never reached the wall"
    # the force sensor reads the state at the control sample = the first substep of a period
    sampled = slice(0, None, model.substeps)
    threshold = run["params"]["threshold"]
    hit_gen = np.linalg.norm(gen[sampled, fa:fb], axis=1) > threshold
    hit_ref = np.linalg.norm(ref[sampled, fa:fb], axis=1) > threshold
    np.testing.assert_array_equal(hit_gen, hit_ref, err_msg=f"{label}: impact detections differ")
    first = int(np.argmax(in_contact_ref))
    worst = {}
    for name, (a, b) in blocks.items():
        scale = max(np.abs(ref[:, a:b]).max(), 1e-300)
        for window, sl, tol in (("free", slice(0, first), RTOL_FREE), ("contact", slice(first, None), RTOL_CONTACT)):
            err = np.abs(gen[sl, a:b] - ref[sl, a:b]).max() / scale
            worst[(name, window)] = err
            assert err <= tol, (
                f"{label}: {name} differs by {err:.3e} (relative to its max {scale:.3g}) in the {window} "
                f"window (t >= {run['ref'].t_sub[sl][0]:.4f} s), tolerance {tol:g}"
            )
    print(f"\n{label}: first contact at t = {run['ref'].t_sub[first]:.4f} s; NumPy simulate took "
          f"{run['seconds']:.2f} s")
    for (name, window), err in worst.items():
        print(f"  {name:6s} {window:8s} max relative difference {err:.2e}")
    return dict(first=first, worst=worst)


def _check_control(model, run, label: str, first_period: int) -> None:
    gen, ref = run["gen_ctrl"], run["ref"].log_ctrl
    assert gen.shape == ref.shape
    for name, (a, b) in model.control_layout.offsets().items():
        scale = max(np.abs(ref[:, a:b]).max(), 1e-300)
        for window, sl, tol in (
            ("free", slice(0, first_period), RTOL_FREE),
            ("contact", slice(first_period, None), RTOL_CONTACT),
        ):
            err = np.abs(gen[sl, a:b] - ref[sl, a:b]).max() / scale
            assert err <= tol, f"{label}: control log {name} differs by {err:.3e} in the {window} window"
            print(f"  ctrl {name:9s} {window:8s} max relative difference {err:.2e}")
    # period-boundary states and controller memory
    x_scale = np.abs(run["ref"].x).max(axis=0)
    np.testing.assert_array_less(np.abs(run["gen_x"] - run["ref"].x).max(axis=0), RTOL_CONTACT * x_scale + 1e-300)
    gen_z, ref_z = run["gen_z"], run["ref"].z
    mem = model.memory_layout.offsets()
    ia, t = mem["impacted"][0], mem["t"][0]
    np.testing.assert_array_equal(gen_z[:, ia], ref_z[:, ia], err_msg=f"{label}: impact flags differ")
    np.testing.assert_allclose(gen_z[:, t], ref_z[:, t], rtol=0, atol=1e-12)
    ua, ub = mem["u"]
    np.testing.assert_allclose(gen_z[:, ua:ub], ref_z[:, ua:ub], rtol=0, atol=1e-12)


def test_paper_scenario_matches(model, paper_run):
    res = _check_logs(model, paper_run, "paper scenario (alpha = pi/4, force switch)")
    first_period = res["first"] // model.substeps
    _check_control(model, paper_run, "paper scenario", first_period)
    ref = paper_run["ref"]
    # the scenario is the intended one: p(0) = (0, 0.15), impact near t = 0.725 s, a peak of
    # ~190 N, and after the first impact the index direction is the measured force direction
    np.testing.assert_allclose(ref.log_sub[0, 6:8], [0.0, 0.15], atol=1e-6)
    assert 0.70 < ref.t_sub[res["first"]] < 0.75
    fa, fb = model.substep_layout.offsets()["force"]
    assert 100.0 < np.linalg.norm(ref.log_sub[:, fa:fb], axis=1).max() < 400.0
    np.testing.assert_allclose(ref.z[-1, :2], PAPER["wall_normal"], atol=1e-12)
    assert ref.z[-1, 2] == 1.0


@pytest.fixture(scope="module")
def rough_run(model):
    """A Hunt-Crossley wall as stiff as the paper's at 1 mm (k = K/√δ₀), damped (λ = 1.5 α k,
    α = 0.2 s/m), with Coulomb friction μ = 0.5: the NumPy reference's own law (oracle/numpy_reference.py)."""
    k = 2e5 / np.sqrt(1e-3)
    return _compare(model, dict(PAPER, hc=1.0, hc_exponent=1.5, wall_stiffness=k, hc_damping=0.3 * k,
                                friction=0.5, slip_velocity=0.01), 1.2)


def test_hunt_crossley_wall_with_friction_matches(model, rough_run):
    """The generated plant's wall law (HC + friction, in every RK4 stage) against the reference's."""
    res = _check_logs(model, rough_run, "Hunt-Crossley, mu = 0.5")
    _check_control(model, rough_run, "Hunt-Crossley, mu = 0.5", res["first"] // model.substeps)
    ref = rough_run["ref"]
    blocks = model.substep_layout.offsets()
    f = ref.log_sub[:, slice(*blocks["force"])]
    normal = PAPER["wall_normal"]
    tangential = f - np.outer(f @ normal, normal)
    assert np.abs(tangential).max() > 10.0  # the friction was there, and the comparison saw it
    assert np.all(np.linalg.norm(tangential, axis=1) <= 0.5 * (f @ normal) * (1 + 1e-12) + 1e-12)


def test_damped_no_switch_matches(model, damped_run):
    res = _check_logs(model, damped_run, "no switch, D = 50 N s/m")
    _check_control(model, damped_run, "no switch, D = 50", res["first"] // model.substeps)
    ref = damped_run["ref"]
    np.testing.assert_array_equal(ref.z[:, :2], np.tile(V, (len(ref.z), 1)))  # u never switched
    assert ref.z[-1, 2] == 1.0  # ... although the impact was detected
    # the Kelvin-Voigt clip was active: behind the wall (gap < 0) while separating, with F = 0
    blocks = model.substep_layout.offsets()
    gap = (ref.log_sub[:, slice(*blocks["p"])] - PAPER["wall_point"]) @ PAPER["wall_normal"]
    force_zero = np.all(ref.log_sub[:, slice(*blocks["force"])] == 0.0, axis=1)
    assert np.count_nonzero((gap < 0) & force_zero) >= 3


@pytest.mark.parametrize("n", [4, 8])
def test_longer_chains_match(n):
    """The same comparison for tapered 4- and 8-link arms (1 m, 14 kg), 0.8 s (first contact at 0.725 s) from the index maximiser.

    Same tolerances and event checks as the paper scenario: the articulated-body dynamics, the
    unrolled LDLᵀ and the index from one articulated solve must hold beyond n = 3, where the
    null space has r = n - 2 > 1 dimensions. κ = 10 keeps the 8-link null flow well inside its
    stability bound (ρ·dt ≈ 0.5 at q0 for κ = 10).
    """
    spec = tapered_arm(n)
    model = load_model(spec)
    q0 = optimal_q0(spec, PAPER["start"], V)
    run = _compare(model, dict(PAPER, kappa=10.0), 0.8, q0=q0)
    res = _check_logs(model, run, f"tapered {n}-link arm")
    _check_control(model, run, f"tapered {n}-link arm", res["first"] // model.substeps)

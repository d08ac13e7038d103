"""Torque-free motion away from the wall conserves energy and angular momentum about the base.

With tau = 0, no gravity and no contact (wall_stiffness = 0), the arm is a conservative system:
T = 1/2 qd^T M qd is constant. q_1 is a cyclic coordinate (M does not depend on it) and the
base exerts no moment about the z axis, so the generalized momentum L = (M qd)_1 (the angular
momentum about the base) is constant too.

RK4 with h = dt/substeps = 2e-4 s has local error ~ (h w)^5 per step, w the fastest rate of
change of the state (|qd| <= ~3 rad/s here): (6e-4)^5 ~ 1e-16 per step, ~4e-13 after the 5000
substeps of 1 s, plus ~5000 * eps ~ 1e-12 of accumulated roundoff. We allow 1e-9 relative: two
orders of margin above that bound, and many orders below what an error in M, h or the solve
would produce (a wrong Coriolis term makes the energy drift at O(1) relative within 1 s).
"""

from __future__ import annotations

import numpy as np
import pytest

from _common import DT, paper_theta, unit

RTOL = 1e-9
PERIODS = 1000  # 1 s at dt = 1 ms


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_energy_and_base_momentum_are_conserved(model, seed):
    n = model.n
    rng = np.random.default_rng(seed)
    q = rng.uniform(-np.pi, np.pi, n)
    qd = unit(rng.normal(size=n)) * 1.0  # |qd| = 1 rad/s
    theta = paper_theta(model, wall_stiffness=0.0, wall_damping=0.0, dt=DT)
    tau = np.zeros(n)
    x = np.concatenate([q, qd])
    T0 = model.kinetic_energy(q, qd)
    L0 = (model.mass_matrix(q) @ qd)[0]
    Lscale = np.linalg.norm(model.mass_matrix(q) @ qd)  # L0 itself may be near zero
    qd_max = 0.0
    dT_list: list[float] = []
    dL_list: list[float] = []
    lay = model.substep_layout.offsets()
    for k in range(PERIODS):
        x_next, log = model.rk4_period(x, tau, k * DT, theta)
        # the first substep row is the state at the start of the period, with p = fk(q), F = 0
        np.testing.assert_array_equal(log[slice(*lay["q"]), 0], x[:n])
        np.testing.assert_array_equal(log[slice(*lay["qd"]), 0], x[n:])
        np.testing.assert_allclose(log[slice(*lay["p"]), 0], model.fk(x[:n]), rtol=0, atol=1e-15)
        assert not log[slice(*lay["force"]), :].any()
        x = x_next
        qk, qdk = x[:n], x[n:]
        dT_list.append((model.kinetic_energy(qk, qdk) - T0) / T0)
        dL_list.append(((model.mass_matrix(qk) @ qdk)[0] - L0) / Lscale)
        qd_max = max(qd_max, np.abs(qdk).max())
    dT, dL = np.array(dT_list), np.array(dL_list)
    print(f"seed {seed}: max |dT|/T {np.abs(dT).max():.1e}, max growth {dT.max():.1e}, "
          f"max |dL|/|Mqd| {np.abs(dL).max():.1e}, max |qd| {qd_max:.2f}")
    assert np.abs(x[:n] - q).max() > 0.1, "the arm did not move: vacuous test"
    assert dT.max() <= RTOL, f"kinetic energy grew by {dT.max():.2e} relative"
    assert np.abs(dT).max() <= RTOL, f"kinetic energy changed by {np.abs(dT).max():.2e} relative"
    assert np.abs(dL).max() <= RTOL, f"base angular momentum changed by {np.abs(dL).max():.2e}"

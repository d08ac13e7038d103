"""The planar plant's forward dynamics: the absolute-angle form against the two other exact methods.

`planar_plant` solves A θ̈ = T⁻ᵀ(τ + JᵀF) − h_θ in the absolute link angles (short chains) or runs
the articulated-body algorithm (from ABA_PLANT_FROM links on). Both must give the q̈ of
M q̈ = τ + JᵀF − h with M by the composite-rigid-body algorithm and h by Newton–Euler, which the
NumPy oracle checks independently for n = 3 (test_dynamics_independent.py) and along whole
trajectories for n = 4 and 8 (test_oracle_trajectory.py). Pure CasADi, no build: well under a second.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from nullimpact.description.planar import resolve_robot, tapered_arm
from nullimpact.symbolic.models.interface import spd_solve
from nullimpact.symbolic.models.planar import (
    ABA_PLANT_FROM,
    absolute_angle_dynamics,
    absolute_motion,
    articulated_body,
    bias_torque,
    chain_motion,
    mass_matrix,
    planar_plant,
    tip_jacobian,
)

# The three methods are the same dynamics in different operation orders: they agree to rounding,
# amplified by cond(M) (≤ 1e4 for these arms at random q), so 1e-10 relative leaves room while
# any wrong term (an inertia, a sign, a missing centripetal product) is off by O(1).
RTOL = 1e-10


def _functions(spec):
    n = spec.n
    q, qd, tau, force = ca.SX.sym("q", n), ca.SX.sym("qd", n), ca.SX.sym("tau", n), ca.SX.sym("F", 2)
    motion = chain_motion(spec, q, qd)
    crba = spd_solve(mass_matrix(spec, motion), tau + tip_jacobian(motion).T @ force - bias_torque(spec, q, qd))
    absolute = absolute_motion(spec, q, qd)
    args = [q, qd, tau, force]
    return {
        "crba": ca.Function("crba", args, [crba]),
        "aba": ca.Function("aba", args, [articulated_body(spec, motion, qd, tau, force)]),
        "absolute": ca.Function("absolute", args, [absolute_angle_dynamics(spec, absolute, tau, force)]),
        "tip": ca.Function("tip", [q, qd], [absolute.p - motion.p, absolute.pdot - motion.pdot]),
    }


@pytest.mark.parametrize("n", [3, 5, 8, 9, 12])
def test_absolute_angle_form_matches_crba_and_aba(n):
    spec = resolve_robot(None) if n == 3 else tapered_arm(n)
    f = _functions(spec)
    rng = np.random.default_rng(n)
    for _ in range(20):
        q, qd, tau = rng.uniform(-np.pi, np.pi, n), rng.normal(0, 2, n), rng.normal(0, 20, n)
        force = rng.normal(0, 200, 2)
        want = np.asarray(f["crba"](q, qd, tau, force)).ravel()
        scale = max(1.0, np.abs(want).max())
        for name in ("aba", "absolute"):
            got = np.asarray(f[name](q, qd, tau, force)).ravel()
            assert np.abs(got - want).max() <= RTOL * scale, f"{name}, n = {n}: q̈ = {got} against CRBA {want}"
        dp, dpdot = (np.asarray(v).ravel() for v in f["tip"](q, qd))
        assert np.abs(dp).max() <= 1e-14 * n and np.abs(dpdot).max() <= 1e-13 * n * np.abs(qd).sum()


def test_plant_uses_the_cheaper_method_at_each_size():
    """Below ABA_PLANT_FROM links the absolute form has fewer operations, from there ABA, and
    `planar_plant` builds exactly that one (the same expression graph, so the same count)."""
    for n, method, other in ((ABA_PLANT_FROM - 1, "absolute", "aba"), (ABA_PLANT_FROM, "aba", "absolute")):
        spec = tapered_arm(n)
        f = _functions(spec)
        q, qd, tau, force = ca.SX.sym("q", n), ca.SX.sym("qd", n), ca.SX.sym("tau", n), ca.SX.sym("F", 2)
        qdd, _, _ = planar_plant(spec, q, qd, tau, lambda p, pdot: force)
        plant = ca.Function("plant", [q, qd, tau, force], [qdd])
        assert f[method].n_instructions() < f[other].n_instructions(), (n, method)
        assert plant.n_instructions() == f[method].n_instructions(), (n, method)

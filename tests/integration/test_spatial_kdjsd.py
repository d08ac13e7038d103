"""Spatial KD-JSD: identities, exact derivatives, closed-loop error laws, energy in free motion.

Each robot's CasADi Functions are built once per session (_spatial.robot). Configurations are
sampled uniformly within the joint limits; those with cond(J_a) above a cap are skipped where
Z = P[−J_a⁻¹J_b; I] enters (the planar tests do the same; see test_derivatives.py for the
finite-difference error bound used here).
"""

from __future__ import annotations

import numpy as np
import pytest

from _spatial import ROBOTS, robot

EPS = np.finfo(float).eps
N_CONFIGS = 200
COND_SKIP = 1e3
SEED = 21


@pytest.fixture(scope="module", params=ROBOTS)
def arm(request, tmp_path_factory):
    return robot(request.param, str(tmp_path_factory.getbasetemp()))


def norm(a):
    return np.linalg.norm(np.atleast_2d(a), 2)


def _configs(arm, count=N_CONFIGS, seed=SEED):
    """(q, Z, J#, Zhat, cond_ja) at well-conditioned random q within the limits."""
    rng = np.random.default_rng(seed)
    out: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]] = []
    while len(out) < count:
        q = arm.sample(rng)
        Z, Jsharp, Zhat, cond_ja, _ = arm("kdjsd", q)
        if float(cond_ja) > COND_SKIP:
            continue
        out.append((q, Z, Jsharp, Zhat, float(cond_ja)))
    return out


def test_frobenius_condition_bounds_the_two_norm_condition(arm):
    """cond₂(J_a) ≤ ‖J_a‖_F‖J_a⁻¹‖_F ≤ 3·cond₂(J_a) (the guard's estimate; kdjsd.cond_frobenius)."""
    rng = np.random.default_rng(SEED + 5)
    for _ in range(50):
        q = arm.sample(rng)
        *_, cond_est, Ja = arm("kdjsd", q)
        c2 = np.linalg.cond(Ja)
        assert c2 * (1 - 1e-9) <= float(cond_est) <= 3 * c2 * (1 + 1e-9)


def test_identities(arm):
    """J Z = 0, Ẑ M⁻¹Jᵀ = 0, [J; Ẑ][J#, Z] = I, P-block of Z = I.

    Each residual is relative to the norms of its factors. The factors come from solves with
    J_a (cond ≤ 1e3 here), Λ⁻¹ and ZᵀMZ (via LDLᵀ), so roundoff is ~n·eps times the largest
    of those condition numbers; the bound below is 10·n·eps·cond (≤ ~1e-9 here, printed), and a wrong formula (an
    unweighted pseudo-inverse for Ẑ, a mis-permuted Z) gives O(1).
    """
    n, r = arm.n, arm.n - 3
    task = list(arm.chain.task_joints)
    rest = [i for i in range(n) if i not in task]
    worst: dict[str, float] = {}
    for q, Z, Jsharp, Zhat, cond_ja in _configs(arm):
        _, J, _ = arm("kin", q, np.zeros(n))
        M, _, _ = arm("dyn", q, np.zeros(n))
        Minv_JT = np.linalg.solve(M, J.T)
        cond = max(cond_ja, np.linalg.cond(Z.T @ M @ Z), np.linalg.cond(J @ Minv_JT))
        tol = 10 * n * EPS * cond
        worst["max tol (absolute)"] = max(worst.get("max tol (absolute)", 0.0), tol)
        checks = {
            "J Z = 0": norm(J @ Z) / (norm(J) * norm(Z)),
            "Zhat M^-1 J^T = 0": norm(Zhat @ Minv_JT) / (norm(Zhat) * norm(Minv_JT)),
            "[J; Zhat][J#, Z] = I": norm(np.vstack([J, Zhat]) @ np.hstack([Jsharp, Z]) - np.eye(n))
            / (norm(np.vstack([J, Zhat])) * norm(np.hstack([Jsharp, Z]))),
            "Z rows of the free joints = I": norm(Z[rest] - np.eye(r)),
        }
        for name, value in checks.items():
            assert value <= tol, f"{arm.chain.name} {name}: {value:.2e} > {tol:.1e} at q={q}"
            worst[name] = max(worst.get(name, 0.0), value / tol)
    assert worst["max tol (absolute)"] < 1e-6  # the identities are still a strong check at the worst q
    print(arm.chain.name, "residual/tolerance", {k: f"{v:.1e}" for k, v in worst.items()})


def _central(f, x, d, h):
    return (np.asarray(f(x + h * d)) - np.asarray(f(x - h * d))) / (2 * h)


def test_derivatives_match_finite_differences(arm):
    """∇m, J̇q̇, ν̇_d and Ẑ̇q̇ against central differences (h = 1e-6).

    Error bound (test_derivatives.py): truncation h²/6·|f'''| plus roundoff eps·|f|/h, i.e.
    < 1e-9 of the scale for these smooth expressions; RTOL = 1e-6 leaves three orders of
    margin. Quantities through J_a⁻¹ get 10·(h·cond(J_a))² more (their third derivative grows
    like cond² near the singular set); at cond ≤ 1e3 that is ≤ 1e-5.
    """
    h, rtol = 1e-6, 1e-6
    rng = np.random.default_rng(SEED + 1)
    for q, _, _, _, cond_ja in _configs(arm, count=60, seed=SEED + 2):
        qd = rng.uniform(-1.5, 1.5, arm.n)
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        kappa = 3.0
        d = rng.normal(size=arm.n)
        d /= np.linalg.norm(d)

        m, grad = arm("index", q, u)
        fd = _central(lambda x: arm("index", x, u)[0], q, d, h)
        scale = max(norm(grad), float(np.abs(m)))
        assert abs(float(grad.ravel() @ d) - float(fd)) <= rtol * scale, "grad m"

        _, _, Jdot_qd = arm("kin", q, qd)
        fd = _central(lambda x: arm("kin", x, qd)[1] @ qd, q, qd, h)
        assert norm(Jdot_qd.ravel() - fd.ravel()) <= rtol * max(norm(Jdot_qd), norm(fd), 1.0), "Jdot qd"

        pole = 10 * (h * cond_ja) ** 2
        nu, nu_d, nu_d_dot, zhat_dot_qd = arm("null", q, qd, u, kappa)
        fd = _central(lambda x: arm("null", x, qd, u, kappa)[1], q, qd, h)
        tol = (rtol + pole) * max(norm(nu_d_dot), norm(nu_d), 1.0)
        assert norm(nu_d_dot.ravel() - fd.ravel()) <= tol, f"nu_d_dot (cond {cond_ja:.0f})"

        fd = _central(lambda x: arm("kdjsd", x)[2] @ qd, q, qd, h)
        tol = (rtol + pole) * max(norm(zhat_dot_qd), norm(nu), 1.0)
        assert norm(zhat_dot_qd.ravel() - fd.ravel()) <= tol, f"Zhat_dot qd (cond {cond_ja:.0f})"


def test_closed_loop_error_laws_without_contact(arm):
    """With τ = M q̈* + h + g on the plant M q̈ + h + g = τ: ë + K_d ė + K_p e = 0 and
    ė_ν + K_n e_ν = 0 at every state (spatial.md, "Control law").

    q̈ comes from the plant's forward dynamics (its own LDLᵀ solve), the error terms from
    J, J̇q̇, Ẑ, Ẑ̇q̇ in numpy. The residual is rounding through the plant's solve, of size
    n·eps·cond(M) times the scale of the products it enters (‖J‖‖q̈‖, ‖Ẑ‖‖q̈‖: q̈ carries the
    null motion, which J annihilates only up to rounding); the bound is n·eps·cond(M)
    relative to that scale or the largest term of the law (observed: ≤ 5e-3 of it). An uncompensated g or a missing
    Ẑ̇q̇ term leaves O(1).
    """
    rng = np.random.default_rng(SEED + 3)
    kp, kd, kn = np.array([150.0, 120.0, 180.0]), np.array([30.0, 25.0, 35.0]), 50.0
    worst = [0.0, 0.0]
    for q, _, _, Zhat, _ in _configs(arm, count=100, seed=SEED + 4):
        qd = rng.uniform(-1.0, 1.0, arm.n)
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        kappa = 2.0
        p, J, Jdot_qd = arm("kin", q, qd)
        p = p.ravel()
        p_d = p + rng.normal(scale=0.02, size=3)
        pd_dot, pd_ddot = rng.normal(scale=0.3, size=3), rng.normal(scale=1.0, size=3)
        tau, _ = arm("law", q, qd, u, kappa, kp, kd, kn, p_d, pd_dot, pd_ddot)
        (qdd,) = arm("fd", q, qd, tau, np.zeros(3))
        qdd = qdd.ravel()
        M, _, _ = arm("dyn", q, qd)
        tol = arm.n * EPS * np.linalg.cond(M)

        e, e_dot = p_d - p, pd_dot - J @ qd
        e_ddot = pd_ddot - (J @ qdd + Jdot_qd.ravel())
        terms = [e_ddot, kd * e_dot, kp * e]
        task = norm(sum(terms)) / max(norm(J) * norm(qdd), *(norm(t) for t in terms))

        nu, nu_d, nu_d_dot, zhat_dot_qd = (x.ravel() for x in arm("null", q, qd, u, kappa))
        e_nu = nu_d - nu
        e_nu_dot = nu_d_dot - (Zhat @ qdd + zhat_dot_qd)
        terms = [e_nu_dot, kn * e_nu]
        null = norm(sum(terms)) / max(norm(Zhat) * norm(qdd), *(norm(t) for t in terms))
        assert task <= tol and null <= tol, f"{arm.chain.name}: task {task:.1e}, null {null:.1e} > {tol:.1e}"
        worst = [max(worst[0], task / tol), max(worst[1], null / tol)]
    print(arm.chain.name, f"error-law residual/tolerance: task {worst[0]:.1e}, null {worst[1]:.1e}")


def _energy_drift(arm, q0, qd0, dt, duration):
    """Relative change of T = ½q̇ᵀMq̇ after RK4 with τ = g(q) (gravity compensated, free motion)."""

    def f(x):
        q, qd = x[: arm.n], x[arm.n :]
        _, _, g = arm("dyn", q, qd)
        (qdd,) = arm("fd", q, qd, g, np.zeros(3))
        return np.concatenate([qd, qdd.ravel()])

    def energy(x):
        M, _, _ = arm("dyn", x[: arm.n], x[arm.n :])
        return 0.5 * x[arm.n :] @ M @ x[arm.n :]

    x = np.concatenate([q0, qd0])
    T0 = energy(x)
    for _ in range(round(duration / dt)):
        k1 = f(x)
        k2 = f(x + 0.5 * dt * k1)
        k3 = f(x + 0.5 * dt * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return abs(energy(x) - T0) / T0


def test_energy_is_conserved_with_gravity_compensation(arm):
    """τ = g cancels gravity, so M q̈ + h = 0 and T = ½q̇ᵀMq̇ is a constant of the motion.

    RK4 conserves it up to its own O(dt⁴) error: the drift must be small (< 1e-6 over 0.4 s
    at dt = 4 ms) and shrink ~16x when dt halves (≥ 8x asserted). A model error (an h that is
    not C q̇ of this M, a g that does not match the plant's) drifts at a rate that does not
    shrink with dt.
    """
    rng = np.random.default_rng(SEED + 6)
    q0 = arm.sample(rng, margin=0.3)
    qd0 = rng.uniform(-1.0, 1.0, arm.n)
    coarse = _energy_drift(arm, q0, qd0, 4e-3, 0.4)
    fine = _energy_drift(arm, q0, qd0, 2e-3, 0.4)
    print(arm.chain.name, f"energy drift {coarse:.1e} (dt 4 ms), {fine:.1e} (dt 2 ms)")
    assert coarse < 1e-6
    assert fine < coarse / 8 or fine < 1e-12

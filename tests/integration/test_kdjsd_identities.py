"""Algebraic identities of the KD-JSD decomposition, and the kinematic convention check.

At well-conditioned configurations (cond(J_a) <= 1e4) the identities hold to roundoff. Each
residual is compared with the product of the norms of its factors, so the bound is relative:
the products are sums of n = 3 terms, each exact to a few ulps times the condition of the
solve that produced it (cond(J_a) for Z, cond(Z^T M Z) and cond(Lambda^-1) for Zhat and J#,
all <= 1e4 here), i.e. ~1e4 * 2.2e-16 = 2e-12. A tolerance of 1e-10 leaves 50x margin and is
far below the O(1) residual of any wrong formula (e.g. an unweighted pseudo-inverse in place of
Zhat violates Zhat M^-1 J^T = 0 at order 1).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from _common import unit
from nullimpact.description.planar import DDARM_II

RTOL = 1e-10
COND_SKIP = 1e4
SEED = 11


@pytest.fixture(scope="module")
def configs(model):
    rng = np.random.default_rng(SEED)
    out: list[tuple[np.ndarray, dict[str, Any]]] = []
    while len(out) < 200:
        q = rng.uniform(-np.pi, np.pi, model.n)
        dec = model.decomposition(q)
        if dec["cond_ja"] > COND_SKIP:
            continue
        out.append((q, dec))
    return out


def norm(a):
    return np.linalg.norm(np.atleast_2d(a), 2)


def _rel(residual, *factors):
    return norm(residual) / np.prod([norm(f) for f in factors])


def test_identities(model, configs):
    n, r = model.n, model.n - 2
    worst: dict[str, float] = {}
    for q, dec in configs:
        J, M = model.jacobian(q), model.mass_matrix(q)
        Z = dec["Z"].reshape(n, r)
        Jsharp = dec["Jsharp"].reshape(n, 2)
        Zhat = dec["Zhat"].reshape(r, n)
        Minv_JT = np.linalg.solve(M, J.T)
        checks = {
            "Zhat M^-1 J^T = 0": _rel(Zhat @ Minv_JT, Zhat, Minv_JT),
            "J Z = 0": _rel(J @ Z, J, Z),
            "[J; Zhat][J#, Z] = I": norm(np.vstack([J, Zhat]) @ np.hstack([Jsharp, Z]) - np.eye(n))
            / (norm(np.vstack([J, Zhat])) * norm(np.hstack([Jsharp, Z]))),
            "Z lower block = I": norm(Z[2:] - np.eye(r)),
        }
        for name, value in checks.items():
            assert value <= RTOL, f"{name}: relative residual {value:.2e} at q={q} (cond_ja {dec['cond_ja']:.1e})"
            worst[name] = max(worst.get(name, 0.0), value)
    print({k: f"{v:.1e}" for k, v in worst.items()})


def test_decomposition_matches_its_definition(model, configs):
    """Z, J#, Zhat, Lambda^-1, m and the condition numbers equal their formulas evaluated in numpy."""
    n, r = model.n, model.n - 2
    rng = np.random.default_rng(SEED + 1)
    for q, dec in configs:
        J, M = model.jacobian(q), model.mass_matrix(q)
        Ja, Jb = J[:, :2], J[:, 2:]
        Z = np.vstack([-np.linalg.solve(Ja, Jb), np.eye(r)])
        Linv = J @ np.linalg.solve(M, J.T)
        Jsharp = np.linalg.solve(M, J.T) @ np.linalg.inv(Linv)
        Zhat = np.linalg.solve(Z.T @ M @ Z, Z.T @ M)
        tol = RTOL * dec["cond_ja"]  # the numpy solves are themselves only accurate to cond * eps
        np.testing.assert_allclose(dec["Z"].reshape(n, r), Z, rtol=0, atol=tol * norm(Z))
        np.testing.assert_allclose(dec["Jsharp"].reshape(n, 2), Jsharp, rtol=0, atol=tol * norm(Jsharp))
        np.testing.assert_allclose(dec["Zhat"].reshape(r, n), Zhat, rtol=0, atol=tol * norm(Zhat))
        np.testing.assert_allclose(model.inverse_task_inertia(q), Linv, rtol=0, atol=RTOL * norm(Linv))
        np.testing.assert_allclose(dec["cond_ja"], np.linalg.cond(Ja), rtol=1e-8)
        np.testing.assert_allclose(dec["cond_linv"], np.linalg.cond(Linv), rtol=1e-8)
        u = unit(rng.normal(size=2))
        np.testing.assert_allclose(model.index(q, u), u @ Linv @ u, rtol=RTOL)


def _numpy_mass_matrix(spec, q):
    """M = sum_i m_i Jc_i^T Jc_i + I_i Jw_i^T Jw_i from the planar geometry, independently of CasADi."""
    n = spec.n
    theta = np.cumsum(q)
    M = np.zeros((n, n))
    for i, link in enumerate(spec.links):
        Jc = np.zeros((2, n))
        for j in range(i + 1):  # joint j moves the COM of link i (j <= i)
            # d/dq_j of sum_{k<i} l_k e(theta_k) + h_i e(theta_i), e = (cos, sin); theta_k depends on q_j iff j <= k
            for k in range(j, i + 1):
                arm = link.com if k == i else spec.links[k].length
                Jc[:, j] += arm * np.array([-np.sin(theta[k]), np.cos(theta[k])])
        Jw = np.zeros((1, n))
        Jw[0, : i + 1] = 1.0
        M += link.mass * Jc.T @ Jc + link.inertia * Jw.T @ Jw
    return M


def test_mass_matrix_is_the_planar_chain_inertia(model, configs):
    """M(q) equals the textbook sum, is symmetric positive definite and independent of q_1."""
    for q, _ in configs[:50]:
        M = model.mass_matrix(q)
        np.testing.assert_allclose(M, _numpy_mass_matrix(DDARM_II, q), rtol=0, atol=1e-13 * norm(M))
        np.testing.assert_array_equal(M, M.T)
        assert np.linalg.eigvalsh(M).min() > 0
        shifted = q + np.array([1.234] + [0.0] * (model.n - 1))
        np.testing.assert_allclose(model.mass_matrix(shifted), M, rtol=0, atol=1e-13 * norm(M))


def test_paper_q0_reaches_the_paper_start(model, q0):
    """Convention check of formulation.md: q(0) of the paper gives p(0) = (0, 0.15) m to 1e-6.

    q(0) is printed with 6 decimals (rounding <= 5e-7 rad per joint, which moves p by at most
    ~1e-6 m and in practice ~1e-7 m); any other convention (absolute angles, another base angle,
    swapped links) misses by centimetres or more.
    """
    p = model.fk(q0)
    assert np.max(np.abs(p - np.array([0.0, 0.15]))) < 1e-6, p


def test_ja_singular_set_is_tip_on_link_one_line(model):
    """det J_a = p_1 x p (up to sign): J_a is singular iff the tip lies on the line of link 1.

    J_a = [z x p, z x (p - p_1)] with p_1 the elbow, so det J_a = -(p x p_1). For n = 3 that is
    l2 sin q2 + l3 sin(q2 + q3) = 0, a curve in (q2, q3), *not* the lines q2 = 0 or pi alone
    (formulation.md's "q_2 ~ 0 or pi" holds only with q3 ~ 0 or pi as well). cond_ja must flag
    the true set (>= 1e10: det is then ~1e-17 from rounding of q3) and stay moderate at q2 = 0.
    """
    l1, l2, l3 = (link.length for link in model.robot.links)
    rng = np.random.default_rng(SEED + 2)
    tested = 0
    for _ in range(40):
        q1, q2 = rng.uniform(-np.pi, np.pi, 2)
        if abs(l2 * np.sin(q2)) > l3:  # no solution: link 3 is too short to reach back
            continue
        q3 = np.arcsin(-l2 * np.sin(q2) / l3) - q2
        q = np.array([q1, q2, q3])
        p, p1 = model.fk(q), l1 * np.array([np.cos(q1), np.sin(q1)])
        assert abs(p[0] * p1[1] - p[1] * p1[0]) < 1e-14  # the tip is on link 1's line
        assert model.decomposition(q)["cond_ja"] > 1e10
        tested += 1
    assert tested >= 10
    for q3 in (0.5, -1.0, 2.0):
        assert model.decomposition(np.array([0.3, 0.0, q3]))["cond_ja"] < 1e3

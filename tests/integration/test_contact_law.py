"""The wall law of issue 26 (symbolic/contact.py): regularised Coulomb friction bounded by μφ and
opposing the slip, Hunt–Crossley's dissipated energy against its closed form, and the linear
law with ideal parameters equal to the paper's formula bit for bit.

The friction checks run twice: on the SX law through a `ca.Function`, and on the generated
`contact_force` of the built planar library (conftest `model`) and of the session's Panda
(conftest `panda_model`), where the force's tangential part is compared with the tool's
tangential velocity J q̇ computed from the library's own Jacobian.
"""

from __future__ import annotations

import math
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from nullimpact.description.scenario import Scenario, default_scenario
from nullimpact.experiment.parameters import scenario_theta
from nullimpact.symbolic.contact import WallLaw, friction_force, normal_force, wall_force

ROUNDING = 1e-14
"""Relative slack on |F_t| ≤ μφ: F_t = −μφ·v_t/√(|v_t|² + ε²) is a few multiplications, a sum of
squares and a square root, each rounded to 2⁻⁵³ ≈ 1.1e-16, plus numpy's norm of the result; at
|v_t| ≫ ε the ratio |v_t|/√(|v_t|² + ε²) rounds to 1 itself, so the bound is met only up to
these roundings. 1e-14 is ~90 of them: a law that exceeded μφ by a real amount (a missing ε,
μ|F| with the friction included, 2μφ) exceeds it by far more."""


def _slip_scales(rng: np.random.Generator, count: int) -> np.ndarray:
    """Speeds from 1e-12 to 1e6 m/s (log-uniform): slip far below ε = 1e-4…0.1 m/s, around it, and huge."""
    return 10.0 ** rng.uniform(-12, 6, count)


def _sx_law(m: int) -> ca.Function:
    """(p, ṗ, point, n, K, D, hc, e, λ, μ, ε) → (F, φ, F_t): the law with every parameter a symbol."""
    p, pdot, point, normal = (ca.SX.sym(name, m) for name in ("p", "pdot", "point", "n"))
    params = [ca.SX.sym(name) for name in ("K", "D", "hc", "e", "lam", "mu", "eps")]
    law = WallLaw(*params)
    phi = normal_force(ca.dot(p - point, normal), ca.dot(pdot, normal), law)
    return ca.Function("law", [p, pdot, point, normal, *params],
                       [wall_force(p, pdot, point, normal, law), phi, friction_force(phi, pdot, normal, law)])


RESOLVED = 1e-6
"""v_t = v − (v·n)n is known to ~4·2⁻⁵³·|v| absolute, in the law and here alike: where |v_t| is
below 1e-6·|v| (a motion almost along the normal) its direction and size are rounding, not
physics, and only the bound |F_t| ≤ μφ, which holds for any v_t, is checked. Above it v_t is
known to 1e-10 relative, well inside the 1e-9 of the checks of its direction and size."""


def _check_friction(F_t: np.ndarray, phi: float, mu: float, eps: float, slip: np.ndarray, speed: float,
                    what: str) -> None:
    """|F_t| ≤ μφ; where v_t is resolved (`RESOLVED`), |F_t| = μφ|v_t|/√(|v_t|² + ε²) and F_t
    antiparallel to v_t."""
    ft, vt = float(np.linalg.norm(F_t)), float(np.linalg.norm(slip))
    assert ft <= mu * phi * (1 + ROUNDING), (what, ft, mu * phi)
    if vt <= RESOLVED * speed:
        return
    expected = mu * phi * vt / math.sqrt(vt * vt + eps * eps)
    assert ft == pytest.approx(expected, rel=1e-9, abs=1e-12 * mu * phi + 1e-300), (what, ft, expected)
    if ft > 0 and vt > 0:
        cos = float(F_t @ slip) / (ft * vt)
        assert cos <= -1 + 1e-9, (what, cos)  # opposite to the slip, not merely against it


@pytest.mark.parametrize("m", [2, 3])
def test_sx_friction_is_bounded_by_mu_phi_and_opposes_the_slip(m):
    rng = np.random.default_rng(260 + m)
    count = 3000
    speeds = _slip_scales(rng, count)
    samples = []
    for i in range(count):
        normal = rng.normal(size=m)
        normal /= np.linalg.norm(normal)
        point = rng.normal(size=m)
        gap = rng.uniform(-0.02, 0.005)  # mostly in the wall, some in free space
        tangent = rng.normal(size=m)
        tangent -= (tangent @ normal) * normal
        tangent /= np.linalg.norm(tangent)
        offset = rng.normal(size=m)
        p = point + gap * normal + 0.1 * (offset - (offset @ normal) * normal)  # a point at that gap
        v_n = rng.normal() * rng.choice([0.0, 1e-3, 1.0, 100.0])
        pdot = v_n * normal + speeds[i] * tangent
        if i % 50 == 0:
            pdot = v_n * normal  # no slip at all: F_t = 0, no 0/0
        K, D = 10 ** rng.uniform(3, 7), rng.choice([0.0, 10 ** rng.uniform(0, 4)])
        hc, e, lam = float(rng.integers(0, 2)), rng.uniform(1.0, 2.0), rng.choice([0.0, 10 ** rng.uniform(2, 6)])
        mu, eps = rng.choice([0.0, rng.uniform(0.01, 2.0)]), 10 ** rng.uniform(-4, -1)
        samples.append((gap, p, pdot, point, normal, K, D, hc, e, lam, mu, eps))
    columns = [np.column_stack([np.atleast_1d(x[j]) for x in samples]) for j in range(1, 12)]
    forces, phis, frictions = (np.array(x) for x in _sx_law(m).map(count)(*columns))  # one call for all samples
    worst = 0.0
    for i, (gap, _p, pdot, _point, normal, *_, mu, eps) in enumerate(samples):
        F, phi, F_t = forces[:, i], float(phis[0, i]), frictions[:, i]
        assert phi >= 0 and np.all(np.isfinite(F)), (i, phi, F)
        if gap >= 0:
            assert phi == 0 and not F.any(), "no force, and no friction, off the wall"
        slip = pdot - (pdot @ normal) * normal
        speed = float(np.linalg.norm(pdot))
        _check_friction(F_t, phi, mu, eps, slip, speed, f"sample {i}")
        # friction has no normal part: F·n = φ, up to φ's rounding and F_t's, whose direction
        # is v_t's, known to 4·2⁻⁵³·|v|/|v_t| (see RESOLVED)
        slack = 1e-14 * (phi + float(np.linalg.norm(F_t)) * speed / max(float(np.linalg.norm(slip)), 1e-300))
        assert abs(F @ normal - phi) <= slack, (i, F @ normal, phi)
        np.testing.assert_allclose(F - (F @ normal) * normal, F_t, rtol=0, atol=2 * slack + 1e-300)
        if mu * phi > 0:
            worst = max(worst, float(np.linalg.norm(F_t)) / (mu * phi))
    assert worst > 1 - 1e-12, "the huge slips reach the Coulomb bound (else the sampling missed it)"


def _contact_states(model, sc: Scenario, rng: np.random.Generator, count: int):
    """(q, q̇, θ) with the tool point 0 to 5 mm into a wall through it (θ's wall point moved there),
    at joint speeds from 1e-12 to 1e3 rad/s, some exactly zero and some in J's null space."""
    theta0 = scenario_theta(model, sc)
    offs = model.theta_layout.offsets()
    normal = np.asarray(sc.wall.normal)
    lower = np.maximum(np.asarray(model.robot.lower, float), -np.pi)
    upper = np.minimum(np.asarray(model.robot.upper, float), np.pi)
    speeds = 10.0 ** rng.uniform(-12, 3, count)
    for i in range(count):
        q = rng.uniform(lower, upper)
        direction = rng.normal(size=model.n)
        if i % 7 == 3:  # a self-motion: the tool at rest up to rounding
            J = model.jacobian(q)
            direction = np.linalg.svd(J)[2][-1]
        qd = speeds[i] * direction / np.linalg.norm(direction)
        if i % 25 == 0:
            qd = np.zeros(model.n)
        theta = theta0.copy()
        theta[slice(*offs["wall_point"])] = model.fk(q) + rng.uniform(0.0, 5e-3) * normal
        yield q, qd, theta


@pytest.mark.parametrize("hc", [False, True], ids=["linear", "hunt-crossley"])
@pytest.mark.parametrize("robot", ["planar", "panda"])
def test_generated_contact_force_friction_against_the_tool_velocity(request, robot, hc):
    """The compiled `contact_force` in the wall: F·n is the normal law of the gap and ṗ·n, F's
    tangential part is bounded by μ F·n and antiparallel to the tool's slip (J q̇)_t."""
    model = request.getfixturevalue("model" if robot == "planar" else "panda_model")
    base = Scenario() if robot == "planar" else default_scenario(model.robot)
    wall = replace(base.wall, friction=0.6, slip_velocity=0.005, damping=0.0 if hc else 300.0,
                   model="hunt-crossley" if hc else "penalty", stiffness=2e5 if not hc else 5e7, hc_damping=2e7 if hc else 0.0,
                   hc_exponent=1.5)
    sc = replace(base, wall=wall)
    normal = np.asarray(wall.normal)
    rng = np.random.default_rng(26 + hc + 2 * (robot == "panda"))
    contact_force = model.library["contact_force"]
    seen_bound = 0.0
    count = 0
    for q, qd, theta in _contact_states(model, sc, rng, 400):
        F = np.ravel(contact_force(q, qd, theta))
        assert np.all(np.isfinite(F)), (q, qd, F)
        p, v = model.fk(q), model.jacobian(q) @ qd
        gap = float((p - theta[slice(*model.theta_layout.offsets()["wall_point"])]) @ normal)
        depth, v_n = max(0.0, -gap), float(v @ normal)
        if hc:
            phi = max(0.0, depth**1.5 * (wall.stiffness - wall.hc_damping * v_n))
        else:
            phi = max(0.0, wall.stiffness * depth - wall.damping * v_n)
        F_n = float(F @ normal)
        # F·n against the law evaluated here: the library's p and J q̇ may round differently from
        # its internal ones, and K δ − D ṗ·n cancels near φ = 0, hence the absolute part
        assert F_n == pytest.approx(phi, rel=1e-9, abs=1e-9 * (wall.stiffness * 5e-3 + wall.damping * abs(v_n))), (F_n, phi)
        F_t, slip = F - F_n * normal, v - v_n * normal
        ft = float(np.linalg.norm(F_t))
        assert ft <= wall.friction * F_n * (1 + ROUNDING) + 1e-300, (ft, wall.friction * F_n)
        vt = float(np.linalg.norm(slip))
        resolved = vt > RESOLVED * float(np.linalg.norm(v))  # else v_t is rounding of the library's own J q̇
        expected = wall.friction * F_n * vt / math.sqrt(vt * vt + wall.slip_velocity**2)
        # F_t is extracted here as F − (F·n)n, to ~2·2⁻⁵³·|F|: only a friction above 1e-6·F·n is
        # resolved to the 1e-8 of the checks (smaller ones are covered by the bound alone)
        if resolved and expected > 1e-6 * F_n:
            assert float(F_t @ slip) / (ft * vt) <= -1 + 1e-9
            assert ft == pytest.approx(expected, rel=1e-8)
            count += 1
        if not qd.any():
            assert ft <= 1e-15 * abs(F_n), "no slip, no friction (and no 0/0); 1e-15: numpy's projection F − (F·n)n"
        if F_n > 0:
            seen_bound = max(seen_bound, ft / (wall.friction * F_n))
    assert count > 150 and seen_bound > 1 - 1e-6, (count, seen_bound)


# -- Hunt–Crossley: a 1-DOF impact against the closed form ------------------------------------


def _hc_phi(k: float, lam: float, exponent: float) -> ca.Function:
    """φ(gap, ẋ) of symbolic/contact.py's Hunt–Crossley law (hc = 1, no linear damping, no friction)."""
    gap, speed = ca.SX.sym("gap"), ca.SX.sym("speed")
    law = WallLaw(k, 0.0, 1.0, exponent, lam, 0.0, 0.01)
    return ca.Function("phi", [gap, speed], [normal_force(gap, speed, law)])


def _G(v: float, c: float) -> float:
    """G(v) = ∫₀ᵛ s/(1 + c s) ds = v/c − ln(1 + c v)/c² (log1p: no cancellation error beyond ~1e-16·v/c)."""
    return v / c - math.log1p(c * v) / c**2


def hc_exit_speed(v_in: float, c: float) -> float:
    """The rebound speed of a Hunt–Crossley impact, in closed form.

    In the wall, with penetration δ and δ̇ = v: m v̇ = −k δⁿ (1 + c v), c = λ/k. Dividing by
    δ̇ = v: m v dv/(1 + c v) = −k δⁿ dδ. Over the compression (v: v_in → 0, δ: 0 → δ_max) this
    integrates to m G(v_in) = k δ_max^(n+1)/(n+1); over the restitution (v: 0 → −v_out, δ:
    δ_max → 0) to m G(−v_out) = k δ_max^(n+1)/(n+1). So G(−v_out) = G(v_in): v_out depends on
    c and v_in only, not on m, k or n (the force stays ≥ 0 while c·v_out < 1, no clipping).
    """
    return brentq(lambda w: _G(-w, c) - _G(v_in, c), 0.0, v_in, xtol=1e-15, rtol=1e-15)


def _simulate_impact(mass: float, v_in: float, k: float, lam: float, exponent: float):
    """Free flight from 1 mm off the wall, through the contact, until the gap is 0 again: one
    solve_ivp (DOP853, rtol 1e-12, its own steps; φ is C¹ at the touch for n > 1, C⁰ for n = 1), events at gap = 0 (in and
    out) and at ẋ = 0 (deepest). Returns (v at the touch, v_out, deepest penetration, min φ)."""
    phi = _hc_phi(k, lam, exponent)

    def rhs(_t, y):
        return [y[1], float(phi(y[0], y[1])) / mass]

    def touch(_t, y):
        return y[0]

    def leave(_t, y):
        return y[0]

    def deepest(_t, y):
        return y[1]

    touch.direction = -1.0  # type: ignore[attr-defined]
    leave.terminal, leave.direction = True, 1.0  # type: ignore[attr-defined]
    deepest.direction = 1.0  # type: ignore[attr-defined]
    x0 = 1e-3
    out = solve_ivp(rhs, (0.0, 1.0), [x0, -v_in], method="DOP853", rtol=1e-12, atol=[1e-18, 1e-15],
                    events=[touch, leave, deepest])
    assert out.status == 1 and [len(e) for e in out.t_events] == [1, 1, 1], "in, deepest, out: once each"
    assert out.t_events[0][0] == pytest.approx(x0 / v_in, rel=1e-9), "free flight at v_in"
    forces = [float(phi(x, v)) for x, v in out.y.T]
    return float(out.y_events[0][0][1]), float(out.y_events[1][0][1]), -float(out.y_events[2][0][0]), min(forces)


@pytest.mark.parametrize(
    "mass, v_in, c, exponent, k",
    [
        (1.0, 0.5, 0.02, 1.5, 1e7),  # c·v_in = 0.01: e ≈ 1 − (2/3)c v, a near-elastic bounce
        (2.5, 1.0, 0.3, 1.5, 5e7),  # c·v_in = 0.3
        (0.5, 0.2, 1.0, 1.5, 1e6),  # c·v_in = 0.2
        (1.0, 0.4, 0.5, 1.0, 2e5),  # n = 1: k δ + λ δ δ̇
        (4.0, 0.25, 0.8, 2.0, 1e9),  # n = 2
    ],
)
def test_hunt_crossley_dissipation_matches_the_closed_form(mass, v_in, c, exponent, k):
    """½m(v_in² − v_out²) of the simulated impact within 1% of the closed form (the issue's
    criterion); the integration at rtol 1e-12 is far better than that, measured ~1e-9 and
    asserted to 1e-6 as well. The deepest penetration, which does depend on m, k and n,
    against δ_max = ((n+1) m G(v_in)/k)^(1/(n+1)) to 1e-6 too."""
    lam = c * k
    v_touch, v_out, depth, min_force = _simulate_impact(mass, v_in, k, lam, exponent)
    assert v_touch == pytest.approx(-v_in, rel=1e-9), "no force off the wall"
    v_cf = hc_exit_speed(v_in, c)
    lost_sim = 0.5 * mass * (v_in**2 - v_out**2)
    lost_cf = 0.5 * mass * (v_in**2 - v_cf**2)
    assert lost_cf > 0.005 * 0.5 * mass * v_in**2, "a real loss to compare"
    error = abs(lost_sim - lost_cf) / lost_cf
    assert error < 0.01, (lost_sim, lost_cf, error)
    assert error < 1e-6, (lost_sim, lost_cf, error)
    depth_cf = ((exponent + 1) * mass * _G(v_in, c) / k) ** (1 / (exponent + 1))
    assert depth == pytest.approx(depth_cf, rel=1e-6)
    assert min_force >= 0.0, "the wall pushes, never pulls"
    if c * v_in <= 0.02:  # Marhefka–Orin's small-speed restitution e ≈ 1 − (2/3) c v_in
        assert v_out / v_in == pytest.approx(1 - 2 / 3 * c * v_in, abs=(c * v_in) ** 2)


def test_the_closed_form_knows_a_wrong_law():
    """The comparison can fail: a damping term λ δ̇ (without δⁿ) or a doubled λ loses a different energy."""
    mass, v_in, k, c = 1.0, 0.5, 1e7, 0.3
    v_cf = hc_exit_speed(v_in, c)
    lost_cf = 0.5 * mass * (v_in**2 - v_cf**2)
    _, v_doubled, _, _ = _simulate_impact(mass, v_in, k, 2 * c * k, 1.5)
    assert abs(0.5 * mass * (v_in**2 - v_doubled**2) - lost_cf) / lost_cf > 0.1


# -- the linear law with ideal parameters is the paper's formula ------------------------------


def _paper_wall_force(p, pdot, point, normal, stiffness, damping):
    """The wall as it was before issue 26 (git show 3380273~1:symbolic/contact.py): F = max(0, K δ − D ṗ·n) n while δ > 0."""
    gap = ca.dot(p - point, normal)
    depth = ca.fmax(0, -gap)
    magnitude = ca.fmax(0, stiffness * depth - damping * ca.dot(pdot, normal))
    return ca.if_else(gap < 0, magnitude, 0) * normal


@pytest.mark.parametrize("m", [2, 3])
def test_linear_frictionless_law_is_the_paper_formula_bit_for_bit(m):
    p, pdot, point, normal = (ca.SX.sym(name, m) for name in ("p", "pdot", "point", "n"))
    K, D, e, lam, eps = (ca.SX.sym(name) for name in ("K", "D", "e", "lam", "eps"))
    new = ca.Function("new", [p, pdot, point, normal, K, D, e, lam, eps],
                      [wall_force(p, pdot, point, normal, WallLaw(K, D, 0.0, e, lam, 0.0, eps))])
    old = ca.Function("old", [p, pdot, point, normal, K, D], [_paper_wall_force(p, pdot, point, normal, K, D)])
    rng = np.random.default_rng(7)
    count = 4000
    normal_v = rng.normal(size=(m, count))
    normal_v /= np.linalg.norm(normal_v, axis=0)
    point_v = rng.normal(size=(m, count))
    p_v = point_v + rng.normal(size=(m, count)) * 0.01  # half of them in the wall
    pdot_v = rng.normal(size=(m, count)) * 10.0 ** rng.uniform(-6, 2, count)
    pdot_v[:, ::10] = 0.0  # at rest: the frictionless law must not compute 0·(0/0)
    K_v = 10 ** rng.uniform(2, 8, count)
    D_v = np.where(rng.uniform(size=count) < 0.5, 0.0, 10 ** rng.uniform(0, 5, count))
    want = np.array(old.map(count)(p_v, pdot_v, point_v, normal_v, K_v, D_v))
    got = np.array(new.map(count)(p_v, pdot_v, point_v, normal_v, K_v, D_v, rng.uniform(0.5, 3, count),
                                  rng.uniform(0, 1e6, count), 10 ** rng.uniform(-4, -1, count)))
    assert (want != 0).any(axis=0).sum() > count // 4, "enough samples in the wall"
    assert np.array_equal(got, want), np.flatnonzero((got != want).any(axis=0))[:5]


def test_generated_linear_wall_is_the_paper_formula(model):
    """The compiled planar `contact_force` with the paper's wall (μ = 0, linear, D = 0 and D > 0)
    against max(0, K δ − D ṗ·n) n from the library's own p and J q̇ (1e-12: those are computed
    in other kernels, whose rounding may differ in the last bits)."""
    rng = np.random.default_rng(11)
    for damping in (0.0, 500.0):
        sc = replace(Scenario(), wall=replace(Scenario().wall, damping=damping))
        normal, K = np.asarray(sc.wall.normal), sc.wall.stiffness
        for q, qd, theta in _contact_states(model, sc, rng, 200):
            F = np.ravel(model.library["contact_force"](q, qd, theta))
            point = theta[slice(*model.theta_layout.offsets()["wall_point"])]
            gap = float((model.fk(q) - point) @ normal)
            push = max(0.0, K * max(0.0, -gap) - damping * float((model.jacobian(q) @ qd) @ normal)) if gap < 0 else 0.0
            np.testing.assert_allclose(F, push * normal, rtol=1e-12, atol=1e-12 * K * 5e-3)

"""The stable null-space flow and the basis-free `none` law, against independent numpy algebra.

The generated flow is V = κ I_ref s(ρ̄) V₀ with V₀ = Z(ZᵀMZ)⁻¹Zᵀ∇m. Here V₀ is formed with a
null vector that involves no partition (the 2×2 minors of J), so agreement shows the flow does
not depend on which joints form J_a. The rate bound ρ̄ is compared with the rate of V₀ on the
self-motion manifold by central differences (r = 1: ρ̄ is that rate exactly).
"""

from __future__ import annotations

import math
from typing import cast

import numpy as np
import pytest

from _common import paper_theta, unit
from nullimpact.symbolic.kdjsd import STABLE_KNEE, STABLE_RATE_MARGIN, STABLE_STEP
from nullimpact.vocab import NULL_FLOWS

KAPPA, DT = 30.0, 1e-3
RTOL = 1e-9  # products of ~10 well-conditioned (cond <= 1e3) factors, each exact to ~1e-15
FD_STEP = 1e-6  # central differences: truncation ~1e-12, round-off ~1e-16/1e-6 = 1e-10, relative
FD_RTOL = 1e-6  # ... of quantities whose own scale is O(1): 1e-6 leaves two orders of margin


def minors_null_vector(J: np.ndarray) -> np.ndarray:
    """The null vector of a 2×3 Jacobian from its 2×2 minors (no column is singled out)."""
    return np.array([np.linalg.det(J[:, [1, 2]]), -np.linalg.det(J[:, [0, 2]]), np.linalg.det(J[:, [0, 1]])])


def ascent(model, q: np.ndarray, u: np.ndarray) -> np.ndarray:
    """V₀ = z(zᵀMz)⁻¹zᵀ∇m: steepest ascent of m on the self-motion manifold, metric M."""
    z, M = minors_null_vector(model.jacobian(q)), model.mass_matrix(q)
    return z * (z @ model.index_gradient(q, u)) / (z @ M @ z)


@pytest.fixture(scope="module")
def configs(model):
    rng = np.random.default_rng(7)
    out: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    while len(out) < 30:
        q = rng.uniform(-np.pi, np.pi, 3)
        if model.decomposition(q)["cond_ja"] < 1e3 and np.linalg.cond(model.inverse_task_inertia(q)) < 1e3:
            out.append((q, rng.normal(size=3), unit(rng.normal(size=2))))
    return out


def test_reference_inertia_is_the_stretched_arms_inertia_about_joint_1(model):
    assert model.robot.reference_inertia() == pytest.approx(model.mass_matrix(np.zeros(3))[0, 0], rel=1e-12)


def test_flow_is_the_basis_free_ascent_scaled_by_the_rate_bound(model, configs):
    gain = KAPPA * model.robot.reference_inertia()
    for q, qd, u in configs:
        out = model.stable_null_terms(q, qd, u, KAPPA, DT)
        V0 = ascent(model, q, u)
        assert np.allclose(out["flow"], gain * out["scale"] * V0, rtol=RTOL, atol=RTOL * np.abs(gain * V0).max())
        # rate of V₀ along the manifold: the z-component (M-orthogonal) of ∂V₀/∂q z
        z, M = minors_null_vector(model.jacobian(q)), model.mass_matrix(q)
        dV = (ascent(model, q + FD_STEP * z, u) - ascent(model, q - FD_STEP * z, u)) / (2 * FD_STEP)
        rate = gain * abs(z @ M @ dV) / (z @ M @ z)
        assert out["rate_bound"] == pytest.approx(rate, rel=FD_RTOL)
        s = out["scale"]
        x = out["rate_bound"] * DT / STABLE_RATE_MARGIN
        y = gain * np.linalg.norm(V0) * DT / STABLE_STEP  # V₀ from the minors null vector, not from P
        assert s == pytest.approx((1 + x**STABLE_KNEE + y**STABLE_KNEE) ** (-1 / STABLE_KNEE), rel=RTOL)
        assert s * out["rate_bound"] * DT < STABLE_RATE_MARGIN
        assert np.linalg.norm(out["flow"]) * DT < STABLE_STEP


def test_scale_leaves_a_slow_flow_alone_and_caps_a_fast_one():
    """s from the generated kernels' own formula, as a function of the unscaled rate ρ̄ and speed:
    ≥ 0.99 while ρ̄·dt ≤ 0.36 or speed·dt ≤ 0.045 rad (no needless slowing), the scaled rate
    and step increasing and below β and Δ for any input (the caps), and smooth (finite)."""
    import casadi as ca

    from nullimpact.symbolic.kdjsd import stable_scale

    r, v = ca.SX.sym("r"), ca.SX.sym("v")
    f = ca.Function("s", [r, v], [stable_scale(r**2, v**2, cast("ca.SX", DT))])
    grid = np.geomspace(1e-3, 30.0, 400) / DT  # ρ̄·dt (or speed·dt) from 1e-3 to 30
    for cap, column in ((STABLE_RATE_MARGIN, 0), (STABLE_STEP, 1)):
        s = np.array([float(f(*((x, 0.0) if column == 0 else (0.0, x)))) for x in grid])
        eff = s * grid * DT
        assert s[grid * DT <= 0.45 * cap].min() >= 0.99
        assert np.all(np.diff(eff) > 0) and eff.max() < cap
        assert eff[-1] > cap * (1 - 1e-5)  # the cap is β (Δ) itself, not lower
        huge = 1e8 / DT  # rounding may reach the cap, never pass it
        assert float(f(*((huge, 0.0) if column == 0 else (0.0, huge)))) * huge * DT <= cap * (1 + 1e-15)
    both = float(f(0.45 * STABLE_RATE_MARGIN / DT, 0.45 * STABLE_STEP / DT))
    assert both >= 0.98


def held_rate_flow(out_at_q: dict, out_here: dict, gain: float, caps: np.ndarray | None = None) -> np.ndarray:
    """V at another point with the rate ρ held at its value at q (`out_at_q`) and the speed terms
    of s taken where the flow is (`out_here`): the flow whose derivative the feed-forward is."""
    V0 = np.ravel(out_here["flow"]) / (gain * float(out_here["scale"]))
    x = float(out_at_q["rate_bound"]) * DT / STABLE_RATE_MARGIN
    y = gain * np.linalg.norm(V0) * DT / STABLE_STEP
    total = 1 + x**STABLE_KNEE + y**STABLE_KNEE
    if caps is not None:
        total += np.linalg.norm(gain * V0 / caps) ** STABLE_KNEE
    return gain * total ** (-1 / STABLE_KNEE) * V0


def model_reference_inertia_of(model) -> float:
    """I_ref: the robot's closed form, else M₁₁ at q = 0 (symbolic/kdjsd.py model_reference_inertia)."""
    closed = model.robot.reference_inertia()
    return float(closed) if closed is not None else float(model.mass_matrix(np.zeros(model.n))[0, 0])


def test_time_derivatives_hold_the_rate_over_the_period(model, configs):
    """flow_dot is the exact time derivative of V with the rate bound ρ held at its sampled value
    (its derivative is a third derivative of m); the speed term of s is differentiated. And
    nu_d_dot = Ẑ̇V + ẐV̇ with that V̇. Both against central differences along q̇."""
    gain = KAPPA * model.robot.reference_inertia()
    for q, qd, u in configs:
        out = model.stable_null_terms(q, qd, u, KAPPA, DT)
        plus = model.stable_null_terms(q + FD_STEP * qd, qd, u, KAPPA, DT)
        minus = model.stable_null_terms(q - FD_STEP * qd, qd, u, KAPPA, DT)
        want = (held_rate_flow(out, plus, gain) - held_rate_flow(out, minus, gain)) / (2 * FD_STEP)
        scale = np.abs(want).max() + np.abs(np.ravel(out["flow"])).max()
        assert np.allclose(np.ravel(out["flow_dot"]), want, rtol=0, atol=FD_RTOL * scale)
        zhat = {k: np.reshape(model.decomposition(x)["Zhat"], (1, 3)) for k, x in
                (("+", q + FD_STEP * qd), ("-", q - FD_STEP * qd), ("0", q))}
        flow, flow_dot = np.ravel(out["flow"]), np.ravel(out["flow_dot"])
        want = (zhat["+"] - zhat["-"]) @ flow / (2 * FD_STEP) + zhat["0"] @ flow_dot
        scale = np.abs(want).max() + np.abs(np.ravel(out["nu_d"])).max()
        assert np.allclose(np.ravel(out["nu_d_dot"]), want, rtol=0, atol=FD_RTOL * scale)


def _none_theta(model, flow: str):
    return paper_theta(model, kappa=0.0, null_flow=float(NULL_FLOWS.index(flow)))


def test_none_law_needs_no_partition(model):
    """At a configuration where J_a is exactly singular the basis-free `none` law is finite,
    keeps the task loop (J q̈ = a_p − J̇q̇) and damps the null velocity: Pq̈ = −K_n Pq̇ − PṖq̇."""
    q2 = 0.5  # joint 1, joint 2 and the tip collinear: 0.35 sin(q2) + 0.26 sin(q2 + q3) = 0
    q = np.array([0.2, q2, -q2 - math.asin(0.35 * math.sin(q2) / 0.26)])
    assert model.decomposition(q)["cond_ja"] > 1e12
    qd, u = np.array([0.3, -0.2, 0.5]), np.array([0.0, 1.0])
    theta = _none_theta(model, "stable")
    tau, _ = model.control(q, qd, 0.05, u, theta)
    assert np.all(np.isfinite(tau))
    J, M = model.jacobian(q), model.mass_matrix(q)
    qdd = np.linalg.solve(M, tau - model.bias(q, qd))  # the wall is far: no contact force

    def projector(x):
        Jx, Mx = model.jacobian(x), model.mass_matrix(x)
        Minv_JT = np.linalg.solve(Mx, Jx.T)
        return np.eye(3) - Minv_JT @ np.linalg.solve(Jx @ Minv_JT, Jx)

    P = projector(q)
    Pdot_qd = (projector(q + FD_STEP * qd) - projector(q - FD_STEP * qd)) @ qd / (2 * FD_STEP)
    p_d, pd_dot, pd_ddot = model.function("desired")(0.05, theta)
    a_p = pd_ddot + 30.0 * (pd_dot - J @ qd) + 150.0 * (p_d - model.fk(q))
    assert np.allclose(J @ qdd, a_p - model.jdot_qd(q, qd), rtol=0, atol=1e-9 * np.abs(a_p).max())
    want = -50.0 * P @ qd - P @ Pdot_qd
    assert np.allclose(P @ qdd, want, rtol=0, atol=FD_RTOL * np.abs(want).max())


def test_none_laws_differ_only_by_the_null_velocity(model, q0):
    """With Pq̇ = 0 the basis-free law and eq. 17's ν̇ = −K_nν give the same torque; with ν ≠ 0 they differ."""
    u = np.array([0.0, 1.0])
    J = model.jacobian(q0)
    Jsharp = np.reshape(model.decomposition(q0)["Jsharp"], (3, 2))
    Z = np.reshape(model.decomposition(q0)["Z"], (3, 1))
    range_qd = Jsharp @ np.array([0.2, 0.3])  # Pq̇ = 0
    assert np.abs(J @ Z).max() < 1e-12
    for qd, same in ((range_qd, True), (range_qd + 0.4 * Z[:, 0], False)):
        tau_paper, _ = model.control(q0, qd, 0.05, u, _none_theta(model, "paper"))
        tau_stable, _ = model.control(q0, qd, 0.05, u, _none_theta(model, "stable"))
        gap = np.abs(tau_paper - tau_stable).max() / np.abs(tau_paper).max()
        assert (gap < 1e-12) if same else (gap > 1e-4), (qd, gap)


# ---- any robot: the property the rate bound is for ---------------------------------------

from hypothesis import HealthCheck, assume, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from test_properties import robots  # noqa: E402  (the bounded random robots of the robot property)


def _symbolic(spec):
    """The symbolic model of a planar spec and its KD-JSD decomposition (CasADi interpreter, no C)."""
    from nullimpact.symbolic import kdjsd
    from nullimpact.symbolic.models.planar import build_arm

    arm = build_arm(spec)
    return arm, kdjsd.decompose(arm)


def _rates_at(spec, q: np.ndarray, u: np.ndarray, kappa: float, dt: float) -> dict[str, float]:
    """Rates (1/s) of every flow at q: spectral radius of (∂ν_d/∂q)Z, by the CasADi interpreter
    of the symbolic model (column j = ν̇_d with q̇ = Z e_j; exact for the flows whose ν̇_d is,
    and for `stable` wherever V₀ = 0, since the held term s·V̇₀ is then the whole derivative)."""
    import casadi as ca

    from nullimpact.symbolic import kdjsd

    arm, dec = _symbolic(spec)
    us, ks, dts = ca.SX.sym("u", 2), ca.SX.sym("kappa"), ca.SX.sym("dt")
    flows = [make(arm, dec, us, ks, dts).nu_d_dot for make in kdjsd.NULL_FLOWS.values()]
    f = ca.Function("rates", [arm.q, arm.qd, us, ks, dts], [*flows, dec.Z])
    Z = np.array(f(q, np.zeros(spec.n), u, kappa, dt)[-1])
    out = {}
    for slot, name in enumerate(kdjsd.NULL_FLOWS):
        A = np.column_stack([np.array(f(q, Z[:, j], u, kappa, dt)[slot]).ravel() for j in range(Z.shape[1])])
        out[name] = float(np.abs(np.linalg.eigvals(A)).max())
    return out


def _maximum(spec, kappa: float, angle: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q*, u, p*): the index maximum on the self-motion manifold of a point at 0.55 × reach (IPOPT,
    as for q0 = "optimal"), with u across the radial line (a well-posed maximum)."""
    from nullimpact.errors import NullimpactError
    from nullimpact.experiment.initial import optimal_q0

    point = 0.55 * spec.reach * np.array([math.cos(angle), math.sin(angle)])
    u = np.array([-math.sin(angle), math.cos(angle)])
    try:
        q = optimal_q0(spec, point, u)
    except NullimpactError:  # the point is outside this robot's annulus, or IPOPT did not converge
        assume(False)
    return q, u, point


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(spec=robots(), kappa=st.floats(1.0, 1e4), angle=st.floats(0.0, 2 * math.pi))
def test_random_robot_stable_exact_flow_rate_stays_inside_the_margin(spec, kappa, angle):
    """At the index maximum the `stable-exact` flow's rate times dt stays below β
    (STABLE_RATE_MARGIN) for any bounded robot and any κ, while the paper's flow's rate scales with κ
    without bound (pole 1 − ρ·dt leaves the unit circle past 2). Its bound holds in every null
    direction; the `stable` flow's holds along the flow (the next test)."""
    q, u, _ = _maximum(spec, kappa, angle)
    rates = _rates_at(spec, q, u, kappa, DT)
    assume(all(np.isfinite(r) for r in rates.values()))
    assert rates["stable-exact"] * DT < STABLE_RATE_MARGIN * (1 + 1e-6), rates


PERTURBATION = 0.05  # rad: the start's distance from the maximum along the self-motion manifold
SAMPLED_STEPS = 300


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(spec=robots(), kappa=st.floats(1.0, 1e4), angle=st.floats(0.0, 2 * math.pi), seed=st.integers(0, 2**16))
def test_random_robot_stable_flow_sampled_near_its_maximum_climbs_and_stays(spec, kappa, angle, seed):
    """The `stable` flow's claim, on the sampled flow itself: started 0.05 rad from the index maximum
    along the manifold and held for dt per step (q ← q + dt·V(q), then one Gauss-Newton step back to
    p*), the index never falls below its start (the ascent is monotone: its rate along itself times
    dt stays below β < 2; the arm's velocity is the last step's flow), each step moves the joints
    less than Δ, and the arm stays near the maximum, for any bounded robot and any κ up to 1e4
    (where the paper flow's pole is far outside -1)."""
    import casadi as ca

    from nullimpact.symbolic import kdjsd
    from nullimpact.symbolic.models.interface import impact_index

    q_star, u, p_star = _maximum(spec, kappa, angle)
    arm, dec = _symbolic(spec)
    us = ca.SX.sym("u", 2)
    flow = kdjsd.stable_null_terms(arm, dec, us, ca.SX(kappa), ca.SX(DT)).flow
    assert flow is not None  # a basis-free flow carries V
    f = ca.Function("step", [arm.q, arm.qd, us], [flow, arm.p, arm.J, impact_index(arm, us), kdjsd.null_projector(arm, dec)])
    qd = np.zeros(spec.n)  # the arm's velocity: the last step's flow (the rate bound reads P q̇)

    def step(q, u):
        return f(q, qd, u)

    *_, P = step(q_star, u)
    direction = np.array(P) @ np.random.default_rng(seed).normal(size=spec.n)
    assume(np.linalg.norm(direction) > 1e-6)
    q = q_star + PERTURBATION * direction / np.linalg.norm(direction)
    for _ in range(3):  # onto the manifold p(q) = p*
        _, p, J, *_ = step(q, u)
        q = q - np.linalg.pinv(np.array(J)) @ (np.ravel(p) - p_star)
    m_start = float(step(q, u)[3])
    assume(np.isfinite(m_start))
    for k in range(SAMPLED_STEPS):
        V, *_ = step(q, u)
        move = DT * np.ravel(V)
        qd = np.ravel(V)
        assert np.linalg.norm(move) < STABLE_STEP, (k, np.linalg.norm(move))
        q = q + move
        _, p, J, m, _ = step(q, u)
        q = q - np.linalg.pinv(np.array(J)) @ (np.ravel(p) - p_star)
        assert float(m) >= m_start * (1 - 1e-9), (k, float(m), m_start)
        assert np.abs(q - q_star).max() < 3 * PERTURBATION + 1.0, (k, q - q_star)


def test_on_a_urdf_arm_the_flow_stays_under_its_share_of_each_velocity_limit(panda_model):
    """Panda: the trust radius alone allows 100 rad/s, 40 × its joints' limits (2.2–2.6 rad/s). The
    stable flow must ask each joint for less than null_speed_share × its URDF limit, leave a slow
    flow alone, and keep its feed-forward exact with the rate held (central differences along q̇) with the cap on."""

    model, chain = panda_model, panda_model.robot
    caps = chain.null_speed_share * np.array([j.velocity for j in chain.joints])
    assert 0 < chain.null_speed_share <= 1 and np.all(np.isfinite(caps))
    rng = np.random.default_rng(5)
    capped = 0
    for _ in range(12):
        q = rng.uniform(chain.lower + 0.1, chain.upper - 0.1)
        qd, u = rng.uniform(-0.5, 0.5, chain.n), unit(rng.normal(size=3))
        out = model.stable_null_terms(q, qd, u, KAPPA, DT)
        V = np.asarray(out["flow"], float).ravel()
        assert np.all(np.abs(V) < caps), (np.abs(V) / caps).max()
        # the unscaled flow's own joint speeds against the caps: where they are far under, s ≈ 1
        unscaled = V / float(out["scale"])
        z = np.linalg.norm(unscaled / caps)
        capped += bool(z > 1)
        if z < 0.3 and float(out["rate_bound"]) * DT < 0.3:
            assert float(out["scale"]) > 0.99
        plus = model.stable_null_terms(q + FD_STEP * qd, qd, u, KAPPA, DT)
        minus = model.stable_null_terms(q - FD_STEP * qd, qd, u, KAPPA, DT)
        gain = KAPPA * model_reference_inertia_of(model)
        want = (held_rate_flow(out, plus, gain, caps) - held_rate_flow(out, minus, gain, caps)) / (2 * FD_STEP)
        scale = np.abs(want).max() + np.abs(V).max()
        assert np.allclose(np.ravel(out["flow_dot"]), want, rtol=0, atol=FD_RTOL * scale)
    assert capped >= 3, "the cap must be active on some of these samples, or the test says nothing"

"""KD-JSD (kinematically decomposed joint-space decomposition) and the control law.

Everything follows formulation.md, "KD-JSD decomposition and control law":
J = [J_a J_b], Z = [−J_a⁻¹ J_b; I], J# = M⁻¹Jᵀ Λ, Ẑ = (ZᵀMZ)⁻¹ZᵀM, ν = Ẑ q̇,
ν_d = κ Zᵀ∇m(q; u), q̈* = J#(a_p − J̇q̇) + Z(a_ν − Ẑ̇q̇), τ = M q̈* + h.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca

from .arm import ArmExpressions, impact_index
from .robot import TASK_DIM, RobotSpec


def inv2(A: ca.SX) -> ca.SX:
    """Closed-form inverse of a 2×2 matrix."""
    det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    adj = ca.vertcat(ca.horzcat(A[1, 1], -A[0, 1]), ca.horzcat(-A[1, 0], A[0, 0]))
    return adj / det


def cond2(A: ca.SX) -> ca.SX:
    """2-norm condition number σ_max/σ_min of a 2×2 matrix, in closed form (inf if singular)."""
    det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    fro2 = ca.sumsqr(A)
    s1sq = 0.5 * (fro2 + ca.sqrt(ca.fmax(fro2**2 - 4 * det**2, 0)))
    return s1sq / ca.fabs(det)


@dataclass(frozen=True)
class Decomposition:
    """Z, J#, Ẑ and Λ at the symbolic configuration of `arm`."""

    Ja: ca.SX
    Z: ca.SX
    Lambda: ca.SX
    Jsharp: ca.SX
    Zhat: ca.SX


def decompose(arm: ArmExpressions) -> Decomposition:
    """Build the KD-JSD matrices (J_a = first m columns of J)."""
    m = TASK_DIM
    r = arm.n - m
    Ja, Jb = arm.J[:, :m], arm.J[:, m:]
    Z = ca.vertcat(-inv2(Ja) @ Jb, ca.SX.eye(r))
    Lambda = inv2(arm.Linv)
    Jsharp = arm.Minv_JT @ Lambda
    ZtM = Z.T @ arm.M
    Zhat = ca.solve(ZtM @ Z, ZtM)
    return Decomposition(Ja, Z, Lambda, Jsharp, Zhat)


@dataclass(frozen=True)
class NullTerms:
    """Null-space velocity quantities for index direction u and rate κ."""

    nu: ca.SX
    nu_d: ca.SX
    nu_d_dot: ca.SX
    Zhat_dot_qd: ca.SX
    index: ca.SX
    grad: ca.SX
    rate_bound: ca.SX | None = None  # ρ̄ (1/s) of the unscaled flow; stable flow only
    scale: ca.SX | None = None  # s(ρ̄) applied to it; stable flow only
    basis_free_none: bool = False  # κ = 0 ("none") damps Pq̇ without J_a (stable flow only)


def paper_null_terms(arm: ArmExpressions, dec: Decomposition, u: ca.SX, kappa: ca.SX,
                     dt: ca.SX | None = None) -> NullTerms:
    """The paper's flow ν_d = κ Zᵀ∇m; its rate grows with ‖Z‖² (`dt` is unused)."""
    index = impact_index(arm, u)
    grad = ca.gradient(index, arm.q)
    return _with_derivatives(arm, dec, kappa * (dec.Z.T @ grad), index, grad)


def _with_derivatives(arm: ArmExpressions, dec: Decomposition, nu_d: ca.SX, index: ca.SX, grad: ca.SX,
                      **extra) -> NullTerms:
    """ν = Ẑq̇ and the exact time derivatives ν̇_d (u held) and Ẑ̇q̇ of any flow ν_d(q)."""
    q, qd = arm.q, arm.qd
    return NullTerms(
        nu=dec.Zhat @ qd,
        nu_d=nu_d,
        nu_d_dot=ca.jtimes(nu_d, q, qd),
        Zhat_dot_qd=ca.jtimes(dec.Zhat @ qd, q, qd),
        index=index,
        grad=grad,
        **extra,
    )


STABLE_RATE_MARGIN = 0.5
"""β: the stable flow's rate times dt stays below β (the held-torque limit is 2)."""


def reference_inertia(spec: RobotSpec) -> float:
    """I_ref (kg m²): the whole arm's inertia about joint 1, stretched out (M₁₁ at q = 0).

    A constant of the robot that gives κ of the stable flow the units of the paper's κ.
    """
    reach, total = 0.0, 0.0
    for link in spec.links:
        total += link.inertia + link.mass * (reach + link.com) ** 2
        reach += link.length
    return total


def stable_null_terms(arm: ArmExpressions, dec: Decomposition, u: ca.SX, kappa: ca.SX,
                      dt: ca.SX) -> NullTerms:
    """Steepest ascent of m on the self-motion manifold in the kinetic-energy metric, rate-bounded.

    V₀ = Z(ZᵀMZ)⁻¹Zᵀ∇m = (I − J#J)M⁻¹∇m is the same for every null basis. Its rate is the
    r×r operator A = Ẑ(∂V₀/∂q)Z (r Hessian-vector products); ρ̄ = κ I_ref ‖A‖ in the
    M-metric's Frobenius norm, ρ̄² = (κ I_ref)² tr(A G⁻¹ Aᵀ G) with G = ZᵀMZ (basis-free,
    exact for r = 1). ν_d = κ I_ref s(ρ̄) (ZᵀMZ)⁻¹Zᵀ∇m with s = 1/√(1 + (ρ̄ dt/β)²), so the
    scaled rate stays below β/dt. README: "The stable null-space flow".
    """
    q = arm.q
    index = impact_index(arm, u)
    grad = ca.gradient(index, q)
    Z = dec.Z
    G = Z.T @ arm.M @ Z
    nu_0 = ca.solve(G, Z.T @ grad)  # coordinates of V₀ in the basis Z
    A = dec.Zhat @ ca.jtimes(Z @ nu_0, q, Z)
    gain = kappa * reference_inertia(arm.spec)
    rate_sq = gain**2 * ca.trace(A @ ca.solve(G, A.T) @ G)
    scale = 1.0 / ca.sqrt(1.0 + rate_sq * (dt / STABLE_RATE_MARGIN) ** 2)
    rate = ca.sqrt(ca.fmax(rate_sq, 0.0))
    return _with_derivatives(arm, dec, gain * scale * nu_0, index, grad, rate_bound=rate, scale=scale,
                             basis_free_none=True)


NULL_FLOWS: dict[str, Callable[..., NullTerms]] = {"paper": paper_null_terms, "stable": stable_null_terms}
"""The null-space flows, in the order of THETA's `null_flow` index (0 = paper, 1 = stable)."""


def null_terms(arm: ArmExpressions, dec: Decomposition, u: ca.SX, kappa: ca.SX) -> NullTerms:
    """The paper's ν, ν_d = κ Zᵀ∇m and the exact time derivatives ν̇_d (u held) and Ẑ̇q̇."""
    return paper_null_terms(arm, dec, u, kappa)


def selected_null_terms(arm: ArmExpressions, dec: Decomposition, u: ca.SX, kappa: ca.SX, dt: ca.SX,
                        flow: ca.SX) -> NullTerms:
    """The flow picked by the runtime index `flow` (inline, until one kernel per flow is dispatched)."""
    terms = [make(arm, dec, u, kappa, dt) for make in NULL_FLOWS.values()]
    picked = terms[0]
    for i, other in enumerate(terms[1:], start=1):
        pick = flow == i
        picked = NullTerms(
            nu=picked.nu, index=picked.index, grad=picked.grad, Zhat_dot_qd=picked.Zhat_dot_qd,
            nu_d=ca.if_else(pick, other.nu_d, picked.nu_d),
            nu_d_dot=ca.if_else(pick, other.nu_d_dot, picked.nu_d_dot),
        )
    return picked


@dataclass(frozen=True)
class Gains:
    """Controller gains as symbols (they are runtime parameters)."""

    kp: ca.SX  # (2)
    kd: ca.SX  # (2)
    kn: ca.SX  # scalar
    kappa: ca.SX  # scalar
    null_flow: ca.SX | None = None  # index into NULL_FLOWS (None: the paper's)
    dt: ca.SX | None = None  # control period, for the stable flow's rate bound


@dataclass(frozen=True)
class ControlLaw:
    tau: ca.SX
    qdd_star: ca.SX
    null: NullTerms


def null_projector(arm: ArmExpressions, dec: Decomposition) -> ca.SX:
    """P = I − J#J = ZẐ, the M-orthogonal projector on the null space (no partition needed)."""
    return ca.SX.eye(arm.n) - dec.Jsharp @ arm.J


def damped_null_acceleration(arm: ArmExpressions, dec: Decomposition, kn: ca.SX) -> ca.SX:
    """−K_n Pq̇ − PṖq̇: keeps the null velocity Pq̇ decaying at K_n like ν̇ = −K_nν, without J_a.

    d(Pq̇)/dt = Ṗq̇ + Pq̈ and (I − P)Ṗ = ṖP, so with this term d(Pq̇)/dt = (Ṗ − K_n)Pq̇.
    """
    P = null_projector(arm, dec)
    Pqd = P @ arm.qd
    return -kn * Pqd - P @ ca.jtimes(Pqd, arm.q, arm.qd)


def control_law(
    arm: ArmExpressions,
    dec: Decomposition,
    gains: Gains,
    u: ca.SX,
    p_d: ca.SX,
    pd_dot: ca.SX,
    pd_ddot: ca.SX,
    null: NullTerms | None = None,
) -> ControlLaw:
    """Task PD + null velocity loop, mapped to torque by the inverse dynamics.

    With the stable flow, κ = 0 (strategy "none") damps the null velocity with the
    partition-free projector law, so that run never needs J_a; the paper's flow keeps
    eq. 17's law ν̇ = −K_nν (they differ by O(ν)). `null` may be precomputed (one kernel per flow).
    """
    if null is None:
        if gains.null_flow is None:
            null = paper_null_terms(arm, dec, u, gains.kappa)
            basis_free = 0
        else:
            null = selected_null_terms(arm, dec, u, gains.kappa, gains.dt, gains.null_flow)
            basis_free = gains.null_flow == list(NULL_FLOWS).index("stable")
    else:
        basis_free = 1 if null.basis_free_none else 0
    pdot = arm.J @ arm.qd
    a_p = pd_ddot + gains.kd * (pd_dot - pdot) + gains.kp * (p_d - arm.p)
    a_nu = null.nu_d_dot + gains.kn * (null.nu_d - null.nu)
    task = dec.Jsharp @ (a_p - arm.Jdot_qd)
    qdd_null = dec.Z @ (a_nu - null.Zhat_dot_qd)
    if not (isinstance(basis_free, int) and basis_free == 0):
        none = ca.logic_and(gains.kappa == 0, basis_free)
        qdd_null = ca.if_else(none, damped_null_acceleration(arm, dec, gains.kn), qdd_null)
    qdd_star = task + qdd_null
    tau = arm.M @ qdd_star + arm.h
    return ControlLaw(tau, qdd_star, null)

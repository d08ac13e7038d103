"""KD-JSD (kinematically decomposed joint-space decomposition) and the control law.

Everything follows formulation.md, "KD-JSD decomposition and control law":
J = [J_a J_b], Z = [−J_a⁻¹ J_b; I], J# = M⁻¹Jᵀ Λ, Ẑ = (ZᵀMZ)⁻¹ZᵀM, ν = Ẑ q̇,
ν_d = κ Zᵀ∇m(q; u), q̈* = J#(a_p − J̇q̇) + Z(a_ν − Ẑ̇q̇), τ = M q̈* + h.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import casadi as ca

from .arm import ArmExpressions, impact_index
from .models.interface import spd_solve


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


def inv3(A: ca.SX) -> ca.SX:
    """Inverse of a 3×3 matrix by the adjugate (J_a is not symmetric; spatial.md)."""
    adj = ca.SX(3, 3)
    for i in range(3):
        for j in range(3):
            r = [k for k in range(3) if k != j]
            c = [k for k in range(3) if k != i]
            minor = A[r[0], c[0]] * A[r[1], c[1]] - A[r[0], c[1]] * A[r[1], c[0]]
            adj[i, j] = minor if (i + j) % 2 == 0 else -minor
    det = A[0, 0] * adj[0, 0] + A[0, 1] * adj[1, 0] + A[0, 2] * adj[2, 0]
    return adj / det


def inv_small(A: ca.SX) -> ca.SX:
    """Closed-form inverse of a 2×2 or 3×3 matrix."""
    return inv2(A) if A.shape[0] == 2 else inv3(A)


def cond_frobenius(A: ca.SX) -> ca.SX:
    """Condition estimate ‖A‖_F‖A⁻¹‖_F of a 3×3 matrix: cond₂ ≤ it ≤ 3·cond₂ (inf if singular).

    The exact 2-norm condition needs the singular values, which have no short closed form
    for 3×3; this bound is within a factor 3 and is what the spatial condition guard uses.
    """
    return ca.sqrt(ca.sumsqr(A) * ca.sumsqr(inv3(A)))


def condition(A: ca.SX) -> ca.SX:
    """cond₂ in closed form for 2×2, the Frobenius estimate for 3×3."""
    return cond2(A) if A.shape[0] == 2 else cond_frobenius(A)


@dataclass(frozen=True)
class Decomposition:
    """Z, J#, Ẑ and Λ at the symbolic configuration of `arm`."""

    Ja: ca.SX
    Z: ca.SX
    Lambda: ca.SX
    Jsharp: ca.SX
    Zhat: ca.SX
    ZtM: ca.SX
    ZtMZ: ca.SX

    def null_velocity(self, qd: ca.SX) -> ca.SX:
        """ν = Ẑq̇ as one solve with ZᵀMZ (O(r²) after the factorisation; Ẑ itself is O(r²n))."""
        return spd_solve(self.ZtMZ, self.ZtM @ qd)


def decompose(arm: ArmExpressions, task_joints: Sequence[int] | None = None) -> Decomposition:
    """Build the KD-JSD matrices: J P = [J_a J_b] with J_a the columns `task_joints` (spatial.md).

    Z = P[−J_a⁻¹J_b; I_r]. `task_joints` defaults to the model's own split (spatial models
    carry one) or else the first m joints (the planar case, whose expressions stay exactly as
    they were).
    """
    m = arm.task_dim
    r = arm.n - m
    if task_joints is None:
        task_joints = getattr(arm, "task_joints", None) or tuple(range(m))
    task = tuple(task_joints)
    rest = tuple(i for i in range(arm.n) if i not in task)
    if task == tuple(range(m)):
        Ja, Jb = arm.J[:, :m], arm.J[:, m:]
        Z = ca.vertcat(-inv_small(Ja) @ Jb, ca.SX.eye(r))
    else:
        Ja, Jb = arm.J[:, list(task)], arm.J[:, list(rest)]
        Z = _unpermute_rows(ca.vertcat(-inv_small(Ja) @ Jb, ca.SX.eye(r)), task + rest)
    Lambda = inv_small(arm.Linv)
    Jsharp = arm.Minv_JT @ Lambda
    ZtM = Z.T @ arm.M
    ZtMZ = ZtM @ Z  # SPD: the unrolled LDLᵀ, no general symbolic solve
    Zhat = spd_solve(ZtMZ, ZtM)
    return Decomposition(Ja, Z, Lambda, Jsharp, Zhat, ZtM, ZtMZ)


def _unpermute_rows(A: ca.SX, order: tuple[int, ...]) -> ca.SX:
    """P A: row k of A becomes row order[k]."""
    rows = [None] * len(order)
    for k, i in enumerate(order):
        rows[i] = A[k, :]
    return ca.vertcat(*rows)


@dataclass(frozen=True)
class NullTerms:
    """Null-space velocity quantities for index direction u and rate κ."""

    nu: ca.SX
    nu_d: ca.SX
    nu_d_dot: ca.SX
    Zhat_dot_qd: ca.SX
    index: ca.SX
    grad: ca.SX


def null_terms(
    arm: ArmExpressions, dec: Decomposition, u: ca.SX, kappa: ca.SX, dt: ca.SX
) -> NullTerms:
    """ν, ν_d = κ Zᵀ∇m and the exact time derivatives ν̇_d (u held) and Ẑ̇q̇ (dt unused)."""
    q, qd = arm.q, arm.qd
    index = impact_index(arm, u)
    grad = ca.gradient(index, q)
    nu_d = kappa * (dec.Z.T @ grad)
    nu = dec.null_velocity(qd)
    return NullTerms(
        nu=nu,
        nu_d=nu_d,
        nu_d_dot=ca.jtimes(nu_d, q, qd),
        Zhat_dot_qd=ca.jtimes(nu, q, qd),
        index=index,
        grad=grad,
    )


NULL_FLOWS: dict[str, Callable[..., NullTerms]] = {"paper": null_terms}
"""The null-space flows, in the order of theta's `null_flow` code (0 = "paper").

Each gets its own generated kernel `null_<name>`; `period` runs only the selected one."""


@dataclass(frozen=True)
class Gains:
    """Controller gains as symbols (they are runtime parameters)."""

    kp: ca.SX  # (2)
    kd: ca.SX  # (2)
    kn: ca.SX  # scalar
    kappa: ca.SX  # scalar


@dataclass(frozen=True)
class ControlLaw:
    tau: ca.SX
    qdd_star: ca.SX
    null: NullTerms


def control_law(
    arm: ArmExpressions,
    dec: Decomposition,
    gains: Gains,
    u: ca.SX,
    p_d: ca.SX,
    pd_dot: ca.SX,
    pd_ddot: ca.SX,
    null: NullTerms,
) -> ControlLaw:
    """Task PD + null velocity loop, mapped to torque by the inverse dynamics.

    `null` comes from one of NULL_FLOWS (in the generated code: that flow's kernel's outputs).
    """
    pdot = arm.J @ arm.qd
    a_p = pd_ddot + gains.kd * (pd_dot - pdot) + gains.kp * (p_d - arm.p)
    a_nu = null.nu_d_dot + gains.kn * (null.nu_d - null.nu)
    qdd_star = dec.Jsharp @ (a_p - arm.Jdot_qd) + dec.Z @ (a_nu - null.Zhat_dot_qd)
    tau = arm.M @ qdd_star + arm.h
    return ControlLaw(tau, qdd_star, null)

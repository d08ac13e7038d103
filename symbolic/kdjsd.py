"""KD-JSD (kinematically decomposed joint-space decomposition) and the control law.

Everything follows formulation.md, "KD-JSD decomposition and control law":
J = [J_a J_b], Z = [−J_a⁻¹ J_b; I], J# = M⁻¹Jᵀ Λ, Ẑ = (ZᵀMZ)⁻¹ZᵀM, ν = Ẑ q̇,
ν_d = κ Zᵀ∇m(q; u), q̈* = J#(a_p − J̇q̇) + Z(a_ν − Ẑ̇q̇), τ = M q̈* + h.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import cast

import casadi as ca

from nullimpact.description.planar import STABLE_MAX_JOINTS
from nullimpact.symbolic.models.interface import ModelExpressions, impact_index, spd_solve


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


def decompose(arm: ModelExpressions, task_joints: Sequence[int] | None = None) -> Decomposition:
    """Build the KD-JSD matrices: J P = [J_a J_b] with J_a the columns `task_joints` (spatial.md).

    Z = P[−J_a⁻¹J_b; I_r]. `task_joints` defaults to the model's own split (spatial models
    carry one) or else the first m joints (the planar case, whose expressions stay exactly as
    they were).
    """
    m = arm.task_dim
    r = arm.n - m
    if task_joints is None:
        task_joints = arm.robot.task_joints or tuple(range(m))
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
    rows = cast("list[ca.SX]", [None] * len(order))  # order is a permutation: every row is set
    for k, i in enumerate(order):
        rows[i] = A[k, :]
    return ca.vertcat(*rows)


@dataclass(frozen=True)
class NullTerms:
    """Null-space velocity quantities for index direction u and rate κ.

    A flow given as a joint velocity V(q) on the null space (`flow` set, the stable one)
    is tracked by the basis-free law q̈_null = PV̇ + K_n(V − Pq̇) − PṖq̇; the others by
    eq. 17's Z(ν̇_d + K_n(ν_d − ν) − Ẑ̇q̇). ν and ν_d are logged either way.
    """

    nu: ca.SX
    nu_d: ca.SX
    nu_d_dot: ca.SX
    Zhat_dot_qd: ca.SX
    index: ca.SX
    grad: ca.SX | None  # ∇m; None where the terms are a kernel's inputs (the law's)
    flow: ca.SX | None = None  # V (n): the flow as a joint velocity in the null space
    flow_dot: ca.SX | None = None  # V̇ (n), exact (u held)
    rate_bound: ca.SX | None = None  # ρ̄ (1/s) of the unscaled flow
    scale: ca.SX | None = None  # s(ρ̄) applied to it
    tracking: tuple[ca.SX, ca.SX] | None = None  # (a, b): the basis-free law's q̈_null = a + K_n b
    basis_free: ca.SX | float = 0.0  # 1: track with `tracking` (no J_a), 0: eq. 17's Z law


def paper_null_terms(arm: ModelExpressions, dec: Decomposition, u: ca.SX, kappa: ca.SX,
                     dt: ca.SX | None = None, cap: ca.SX | None = None) -> NullTerms:
    """The paper's flow ν_d = κ Zᵀ∇m; its rate grows with ‖Z‖² (`dt` is unused).

    With `cap` = 1 on an arm with joint velocity limits, ν_d is scaled by s = (1 + z⁴)^(−1/4),
    z² = Σ_i ((Zν_d)_i / cap_i)² (`joint_speed_caps`), so that the null motion it commands
    keeps every joint under its cap, as a drive would insist; smooth, so ν̇_d stays exact.
    With `cap` = 0 (or None) it is the paper's flow, bit for bit."""
    index = impact_index(arm, u)
    grad = ca.gradient(index, arm.q)
    nu_d = kappa * (dec.Z.T @ grad)
    caps = joint_speed_caps(arm)
    if caps and cap is not None:
        joint = dec.Z @ nu_d
        z_sq = sum(((joint[i] / c) ** 2 for i, c in caps), ca.SX(0.0))
        nu_d = nu_d * (1.0 + cap * z_sq**2) ** (-0.25)
    return _with_derivatives(arm, dec, nu_d, index, grad)


def _with_derivatives(arm: ModelExpressions, dec: Decomposition, nu_d: ca.SX, index: ca.SX, grad: ca.SX,
                      **extra) -> NullTerms:
    """ν = Ẑq̇ and the exact time derivatives ν̇_d (u held) and Ẑ̇q̇ of a flow's ν_d(q)."""
    q, qd = arm.q, arm.qd
    nu = dec.null_velocity(qd)
    return NullTerms(
        nu=nu,
        nu_d=nu_d,
        nu_d_dot=ca.jtimes(nu_d, q, qd),
        Zhat_dot_qd=ca.jtimes(nu, q, qd),
        index=index,
        grad=grad,
        **extra,
    )


STABLE_RATE_MARGIN = 0.8
"""β: the stable flow's rate times dt stays below β: the sampled mode's pole 1 − ρ_eff·dt stays in
(1 − β, 1), monotone, 20% inside the deadbeat point 1 and 2.5× inside the held-torque limit 2."""

STABLE_STEP = 0.1
"""Δ (rad): the stable flow moves the joints by less than Δ per control period (‖V‖·dt < Δ, a
trust radius). The rate bound holds at the index maximum; far from it, after eq. 18 turns u,
the scale's own variation along the flow adds about |∇ ln ρ̄|·‖V‖·dt to the rate, which this
keeps below Δ·|∇ ln ρ̄| (0.2 where ρ̄ changes by e over half a radian). The model's only
nonlinearity, sin and cos of joint angles, moves by at most Δ in one held period."""

STABLE_KNEE = 4
"""p of the scale s = (1 + x^p + y^p)^(−1/p), x = ρ̄·dt/β, y = ‖κ I_ref V₀‖·dt/Δ: s ≥ 0.98 while
x, y ≤ 0.45 (0.99 if one is 0; the flow is left alone where it is neither too fast nor too stiff), and s·x, s·y
→ 1 from below where it is (a smooth min of 1, β/(ρ̄·dt) and Δ/(speed·dt))."""


def model_reference_inertia(arm: ModelExpressions) -> float:
    """I_ref of any model: the robot's closed form where it has one, else M₁₁ at q = 0, evaluated."""
    closed = arm.robot.reference_inertia()
    if closed is not None:
        return closed
    return float(ca.Function("m11", [arm.q], [arm.M[0, 0]])(ca.DM.zeros(arm.n)))


def null_projector(arm: ModelExpressions, dec: Decomposition) -> ca.SX:
    """P = I − J#J = ZẐ, the M-orthogonal projector on the null space (no partition needed)."""
    return ca.SX.eye(arm.n) - dec.Jsharp @ arm.J


def stable_base(arm: ModelExpressions, dec: Decomposition, u: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX]:
    """(m, ∇m, P, V₀ = P M⁻¹∇m): the unscaled stable flow, the same for every null basis."""
    index = impact_index(arm, u)
    grad = ca.gradient(index, arm.q)
    P = null_projector(arm, dec)
    return index, grad, P, P @ spd_solve(arm.M, grad)


def stable_rate_sq(K: ca.SX, M: ca.SX, gain: ca.SX) -> ca.SX:
    """ρ̄² = gain² tr(K M⁻¹ Kᵀ M): the M-metric Frobenius norm of the flow's rate operator K."""
    return gain**2 * ca.trace(K @ spd_solve(M, K.T) @ M)


def stable_speed_sq(V0: ca.SX, gain: ca.SX) -> ca.SX:
    """‖κ I_ref V₀‖²: the unscaled flow's joint speed squared (rad²/s²), the trust radius's input."""
    return gain**2 * ca.sumsqr(V0)


def joint_speed_caps(arm: ModelExpressions) -> tuple[tuple[int, float], ...] | None:
    """(joint index, cap) of the joints whose speed the stable flow must stay under:
    `null_speed_share` × the joint's finite velocity limit on a URDF chain; None for the planar
    arms, a share of 0, or a chain without limits.

    A real drive faults past its limit, and the trust radius Δ/dt = 100 rad/s is far above any
    real arm's. With the default share 1 the flow alone never asks a joint for more than its limit;
    the task motion and the impact add to it (on the Panda the task alone took a joint to 1.3 × its
    limit). docs/theory/formulation.md, the stable flow."""
    share = arm.robot.null_speed_share
    caps = tuple((i, share * float(v)) for i, v in enumerate(arm.robot.velocity_limits)
                 if 0.0 < share * float(v) < float("inf"))
    return caps or None


def stable_limit_sq(V0: ca.SX, gain: ca.SX, caps: Sequence[tuple[int, float]]) -> ca.SX:
    """z² = Σ_i (κ I_ref V₀_i / cap_i)² over `caps` (joint index, cap): s·z < 1 keeps each |V_i| < cap_i."""
    terms = [(gain * V0[i] / c) ** 2 for i, c in caps]
    return sum(terms[1:], terms[0])


def stable_scale(rate_sq: ca.SX, speed_sq: ca.SX, dt: ca.SX, limit_sq: ca.SX | None = None) -> ca.SX:
    """s = (1 + x^p + y^p [+ z^p])^(−1/p) (p = STABLE_KNEE, even: a polynomial in ρ̄², ‖V‖² and z²,
    smooth, so the flow's time derivative stays exact), so that s·ρ̄·dt < β, s·speed·dt < Δ and,
    given z² (`stable_limit_sq`), every |V_i| under its cap (`joint_speed_caps`), always.

    `rate_sq` = ρ̄², `speed_sq` = ‖κ I_ref V₀‖² (the unscaled flow's joint speed, rad²/s²)."""
    x_sq = rate_sq * (dt / STABLE_RATE_MARGIN) ** 2  # (ρ̄ dt/β)²
    y_sq = speed_sq * (dt / STABLE_STEP) ** 2  # (speed·dt/Δ)²
    half = STABLE_KNEE // 2
    total = 1.0 + x_sq**half + y_sq**half
    if limit_sq is not None:
        total = total + limit_sq**half
    return total ** (-1.0 / STABLE_KNEE)


def stable_flow_scale(arm: ModelExpressions, rate_sq: ca.SX, V0: ca.SX, gain: ca.SX, dt: ca.SX,
                      cap: ca.SX | None = None) -> ca.SX:
    """The stable flow's s for this model: with the joint-speed term where the joints have limits
    (times `cap`, the drives' switch, when given: 0 leaves the joints' speeds free)."""
    caps = joint_speed_caps(arm)
    limit_sq = stable_limit_sq(V0, gain, caps) if caps else None
    if limit_sq is not None and cap is not None:
        limit_sq = cap * limit_sq
    return stable_scale(rate_sq, stable_speed_sq(V0, gain), dt, limit_sq)


STABLE_ENERGY_FLOOR = 1e-12
"""ε (J): below a flow kinetic-energy scale of ε the rate along the flow fades out smoothly,
ρ₁² = ‖K V'‖²_M / (‖V'‖²_M + ε) with V' = κ I_ref V₀. It keeps ρ defined (0/0) where the flow stops;
at worst a mode the estimate misses there oscillates with ‖V'‖²_M of order ε, 1e-12 J."""

STABLE_RATE_FLOOR = 1e-24
"""(J/s²): keeps the second power-iteration quotient ρ₂² = ‖K v₁‖²/(‖v₁‖² + ε ρ₁² + this) defined
where v₁ = K V' vanishes (the flow has no curvature along itself); far below any real ‖v₁‖²."""


def stable_directional_rate_sq(arm: ModelExpressions, P: ca.SX, V0: ca.SX, gain: ca.SX) -> ca.SX:
    """ρ² of the stable flow: its rate along three directions of the null space, one
    Hessian-vector product of m each (K = P(∂V₀/∂q)P, V' = gain·V₀, ‖x‖²_M = xᵀMx):

    - ρ₁ = ‖K V'‖_M/‖V'‖_M: how fast the flow changes along itself, what one held period of the
      ascent needs (docs/theory/formulation.md, why it cannot diverge);
    - ρ₂ = ‖K v₁‖_M/‖v₁‖_M with v₁ = K V': a second power-iteration step, which weights each mode
      of K by its rate squared, so a stiff mode the flow barely carries still shows;
    - ρ₃ = ‖K w‖_M/‖w‖_M with w = P q̇, the arm's own null velocity: a mode can only grow in the
      arm's motion, and there it shows within periods of its start, whatever the flow carries.

    ρ⁴ = (ρ₁⁴ + ρ₂⁴ + ρ₃⁴)/3, a smooth maximum (within 3^¼ of the largest). With one redundant
    joint (r = 1) the null space is a line, the three are the same number, the exact rate, and ρ₁
    alone is computed."""
    q = arm.q
    v1 = gain * P @ ca.jtimes(V0, q, gain * V0)  # K V' (V₀ = P V₀)
    n0 = gain**2 * ca.dot(V0, arm.M @ V0)  # ‖V'‖²_M (J)
    n1 = ca.dot(v1, arm.M @ v1)
    r1_sq = n1 / (n0 + STABLE_ENERGY_FLOOR)
    if arm.n - arm.task_dim == 1:
        return r1_sq
    v2 = gain * P @ ca.jtimes(V0, q, v1)  # K v₁ (v₁ = P v₁)
    w = P @ arm.qd
    kw = gain * P @ ca.jtimes(V0, q, w)  # K w
    n2 = ca.dot(v2, arm.M @ v2)
    r2_sq = n2 / (n1 + STABLE_ENERGY_FLOOR * r1_sq + STABLE_RATE_FLOOR)
    r3_sq = ca.dot(kw, arm.M @ kw) / (ca.dot(w, arm.M @ w) + STABLE_ENERGY_FLOOR)
    return ca.sqrt((r1_sq**2 + r2_sq**2 + r3_sq**2) / 3)


def stable_null_terms(arm: ModelExpressions, dec: Decomposition, u: ca.SX, kappa: ca.SX,
                      dt: ca.SX, cap: ca.SX | None = None) -> NullTerms:
    """Steepest ascent of m on the self-motion manifold in the kinetic-energy metric, bounded in rate and step.

    V₀ = Z(ZᵀMZ)⁻¹Zᵀ∇m = P M⁻¹∇m is the same for every null basis (P = I − J#J). Its rate along
    itself is ρ = ‖K V'‖_M / ‖V'‖_M (`stable_directional_rate_sq`, K = P(∂V₀/∂q)P, V' = κ I_ref V₀):
    one Hessian-vector product, the exact rate for r = 1, and for any r what decides whether one
    held period of the ascent overshoots. V = κ I_ref s V₀ with s = (1 + x^p + y^p [+ z^p])^(−1/p),
    x = ρ dt/β, y = ‖V'‖ dt/Δ, z the joint-speed caps (`stable_flow_scale`), and V̇ exact (u held).
    docs/theory/formulation.md, the stable flow: why it cannot diverge.
    """
    index, grad, P, V0 = stable_base(arm, dec, u)
    gain = kappa * model_reference_inertia(arm)
    rate_sq = stable_directional_rate_sq(arm, P, V0, gain)
    held = ca.SX.sym("rate_sq_held")  # ρ² held over the period; the speed terms of s are not
    V_held = gain * stable_flow_scale(arm, held, V0, gain, dt, cap) * V0
    V_dot = ca.substitute(ca.jtimes(V_held, arm.q, arm.qd), held, rate_sq)
    scale = stable_flow_scale(arm, rate_sq, V0, gain, dt, cap)
    return _flow_terms(arm, dec, index, grad, P, gain * scale * V0, rate_sq, scale, V_dot)


def _flow_terms(arm: ModelExpressions, dec: Decomposition, index: ca.SX, grad: ca.SX, P: ca.SX, V: ca.SX,
                rate_sq: ca.SX, scale: ca.SX, V_dot: ca.SX | None = None) -> NullTerms:
    """A basis-free flow V(q)'s terms: V̇ (exact unless given), the tracking pair, and ν_d = ẐV for the log."""
    q, qd = arm.q, arm.qd
    V_dot = ca.jtimes(V, q, qd) if V_dot is None else V_dot
    Pqd = P @ qd
    w = ca.SX.sym("w", arm.n)  # d/dt(ẐV) = Ẑ̇V + ẐV̇ with the V̇ the law uses: V is not differentiated twice
    zhat_dot_w = ca.substitute(ca.jtimes(dec.null_velocity(w), q, qd), w, V)
    nu = dec.null_velocity(qd)
    return NullTerms(  # ν_d = ẐV for the log and the diagnosis; the law never forms Z
        nu=nu,
        nu_d=dec.null_velocity(V),
        nu_d_dot=zhat_dot_w + dec.null_velocity(V_dot),
        Zhat_dot_qd=ca.jtimes(nu, q, qd),
        index=index,
        grad=grad,
        flow=V,
        flow_dot=V_dot,
        rate_bound=ca.sqrt(ca.fmax(rate_sq, 0.0)),
        scale=scale,
        tracking=(P @ (V_dot - ca.jtimes(Pqd, q, qd)), V - Pqd),
        basis_free=1.0,
    )


def stable_exact_null_terms(arm: ModelExpressions, dec: Decomposition, u: ca.SX, kappa: ca.SX,
                            dt: ca.SX, cap: ca.SX | None = None) -> NullTerms:
    """The first stable flow (`stable-exact`): the same ascent, its rate bounded in every null direction.

    V₀ = Z(ZᵀMZ)⁻¹Zᵀ∇m = P M⁻¹∇m is the same for every null basis (P = I − J#J). Its rate
    is the operator K = P(∂V₀/∂q)P on the null space (n Hessian-vector products); ρ̄ =
    κ I_ref ‖K‖ in the M-metric Frobenius norm, ρ̄² = (κ I_ref)² tr(K M⁻¹ Kᵀ M) (smooth,
    basis-free, the exact rate for r = 1). V = κ I_ref s V₀ with s = (1 + x^p + y^p)^(−1/p),
    x = ρ̄ dt/β, y = ‖κ I_ref V₀‖ dt/Δ, so the scaled rate s·ρ̄ stays below β/dt and the joints
    move less than Δ per period; on an arm with joint velocity limits a term z^p keeps every
    |V_i| below its share of the limit (`joint_speed_caps`). docs/theory/formulation.md, the stable flow.

    This is the flow as one inlined graph: the definition, which tests compare with the
    generated kernel (`stable_kernels`: the same pieces as small kernels that call each other).
    """
    index, grad, P, V0 = stable_base(arm, dec, u)
    K = P @ ca.jtimes(V0, arm.q, P)
    gain = kappa * model_reference_inertia(arm)
    rate_sq = stable_rate_sq(K, arm.M, gain)
    scale = stable_flow_scale(arm, rate_sq, V0, gain, dt, cap)
    return _flow_terms(arm, dec, index, grad, P, gain * scale * V0, rate_sq, scale)


FLOW_INPUTS = ["q", "qd", "u", "kappa", "dt", "cap"]
"""The inputs of every null-flow kernel: the state, the index direction, the rate κ, the control
period and the drives' switch `cap` (1: the null motion keeps each joint under its velocity limit)."""

NULL_FLOWS: dict[str, Callable[..., NullTerms]] = {
    "paper": paper_null_terms, "stable": stable_null_terms, "stable-exact": stable_exact_null_terms,
}
"""The null-space flows, in the order of theta's `null_flow` code (0 = "paper", 1 = "stable",
2 = "stable-exact", vocab.NULL_FLOWS).

Each gets its own generated kernel `null_<name>`; `period` runs only the selected one."""


def flows_for(arm: ModelExpressions, stable_exact: bool = False) -> dict[str, Callable[..., NullTerms]]:
    """The flows a model's library carries, a prefix of NULL_FLOWS (so theta's code indexes it):
    `paper` and `stable` for arms of up to STABLE_MAX_JOINTS joints, else the paper's only;
    `stable-exact` too where `stable_exact` asks for it (BuildOptions.stable_exact), since its
    n Hessian-vector products and their derivatives take most of a library's compile time."""
    if arm.n > STABLE_MAX_JOINTS:
        return {"paper": NULL_FLOWS["paper"]}
    return {name: flow for name, flow in NULL_FLOWS.items() if stable_exact or name != "stable-exact"}


def null_terms(arm: ModelExpressions, dec: Decomposition, u: ca.SX, kappa: ca.SX,
               dt: ca.SX | None = None, cap: ca.SX | None = None) -> NullTerms:
    """The paper's ν, ν_d = κ Zᵀ∇m and the exact time derivatives ν̇_d (u held) and Ẑ̇q̇."""
    return paper_null_terms(arm, dec, u, kappa, dt, cap)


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


def null_acceleration(dec: Decomposition, null: NullTerms, kn: ca.SX) -> ca.SX:
    """The null-space part of q̈* that makes the self-motion follow the flow.

    Eq. 17's flows: Z(ν̇_d + K_n(ν_d − ν) − Ẑ̇q̇). Basis-free flows (`null.basis_free`):
    a + K_n b = P(V̇ − Ṗq̇) + K_n(V − Pq̇), which J maps to 0 (JP = 0), so the task loop is
    untouched. Since (I − P)Ṗ = ṖP and (I − P)V̇ = ṖV (V = PV), the error e = Pq̇ − V obeys
    ė = (Ṗ − K_n)e, as ν − ν_d does under eq. 17's law. With κ = 0 it is −K_nPq̇ − PṖq̇.
    """
    a_nu = null.nu_d_dot + kn * (null.nu_d - null.nu)
    z_law = dec.Z @ (a_nu - null.Zhat_dot_qd)
    if null.tracking is None:
        return z_law
    a, b = null.tracking
    return ca.if_else(null.basis_free, a + kn * b, z_law)


def control_law(
    arm: ModelExpressions,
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
    qdd_star = dec.Jsharp @ (a_p - arm.Jdot_qd) + null_acceleration(dec, null, gains.kn)
    tau = arm.M @ qdd_star + arm.h
    return ControlLaw(tau, qdd_star, null)

"""Exact kinematics and rigid-body dynamics of a planar n-link arm, as CasADi SX.

Conventions (formulation.md): base at the origin, relative joint angles, absolute
angle of link i is q_1 + ... + q_i, no gravity.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import casadi as ca

from nullimpact.description.planar import TASK_DIM, RobotSpec
from nullimpact.symbolic.models import interface
from nullimpact.symbolic.models.interface import kinetic_energy, spd_solve  # noqa: F401 (kinetic_energy re-exported)


@dataclass(frozen=True)
class ArmExpressions:
    """Symbols q, qd and every configuration-level quantity built from them."""

    spec: RobotSpec
    q: ca.SX
    qd: ca.SX
    p: ca.SX  # end-effector position (2)
    J: ca.SX  # dp/dq (2 x n)
    Jdot_qd: ca.SX  # d(J qd)/dq . qd (2)
    M: ca.SX  # joint inertia (n x n)
    h: ca.SX  # Coriolis/centrifugal torque C(q, qd) qd (n)
    Minv_JT: ca.SX  # M^-1 J^T (n x 2), by a solve
    Linv: ca.SX  # J M^-1 J^T (2 x 2)

    @property
    def robot(self) -> RobotSpec:
        """The description these expressions were built from."""
        return self.spec

    @property
    def n(self) -> int:
        return self.spec.n

    @property
    def task_dim(self) -> int:
        return TASK_DIM

    @property
    def g(self) -> ca.SX:
        """Gravity torque: zero, the planar arm moves in a horizontal plane (formulation.md)."""
        return ca.SX.zeros(self.spec.n)


def _cross(a: ca.SX, b: ca.SX) -> ca.SX:
    """z-component of the planar cross product a × b."""
    return a[0] * b[1] - a[1] * b[0]


def bias_torque(spec: RobotSpec, q: ca.SX, qd: ca.SX) -> ca.SX:
    """h(q, q̇) = C(q, q̇) q̇ by recursive Newton–Euler with q̈ = 0 (O(n)).

    Identical to the Christoffel form ∂(M q̇)/∂q·q̇ − ½∂(q̇ᵀMq̇)/∂q of
    formulation.md (the tests check this), in about a fifth of the operations.
    With q̈ = 0 every angular acceleration vanishes, so only centripetal terms remain.
    """
    theta: ca.SX | int = 0
    omega: ca.SX | int = 0
    acc = ca.SX.zeros(TASK_DIM)  # acceleration of joint i's origin
    links: list[ca.SX] = []
    coms: list[ca.SX] = []
    acc_com: list[ca.SX] = []
    for i, link in enumerate(spec.links):
        theta, omega = theta + q[i], omega + qd[i]
        axis = ca.vertcat(ca.cos(theta), ca.sin(theta))
        acc_com.append(acc - omega**2 * link.com * axis)
        links.append(link.length * axis)
        coms.append(link.com * axis)
        acc = acc - omega**2 * link.length * axis
    force = ca.SX.zeros(TASK_DIM)  # force transmitted through joint i+1 to the links beyond
    moment: ca.SX | int = 0
    tau = cast("list[ca.SX]", [None] * spec.n)  # filled for i = n-1..0
    for i in reversed(range(spec.n)):
        mass = spec.links[i].mass
        moment = moment + _cross(links[i], force) + mass * _cross(coms[i], acc_com[i])
        force = force + mass * acc_com[i]
        tau[i] = moment
    return ca.vertcat(*tau)


# Planar spatial algebra, every vector referred to the world origin with world axes:
# a motion vector is (ω, v_x, v_y) (v: velocity of the body point at the origin), a force
# vector (n, f_x, f_y) (n: moment about the origin). One frame for all links means no
# coordinate transforms between links: only the joint axes S_i move with q.


def _motion_cross(v: ca.SX, m: ca.SX) -> ca.SX:
    """v × m for planar motion vectors."""
    return ca.vertcat(0, m[0] * v[2] - v[0] * m[2], v[0] * m[1] - m[0] * v[1])


def _force_cross(v: ca.SX, f: ca.SX) -> ca.SX:
    """v ×* f for a planar motion vector v and force vector f."""
    return ca.vertcat(v[1] * f[2] - v[2] * f[1], -v[0] * f[2], v[0] * f[1])


def _spatial_inertia(mass: float, inertia: float, com: ca.SX) -> ca.SX:
    """Planar spatial inertia about the origin of a body with its centre of mass at `com`."""
    cx, cy = com[0], com[1]
    return ca.vertcat(
        ca.horzcat(inertia + mass * (cx**2 + cy**2), -mass * cy, mass * cx),
        ca.horzcat(-mass * cy, mass, 0),
        ca.horzcat(mass * cx, 0, mass),
    )


@dataclass(frozen=True)
class ChainMotion:
    """Joint axes, link velocities and the tip's position and velocity (an O(n) forward pass)."""

    axes: list[ca.SX]  # S_i = (1, o_iy, -o_ix) for joint i at o_i
    velocities: list[ca.SX]  # spatial velocity of link i
    coms: list[ca.SX]  # centre of mass of link i (world)
    p: ca.SX  # tip position
    pdot: ca.SX  # tip velocity


def chain_motion(spec: RobotSpec, q: ca.SX, qd: ca.SX) -> ChainMotion:
    """Forward pass of positions and velocities along the chain."""
    axes: list[ca.SX] = []
    vels: list[ca.SX] = []
    coms: list[ca.SX] = []
    theta: ca.SX | int = 0
    joint = ca.SX.zeros(TASK_DIM)
    v = ca.SX.zeros(3)
    for i, link in enumerate(spec.links):
        theta = theta + q[i]
        axis = ca.vertcat(ca.cos(theta), ca.sin(theta))
        S = ca.vertcat(1, joint[1], -joint[0])
        v = v + S * qd[i]
        axes.append(S)
        vels.append(v)
        coms.append(joint + link.com * axis)
        joint = joint + link.length * axis
    pdot = ca.vertcat(v[1] - v[0] * joint[1], v[2] + v[0] * joint[0])
    return ChainMotion(axes, vels, coms, joint, pdot)


def articulated_body(
    spec: RobotSpec, motion: ChainMotion, qd: ca.SX, tau: ca.SX, tip_force: ca.SX
) -> ca.SX:
    """q̈ = M⁻¹(τ + Jᵀ F − h) by the articulated-body algorithm: O(n), one division per joint.

    Featherstone's three passes in the single world frame above: velocity products
    c_i = v_i × S_i q̇_i, then articulated inertias and bias forces inward (the force F
    acts at the tip of the last link), then accelerations outward (no gravity, fixed base).
    """
    n = spec.n
    p = motion.p
    inertia = [_spatial_inertia(l.mass, l.inertia, c) for l, c in zip(spec.links, motion.coms, strict=False)]
    bias = [_force_cross(v, I @ v) for v, I in zip(motion.velocities, inertia, strict=False)]
    bias[-1] = bias[-1] - ca.vertcat(_cross(p, tip_force), tip_force)
    vprod = [_motion_cross(v, S) * qd[i] for i, (v, S) in enumerate(zip(motion.velocities, motion.axes, strict=False))]
    # filled for i = n-1..0 before any read
    U, D, u = cast("list[ca.SX]", [None] * n), cast("list[ca.SX]", [None] * n), cast("list[ca.SX]", [None] * n)
    for i in reversed(range(n)):
        S = motion.axes[i]
        U[i] = inertia[i] @ S
        D[i] = ca.dot(S, U[i])
        u[i] = tau[i] - ca.dot(S, bias[i])
        if i > 0:
            Ia = inertia[i] - (U[i] @ U[i].T) / D[i]
            inertia[i - 1] = inertia[i - 1] + Ia
            bias[i - 1] = bias[i - 1] + bias[i] + Ia @ vprod[i] + U[i] * (u[i] / D[i])
    qdd = cast("list[ca.SX]", [None] * n)  # filled for i = 0..n-1
    a = ca.SX.zeros(3)
    for i in range(n):
        a = a + vprod[i]
        qdd[i] = (u[i] - ca.dot(U[i], a)) / D[i]
        a = a + motion.axes[i] * qdd[i]
    return ca.vertcat(*qdd)


def mass_matrix(spec: RobotSpec, motion: ChainMotion) -> ca.SX:
    """M(q) by the composite-rigid-body algorithm: M_ij = S_iᵀ I^c_max(i,j) S_j (O(n²)).

    I^c_j is the spatial inertia of links j..n together; one frame for all links makes it
    a plain suffix sum.
    """
    n = spec.n
    composite = cast("list[ca.SX]", [None] * n)  # filled for j = n-1..0
    total = ca.SX.zeros(3, 3)
    for j in reversed(range(n)):
        link = spec.links[j]
        total = total + _spatial_inertia(link.mass, link.inertia, motion.coms[j])
        composite[j] = total
    M = ca.SX.zeros(n, n)
    for j in range(n):
        F = composite[j] @ motion.axes[j]
        for i in range(j + 1):
            M[i, j] = M[j, i] = ca.dot(motion.axes[i], F)
    return M


def tip_jacobian(motion: ChainMotion) -> ca.SX:
    """J(q) = ∂p/∂q: column i is k × (p − o_i) for joint i at o_i (S_i = (1, o_iy, −o_ix))."""
    p = motion.p
    return ca.horzcat(*[ca.vertcat(S[1] - p[1], p[0] + S[2]) for S in motion.axes])


ABA_FROM_LINKS = 7
"""From this many links on, the controller's M⁻¹Jᵀ and index use the articulated-body algorithm."""


@dataclass(frozen=True)
class AbsoluteMotion:
    """cos and sin of the absolute link angles θ_l = q_1 + … + q_l, their rates ω_l, and the tip's
    position and velocity: the O(n) forward pass of the plant."""

    cos: list[ca.SX]
    sin: list[ca.SX]
    rates: list[ca.SX]
    p: ca.SX
    pdot: ca.SX


def absolute_motion(spec: RobotSpec, q: ca.SX, qd: ca.SX) -> AbsoluteMotion:
    """p = Σ L_l (cos θ_l, sin θ_l) and ṗ = Σ L_l ω_l (−sin θ_l, cos θ_l)."""
    cos: list[ca.SX] = []
    sin: list[ca.SX] = []
    rates: list[ca.SX] = []
    theta: ca.SX | int = 0
    omega: ca.SX | int = 0
    p, pdot = ca.SX.zeros(TASK_DIM), ca.SX.zeros(TASK_DIM)
    for i, link in enumerate(spec.links):
        theta, omega = theta + q[i], omega + qd[i]
        c, s = ca.cos(theta), ca.sin(theta)
        cos.append(c)
        sin.append(s)
        rates.append(omega)
        p = p + link.length * ca.vertcat(c, s)
        pdot = pdot + link.length * omega * ca.vertcat(-s, c)
    return AbsoluteMotion(cos, sin, rates, p, pdot)


def _pair_inertias(spec: RobotSpec) -> list[list[float]]:
    """B_ll' = Σ_{k ≥ max(l, l')} m_k a_kl a_kl', with a_kl = L_l for l < k and the COM distance for l = k.

    The COM of link k is Σ_{l<k} L_l e(θ_l) + c_k e(θ_k), so the kinetic energy in the absolute
    angles is ½ Σ B_ll' cos(θ_l − θ_l') ω_l ω_l' + ½ Σ I_l ω_l²: plain numbers times one cosine.
    """
    links, n = spec.links, spec.n

    def arm(k: int, l: int) -> float:
        return links[l].length if l < k else links[k].com

    return [[sum(links[k].mass * arm(k, l) * arm(k, j) for k in range(max(l, j), n)) for j in range(n)]
            for l in range(n)]


def absolute_angle_dynamics(spec: RobotSpec, motion: AbsoluteMotion, tau: ca.SX, tip_force: ca.SX) -> ca.SX:
    """q̈ = M⁻¹(τ + JᵀF − h), solved in the absolute angles θ = T q (T lower triangular ones).

    There M becomes A = T⁻ᵀ M T⁻¹ with A_ll = B_ll + I_l and A_ll' = B_ll' cos(θ_l − θ_l'), and
    the velocity terms are centripetal only, Σ_l' B_ll' sin(θ_l − θ_l') ω_l'²; the joint torques
    enter as τ_l − τ_(l+1), the tip force as L_l e⊥(θ_l)·F. So A θ̈ = T⁻ᵀ(τ + JᵀF) − h_θ is one
    unrolled LDLᵀ solve and q̈ = T⁻¹θ̈ a difference. The same dynamics as CRBA + Newton–Euler
    (tests/integration/test_dynamics*.py), in 119 against 208 operations at n = 3 (906 against 955 for
    the articulated-body algorithm at n = 8).
    """
    n = spec.n
    c, s, omega = motion.cos, motion.sin, motion.rates
    B = _pair_inertias(spec)
    A = ca.SX.zeros(n, n)
    centripetal = [ca.SX(0.0)] * n
    for l in range(n):
        A[l, l] = B[l][l] + spec.links[l].inertia
        for j in range(l + 1, n):
            A[l, j] = A[j, l] = B[l][j] * (c[l] * c[j] + s[l] * s[j])
            coupling = B[l][j] * (s[l] * c[j] - c[l] * s[j])  # B_lj sin(θ_l − θ_j)
            centripetal[l] = centripetal[l] + coupling * omega[j] ** 2
            centripetal[j] = centripetal[j] - coupling * omega[l] ** 2
    rhs = []
    for l, link in enumerate(spec.links):
        torque = tau[l] - tau[l + 1] if l + 1 < n else tau[l]
        rhs.append(torque + link.length * (c[l] * tip_force[1] - s[l] * tip_force[0]) - centripetal[l])
    theta_dd = spd_solve(A, ca.vertcat(*rhs), reciprocal=True)
    return ca.vertcat(theta_dd[0], *[theta_dd[i] - theta_dd[i - 1] for i in range(1, n)])


ABA_PLANT_FROM = 9
"""From this many links on, the plant uses the articulated-body algorithm (the absolute-angle
form's A is dense and its LDLᵀ O(n³): 1177 against 1095 operations at n = 9)."""


def planar_plant(spec: RobotSpec, q: ca.SX, qd: ca.SX, tau: ca.SX, wall) -> tuple[ca.SX, ca.SX, ca.SX]:
    """(q̈, p, F) of the plant, F = wall(p, ṗ) the tip force; whichever exact method is cheaper for n.

    Short chains: the absolute-angle form above; from ABA_PLANT_FROM links on the O(n)
    articulated-body algorithm (the tip position and velocity from the same forward pass).
    """
    motion: ChainMotion | AbsoluteMotion
    if spec.n >= ABA_PLANT_FROM:
        motion = chain_motion(spec, q, qd)
        force = wall(motion.p, motion.pdot)
        return articulated_body(spec, motion, qd, tau, force), motion.p, force
    motion = absolute_motion(spec, q, qd)
    force = wall(motion.p, motion.pdot)
    return absolute_angle_dynamics(spec, motion, tau, force), motion.p, force


def build_arm(spec: RobotSpec) -> ArmExpressions:
    """Build p, J, J̇q̇, M, h and Λ⁻¹ for `spec`.

    M⁻¹Jᵀ is two articulated-body solves at rest (unit tip forces, no torque): O(n), where
    a symbolic solve of M would be O(n³) with O(n²) divisions.
    """
    n = spec.n
    q = ca.SX.sym("q", n)
    qd = ca.SX.sym("qd", n)
    motion = chain_motion(spec, q, qd)
    p = motion.p
    J = tip_jacobian(motion)
    Jdot_qd = ca.jtimes(J @ qd, q, qd)
    M = mass_matrix(spec, motion)
    h = bias_torque(spec, q, qd)
    at_rest = chain_motion(spec, q, ca.SX.zeros(n))
    zero = ca.SX.zeros(n)
    Minv_JT = ca.horzcat(
        *[articulated_body(spec, at_rest, zero, zero, ca.SX(e)) for e in ([1.0, 0.0], [0.0, 1.0])]
    )
    Linv = J @ Minv_JT
    return ArmExpressions(spec, q, qd, p, J, Jdot_qd, M, h, Minv_JT, Linv)


def impact_index(model, u: ca.SX) -> ca.SX:
    """m(q; u) = uᵀ J M⁻¹ Jᵀ u (eq. 11/17/18) for a direction u (not normalised here).

    Planar chains of ABA_FROM_LINKS links or more: one articulated-body solve at rest with the
    tip force u gives w = M⁻¹Jᵀu and m = (Jᵀu)·w, half the work of the Hessian–vector product
    through uᵀΛ⁻¹u (at n = 20 the null kernel drops from 49k to 39k instructions). Shorter
    chains and spatial models keep uᵀΛ⁻¹u: the reproduction's IPOPT start configurations
    (several nearly equal local maxima for the 3-link arm) depend on that form.
    """
    if isinstance(model, ArmExpressions) and model.n >= ABA_FROM_LINKS:
        zero = ca.SX.zeros(model.n)
        at_rest = chain_motion(model.spec, model.q, zero)
        return ca.dot(model.J.T @ u, articulated_body(model.spec, at_rest, zero, zero, u))
    return interface.impact_index(model, u)

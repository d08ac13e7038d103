"""Exact kinematics and rigid-body dynamics of a planar n-link arm, as CasADi SX.

Conventions (formulation.md): base at the origin, relative joint angles, absolute
angle of link i is q_1 + ... + q_i, no gravity.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from .robot import TASK_DIM, RobotSpec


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
    def n(self) -> int:
        return self.spec.n

    @property
    def task_dim(self) -> int:
        return TASK_DIM

    @property
    def g(self) -> ca.SX:
        """Gravity torque: zero, the planar arm moves in a horizontal plane (formulation.md)."""
        return ca.SX.zeros(self.spec.n)


def _points(spec: RobotSpec, q: ca.SX) -> tuple[list[ca.SX], list[ca.SX], list[ca.SX]]:
    """Absolute link angles, centre-of-mass positions and the tip position."""
    angles, coms = [], []
    theta = 0
    joint = ca.SX.zeros(TASK_DIM)
    for i, link in enumerate(spec.links):
        theta = theta + q[i]
        axis = ca.vertcat(ca.cos(theta), ca.sin(theta))
        angles.append(theta)
        coms.append(joint + link.com * axis)
        joint = joint + link.length * axis
    return angles, coms, joint


def mass_matrix(spec: RobotSpec, q: ca.SX) -> ca.SX:
    """M(q) = sum_i m_i Jc_i^T Jc_i + I_i Jw_i^T Jw_i."""
    angles, coms, _ = _points(spec, q)
    M = ca.SX.zeros(spec.n, spec.n)
    for link, theta, com in zip(spec.links, angles, coms):
        Jc = ca.jacobian(com, q)
        Jw = ca.jacobian(theta, q)
        M += link.mass * (Jc.T @ Jc) + link.inertia * (Jw.T @ Jw)
    return ca.simplify(M) if spec.n <= 3 else M


def _cross(a: ca.SX, b: ca.SX) -> ca.SX:
    """z-component of the planar cross product a × b."""
    return a[0] * b[1] - a[1] * b[0]


def bias_torque(spec: RobotSpec, q: ca.SX, qd: ca.SX) -> ca.SX:
    """h(q, q̇) = C(q, q̇) q̇ by recursive Newton–Euler with q̈ = 0 (O(n)).

    Identical to the Christoffel form ∂(M q̇)/∂q·q̇ − ½∂(q̇ᵀMq̇)/∂q of
    formulation.md (the tests check this), in about a fifth of the operations.
    With q̈ = 0 every angular acceleration vanishes, so only centripetal terms remain.
    """
    theta, omega = 0, 0
    acc = ca.SX.zeros(TASK_DIM)  # acceleration of joint i's origin
    links, coms, acc_com = [], [], []
    for i, link in enumerate(spec.links):
        theta, omega = theta + q[i], omega + qd[i]
        axis = ca.vertcat(ca.cos(theta), ca.sin(theta))
        acc_com.append(acc - omega**2 * link.com * axis)
        links.append(link.length * axis)
        coms.append(link.com * axis)
        acc = acc - omega**2 * link.length * axis
    force = ca.SX.zeros(TASK_DIM)  # force transmitted through joint i+1 to the links beyond
    moment = 0
    tau = [None] * spec.n
    for i in reversed(range(spec.n)):
        mass = spec.links[i].mass
        moment = moment + _cross(links[i], force) + mass * _cross(coms[i], acc_com[i])
        force = force + mass * acc_com[i]
        tau[i] = moment
    return ca.vertcat(*tau)


def build_arm(spec: RobotSpec) -> ArmExpressions:
    """Build p, J, J̇q̇, M, h and Λ⁻¹ for `spec`."""
    n = spec.n
    q = ca.SX.sym("q", n)
    qd = ca.SX.sym("qd", n)
    _, _, p = _points(spec, q)
    J = ca.jacobian(p, q)
    Jdot_qd = ca.jtimes(J @ qd, q, qd)
    M = mass_matrix(spec, q)
    h = bias_torque(spec, q, qd)
    Minv_JT = ca.solve(M, J.T)
    Linv = J @ Minv_JT
    return ArmExpressions(spec, q, qd, p, J, Jdot_qd, M, h, Minv_JT, Linv)


def impact_index(arm: ArmExpressions, u: ca.SX) -> ca.SX:
    """m(q; u) = u^T J M^-1 J^T u (eq. 11/17/18) for a direction u (not normalised here)."""
    return ca.bilin(arm.Linv, u, u)


def kinetic_energy(arm: ArmExpressions) -> ca.SX:
    """T = 1/2 qd^T M qd."""
    return 0.5 * ca.bilin(arm.M, arm.qd, arm.qd)

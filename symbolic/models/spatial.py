"""Exact kinematics and rigid-body dynamics of a spatial serial chain, as CasADi SX.

All spatial vectors are Plücker coordinates in the base frame about the base origin
(angular part first), so that composite inertias are plain sums:

- joint i's motion subspace S_i = (w_i, o_i × w_i), w_i its world axis, o_i its origin;
- M by the composite-rigid-body algorithm: M_ij = S_iᵀ I^c_j S_j (i ≤ j), I^c_j = Σ_{k ≥ j} I_k;
- h by recursive Newton–Euler with q̈ = 0 and no gravity; g = S_iᵀ I^c_i (0, −gravity)
  (RNEA with q̇ = q̈ = 0, which needs only the composites);
- J̇q̇ is the classical acceleration of the tool point at q̈ = 0, from the same forward pass.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .interface import inverse_task_inertia
from .urdf_chain import SpatialChain


@dataclass(frozen=True)
class SpatialExpressions:
    """Symbols q, qd and the model quantities of the interface (see interface.py)."""

    chain: SpatialChain
    q: ca.SX
    qd: ca.SX
    p: ca.SX
    J: ca.SX
    Jdot_qd: ca.SX
    M: ca.SX
    h: ca.SX
    g: ca.SX
    Minv_JT: ca.SX
    Linv: ca.SX

    @property
    def n(self) -> int:
        return self.chain.n

    @property
    def task_dim(self) -> int:
        return self.chain.task_dim

    @property
    def task_joints(self) -> tuple[int, ...] | None:
        """The KD-JSD split (0-based) that `kdjsd.decompose` uses by default."""
        return self.chain.task_joints


def _const(a: np.ndarray) -> ca.DM:
    """A constant with round-off zeros (cos(π/2) = 6e-17) made exact, so SX drops their terms."""
    a = np.array(a, dtype=float)
    a[np.abs(a) < 1e-14] = 0.0
    return ca.DM(a)


def _rot(axis: np.ndarray, angle: ca.SX) -> ca.SX:
    """Rodrigues rotation about a constant unit axis."""
    x, y, z = axis
    K = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
    return _const(np.eye(3)) + ca.sin(angle) * _const(K) + (1 - ca.cos(angle)) * _const(K @ K)


@dataclass
class _Body:
    """World-frame kinematics of one moving body and its spatial inertia about the origin."""

    w: ca.SX  # joint axis (world)
    o: ca.SX  # joint origin (world)
    R: ca.SX  # body orientation
    mass: float
    s: ca.SX  # first moment m·c (world)
    I_O: ca.SX  # rotational inertia about the world origin


def _bodies(chain: SpatialChain, q: ca.SX) -> list[_Body]:
    R, o = ca.SX.eye(3), ca.SX.zeros(3)
    out = []
    for i, joint in enumerate(chain.joints):
        origin = np.array(joint.origin)
        R_joint = R @ _const(origin[:3, :3])
        o = o + R @ _const(origin[:3, 3])
        axis = np.array(joint.axis)
        w = R_joint @ _const(axis)
        R = R_joint @ _rot(axis, q[i])
        body = joint.body
        c = o + R @ _const(np.array(body.com))
        I_c = R @ _const(np.array(body.inertia)) @ R.T
        I_O = I_c + body.mass * (ca.dot(c, c) * ca.SX.eye(3) - c @ c.T)
        out.append(_Body(w=w, o=o, R=R, mass=body.mass, s=body.mass * c, I_O=I_O))
    return out


def _apply(mass, s, I_O, m_ang: ca.SX, m_lin: ca.SX) -> tuple[ca.SX, ca.SX]:
    """Spatial inertia (about the origin) times a motion vector: (I_O w + s × v, m v − s × w)."""
    return I_O @ m_ang + ca.cross(s, m_lin), mass * m_lin - ca.cross(s, m_ang)


def _mass_matrix(bodies: list[_Body], S: list[tuple[ca.SX, ca.SX]]) -> tuple[ca.SX, list]:
    n = len(bodies)
    composites = [None] * n
    mass, s, I_O = 0.0, ca.SX.zeros(3), ca.SX.zeros(3, 3)
    for j in reversed(range(n)):
        b = bodies[j]
        mass, s, I_O = mass + b.mass, s + b.s, I_O + b.I_O
        composites[j] = (mass, s, I_O)
    M = ca.SX.zeros(n, n)
    for j in range(n):
        n_j, f_j = _apply(*composites[j], *S[j])
        for i in range(j + 1):
            M[i, j] = ca.dot(S[i][0], n_j) + ca.dot(S[i][1], f_j)
            M[j, i] = M[i, j]
    return M, composites


def _gravity(S, composites, gravity: np.ndarray) -> ca.SX:
    if not np.any(gravity):
        return ca.SX.zeros(len(S))
    a0_lin = _const(-gravity)
    out = []
    for (w, v), (mass, s, _) in zip(S, composites):
        out.append(ca.dot(w, ca.cross(s, a0_lin)) + mass * ca.dot(v, a0_lin))
    return ca.vertcat(*out)


def _rnea_velocity(bodies, S, qd, tool: ca.SX):
    """h (q̈ = 0, no gravity) and the tool point's classical acceleration at q̈ = 0."""
    n = len(bodies)
    om, vo = ca.SX.zeros(3), ca.SX.zeros(3)  # spatial velocity (ω, v at the origin)
    al, ao = ca.SX.zeros(3), ca.SX.zeros(3)  # spatial acceleration
    forces = []
    for i in range(n):
        w, u = S[i]
        om, vo = om + w * qd[i], vo + u * qd[i]
        # a_i = a_{i-1} + v_i ×_m S_i q̇_i
        al = al + ca.cross(om, w) * qd[i]
        ao = ao + (ca.cross(om, u) + ca.cross(vo, w)) * qd[i]
        b = bodies[i]
        ia_n, ia_f = _apply(b.mass, b.s, b.I_O, al, ao)
        iv_n, iv_f = _apply(b.mass, b.s, b.I_O, om, vo)
        # f_i = I a + v ×_f I v
        forces.append((ia_n + ca.cross(om, iv_n) + ca.cross(vo, iv_f), ia_f + ca.cross(om, iv_f)))
    tau = [None] * n
    fn, ff = ca.SX.zeros(3), ca.SX.zeros(3)
    for i in reversed(range(n)):
        fn, ff = fn + forces[i][0], ff + forces[i][1]
        tau[i] = ca.dot(S[i][0], fn) + ca.dot(S[i][1], ff)
    pdot = vo + ca.cross(om, tool)
    tool_acc = ao + ca.cross(al, tool) + ca.cross(om, pdot)
    return ca.vertcat(*tau), tool_acc


def tool_jacobian(chain: SpatialChain) -> tuple[ca.SX, ca.SX]:
    """(q, J) only: the kinematics the split measurement needs, without the dynamics."""
    q = ca.SX.sym("q", chain.n)
    bodies = _bodies(chain, q)
    return q, _tool_point_jacobian(chain, bodies)[1]


def _tool_point_jacobian(chain: SpatialChain, bodies: list[_Body]) -> tuple[ca.SX, ca.SX]:
    last = bodies[-1]
    p = last.o + last.R @ _const(np.array(chain.tool_point))
    return p, ca.horzcat(*[ca.cross(b.w, p - b.o) for b in bodies])


def build_spatial(chain: SpatialChain) -> SpatialExpressions:
    """Build p, J, J̇q̇, M, h, g, M⁻¹Jᵀ and Λ⁻¹ for `chain`."""
    n = chain.n
    q = ca.SX.sym("q", n)
    qd = ca.SX.sym("qd", n)
    bodies = _bodies(chain, q)
    S = [(b.w, ca.cross(b.o, b.w)) for b in bodies]
    p, J = _tool_point_jacobian(chain, bodies)
    M, composites = _mass_matrix(bodies, S)
    g = _gravity(S, composites, np.array(chain.gravity))
    h, Jdot_qd = _rnea_velocity(bodies, S, qd, p)
    Minv_JT, Linv = inverse_task_inertia(J, M)
    return SpatialExpressions(chain, q, qd, p, J, Jdot_qd, M, h, g, Minv_JT, Linv)

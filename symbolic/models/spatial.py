"""Exact kinematics and rigid-body dynamics of a spatial serial chain, as CasADi SX.

Spatial vectors are Plücker coordinates (angular part first), either in the base frame about the
base origin (J, g: S_i = (w_i, o_i × w_i), w_i joint i's world axis, o_i its origin) or in each
body's own frame about its origin (M, h, J̇q̇: S_i = (a_i, 0), a constant axis):

- M by the composite-rigid-body algorithm in body frames (`_mass_matrix`): there the joint axes
  and the URDF origins are constants and a joint rotation is sparse, so M costs 632 SX
  instructions for Panda against 1659 for the same algorithm in world coordinates, and
  everything differentiated through M (Λ⁻¹, ∇m, the null terms) shrinks with it;
- h by recursive Newton–Euler with q̈ = 0 and no gravity, in body frames too; J̇q̇ is the
  classical acceleration of the tool point at q̈ = 0, from the same forward pass;
- g = S_iᵀ I^c_i (0, −gravity) in world coordinates (RNEA with q̇ = q̈ = 0, which needs only the
  composite masses and first moments).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast, overload

import casadi as ca
import numpy as np

from nullimpact.description.urdf_chain import SpatialChain
from nullimpact.symbolic.models.interface import inverse_task_inertia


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
    def robot(self) -> SpatialChain:
        """The description these expressions were built from."""
        return self.chain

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
    """Rodrigues rotation about a constant unit axis a: cos·(1 − a aᵀ) + sin·[a]× + a aᵀ.

    (The form 1 + sin K + (1 − cos) K² is the same matrix; this one leaves exactly cos, ±sin
    and 1 in the entries of an axis-aligned joint, with no 1 − (1 − cos) to evaluate.)
    """
    x, y, z = axis
    K = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
    aa = np.outer(axis, axis)
    return ca.cos(angle) * _const(np.eye(3) - aa) + ca.sin(angle) * _const(K) + _const(aa)


@dataclass
class _Body:
    """World-frame kinematics of one moving body, its mass and first moment."""

    w: ca.SX  # joint axis (world)
    o: ca.SX  # joint origin (world)
    R: ca.SX  # body orientation
    mass: float
    s: ca.SX  # first moment m·c (world)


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
        out.append(_Body(w=w, o=o, R=R, mass=body.mass, s=body.mass * c))
    return out


def _apply(mass, s, I_O, m_ang: ca.SX, m_lin: ca.SX) -> tuple[ca.SX, ca.SX]:
    """Spatial inertia (about the frame origin) times a motion vector: (I_O w + s × v, m v − s × w)."""
    return I_O @ m_ang + ca.cross(s, m_lin), mass * m_lin - ca.cross(s, m_ang)


def local_transforms(chain: SpatialChain, q: ca.SX) -> list[tuple[ca.SX, ca.DM]]:
    """(R_i, p_i) per joint: body i's orientation and origin in its parent body's frame."""
    out: list[tuple[ca.SX, ca.DM]] = []
    for i, joint in enumerate(chain.joints):
        origin = np.array(joint.origin)
        out.append((_const(origin[:3, :3]) @ _rot(np.array(joint.axis), q[i]), _const(origin[:3, 3])))
    return out


def inertia_about_origin(body) -> np.ndarray:
    """A body's rotational inertia about its frame origin (body frame): I_c + m(c·c 1 − c cᵀ)."""
    c = np.array(body.com)
    return np.array(body.inertia) + body.mass * (c @ c * np.eye(3) - np.outer(c, c))


@overload
def symmetric(S: ca.SX) -> ca.SX: ...
@overload
def symmetric(S: ca.DM) -> ca.DM: ...
def symmetric(S: ca.SX | ca.DM) -> ca.SX | ca.DM:
    """S with its lower triangle taken from the upper one: the congruences R S Rᵀ here are
    symmetric in exact arithmetic, and computing each pair once saves a third of their products."""
    return ca.vertcat(*[ca.horzcat(*[S[min(i, j), max(i, j)] for j in range(3)]) for i in range(3)])


def _mass_matrix(chain: SpatialChain, local: list[tuple[ca.SX, ca.DM]]) -> ca.SX:
    """CRBA in body frames: composites (m, s = m c, I about the origin) from the tip inwards,
    then M_ij = a_iᵀ n_i for the force (n, f) = I^c_j S_j carried from body j down to body i."""
    n = chain.n
    composites = cast("list[tuple[ca.SX, ca.SX]]", [None] * n)  # filled for i = n-1..0
    m, s, I = 0.0, ca.SX.zeros(3), ca.SX.zeros(3, 3)
    for i in reversed(range(n)):
        body = chain.joints[i].body
        m, s, I = m + body.mass, s + _const(body.mass * np.array(body.com)), I + _const(inertia_about_origin(body))
        composites[i] = (s, I)
        if i == 0:
            break
        R, p = local[i]  # into the parent's frame: rotate, then the parallel-axis shift by p
        s = R @ s
        I = symmetric(R @ I @ R.T)
        P = np.array(p).ravel()
        I = symmetric(I + (2 * ca.dot(p, s) + m * float(P @ P)) * ca.SX.eye(3)
                      - s @ p.T - p @ s.T - m * _const(np.outer(P, P)))
        s = s + m * p
    M = ca.SX.zeros(n, n)
    axes = [_const(np.array(j.axis)) for j in chain.joints]
    for j in range(n):
        s, I = composites[j]
        n_j, f_j = I @ axes[j], ca.cross(axes[j], s)
        M[j, j] = ca.dot(axes[j], n_j)
        for i in reversed(range(j)):
            R, p = local[i + 1]
            f_j = R @ f_j
            n_j = R @ n_j + ca.cross(p, f_j)
            M[i, j] = M[j, i] = ca.dot(axes[i], n_j)
    return M


def _composite_first_moments(bodies: list[_Body]) -> list[tuple[float, ca.SX]]:
    """(mass, first moment) of each body and those beyond it (world frame), for g."""
    out = cast("list[tuple[float, ca.SX]]", [None] * len(bodies))  # filled for j = n-1..0
    mass, s = 0.0, ca.SX.zeros(3)
    for j in reversed(range(len(bodies))):
        mass, s = mass + bodies[j].mass, s + bodies[j].s
        out[j] = (mass, s)
    return out


def _gravity(S, composites, gravity: np.ndarray) -> ca.SX:
    if not np.any(gravity):
        return ca.SX.zeros(len(S))
    a0_lin = _const(-gravity)
    out = []
    for (w, v), (mass, s) in zip(S, composites, strict=False):
        out.append(ca.dot(w, ca.cross(s, a0_lin)) + mass * ca.dot(v, a0_lin))
    return ca.vertcat(*out)


def _rnea_velocity(chain: SpatialChain, local, qd, R_last: ca.SX):
    """h (q̈ = 0, no gravity) by RNEA in body frames, and the tool point's classical acceleration
    at q̈ = 0 (world coordinates; R_last is the last body's world orientation)."""
    n = chain.n
    om, v = ca.SX.zeros(3), ca.SX.zeros(3)  # spatial velocity (ω, v at the body origin)
    al, ao = ca.SX.zeros(3), ca.SX.zeros(3)  # spatial acceleration
    forces = []
    for i in range(n):
        R, p = local[i]
        a = _const(np.array(chain.joints[i].axis))
        al, ao = R.T @ al, R.T @ (ao + ca.cross(al, p))
        om, v = R.T @ om, R.T @ (v + ca.cross(om, p))
        om = om + a * qd[i]
        # a_i = a_{i-1} + v_i ×_m S_i q̇_i
        al, ao = al + ca.cross(om, a) * qd[i], ao + ca.cross(v, a) * qd[i]
        body = chain.joints[i].body
        args = (body.mass, _const(body.mass * np.array(body.com)), _const(inertia_about_origin(body)))
        ia_n, ia_f = _apply(*args, al, ao)
        iv_n, iv_f = _apply(*args, om, v)
        # f_i = I a + v ×_f I v
        forces.append((ia_n + ca.cross(om, iv_n) + ca.cross(v, iv_f), ia_f + ca.cross(om, iv_f)))
    tau = cast("list[ca.SX]", [None] * n)  # filled for i = n-1..0
    fn, ff = ca.SX.zeros(3), ca.SX.zeros(3)
    for i in reversed(range(n)):
        fn, ff = fn + forces[i][0], ff + forces[i][1]
        tau[i] = ca.dot(_const(np.array(chain.joints[i].axis)), fn)
        R, p = local[i]
        ff = R @ ff
        fn = R @ fn + ca.cross(p, ff)
    tool = _const(np.array(chain.tool_point))
    pdot = v + ca.cross(om, tool)
    tool_acc = ao + ca.cross(al, tool) + ca.cross(om, pdot)
    return ca.vertcat(*tau), R_last @ tool_acc


def tool_jacobian(chain: SpatialChain) -> tuple[ca.SX, ca.SX]:
    """(q, J) only: the kinematics the split measurement needs, without the dynamics."""
    q = ca.SX.sym("q", chain.n)
    bodies = _bodies(chain, q)
    return q, _tool_point_jacobian(chain, bodies)[1]


def _tool_point_jacobian(chain: SpatialChain, bodies: list[_Body]) -> tuple[ca.SX, ca.SX]:
    last = bodies[-1]
    p = last.o + last.R @ _const(np.array(chain.tool_point))
    return p, ca.horzcat(*[ca.cross(b.w, p - b.o) for b in bodies])


def body_points(chain: SpatialChain, q: ca.SX) -> ca.SX:
    """3×(n+2): the base origin, each moving joint's origin and the tool point (for drawing the arm)."""
    bodies = _bodies(chain, q)
    tool = _tool_point_jacobian(chain, bodies)[0]
    return ca.horzcat(ca.SX.zeros(3), *[b.o for b in bodies], tool)


def build_spatial(chain: SpatialChain) -> SpatialExpressions:
    """Build p, J, J̇q̇, M, h, g, M⁻¹Jᵀ and Λ⁻¹ for `chain`."""
    n = chain.n
    q = ca.SX.sym("q", n)
    qd = ca.SX.sym("qd", n)
    bodies = _bodies(chain, q)
    S = [(b.w, ca.cross(b.o, b.w)) for b in bodies]
    p, J = _tool_point_jacobian(chain, bodies)
    local = local_transforms(chain, q)
    M = _mass_matrix(chain, local)
    g = _gravity(S, _composite_first_moments(bodies), np.array(chain.gravity))
    h, Jdot_qd = _rnea_velocity(chain, local, qd, bodies[-1].R)
    Minv_JT, Linv = inverse_task_inertia(J, M)
    return SpatialExpressions(chain, q, qd, p, J, Jdot_qd, M, h, g, Minv_JT, Linv)

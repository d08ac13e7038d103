"""The spatial plant by the articulated-body algorithm in local (body) frames, as CasADi SX.

The plant of spatial.md, q̈ = M⁻¹(τ + JᵀF − h − g), evaluated without forming M: Featherstone's
three ABA passes, each body in its own frame. It is the same exact dynamics as the CRBA + LDLᵀ
of interface.forward_dynamics (tests compare both and Pinocchio's aba), at about a third of the
operations, because in body frames the joint axis and the URDF origins are constants: a z axis
picks one column, the rotations of the origins are signed permutations, and SX folds the zeros.
It is the RK4 stage's kernel (4 per substep), so its operation count is the run's cost.

Conventions: motion (ω, v) and force (n, f) in body coordinates about the body origin; a
spatial inertia is (A, B, C) with n = Aω + Bv, f = Bᵀω + Cv (A, C symmetric). The body frame is
the joint frame rotated by q_i about its axis (urdf_chain.py), so S_i = (a_i, 0).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import cast

import casadi as ca
import numpy as np

from nullimpact.description.urdf_chain import SpatialChain
from nullimpact.symbolic.models.spatial import _const, inertia_about_origin, local_transforms, symmetric


def _skew(p: ca.DM) -> ca.DM:
    return ca.vertcat(ca.horzcat(0, -p[2], p[1]), ca.horzcat(p[2], 0, -p[0]), ca.horzcat(-p[1], p[0], 0))


def _to_parent(R: ca.SX, p: ca.DM, A, B, C, n, f):
    """Inertia (A, B, C) and force (n, f) of a child frame expressed in its parent (X^T I X, X^T f).

    R: the child's orientation in the parent, p: its origin there. Rotate, then move the
    reference point from the child origin to the parent origin (P = [p]×):
    A ← A − BP + PBᵀ − PCP, B ← B + PC, C ← C; n ← n + p × f.
    """
    A, B, C = symmetric(R @ A @ R.T), R @ B @ R.T, symmetric(R @ C @ R.T)
    n, f = R @ n, R @ f
    P = _skew(p)
    BP = B @ P
    PC = P @ C
    A = symmetric(A - BP - BP.T - PC @ P)
    return A, B + PC, C, n + ca.cross(p, f), f


def plant_dynamics(chain: SpatialChain) -> Callable:
    """(q, qd, tau, normal, point, magnitude, tangential) -> (q̈, F) with the wall's force F = φ n + F_t
    on the tool point.

    The wall is the plane through `point` with unit `normal` (world): φ = magnitude(gap, speed)
    from the gap (p − point)·n and the normal speed ṗ·n (contact.normal_force), and F_t =
    tangential(φ, v, n) from the tool's velocity v (contact.friction_force; None: frictionless),
    all in the last body's frame (n carried into the body frames, one matrix-vector
    product per joint, not from the world pose). The logged world force rotates only F_t back,
    by the product of the joints' rotations (φ n is already in the world).
    """
    joints = chain.joints
    tool = _const(np.array(chain.tool_point))
    gravity = _const(np.array(chain.gravity))
    axes = [_const(np.array(j.axis)) for j in joints]
    inertias = []
    for j in joints:
        m, s = j.body.mass, j.body.mass * np.array(j.body.com)
        A = inertia_about_origin(j.body)
        skew_s = np.array([[0, -s[2], s[1]], [s[2], 0, -s[0]], [-s[1], s[0], 0]])
        inertias.append((_const(A), _const(skew_s), _const(m * np.eye(3))))

    def dynamics(q, qd, tau, normal, point, magnitude, tangential=None):
        n = len(joints)
        local = local_transforms(chain, q)
        R, p = [t[0] for t in local], [t[1] for t in local]
        om, v = ca.SX.zeros(3), ca.SX.zeros(3)
        n_i, gap = normal, -ca.dot(normal, point)  # n in the current body's frame; n·(o − point)
        bias_acc, pA = [], []
        IA: list[list[ca.SX | ca.DM]] = []  # constants until a child's inertia is added
        A: ca.SX | ca.DM  # a spatial inertia (A, B, C), constant or symbolic
        B: ca.SX | ca.DM
        C: ca.SX | ca.DM
        for i in range(n):
            Ri, pi = R[i], p[i]
            gap = gap + ca.dot(n_i, pi)
            n_i = Ri.T @ n_i
            a = axes[i]
            om_new = Ri.T @ om + a * qd[i]
            v = Ri.T @ (v + ca.cross(om, pi))
            om = om_new
            bias_acc.append((ca.cross(om, a) * qd[i], ca.cross(v, a) * qd[i]))  # v ×_m S q̇
            A, B, C = inertias[i]
            hn, hf = A @ om + B @ v, B.T @ om + C @ v  # I v
            IA.append([A, B, C])
            pA.append([ca.cross(om, hn) + ca.cross(v, hf), ca.cross(om, hf)])  # v ×_f I v
        v_tool = v + ca.cross(om, tool)
        phi = magnitude(gap + ca.dot(n_i, tool), ca.dot(n_i, v_tool))
        F_t = tangential(phi, v_tool, n_i) if tangential is not None else ca.SX.zeros(3)
        F_body = phi * n_i + F_t
        pA[-1][0] = pA[-1][0] - ca.cross(tool, F_body)  # the wall's force on the last body
        pA[-1][1] = pA[-1][1] - F_body

        # filled for i = n-1..0 before any read
        U = cast("list[tuple[ca.SX | ca.DM, ca.SX | ca.DM]]", [None] * n)
        Dinv = cast("list[ca.SX | ca.DM]", [None] * n)
        u = cast("list[ca.SX]", [None] * n)
        for i in reversed(range(n)):
            A, B, C = IA[i]
            a = axes[i]
            Un, Uf = A @ a, B.T @ a
            Dinv[i] = 1 / ca.dot(a, Un)
            u[i] = tau[i] - ca.dot(a, pA[i][0])
            U[i] = (Un, Uf)
            if i == 0:
                break
            Wn, Wf = Un * Dinv[i], Uf * Dinv[i]
            Aa, Ba, Ca = symmetric(A - Wn @ Un.T), B - Wn @ Uf.T, symmetric(C - Wf @ Uf.T)
            cn, cf = bias_acc[i]
            pn = pA[i][0] + Aa @ cn + Ba @ cf + Wn * u[i]
            pf = pA[i][1] + Ba.T @ cn + Ca @ cf + Wf * u[i]
            A2, B2, C2, n2, f2 = _to_parent(R[i], p[i], Aa, Ba, Ca, pn, pf)
            IA[i - 1] = [IA[i - 1][0] + A2, IA[i - 1][1] + B2, IA[i - 1][2] + C2]
            pA[i - 1] = [pA[i - 1][0] + n2, pA[i - 1][1] + f2]

        qdd = cast("list[ca.SX]", [None] * n)  # filled for i = 0..n-1
        al, ao = ca.SX.zeros(3), -gravity  # the base accelerates up at g: gravity on every body
        for i in range(n):
            al_new = R[i].T @ al + bias_acc[i][0]
            ao = R[i].T @ (ao + ca.cross(al, p[i])) + bias_acc[i][1]
            al = al_new
            qdd[i] = (u[i] - ca.dot(U[i][0], al) - ca.dot(U[i][1], ao)) * Dinv[i]
            al = al + axes[i] * qdd[i]
        if tangential is None:
            return ca.vertcat(*qdd), phi * normal
        to_world = R[0]
        for Ri in R[1:]:
            to_world = to_world @ Ri
        return ca.vertcat(*qdd), phi * normal + to_world @ F_t

    return dynamics

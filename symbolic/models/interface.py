"""The one model interface that the planar arm and the spatial arms both satisfy.

A model is a set of CasADi SX expressions in the symbols `q` and `qd` (n each):

- `p` (m), `J` = ∂p/∂q (m×n), `Jdot_qd` = J̇q̇ (m): the tool point, m = `task_dim`;
- `M` (n×n, SPD), `h` = C(q, q̇)q̇ (q̈ = 0, no gravity), `g` (gravity torque, q̇ = q̈ = 0);
- `Minv_JT` = M⁻¹Jᵀ and `Linv` = J M⁻¹ Jᵀ = Λ⁻¹ (m×m).

The plant is M q̈ + h + g = τ + JᵀF. Everything above `symbolic/models/` (KD-JSD, the index,
forward dynamics) is written against these fields only. Solves with M use the unrolled LDLᵀ
below (M is SPD), never a general symbolic inverse.
"""

from __future__ import annotations

from typing import Protocol, cast, runtime_checkable

import casadi as ca

from nullimpact.description.robot import Robot


@runtime_checkable
class ModelExpressions(Protocol):
    # Read-only members (properties): the models are frozen dataclasses.
    @property
    def q(self) -> ca.SX: ...

    @property
    def qd(self) -> ca.SX: ...

    @property
    def p(self) -> ca.SX: ...

    @property
    def J(self) -> ca.SX: ...

    @property
    def Jdot_qd(self) -> ca.SX: ...

    @property
    def M(self) -> ca.SX: ...

    @property
    def h(self) -> ca.SX: ...

    @property
    def Minv_JT(self) -> ca.SX: ...

    @property
    def Linv(self) -> ca.SX: ...

    @property
    def g(self) -> ca.SX: ...

    @property
    def n(self) -> int: ...

    @property
    def task_dim(self) -> int: ...

    @property
    def robot(self) -> Robot:
        """The description the expressions were built from (`nullimpact.description.robot.Robot`)."""
        ...


def ldl_factor(M: ca.SX, reciprocal: bool = False) -> tuple[ca.SX, ca.SX]:
    """Unrolled M = L D Lᵀ (L unit lower triangular, D = diag(d)) of a symmetric PD matrix.

    No pivoting: M is SPD, so every d_j > 0. Returns (L, d). `reciprocal`: multiply by 1/d_j
    instead of dividing by d_j. CasADi turns x·(1/d) back into x/d for a symbolic pivot, so what
    changes is a constant pivot (the first of the planar plant's absolute-angle form): its
    divisions become products, which gcc may not do itself (the same factor to rounding).
    """
    n = M.shape[0]
    L = [[ca.SX(1.0) if i == j else ca.SX(0.0) for j in range(n)] for i in range(n)]
    d = cast("list[ca.SX]", [None] * n)  # filled in order j = 0..n-1
    for j in range(n):
        d[j] = M[j, j] - sum((L[j][k] ** 2 * d[k] for k in range(j)), ca.SX(0.0))
        inv = 1 / d[j] if reciprocal else None
        for i in range(j + 1, n):
            rest = M[i, j] - sum((L[i][k] * L[j][k] * d[k] for k in range(j)), ca.SX(0.0))
            L[i][j] = rest * inv if inv is not None else rest / d[j]  # inv is not None iff reciprocal
    return ca.vertcat(*[ca.horzcat(*row) for row in L]), ca.vertcat(*d)


def _forward(L: ca.SX, B: ca.SX) -> ca.SX:
    """Y with L Y = B (unit lower triangular L)."""
    rows: list[ca.SX] = []
    for i in range(L.shape[0]):
        row = B[i, :]
        for k in range(i):
            row = row - L[i, k] * rows[k]
        rows.append(row)
    return ca.vertcat(*rows)


def _backward(L: ca.SX, B: ca.SX) -> ca.SX:
    """X with Lᵀ X = B (unit lower triangular L)."""
    n = L.shape[0]
    rows = cast("list[ca.SX]", [None] * n)  # filled in order i = n-1..0
    for i in reversed(range(n)):
        row = B[i, :]
        for k in range(i + 1, n):
            row = row - L[k, i] * rows[k]
        rows[i] = row
    return ca.vertcat(*rows)


def ldl_solve(L: ca.SX, d: ca.SX, B: ca.SX, reciprocal: bool = False) -> ca.SX:
    """X = M⁻¹B for M = L diag(d) Lᵀ (`reciprocal`: times 1/d_j, the factor's own reciprocals)."""
    Y = _forward(L, B)
    scale = ca.repmat(d, 1, B.shape[1])
    return _backward(L, Y * (1 / scale) if reciprocal else Y / scale)


def spd_solve(M: ca.SX, B: ca.SX, reciprocal: bool = False) -> ca.SX:
    """M⁻¹B for a symmetric positive definite M, by the unrolled LDLᵀ (`reciprocal`: see `ldl_factor`)."""
    L, d = ldl_factor(M, reciprocal)
    return ldl_solve(L, d, B, reciprocal)


def inverse_task_inertia(J: ca.SX, M: ca.SX) -> tuple[ca.SX, ca.SX]:
    """(M⁻¹Jᵀ, J M⁻¹ Jᵀ) by one LDLᵀ; Λ⁻¹ = Yᵀ D⁻¹ Y with Y = L⁻¹Jᵀ is symmetric by construction."""
    L, d = ldl_factor(M)
    Y = _forward(L, J.T)
    Z = Y / ca.repmat(d, 1, Y.shape[1])
    return _backward(L, Z), Y.T @ Z


def forward_dynamics(model: ModelExpressions, tau: ca.SX, F: ca.SX | None = None) -> ca.SX:
    """q̈ = M⁻¹(τ + JᵀF − h − g) (the plant of spatial.md; F = 0 without contact)."""
    rhs = tau - model.h - model.g
    if F is not None:
        rhs = rhs + model.J.T @ F
    return spd_solve(model.M, rhs)


def impact_index(model: ModelExpressions, u: ca.SX) -> ca.SX:
    """m(q; u) = uᵀ J M⁻¹ Jᵀ u for a direction u (not normalised here)."""
    return ca.bilin(model.Linv, u, u)


def index_gradient(model: ModelExpressions, u: ca.SX) -> ca.SX:
    """The exact ∇_q m(q; u) (CasADi reverse mode)."""
    return ca.gradient(impact_index(model, u), model.q)


def kinetic_energy(model: ModelExpressions) -> ca.SX:
    """T = ½ q̇ᵀ M q̇."""
    return 0.5 * ca.bilin(model.M, model.qd, model.qd)

"""Half-plane wall: linear spring with optional Kelvin–Voigt damping, clipped at zero."""

from __future__ import annotations

import casadi as ca


def wall_force(
    p: ca.SX, pdot: ca.SX, point: ca.SX, normal: ca.SX, stiffness: ca.SX, damping: ca.SX
) -> ca.SX:
    """Force on the end-effector from the wall through `point` with unit `normal`.

    The free side is (p − point)·normal > 0. With penetration δ = max(0, −gap),
    F = max(0, K_s δ − D ṗ·n) n while δ > 0, so the wall can push but never pull.
    """
    return normal_force(ca.dot(p - point, normal), ca.dot(pdot, normal), stiffness, damping) * normal


def normal_force(gap: ca.SX, normal_speed: ca.SX, stiffness: ca.SX, damping: ca.SX) -> ca.SX:
    """The magnitude of `wall_force` from the gap (p − point)·n and the normal speed ṗ·n alone
    (the force is along n, so a plant may compute these two projections its own way)."""
    depth = ca.fmax(0, -gap)
    magnitude = ca.fmax(0, stiffness * depth - damping * normal_speed)
    return ca.if_else(gap < 0, magnitude, 0)

"""The wall: a half-plane that pushes along its normal and rubs along itself.

Normal force, from the penetration δ = max(0, −gap) and its rate δ̇ = −ṗ·n:
- linear (the paper's): φ = K δ + D δ̇ (Kelvin–Voigt, D = 0 in the paper);
- Hunt–Crossley: φ = k δᵉ + λ δᵉ δ̇ (e = 1.5 for Hertz contact; Hunt and Crossley 1975,
  Marhefka and Orin 1999), continuous at the touch, so no force jump and no sticky pull;
both clipped at zero: the wall pushes, never pulls.

Friction: regularised Coulomb, F_t = −μ φ v_t / √(‖v_t‖² + ε²), with v_t the slip velocity in the
wall's plane. ‖F_t‖ < μ φ always, opposite to the slip, and smooth, so RK4 sees no switch.
A body region (`wall.model = "body"`): the half-plane is the surface of a free mass m_H behind the
region's spring k (the linear law, with optional Hunt–Crossley damping), displaced by d along
the normal; the contact's reaction −φ pushes it, m_H d̈ = −φ, so it recoils. 1/m_H = 0 is the fixed
wall exactly (d stays 0, and gap − 0 is the gap).

docs/sensing.md, "Walls"; docs/safety.md.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca


@dataclass(frozen=True)
class WallLaw:
    """The wall's parameters as symbols (theta's wall fields)."""

    stiffness: Any  # K (N/m), or k (N/m^e) of the Hunt-Crossley wall
    damping: Any  # D (N s/m) of the linear wall
    hc: Any  # 1: Hunt-Crossley, 0: linear
    exponent: Any  # e
    hc_damping: Any  # λ (N s/m^(e+1))
    friction: Any  # μ
    slip_velocity: Any  # ε (m/s)

    @classmethod
    def from_theta(cls, th: dict) -> WallLaw:
        return cls(th["wall_stiffness"], th["wall_damping"], th["hc"], th["hc_exponent"], th["hc_damping"],
                   th["friction"], th["slip_velocity"])


def normal_force(gap: ca.SX, normal_speed: ca.SX, law: WallLaw) -> ca.SX:
    """φ ≥ 0 from the gap (p − point)·n and the normal speed ṗ·n alone (a plant may compute these
    two projections its own way)."""
    depth = ca.fmax(0, -gap)
    linear = law.stiffness * depth - law.damping * normal_speed
    power = depth ** law.exponent
    hunt_crossley = power * (law.stiffness - law.hc_damping * normal_speed)
    magnitude = ca.fmax(0, ca.if_else(law.hc > 0.5, hunt_crossley, linear))
    return ca.if_else(gap < 0, magnitude, 0)


def friction_force(magnitude: ca.SX, velocity: ca.SX, normal: ca.SX, law: WallLaw) -> ca.SX:
    """F_t of the normal force φ = `magnitude` at a point moving at `velocity` (the same frame as `normal`)."""
    slip = velocity - ca.dot(velocity, normal) * normal
    # one division for all axes; the floor keeps 0/0 out where the slip and ε are both zero (a
    # hand-made theta; scenarios have ε > 0)
    scale = -law.friction * magnitude / ca.fmax(ca.sqrt(ca.sumsqr(slip) + law.slip_velocity**2), 1e-300)
    return scale * slip


def wall_contact(p: ca.SX, pdot: ca.SX, point: ca.SX, normal: ca.SX, law: WallLaw) -> tuple[ca.SX, ca.SX]:
    """(F, φ): the force on the end-effector from the wall through `point` with unit `normal`
    (free side (p − point)·n > 0), φ n + F_t, and its normal part φ."""
    magnitude = normal_force(ca.dot(p - point, normal), ca.dot(pdot, normal), law)
    return magnitude * normal + friction_force(magnitude, pdot, normal, law), magnitude


def wall_force(p: ca.SX, pdot: ca.SX, point: ca.SX, normal: ca.SX, law: WallLaw) -> ca.SX:
    """The force of `wall_contact` alone."""
    return wall_contact(p, pdot, point, normal, law)[0]


def partner_acceleration(magnitude: ca.SX, inv_mass: ca.SX) -> ca.SX:
    """d̈ of the contact partner (a body region of mass 1/inv_mass) under the reaction −φ."""
    return -magnitude * inv_mass

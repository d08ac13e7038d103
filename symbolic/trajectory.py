"""Desired straight-line path with a quintic speed blend (formulation.md, "Trajectory")."""

from __future__ import annotations

import casadi as ca


def speed_profile(t: ca.SX, speed: ca.SX, ramp: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
    """Arc length s, speed ṡ and acceleration s̈ along the path at time t.

    The speed follows the quintic smoothstep 10τ³ − 15τ⁴ + 6τ⁵ from 0 to `speed`
    over `ramp` seconds (C² continuous), then stays constant.
    """
    tau = ca.fmin(ca.fmax(t / ramp, 0), 1)
    s_ramp = speed * ramp * tau**4 * (2.5 - 3 * tau + tau**2)
    sd_ramp = speed * tau**3 * (10 - 15 * tau + 6 * tau**2)
    sdd_ramp = speed / ramp * 30 * tau**2 * (1 - tau) ** 2
    after = t >= ramp
    s = ca.if_else(after, 0.5 * speed * ramp + speed * (t - ramp), s_ramp)
    sd = ca.if_else(after, speed, sd_ramp)
    sdd = ca.if_else(after, 0, sdd_ramp)
    return s, sd, sdd


def desired(t: ca.SX, start: ca.SX, direction: ca.SX, speed: ca.SX, ramp: ca.SX):
    """p_d, ṗ_d, p̈_d at time t."""
    s, sd, sdd = speed_profile(t, speed, ramp)
    return start + s * direction, sd * direction, sdd * direction

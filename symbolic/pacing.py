"""The approach's pace: the path's timing as controller state, its speed limited online so that a
contact with a body region stays under ISO/TS 15066's transient force (docs/safety.md).

Two-body model (Annex A): a robot of reflected mass m_R meeting the region (m_H behind its spring
k) at speed v peaks at F = v √(μ k), μ = (1/m_H + 1/m_R)⁻¹. The contact normal n is unknown; it lies
within the cone of half-angle θ around the path direction v, and the reflected mass along it is
1/(nᵀ Λ⁻¹ n). The speed the region allows is that of the worst normal in the cone:

    v_allow(q) = F_lim √((1/m_H + g) / k),   g = min over the cone of nᵀ Λ⁻¹(q) n,

F_lim the transient limit less the margin. `worst_inverse_mass` bounds g from below in closed
form (exact for a planar task, conservative in 3-D), so v_allow never overstates the speed.

The path p_d = start + s v keeps its direction; its speed ṡ follows min(cruise, v_allow(q))
with the acceleration and jerk bounded (those of the nominal quintic ramp), so the speed never
exceeds the cruise speed and the tracking before the contact is as today's. Off, the reference is
the nominal quintic of time exactly (both are computed, one selected: the nominal run's
numbers do not change).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca

from nullimpact.symbolic import trajectory


def worst_inverse_mass(linv: Any, v: Any, cone: Any) -> Any:
    """A lower bound of min nᵀ A n over unit n within angle `cone` of unit `v` (A = Λ⁻¹, 2×2 or 3×3).

    n = cos α v + sin α w with w ⊥ v: nᵀAn = c² a + 2cs wᵀAv + s² wᵀAw ≥ c² a − 2cs b + s² e, with
    a = vᵀAv, b = ‖(I − vvᵀ)Av‖ and e the smallest eigenvalue of A on the plane ⊥ v (in 3-D its
    determinant is vᵀ adj(A) v). That is C + R cos(2α + φ) (C, D = (a ± e)/2, R = √(D² + b²),
    φ = atan2(b, D) ∈ [0, π]), whose minimum over α ∈ [0, θ] is at 2α = min(2θ, π − φ). Equality in
    2-D (w is ±the one perpendicular); in 3-D where one w minimises both terms. In 3-D the smallest
    eigenvalue of A is a lower bound too (the minimum over all directions), so the larger of the
    two is: it never says more than the worst direction of all.
    """
    m = v.shape[0]
    av = linv @ v
    a = ca.dot(v, av)
    b = ca.sqrt(ca.fmax(ca.sumsqr(av) - a**2, 0))
    rest = ca.trace(linv) - a  # the trace on the plane ⊥ v
    if m == 2:
        e = rest
    else:
        r = [linv[i, :].T for i in range(3)]
        adj = ca.horzcat(ca.cross(r[1], r[2]), ca.cross(r[2], r[0]), ca.cross(r[0], r[1]))
        det = ca.dot(v, adj @ v)
        e = 0.5 * (rest - ca.sqrt(ca.fmax(rest**2 - 4 * det, 0)))
    c, d = 0.5 * (a + e), 0.5 * (a - e)
    radius = ca.sqrt(d**2 + b**2)
    phase = ca.fmin(ca.atan2(b, d) + 2 * cone, ca.pi)
    bound = c + radius * ca.cos(phase)
    return bound if m == 2 else ca.fmax(bound, smallest_eigenvalue(linv))


def smallest_eigenvalue(a: Any) -> Any:
    """λ_min of a symmetric 3×3 matrix in closed form (the trigonometric solution of its
    characteristic cubic: Smith, Comm. ACM 4(4), 1961)."""
    q = ca.trace(a) / 3
    off = a[0, 1] ** 2 + a[0, 2] ** 2 + a[1, 2] ** 2
    p = ca.sqrt(ca.fmax(((a[0, 0] - q) ** 2 + (a[1, 1] - q) ** 2 + (a[2, 2] - q) ** 2 + 2 * off) / 6, 1e-300))
    r = ca.det((a - q * ca.SX.eye(3)) / p) / 2
    phi = ca.acos(ca.fmin(ca.fmax(r, -1), 1)) / 3
    return q + 2 * p * ca.cos(phi + 2 * ca.pi / 3)


def permissible_speed(linv: Any, p: dict) -> Any:
    """v_allow(q) (m/s) of the worst normal in the cone around the path direction."""
    g = worst_inverse_mass(linv, p["direction"], p["cone"])
    return p["limit_force"] * ca.sqrt((p["limit_inv_mass"] + ca.fmax(g, 0)) / p["limit_stiffness"])


@dataclass(frozen=True)
class Pace:
    """The reference at this sample and the path state after the period."""

    p_d: Any
    pd_dot: Any
    pd_ddot: Any
    path_next: Any  # s, ṡ, s̈ after the period and this period's target speed (the memory's `path`)
    arc: Any  # s at the sample and the acceleration held over the period (for the plant's log)


def pace(t: Any, linv: Any, path: Any, p: dict) -> Pace:
    """The path reference at time t and the paced path's next state.

    `path` = (s, ṡ, s̈, v*⁻) carried in the memory; `p` the theta (or the exported parameters) by
    name. The acceleration over the period is held constant: it follows the demand
    (j/a_max)(v* − ṡ) + (v* − v*⁻)/dt, clipped to ±a_max, changing by at most j·dt per period.
    The proportional part's gain is such that the demand never changes faster than the jerk allows
    at full acceleration, so the speed approaches a steady v* = min(cruise, v_allow) without
    overshoot; the feed-forward of the target's rate (v*⁻ the last period's target) removes the
    lag a proportional tracker has behind a falling target: a posture drifting heavier on the way in
    lowers v_allow, and the path must be at the new v_allow when the contact comes, not 1/gain later.
    """
    start, direction, cruise, dt = p["start"], p["direction"], p["speed"], p["dt"]
    nominal = trajectory.desired(t, start, direction, cruise, p["ramp_time"])
    s, v, a, last = path[0], path[1], path[2], path[3]
    a_max, jerk = p["limit_accel"], p["limit_jerk"]
    target = ca.fmin(cruise, permissible_speed(linv, p))
    rate = ca.if_else(last > 0, (target - last) / dt, 0)  # none at the first period (no last target)
    demand = ca.fmin(ca.fmax(jerk / a_max * (target - v) + rate, -a_max), a_max)
    change = jerk * dt
    a_new = a + ca.fmin(ca.fmax(demand - a, -change), change)
    v_new = ca.fmin(ca.fmax(v + a_new * dt, 0), cruise)
    a_held = (v_new - v) / dt  # the acceleration that gives v_new (the clip may shorten it)
    s_new = s + 0.5 * (v + v_new) * dt
    on = p["speed_limit"] > 0.5
    refs = [ca.if_else(on, limited, free) for limited, free in
            zip((start + s * direction, v * direction, a_held * direction), nominal, strict=True)]
    path_next = ca.if_else(on, ca.vertcat(s_new, v_new, a_held, target), path)
    return Pace(refs[0], refs[1], refs[2], path_next, ca.vertcat(s, v, a_held))


def arc_at(arc: Any, tau: Any) -> Any:
    """s a time τ into the period, from the sample's (s, ṡ, s̈ held)."""
    return arc[0] + arc[1] * tau + 0.5 * arc[2] * tau**2


def logged_target(t: Any, s: Any, p: dict) -> Any:
    """p_d for the plant's log: at arc length s when paced, else the nominal at time t."""
    free = trajectory.desired(t, p["start"], p["direction"], p["speed"], p["ramp_time"])[0]
    return ca.if_else(p["speed_limit"] > 0.5, p["start"] + s * p["direction"], free)

"""The default set-up of a spatial arm (spatial.md, "Environment and trajectory"), CasADi-free.

A start point in the dexterous workspace: the tool point at a seed configuration (Panda's
"ready" pose; an iiwa elbow-bent pose), a wall plane 0.15 m ahead of it along +x with its normal
(−1, 0, 0) pointing back at the arm, the paper's speed (0.4 m/s) and ramp (0.2 s). The path's
direction is α from −n and β about −n from a reference direction (default +y: α tilts the path
sideways, so gravity acts the same way at every α).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from nullimpact.description.urdf_chain import SpatialChain, axis_rotation
from nullimpact.errors import ConfigError

WALL_AHEAD = 0.15  # m between the start point and the plane, along −n
AZIMUTH_REFERENCE = (0.0, 1.0, 0.0)


@dataclass(frozen=True)
class SpatialDefaults:
    """Per-robot choices: IPOPT seed and task gains (kp, kd per axis; kn; κ)."""

    seed: tuple[float, ...]
    kp: float
    kd: float
    kn: float
    kappa: float


BUILTIN_DEFAULTS = {
    # Gains chosen by measurement (docs/spatial-arms.md, "Default spatial scenarios"): kd = 2√kp (critical
    # damping of each task axis), kp as for the planar arm's 150 s⁻²; kn and κ as the planar arm.
    "panda": SpatialDefaults((0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4), 150.0, 25.0, 50.0, 30.0),
    "iiwa14": SpatialDefaults((0.0, math.pi / 6, 0.0, -math.pi / 2, 0.0, math.pi / 3, 0.0), 150.0, 25.0, 50.0, 30.0),
}
GENERIC = SpatialDefaults((), 150.0, 25.0, 50.0, 30.0)


def defaults_for(chain: SpatialChain) -> SpatialDefaults:
    """The built-in robot's defaults, or mid-range seed and the generic gains for a user's arm."""
    found = BUILTIN_DEFAULTS.get(chain.name)
    if found is not None and len(found.seed) == chain.n:
        return found
    mid = [0.0 if j.continuous else 0.5 * (j.lower + j.upper) for j in chain.joints]
    return SpatialDefaults(tuple(mid), GENERIC.kp, GENERIC.kd, GENERIC.kn, GENERIC.kappa)


def chain_points(chain: SpatialChain, q: Sequence[float]) -> np.ndarray:
    """3×(n+2) base origin, joint origins and tool point (numpy; the library's body_points is the same)."""
    R, o = np.eye(3), np.zeros(3)
    points = [o.copy()]
    for joint, angle in zip(chain.joints, q, strict=False):
        origin = np.array(joint.origin)
        o = o + R @ origin[:3, 3]
        R = R @ origin[:3, :3] @ axis_rotation(np.array(joint.axis), float(angle))
        points.append(o.copy())
    points.append(o + R @ np.array(chain.tool_point))
    return np.column_stack(points)


def direction_3d(normal: Sequence[float], alpha_deg: float, beta_deg: float, reference: Sequence[float]) -> np.ndarray:
    """v = cos α (−n) + sin α (cos β e₁ + sin β e₂); e₁ is `reference` made orthogonal to n, e₂ = −n × e₁."""
    inward = -np.asarray(normal, float)
    e1 = azimuth_basis(normal, reference)
    e2 = np.cross(inward, e1)
    a, b = math.radians(alpha_deg), math.radians(beta_deg)
    return math.cos(a) * inward + math.sin(a) * (math.cos(b) * e1 + math.sin(b) * e2)


def azimuth_basis(normal: Sequence[float], reference: Sequence[float]) -> np.ndarray:
    """The unit direction β = 0: `reference` minus its component along the normal."""
    n = np.asarray(normal, float)
    ref = np.asarray(reference, float)
    e1 = ref - (ref @ n) * n
    size = float(np.linalg.norm(e1))
    if size < 1e-6:
        raise ConfigError(
            f"trajectory.azimuth_reference = {ref.tolist()} is parallel to wall.normal = {n.tolist()}: "
            "β needs a reference direction off the normal"
        )
    return e1 / size

"""The default set-up of a spatial arm (docs/theory/spatial.md), CasADi-free.

A start point in the dexterous workspace: the tool point at a seed configuration, a wall plane
0.15 m ahead of it with its normal pointing back at the arm, the paper's speed (0.4 m/s) and
ramp (0.2 s). The path's direction is α from −n and β about −n from a reference direction
(default +y: α tilts the path sideways, so gravity acts the same way at every α).

The built-in arms keep their documented set-ups (Panda's "ready" pose, an iiwa elbow-bent
pose, the wall along +x). Any other arm gets one fitted to its sampled workspace
(`fitted_setup`): a well-conditioned seed well inside its limits, and a wall direction along
which the tool can follow the study's whole family of paths.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike

from nullimpact.description import workspace
from nullimpact.description.urdf_chain import SpatialChain, axis_rotation
from nullimpact.errors import ConfigError

WALL_AHEAD = 0.15  # m between the start point and the plane, along −n
AZIMUTH_REFERENCE = (0.0, 1.0, 0.0)


@dataclass(frozen=True)
class SpatialDefaults:
    """Per-robot choices: IPOPT seed, task gains (kp, kd per axis; kn; κ) and the direction from
    the start into the wall (the wall's normal is its opposite)."""

    seed: tuple[float, ...]
    kp: float
    kd: float
    kn: float
    kappa: float
    inward: tuple[float, float, float] = (1.0, 0.0, 0.0)


BUILTIN_DEFAULTS = {
    # Gains chosen by measurement (docs/spatial-arms.md, "Default spatial scenarios"): kd = 2√kp (critical
    # damping of each task axis), kp as for the planar arm's 150 s⁻²; kn and κ as the planar arm.
    "panda": SpatialDefaults((0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4), 150.0, 25.0, 50.0, 30.0),
    "iiwa14": SpatialDefaults((0.0, math.pi / 6, 0.0, -math.pi / 2, 0.0, math.pi / 3, 0.0), 150.0, 25.0, 50.0, 30.0),
}
GENERIC = SpatialDefaults((), 150.0, 25.0, 50.0, 30.0)


def defaults_for(chain: SpatialChain) -> SpatialDefaults:
    """The built-in robot's documented defaults, or for any other arm a set-up chosen from its
    sampled workspace (`fitted_setup`) with the generic gains."""
    found = BUILTIN_DEFAULTS.get(chain.name)
    if found is not None and len(found.seed) == chain.n:
        return found
    seed, inward = fitted_setup(chain)
    return SpatialDefaults(seed, GENERIC.kp, GENERIC.kd, GENERIC.kn, GENERIC.kappa, inward)


PAPER_ALPHAS_DEG = (60.0, 45.0, 30.0, 0.0)
"""The paper study's misalignments (longest path first, so a failing set-up fails fast)."""
SIDE_BETAS_DEG = (90.0, 180.0, 270.0)
"""The other azimuths checked at α = 45°: the unknown-wall study turns the path about the normal."""
SEED_CANDIDATES = 8
DIRECTION_STEP = 0.01  # m between the checked points of a set-up's paths


def inward_candidates() -> list[np.ndarray]:
    """Directions into the wall, in order of preference: +x first (the built-ins' convention),
    then the other horizontal directions, then the same tilted 45° down."""
    out = []
    for tilt, azimuths in ((0.0, (0.0, 45.0, -45.0, 135.0, -135.0, 180.0)),  # not ±y: the β reference is +y
                           (-45.0, (0.0, 45.0, -45.0, 90.0, -90.0, 135.0, -135.0, 180.0))):
        for azimuth in azimuths:
            a, e = math.radians(azimuth), math.radians(tilt)
            out.append(np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)]))
    return out


def setup_paths(start: np.ndarray, inward: np.ndarray) -> list[np.ndarray]:
    """The tool paths a set-up should allow: straight from the start to the wall WALL_AHEAD away
    (and workspace.PAST_THE_WALL beyond) at the paper's α with β = 0, and at α = 45° for the other
    azimuths of the unknown-wall study; the longest first."""
    normal = -inward
    pairs = [(alpha, 0.0) for alpha in PAPER_ALPHAS_DEG] + [(45.0, beta) for beta in SIDE_BETAS_DEG]
    paths = []
    for alpha, beta in pairs:
        v = direction_3d(normal, alpha, beta, AZIMUTH_REFERENCE)
        length = (WALL_AHEAD + workspace.PAST_THE_WALL) / max(float(v @ inward), 1e-9)
        paths.append(workspace.straight(start, v, length, DIRECTION_STEP))
    return paths


@lru_cache(maxsize=32)
def fitted_setup(chain: SpatialChain) -> tuple[tuple[float, ...], tuple[float, float, float]]:
    """(seed, inward) for an arm without documented defaults, from its sampled workspace.

    Candidates are the SEED_CANDIDATES best-scored sampled postures (manipulability, split
    condition; at least SEED_MARGIN_SHARE of each range from the limits) and the directions of
    `inward_candidates`. A candidate passes when the tool can follow every `setup_paths` path
    within PATH_MARGIN_SHARE of the limits and away from the split's singularity; the first that
    passes is taken, else the one that allows the most paths (ties: the earlier). Deterministic.
    """
    ranked = workspace.ranked_postures(chain)
    best: tuple[int, tuple[float, ...], np.ndarray] = (-1, tuple(float(x) for x in ranked[0]), np.array([1.0, 0.0, 0.0]))
    for q in ranked[:SEED_CANDIDATES]:
        start = workspace.frames(chain, q).tool
        for inward in inward_candidates():
            paths = setup_paths(start, inward)
            passed = 0
            for path in paths:
                if not workspace.walk_path(chain, q, path).reachable:
                    break
                passed += 1
            seed = tuple(float(x) for x in q)
            if passed == len(paths):
                return seed, _triple(inward)
            if passed > best[0]:
                best = (passed, seed, inward)
    return best[1], _triple(best[2])


def _triple(v: np.ndarray) -> tuple[float, float, float]:
    return float(v[0]), float(v[1]), float(v[2])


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


def direction_3d(normal: ArrayLike, alpha_deg: float, beta_deg: float, reference: ArrayLike) -> np.ndarray:
    """v = cos α (−n) + sin α (cos β e₁ + sin β e₂); e₁ is `reference` made orthogonal to n, e₂ = −n × e₁."""
    inward = -np.asarray(normal, float)
    e1 = azimuth_basis(normal, reference)
    e2 = np.cross(inward, e1)
    a, b = math.radians(alpha_deg), math.radians(beta_deg)
    return math.cos(a) * inward + math.sin(a) * (math.cos(b) * e1 + math.sin(b) * e2)


def azimuth_basis(normal: ArrayLike, reference: ArrayLike) -> np.ndarray:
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

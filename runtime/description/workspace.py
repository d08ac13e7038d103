"""A spatial arm's workspace, sampled in numpy: where a default scenario may put its start and wall.

CasADi-free and deterministic (a seeded sampler). Used to give any URDF arm a set-up that fits
it (`spatial_setup.defaults_for`) and by the spatial preflight (`nullimpact.experiment.run`):

- a *posture score* prefers configurations far from singularities: the manipulability
  w = √det(J Jᵀ) of the tool point's 3×n Jacobian, and the condition of the KD-JSD split J_a;
- a *path check* walks a straight tool-point path with damped least-squares steps from a start
  posture, and reports whether the tool can follow it within a margin of every joint limit and
  with a bounded cond(J_a) (the controller's own guard against the split's singularity).

The walk is a feasibility check, not the controller: it proves that some joint path exists
along the task path with the stated margins, which is what a default scenario needs.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from nullimpact.description.urdf_chain import SpatialChain, axis_rotation

SEED_MARGIN_SHARE = 0.15
"""A default seed keeps at least this share of each joint's range from either limit."""

PATH_MARGIN_SHARE = 0.05
"""Along a default path the joints keep at least this share of their range from the limits."""

SPLIT_CONDITION_LIMIT = 1e3
"""cond(J_a) above which a posture counts as next to the split's singularity (the runtime's
default `limits.max_condition` is far higher; a default scenario should not come near it)."""

PAST_THE_WALL = 0.01
"""m a checked path runs beyond the wall plane: the impact's penetration, and more."""

JACOBIAN_CONDITION_LIMIT = 10.0
"""cond(J) above which a default path counts as next to a singularity of the arm: the run's own
guard is cond(J M⁻¹ Jᵀ) ≤ limits.max_condition (1,000 on the spatial arms), and cond(J)² with
the inertia's spread on top reaches it well before cond(J) itself does."""

SAMPLES = 4096
"""Postures sampled to find a seed (a fixed count and seed: the choice is deterministic)."""


@dataclass(frozen=True)
class Frames:
    """World-frame joint origins (n×3), unit joint axes (n×3) and the tool point (3)."""

    origins: np.ndarray
    axes: np.ndarray
    tool: np.ndarray


def frames(chain: SpatialChain, q: ArrayLike) -> Frames:
    """Forward kinematics of the chain's moving joints at q (the same convention as `chain_points`)."""
    R, o = np.eye(3), np.zeros(3)
    origins, axes = [], []
    for joint, angle in zip(chain.joints, np.asarray(q, float), strict=True):
        origin = np.array(joint.origin)
        o = o + R @ origin[:3, 3]
        R = R @ origin[:3, :3]
        axis = np.array(joint.axis, float)
        axes.append(R @ axis)
        origins.append(o.copy())
        R = R @ axis_rotation(axis, float(angle))
    return Frames(np.array(origins), np.array(axes), o + R @ np.array(chain.tool_point))


def jacobian(chain: SpatialChain, q: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """(J, p): the tool point's 3×n position Jacobian (revolute joints: aᵢ × (p − oᵢ)) and p."""
    f = frames(chain, q)
    return np.cross(f.axes, f.tool - f.origins).T, f.tool


def manipulability(J: np.ndarray) -> float:
    """√det(J Jᵀ): the volume of the velocity ellipsoid (0 at a singularity)."""
    return float(np.sqrt(max(np.linalg.det(J @ J.T), 0.0)))


def split_condition(J: np.ndarray, task_joints: Sequence[int]) -> float:
    """cond(J_a), J_a the columns of the task joints (inf when singular)."""
    s = np.linalg.svd(J[:, list(task_joints)], compute_uv=False)
    return float(s[0] / s[-1]) if s[-1] > 0 else float("inf")


def limits_box(chain: SpatialChain, share: float) -> tuple[np.ndarray, np.ndarray]:
    """Each joint's range shrunk by `share` of its width at both ends (continuous joints: ±π)."""
    lower = np.array([-np.pi if j.continuous else j.lower for j in chain.joints], float)
    upper = np.array([np.pi if j.continuous else j.upper for j in chain.joints], float)
    width = upper - lower
    return lower + share * width, upper - share * width


def posture_score(chain: SpatialChain, q: np.ndarray) -> float:
    """Manipulability, discounted where the split is ill-conditioned (0 when it is singular)."""
    J, _ = jacobian(chain, q)
    cond = split_condition(J, chain.task_joints or tuple(range(3)))
    return manipulability(J) / max(1.0, cond / 10.0) if np.isfinite(cond) else 0.0


def ranked_postures(chain: SpatialChain, count: int = SAMPLES, seed: int = 0) -> np.ndarray:
    """Sampled postures inside the seed margin, best score first (deterministic for a chain)."""
    lower, upper = limits_box(chain, SEED_MARGIN_SHARE)
    rng = np.random.default_rng(seed)
    qs = lower + rng.random((count, chain.n)) * (upper - lower)
    scores = np.array([posture_score(chain, q) for q in qs])
    return qs[np.argsort(-scores, kind="stable")]


@dataclass(frozen=True)
class PathCheck:
    """What walking a tool path found: reachable or not, why not, and the worst split condition."""

    reachable: bool
    reason: str
    worst_condition: float
    q_end: np.ndarray


Kinematics = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
"""q ↦ (J, p): the tool point's Jacobian and position (numpy `jacobian`, or a compiled model's)."""


def walk_path(chain: SpatialChain, q_start: np.ndarray, points: np.ndarray, margin_share: float = PATH_MARGIN_SHARE,
              condition_limit: float = SPLIT_CONDITION_LIMIT, tolerance: float = 1e-4,
              kinematics: Kinematics | None = None, jacobian_condition_limit: float = JACOBIAN_CONDITION_LIMIT) -> PathCheck:
    """Follow the tool points `points` (k×3, from the start's own tool point) with minimum-norm
    (damped least-squares) steps, as a controller without null-space motion would, and stop at
    the first point that takes a joint outside the margin box, is missed, or is next to a
    singularity: cond(J) over `jacobian_condition_limit` or cond(J_a) over `condition_limit`.
    The steps are not clipped to the limits: a real controller does not avoid them either."""
    lower, upper = limits_box(chain, margin_share)
    task = chain.task_joints or tuple(range(3))
    kin = kinematics or (lambda q: jacobian(chain, q))
    q = np.asarray(q_start, float).copy()
    worst = 0.0
    for k, target in enumerate(points):
        for _ in range(30):
            J, p = kin(q)
            err = target - p
            if float(np.linalg.norm(err)) < tolerance:
                break
            q = q + J.T @ np.linalg.solve(J @ J.T + 1e-8 * np.eye(3), err)
        J, p = kin(q)
        outside = np.flatnonzero((q < lower) | (q > upper))
        if outside.size:
            j = int(outside[0])
            return PathCheck(False, f"at point {k} of the path joint {chain.joints[j].name} leaves its range "
                             f"less {margin_share:.0%} ({q[j]:.3f} rad)", worst, q)
        miss = float(np.linalg.norm(target - p))
        if miss > 10 * tolerance:
            return PathCheck(False, f"the tool cannot reach point {k} of the path ({miss:.2g} m short)", worst, q)
        s = np.linalg.svd(J, compute_uv=False)
        if s[-1] <= 0 or s[0] / s[-1] > jacobian_condition_limit:
            return PathCheck(False, f"the path passes a singularity of the arm at point {k} "
                             f"(cond(J) = {s[0] / max(s[-1], 1e-300):.3g} > {jacobian_condition_limit:g})", worst, q)
        cond = split_condition(J, task)
        worst = max(worst, cond)
        if cond > condition_limit:
            return PathCheck(False, f"the path passes the KD-JSD split's singularity at point {k} "
                             f"(cond(J_a) = {cond:.3g} > {condition_limit:g})", worst, q)
    return PathCheck(True, "", worst, q)


def straight(start: np.ndarray, direction: np.ndarray, length: float, step: float = 0.005) -> np.ndarray:
    """Points every `step` m along start + s·direction, s ∈ [0, length]."""
    count = max(2, int(np.ceil(length / step)) + 1)
    return start + np.linspace(0.0, length, count)[:, None] * np.asarray(direction, float)

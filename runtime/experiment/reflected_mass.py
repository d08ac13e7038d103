"""The robot mass of ISO/TS 15066's two-body model, three ways (docs/safety.md).

- `crude_mass`: the standard's posture-free m_R = M/2 + m_L, M the moving links' total mass and
  m_L the payload (the project models none: 0).
- `reflected_mass`: the arm's true reflected mass along a unit direction u at a configuration,
  1/(uᵀ Λ⁻¹ u) with Λ⁻¹ = J M⁻¹ Jᵀ: the inverse of the paper's impact index.
- `worst_cone_mass`: the largest reflected mass over every unit contact normal within θ of the
  path direction v, max over the cone of 1/(nᵀ Λ⁻¹ n), computed exactly: the smallest value of the
  quadratic form nᵀ Λ⁻¹ n on the spherical cap. An interior minimiser is a stationary point of
  the form on the sphere, an eigenvector of Λ⁻¹; otherwise the minimum lies on the cap's rim.
  Planar (2-D) the rim is the two end directions ±θ; spatial it is a circle, searched on a grid
  and refined with a bounded scalar minimiser.

Pure NumPy/SciPy on Λ⁻¹ matrices; `reflected_masses` takes them from a generated model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, cast

import numpy as np
from scipy.optimize import minimize_scalar

from nullimpact.description.planar import RobotSpec
from nullimpact.description.urdf_chain import SpatialChain

if TYPE_CHECKING:
    from nullimpact.description.robot import Robot
    from nullimpact.model import Model

PAYLOAD_KG = 0.0
"""m_L of the crude mass: the project's arms carry no payload (docs/safety.md)."""

RIM_GRID = 720
"""Points on the cap's rim before the refinement (0.5° apart): the rim's form is a trigonometric
polynomial of degree 2 in the azimuth, so it has at most two minima, each bracketed by the grid."""
RIM_XATOL = 1e-12
"""rad: the bounded minimiser's tolerance on the rim's azimuth."""
EIGEN_CLUSTER_RTOL = 1e-12
"""Eigenvalues within this share of the largest one are one eigenspace (a degenerate Λ⁻¹)."""


def moving_mass(robot: Robot) -> float:
    """M: the total mass of the moving links (kg): the planar links, or the chain's bodies (every
    link a moving joint carries, fixed ones merged in; the base does not move)."""
    if isinstance(robot, RobotSpec):
        return float(sum(link.mass for link in robot.links))
    return float(sum(joint.body.mass for joint in cast(SpatialChain, robot).joints))


def crude_mass(robot: Robot, payload: float = PAYLOAD_KG) -> float:
    """The standard's posture-free robot mass m_R = M/2 + m_L (kg)."""
    return 0.5 * moving_mass(robot) + payload


def _unit(direction: np.ndarray) -> np.ndarray:
    u = np.asarray(direction, float).ravel()
    norm = float(np.linalg.norm(u))
    if not (math.isfinite(norm) and norm > 0):
        raise ValueError(f"direction {u.tolist()}: expected a non-zero finite vector")
    return u / norm


def _form(linv: np.ndarray) -> np.ndarray:
    a = np.asarray(linv, float)
    if a.ndim != 2 or a.shape[0] != a.shape[1] or a.shape[0] not in (2, 3):
        raise ValueError(f"Λ⁻¹ of shape {a.shape}: expected 2×2 (planar) or 3×3 (spatial)")
    return 0.5 * (a + a.T)


def reflected_mass(linv: np.ndarray, direction: np.ndarray) -> float:
    """1/(uᵀ Λ⁻¹ u) (kg): the mass the arm reflects along the unit direction u."""
    u = _unit(direction)
    return 1.0 / float(u @ _form(linv) @ u)


@dataclass(frozen=True)
class ConeWorst:
    """The worst contact normal within the cone: its reflected mass and where it lies."""

    mass: float  # kg, max over the cone of 1/(nᵀ Λ⁻¹ n)
    normal: tuple[float, ...]  # the unit normal n that reflects it
    angle_deg: float  # the angle between n and the path direction v
    on_rim: bool  # False: an eigenvector of Λ⁻¹ inside the cone; True: on the cone's rim


def _orthonormal_complement(v: np.ndarray) -> np.ndarray:
    """Rows: an orthonormal basis of v's orthogonal complement."""
    if v.size == 2:
        return np.array([[-v[1], v[0]]])
    _, _, vt = np.linalg.svd(v[None, :])
    return vt[1:]


def _interior_candidates(a: np.ndarray, v: np.ndarray, cos_theta: float) -> list[tuple[float, np.ndarray]]:
    """(value, n) for each eigenspace of Λ⁻¹ that meets the cap: its point closest to v (the
    projection of v onto it, normalised), where the form is that eigenvalue."""
    values, vectors = np.linalg.eigh(a)
    scale = max(float(np.abs(values).max()), 1e-300)
    out: list[tuple[float, np.ndarray]] = []
    i = 0
    while i < len(values):
        j = i + 1
        while j < len(values) and values[j] - values[i] <= EIGEN_CLUSTER_RTOL * scale:
            j += 1
        basis = vectors[:, i:j]
        proj = basis @ (basis.T @ v)
        norm = float(np.linalg.norm(proj))
        if norm >= cos_theta:  # the angle to v is arccos(norm) <= θ
            n = proj / norm if norm > 1e-15 else basis[:, 0]  # orthogonal to v: any of its vectors
            out.append((float(n @ a @ n), n))
        i = j
    return out


def _rim_minimum(a: np.ndarray, v: np.ndarray, theta: float) -> tuple[float, np.ndarray]:
    """The least value of nᵀ Λ⁻¹ n on the cap's rim (the directions exactly θ from v)."""
    c, s = math.cos(theta), math.sin(theta)
    w = _orthonormal_complement(v)
    if v.size == 2:  # the rim is the two end directions of the arc [−θ, θ]
        ends = [c * v + s * w[0], c * v - s * w[0]]
        values = [float(n @ a @ n) for n in ends]
        k = int(np.argmin(values))
        return values[k], ends[k]

    def point(psi: float | np.ndarray) -> np.ndarray:
        psi = np.asarray(psi, float)
        return (c * v[:, None] + s * (np.cos(psi) * w[0][:, None] + np.sin(psi) * w[1][:, None])).T

    def value(psi: float) -> float:
        n = point(psi)[0]
        return float(n @ a @ n)

    grid = np.linspace(0.0, 2 * math.pi, RIM_GRID, endpoint=False)
    pts = point(grid)
    f = np.einsum("ij,jk,ik->i", pts, a, pts)
    h = grid[1] - grid[0]
    best_value, best_psi = float(f.min()), float(grid[int(np.argmin(f))])
    local = np.flatnonzero((f <= np.roll(f, 1)) & (f <= np.roll(f, -1)))
    for j in local.tolist():
        res = minimize_scalar(value, bounds=(grid[j] - h, grid[j] + h), method="bounded",
                              options={"xatol": RIM_XATOL})
        if float(res.fun) < best_value:
            best_value, best_psi = float(res.fun), float(res.x)
    return best_value, point(best_psi)[0]


def worst_cone_mass(linv: np.ndarray, direction: np.ndarray, cone_deg: float) -> ConeWorst:
    """The largest reflected mass max 1/(nᵀ Λ⁻¹ n) over the unit normals n within `cone_deg`
    degrees of `direction` (0 ≤ θ ≤ 180; θ = 0 is the mass along the direction itself)."""
    if not 0.0 <= cone_deg <= 180.0:
        raise ValueError(f"cone_deg = {cone_deg!r}: expected an angle in [0, 180] degrees")
    a, v = _form(linv), _unit(direction)
    if a.shape[0] != v.size:
        raise ValueError(f"direction of {v.size} entries for a {a.shape[0]}×{a.shape[0]} Λ⁻¹")
    theta = math.radians(cone_deg)
    candidates = [(float(v @ a @ v), v, False)]
    candidates += [(value, n, False) for value, n in _interior_candidates(a, v, math.cos(theta))]
    if theta > 0:
        value, n = _rim_minimum(a, v, theta)
        candidates.append((value, n, True))
    value, n, on_rim = min(candidates, key=lambda x: x[0])
    angle = math.degrees(math.acos(min(1.0, max(-1.0, float(n @ v)))))
    return ConeWorst(1.0 / value, tuple(float(x) for x in n), angle, on_rim)


@dataclass(frozen=True)
class ReflectedMasses:
    """One configuration's masses along the path direction and over its cone."""

    along: float  # kg, 1/(vᵀ Λ⁻¹ v)
    cone: ConeWorst


def reflected_masses(model: Model, q: np.ndarray, direction: np.ndarray, cone_deg: float) -> ReflectedMasses:
    """The reflected masses at `q` from the generated Λ⁻¹ = J M⁻¹ Jᵀ."""
    linv = model.inverse_task_inertia(np.asarray(q, float))
    return ReflectedMasses(reflected_mass(linv, direction), worst_cone_mass(linv, direction, cone_deg))

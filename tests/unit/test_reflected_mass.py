"""The robot masses of `nullimpact safety` (docs/safety.md): crude, along v, worst over the cone.

The worst case over the cone is checked against dense brute-force sampling of the cone on random
symmetric positive definite Λ⁻¹ (no library needed). Tolerances come from the sampling density:
f(n) = nᵀ Λ⁻¹ n has zero derivative at its minimiser along every direction the minimiser may move
in (all of them inside the cone, the rim's tangent on it). Its second derivative is at most
2 (λ_max − λ_min) along a great circle (f = f* + (t̂ᵀΛ⁻¹t̂ − f*) sin² t from an eigenvector) and at
most 2.12 (λ_max − λ_min) in the rim's azimuth ψ (a trigonometric polynomial of degree 2 whose
coefficients are bounded by the spread), so a sample within δ (rad of arc inside, of azimuth on
the rim) of the minimiser is at most 1.06 (λ_max − λ_min) δ² above it: 1.5 is the bound used.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import cast

import numpy as np
import pytest

from nullimpact.description.body_model import BodyRegion, load_body_model
from nullimpact.description.builtin import chain_from_mapping
from nullimpact.description.planar import DDARM_II
from nullimpact.description.robot import load_robot
from nullimpact.description.urdf_chain import SpatialChain
from nullimpact.experiment.reflected_mass import crude_mass, reflected_mass, worst_cone_mass

RNG_SEED = 15066
CASES = 40
SPATIAL_CASES = 15  # each samples 272,800 directions


def _spd(rng: np.random.Generator, m: int) -> np.ndarray:
    """A random Λ⁻¹ with eigenvalues spread over two decades (1/kg), as an arm's are."""
    q, _ = np.linalg.qr(rng.normal(size=(m, m)))
    return q @ np.diag(10 ** rng.uniform(-1.5, 0.5, m)) @ q.T


def _unit(rng: np.random.Generator, m: int) -> np.ndarray:
    v = rng.normal(size=m)
    return v / np.linalg.norm(v)


def _brute_2d(a: np.ndarray, v: np.ndarray, theta: float, samples: int) -> float:
    w = np.array([-v[1], v[0]])
    phi = np.linspace(-theta, theta, samples)  # the end directions included
    n = np.cos(phi)[:, None] * v + np.sin(phi)[:, None] * w
    return float(1.0 / ((n @ a) * n).sum(axis=1).min())


def _cap(v: np.ndarray, theta: float, n_rho: int, n_psi: int) -> np.ndarray:
    """A polar grid of the spherical cap within θ of v, its rim included."""
    _, _, vt = np.linalg.svd(v[None, :])
    w1, w2 = vt[1], vt[2]
    rho = np.linspace(0.0, theta, n_rho)[:, None]
    psi = np.linspace(0.0, 2 * np.pi, n_psi, endpoint=False)[None, :]
    n = (np.cos(rho)[..., None] * v + np.sin(rho)[..., None] * (np.cos(psi)[..., None] * w1 + np.sin(psi)[..., None] * w2))
    return n.reshape(-1, 3)


def _max_mass(a: np.ndarray, n: np.ndarray) -> float:
    return float(1.0 / ((n @ a) * n).sum(axis=1).min())


@pytest.mark.parametrize("theta_deg", [5.0, 20.0, 45.0, 70.0, 89.0])
def test_planar_cone_worst_matches_dense_sampling(theta_deg):
    """2-D: the arc [−θ, θ] sampled at 200,001 directions (ends included). The closest sample to an
    interior minimiser is δ = θ/200,000 away, so it is at most 1.5 (λ_max − λ_min) δ² above."""
    rng = np.random.default_rng(RNG_SEED)
    theta = math.radians(theta_deg)
    samples = 200_001
    for _ in range(CASES):
        a, v = _spd(rng, 2), _unit(rng, 2)
        exact = worst_cone_mass(a, v, theta_deg).mass
        brute = _brute_2d(a, v, theta, samples)
        lam = np.linalg.eigvalsh(a)
        delta = theta / (samples - 1)
        f_exact = 1.0 / exact
        tol = 1.5 * (lam[-1] - lam[0]) * delta**2 / f_exact + 1e-13  # relative, on the mass
        assert exact >= brute * (1 - 1e-13), (exact, brute)  # no sample reflects more than the worst case
        assert (exact - brute) / exact <= tol, (exact, brute, tol)
        assert exact >= reflected_mass(a, v) * (1 - 1e-14)


@pytest.mark.parametrize("theta_deg", [3.0, 15.0, 45.0, 75.0])
def test_spatial_cone_worst_matches_dense_sampling(theta_deg):
    """3-D: a 240 × 720 polar grid of the cap (rim included) plus 100,000 directions on the rim.
    A point of the cap is within δ = Δρ/2 + Δψ/2 of a grid point; a point of the rim within
    Δψ_rim/2 of a rim sample. The bound for the tightness is the one of the region the exact
    minimiser lies in (inside: δ; on the rim: the rim's spacing), so dropping the rim's refinement
    (a 0.5° grid: up to 3e-5 (λ_max − λ_min) off) fails it."""
    rng = np.random.default_rng(RNG_SEED + 1)
    theta = math.radians(theta_deg)
    n_rho, n_psi, n_rim = 240, 720, 100_000
    cap = _cap(np.array([0.0, 0.0, 1.0]), theta, n_rho, n_psi)  # rotated per case below
    rims = 0
    for _ in range(SPATIAL_CASES):
        a, v = _spd(rng, 3), _unit(rng, 3)
        worst = worst_cone_mass(a, v, theta_deg)
        rot = _rotation_to(v)
        grid = cap @ rot.T
        rim = _cap(v, theta, 2, n_rim)[n_rim:]  # the second ring: ρ = θ
        lam = np.linalg.eigvalsh(a)
        spread = lam[-1] - lam[0]
        brute = max(_max_mass(a, grid), _max_mass(a, rim))
        f_exact = 1.0 / worst.mass
        if worst.on_rim:
            rims += 1
            delta = np.pi / n_rim  # half the rim's azimuth step
        else:
            delta = theta / (n_rho - 1) / 2 + np.pi / n_psi
        tol = 1.5 * spread * delta**2 / f_exact + 1e-12
        assert worst.mass >= brute * (1 - 1e-12), (worst, brute)
        assert (worst.mass - brute) / worst.mass <= tol, (worst, brute, tol)
        assert worst.angle_deg <= theta_deg + 1e-9
        n = np.array(worst.normal)
        assert 1.0 / float(n @ a @ n) == pytest.approx(worst.mass, rel=1e-12)  # the normal it reports reflects it
    RIM_COUNTS[theta_deg] = rims


RIM_COUNTS: dict[float, int] = {}


def test_both_kinds_of_minimiser_were_sampled():
    """The cases above met minimisers inside the cone and on its rim."""
    if len(RIM_COUNTS) < 4:
        pytest.skip("the sampling test did not run in full")
    assert 0 < sum(RIM_COUNTS.values()) < 4 * SPATIAL_CASES


def _rotation_to(v: np.ndarray) -> np.ndarray:
    """A rotation taking e_z to v."""
    _, _, vt = np.linalg.svd(v[None, :])
    basis = np.column_stack([vt[1], vt[2], v])
    if np.linalg.det(basis) < 0:
        basis[:, 0] *= -1
    return basis


@pytest.mark.parametrize("m", [2, 3])
def test_the_cone_worst_is_the_mass_along_v_as_the_cone_closes_and_grows_with_it(m):
    rng = np.random.default_rng(RNG_SEED + m)
    for _ in range(CASES):
        a, v = _spd(rng, m), _unit(rng, m)
        along = reflected_mass(a, v)
        assert worst_cone_mass(a, v, 0.0).mass == pytest.approx(along, rel=1e-14)
        assert worst_cone_mass(a, v, 1e-6).mass == pytest.approx(along, rel=1e-7)
        masses = [worst_cone_mass(a, v, t).mass for t in (1.0, 10.0, 30.0, 60.0, 89.0)]
        assert all(x >= along * (1 - 1e-14) for x in masses)
        assert all(b >= a_ * (1 - 1e-12) for a_, b in zip(masses, masses[1:], strict=False))


@pytest.mark.parametrize("m", [2, 3])
def test_past_the_angle_to_the_heaviest_direction_the_cone_worst_is_one_over_lambda_min(m):
    """The heaviest direction of all is Λ⁻¹'s eigenvector of λ_min: once the cone holds it (θ at
    least its angle to v), the worst case is 1/λ_min; just short of it, less."""
    rng = np.random.default_rng(RNG_SEED + 10 + m)
    for _ in range(CASES):
        a, v = _spd(rng, m), _unit(rng, m)
        lam, vec = np.linalg.eigh(a)
        angle = math.degrees(math.acos(min(1.0, abs(float(vec[:, 0] @ v)))))
        if not 1.0 < angle < 88.0:
            continue
        for theta in (angle + 1e-9, angle + 1.0, 0.5 * (angle + 90.0), 89.9):
            assert worst_cone_mass(a, v, theta).mass == pytest.approx(1.0 / lam[0], rel=1e-12)
        assert worst_cone_mass(a, v, angle - 0.5).mass < (1.0 / lam[0]) * (1 - 1e-9)


def test_a_degenerate_inverse_inertia_has_the_same_mass_in_every_direction():
    """Λ⁻¹ = λ I (an isotropic arm): 1/λ along v and over any cone; a repeated smallest
    eigenvalue (a plane of heaviest directions) is reached once the cone meets that plane."""
    v = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    for theta in (0.0, 10.0, 80.0):
        assert worst_cone_mass(0.25 * np.eye(3), v, theta).mass == pytest.approx(4.0, rel=1e-12)
    a = np.diag([0.2, 0.2, 1.0])  # the heaviest directions: the x-y plane; v 30° above it
    v = np.array([math.cos(math.radians(30)), 0.0, math.sin(math.radians(30))])
    assert worst_cone_mass(a, v, 30.0 + 1e-9).mass == pytest.approx(5.0, rel=1e-12)
    assert worst_cone_mass(a, v, 29.0).mass < 5.0 * (1 - 1e-6)


def test_bad_inputs_to_the_cone_are_refused():
    with pytest.raises(ValueError, match="cone_deg"):
        worst_cone_mass(np.eye(2), np.array([1.0, 0.0]), -1.0)
    with pytest.raises(ValueError, match="direction"):
        worst_cone_mass(np.eye(3), np.zeros(3), 10.0)
    with pytest.raises(ValueError, match="entries"):
        worst_cone_mass(np.eye(3), np.array([1.0, 0.0]), 10.0)


# ---------------------------------------------------------------- the crude mass


def _attr(element: ET.Element, path: str, attr: str) -> str:
    found = element.find(path) if path else element
    assert found is not None and found.get(attr) is not None, (path, attr)
    return str(found.get(attr))


def _urdf_moving_mass(urdf: Path, base: str, moving_joints: set[str]) -> float:
    """Σ <mass value> of the URDF links a moving joint carries, read with xml.etree: walk from the
    base link, a link counting once a moving joint lies between it and the base."""
    root = ET.parse(urdf).getroot()
    masses: dict[str, float] = {}
    for link in root.iter("link"):
        masses[_attr(link, "", "name")] = float(_attr(link, "inertial/mass", "value")) if link.find("inertial/mass") is not None else 0.0
    children: dict[str, list[tuple[str, str]]] = {}
    for joint in root.iter("joint"):
        children.setdefault(_attr(joint, "parent", "link"), []).append((_attr(joint, "", "name"), _attr(joint, "child", "link")))
    total, stack = 0.0, [(base, False)]
    while stack:
        name, moves = stack.pop()
        total += masses[name] if moves else 0.0
        stack += [(child, moves or joint_name in moving_joints) for joint_name, child in children.get(name, [])]
    return total


def test_the_crude_mass_is_half_the_urdf_moving_mass(tmp_path):
    from _spatial import user_table  # an arm with a base mass that must not count and a merged branch

    chains = [cast(SpatialChain, load_robot(name)) for name in ("panda", "iiwa14")] + [chain_from_mapping(user_table(tmp_path))]
    for chain in chains:
        expected = 0.5 * _urdf_moving_mass(Path(chain.urdf), chain.base_link, set(chain.joint_names))
        assert crude_mass(chain) == pytest.approx(expected, rel=1e-12), chain.name
    # the Panda: links 1 to 7, the hand and its two fingers
    assert crude_mass(load_robot("panda")) == pytest.approx(
        0.5 * (4.970684 + 0.646926 + 3.228604 + 3.587895 + 1.225946 + 1.666555 + 0.735522 + 0.73 + 2 * 0.015), rel=1e-12)
    # DDArm-II, Table 1: 7.86, 4.10 and 2.35 kg
    assert crude_mass(DDARM_II) == pytest.approx(0.5 * (7.86 + 4.10 + 2.35), rel=1e-14)
    assert crude_mass(DDARM_II, payload=1.5) == pytest.approx(0.5 * (7.86 + 4.10 + 2.35) + 1.5, rel=1e-14)


# ---------------------------------------------------------------- the two-body model


def test_permissible_speed_scales_as_one_over_root_k_at_fixed_reduced_mass():
    base = load_body_model().region("chest")
    for factor in (0.25, 4.0, 9.0):
        stiffer = BodyRegion(base.name, base.stiffness * factor, base.mass, base.force, True, ())
        for m_robot in (0.9, 5.3, 40.0):
            v1, v2 = base.permissible_speed(m_robot), stiffer.permissible_speed(m_robot)
            assert v1 is not None and v2 is not None
            assert v2 / v1 == pytest.approx(1.0 / math.sqrt(factor), rel=1e-14)


def test_an_immovable_body_part_leaves_the_robot_mass_alone():
    """m_H → ∞: μ → m_R and v_max → F_max/√(m_R k); a much heavier robot: v_max → F_max/√(m_H k)."""
    hand = load_body_model().region("hands and fingers")
    k, f_max = hand.stiffness * 1e3, 2 * hand.force
    for m_robot in (0.5, 2.0, 8.4):
        pinned = BodyRegion(hand.name, hand.stiffness, 1e15, hand.force, True, ())
        assert pinned.permissible_speed(m_robot) == pytest.approx(f_max / math.sqrt(m_robot * k), rel=1e-12)
        free = hand.permissible_speed(m_robot)
        assert free is not None and free > f_max / math.sqrt(m_robot * k)  # a free hand recoils: faster
    assert hand.permissible_speed(1e15) == pytest.approx(f_max / math.sqrt(hand.mass * k), rel=1e-12)

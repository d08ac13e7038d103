"""Shared constants and helpers for the tests (imported by the test modules)."""

from __future__ import annotations

import numpy as np

from nullimpact.description.robot import load_robot
from nullimpact.description.urdf_chain import SpatialChain

# Paper's wall (formulation.md, "Environment and contact"): x - y + 0.4 = 0, free side x - y + 0.4 > 0.
WALL_POINT = np.array([-0.4, 0.0])
WALL_NORMAL = np.array([1.0, -1.0]) / np.sqrt(2.0)

# Paper's gains (formulation.md, "The simulation study").
KP, KD, KN, KAPPA = 150.0, 30.0, 50.0, 30.0
DT = 1e-3


def paper_theta(m, **overrides) -> np.ndarray:
    """Paper scenario for alpha = pi/4 (v = (0, 1)) with the paper's gains; override any field."""
    fields = dict(
        start=[0.0, 0.15],
        direction=[0.0, 1.0],
        speed=0.4,
        ramp_time=0.2,
        kp=[KP, KP],
        kd=[KD, KD],
        kn=KN,
        kappa=KAPPA,
        wall_point=WALL_POINT,
        wall_normal=WALL_NORMAL,
        wall_stiffness=2e5,
        wall_damping=0.0,
        threshold=1.0,
        force_switch=1.0,
        dt=DT,
        **IDEAL_WORLD,
    )
    fields.update(overrides)
    if "threshold" in overrides and "trust_force" not in overrides:
        fields["trust_force"] = overrides["threshold"]
    return m.theta(**fields)


IDEAL_WORLD = dict(trust_force=1.0, hc=0.0, hc_exponent=1.5, hc_damping=0.0, friction=0.0, slip_velocity=0.01,
                   noise_std=0.0, bias=0.0, lowpass=[1.0, 0.0, 0.0], resolution=0.0, sense_delay=0.0, control_delay=0.0,
                   partner_inv_mass=0.0, speed_limit=0.0, limit_stiffness=1.0, limit_accel=1.0, limit_jerk=1.0)
"""The theta fields of the paper's ideal world: a linear frictionless fixed wall, the true force
read at once, the torque acting at once (a threshold-sized trust force: the paper's switch), the
nominal path (the speed limit off, its unused branch finite)."""


TEXT_KEYS = ("normal", "model", "null_flow", "preset", "region", "body_model", "mode")
"""Scenario keys that are not numbers (a unit vector, a choice, a name or a path)."""


def initial_memory(m, u) -> np.ndarray:
    """The controller memory at t = 0 of a model `m` for index direction u (the rest zero: no
    impact, ideal sensor, empty delay lines)."""
    z = np.zeros(m.memory_layout.size)
    a, b = m.memory_layout.offsets()["u"]
    z[a:b] = u
    return z


def random_q(rng: np.random.Generator, n: int) -> np.ndarray:
    return rng.uniform(-np.pi, np.pi, n)


def unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def odd_five_link():
    """A 5-link arm with short, light second and fourth links (0.05 m, 0.5 kg), inside the robot
    property's bounds: it folds (q₂ → ±π) on shallow walls, and IPOPT drifts far on it."""
    from nullimpact.description.planar import robot_from_dict

    return robot_from_dict({"name": "odd-5", "links": [
        {"length": 0.6, "com": 0.3, "mass": 5.0, "inertia": 0.2},
        {"length": 0.05, "com": 0.02, "mass": 0.5, "inertia": 0.0005},
        {"length": 0.6, "com": 0.3, "mass": 5.0, "inertia": 0.2},
        {"length": 0.05, "com": 0.02, "mass": 0.5, "inertia": 0.0005},
        {"length": 0.3, "com": 0.15, "mass": 1.0, "inertia": 0.01}]})


def builtin_chain(name: str) -> SpatialChain:
    """A built-in arm (through `load_robot`) as the chain the spatial tests read joints from."""
    chain = load_robot(name)
    assert isinstance(chain, SpatialChain), f"{name} is not a spatial arm"
    return chain

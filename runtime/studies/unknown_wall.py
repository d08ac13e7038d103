"""The unknown-wall study: walls the controller does not know, approached from random directions.

A sweep (`nullimpact.sweeps`) over the wall's pose and the approach direction, the same for
every strategy, so each sample's runs are paired; `nullimpact study unknown-wall` runs it.
"""

from __future__ import annotations

from typing import Any

from nullimpact.description.scenario import DEFAULT_CONE_DEG, STRATEGIES, Scenario
from nullimpact.sweeps.spec import SweepSpec, sweep_from_dict

UNKNOWN_WALL: dict[str, Any] = {
    "name": "unknown-wall",
    "sweep": {
        "sampling": "uniform",
        "seed": 2026,
        "strategies": list(STRATEGIES),
        "chunk": 25,
        "parameters": {
            "wall.angle_deg": {"min": -80.0, "max": -10.0},
            "wall.distance": {"min": 0.10, "max": 0.25},
            "trajectory.alpha_deg": {"min": -DEFAULT_CONE_DEG, "max": DEFAULT_CONE_DEG},
        },
    },
}
"""The built-in study: walls the controller does not know, approached from random directions."""


SPATIAL_UNKNOWN_WALL_PARAMETERS = {
    "trajectory.alpha_deg": {"min": 0.0, "max": DEFAULT_CONE_DEG},
    "trajectory.beta_deg": {"min": 0.0, "max": 360.0},
    "wall.tilt_deg": {"min": 0.0, "max": 30.0},
    "wall.azimuth_deg": {"min": 0.0, "max": 360.0},
    "wall.distance": {"min": 0.10, "max": 0.20},
}
"""Spatial unknown walls: planes tilted up to 30° from facing the arm, any azimuth, 0.10–0.20 m
ahead; paths α ≤ 45° from the plane's inward normal at any β."""


def unknown_wall_spec(samples: int, seed: int | None = None, base: Scenario | None = None) -> SweepSpec:
    """The unknown-wall study; a spatial `base` (e.g. `--robot panda`) gets random planes and β."""
    data = {**UNKNOWN_WALL, "sweep": {**UNKNOWN_WALL["sweep"], "samples": samples}}
    if base is not None:
        data["base"] = base.to_dict()
        if base.spatial:
            data["sweep"]["parameters"] = SPATIAL_UNKNOWN_WALL_PARAMETERS
    if seed is not None:
        data["sweep"]["seed"] = seed
    return sweep_from_dict(data, source="study unknown-wall")

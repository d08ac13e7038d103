"""Plants: what integrates the arm between control samples.

- "embedded": the generated chunk loop (runtime/simulate.py), the project's own dynamics.
- "mujoco": MuJoCo (runtime/plants/mujoco_plant.py), an independent engine, optional extra.

Nothing here imports MuJoCo unless the MuJoCo plant is asked for.
"""

from __future__ import annotations

import importlib
from types import ModuleType
from typing import TYPE_CHECKING

from nullimpact.errors import ConfigError

if TYPE_CHECKING:
    from nullimpact.description.scenario import Scenario
    from nullimpact.model import Model

INSTALL_HINT = "pip install 'nullimpact[mujoco]' (make install does it)"


def require_mujoco() -> ModuleType:
    """The `mujoco` module, or a one-line ConfigError saying how to install it."""
    try:
        return importlib.import_module("mujoco")
    except ImportError as exc:
        raise ConfigError(f"plant = 'mujoco' needs the MuJoCo Python package ({exc}): {INSTALL_HINT}") from None


def simulator_for(model: Model, sc: Scenario):
    """A simulator for the scenario's plant on `model` (same `run` signature for both)."""
    if sc.plant == "mujoco":
        require_mujoco()
        from nullimpact.plants.mujoco_plant import MujocoSimulator

        return MujocoSimulator(model)
    from nullimpact.plants.embedded import Simulator

    return Simulator(model)


def plant_name(sc: Scenario) -> str:
    """A short label: 'embedded', 'mujoco/penalty' or 'mujoco/mujoco'."""
    return sc.plant if sc.plant == "embedded" else f"mujoco/{sc.wall.model}"

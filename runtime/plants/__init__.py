"""Plants: what integrates the arm between control samples, behind one `Plant` interface.

- "embedded" (`nullimpact.plants.embedded.EmbeddedPlant`): the generated chunk loop, the
  project's own dynamics.
- "mujoco" (`nullimpact.plants.mujoco_plant.MujocoPlant`): MuJoCo, an independent engine,
  optional extra.

A plant is registered here by name with a factory; the run loop asks `plant_for` and never
names a plant itself, so a third plant is one `register_plant` call. Nothing here imports
MuJoCo unless the MuJoCo plant is asked for.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from types import ModuleType
from typing import TYPE_CHECKING, Protocol

import numpy as np

from nullimpact.errors import ConfigError
from nullimpact.vocab import PlantKind

if TYPE_CHECKING:
    from nullimpact.description.scenario import Scenario
    from nullimpact.model import Model
    from nullimpact.verdict import RawRun

INSTALL_HINT = "pip install 'nullimpact[mujoco]' (make install does it)"


class Plant(Protocol):
    """Runs scenarios on one model: the generated controller closes the loop every period."""

    model: Model

    def run(self, theta: np.ndarray, x0: np.ndarray, z0: np.ndarray, n_periods: int, sc: Scenario) -> RawRun:
        """Simulate `n_periods` control periods from the state x0 = (q, q̇) and the controller's
        memory z0, with the parameters `theta`; the logs cut by `nullimpact.verdict.finish_run`."""
        ...


def require_mujoco() -> ModuleType:
    """The `mujoco` module, or a one-line ConfigError saying how to install it."""
    try:
        return importlib.import_module("mujoco")
    except ImportError as exc:
        raise ConfigError(f"plant = 'mujoco' needs the MuJoCo Python package ({exc}): {INSTALL_HINT}") from None


def _embedded(model: Model) -> Plant:
    from nullimpact.plants.embedded import EmbeddedPlant

    return EmbeddedPlant(model)


def _mujoco(model: Model) -> Plant:
    require_mujoco()
    from nullimpact.plants.mujoco_plant import MujocoPlant

    return MujocoPlant(model)


_FACTORIES: dict[str, Callable[[Model], Plant]] = {PlantKind.EMBEDDED: _embedded, PlantKind.MUJOCO: _mujoco}


def register_plant(name: str, factory: Callable[[Model], Plant]) -> None:
    """Make `plant = name` in a scenario run on the plants `factory(model)` returns."""
    _FACTORIES[name] = factory


def plant_for(model: Model, sc: Scenario) -> Plant:
    """A plant for the scenario's `plant` on `model`."""
    factory = _FACTORIES.get(sc.plant)
    if factory is None:
        raise ConfigError(f"plant = {sc.plant!r}: no such plant (known: {', '.join(_FACTORIES)})")
    return factory(model)


def plant_name(sc: Scenario) -> str:
    """A short label: 'embedded', 'mujoco/penalty' or 'mujoco/mujoco'."""
    return sc.plant if sc.plant == PlantKind.EMBEDDED else f"{sc.plant}/{sc.wall.model}"

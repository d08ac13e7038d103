"""nullimpact: gentle impacts on unknown walls by steering a redundant arm's null-space motion.

The curated public API. Everything here runs without CasADi: models come from generated C
libraries (built on first use, through the build-time subpackage `nullimpact.symbolic`).

    import nullimpact
    model = nullimpact.load_model("panda")
    result = nullimpact.run_scenario(nullimpact.Scenario())

Names are imported on first use, so `import nullimpact` stays cheap for the command line
and for the build's child processes.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from nullimpact.build.library import LibraryError
    from nullimpact.description.robot import Robot, load_robot
    from nullimpact.description.scenario import Scenario, default_scenario, load_scenario
    from nullimpact.errors import BuildError, ConfigError, NullimpactError
    from nullimpact.experiment.reflected_mass import crude_mass, reflected_mass, worst_cone_mass
    from nullimpact.experiment.run import RunResult, run_scenario
    from nullimpact.export import export_package
    from nullimpact.loader import StaleLibraryError, load_model
    from nullimpact.model import Model
    from nullimpact.reports.study_loader import Study, StudyLoadError, load_study
    from nullimpact.reports.summary import run_summary
    from nullimpact.studies.safety_speeds import SafetyRecord, safety_speeds

_HOMES = {
    "BuildError": "nullimpact.errors",
    "ConfigError": "nullimpact.errors",
    "NullimpactError": "nullimpact.errors",
    "LibraryError": "nullimpact.build.library",
    "StaleLibraryError": "nullimpact.loader",
    "StudyLoadError": "nullimpact.reports.study_loader",
    "Model": "nullimpact.model",
    "load_model": "nullimpact.loader",
    "Robot": "nullimpact.description.robot",
    "load_robot": "nullimpact.description.robot",
    "Scenario": "nullimpact.description.scenario",
    "Sensor": "nullimpact.description.scenario",
    "preset_sensor": "nullimpact.description.scenario",
    "default_scenario": "nullimpact.description.scenario",
    "load_scenario": "nullimpact.description.scenario",
    "RunResult": "nullimpact.experiment.run",
    "run_scenario": "nullimpact.experiment.run",
    "run_summary": "nullimpact.reports.summary",
    "Study": "nullimpact.reports.study_loader",
    "load_study": "nullimpact.reports.study_loader",
    "export_package": "nullimpact.export",
    "crude_mass": "nullimpact.experiment.reflected_mass",
    "reflected_mass": "nullimpact.experiment.reflected_mass",
    "worst_cone_mass": "nullimpact.experiment.reflected_mass",
    "SafetyRecord": "nullimpact.studies.safety_speeds",
    "safety_speeds": "nullimpact.studies.safety_speeds",
}

__all__ = [
    "BuildError",
    "ConfigError",
    "LibraryError",
    "Model",
    "NullimpactError",
    "Robot",
    "RunResult",
    "SafetyRecord",
    "Scenario",
    "Sensor",
    "StaleLibraryError",
    "Study",
    "StudyLoadError",
    "crude_mass",
    "default_scenario",
    "export_package",
    "load_model",
    "load_robot",
    "load_scenario",
    "load_study",
    "preset_sensor",
    "reflected_mass",
    "run_scenario",
    "run_summary",
    "safety_speeds",
    "worst_cone_mass",
]
"""The public names; each is imported from its home module on first use (`__getattr__`)."""


def __getattr__(name: str) -> Any:
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module 'nullimpact' has no attribute {name!r}")
    value = getattr(importlib.import_module(home), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))

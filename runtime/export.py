"""`export_package`: the controller for a robot as a self-contained C99 package.

The public face of `nullimpact.symbolic.export` (which needs CasADi and is imported only when
a package is written). The package's example parameters come from a scenario through
`nullimpact.experiment.parameters.controller_params`, the one mapping from a scenario to the
controller's parameters.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np

    from nullimpact.description.scenario import Scenario
    from nullimpact.experiment.run import RunResult


def export_package(robot: Any = None, out: str | Path = "export", scenario: Scenario | None = None,
                   source: str | None = None) -> list[str]:
    """Write the exported controller for `robot` (anything `load_robot` takes) into `out`.

    `scenario` fills the package's example parameters (default: the robot's default scenario);
    `source` says in the package's README where they came from. Returns the files written.
    """
    from nullimpact.description.robot import load_robot
    from nullimpact.description.scenario import default_scenario
    from nullimpact.experiment.parameters import controller_params
    from nullimpact.symbolic.export import export_package as write_package

    spec = load_robot(robot)
    sc = scenario if scenario is not None else default_scenario(spec)
    return write_package(spec, Path(out), controller_params(sc), source or f"the default {spec.name} scenario")


def control_samples(result: RunResult) -> np.ndarray:
    """One row per control period of a run: t, q, q̇, sensed force at the sample.

    t is the controller's own clock (the memory's t, accumulated in steps of dt), and the
    state and force are the first substep row of each period: exactly what `period` saw.
    """
    import numpy as np

    model = result.model
    raw = result.raw
    offs = model.substep_layout.offsets()
    rows = raw.sub[:: model.substeps]
    t = np.concatenate([[0.0], raw.z[:-1, model.memory_layout.offsets()["t"][0]]])
    cols = [rows[:, slice(*offs[name])] for name in ("q", "qd", "force")]
    return np.column_stack([t, *cols])


def write_samples_csv(path: Path, samples: np.ndarray, n: int, m: int) -> None:
    """The example programs' input CSV, printed with %.17g (bit-exact)."""
    import numpy as np

    header = ["t", *[f"q_{i + 1}" for i in range(n)], *[f"qd_{i + 1}" for i in range(n)],
              *[f"f_{i + 1}" for i in range(m)]]
    np.savetxt(path, samples, fmt="%.17g", delimiter=",", header=",".join(header), comments="")

"""`export_package`: the controller for a robot as a self-contained C99 package.

The public face of `nullimpact.symbolic.export` (which needs CasADi and is imported only when
a package is written). The package's example parameters come from a scenario through
`nullimpact.experiment.parameters.controller_params`, the one mapping from a scenario to the
controller's parameters (`package_params`).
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
    from nullimpact.symbolic.export import export_package as write_package

    spec = load_robot(robot)
    sc = scenario if scenario is not None else default_scenario(spec)
    return write_package(spec, Path(out), package_params(sc), source or f"the default {spec.name} scenario")


def package_params(sc: Scenario) -> dict[str, Any]:
    """The package's `ni_params` of a scenario, by field name: `controller_params`, the one
    mapping from a scenario to the controller's parameters (with the low-pass's cutoff, from
    which the C derives theta's `lowpass`, and the drives' speed cap)."""
    from nullimpact.experiment.parameters import controller_params

    return controller_params(sc)


def control_samples(result: RunResult) -> np.ndarray:
    """One row per control period of a run: t, q, q̇, the true contact force at the sample and
    the sensor's unit-variance noise samples of the period (ni_step's `f_sensed` and `noise`).

    t is the controller's own clock (the memory's t, accumulated in steps of dt), and the
    state and force are the first substep row of each period: exactly what `period` saw. The
    noise is drawn again from the run's scenario (`noise_samples` of its sensor's σ and seed,
    which the plant drew for the run: zeros for a noiseless sensor).
    """
    import numpy as np

    from nullimpact.description.sensors import noise_samples

    model = result.model
    raw = result.raw
    offs = model.substep_layout.offsets()
    rows = raw.sub[:: model.substeps]
    t = np.concatenate([[0.0], raw.z[:-1, model.memory_layout.offsets()["t"][0]]])
    cols = [rows[:, slice(*offs[name])] for name in ("q", "qd", "force")]
    sensor = result.scenario.sensor
    noise = noise_samples(sensor.noise_std, sensor.seed, np.zeros((rows.shape[0], model.task_dim)))
    return np.column_stack([t, *cols, noise])


def write_samples_csv(path: Path, samples: np.ndarray, n: int, m: int) -> None:
    """The example programs' input CSV, printed with %.17g (bit-exact): t, q, q̇, f and, when
    `samples` has those columns too, the noise samples w (`control_samples`)."""
    import numpy as np

    header = ["t", *[f"q_{i + 1}" for i in range(n)], *[f"qd_{i + 1}" for i in range(n)],
              *[f"f_{i + 1}" for i in range(m)]]
    if samples.shape[1] == len(header) + m:
        header += [f"w_{i + 1}" for i in range(m)]
    elif samples.shape[1] != len(header):
        raise ValueError(f"samples have {samples.shape[1]} columns: expected {len(header)} (t, q, qd, f) "
                         f"or {len(header) + m} (t, q, qd, f, w) for n = {n}, m = {m}")
    np.savetxt(path, samples, fmt="%.17g", delimiter=",", header=",".join(header), comments="")

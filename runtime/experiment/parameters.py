"""The one mapping from a scenario to the numbers the generated code reads.

`controller_params` is what the controller needs (the exported package's `ni_params`);
`scenario_theta` packs those same values, plus what the simulated plant needs (the wall and the
drives), into the generated functions' parameter vector `theta`. Both read the scenario here
and nowhere else, so the simulated and the exported controller cannot drift apart.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from nullimpact.description.planar import STABLE_MAX_JOINTS
from nullimpact.description.scenario import NULL_FLOWS, Scenario
from nullimpact.errors import ConfigError
from nullimpact.model import Model
from nullimpact.vocab import Strategy, flow_kernel


def controller_params(sc: Scenario) -> dict[str, Any]:
    """The controller's parameters of a scenario (the exported `ni_params` struct, by name)."""
    return {
        "start": list(sc.trajectory.start),
        "direction": sc.direction.tolist(),
        "speed": sc.trajectory.speed,
        "ramp_time": sc.trajectory.ramp_time,
        "kp": list(sc.gains.kp),
        "kd": list(sc.gains.kd),
        "kn": sc.gains.kn,
        "kappa": sc.gains.kappa,
        "null_flow": sc.gains.null_flow,
        "impact_threshold": sc.impact_threshold,
        "strategy": sc.strategy,
        "wall_normal": list(sc.wall.normal),
        "dt": sc.timing.dt,
        "max_condition": sc.limits.max_condition,
    }


def scenario_theta(model: Model, sc: Scenario) -> np.ndarray:
    """Pack a scenario into the generated code's parameter vector (controller and plant)."""
    if flow_kernel(sc.gains.null_flow) not in model.library.functions:
        raise ConfigError(f"gains.null_flow = {sc.gains.null_flow!r}: not built for {model.robot.name} (n = {model.n}); "
                          f"the stable flow's kernels are built for arms of up to {STABLE_MAX_JOINTS} joints: use \"paper\"")
    c = controller_params(sc)
    # the drives' torque limit, where the robot's layout has one (URDF efforts)
    plant = {"torque_clip": 1.0 if sc.limits.clip_torques else 0.0} if "torque_clip" in model.theta_layout.offsets() else {}
    return model.theta(
        **plant,
        start=c["start"],
        direction=c["direction"],
        speed=c["speed"],
        ramp_time=c["ramp_time"],
        kp=c["kp"],
        kd=c["kd"],
        kn=c["kn"],
        kappa=sc.kappa_applied,  # the generated period has no strategy: "none" is kappa = 0
        wall_point=sc.wall.point,
        wall_normal=c["wall_normal"],
        wall_stiffness=sc.wall.stiffness,
        wall_damping=sc.wall.damping,
        threshold=c["impact_threshold"],
        force_switch=1.0 if sc.strategy == Strategy.VELOCITY_FORCE else 0.0,
        dt=c["dt"],
        null_flow=float(NULL_FLOWS.index(sc.gains.null_flow)),  # the order of kdjsd.NULL_FLOWS
    )

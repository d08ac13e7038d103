"""The one mapping from a scenario to the numbers the generated code reads.

`controller_params` is what the controller needs (the exported package's `ni_params`);
`scenario_theta` packs those same values, plus what the simulated plant needs (the wall and the
drives), into the generated functions' parameter vector `theta`. Both read the scenario here
and nowhere else, so the simulated and the exported controller cannot drift apart.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from nullimpact.description.planar import STABLE_MAX_JOINTS
from nullimpact.description.scenario import NULL_FLOWS, Scenario
from nullimpact.description.sensors import thresholds, tustin_lowpass
from nullimpact.errors import ConfigError
from nullimpact.model import Model
from nullimpact.vocab import SafetyMode, Strategy, WallModel, flow_kernel


def sensor_bias(sc: Scenario) -> list[float]:
    """The sensor's bias per task axis (a scenario built in Python may leave the default's zeros)."""
    m = len(sc.trajectory.start)
    bias = list(sc.sensor.bias)
    if len(bias) != m:
        if any(bias):
            raise ConfigError(f"sensor.bias = {bias}: expected {m} values, one per task axis")
        bias = [0.0] * m
    return bias


def controller_params(sc: Scenario) -> dict[str, Any]:
    """The controller's parameters of a scenario (the exported `ni_params` struct, by name).

    `impact_threshold` and `trust_force` are the switch's forces behind the scenario's sensor
    (`Sensor.thresholds`: the configured threshold for the ideal sensor, raised above the noise
    floor of a real one)."""
    bias = sensor_bias(sc)
    f = sc.sensor
    th = thresholds(sc.impact_threshold, f.noise_std, tuple(bias), f.cutoff_hz, f.resolution, sc.timing.dt)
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
        "impact_threshold": th.detect,
        "trust_force": th.trust,
        "strategy": sc.strategy,
        "wall_normal": list(sc.wall.normal),
        "dt": sc.timing.dt,
        "max_condition": sc.limits.max_condition,
        "noise_std": sc.sensor.noise_std,
        "bias": bias,
        "cutoff_hz": sc.sensor.cutoff_hz,  # the package's C derives `lowpass` from it and dt
        "lowpass": list(tustin_lowpass(sc.sensor.cutoff_hz, sc.timing.dt)),
        "resolution": sc.sensor.resolution,
        "sense_delay": sc.sensor.delay,
        "control_delay": sc.timing.control_delay,
        "speed_cap": 1 if sc.datasheet_drives else 0,  # the null flows keep the joints under their velocity limits
        **speed_limit_params(sc),
    }


RAMP_PEAK_ACCEL = 1.875
"""The quintic speed blend's largest acceleration, in units of speed / ramp_time (at its middle)."""

RAMP_PEAK_JERK = 10 / math.sqrt(3)
"""Its largest jerk, in units of speed / ramp_time²: 60 x (1 − x)(1 − 2x) at x = (3 − √3)/6, 10/√3."""


def speed_limit_params(sc: Scenario) -> dict[str, float]:
    """The paced approach's parameters (symbolic/pacing.py): the safety region's transient limit
    less the margin, its k and 1/m_H, the cone, and the path's acceleration and jerk bounds, those
    of the nominal quintic ramp (so that the paced path is no harder to track). Without a region
    the limit is off and k = 1 keeps the unused branch finite."""
    tr = sc.trajectory
    region = sc.safety_region
    on = sc.safety.mode == SafetyMode.LIMIT
    limit = region.transient_force if region is not None else None
    return {
        "speed_limit": 1.0 if on else 0.0,
        "limit_force": (1.0 - sc.safety.margin) * limit if limit is not None else 0.0,
        "limit_stiffness": region.stiffness * 1e3 if region is not None else 1.0,
        "limit_inv_mass": 1.0 / region.mass if region is not None else 0.0,
        "cone": math.radians(sc.safety.cone_deg),
        "limit_accel": RAMP_PEAK_ACCEL * tr.speed / tr.ramp_time,
        "limit_jerk": RAMP_PEAK_JERK * tr.speed / tr.ramp_time**2,
    }


def wall_params(sc: Scenario) -> dict[str, float]:
    """The plant's wall law: the scenario's wall, or a body region's spring (linear, Hunt–Crossley
    damping λ δ δ̇ where `hc_damping` > 0) with its free mass behind it."""
    w = sc.wall
    region = sc.contact_region
    if region is None:
        return {"wall_stiffness": w.stiffness, "wall_damping": w.damping,
                "hc": 1.0 if w.model == WallModel.HUNT_CROSSLEY else 0.0, "hc_exponent": w.hc_exponent,
                "hc_damping": w.hc_damping, "partner_inv_mass": 0.0}
    return {"wall_stiffness": region.stiffness * 1e3, "wall_damping": 0.0, "hc": 1.0 if w.hc_damping > 0 else 0.0,
            "hc_exponent": 1.0, "hc_damping": w.hc_damping, "partner_inv_mass": 1.0 / region.mass}


def scenario_theta(model: Model, sc: Scenario) -> np.ndarray:
    """Pack a scenario into the generated code's parameter vector (controller and plant)."""
    if flow_kernel(sc.gains.null_flow) not in model.library.functions:
        raise ConfigError(f"gains.null_flow = {sc.gains.null_flow!r}: not built for {model.robot.name} (n = {model.n}); "
                          f"the stable flow's kernels are built for arms of up to {STABLE_MAX_JOINTS} joints: use \"paper\"")
    c = controller_params(sc)
    # the drives' torque limit and speed caps, where the robot's layout has them (URDF efforts and velocities)
    plant = ({"torque_clip": 1.0 if sc.limits.clip_torques else 0.0, "speed_cap": float(c["speed_cap"])}
             if "torque_clip" in model.theta_layout.offsets() else {})
    w = sc.wall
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
        wall_point=w.point,
        wall_normal=c["wall_normal"],
        **wall_params(sc),
        threshold=c["impact_threshold"],
        force_switch=1.0 if sc.strategy == Strategy.VELOCITY_FORCE else 0.0,
        dt=c["dt"],
        null_flow=float(NULL_FLOWS.index(sc.gains.null_flow)),  # the order of kdjsd.NULL_FLOWS
        trust_force=c["trust_force"],
        friction=w.friction,
        slip_velocity=w.slip_velocity,
        noise_std=c["noise_std"],
        bias=c["bias"],
        lowpass=c["lowpass"],
        resolution=c["resolution"],
        sense_delay=float(c["sense_delay"]),
        control_delay=float(c["control_delay"]),
        **{k: c[k] for k in speed_limit_params(sc)},
    )


def initial_memory(model: Model, sc: Scenario) -> np.ndarray:
    """The controller's memory at t = 0: u, not impacted, the sensor's filter settled on its bias
    (the wall is not touched at the start), empty delay lines, no period yet."""
    z = np.zeros(model.memory_layout.size)
    offs = model.memory_layout.offsets()
    bias = sensor_bias(sc)
    z[slice(*offs["u"])] = sc.initial_index_direction()
    z[slice(*offs["sensor_in"])] = bias
    z[slice(*offs["sensor_out"])] = bias
    return z


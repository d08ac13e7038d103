"""Scenario configuration: robot, wall, path, gains, timing, strategy (formulation.md §5).

Dataclasses with the paper's defaults; `load_scenario` reads a TOML file and
rejects unknown keys, wrong types and out-of-range values with the key path.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, replace
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from nullimpact.build.layouts import MAX_DELAY
from nullimpact.description import body_model, sensors, spatial_setup
from nullimpact.description import validation as v
from nullimpact.description.builtin import is_spatial_robot
from nullimpact.description.chain_store import load_chain, resolve_spatial
from nullimpact.description.planar import DDARM_II, RobotSpec, load_planar_robot, robot_from_dict
from nullimpact.description.urdf_chain import SpatialChain
from nullimpact.errors import ConfigError
from nullimpact.vocab import (  # noqa: F401 (re-exported)
    DRIVES,
    NULL_FLOWS,
    PLANTS,
    SAFETY_MODES,
    SENSOR_PRESETS,
    STRATEGIES,
    WALL_MODELS,
    Drives,
    NullFlow,
    PlantKind,
    RobotKind,
    SafetyMode,
    SensorPreset,
    Strategy,
    WallModel,
)

if TYPE_CHECKING:
    from nullimpact.description.robot import Robot

DEFAULT_STRATEGY = Strategy.VELOCITY_FORCE
DEFAULT_NULL_FLOW = NullFlow.STABLE
"""The default for run, sweep and study (docs/results: where the paper flow fails); reproduce uses "paper"."""
PAPER_ALPHAS_DEG = (0.0, 30.0, 45.0, 60.0)


@dataclass(frozen=True)
class Wall:
    """Half-plane wall: a point on it, unit normal into the free side, its contact law
    (symbolic/contact.py) and Coulomb friction along it."""

    point: tuple[float, float] = (-0.4, 0.0)
    normal: tuple[float, float] = (1 / math.sqrt(2), -1 / math.sqrt(2))
    stiffness: float = 2.0e5  # K (N/m) of the linear wall; k (N/m^hc_exponent) of the Hunt-Crossley wall
    damping: float = 0.0  # D (N s/m) of the linear wall
    model: str = "penalty"  # WALL_MODELS
    friction: float = 0.0  # μ
    hc_exponent: float = 1.5  # n of k δⁿ + λ δⁿ δ̇ (Hertz)
    hc_damping: float = 0.0  # λ (N s/m^(n+1)); λ = 1.5 α k for a restitution e ≈ 1 − α v (Marhefka and Orin 1999)
    slip_velocity: float = 0.01  # m/s: ε of the regularised Coulomb law (|F_t| = μ F_n at slip ≫ ε)
    region: str = ""  # model "body": the body region (its k replaces `stiffness`; its m_H recoils)
    body_model: str = ""  # model "body": a body model TOML ("": the shipped ISO/TS 15066 Annex A one)


@dataclass(frozen=True)
class Trajectory:
    """Straight line from `start`, at angle `alpha_deg` from the inward wall normal."""

    start: tuple[float, float] = (0.0, 0.15)
    alpha_deg: float = 45.0
    speed: float = 0.4
    ramp_time: float = 0.2
    beta_deg: float = 0.0  # spatial only: azimuth of v about −n from `azimuth_reference`
    azimuth_reference: tuple[float, ...] = spatial_setup.AZIMUTH_REFERENCE  # spatial only


@dataclass(frozen=True)
class Gains:
    kp: tuple[float, ...] = (150.0, 150.0)  # one per task axis (m = 2 planar, 3 spatial)
    kd: tuple[float, ...] = (30.0, 30.0)
    kn: float = 50.0
    kappa: float = 30.0
    null_flow: str = DEFAULT_NULL_FLOW  # "stable" | "paper"


@dataclass(frozen=True)
class Timing:
    dt: float = 1e-3  # control period (s)
    substeps: int = 5  # RK4 substeps per period
    duration: float = 1.5  # simulated time (s)
    control_delay: int = 0  # periods between the controller's sample and its torque acting

    @property
    def n_periods(self) -> int:
        return int(round(self.duration / self.dt))


@dataclass(frozen=True)
class Limits:
    """Run-time guards: beyond these the run stops with a status instead of NaN."""

    max_joint_speed: float = 1.0e3  # rad/s
    max_condition: float = 1.0e3  # cond(J_a) or cond(J M⁻¹ Jᵀ); the paper runs stay below 20
    clip_torques: bool = False  # spatial: the plant gets τ clipped to the URDF efforts (a drive)
    drives: str = Drives.IDEAL  # spatial: DRIVES; "datasheet" clips torques, caps the null motion's joint speeds, faults past them
    velocity_tolerance: float = 0.1  # spatial, drives "datasheet": a joint faster than (1 + this) × its limit faults


@dataclass(frozen=True)
class Sensor:
    """The force sensor between the plant and the controller (nullimpact.description.sensors)."""

    preset: str = SensorPreset.IDEAL  # SENSOR_PRESETS; the keys below override its values
    noise_std: float = 0.0  # N per axis: σ of the white noise
    bias: tuple[float, ...] = (0.0, 0.0)  # N, one per task axis
    cutoff_hz: float = 0.0  # the first-order low-pass's cutoff (0: none)
    delay: int = 0  # control periods between the sample and the controller reading it
    resolution: float = 0.0  # N: the quantisation step (0: none)
    seed: int = 0  # the noise's seed: the same seed, the same samples

    @property
    def ideal(self) -> bool:
        """The true force, at once: no noise, bias, filter, quantisation or delay."""
        return (self.noise_std == 0 and not any(self.bias) and self.cutoff_hz == 0 and self.delay == 0
                and self.resolution == 0)


def preset_sensor(preset: str, m: int, seed: int = 0) -> Sensor:
    """The `[sensor]` values of a preset for an m-dimensional task."""
    f = sensors.PRESETS[preset]
    return Sensor(preset, f.noise_std, (f.bias,) * m, f.cutoff_hz, f.delay, f.resolution, seed)


DEFAULT_CONE_DEG = 45.0
"""The half-angle of the possible contact normals around the path: the unknown-wall study's
largest angle between the path and the wall's inward normal."""


@dataclass(frozen=True)
class Safety:
    """`[safety]`: the body region the approach must be safe for, and whether the path speed is
    limited to its permissible transient speed (docs/safety.md)."""

    mode: str = SafetyMode.OFF  # SAFETY_MODES
    region: str = ""  # the body region ("": the wall's, with wall.model = "body")
    body_model: str = ""  # a body model TOML ("": the shipped one)
    cone_deg: float = DEFAULT_CONE_DEG  # θ: the contact normal lies within θ of the path direction
    margin: float = 0.1  # the share of the transient limit kept in reserve


@lru_cache(maxsize=16)
def _body_model(path: str) -> body_model.BodyModel:
    return body_model.load_body_model(path or None)


def resolve_region(name: str, model_path: str, source: str, key: str) -> body_model.BodyRegion:
    """The region `name` of the body model at `model_path` ("" the shipped one), or one line naming `key`."""
    model_key = key.rsplit(".", 1)[0] + ".body_model"
    try:
        model = _body_model(model_path)
    except ConfigError as exc:
        raise ConfigError(f"{source}: {model_key}: {exc}") from None
    try:
        return model.region(name, key)
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None


@dataclass(frozen=True)
class Scenario:
    robot: RobotSpec | SpatialChain = DDARM_II
    wall: Wall = field(default_factory=Wall)
    trajectory: Trajectory = field(default_factory=Trajectory)
    gains: Gains = field(default_factory=Gains)
    timing: Timing = field(default_factory=Timing)
    limits: Limits = field(default_factory=Limits)
    strategy: str = DEFAULT_STRATEGY
    impact_threshold: float = 1.0  # N: the first sample above it is the first impact
    q0: str | tuple[float, ...] = "optimal"  # "optimal", "paper" or explicit angles
    plant: str = "embedded"  # PLANTS
    q0_seed: tuple[float, ...] | None = None  # spatial: IPOPT's start for q0 = "optimal" (None: the robot's)
    sensor: Sensor = field(default_factory=Sensor)
    safety: Safety = field(default_factory=Safety)

    @property
    def spatial(self) -> bool:
        return self.robot.kind is RobotKind.SPATIAL

    @property
    def direction(self) -> np.ndarray:
        """Commanded unit direction v: the inward normal −n_w rotated by −α (ψ = 135° − α).

        Spatial: α from −n, β about −n from the scenario's azimuth reference (spatial_setup)."""
        tr = self.trajectory
        if self.spatial:
            return spatial_setup.direction_3d(self.wall.normal, tr.alpha_deg, tr.beta_deg, tr.azimuth_reference)
        a = math.radians(self.trajectory.alpha_deg)
        inward = -np.asarray(self.wall.normal)
        c, s = math.cos(-a), math.sin(-a)
        return np.array([c * inward[0] - s * inward[1], s * inward[0] + c * inward[1]])

    @property
    def datasheet_drives(self) -> bool:
        """The drives limit torque and speed as the URDF says (`limits.drives = "datasheet"`)."""
        return self.spatial and self.limits.drives == Drives.DATASHEET

    @property
    def kappa_applied(self) -> float:
        """The gradient-projection rate the controller uses: 0 for strategy "none"."""
        return 0.0 if self.strategy == Strategy.NONE else self.gains.kappa

    @property
    def uses_partition(self) -> bool:
        """Whether the control law needs J_a: the paper's flow does; the stable flow's law is basis-free."""
        return self.gains.null_flow == NullFlow.PAPER

    @property
    def contact_region(self) -> body_model.BodyRegion | None:
        """The body region the wall is (`wall.model = "body"`), else None."""
        if self.wall.model != WallModel.BODY:
            return None
        return resolve_region(self.wall.region, self.wall.body_model, "scenario", "wall.region")

    @property
    def safety_region(self) -> body_model.BodyRegion | None:
        """The body region of `[safety]` (its own, else the wall's), None when neither names one."""
        if self.safety.region:
            return resolve_region(self.safety.region, self.safety.body_model, "scenario", "safety.region")
        return self.contact_region

    def initial_index_direction(self) -> np.ndarray:
        """u at t = 0: the wall normal for the oracle, else the commanded direction."""
        return np.asarray(self.wall.normal, float) if self.strategy == Strategy.NORMAL else self.direction

    def to_dict(self) -> dict[str, Any]:
        d = {
            "plant": self.plant,
            "strategy": self.strategy,
            "q0": self.q0 if isinstance(self.q0, str) else list(self.q0),
            "impact": {"threshold": self.impact_threshold},
            "robot": self.robot.to_dict(),
        }
        if self.q0_seed is not None:
            d["q0_seed"] = list(self.q0_seed)
        keys = SPATIAL_FIELDS if self.spatial else FIELDS  # a planar scenario has no spatial-only keys
        for name in ("wall", "trajectory", "gains", "timing", "limits", "sensor", "safety"):
            d[name] = {k: list(x) if isinstance(x, tuple) else x for k, x in asdict(getattr(self, name)).items()
                       if k in keys[name]}
        return d

    def digest(self) -> str:
        """Stable hash of the scenario (keys sweeps' --resume)."""
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()



Check = Callable[[Any, str, str], Any]
"""(value, source, key path) -> the validated value, or a ConfigError naming them."""


def _num(unit: str, **bounds: float) -> Check:
    return lambda x, source, path: v.number(x, source, path, unit=unit, **bounds)


def _vec(unit: str, size: int = 2, **bounds: float) -> Check:
    return lambda x, source, path: v.vector(x, size, source, path, unit=unit, **bounds)


def _unit(size: int) -> Check:
    return lambda x, source, path: v.unit_vector(x, source, path, size)


def _text(value: Any, source: str, path: str) -> str:
    if not isinstance(value, str):
        raise v.fail(source, path, value, "a string")
    return value


def _flag(value: Any, source: str, path: str) -> bool:
    if not isinstance(value, bool):
        raise v.fail(source, path, value, "true or false")
    return value


MAX_COORDINATE = 1e3  # m: points far beyond any arm's reach
MAX_SUBSTEPS = 100  # RK4 substeps are unrolled in the generated code: more would not build in sane time
MAX_DURATION = 1e6  # s (11.6 days); the memory budget usually refuses long runs first (nullimpact.budget)

def fields(m: int = 2) -> dict[str, dict[str, Check]]:
    """The scenario keys of an m-dimensional task (2: planar; 3: spatial, with its own keys)."""
    table = {
        "wall": {
            "point": _vec("m", m, ge=-MAX_COORDINATE, le=MAX_COORDINATE),
            "normal": _unit(m),
            "stiffness": _num("N/m", gt=0, le=1e12),
            "damping": _num("N s/m", ge=0, le=1e9),
            "model": lambda x, source, path: v.choice(x, WALL_MODELS, source, path),
            "friction": _num("", ge=0, le=10),  # μ; skin is 0.2 to above 1 (docs/sensing.md)
            "hc_exponent": _num("", gt=0, le=10),
            "hc_damping": _num("N s/m^(n+1)", ge=0, le=1e15),
            "slip_velocity": _num("m/s", gt=0, le=10),
            "region": _text,
            "body_model": _text,
        },
        "trajectory": {
            "start": _vec("m", m, ge=-MAX_COORDINATE, le=MAX_COORDINATE),
            "alpha_deg": _num("degrees", gt=-90, lt=90),
            "speed": _num("m/s", gt=0, le=100),
            "ramp_time": _num("s", ge=1e-6, le=1e4),  # divides t in the speed blend
        },
        "gains": {
            "kp": _vec("1/s^2", m, gt=0, le=1e12),
            "kd": _vec("1/s", m, gt=0, le=1e9),
            "kn": _num("1/s", gt=0, le=1e9),
            "kappa": _num("1/s", gt=0, le=1e9),
            "null_flow": lambda x, source, path: v.choice(x, NULL_FLOWS, source, path),
        },
        "timing": {
            "dt": _num("s", ge=1e-7, le=1),  # 10 MHz control; smaller underflows duration / dt
            "substeps": lambda x, source, path: v.integer(x, source, path, ge=1, le=MAX_SUBSTEPS),
            "duration": _num("s", gt=0, le=MAX_DURATION),
            "control_delay": lambda x, source, path: v.integer(x, source, path, ge=0, le=MAX_DELAY),
        },
        "impact": {"threshold": _num("N", gt=0, le=1e9)},
        "limits": {
            "max_joint_speed": _num("rad/s", ge=1e-3, le=1e6),
            "max_condition": _num("", gt=1, le=1e16),  # beyond 1/eps a condition number means nothing
        },
        "sensor": {
            "preset": lambda x, source, path: v.choice(x, SENSOR_PRESETS, source, path),
            "noise_std": _num("N", ge=0, le=1e6),
            "bias": _vec("N", m, ge=-1e6, le=1e6),
            "cutoff_hz": _num("Hz", ge=0, le=1e9),  # 0: no filter; below the Nyquist rate (checked with timing.dt)
            "delay": lambda x, source, path: v.integer(x, source, path, ge=0, le=MAX_DELAY),
            "resolution": _num("N", ge=0, le=1e6),
            "seed": lambda x, source, path: v.integer(x, source, path, ge=0, le=2**63 - 1),
        },
        "safety": {
            "mode": lambda x, source, path: v.choice(x, SAFETY_MODES, source, path),
            "region": _text,
            "body_model": _text,
            "cone_deg": _num("degrees", gt=0, lt=90),
            "margin": _num("", ge=0, lt=1),
        },
    }
    if m == 3:
        table["trajectory"]["beta_deg"] = _num("degrees", ge=-360, le=360)
        table["trajectory"]["azimuth_reference"] = _unit(3)
        table["limits"]["clip_torques"] = _flag
        table["limits"]["drives"] = lambda x, source, path: v.choice(x, DRIVES, source, path)
        table["limits"]["velocity_tolerance"] = _num("", ge=0, le=10)
    return table


FIELDS = fields(2)
SPATIAL_FIELDS = fields(3)
"""Every scenario key in a section, numeric ones with their physically meaningful range: the one
check for files, sweeps and command-line options (`check_field`). Ranges are wide; they exist so
arithmetic cannot overflow."""

MAX_ANGLE = 1e3  # rad, for explicit q0 entries


def check_field(path: str, value: Any, source: str) -> Any:
    """Validate one dotted scenario key ("timing.substeps") exactly as a scenario file would."""
    section, key = path.split(".")
    return FIELDS[section][key](value, source, path)


PAPER_SCENARIO = Scenario(gains=Gains(null_flow="paper"))
"""The paper's section 5 exactly, with eq. 17's flow (what `reproduce` runs)."""


def _section(data: Mapping[str, Any], key: str, source: str, fields: Mapping[str, Mapping[str, Check]]) -> Mapping[str, Any]:
    table = data.get(key, {})
    v.check_keys(table, fields[key], source, key)
    return table


def _values(data: Mapping[str, Any], name: str, defaults: Mapping[str, Any], source: str,
            fields: Mapping[str, Mapping[str, Check]] = FIELDS) -> dict[str, Any]:
    """Section `name` checked key by key (`fields`: FIELDS or SPATIAL_FIELDS), on top of `defaults`."""
    table = _section(data, name, source, fields)
    return {k: check(table.get(k, defaults[k]), source, f"{name}.{k}") for k, check in fields[name].items()}


def scenario_from_dict(data: Mapping[str, Any], source: str = "scenario", base_dir: Path | None = None) -> Scenario:
    """Validate a scenario table (TOML layout) on top of the defaults."""
    top = ("plant", "strategy", "q0", "q0_seed", "robot", "wall", "trajectory", "gains", "timing", "impact", "limits",
           "sensor", "safety")
    v.check_keys(data, top, source, "")
    robot: RobotSpec | SpatialChain = DDARM_II
    if "robot" in data:
        raw = data["robot"]
        if isinstance(raw, str) and is_spatial_robot(raw):
            robot = resolve_spatial(raw, base_dir)
        elif isinstance(raw, Mapping) and "urdf" in raw:
            robot = load_chain(raw, source, "robot", base_dir)
        elif isinstance(raw, Mapping) and "joints" in raw:  # a resolved chain (Scenario.to_dict, sweeps)
            try:
                robot = SpatialChain.from_dict(raw)
            except (KeyError, TypeError, ValueError) as exc:
                raise ConfigError(f"{source}: robot: not a resolved spatial chain ({exc!r})") from None
        elif isinstance(raw, str):
            path = Path(raw)
            if base_dir is not None and not path.is_absolute():
                path = base_dir / path
            robot = load_planar_robot(path)
        elif isinstance(raw, Mapping):
            robot = robot_from_dict(raw, source, "robot")
        else:
            raise v.fail(source, "robot", raw, "a robot TOML path or a [robot] table")
    base = default_scenario(robot)
    m = robot.task_dim
    table = SPATIAL_FIELDS if m == 3 else FIELDS
    wall = Wall(**_values(data, "wall", asdict(base.wall), source, table))
    wall = replace(wall, body_model=_relative(wall.body_model, base_dir))
    plant = v.choice(data.get("plant", base.plant), PLANTS, source, "plant")
    check_plant(plant, wall.model, source, spatial=m == 3)
    traj = Trajectory(**_values(data, "trajectory", asdict(base.trajectory), source, table))
    if m == 3:
        try:
            spatial_setup.azimuth_basis(wall.normal, traj.azimuth_reference)
        except ConfigError as exc:
            raise ConfigError(f"{source}: {exc}") from None
    gains = Gains(**_values(data, "gains", asdict(base.gains), source, table))
    timing = Timing(**_values(data, "timing", asdict(base.timing), source, table))
    if timing.duration < timing.dt:
        raise v.fail(source, "timing.duration", timing.duration, f"at least one control period (dt = {timing.dt:g})")
    limits = _limits(data, base.limits, source, table)
    threshold = _values(data, "impact", {"threshold": base.impact_threshold}, source, table)["threshold"]
    strategy = v.choice(data.get("strategy", base.strategy), STRATEGIES, source, "strategy")
    q0 = parse_q0(data.get("q0", base.q0), robot.n, source, "q0")
    if m == 3 and q0 == "paper":
        raise v.fail(source, "q0", q0, '"optimal" or a list of joint angles ("paper" is the planar DDArm-II\'s)')
    seed = base.q0_seed
    if "q0_seed" in data:
        if m != 3:
            raise v.fail(source, "q0_seed", data["q0_seed"], "absent for a planar robot (it is IPOPT's start for a spatial arm)")
        seed = v.vector(data["q0_seed"], robot.n, source, "q0_seed")
        _check_inside(cast(SpatialChain, robot), seed, source, "q0_seed")  # m == 3: a chain
    if m == 3 and not isinstance(q0, str):
        _check_inside(cast(SpatialChain, robot), q0, source, "q0")
    sensor = _sensor(data, m, source, table)
    _check_timing(wall, timing, sensor, source)
    safety = Safety(**_values(data, "safety", asdict(base.safety), source, table))
    safety = replace(safety, body_model=_relative(safety.body_model, base_dir))
    _check_regions(wall, safety, source)
    return Scenario(robot, wall, traj, gains, timing, limits, strategy, threshold, q0, plant, seed, sensor, safety)


def _relative(path: str, base_dir: Path | None) -> str:
    """A body-model path of a scenario file, relative to the file."""
    if not path or base_dir is None or Path(path).is_absolute():
        return path
    return str(base_dir / path)


def _check_regions(wall: Wall, safety: Safety, source: str) -> None:
    """The body regions exist, and a speed limit has a region where transient contact is permitted."""
    if wall.model == WallModel.BODY:
        if not wall.region:
            raise v.fail(source, "wall.region", wall.region, 'a body region with wall.model = "body" (e.g. "hands and fingers")')
        resolve_region(wall.region, wall.body_model, source, "wall.region")
        if wall.damping != 0:
            raise v.fail(source, "wall.damping", wall.damping, '0 with wall.model = "body" (its damping is wall.hc_damping)')
    elif wall.region:
        raise v.fail(source, "wall.region", wall.region, f'"" with wall.model = "{wall.model}" (a region is a "body" wall\'s)')
    if safety.region:
        region = resolve_region(safety.region, safety.body_model, source, "safety.region")
    elif wall.model == WallModel.BODY:
        region = resolve_region(wall.region, wall.body_model, source, "wall.region")
    elif safety.mode == SafetyMode.LIMIT:
        raise v.fail(source, "safety.region", safety.region, 'a body region with safety.mode = "limit" (or a wall.model = "body")')
    else:
        return
    if safety.mode == SafetyMode.LIMIT and region.transient_force is None:
        raise v.fail(source, "safety.region", region.name, "a region where transient contact is permitted "
                     "(ISO/TS 15066 allows none for the skull, forehead and face: no speed is safe there)")


def _limits(data: Mapping[str, Any], base: Limits, source: str, table: Mapping[str, Mapping[str, Check]]) -> Limits:
    """`[limits]`; `clip_torques` follows `drives` unless it is given ("datasheet" clips; a
    datasheet run may still turn the clipping off, to see what the law asks for)."""
    given = data.get("limits", {})
    values = _values(data, "limits", asdict(base), source, table)
    if isinstance(given, Mapping) and "drives" in given and "clip_torques" not in given:
        values["clip_torques"] = values["drives"] == Drives.DATASHEET
    return Limits(**values)


def _sensor(data: Mapping[str, Any], m: int, source: str, table: Mapping[str, Mapping[str, Check]]) -> Sensor:
    """`[sensor]`: the preset's values, then the keys given."""
    raw = _section(data, "sensor", source, table)
    preset = table["sensor"]["preset"](raw.get("preset", SensorPreset.IDEAL), source, "sensor.preset")
    return Sensor(**_values(data, "sensor", asdict(preset_sensor(preset, m)), source, table))


def _check_timing(wall: Wall, timing: Timing, sensor: Sensor, source: str) -> None:
    """Keys that are only wrong together: a cutoff above the Nyquist rate, a delay as long as the
    run, a linear damping on a Hunt-Crossley wall, friction on MuJoCo's frictionless native wall."""
    nyquist = 0.5 / timing.dt
    if sensor.cutoff_hz >= nyquist:
        raise v.fail(source, "sensor.cutoff_hz", sensor.cutoff_hz, f"< {nyquist:g} Hz, the Nyquist rate of "
                     f"timing.dt = {timing.dt:g} s (0: no filter){_preset_note(sensor, 'cutoff_hz')}")
    for path, delay in (("sensor.delay", sensor.delay), ("timing.control_delay", timing.control_delay)):
        if delay >= timing.n_periods:
            raise v.fail(source, path, delay, f"< {timing.n_periods} control periods, the run's length "
                         f"(timing.duration = {timing.duration:g} s at timing.dt = {timing.dt:g} s)")
    if wall.model == WallModel.HUNT_CROSSLEY and wall.damping != 0:
        raise v.fail(source, "wall.damping", wall.damping, '0 with wall.model = "hunt-crossley" (its damping is wall.hc_damping)')
    if wall.model == WallModel.MUJOCO and wall.friction != 0:
        raise v.fail(source, "wall.friction", wall.friction, '0 with wall.model = "mujoco" (the native wall is frictionless; '
                     'use "penalty" or "hunt-crossley" for friction on the MuJoCo plant)')


def _preset_note(sensor: Sensor, key: str) -> str:
    """' (the value of preset P)' when a bad value came from the preset, not from the file."""
    if sensor.preset == SensorPreset.IDEAL:
        return ""
    return f" (preset {sensor.preset!r} sets it; override sensor.{key})"


def _check_inside(chain: SpatialChain, q: tuple[float, ...], source: str, path: str) -> None:
    """A configuration given for a spatial arm lies within its URDF joint limits."""
    for joint, value in zip(chain.joints, q, strict=False):
        if not joint.lower <= value <= joint.upper:
            raise v.fail(source, path, list(q), f"angles within the joint limits ({joint.name}: "
                         f"{value:g} outside [{joint.lower:g}, {joint.upper:g}])")


def default_scenario(robot: Robot | None = None) -> Scenario:
    """The paper's scenario for a planar robot; spatial_setup's default for a spatial one."""
    if robot is None or robot.kind is RobotKind.PLANAR:
        return Scenario() if robot is None else Scenario(robot=cast(RobotSpec, robot))
    chain = cast(SpatialChain, robot)  # not planar: a chain
    d = spatial_setup.defaults_for(chain)
    start = spatial_setup.chain_points(chain, d.seed)[:, -1]
    inward = np.array(d.inward)
    return Scenario(
        robot=chain,
        wall=Wall(point=tuple((start + spatial_setup.WALL_AHEAD * inward).tolist()), normal=tuple((-inward).tolist())),
        trajectory=Trajectory(start=tuple(start.tolist()), alpha_deg=45.0),
        gains=Gains(kp=(d.kp,) * 3, kd=(d.kd,) * 3, kn=d.kn, kappa=d.kappa),  # the default flow, stable
        limits=Limits(clip_torques=True, drives=Drives.DATASHEET),  # drives as on the datasheet (docs/sensing.md)
        q0_seed=d.seed,
        sensor=Sensor(bias=(0.0,) * 3),
    )


def check_plant(plant: str, wall_model: str, source: str, spatial: bool = False) -> None:
    """MuJoCo's native contact exists only in the MuJoCo plant (planar and spatial arms alike)."""
    if wall_model == WallModel.MUJOCO and plant != PlantKind.MUJOCO:
        raise v.fail(source, "wall.model", wall_model, f'"penalty" with plant = "{plant}" (MuJoCo contact needs plant = "mujoco")')


def with_values(sc: Scenario, values: Mapping[str, Any], source: str) -> Scenario:
    """`sc` with dotted keys replaced ("timing.duration", "q0"), validated as a scenario file is:
    the command line's options go through here, so an option and its TOML key accept the same."""
    data = sc.to_dict()
    if "sensor.preset" in values:  # a new preset brings its own values, except those also given
        data["sensor"] = {"seed": sc.sensor.seed}
    if "limits.drives" in values:  # and new drives their clipping
        data["limits"].pop("clip_torques", None)
    for path, value in values.items():
        section, _, key = path.rpartition(".")
        (data.setdefault(section, {}) if section else data)[key] = value
    return scenario_from_dict(data, source)


def parse_q0(value: Any, n: int, source: str, path: str) -> str | tuple[float, ...]:
    """'optimal', 'paper' or a list of n joint angles."""
    if isinstance(value, str):
        return v.choice(value, ("optimal", "paper"), source, path)
    return v.vector(value, n, source, path, unit="rad", ge=-MAX_ANGLE, le=MAX_ANGLE)


def load_scenario(path: str | Path) -> Scenario:
    """Read a scenario TOML file; relative robot paths are relative to the file."""
    path = Path(path)
    data = v.read_toml(path, "scenario")
    return scenario_from_dict(data, source=str(path), base_dir=path.parent)


def _toml_value(x: Any) -> str:
    """One TOML value: strings quoted as JSON (a subset of TOML's basic strings), lists and tuples as arrays."""
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, str):
        return json.dumps(x)
    if isinstance(x, (list, tuple)):
        return "[" + ", ".join(_toml_value(i) for i in x) + "]"
    if isinstance(x, Path):
        return json.dumps(str(x))
    return repr(x)


def _toml_table(name: str, table: Mapping[str, Any], array: bool = False) -> list[str]:
    """`table` as a TOML table `[name]` (or one entry of `[[name]]`), sub-tables and arrays of tables after its keys."""
    lines = [f"[[{name}]]" if array else f"[{name}]"]
    nested: list[str] = []
    for key, value in table.items():
        if isinstance(value, Mapping):
            nested += _toml_table(f"{name}.{key}", value)
        elif isinstance(value, (list, tuple)) and value and all(isinstance(x, Mapping) for x in value):
            for entry in value:
                nested += _toml_table(f"{name}.{key}", entry, array=True)
        else:
            bare = str(key).replace("_", "").replace("-", "").isalnum() and str(key).isascii()
            lines.append(f"{key if bare else json.dumps(str(key))} = {_toml_value(value)}")
    return lines + nested


def _robot_toml(s: Scenario, robot_name: str | None) -> tuple[str | None, list[str]]:
    """How the printed scenario names its robot so that it reads back as the same robot: the value
    of `robot = ...` (None: a table, or the default robot), and the `[robot]` table's lines.

    Planar robots other than DDArm-II are printed as their table (a path string is read as a
    planar robot TOML relative to the scenario file); built-in spatial arms by name; a URDF by its
    absolute path; a robot TOML's spatial `[robot]` table as that table, its urdf made absolute."""
    if s.robot.kind is RobotKind.PLANAR:
        if s.robot == DDARM_II:
            return None, []
        return None, _toml_table("robot", s.robot.to_dict())
    if robot_name is None or is_spatial_robot(robot_name):
        if robot_name is not None and robot_name.lower().endswith(".urdf"):
            return str(Path(robot_name).resolve()), []
        return robot_name or s.robot.name, []
    path = Path(robot_name)
    table = dict(v.read_toml(path, "robot").get("robot") or {})
    urdf = Path(str(table["urdf"]))
    table["urdf"] = str(urdf if urdf.is_absolute() else (path.parent / urdf).resolve())
    return None, _toml_table("robot", table)


def default_toml(s: Scenario | None = None, robot_name: str | None = None) -> str:
    """The defaults as a commented TOML file (`nullimpact run [--robot R] --print-config`); it
    reads back (scenario_from_dict) as the same scenario, whatever kind of robot it names."""
    s = s or Scenario()
    d = s.to_dict()
    fmt = _toml_value
    lines = [
        "# nullimpact scenario (defaults: the paper's section 5, formulation.md)",
        f'plant = {fmt(s.plant)}   # one of: {", ".join(PLANTS)} (mujoco: pip install \'nullimpact[mujoco]\')',
        f'strategy = {fmt(s.strategy)}   # one of: {", ".join(STRATEGIES)}',
        'q0 = "optimal"   # "optimal" (IPOPT maximiser of the index), "paper", or a list of angles',
        '# robot = "my_robot.toml"   # default: DDArm-II (Table 1); or a [robot] table with [[robot.links]]',
        "",
    ]
    lines[3] = f"q0 = {fmt(s.q0)}   # " + lines[3].split("# ", 1)[1]
    name, robot_table = _robot_toml(s, robot_name)
    if s.spatial:  # the spatial robot's own defaults (docs/spatial-arms.md)
        lines[3] = f"q0 = {fmt(s.q0)}   # \"optimal\" (IPOPT maximiser of the index within the joint limits) or 7 angles"
        lines[4] = (f"robot = {fmt(name)}   # panda, iiwa14, a .urdf path or a [robot] table" if name is not None
                    else f"# robot: the [robot] table below (from {robot_name})")
        assert s.q0_seed is not None  # a spatial scenario printed here is a default one, which has its seed
        lines.insert(5, f"q0_seed = {fmt(list(s.q0_seed))}   # IPOPT's start")
    elif robot_table:
        lines[4] = f"# robot: the [robot] table below ({s.robot.name}{f', from {robot_name}' if robot_name else ''})"
    if robot_table:
        lines += robot_table + [""]
    for section in ("wall", "trajectory", "gains", "timing", "impact", "limits", "sensor", "safety"):
        lines.append(f"[{section}]")
        for k, x in d[section].items():
            lines.append(f"{k} = {fmt(x)}")
        lines.append("")
    return "\n".join(lines)

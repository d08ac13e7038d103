"""Scenario configuration: robot, wall, path, gains, timing, strategy (formulation.md §5).

Dataclasses with the paper's defaults; `load_scenario` reads a TOML file and
rejects unknown keys, wrong types and out-of-range values with the key path.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from symbolic import validation as v
from symbolic.errors import ConfigError
from symbolic.robot import DDARM_II, RobotSpec, load_robot, robot_from_dict

STRATEGIES = ("none", "normal", "velocity", "velocity+force")
"""Null-motion strategies: baseline, known-wall oracle (eq. 11), eq. 17, eq. 17 then 18."""

DEFAULT_STRATEGY = "velocity+force"
NULL_FLOWS = ("paper", "stable")
"""Null-space flows, in the order of symbolic.kdjsd.NULL_FLOWS: eq. 17's ν_d = κZᵀ∇m, or the
basis-free, rate-bounded ascent (README: the stable null-space flow)."""
DEFAULT_NULL_FLOW = "stable"
"""The default for run, sweep and study (the study: README, where it fails); reproduce uses "paper"."""
PAPER_ALPHAS_DEG = (0.0, 30.0, 45.0, 60.0)
PLANTS = ("embedded", "mujoco")
"""Who integrates the arm: the generated chunk loop, or MuJoCo (runtime/plants/, extra [mujoco])."""
WALL_MODELS = ("penalty", "mujoco")
"""The wall: the project's spring(-damper) law, or MuJoCo's native soft contact (plant "mujoco" only)."""


@dataclass(frozen=True)
class Wall:
    """Half-plane wall: a point on it, unit normal into the free side, spring and damper."""

    point: tuple[float, float] = (-0.4, 0.0)
    normal: tuple[float, float] = (1 / math.sqrt(2), -1 / math.sqrt(2))
    stiffness: float = 2.0e5
    damping: float = 0.0
    model: str = "penalty"  # WALL_MODELS


@dataclass(frozen=True)
class Trajectory:
    """Straight line from `start`, at angle `alpha_deg` from the inward wall normal."""

    start: tuple[float, float] = (0.0, 0.15)
    alpha_deg: float = 45.0
    speed: float = 0.4
    ramp_time: float = 0.2


@dataclass(frozen=True)
class Gains:
    kp: tuple[float, float] = (150.0, 150.0)
    kd: tuple[float, float] = (30.0, 30.0)
    kn: float = 50.0
    kappa: float = 30.0
    null_flow: str = DEFAULT_NULL_FLOW  # "stable" | "paper"


@dataclass(frozen=True)
class Timing:
    dt: float = 1e-3  # control period (s)
    substeps: int = 5  # RK4 substeps per period
    duration: float = 1.5  # simulated time (s)

    @property
    def n_periods(self) -> int:
        return int(round(self.duration / self.dt))


@dataclass(frozen=True)
class Limits:
    """Run-time guards: beyond these the run stops with a status instead of NaN."""

    max_joint_speed: float = 1.0e3  # rad/s
    max_condition: float = 1.0e3  # cond(J_a) or cond(J M⁻¹ Jᵀ); the paper runs stay below 20


@dataclass(frozen=True)
class Scenario:
    robot: RobotSpec = DDARM_II
    wall: Wall = field(default_factory=Wall)
    trajectory: Trajectory = field(default_factory=Trajectory)
    gains: Gains = field(default_factory=Gains)
    timing: Timing = field(default_factory=Timing)
    limits: Limits = field(default_factory=Limits)
    strategy: str = DEFAULT_STRATEGY
    impact_threshold: float = 1.0  # N: the first sample above it is the first impact
    q0: str | tuple[float, ...] = "optimal"  # "optimal", "paper" or explicit angles
    plant: str = "embedded"  # PLANTS

    @property
    def direction(self) -> np.ndarray:
        """Commanded unit direction v: the inward normal −n_w rotated by −α (ψ = 135° − α)."""
        a = math.radians(self.trajectory.alpha_deg)
        inward = -np.asarray(self.wall.normal)
        c, s = math.cos(-a), math.sin(-a)
        return np.array([c * inward[0] - s * inward[1], s * inward[0] + c * inward[1]])

    @property
    def kappa_applied(self) -> float:
        """The gradient-projection rate the controller uses: 0 for strategy "none"."""
        return 0.0 if self.strategy == "none" else self.gains.kappa

    @property
    def uses_partition(self) -> bool:
        """Whether the control law needs J_a: the paper's flow does; the stable flow's law is basis-free."""
        return self.gains.null_flow == "paper"

    def initial_index_direction(self) -> np.ndarray:
        """u at t = 0: the wall normal for the oracle, else the commanded direction."""
        return np.asarray(self.wall.normal, float) if self.strategy == "normal" else self.direction

    def to_dict(self) -> dict[str, Any]:
        d = {
            "plant": self.plant,
            "strategy": self.strategy,
            "q0": self.q0 if isinstance(self.q0, str) else list(self.q0),
            "impact": {"threshold": self.impact_threshold},
            "robot": self.robot.to_dict(),
        }
        for name in ("wall", "trajectory", "gains", "timing", "limits"):
            d[name] = {k: list(x) if isinstance(x, tuple) else x for k, x in asdict(getattr(self, name)).items()}
        return d

    def digest(self) -> str:
        """Stable hash of the scenario (keys sweeps' --resume)."""
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()



Check = Callable[[Any, str, str], Any]
"""(value, source, key path) -> the validated value, or a ConfigError naming them."""


def _num(unit: str, **bounds: float) -> Check:
    return lambda x, source, path: v.number(x, source, path, unit=unit, **bounds)


def _vec(unit: str, **bounds: float) -> Check:
    return lambda x, source, path: v.vector(x, 2, source, path, unit=unit, **bounds)


MAX_COORDINATE = 1e3  # m: points far beyond any arm's reach
MAX_SUBSTEPS = 100  # RK4 substeps are unrolled in the generated code: more would not build in sane time
MAX_DURATION = 1e6  # s (11.6 days); the memory budget usually refuses long runs first (runtime.budget)

FIELDS: dict[str, dict[str, Check]] = {
    "wall": {
        "point": _vec("m", ge=-MAX_COORDINATE, le=MAX_COORDINATE),
        "normal": v.unit_vector,
        "stiffness": _num("N/m", gt=0, le=1e12),
        "damping": _num("N s/m", ge=0, le=1e9),
        "model": lambda x, source, path: v.choice(x, WALL_MODELS, source, path),
    },
    "trajectory": {
        "start": _vec("m", ge=-MAX_COORDINATE, le=MAX_COORDINATE),
        "alpha_deg": _num("degrees", gt=-90, lt=90),
        "speed": _num("m/s", gt=0, le=100),
        "ramp_time": _num("s", ge=1e-6, le=1e4),  # divides t in the speed blend
    },
    "gains": {
        "kp": _vec("1/s^2", gt=0, le=1e12),
        "kd": _vec("1/s", gt=0, le=1e9),
        "kn": _num("1/s", gt=0, le=1e9),
        "kappa": _num("1/s", gt=0, le=1e9),
        "null_flow": lambda x, source, path: v.choice(x, NULL_FLOWS, source, path),
    },
    "timing": {
        "dt": _num("s", ge=1e-7, le=1),  # 10 MHz control; smaller underflows duration / dt
        "substeps": lambda x, source, path: v.integer(x, source, path, ge=1, le=MAX_SUBSTEPS),
        "duration": _num("s", gt=0, le=MAX_DURATION),
    },
    "impact": {"threshold": _num("N", gt=0, le=1e9)},
    "limits": {
        "max_joint_speed": _num("rad/s", ge=1e-3, le=1e6),
        "max_condition": _num("", gt=1, le=1e16),  # beyond 1/eps a condition number means nothing
    },
}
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


def _section(data: Mapping[str, Any], key: str, source: str) -> Mapping[str, Any]:
    table = data.get(key, {})
    v.check_keys(table, FIELDS[key], source, key)
    return table


def _values(data: Mapping[str, Any], name: str, defaults: Mapping[str, Any], source: str) -> dict[str, Any]:
    """Section `name` checked key by key, on top of `defaults`."""
    table = _section(data, name, source)
    return {k: check(table.get(k, defaults[k]), source, f"{name}.{k}") for k, check in FIELDS[name].items()}


def scenario_from_dict(data: Mapping[str, Any], source: str = "scenario", base_dir: Path | None = None) -> Scenario:
    """Validate a scenario table (TOML layout) on top of the defaults."""
    base = Scenario()
    top = ("plant", "strategy", "q0", "robot", "wall", "trajectory", "gains", "timing", "impact", "limits")
    v.check_keys(data, top, source, "")
    robot = base.robot
    if "robot" in data:
        raw = data["robot"]
        if isinstance(raw, str):
            path = Path(raw)
            if base_dir is not None and not path.is_absolute():
                path = base_dir / path
            robot = load_robot(path)
        elif isinstance(raw, Mapping):
            robot = robot_from_dict(raw, source, "robot")
        else:
            raise v.fail(source, "robot", raw, "a robot TOML path or a [robot] table")
    wall = Wall(**_values(data, "wall", asdict(base.wall), source))
    plant = v.choice(data.get("plant", base.plant), PLANTS, source, "plant")
    check_plant(plant, wall.model, source)
    traj = Trajectory(**_values(data, "trajectory", asdict(base.trajectory), source))
    gains = Gains(**_values(data, "gains", asdict(base.gains), source))
    timing = Timing(**_values(data, "timing", asdict(base.timing), source))
    if timing.duration < timing.dt:
        raise v.fail(source, "timing.duration", timing.duration, f"at least one control period (dt = {timing.dt:g})")
    limits = Limits(**_values(data, "limits", asdict(base.limits), source))
    threshold = _values(data, "impact", {"threshold": base.impact_threshold}, source)["threshold"]
    strategy = v.choice(data.get("strategy", base.strategy), STRATEGIES, source, "strategy")
    q0 = parse_q0(data.get("q0", base.q0), robot.n, source, "q0")
    return Scenario(robot, wall, traj, gains, timing, limits, strategy, threshold, q0, plant)


def check_plant(plant: str, wall_model: str, source: str) -> None:
    """MuJoCo's native contact exists only in the MuJoCo plant."""
    if wall_model == "mujoco" and plant != "mujoco":
        raise v.fail(source, "wall.model", wall_model, f'"penalty" with plant = "{plant}" (MuJoCo contact needs plant = "mujoco")')


def with_values(sc: Scenario, values: Mapping[str, Any], source: str) -> Scenario:
    """`sc` with dotted keys replaced ("timing.duration", "q0"), validated as a scenario file is:
    the command line's options go through here, so an option and its TOML key accept the same."""
    data = sc.to_dict()
    for path, value in values.items():
        section, _, key = path.rpartition(".")
        (data[section] if section else data)[key] = value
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


def default_toml() -> str:
    """The defaults as a commented TOML file (`nullimpact run --print-config`)."""
    s = Scenario()
    d = s.to_dict()

    def fmt(x: Any) -> str:
        if isinstance(x, str):
            return json.dumps(x)
        if isinstance(x, list):
            return "[" + ", ".join(fmt(i) for i in x) + "]"
        return repr(x)

    lines = [
        "# nullimpact scenario (defaults: the paper's section 5, formulation.md)",
        f'plant = {fmt(s.plant)}   # one of: {", ".join(PLANTS)} (mujoco: pip install \'nullimpact[mujoco]\')',
        f'strategy = {fmt(s.strategy)}   # one of: {", ".join(STRATEGIES)}',
        'q0 = "optimal"   # "optimal" (IPOPT maximiser of the index), "paper", or a list of angles',
        '# robot = "my_robot.toml"   # default: DDArm-II (Table 1); or a [robot] table with [[robot.links]]',
        "",
    ]
    for name in ("wall", "trajectory", "gains", "timing", "impact", "limits"):
        lines.append(f"[{name}]")
        for k, x in d[name].items():
            lines.append(f"{k} = {fmt(x)}")
        lines.append("")
    return "\n".join(lines)

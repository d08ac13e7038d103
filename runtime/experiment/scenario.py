"""Scenario configuration: robot, wall, path, gains, timing, strategy (formulation.md §5).

Dataclasses with the paper's defaults; `load_scenario` reads a TOML file and
rejects unknown keys, wrong types and out-of-range values with the key path.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping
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


@dataclass(frozen=True)
class Wall:
    """Half-plane wall: a point on it, unit normal into the free side, spring and damper."""

    point: tuple[float, float] = (-0.4, 0.0)
    normal: tuple[float, float] = (1 / math.sqrt(2), -1 / math.sqrt(2))
    stiffness: float = 2.0e5
    damping: float = 0.0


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
    null_flow: str = DEFAULT_NULL_FLOW  # "paper" | "stable"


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



PAPER_SCENARIO = Scenario(gains=Gains(null_flow="paper"))
"""The paper's section 5 exactly, with eq. 17's flow (what `reproduce` runs)."""


def _section(data: Mapping[str, Any], key: str, source: str) -> Mapping[str, Any]:
    table = data.get(key, {})
    if not isinstance(table, Mapping):
        raise v.fail(source, key, table, "a table")
    return table


def scenario_from_dict(data: Mapping[str, Any], source: str = "scenario", base_dir: Path | None = None) -> Scenario:
    """Validate a scenario table (TOML layout) on top of the defaults."""
    base = Scenario()
    top = ("strategy", "q0", "robot", "wall", "trajectory", "gains", "timing", "impact", "limits")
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

    w = _section(data, "wall", source)
    v.check_keys(w, ("point", "normal", "stiffness", "damping"), source, "wall")
    wall = Wall(
        point=v.vector(w.get("point", base.wall.point), 2, source, "wall.point"),
        normal=v.unit_vector(w.get("normal", base.wall.normal), source, "wall.normal"),
        stiffness=v.number(w.get("stiffness", base.wall.stiffness), source, "wall.stiffness", gt=0),
        damping=v.number(w.get("damping", base.wall.damping), source, "wall.damping", ge=0),
    )

    t = _section(data, "trajectory", source)
    v.check_keys(t, ("start", "alpha_deg", "speed", "ramp_time"), source, "trajectory")
    traj = Trajectory(
        start=v.vector(t.get("start", base.trajectory.start), 2, source, "trajectory.start"),
        alpha_deg=v.number(t.get("alpha_deg", base.trajectory.alpha_deg), source, "trajectory.alpha_deg", gt=-90, lt=90),
        speed=v.number(t.get("speed", base.trajectory.speed), source, "trajectory.speed", gt=0),
        ramp_time=v.number(t.get("ramp_time", base.trajectory.ramp_time), source, "trajectory.ramp_time", gt=0),
    )

    g = _section(data, "gains", source)
    v.check_keys(g, ("kp", "kd", "kn", "kappa", "null_flow"), source, "gains")
    gains = Gains(
        kp=v.vector(g.get("kp", base.gains.kp), 2, source, "gains.kp", gt=0),
        kd=v.vector(g.get("kd", base.gains.kd), 2, source, "gains.kd", gt=0),
        kn=v.number(g.get("kn", base.gains.kn), source, "gains.kn", gt=0),
        kappa=v.number(g.get("kappa", base.gains.kappa), source, "gains.kappa", gt=0),
        null_flow=v.choice(g.get("null_flow", base.gains.null_flow), NULL_FLOWS, source, "gains.null_flow"),
    )

    tm = _section(data, "timing", source)
    v.check_keys(tm, ("dt", "substeps", "duration"), source, "timing")
    timing = Timing(
        dt=v.number(tm.get("dt", base.timing.dt), source, "timing.dt", gt=0),
        substeps=v.integer(tm.get("substeps", base.timing.substeps), source, "timing.substeps", ge=1),
        duration=v.number(tm.get("duration", base.timing.duration), source, "timing.duration", gt=0),
    )
    if timing.duration < timing.dt:
        raise v.fail(source, "timing.duration", timing.duration, f"at least one control period (dt = {timing.dt:g})")

    lim = _section(data, "limits", source)
    v.check_keys(lim, ("max_joint_speed", "max_condition"), source, "limits")
    limits = Limits(
        max_joint_speed=v.number(lim.get("max_joint_speed", base.limits.max_joint_speed), source, "limits.max_joint_speed", gt=0),
        max_condition=v.number(lim.get("max_condition", base.limits.max_condition), source, "limits.max_condition", gt=1),
    )

    imp = _section(data, "impact", source)
    v.check_keys(imp, ("threshold",), source, "impact")
    threshold = v.number(imp.get("threshold", base.impact_threshold), source, "impact.threshold", gt=0)

    strategy = v.choice(data.get("strategy", base.strategy), STRATEGIES, source, "strategy")
    q0 = parse_q0(data.get("q0", base.q0), robot.n, source, "q0")
    return Scenario(robot, wall, traj, gains, timing, limits, strategy, threshold, q0)


def parse_q0(value: Any, n: int, source: str, path: str) -> str | tuple[float, ...]:
    """'optimal', 'paper' or a list of n joint angles."""
    if isinstance(value, str):
        return v.choice(value, ("optimal", "paper"), source, path)
    return v.vector(value, n, source, path)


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

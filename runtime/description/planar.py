"""Robot description: a planar serial chain of n >= 3 revolute links, no gravity.

Pure Python (no CasADi), so the runtime can read and hash a robot without
building anything.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from nullimpact.description import validation as v
from nullimpact.errors import ConfigError
from nullimpact.vocab import RobotKind

TASK_DIM = 2
"""The end-effector task is the planar position (m = 2)."""

MIN_LINKS = TASK_DIM + 1

MAX_LINKS = 20
"""The largest chain that is built. Codegen and gcc time grow faster than n (the null-term
kernel is O(n²) instructions with about n live values per row of Ẑ): n = 20 builds within
120 s and about 1 GB; longer chains are refused before any work instead of compiling for minutes."""

STABLE_MAX_JOINTS = 12
"""The largest arm (planar or spatial) whose library carries the stable null flow. Its kernels
cost about n Hessian-vector products and their time derivatives per period (symbolic/
stable_kernels.py), so the per-period cost grows about as n³; a larger arm carries the
paper's flow only, and asking it for "stable" is refused with this limit."""


@dataclass(frozen=True)
class Link:
    """One link: length l, centre-of-mass distance h from its joint, mass, inertia about the COM."""

    length: float
    com: float
    mass: float
    inertia: float


def _check_size(n: int, source: str, path: str) -> None:
    if n > MAX_LINKS:
        raise v.fail(
            source,
            path,
            f"{n} links",
            f"at most {MAX_LINKS} links (the generated C and its compile time grow faster than n; "
            f"n = {MAX_LINKS} builds in under 2 minutes, longer chains are not supported)",
        )


@dataclass(frozen=True)
class RobotSpec:
    """A named chain of links; everything the generated library bakes in."""

    name: str
    links: tuple[Link, ...]

    def __post_init__(self) -> None:  # a spec built in Python meets the same size limit as a file
        _check_size(len(self.links), self.name, "links")

    @property
    def n(self) -> int:
        """Number of joints."""
        return len(self.links)

    @property
    def reach(self) -> float:
        """Outer radius of the workspace (sum of link lengths)."""
        return sum(link.length for link in self.links)

    @property
    def kind(self) -> RobotKind:
        return RobotKind.PLANAR

    @property
    def task_dim(self) -> int:
        """The task is the tip's x-y position."""
        return TASK_DIM

    @property
    def task_joints(self) -> tuple[int, ...]:
        """The paper's split: the first m joints carry the task, the rest the null space."""
        return tuple(range(TASK_DIM))

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(f"joint{i + 1}" for i in range(self.n))

    @property
    def lower(self) -> np.ndarray:
        """Joint angle limits: a planar arm has none (its joints turn freely)."""
        return np.full(self.n, -np.inf)

    @property
    def upper(self) -> np.ndarray:
        return np.full(self.n, np.inf)

    @property
    def velocity_limits(self) -> np.ndarray:
        """Joint speed limits: none on a planar arm (the run's own speed guard still applies)."""
        return np.full(self.n, np.inf)

    @property
    def null_speed_share(self) -> float:
        """The stable flow's joint-speed cap share: 0 (no cap), as there are no speed limits."""
        return 0.0

    def reference_inertia(self) -> float | None:
        """I_ref (kg m²): the inertia about joint 1, stretched out (M₁₁ at q = 0), in closed form.

        A constant of the robot that gives κ of the stable flow the units of the paper's κ.
        """
        reach, total = 0.0, 0.0
        for link in self.links:
            total += link.inertia + link.mass * (reach + link.com) ** 2
            reach += link.length
        return total

    def to_dict(self) -> dict[str, Any]:
        """A plain dict in the TOML layout (round-trips through `robot_from_dict`)."""
        return {"name": self.name, "links": [asdict(link) for link in self.links]}

    def digest(self) -> str:
        """A stable hash of the numeric description (float repr is exact)."""
        text = json.dumps(self.to_dict(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()


DDARM_II = RobotSpec(
    name="DDArm-II",
    links=(
        Link(length=0.350, com=0.141, mass=7.86, inertia=0.112),
        Link(length=0.350, com=0.150, mass=4.10, inertia=0.067),
        Link(length=0.260, com=0.155, mass=2.35, inertia=0.035),
    ),
)
"""Table 1 of the paper: POSTECH DDArm-II."""

def tapered_arm(n: int, length: float = 1.0, mass: float = 14.0) -> RobotSpec:
    """A planar n-link arm of total `length` and `mass` whose links taper 2:1 from base to tip.

    Link i has length ∝ w_i and mass ∝ w_i² (w_i from 2 down to 1: a beam whose width and
    height shrink together), its centre of mass at 45% of its length and the inertia of a
    slender rod, m l²/12. Used for scaling benchmarks and size-limit tests.
    """
    weights = [2.0 - i / (n - 1) for i in range(n)]
    lengths = [length * w / sum(weights) for w in weights]
    masses = [mass * w**2 / sum(w**2 for w in weights) for w in weights]
    links = tuple(Link(length=l, com=0.45 * l, mass=m, inertia=m * l**2 / 12) for l, m in zip(lengths, masses, strict=False))
    return RobotSpec(name=f"tapered-{n}", links=links)


PAPER_Q0 = (-0.575139, 2.242696, 1.504732)
"""The paper's initial configuration for DDArm-II (rad)."""

_LINK_KEYS = ("length", "com", "mass", "inertia")
MIN_LENGTH, MAX_LENGTH = 1e-3, 100.0  # m
MIN_MASS, MAX_MASS = 1e-6, 1e6  # kg
MAX_INERTIA = 1e6  # kg m^2
"""Wide physical ranges for link parameters: they keep M(q) (~ m l^2) far from overflow, and a
link from being so short or light that J or M is singular in floating point (1e-300 m gives NaN)."""


def robot_from_dict(data: Mapping[str, Any], source: str = "robot", path: str = "") -> RobotSpec:
    """Validate a robot table and build a `RobotSpec`; errors name the key path."""
    prefix = f"{path}." if path else ""
    v.check_keys(data, ("name", "links"), source, path)
    name = data.get("name", "custom")
    if not isinstance(name, str) or not 0 < len(name) <= 200 or not name.isprintable() or "*/" in name:
        # printable and without "*/": the name is quoted in a comment of the generated C
        raise v.fail(source, f"{prefix}name", name, "a non-empty printable string of at most 200 characters, without */")
    links_raw = data.get("links")
    if not isinstance(links_raw, list):
        raise v.fail(source, f"{prefix}links", links_raw, "an array of link tables ([[links]])")
    if len(links_raw) < MIN_LINKS:
        raise v.fail(
            source,
            f"{prefix}links",
            f"{len(links_raw)} links",
            f"at least {MIN_LINKS} links (the task is {TASK_DIM}-D, so n >= {MIN_LINKS} is redundant)",
        )
    _check_size(len(links_raw), source, f"{prefix}links")
    links = []
    for i, raw in enumerate(links_raw):
        lp = f"{prefix}links[{i}]"
        v.check_keys(raw, _LINK_KEYS, source, lp)
        for key in _LINK_KEYS:
            if key not in raw:
                raise ConfigError(f"{source}: {lp}.{key} is missing")
        length = v.number(raw["length"], source, f"{lp}.length", ge=MIN_LENGTH, le=MAX_LENGTH, unit="m")
        mass = v.number(raw["mass"], source, f"{lp}.mass", ge=MIN_MASS, le=MAX_MASS, unit="kg")
        inertia = v.number(raw["inertia"], source, f"{lp}.inertia", ge=0, le=MAX_INERTIA, unit="kg m^2")
        com = v.number(raw["com"], source, f"{lp}.com", ge=0, le=length, unit="m")
        links.append(Link(length=length, com=com, mass=mass, inertia=inertia))
    last = links[-1]
    if last.com == 0 and last.inertia == 0:
        raise v.fail(
            source,
            f"{prefix}links[{len(links) - 1}].inertia",
            last.inertia,
            "> 0 when com = 0 (the last joint would move no inertia, so M(q) would be singular)",
        )
    return RobotSpec(name=name, links=tuple(links))


def load_planar_robot(path: str | Path) -> RobotSpec:
    """Read a robot TOML file (top-level `name` and `[[links]]`)."""
    path = Path(path)
    data = v.read_toml(path, "robot")
    return robot_from_dict(data, source=str(path))


def resolve_robot(robot: RobotSpec | str | Path | Mapping[str, Any] | None) -> RobotSpec:
    """Accept None (default DDArm-II), a spec, a dict or a TOML path."""
    if robot is None:
        return DDARM_II
    if isinstance(robot, RobotSpec):
        return robot
    if isinstance(robot, Mapping):
        return robot_from_dict(robot)
    if isinstance(robot, (str, Path)):
        return load_planar_robot(robot)
    raise ConfigError(f"robot = {robot!r}: expected None, a RobotSpec, a table or a TOML path")

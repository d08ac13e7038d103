"""One robot interface over both kinds, and one `load_robot` for anything a user may name.

A robot is either a planar arm (`nullimpact.description.planar.RobotSpec`: links in a
vertical plane, task space x-y) or a spatial chain read from a URDF
(`nullimpact.description.urdf_chain.SpatialChain`: task space the tool point's x-y-z). Code
above this layer talks to `Robot` and asks the robot itself for what differs by kind.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from nullimpact.description.builtin import is_spatial_robot
from nullimpact.description.chain_store import load_chain, resolve_spatial
from nullimpact.description.planar import DDARM_II, RobotSpec, resolve_robot
from nullimpact.description.validation import read_toml
from nullimpact.vocab import RobotKind  # the one vocabulary; re-exported here for `Robot.kind`


@runtime_checkable
class Robot(Protocol):
    """What every robot description offers (both kinds implement it)."""

    @property
    def name(self) -> str: ...

    @property
    def n(self) -> int:
        """Joints the controller moves."""

    @property
    def task_dim(self) -> int:
        """Task-space dimension m: 2 for a planar arm, 3 for a spatial tool point."""

    @property
    def kind(self) -> RobotKind: ...

    @property
    def task_joints(self) -> tuple[int, ...] | None:
        """The m joints of the KD-JSD task split (0-based); None: the model's own default."""

    @property
    def joint_names(self) -> tuple[str, ...]: ...

    @property
    def lower(self) -> np.ndarray:
        """Joint angle lower limits (rad; -inf where there is none)."""

    @property
    def upper(self) -> np.ndarray:
        """Joint angle upper limits (rad; +inf where there is none)."""

    @property
    def velocity_limits(self) -> np.ndarray:
        """Joint speed limits (rad/s; inf where there is none)."""

    @property
    def null_speed_share(self) -> float:
        """The stable flow's joint-speed cap share (0: no cap)."""

    def reference_inertia(self) -> float | None:
        """I_ref (kg m²) where the description alone gives it, else None."""

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able description that `robot_from_manifest` reads back to an equal robot."""

    def digest(self) -> str:
        """A hash of `to_dict()`: equal robots, equal digests."""

    def __hash__(self) -> int:
        """Robots are frozen values (build keys are memoised on them)."""


PLANAR_ROBOTS: dict[str, RobotSpec] = {DDARM_II.name.lower(): DDARM_II}
"""Planar robots known by name (matched case-insensitively)."""


def robot_names() -> str:
    """The built-in robots' names, for messages."""
    from nullimpact.description.builtin import BUILTIN_ROBOTS

    return ", ".join([s.name for s in PLANAR_ROBOTS.values()] + list(BUILTIN_ROBOTS))


def load_robot(robot: Any = None, base_dir: Path | None = None) -> Robot:
    """The robot `robot` names, whatever it is: one dispatch for every `--robot` and `robot =`.

    - planar: None or "DDArm-II" (any case), a planar robot, a TOML path with `[[links]]`, a table
      with links;
    - spatial: a chain, a built-in name (panda, iiwa14), a .urdf path, a table with `urdf`, or
      a TOML file holding such a `[robot]` table, its `urdf` relative to that file.
    Spatial robots go through the chain store, so a URDF is parsed once per set of inputs.
    """
    if isinstance(robot, str) and robot.lower() in PLANAR_ROBOTS:
        return PLANAR_ROBOTS[robot.lower()]
    if is_spatial_robot(robot) or (isinstance(robot, Mapping) and "urdf" in robot):
        return resolve_spatial(robot, base_dir)
    if isinstance(robot, (str, Path)) and Path(robot).suffix.lower() == ".toml":
        table = read_toml(robot, "robot").get("robot")
        if isinstance(table, Mapping) and "urdf" in table:  # a file holding a spatial [robot] table
            return load_chain(table, source=str(robot), base_dir=Path(robot).parent)
    return resolve_robot(robot)

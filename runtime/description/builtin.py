"""Spatial robots by name, by URDF path, or by a scenario-style `[robot]` table.

- `"panda"`, `"iiwa14"`: the built-in descriptions in `symbolic/robots/` with their base, tool
  and measured KD-JSD split;
- `"arm.urdf"` (a path): base = the URDF's root, tool = its only leaf, split measured;
- a table with `urdf` (a path, relative to the file the table came from, or a built-in name),
  `base_link`, `tool_link`, `tool_offset`, `locked_joints`, `task_joints`, `gravity`, `name`.

A robot without `task_joints` gets the split with the best median 1/cond(J_a) over 20000
seeded samples (task_split.py); `task_joints` (joint names, or indices counted from 1)
overrides it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from nullimpact.description import validation as v
from nullimpact.description.urdf_chain import TASK_DIM, SpatialChain, build_chain, check_task_joints
from nullimpact.errors import ConfigError

ROBOT_KEYS = ("urdf", "name", "base_link", "tool_link", "tool_offset", "locked_joints", "task_joints", "gravity",
              "null_speed_share")
DEFAULT_GRAVITY = (0.0, 0.0, -9.81)


@dataclass(frozen=True)
class BuiltinRobot:
    file: str
    base_link: str
    tool_link: str
    task_joints: tuple[int, ...]  # 0-based, measured by task_split.choose_task_joints


BUILTIN_ROBOTS = {
    # Splits measured by `choose_task_joints` (20000 samples, seed 0); test_spatial_urdf checks
    # that they are still the measured best. Panda {3, 4, 6}: median 1/cond(J_a) 0.188;
    # iiwa14 {1, 2, 4}: 0.171 (runner-up {3, 4, 6}: 0.166). Both as spatial.md reports.
    "panda": BuiltinRobot("panda.urdf", "panda_link0", "panda_hand_tcp", (2, 3, 5)),
    "iiwa14": BuiltinRobot("iiwa14.urdf", "iiwa_link_0", "iiwa_link_ee", (0, 1, 3)),
}


def builtin_urdf(name: str) -> Path:
    """Path of a built-in description shipped as package data."""
    return Path(str(resources.files("nullimpact.description.robots").joinpath(BUILTIN_ROBOTS[name].file)))


def _task_joints(value: Any, chain: SpatialChain, source: str, path: str) -> tuple[int, ...]:
    """Joint names or indices counted from 1 → 0-based indices of the chain's moving joints."""
    if not isinstance(value, (list, tuple)):
        raise v.fail(source, path, value, f"a list of {TASK_DIM} joint names or indices from 1")
    out = []
    for item in value:
        if isinstance(item, str):
            if item not in chain.joint_names:
                raise v.fail(source, path, value, f"moving joints of the chain ({', '.join(chain.joint_names)})")
            out.append(chain.joint_names.index(item))
        else:
            out.append(v.integer(item, source, path, ge=1) - 1)
    return check_task_joints(out, chain.n, f"{source}: {path}" if source else path)


def chain_from_mapping(
    data: Mapping[str, Any], source: str = "robot", path: str = "robot", base_dir: Path | None = None
) -> SpatialChain:
    """Validate a `[robot]` table and build its chain (split measured if not given)."""
    v.check_keys(data, ROBOT_KEYS, source, path)
    if "urdf" not in data:
        raise ConfigError(f"{source}: {path}.urdf is missing (a URDF path or one of {', '.join(BUILTIN_ROBOTS)})")
    urdf = data["urdf"]
    if not isinstance(urdf, str) or not urdf or "\0" in urdf:
        raise v.fail(source, f"{path}.urdf", urdf, "a URDF path or a built-in robot name")
    builtin = BUILTIN_ROBOTS.get(urdf)
    if builtin is not None:
        file = builtin_urdf(urdf)
    else:
        file = Path(urdf)
        if base_dir is not None and not file.is_absolute():
            file = base_dir / file
    for key in ("base_link", "tool_link", "name"):
        if key in data and (not isinstance(data[key], str) or not data[key]):
            raise v.fail(source, f"{path}.{key}", data[key], "a non-empty string")
    locked = data.get("locked_joints", {})
    if not isinstance(locked, Mapping):
        raise v.fail(source, f"{path}.locked_joints", locked, "a table joint name = value")
    locked = {k: v.number(val, source, f"{path}.locked_joints.{k}") for k, val in locked.items()}
    tool_offset = v.vector(data.get("tool_offset", [0.0, 0.0, 0.0]), 3, source, f"{path}.tool_offset")
    chain = build_chain(
        file,
        tool_link=data.get("tool_link", builtin.tool_link if builtin else None),
        base_link=data.get("base_link", builtin.base_link if builtin else None),
        tool_offset=tool_offset,
        locked_joints=locked,
        gravity=v.vector(data.get("gravity", list(DEFAULT_GRAVITY)), 3, source, f"{path}.gravity"),
        name=data.get("name", urdf if builtin else None),
        source=f"{source}: {path}.urdf = {urdf!r}" if path else str(file),
    )
    if "task_joints" in data:
        split = _task_joints(data["task_joints"], chain, source, f"{path}.task_joints")
    elif builtin is not None and set(data) <= {"urdf", "name", "tool_offset", "gravity", "null_speed_share"} and not any(tool_offset):
        split = builtin.task_joints  # the kinematics it was measured on (gravity does not enter J)
    else:
        from nullimpact.symbolic.models.task_split import choose_task_joints  # build time only (CasADi)

        split = choose_task_joints(chain)
    share = v.number(data.get("null_speed_share", SpatialChain.null_speed_share), source, f"{path}.null_speed_share",
                     ge=0, le=1)
    return dataclasses.replace(chain, task_joints=split, null_speed_share=share)


def is_spatial_robot(robot: Any) -> bool:
    """A built-in spatial name or a path ending in .urdf (what `--robot` accepts besides TOML)."""
    if isinstance(robot, SpatialChain):
        return True
    return isinstance(robot, (str, Path)) and (str(robot) in BUILTIN_ROBOTS or str(robot).lower().endswith(".urdf"))


def resolve_chain(robot: SpatialChain | str | Path | Mapping[str, Any]) -> SpatialChain:
    """A built-in name, a URDF path, a `[robot]` table or a chain."""
    if isinstance(robot, SpatialChain):
        return robot
    if isinstance(robot, Mapping):
        return chain_from_mapping(robot)
    if isinstance(robot, str) and robot in BUILTIN_ROBOTS:
        return chain_from_mapping({"urdf": robot})
    if isinstance(robot, (str, Path)):  # messages name the file itself
        return chain_from_mapping({"urdf": str(robot)}, source="", path="")
    raise ConfigError(f"robot = {robot!r}: expected a built-in name ({', '.join(BUILTIN_ROBOTS)}), a URDF path or a table")

"""A serial chain read from a URDF file: the CasADi-free description of a spatial arm.

The URDF is parsed by `yourdfpy`; this module only walks the parsed tree (spatial.md, "Robot"):

- the moving joints are the revolute/continuous joints on the path from `base_link` to
  `tool_link`; fixed joints are merged into their parent body;
- every other joint (off the path, or named in `locked_joints`) is rigid at its locked value
  (default 0 clipped into its limits), and the links beyond it stay as mass of the body they
  hang from, as Pinocchio's `buildReducedModel` does;
- links that do not move (above the first moving joint, or not below `base_link`) are dropped.

A branch is fine (a gripper's fingers are locked and carried). What is refused is a structure
that is not a tree below `base_link` (a link with two parent joints, a cycle, a tool link that is
not below the base), a prismatic/planar/floating joint on the path that is not locked, a moving
body without mass, and an inertia that is not positive definite or breaks the triangle
inequality. Each refusal is one `ConfigError` line naming the joint or link.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np

from nullimpact.errors import ConfigError
from nullimpact.vocab import RobotKind

MOVING_TYPES = ("revolute", "continuous")
LOCKABLE_TYPES = ("revolute", "continuous", "prismatic", "fixed")
TASK_DIM = 3
"""The spatial task is the 3-D position of the tool point."""

_INERTIA_RTOL = 1e-12  # relative slack for the triangle inequality (rounding of printed values)


@dataclass(frozen=True)
class BodyInertia:
    """Mass, centre of mass and rotational inertia about the COM, in the body frame."""

    mass: float
    com: tuple[float, ...]  # x, y, z
    inertia: tuple[tuple[float, ...], ...]  # 3x3, symmetric


@dataclass(frozen=True)
class ChainJoint:
    """One moving joint and the rigid body it moves.

    `origin` is the 4x4 transform from the previous body's frame (the base frame for the
    first joint) to this joint's frame at q = 0; the joint rotates its body about `axis`
    (unit, joint frame). The body frame is the joint frame (URDF convention).
    """

    name: str
    origin: tuple[tuple[float, ...], ...]
    axis: tuple[float, ...]  # x, y, z
    lower: float
    upper: float
    effort: float
    velocity: float
    body: BodyInertia
    continuous: bool = False


@dataclass(frozen=True)
class SpatialChain:
    """A spatial serial arm: everything the symbolic model and the oracle tests need."""

    name: str
    base_link: str
    tool_link: str
    joints: tuple[ChainJoint, ...]
    tool_point: tuple[float, ...]  # x, y, z in the last body's frame
    gravity: tuple[float, ...]  # x, y, z
    locked: tuple[tuple[str, float], ...] = ()
    task_joints: tuple[int, ...] | None = None  # 0-based; None: chosen by measurement
    null_speed_share: float = 1.0  # the stable flow asks each joint for < this share of its velocity limit; 0: no cap
    urdf: str = field(default="", compare=False)  # the file it came from (messages, oracles); not part of identity

    @property
    def n(self) -> int:
        return len(self.joints)

    @property
    def kind(self) -> RobotKind:
        return RobotKind.SPATIAL

    @property
    def velocity_limits(self) -> np.ndarray:
        """The URDF joint speed limits (rad/s)."""
        return np.array([j.velocity for j in self.joints], float)

    def reference_inertia(self) -> float | None:
        """None: a chain's I_ref is M₁₁ at q = 0, which only its dynamics model can evaluate."""
        return None

    @property
    def task_dim(self) -> int:
        return TASK_DIM

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    @property
    def lower(self) -> np.ndarray:
        return np.array([j.lower for j in self.joints])

    @property
    def upper(self) -> np.ndarray:
        return np.array([j.upper for j in self.joints])

    def to_dict(self) -> dict[str, Any]:
        """Plain data (strict JSON: a continuous joint's infinite limits become "inf" strings)."""
        data = asdict(self)
        data.pop("urdf")
        for joint in data["joints"]:
            for key in ("lower", "upper", "effort", "velocity"):
                if not np.isfinite(joint[key]):
                    joint[key] = str(joint[key])
        return data

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> SpatialChain:
        """Inverse of `to_dict` (e.g. from a manifest): the runtime rebuilds a chain without the URDF."""

        def num(x):
            return float(x)  # "inf"/"-inf" strings included

        def body(b):
            return BodyInertia(float(b["mass"]), tuple(map(float, b["com"])), tuple(tuple(map(float, r)) for r in b["inertia"]))

        joints = tuple(
            ChainJoint(
                name=j["name"],
                origin=tuple(tuple(map(float, r)) for r in j["origin"]),
                axis=tuple(map(float, j["axis"])),
                lower=num(j["lower"]),
                upper=num(j["upper"]),
                effort=num(j["effort"]),
                velocity=num(j["velocity"]),
                body=body(j["body"]),
                continuous=bool(j["continuous"]),
            )
            for j in data["joints"]
        )
        split = data.get("task_joints")
        return cls(
            name=data["name"],
            base_link=data["base_link"],
            tool_link=data["tool_link"],
            joints=joints,
            tool_point=tuple(map(float, data["tool_point"])),
            gravity=tuple(map(float, data["gravity"])),
            locked=tuple((str(k), float(v)) for k, v in data.get("locked", ())),
            task_joints=None if split is None else tuple(int(i) for i in split),
            null_speed_share=float(data.get("null_speed_share", cls.null_speed_share)),
        )

    def digest(self) -> str:
        """A stable hash of the numeric description (the file path is not part of it)."""
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()


# ---------------------------------------------------------------- small rigid-body helpers


def axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation matrix about a unit axis (Rodrigues)."""
    x, y, z = axis
    K = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def joint_motion(joint_type: str, axis: np.ndarray, value: float) -> np.ndarray:
    """The 4x4 motion of a joint at `value` (identity for fixed)."""
    T = np.eye(4)
    if joint_type in MOVING_TYPES:
        T[:3, :3] = axis_rotation(axis, value)
    elif joint_type == "prismatic":
        T[:3, 3] = axis * value
    return T


def merge_inertias(parts: Sequence[tuple[float, np.ndarray, np.ndarray]]) -> BodyInertia | None:
    """Composite of (mass, com, inertia about com), all in one frame; None if there is no mass."""
    mass = sum(m for m, _, _ in parts)
    if mass <= 0:
        return None
    com = cast(np.ndarray, sum(m * c for m, c, _ in parts) / mass)
    inertia = np.zeros((3, 3))
    for m, c, I in parts:
        d = c - com
        inertia += I + m * (d @ d * np.eye(3) - np.outer(d, d))
    inertia = 0.5 * (inertia + inertia.T)
    return BodyInertia(float(mass), tuple(map(float, com)), tuple(tuple(map(float, r)) for r in inertia))


def _check_inertial(link: str, mass: float, inertia: np.ndarray, source: str) -> None:
    if not np.isfinite(mass) or mass <= 0:
        raise ConfigError(f"{source}: link {link!r}: <mass> = {mass}, expected > 0")
    if not np.all(np.isfinite(inertia)):
        raise ConfigError(f"{source}: link {link!r}: <inertia> has a non-finite entry")
    eig = np.linalg.eigvalsh(0.5 * (inertia + inertia.T))
    if eig[0] <= 0:
        raise ConfigError(
            f"{source}: link {link!r}: <inertia> is not positive definite "
            f"(principal moments {', '.join(f'{e:.4g}' for e in eig)})"
        )
    if eig[0] + eig[1] < eig[2] * (1 - _INERTIA_RTOL):
        raise ConfigError(
            f"{source}: link {link!r}: <inertia> violates the triangle inequality "
            f"(principal moments {eig[0]:.4g} + {eig[1]:.4g} < {eig[2]:.4g}): no rigid body has it"
        )


# ---------------------------------------------------------------- parsing


def _load_urdf(path: Path, source: str):
    """Parse with yourdfpy; any parse failure is one ConfigError line.

    yourdfpy falls back to lxml's recovering parser on malformed XML (silently dropping what
    it cannot read), so well-formedness is checked first with lxml's strict parser.
    """
    import yourdfpy
    from lxml import etree

    if not path.is_file():
        raise ConfigError(f"{source}: no such file")
    try:
        etree.parse(str(path))
        urdf = yourdfpy.URDF.load(
            str(path),
            build_scene_graph=False,
            build_collision_scene_graph=False,
            load_meshes=False,
            load_collision_meshes=False,
        )
    except Exception as exc:  # lxml syntax errors, yourdfpy validation errors
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigError(f"{source}: {path.name} is not a readable URDF: {first}") from None
    return urdf.robot


@dataclass
class _Tree:
    links: dict[str, Any]
    joints: dict[str, Any]
    parent_joint: dict[str, Any] = field(default_factory=dict)
    child_joints: dict[str, list] = field(default_factory=dict)


def _tree(robot, source: str) -> _Tree:
    tree = _Tree(links={l.name: l for l in robot.links}, joints={j.name: j for j in robot.joints})
    for joint in robot.joints:
        for role in ("parent", "child"):
            if getattr(joint, role) not in tree.links:
                raise ConfigError(
                    f"{source}: joint {joint.name!r}: {role} link {getattr(joint, role)!r} is not defined"
                )
        if joint.child in tree.parent_joint:
            other = tree.parent_joint[joint.child].name
            raise ConfigError(
                f"{source}: link {joint.child!r} has two parent joints ({other!r}, {joint.name!r}): "
                "a closed loop, not a tree"
            )
        tree.parent_joint[joint.child] = joint
        tree.child_joints.setdefault(joint.parent, []).append(joint)
    return tree


def _path(tree: _Tree, base: str, tool: str, source: str) -> list:
    """Joints from base to tool, in order; refuses a tool that is not below the base."""
    path, link, seen = [], tool, {tool}
    while link != base:
        joint = tree.parent_joint.get(link)
        if joint is None:
            raise ConfigError(
                f"{source}: tool link {tool!r} is not below base link {base!r} "
                f"(walking up from the tool ends at root {link!r})"
            )
        path.append(joint)
        link = joint.parent
        if link in seen:
            raise ConfigError(f"{source}: joints form a cycle through link {link!r}: not a tree")
        seen.add(link)
    return path[::-1]


def _limits(joint, source: str) -> tuple[float, float, float, float]:
    lim = joint.limit
    if joint.type == "continuous":
        lower, upper = -np.inf, np.inf
    else:
        if lim is None or lim.lower is None or lim.upper is None:
            raise ConfigError(f"{source}: joint {joint.name!r} ({joint.type}) has no <limit lower upper>")
        lower, upper = float(lim.lower), float(lim.upper)
        if not lower < upper:
            raise ConfigError(f"{source}: joint {joint.name!r}: <limit> lower {lower} >= upper {upper}")
    effort = float(lim.effort) if lim is not None and lim.effort else np.inf
    velocity = float(lim.velocity) if lim is not None and lim.velocity else np.inf
    return lower, upper, effort, velocity


def _axis(joint, source: str) -> np.ndarray:
    axis = np.array([1.0, 0.0, 0.0] if joint.axis is None else joint.axis, dtype=float)
    norm = np.linalg.norm(axis)
    if not np.isfinite(norm) or norm < 1e-12:
        raise ConfigError(f"{source}: joint {joint.name!r}: <axis> {axis.tolist()} has zero length")
    return axis / norm


def _lock_value(joint, locked: Mapping[str, float], source: str) -> float:
    if joint.type == "fixed":
        return 0.0
    if joint.type not in LOCKABLE_TYPES:
        raise ConfigError(
            f"{source}: joint {joint.name!r} ({joint.type}) cannot be locked: "
            f"only {', '.join(LOCKABLE_TYPES)} joints are supported"
        )
    lower, upper, _, _ = _limits(joint, source)
    if joint.name in locked:
        value = locked[joint.name]
        if not lower <= value <= upper:
            raise ConfigError(
                f"{source}: locked_joints.{joint.name} = {value}: outside its limits [{lower}, {upper}]"
            )
        return value
    return float(np.clip(0.0, lower, upper))


def build_chain(
    urdf: str | Path,
    tool_link: str | None = None,
    base_link: str | None = None,
    tool_offset: Sequence[float] = (0.0, 0.0, 0.0),
    locked_joints: Mapping[str, float] | None = None,
    gravity: Sequence[float] = (0.0, 0.0, -9.81),
    task_joints: Sequence[int] | None = None,
    name: str | None = None,
    source: str | None = None,
) -> SpatialChain:
    """Read `urdf` and reduce it to the serial chain from `base_link` to `tool_link`.

    `base_link` defaults to the URDF's root, `tool_link` to its only leaf (refused if there
    are several). `task_joints` are 0-based indices of the chain's moving joints.
    """
    path = Path(urdf)
    source = source or str(path)
    robot = _load_urdf(path, source)
    tree = _tree(robot, source)
    locked = dict(locked_joints or {})
    for joint_name in locked:
        if joint_name not in tree.joints:
            raise ConfigError(f"{source}: locked_joints.{joint_name}: the URDF has no joint of that name")

    roots = [l for l in tree.links if l not in tree.parent_joint]
    if base_link is None:
        if len(roots) != 1:
            raise ConfigError(f"{source}: base_link is required: the URDF has roots {roots}")
        base_link = roots[0]
    if base_link not in tree.links:
        raise ConfigError(f"{source}: unknown base link {base_link!r} (links: {', '.join(tree.links)})")
    if tool_link is None:
        leaves = [l for l in tree.links if l not in tree.child_joints]
        if len(leaves) != 1:
            raise ConfigError(f"{source}: tool_link is required: the URDF has several leaves {leaves}")
        tool_link = leaves[0]
    if tool_link not in tree.links:
        raise ConfigError(f"{source}: unknown tool link {tool_link!r} (links: {', '.join(tree.links)})")

    path_joints = _path(tree, base_link, tool_link, source)
    moving = []
    for joint in path_joints:
        if joint.name in locked or joint.type == "fixed":
            continue
        if joint.type not in MOVING_TYPES:
            raise ConfigError(
                f"{source}: joint {joint.name!r} ({joint.type}) is on the chain from {base_link!r} to "
                f"{tool_link!r}: only revolute, continuous and fixed joints can be (or lock it in locked_joints)"
            )
        moving.append(joint.name)
    if len(moving) <= TASK_DIM:
        raise ConfigError(
            f"{source}: the chain from {base_link!r} to {tool_link!r} has {len(moving)} moving joints: "
            f"at least {TASK_DIM + 1} are needed for a redundant {TASK_DIM}-D task"
        )
    moving_index = {name: i for i, name in enumerate(moving)}

    # Walk the tree below the base: every link gets (body index, transform body <- link).
    placement: dict[str, tuple[int, np.ndarray]] = {base_link: (-1, np.eye(4))}
    origins: dict[int, np.ndarray] = {}
    stack = [base_link]
    while stack:
        link = stack.pop()
        body, T = placement[link]
        for joint in tree.child_joints.get(link, []):
            if joint.child in placement:
                raise ConfigError(f"{source}: joints form a cycle through link {joint.child!r}: not a tree")
            origin = np.asarray(joint.origin if joint.origin is not None else np.eye(4), dtype=float)
            if joint.name in moving_index:
                k = moving_index[joint.name]
                origins[k] = T @ origin
                placement[joint.child] = (k, np.eye(4))
            else:
                motion = joint_motion(joint.type, _axis(joint, source), _lock_value(joint, locked, source))
                placement[joint.child] = (body, T @ origin @ motion)
            stack.append(joint.child)

    parts: dict[int, list] = {k: [] for k in range(len(moving))}
    for link_name, (body, T) in placement.items():
        inertial = tree.links[link_name].inertial
        if body < 0 or inertial is None:
            continue
        inertia = np.asarray(inertial.inertia, dtype=float)
        mass = float(inertial.mass)
        _check_inertial(link_name, mass, inertia, source)
        F = T @ np.asarray(inertial.origin if inertial.origin is not None else np.eye(4), dtype=float)
        R = F[:3, :3]
        parts[body].append((mass, F[:3, 3], R @ inertia @ R.T))

    joints = []
    for k, joint_name in enumerate(moving):
        joint = tree.joints[joint_name]
        merged = merge_inertias(parts[k])
        if merged is None:
            raise ConfigError(
                f"{source}: link {joint.child!r} (moved by joint {joint_name!r}) has no <inertial>, "
                "nor has anything rigidly attached to it: a moving body needs mass"
            )
        lower, upper, effort, velocity = _limits(joint, source)
        joints.append(
            ChainJoint(
                name=joint_name,
                origin=tuple(tuple(map(float, r)) for r in origins[k]),
                axis=tuple(map(float, _axis(joint, source))),
                lower=lower,
                upper=upper,
                effort=effort,
                velocity=velocity,
                body=merged,
                continuous=joint.type == "continuous",
            )
        )
    tool_body, T_tool = placement[tool_link]
    offset = np.asarray(tool_offset, dtype=float)
    tool_point = T_tool[:3, :3] @ offset + T_tool[:3, 3]
    assert tool_body == len(moving) - 1  # the tool hangs from the last moving joint by construction
    split = None
    if task_joints is not None:
        split = check_task_joints(task_joints, len(moving), source)
    return SpatialChain(
        name=name or robot.name or path.stem,
        base_link=base_link,
        tool_link=tool_link,
        joints=tuple(joints),
        tool_point=tuple(map(float, tool_point)),
        gravity=tuple(map(float, gravity)),
        locked=tuple(sorted((k, float(v)) for k, v in locked.items())),
        task_joints=split,
        urdf=str(path),
    )


def check_task_joints(task_joints: Sequence[int], n: int, source: str) -> tuple[int, ...]:
    """0-based, distinct, in range, exactly TASK_DIM of them."""
    split = tuple(int(i) for i in task_joints)
    if len(split) != TASK_DIM or len(set(split)) != TASK_DIM or not all(0 <= i < n for i in split):
        raise ConfigError(
            f"{source}: task_joints = {[i + 1 for i in split]}: expected {TASK_DIM} distinct joints "
            f"between 1 and {n}"
        )
    return split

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

What is read and what is ignored follows the URDF format (and Pinocchio's urdfdom reader): only the
robot's direct `<link>` and `<joint>` children count, so `<transmission>`, `<ros2_control>`,
`<gazebo>`, `<material>` and any other extension block are ignored, as are visual and collision
geometry (mesh files are never needed); the `<axis>` of a fixed (or floating) joint is ignored,
as URDF does. Massless links (frame links, `<inertial>` absent or mass 0) and point masses are
fine: mass and inertia are checked on the merged rigid body a moving joint moves, after every
fixed or locked joint below it has been merged, not per link.

Numbers are checked where they are read: NaN or ±inf in an `<origin>`, `<axis>`, `<mass>` or
`<inertia>` anywhere, and non-finite, inverted or non-positive `<limit>` values where they are used
(the moving joints' bounds, speeds and efforts; the locked joints' bounds). The file itself must
be a regular file of at most `MAX_URDF_BYTES`, checked before a byte is read.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
import stat
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np

from nullimpact.description.planar import MAX_LINKS
from nullimpact.errors import ConfigError
from nullimpact.vocab import RobotKind

MOVING_TYPES = ("revolute", "continuous")
LOCKABLE_TYPES = ("revolute", "continuous", "prismatic", "fixed")
TASK_DIM = 3
"""The spatial task is the 3-D position of the tool point."""

JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed", "floating", "planar")
"""Every joint type the URDF format defines."""

MAX_URDF_BYTES = 20 * 2**20
"""Largest URDF file read (20 MiB). Meshes live in their own files, so a description is text: the
largest in example-robot-data (TIAGo dual, 206 KiB) is 100 times smaller. Parsing cost and memory
grow linearly (lxml builds about ten times the text size), so the bound keeps a wrong path (a log,
a mesh, a disk image) from taking seconds and gigabytes before it is refused."""

MIN_VELOCITY = 1e-6
"""rad/s: the smallest joint speed limit accepted (0.2 degrees per hour, far below any actuator).
The stable flow divides by the limit, so a denormal-tiny value (1e-300) overflows to inf."""
MIN_EFFORT = 1e-6
"""N m: the smallest effort limit accepted, for the same reason (a ratio to the torque)."""
MAX_AXIS_LENGTH = 1e6
"""An `<axis>` is a direction (URDF writes unit vectors). One longer than this is a typo or a
unit mix-up, which normalising would hide; its square would overflow from about 1e154 on."""
MAX_OFFSET = 1e3
"""m: the largest translation of a chain frame or of the tool point. Arms are metres across; the
bound keeps products of offsets and masses (M grows as m·r²) far from overflow."""
MAX_MASS = 1e6
"""kg: the largest body mass (and, in kg m², the largest principal moment) accepted."""
MAX_GRAVITY = 1e3
"""m/s²: the largest gravity magnitude accepted (100 g)."""

_INERTIA_RTOL = 1e-3
"""Relative slack of the positive-semi-definiteness and triangle-inequality checks, a share of
the largest principal moment. A flat plate sits exactly on the triangle bound and a slender rod
on the zero-moment bound, so a correct body printed to 4 significant digits (rounding ≤ 5e-4 of
each moment) can miss them by up to 1e-3; real errors are larger (in example-robot-data the
smallest violation is 1.8e-3, the others 9e-2 and more)."""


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
    if not mass > 0:
        return None
    com = cast(np.ndarray, sum(m * c for m, c, _ in parts) / mass)
    inertia = np.zeros((3, 3))
    for m, c, I in parts:
        d = c - com
        inertia += I + m * (d @ d * np.eye(3) - np.outer(d, d))
    inertia = 0.5 * (inertia + inertia.T)
    return BodyInertia(float(mass), tuple(map(float, com)), tuple(tuple(map(float, r)) for r in inertia))


def check_body(body: BodyInertia, what: str, source: str) -> None:
    """A rigid body the dynamics can move: finite positive mass, a finite symmetric inertia that is
    positive semi-definite and obeys the triangle inequality (both within `_INERTIA_RTOL`)."""
    mass = body.mass
    if not (isinstance(mass, float) and math.isfinite(mass)) or not 0 < mass <= MAX_MASS:
        raise ConfigError(f"{source}: {what}: mass = {mass!r} kg: expected a finite mass in (0, {MAX_MASS:g}]")
    com = np.asarray(body.com, dtype=float)
    inertia = np.asarray(body.inertia, dtype=float)
    if com.shape != (3,) or not np.all(np.abs(com) <= MAX_OFFSET):
        raise ConfigError(f"{source}: {what}: centre of mass {com.tolist()}: expected 3 finite coordinates within {MAX_OFFSET:g} m")
    if inertia.shape != (3, 3) or not np.all(np.isfinite(inertia)) or not np.all(np.abs(inertia) <= MAX_MASS):
        raise ConfigError(f"{source}: {what}: inertia {inertia.tolist()}: expected a finite 3x3 matrix within {MAX_MASS:g} kg m^2")
    if not np.allclose(inertia, inertia.T, rtol=0, atol=_INERTIA_RTOL * max(float(np.max(np.abs(inertia))), 1e-300)):
        raise ConfigError(f"{source}: {what}: inertia {inertia.tolist()} is not symmetric")
    eig = np.linalg.eigvalsh(0.5 * (inertia + inertia.T))
    slack = _INERTIA_RTOL * max(float(eig[2]), 0.0)
    moments = ", ".join(f"{e:.4g}" for e in eig)
    if eig[0] < -slack:
        raise ConfigError(f"{source}: {what}: <inertia> is not positive semi-definite (principal moments {moments})")
    if eig[0] + eig[1] < eig[2] - slack:
        raise ConfigError(
            f"{source}: {what}: <inertia> violates the triangle inequality "
            f"(principal moments {eig[0]:.4g} + {eig[1]:.4g} < {eig[2]:.4g}): no rigid body has it"
        )


# ---------------------------------------------------------------- parsing


_FILE_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a device"),
               (stat.S_ISBLK, "a device"), (stat.S_ISSOCK, "a socket"))


def _not_a_file(mode: int) -> str:
    return next((kind for test, kind in _FILE_KINDS if test(mode)), "not a regular file")


def _check_file(info: os.stat_result, path: Path, source: str) -> None:
    if not stat.S_ISREG(info.st_mode):
        raise ConfigError(f"{source}: {path.name} is {_not_a_file(info.st_mode)}, not a file: a URDF must be a regular file")
    if info.st_size > MAX_URDF_BYTES:
        raise ConfigError(
            f"{source}: {path.name} has {info.st_size} bytes: a URDF has at most {MAX_URDF_BYTES} "
            "(meshes are separate files); is this the right file?"
        )


def read_urdf_bytes(path: Path, source: str) -> bytes:
    """The bytes of a URDF file, refusing (one line) anything but a regular file of at most
    `MAX_URDF_BYTES`. Kind and size are checked with `stat` before the file is opened (opening a
    device can have effects, reading a FIFO or /dev/zero never ends), and again on the descriptor
    (opened non-blocking), so a file swapped in between is refused too."""
    try:
        _check_file(path.stat(), path, source)
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise ConfigError(f"{source}: no such file") from None
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{source}: cannot read {path.name}: {getattr(exc, 'strerror', None) or exc}") from None
    try:
        _check_file(os.fstat(fd), path, source)
        with os.fdopen(os.dup(fd), "rb") as fh:
            data = fh.read(MAX_URDF_BYTES + 1)
    except OSError as exc:
        raise ConfigError(f"{source}: cannot read {path.name}: {exc.strerror}") from None
    finally:
        os.close(fd)
    if len(data) > MAX_URDF_BYTES:
        raise ConfigError(f"{source}: {path.name} has more than {MAX_URDF_BYTES} bytes: a URDF has at most that")
    return data


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def _floats(el: Any, attr: str, count: int, default: str | None, what: str, source: str, finite: bool = True) -> list[float] | None:
    """`count` numbers of attribute `attr` of `el` (None if absent and no default); one line if not."""
    raw = el.get(attr, default)
    if raw is None:
        return None
    try:
        values = [float(x) for x in raw.split()]
    except ValueError:
        values = []
    expected = f"{count} finite number{'s' if count > 1 else ''}" if finite else f"{count} number{'s' if count > 1 else ''}"
    if len(values) != count or (finite and not all(math.isfinite(x) for x in values)):
        raise ConfigError(f"{source}: {what}: <{el.tag} {attr}> = {raw!r}: expected {expected}")
    return values


def _check_origin(parent: Any, what: str, source: str) -> None:
    origin = parent.find("origin")
    if origin is not None:
        _floats(origin, "xyz", 3, "0 0 0", what, source)
        _floats(origin, "rpy", 3, "0 0 0", what, source)


def _check_xml(root: Any, source: str) -> None:
    """What the reader takes from the XML, checked on the XML itself, so a message can quote the
    attribute as written: names (present, unique: urdfdom refuses duplicates), joint types, parent
    and child, and every number: finite in `<origin>`, `<axis>` (not of fixed/floating joints,
    which URDF ignores), `<mass>` and `<inertia>` (all six moments, as urdfdom requires); parseable
    in `<limit>`, `<mimic>`, `<dynamics>` (their ranges are checked where they are used)."""
    if root.tag != "robot":
        raise ConfigError(f"{source}: the root element is <{root.tag}>, expected <robot>: not a URDF")
    if not root.get("name"):
        raise ConfigError(f"{source}: <robot> has no name attribute (URDF requires one)")
    seen: dict[str, set[str]] = {"link": set(), "joint": set()}
    for el in root:
        if el.tag not in seen:
            continue
        name = el.get("name")
        if not name:
            raise ConfigError(f"{source}: a <{el.tag}> has no name attribute")
        if name in seen[el.tag]:
            raise ConfigError(f"{source}: {el.tag} {name!r} is defined twice: names must be unique")
        seen[el.tag].add(name)
        what = f"{el.tag} {name!r}"
        if el.tag == "link":
            inertial = el.find("inertial")
            if inertial is None:
                continue
            _check_origin(inertial, what, source)
            mass, inertia = inertial.find("mass"), inertial.find("inertia")
            if mass is None or inertia is None:
                raise ConfigError(f"{source}: {what}: <inertial> needs both <mass> and <inertia> (URDF requires them)")
            _floats(mass, "value", 1, "0", what, source)
            for key in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"):
                if _floats(inertia, key, 1, None, what, source) is None:
                    raise ConfigError(f"{source}: {what}: <inertia> has no {key} (URDF requires all six)")
            continue
        kind = el.get("type")
        if kind not in JOINT_TYPES:
            raise ConfigError(f"{source}: {what}: type = {kind!r}: expected one of {', '.join(JOINT_TYPES)}")
        for role in ("parent", "child"):
            ref = el.find(role)
            if ref is None or not ref.get("link"):
                raise ConfigError(f"{source}: {what}: <{role} link=...> is missing")
        _check_origin(el, what, source)
        axis = el.find("axis")
        if axis is not None and kind not in ("fixed", "floating"):
            _floats(axis, "xyz", 3, "1 0 0", what, source)
        for tag, attrs in (("limit", ("lower", "upper", "effort", "velocity")), ("mimic", ("multiplier", "offset")),
                           ("dynamics", ("damping", "friction")), ("calibration", ("rising", "falling")),
                           ("safety_controller", ("soft_lower_limit", "soft_upper_limit", "k_position", "k_velocity"))):
            sub = el.find(tag)
            for attr in attrs if sub is not None else ():
                _floats(sub, attr, 1, None, what, source, finite=False)
        mimic = el.find("mimic")
        if mimic is not None and not mimic.get("joint"):
            raise ConfigError(f"{source}: {what}: <mimic> has no joint attribute")


def _load_urdf(path: Path, source: str):
    """Read, check and parse a URDF; any failure is one ConfigError line.

    The bytes are parsed strictly by lxml first (yourdfpy falls back to a recovering parser on
    malformed XML, silently dropping what it cannot read), without entity expansion or DTD
    loading (a URDF has neither; an entity can name /dev/zero or expand a billion times). Only
    the robot's direct links and joints, without visual and collision geometry, reach yourdfpy,
    so extension blocks and geometry are ignored whatever they hold.
    """
    from lxml import etree

    data = read_urdf_bytes(path, source)
    parser = etree.XMLParser(resolve_entities=False, load_dtd=False, no_network=True, remove_comments=True, remove_pis=True)
    try:
        root = etree.fromstring(data, parser)
    except (etree.XMLSyntaxError, ValueError) as exc:
        raise ConfigError(f"{source}: {path.name} is not a readable URDF: {_first_line(exc)}") from None
    docinfo = root.getroottree().docinfo
    if docinfo.internalDTD is not None and any(True for _ in docinfo.internalDTD.iterentities()):
        raise ConfigError(f"{source}: {path.name} declares XML entities (<!ENTITY>): a URDF has none (expand it with xacro first)")
    _check_xml(root, source)
    for el in list(root):
        if el.tag not in ("link", "joint"):
            root.remove(el)  # extension blocks (transmission, gazebo, ros2_control, ...), materials
        elif el.tag == "link":
            for geometry in el.findall("visual") + el.findall("collision"):
                el.remove(geometry)
    import yourdfpy

    try:
        urdf = yourdfpy.URDF.load(
            io.BytesIO(etree.tostring(root)),
            build_scene_graph=False,
            build_collision_scene_graph=False,
            load_meshes=False,
            load_collision_meshes=False,
        )
    except Exception as exc:  # yourdfpy's own checks; the XML above passed ours
        raise ConfigError(f"{source}: {path.name} is not a readable URDF: {_first_line(exc)}") from None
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


def _limits(joint, source: str, moving: bool = True) -> tuple[float, float, float, float]:
    """(lower, upper, effort, velocity) of a joint that moves (`moving`) or is locked.

    A moving joint needs lower < upper, both finite unless it is continuous (the unbounded kind),
    and an effort and velocity limit, where given, that are finite and at least `MIN_EFFORT` /
    `MIN_VELOCITY` (absent: unbounded, inf). A locked joint only needs lower <= upper (finite) to
    clip its lock value; its effort and speed do not matter.
    """
    lim = joint.limit
    what = f"joint {joint.name!r}"
    if joint.type == "continuous":
        lower, upper = -np.inf, np.inf
    else:
        if lim is None or lim.lower is None or lim.upper is None:
            raise ConfigError(f"{source}: {what} ({joint.type}) has no <limit lower upper>")
        lower, upper = float(lim.lower), float(lim.upper)
        for key, value in (("lower", lower), ("upper", upper)):
            if not math.isfinite(value):
                unbounded = ' (a revolute joint without bounds is type="continuous")' if joint.type == "revolute" else ""
                raise ConfigError(f"{source}: {what}: <limit {key}> = {value}: expected a finite number{unbounded}")
        if lower > upper or (moving and lower == upper):
            raise ConfigError(
                f"{source}: {what}: <limit> lower {lower} {'>' if lower > upper else '='} upper {upper}: "
                f"expected lower {'<' if moving else '<='} upper"
            )
    rates: list[float] = []
    for key, floor, unit in (("effort", MIN_EFFORT, "N m"), ("velocity", MIN_VELOCITY, "rad/s")):
        given = None if lim is None else getattr(lim, key)
        if given is None or not moving:
            rates.append(np.inf)
            continue
        value = float(given)
        if not (math.isfinite(value) and value >= floor):
            raise ConfigError(
                f"{source}: {what}: <limit {key}> = {value}: expected a finite {key} limit of at least {floor:g} {unit} "
                f"(leave the attribute out for no limit)"
            )
        rates.append(value)
    return lower, upper, rates[0], rates[1]


def _axis(joint, source: str) -> np.ndarray:
    """The unit axis of a joint that is not fixed (URDF's default x when absent)."""
    axis = np.array([1.0, 0.0, 0.0] if joint.axis is None else joint.axis, dtype=float)
    if axis.shape != (3,) or not np.all(np.isfinite(axis)):
        raise ConfigError(f"{source}: joint {joint.name!r}: <axis> {axis.tolist()}: expected 3 finite numbers")
    scale = float(np.max(np.abs(axis)))
    length = scale * float(np.linalg.norm(axis / scale)) if scale > 0 else 0.0  # no overflow for 1e300
    if length < 1e-12:
        raise ConfigError(f"{source}: joint {joint.name!r}: <axis> {axis.tolist()} has zero length")
    if length > MAX_AXIS_LENGTH:
        raise ConfigError(
            f"{source}: joint {joint.name!r}: <axis> {axis.tolist()} has length {length:.3g}: "
            f"expected a unit direction (at most {MAX_AXIS_LENGTH:g} long)"
        )
    return axis / np.linalg.norm(axis)


def _lock_value(joint, locked: Mapping[str, float], source: str) -> float:
    if joint.type == "fixed":
        return 0.0
    if joint.type not in LOCKABLE_TYPES:
        raise ConfigError(
            f"{source}: joint {joint.name!r} ({joint.type}) cannot be locked: "
            f"only {', '.join(LOCKABLE_TYPES)} joints are supported"
        )
    lower, upper, _, _ = _limits(joint, source, moving=False)
    if joint.name in locked:
        value = locked[joint.name]
        if not lower <= value <= upper:
            raise ConfigError(
                f"{source}: locked_joints.{joint.name} = {value}: outside its limits [{lower}, {upper}]"
            )
        return value
    return float(np.clip(0.0, lower, upper))


def _check_name(name: str, source: str) -> None:
    # printable and without "*/": the name is quoted in a comment of the generated C (as planar.py)
    if not 0 < len(name) <= 200 or not name.isprintable() or "*/" in name:
        raise ConfigError(
            f"{source}: robot name {name!r}: expected a non-empty printable name of at most 200 characters, without */ "
            "(set name in the [robot] table)"
        )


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
        raise ConfigError(f"{source}: unknown base link {base_link!r} (links: {', '.join(map(repr, tree.links))})")
    if tool_link is None:
        leaves = [l for l in tree.links if l not in tree.child_joints]
        if len(leaves) != 1:
            raise ConfigError(f"{source}: tool_link is required: the URDF has several leaves {leaves}")
        tool_link = leaves[0]
    if tool_link not in tree.links:
        raise ConfigError(f"{source}: unknown tool link {tool_link!r} (links: {', '.join(map(repr, tree.links))})")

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
        if joint.mimic is not None:
            raise ConfigError(
                f"{source}: joint {joint.name!r} mimics joint {joint.mimic.joint!r} (<mimic>) and is on the chain from "
                f"{base_link!r} to {tool_link!r}: coupled joints are not modelled (lock it in locked_joints)"
            )
        moving.append(joint.name)
    if len(moving) <= TASK_DIM:
        raise ConfigError(
            f"{source}: the chain from {base_link!r} to {tool_link!r} has {len(moving)} moving joints: "
            f"at least {TASK_DIM + 1} are needed for a redundant {TASK_DIM}-D task"
        )
    if len(moving) > MAX_LINKS:
        raise ConfigError(
            f"{source}: the chain from {base_link!r} to {tool_link!r} has {len(moving)} moving joints: at most "
            f"{MAX_LINKS} are supported (the generated C and its compile time grow faster than n); lock some in locked_joints"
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
                value = _lock_value(joint, locked, source)
                axis = _axis(joint, source) if joint.type != "fixed" else np.zeros(3)  # URDF ignores a fixed joint's axis
                placement[joint.child] = (body, T @ origin @ joint_motion(joint.type, axis, value))
            stack.append(joint.child)

    parts: dict[int, list] = {k: [] for k in range(len(moving))}
    members: dict[int, list[str]] = {k: [] for k in range(len(moving))}
    for link_name, (body, T) in placement.items():
        inertial = tree.links[link_name].inertial
        if body < 0 or inertial is None:
            continue
        inertia = np.asarray(inertial.inertia, dtype=float)
        mass = float(inertial.mass)
        F = T @ np.asarray(inertial.origin if inertial.origin is not None else np.eye(4), dtype=float)
        R = F[:3, :3]
        parts[body].append((mass, F[:3, 3], R @ inertia @ R.T))
        if mass != 0:
            members[body].append(link_name)

    joints = []
    for k, joint_name in enumerate(moving):
        joint = tree.joints[joint_name]
        others = [m for m in members[k] if m != joint.child]
        merged_note = f", with {', '.join(map(repr, others))} merged" if others else ""
        what = f"link {joint.child!r} (moved by joint {joint_name!r}{merged_note})"
        merged = merge_inertias(parts[k])
        if merged is None:
            total = sum(m for m, _, _ in parts[k])
            if total < 0 or math.isnan(total):
                raise ConfigError(f"{source}: {what}: mass = {total} kg: expected > 0")
            raise ConfigError(
                f"{source}: link {joint.child!r} (moved by joint {joint_name!r}) has no <inertial> mass, "
                "nor has anything rigidly attached to it: a moving body needs mass"
            )
        check_body(merged, what, source)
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
    chain_name = name or robot.name or path.stem
    _check_name(chain_name, source)
    chain = SpatialChain(
        name=chain_name,
        base_link=base_link,
        tool_link=tool_link,
        joints=tuple(joints),
        tool_point=tuple(map(float, tool_point)),
        gravity=tuple(map(float, gravity)),
        locked=tuple(sorted((k, float(v)) for k, v in locked.items())),
        task_joints=split,
        urdf=str(path),
    )
    check_chain(chain, source)
    return chain


def check_chain(chain: SpatialChain, source: str) -> None:
    """A chain the model can be built from, whatever produced it (the reader, a store, a manifest).

    Checked: the size (TASK_DIM < n <= MAX_LINKS), distinct joint names, each joint's origin (a
    finite rigid transform within `MAX_OFFSET`), unit axis, limits and body (`check_body`), the
    tool point, gravity, locked values, the task split and the null speed share.
    """
    if not isinstance(chain.name, str):
        raise ConfigError(f"{source}: robot name {chain.name!r}: expected a string")
    _check_name(chain.name, source)
    if not TASK_DIM < chain.n <= MAX_LINKS:
        raise ConfigError(f"{source}: {chain.n} moving joints: expected {TASK_DIM + 1} to {MAX_LINKS}")
    if len(set(chain.joint_names)) != chain.n or not all(isinstance(j, str) and j for j in chain.joint_names):
        raise ConfigError(f"{source}: joint names {list(chain.joint_names)}: expected distinct non-empty names")
    for joint in chain.joints:
        what = f"joint {joint.name!r}"
        T = np.asarray(joint.origin, dtype=float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ConfigError(f"{source}: {what}: origin {T.tolist()}: expected a finite 4x4 transform")
        R = T[:3, :3]
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0 or not np.allclose(T[3], (0, 0, 0, 1)):
            raise ConfigError(f"{source}: {what}: origin {T.tolist()}: expected a rigid transform")
        if not np.all(np.abs(T[:3, 3]) <= MAX_OFFSET):
            raise ConfigError(f"{source}: {what}: origin translation {T[:3, 3].tolist()} m: expected at most {MAX_OFFSET:g} m")
        axis = np.asarray(joint.axis, dtype=float)
        if axis.shape != (3,) or not np.all(np.isfinite(axis)) or abs(float(np.linalg.norm(axis)) - 1) > 1e-9:
            raise ConfigError(f"{source}: {what}: axis {axis.tolist()}: expected a unit vector")
        bounds = (joint.lower, joint.upper)
        if joint.continuous:
            if bounds != (-np.inf, np.inf):
                raise ConfigError(f"{source}: {what}: a continuous joint's limits are (-inf, inf), not {bounds}")
        elif not (math.isfinite(joint.lower) and math.isfinite(joint.upper) and joint.lower < joint.upper):
            raise ConfigError(f"{source}: {what}: limits {bounds}: expected finite lower < upper")
        for key, value, floor in (("effort", joint.effort, MIN_EFFORT), ("velocity", joint.velocity, MIN_VELOCITY)):
            if not value >= floor:  # inf: no limit
                raise ConfigError(f"{source}: {what}: {key} limit {value}: expected at least {floor:g}")
        check_body(joint.body, what, source)
    for key, vector, bound in (("tool point", chain.tool_point, MAX_OFFSET), ("gravity", chain.gravity, MAX_GRAVITY)):
        values = np.asarray(vector, dtype=float)
        if values.shape != (3,) or not np.all(np.abs(values) <= bound):
            raise ConfigError(f"{source}: {key} {values.tolist()}: expected 3 finite numbers within {bound:g}")
    for key, value in chain.locked:
        if not math.isfinite(value):
            raise ConfigError(f"{source}: locked_joints.{key} = {value}: expected a finite number")
    if chain.task_joints is not None:
        check_task_joints(chain.task_joints, chain.n, source)
    if not 0 <= chain.null_speed_share <= 1:
        raise ConfigError(f"{source}: null_speed_share = {chain.null_speed_share}: expected 0 to 1")


def check_task_joints(task_joints: Sequence[int], n: int, source: str) -> tuple[int, ...]:
    """0-based, distinct, in range, exactly TASK_DIM of them."""
    split = tuple(int(i) for i in task_joints)
    if len(split) != TASK_DIM or len(set(split)) != TASK_DIM or not all(0 <= i < n for i in split):
        raise ConfigError(
            f"{source}: task_joints = {[i + 1 for i in split]}: expected {TASK_DIM} distinct joints "
            f"between 1 and {n}"
        )
    return split

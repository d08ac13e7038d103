"""The project's vocabularies: every closed set of names a scenario, a run or a report uses.

Each is a `StrEnum`, so a member is its string (`Strategy.NONE == "none"`, and it prints and
serialises as "none"): files keep their format, and code names the member instead of
repeating a literal. The tuples beside them hold the plain strings, in the order the generated code
relies on, for validation messages and argument parsers.
"""

from __future__ import annotations

from enum import StrEnum


class Strategy(StrEnum):
    """How the null space is used (the paper's section 5 comparison)."""

    NONE = "none"  # no null-space motion: the baseline
    NORMAL = "normal"  # the index minimised along the true wall normal: the oracle
    VELOCITY = "velocity"  # along the velocity direction (eq. 17)
    VELOCITY_FORCE = "velocity+force"  # along the velocity, switched to the sensed force (eq. 18)


class NullFlow(StrEnum):
    """The null-space flow, in the order of the generated code's `null_flow` index."""

    PAPER = "paper"  # eq. 17's ν_d = κ Zᵀ∇m
    STABLE = "stable"  # steepest ascent in the kinetic-energy metric, its rate along itself bounded
    STABLE_EXACT = "stable-exact"  # the same ascent, its rate bounded in every null direction (the first formulation)


class PlantKind(StrEnum):
    """What integrates the arm between control samples."""

    EMBEDDED = "embedded"  # the generated RK4 chunk loop
    MUJOCO = "mujoco"  # MuJoCo, an independent engine (optional extra)


class WallModel(StrEnum):
    """The wall's contact law (and, on the MuJoCo plant, who computes it)."""

    PENALTY = "penalty"  # the paper's linear spring(-damper), K δ + D δ̇
    MUJOCO = "mujoco"  # MuJoCo's own soft contact (MuJoCo plant only)
    HUNT_CROSSLEY = "hunt-crossley"  # k δⁿ + λ δⁿ δ̇ (symbolic/contact.py)
    BODY = "body"  # a body region of ISO/TS 15066: its spring k in series with its free mass m_H, which recoils


class SensorPreset(StrEnum):
    """Force sensors with datasheet figures (nullimpact.description.sensors)."""

    IDEAL = "ideal"  # the true contact force, at once: the paper's setting
    WRIST_FT = "wrist-ft"  # a 6-axis F/T sensor at the wrist (ATI Mini45 class)
    JOINT_TORQUE_ESTIMATE = "joint-torque-estimate"  # the external force estimated from joint torques (Panda-like)


class Drives(StrEnum):
    """What the joints' drives do with the URDF's effort and velocity limits (spatial arms)."""

    IDEAL = "ideal"  # nothing: any torque, any speed (the paper's setting)
    DATASHEET = "datasheet"  # torques saturate at the effort, the null motion respects the velocity limits, a drive faults past them


class SafetyMode(StrEnum):
    """What `[safety]` does with the body region's permissible speed (docs/safety.md)."""

    OFF = "off"  # the nominal path timing
    LIMIT = "limit"  # the path speed is scaled online so that the predicted transient peak stays under the limit


class Status(StrEnum):
    """A run's verdict."""

    OK = "ok"
    DIVERGED = "diverged"
    SINGULAR = "singular"
    JOINT_LIMIT = "joint_limit"
    VELOCITY_LIMIT = "velocity_limit"  # a drive fault: a joint faster than its limit by more than limits.velocity_tolerance


class RobotKind(StrEnum):
    """The two kinds of robot description."""

    PLANAR = "planar"  # links in a vertical plane, task space x-y
    SPATIAL = "spatial"  # a chain from a URDF, task space the tool point's x-y-z


STRATEGIES: tuple[str, ...] = tuple(x.value for x in Strategy)
NULL_FLOWS: tuple[str, ...] = tuple(x.value for x in NullFlow)
"""The flow order, defined here once: index i of the generated code's `null_flow` is NULL_FLOWS[i]."""


def flow_kernel(flow: str) -> str:
    """The generated function of a flow's null terms: `null_paper`, `null_stable`, `null_stable_exact`."""
    return "null_" + flow.replace("-", "_")


def flow_analysis(flow: str) -> str:
    """The analysis function of a basis-free flow's terms (V, V̇, ρ̄, s): `null_terms_stable`, …"""
    return "null_terms_" + flow.replace("-", "_")
PLANTS: tuple[str, ...] = tuple(x.value for x in PlantKind)
WALL_MODELS: tuple[str, ...] = tuple(x.value for x in WallModel)
SENSOR_PRESETS: tuple[str, ...] = tuple(x.value for x in SensorPreset)
DRIVES: tuple[str, ...] = tuple(x.value for x in Drives)
SAFETY_MODES: tuple[str, ...] = tuple(x.value for x in SafetyMode)
STATUSES: tuple[str, ...] = tuple(x.value for x in Status)

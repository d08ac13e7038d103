"""Layouts of the flat vectors that cross the C boundary (CasADi-free).

The generated functions take the scenario (trajectory, gains, wall, switch) as one
runtime parameter vector `theta`, so sweeping a wall or a gain never recompiles.
The same layouts are written to the manifest, which is how the runtime learns them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # CasADi-free at run time: the runtime reads layouts from manifests
    import casadi as ca


@dataclass(frozen=True)
class Layout:
    """An ordered list of named blocks packed into one column vector."""

    fields: tuple[tuple[str, int], ...]

    @property
    def size(self) -> int:
        return sum(size for _, size in self.fields)

    def offsets(self) -> dict[str, tuple[int, int]]:
        """name -> (start, stop) into the flat vector."""
        out, start = {}, 0
        for name, size in self.fields:
            out[name] = (start, start + size)
            start += size
        return out

    def split(self, vec: ca.SX) -> dict[str, ca.SX]:
        """Slice a symbolic vector into its named blocks."""
        return {name: vec[a:b] for name, (a, b) in self.offsets().items()}

    def to_manifest(self) -> list[list]:
        return [[name, size] for name, size in self.fields]

    @classmethod
    def from_manifest(cls, entries: list[list[Any]]) -> Layout:
        return cls(tuple((str(name), int(size)) for name, size in entries))


def theta_layout(m: int = 2) -> Layout:
    """Runtime scenario parameters for an m-dimensional task (2: planar, 3: spatial).

    A spatial arm has two more fields, `torque_clip` (1: the plant gets τ clipped to the URDF
    efforts, as a drive does) and `speed_cap` (1: the null flows keep each joint under its URDF
    velocity limit); a planar arm has no drive limits.
    """
    spatial = (("torque_clip", 1), ("speed_cap", 1)) if m == 3 else ()
    return Layout(
        (
            ("start", m),  # p(0) of the straight-line path (m)
            ("direction", m),  # unit commanded direction v
            ("speed", 1),  # cruise speed (m/s)
            ("ramp_time", 1),  # duration of the quintic speed blend (s)
            ("kp", m),  # task stiffness diag
            ("kd", m),  # task damping diag
            ("kn", 1),  # null-velocity gain
            ("kappa", 1),  # gradient-projection rate (0 = strategy "none")
            ("wall_point", m),  # a point on the wall (line or plane)
            ("wall_normal", m),  # unit normal into the free side
            ("wall_stiffness", 1),  # K_s (N/m)
            ("wall_damping", 1),  # Kelvin-Voigt damping (N s/m), 0 in the paper
            ("threshold", 1),  # impact detection force (N)
            ("force_switch", 1),  # 1: index direction follows the measured force (eq. 18)
            ("dt", 1),  # control period (s)
            ("null_flow", 1),  # which null-space flow runs: index into kdjsd.NULL_FLOWS (0 = "paper", 1 = "stable")
            ("trust_force", 1),  # N: u follows F/|F| (eq. 18) only for a sensed |F| above this (>= threshold)
            ("hc", 1),  # 1: Hunt-Crossley wall k δ^e + λ δ^e δ̇ (wall_stiffness = k), 0: linear K δ + D δ̇
            ("hc_exponent", 1),  # e of the Hunt-Crossley wall
            ("hc_damping", 1),  # λ of the Hunt-Crossley wall (N s/m^(e+1))
            ("friction", 1),  # Coulomb coefficient μ, tangential to the wall
            ("slip_velocity", 1),  # m/s: the regularisation of the friction's sign, |F_t| = μ F_n |v_t|/√(|v_t|² + ε²)
            ("noise_std", 1),  # N: σ of the sensor's white noise per axis (the samples come in unit-variance)
            ("bias", m),  # N: the sensor's constant offset per task axis
            ("lowpass", 3),  # the sensor's first-order filter y = b0 x + b1 x' + a1 y' (1, 0, 0: none)
            ("resolution", 1),  # N: the sensor's quantisation step (0: none)
            ("sense_delay", 1),  # control periods between the sensor's sample and the controller's read
            ("control_delay", 1),  # control periods between the controller's sample and the torque acting
            ("partner_inv_mass", 1),  # 1/kg: 1/m_H of the body region the wall is (0: a fixed wall); it recoils along the normal
            *SPEED_LIMIT_FIELDS,
            *spatial,
        )
    )


SPEED_LIMIT_FIELDS: tuple[tuple[str, int], ...] = (
    ("speed_limit", 1),  # 1: the path speed is limited to the region's permissible transient speed (symbolic/pacing.py)
    ("limit_force", 1),  # N: the transient force the approach may reach, (1 − margin) × the region's limit
    ("limit_stiffness", 1),  # N/m: the region's effective spring k
    ("limit_inv_mass", 1),  # 1/kg: 1/m_H of the region
    ("cone", 1),  # rad: the contact normal lies within this angle of the path direction
    ("limit_accel", 1),  # m/s²: the paced path's largest acceleration
    ("limit_jerk", 1),  # m/s³: and its largest jerk
)
"""The speed limit's parameters: in the runtime's theta and the exported controller's parameters alike."""

MAX_DELAY = 10
"""The longest sensing or control delay (control periods) the generated period holds: the delay
lines in the memory have this many slots (10 ms at the 1 kHz default, the longest FRI send
period). The memory is logged every period, so each slot costs m + n doubles per period of a run."""


def memory_layout(m: int = 2, n: int = 0) -> Layout:
    """Controller memory carried between periods: index direction, impact flag, time; then the
    sensor's filter state (its last input and output), the delay lines of the sensed force and of
    the torque (slot j: j + 1 periods old; n = 0 leaves the torque line out) and the period count;
    the paced path's arc length, speed and acceleration (symbolic/pacing.py), and the plant's
    contact partner (a body region's displacement along the wall normal and its rate: plant state,
    which the controller never reads)."""
    return Layout((("u", m), ("impacted", 1), ("t", 1), ("sensor_in", m), ("sensor_out", m),
                   ("force_line", MAX_DELAY * m), ("torque_line", MAX_DELAY * n), ("periods", 1),
                   ("path", PATH_STATE), ("partner", PARTNER_STATE)))


PATH_STATE = 4
"""s, ṡ, s̈ of the paced path, and its target speed of the last period (the feed-forward's)."""

ARC_STATE = 3
"""s, ṡ and the held s̈ of the paced path at a sample (what the plant's log needs)."""

PARTNER_STATE = 2
"""d, ḋ of the contact partner."""


THETA = theta_layout(2)
"""Runtime scenario parameters of the planar arm."""

MEMORY = memory_layout(2)
"""The controller memory of a planar arm up to the torque line (whose size is n)."""


def substep_layout(n: int, m: int = 2) -> Layout:
    """One row of the per-substep log (state at the start of each RK4 substep)."""
    return Layout((("q", n), ("qd", n), ("p", m), ("p_d", m), ("force", m)))


def control_layout(n: int, m: int = 2) -> Layout:
    """One row of the per-period log (at the control sample)."""
    r = n - m
    return Layout(
        (
            ("tau", n),
            ("u", m),
            ("index", 1),
            ("nu", r),
            ("nu_d", r),
            ("cond_ja", 1),
            ("cond_linv", 1),
            ("force_sensed", m),  # what the controller read this period (after noise, filter, delay)
            ("tau_applied", n),  # what acted on the plant this period (after the control delay and clipping)
        )
    )

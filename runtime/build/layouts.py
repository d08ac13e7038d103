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

    A spatial arm has one more field, `torque_clip` (1: the plant gets τ clipped to the URDF
    efforts, as a drive does); the planar layout is unchanged.
    """
    spatial = (("torque_clip", 1),) if m == 3 else ()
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
            *spatial,
        )
    )


def memory_layout(m: int = 2) -> Layout:
    """Controller memory carried between periods: index direction, impact flag, time."""
    return Layout((("u", m), ("impacted", 1), ("t", 1)))


THETA = theta_layout(2)
"""Runtime scenario parameters of the planar arm."""

MEMORY = memory_layout(2)
"""Controller memory of the planar arm."""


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
        )
    )

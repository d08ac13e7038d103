"""`Model`: the numpy face of one generated library.

Every method takes and returns numpy arrays (vectors 1-D, matrices 2-D, scalars
float). They copy in and out, so they are for analysis and tests; the simulator
drives `chunk` on bound buffers instead.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from nullimpact.build.layouts import ARC_STATE, PARTNER_STATE, PATH_STATE, Layout
from nullimpact.build.library import Library, LibraryError
from nullimpact.description.planar import robot_from_dict
from nullimpact.description.robot import Robot
from nullimpact.description.urdf_chain import SpatialChain
from nullimpact.errors import ConfigError
from nullimpact.vocab import NullFlow, RobotKind, flow_analysis

REQUIRED_FUNCTIONS = ("fk", "jacobian", "jdot_qd", "mass_matrix", "bias", "kinetic_energy",
                      "inverse_task_inertia", "index", "index_gradient", "chunk")


class Model:
    """A robot's generated functions plus the layouts that describe their vectors."""

    def __init__(self, directory: Path, manifest: dict[str, Any]) -> None:
        missing = [name for name in REQUIRED_FUNCTIONS if name not in manifest["functions"]]
        if missing:
            raise LibraryError(f"{directory}: the manifest lacks the functions {', '.join(missing)}")
        self.library = Library(directory, manifest)
        self.manifest = manifest
        self.hash: str = manifest["hash"]
        try:
            self.robot: Robot = robot_from_manifest(manifest["robot"], str(directory))
        except ConfigError as exc:
            raise LibraryError(f"the manifest's robot is invalid: {exc}") from None
        self.n: int = int(manifest["n"])
        self.task_dim: int = self.robot.task_dim
        lower, upper = np.asarray(self.robot.lower, float), np.asarray(self.robot.upper, float)
        self.joint_limits: tuple[np.ndarray, np.ndarray] | None = (
            (lower, upper) if np.isfinite(lower).any() or np.isfinite(upper).any() else None
        )
        """The joints' (lower, upper) angle limits, read once; None when every joint turns freely."""
        self.substeps: int = int(manifest["substeps"])
        self.chunk_periods: int = int(manifest["chunk"])
        layouts = manifest["layouts"]
        self.theta_layout = Layout.from_manifest(layouts["theta"])
        self.memory_layout = Layout.from_manifest(layouts["memory"])
        self.substep_layout = Layout.from_manifest(layouts["substep"])
        self.control_layout = Layout.from_manifest(layouts["control"])
        self._check_chunk_shapes(directory)
        f = self.library.functions
        self._fk, self._jac, self._jdot = f["fk"], f["jacobian"], f["jdot_qd"]
        self._mass, self._bias, self._ke = f["mass_matrix"], f["bias"], f["kinetic_energy"]
        self._linv, self._index, self._grad = f["inverse_task_inertia"], f["index"], f["index_gradient"]

    @property
    def spatial(self) -> bool:
        """A 3-D arm from a URDF (the task is the tool point's 3-D position, gravity in the plant)."""
        return self.robot.kind is RobotKind.SPATIAL

    def _check_chunk_shapes(self, directory: Path) -> None:
        """The simulator sizes its logs from n, the layouts, `chunk` and `substeps`; the C writes
        what the `chunk` function's shapes say (checked against the library at load). They must
        agree, or a tampered manifest would let the C write past the buffers."""
        n, k, mem = self.n, self.chunk_periods, self.memory_layout.size
        expected = {
            "inputs": [(2 * n, 1), (mem, 1), (self.theta_layout.size, 1), (self.task_dim, k)],
            "outputs": [(2 * n, k), (mem, k), (self.substep_layout.size, k * self.substeps),
                        (self.control_layout.size, k)],
        }
        chunk = self.manifest["functions"]["chunk"]
        for side, shapes in expected.items():
            actual = [tuple(e["shape"]) for e in chunk[side]]
            if actual != shapes:
                raise LibraryError(
                    f"{directory}: chunk {side} have shapes {actual}, but n = {n}, chunk = {k}, substeps = "
                    f"{self.substeps} and the layouts give {shapes}: the manifest is inconsistent"
                )
        if n != self.robot.n:
            raise LibraryError(f"{directory}: the manifest says n = {n} for a robot of {self.robot.n} links")

    def __repr__(self) -> str:
        return f"Model({self.robot.name!r}, n={self.n}, hash={self.hash[:12]})"

    def function(self, name: str):
        """Any generated function by its short name (see the manifest)."""
        return self.library[name]

    # configuration-level quantities
    def fk(self, q: np.ndarray) -> np.ndarray:
        """End-effector position p(q)."""
        return self._fk(q)

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """J(q) = ∂p/∂q (m × n)."""
        return self._jac(q)

    def jdot_qd(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """J̇(q, q̇) q̇."""
        return self._jdot(q, qd)

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Joint inertia M(q) (n × n)."""
        return self._mass(q)

    def bias(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """h(q, q̇) = C(q, q̇) q̇ (no gravity)."""
        return self._bias(q, qd)

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """g(q), the gravity torque (zero for a planar arm, which has no gravity)."""
        return self.library["gravity"](q) if "gravity" in self.library.functions else np.zeros(self.n)

    def body_points(self, q: np.ndarray) -> np.ndarray:
        """Points to draw the arm: 3×(n+2) for a spatial arm (base, joint origins, tool point)."""
        return self.library["body_points"](q)

    def kinetic_energy(self, q: np.ndarray, qd: np.ndarray) -> float:
        return self._ke(q, qd)

    def inverse_task_inertia(self, q: np.ndarray) -> np.ndarray:
        """Λ⁻¹(q) = J M⁻¹ Jᵀ (m × m)."""
        return self._linv(q)

    def index(self, q: np.ndarray, u: np.ndarray) -> float:
        """Impact index m(q; u) = uᵀ J M⁻¹ Jᵀ u."""
        return self._index(q, u)

    def index_gradient(self, q: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Exact ∇_q m(q; u)."""
        return self._grad(q, u)

    def decomposition(self, q: np.ndarray) -> dict[str, Any]:
        """KD-JSD matrices Z, J#, Ẑ and the condition numbers of J_a and Λ⁻¹."""
        return dict(zip(self.library["kdjsd"].output_names, self.library["kdjsd"](q), strict=False))

    def null_terms(self, q: np.ndarray, qd: np.ndarray, u: np.ndarray, kappa: float) -> dict[str, np.ndarray]:
        """ν = Ẑq̇, ν_d = κZᵀ∇m and their exact time derivatives ν̇_d (u held) and Ẑ̇q̇."""
        return dict(zip(self.library["null_terms"].output_names, self.library["null_terms"](q, qd, u, kappa), strict=False))

    def stable_null_terms(self, q: np.ndarray, qd: np.ndarray, u: np.ndarray, kappa: float,
                          dt: float, flow: str = NullFlow.STABLE) -> dict[str, np.ndarray]:
        """A basis-free flow's ν, ν_d, ν̇_d, Ẑ̇q̇, V, V̇, its unscaled rate bound ρ̄ and the scale s(ρ̄)
        (`flow`: "stable", or "stable-exact" where the library carries it)."""
        f = self.library[flow_analysis(flow)]
        return dict(zip(f.output_names, f(q, qd, u, kappa, dt), strict=False))

    def null_flow_rate(self, q: np.ndarray, u: np.ndarray, kappa: float, flow: str = "paper",
                       dt: float | None = None) -> float:
        """Fastest rate (1/s) of the null-space flow on the self-motion manifold.

        The null velocity loop makes the self-motion follow the flow, so it obeys
        dν/dt ≈ (∂ν_d/∂q)Z ν. A torque held for dt keeps that mode stable only while
        rate·dt < 2. For the paper's flow ν_d = κZᵀ∇m the rate is the spectral radius of
        (∂ν_d/∂q)Z, column j from ν̇_d at q̇ = Z e_j (exact). The stable flow (`flow="stable"`,
        needs `dt`) is a joint velocity V(q) in the null space, tracked as such: its rate is the
        spectral radius of Ẑ(∂V/∂q)Z, the same for every basis. Its logged ν_d = ẐV is not used:
        (∂(ẐV)/∂q)Z adds (∂Ẑ/∂q)V, a term of the partition that grows with cond(J_a) (47/dt
        where the flow itself ran at 0.8/dt, on a 4-link arm with cond(J_a) = 2e4).
        """
        d = self.decomposition(q)
        r = self.n - self.task_dim
        Z = np.reshape(d["Z"], (self.n, r))
        extra: tuple[float | None, ...]
        if flow == NullFlow.PAPER:
            f, extra, slot, left = self.library["null_terms"], (), "nu_d_dot", None
        else:
            f, extra, slot, left = self.library[flow_analysis(flow)], (dt,), "flow_dot", np.reshape(d["Zhat"], (r, self.n))
        k = f.output_names.index(slot)

        def column(j: int) -> np.ndarray:
            out = np.ravel(f(q, Z[:, j], u, kappa, *extra)[k])
            return out if left is None else left @ out

        if r == 1:  # the 3-link arm: a scalar, no eigen-solver call
            return abs(float(column(0)[0]))
        A = np.column_stack([column(j) for j in range(r)])
        return float(np.abs(np.linalg.eigvals(A)).max())

    # control and integration
    def theta(self, **values: Any) -> np.ndarray:
        """Pack named scenario parameters into the flat `theta` vector (missing = 0)."""
        out = np.zeros(self.theta_layout.size)
        offsets = self.theta_layout.offsets()
        for key, val in values.items():
            if key not in offsets:
                raise KeyError(f"unknown theta field {key!r}; fields: {', '.join(offsets)}")
            a, b = offsets[key]
            out[a:b] = val
        return out

    def control(
        self, q: np.ndarray, qd: np.ndarray, t: float, u: np.ndarray, theta: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """KD-JSD torque τ and the control-log row at (q, q̇, t) for index direction u (on the
        nominal path; a paced path's state is the period's)."""
        tau, row = self.library["control"](q, qd, t, u, theta, np.zeros(PATH_STATE))[:2]
        return tau, row

    def forward_dynamics(
        self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, theta: np.ndarray
    ) -> np.ndarray:
        """q̈ = M⁻¹(τ + Jᵀ F − h) with the wall force F from theta."""
        return self.library["forward_dynamics"](q, qd, tau, theta)

    def rk4_period(
        self, x: np.ndarray, tau: np.ndarray, t: float, theta: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """One control period of RK4 substeps with τ held, against the fixed wall (the contact
        partner starting at rest) on the nominal path: (x_next, substep log)."""
        x_next, _, log = self.library["rk4_period"](x, np.zeros(PARTNER_STATE), tau, t, np.zeros(ARC_STATE), theta)
        return x_next, log

    def period(
        self, x: np.ndarray, z: np.ndarray, theta: np.ndarray, noise: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Sense, switch, control, actuate and integrate one period: (x_next, z_next, log_sub,
        log_ctrl); `noise`, the sensor's unit-variance samples of the period (None: zeros)."""
        return self.library["period"](x, z, theta, np.zeros(self.task_dim) if noise is None else noise)


def robot_from_manifest(data: dict[str, Any], source: str) -> Robot:
    """The robot a manifest was built for: a spatial chain (it has joints) or a planar spec."""
    if "joints" in data:
        try:
            return SpatialChain.from_dict(data)
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(f"{source}: the manifest's spatial robot is unreadable: {exc!r}") from None
    return robot_from_dict(data, source=source)

"""An independent pure-NumPy implementation of the arm, the KD-JSD controller and the wall simulation.

It is the benchmark baseline ("NumPy, hand-written") and the test oracle for the
generated C code. It follows the conventions of `shared/design/formulation.md`, but
shares no code with `symbolic/` beyond the CasADi-free robot description and the
`THETA` parameter layout; it imports neither CasADi nor the generated library.

Algorithms, chosen to differ from the symbolic layer where that is possible:

- ``M(q)`` by an explicit closed form. The vector from joint j to the centre of mass of
  link i is ``r_ij = sum_{a=j..i} rho_ia e(theta_a)``, with ``rho_ia = l_a`` for a < i
  and ``h_i`` for a = i. So ``M_jk = sum_{a,b} W_jkab cos(theta_a - theta_b) + I_jk``,
  where ``W`` and ``I`` are constant tensors precomputed from the link data.
- ``dM/dq`` analytically from the same form. Then the Christoffel symbols
  ``Gamma_jks = 1/2 (dM_jk/dq_s + dM_js/dq_k - dM_ks/dq_j)``, ``C = Gamma . qd`` and
  ``h = C qd``.
- A recursive Newton–Euler inverse dynamics (`NumpyArm.inverse_dynamics`) as a second,
  independent route to ``M`` and ``h`` (used as a cross-check in the tests).
- ``J``, ``dJ/dq`` and ``Jdot qd`` from the geometry of the planar chain:
  ``J[:, s] = S (p - o_s)``, ``dJ[:, j]/dq_s = -(p - o_max(j,s))`` and
  ``Jdot qd = -sum_i l_i omega_i^2 e(theta_i)``.
- ``grad m`` analytically: with ``w = M^-1 J^T u``,
  ``dm/dq_s = 2 u^T (dJ/dq_s) w - w^T (dM/dq_s) w``.
- The time derivatives ``nu_d_dot = d(kappa Z^T grad m)/dq . qd`` and
  ``Zhat_dot qd = d(Zhat qd)/dq . qd`` by the complex-step method,
  ``Im f(q + i eps qd) / eps`` with ``eps = 1e-30``. Everything on that path is
  holomorphic, so the result is exact to rounding: there is no subtractive
  cancellation, unlike a real finite difference.

The same period logic as the generated `period` function: sense the wall force at the
sample, switch the index direction to ``F/|F|`` when ``|F| > threshold`` and the
switch is enabled, compute the torque, then hold it over `substeps` RK4 steps. The
state is logged at the start of each substep as ``[q, qd, p, p_d, F]``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from nullimpact.build.layouts import MEMORY, THETA, Layout, control_layout, substep_layout
from nullimpact.description.planar import TASK_DIM, RobotSpec
from nullimpact.errors import NullimpactError

__all__ = [
    "NumpyArm",
    "SimulationResult",
    "SingularityError",
    "unpack_params",
    "pack_params",
    "desired",
    "simulate",
]

COMPLEX_STEP = 1e-30
"""Step of the complex-step derivative (any tiny value works: no cancellation)."""

SINGULAR_COND = 1e12
"""A 2-norm condition number of J_a above this is treated as a singular decomposition."""

_S = np.array([[0.0, -1.0], [1.0, 0.0]])  # rotation by +90 degrees: d e(theta)/d theta = S e


class SingularityError(NullimpactError, ArithmeticError):
    """J_a (the first two columns of J) is singular, so Z = [-J_a^-1 J_b; I] does not exist."""


# ----------------------------------------------------------------------------- parameters


_DEFAULTS = {"null_flow": 0.0, "trust_force": 0.0, "hc": 0.0, "hc_exponent": 1.5, "hc_damping": 0.0, "friction": 0.0,
             "slip_velocity": 0.01, "noise_std": 0.0, "bias": np.zeros(2), "lowpass": np.array([1.0, 0.0, 0.0]),
             "resolution": 0.0, "sense_delay": 0.0, "control_delay": 0.0, "partner_inv_mass": 0.0, "speed_limit": 0.0,
             "limit_force": 0.0, "limit_stiffness": 1.0, "limit_inv_mass": 0.0, "cone": 0.0, "limit_accel": 1.0,
             "limit_jerk": 1.0}
"""Fields a parameter mapping may omit: the paper's null-space flow, a trust force at the
threshold (0 here: at most the threshold, the paper's switch), the ideal sensor and drives, a
fixed wall and the nominal path."""

IDEAL_SENSOR = {"noise_std": 0.0, "resolution": 0.0, "sense_delay": 0.0, "control_delay": 0.0, "partner_inv_mass": 0.0,
                "speed_limit": 0.0}
"""This reference reads the true force at once and applies the torque at once, against a fixed
wall on the nominal path: it refuses other values."""

IDEAL_MEMORY = Layout(MEMORY.fields[:3])
"""The reference's controller memory: u, impacted, t (it has no sensor state or delay lines)."""


def unpack_params(params: Mapping[str, Any] | np.ndarray) -> dict[str, Any]:
    """Scenario parameters as a dict: vectors as arrays, scalars as floats.

    Accepts a mapping with every `THETA` field name (see `symbolic/params.py`) or a flat
    vector in the `THETA` layout (what the generated functions take).
    """
    offsets = THETA.offsets()
    if isinstance(params, Mapping):
        params = {**_DEFAULTS, **params}
        unknown = set(params) - set(offsets)
        missing = set(offsets) - set(params)
        if unknown or missing:
            raise KeyError(
                f"params: unknown fields {sorted(unknown)}, missing fields {sorted(missing)}; "
                f"expected {', '.join(offsets)}"
            )
        raw = {k: np.asarray(params[k], dtype=float).reshape(-1) for k in offsets}
    else:
        vec = np.asarray(params, dtype=float).reshape(-1)
        if vec.size != THETA.size:
            raise ValueError(f"params vector has {vec.size} entries, THETA needs {THETA.size}")
        raw = {k: vec[a:b].copy() for k, (a, b) in offsets.items()}
    out: dict[str, Any] = {}
    for name, size in THETA.fields:
        if raw[name].size != size:
            raise ValueError(f"params[{name!r}] has {raw[name].size} entries, expected {size}")
        out[name] = float(raw[name][0]) if size == 1 else raw[name]
    return out


class _Unpacked(dict):
    """Marks an already-unpacked parameter dict so hot calls skip the validation."""


def _as_params(params: Mapping[str, Any] | np.ndarray) -> Mapping[str, Any]:
    if isinstance(params, _Unpacked):
        return params
    return _Unpacked(unpack_params(params))


def pack_params(params: Mapping[str, Any]) -> np.ndarray:
    """The flat `THETA` vector of a complete parameter mapping."""
    p = unpack_params(params)
    return np.concatenate([np.atleast_1d(np.asarray(p[name], dtype=float)) for name, _ in THETA.fields])


def desired(
    t: float, params: Mapping[str, Any] | np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """p_d, pdot_d, pddot_d: a straight line from `start` along `direction` whose speed rises
    from 0 to `speed` by the quintic blend 10x^3 - 15x^4 + 6x^5 over `ramp_time`, then cruises."""
    prm = _as_params(params)
    start, v = prm["start"], prm["direction"]
    speed, ramp = prm["speed"], prm["ramp_time"]
    if t >= ramp:
        s, sd, sdd = speed * (t - 0.5 * ramp), speed, 0.0
    else:
        x = min(max(t / ramp, 0.0), 1.0)
        # speed 10x^3 - 15x^4 + 6x^5, its integral and its derivative
        s = speed * ramp * (2.5 * x**4 - 3.0 * x**5 + x**6)
        sd = speed * (10.0 * x**3 - 15.0 * x**4 + 6.0 * x**5)
        sdd = speed / ramp * (30.0 * x**2 - 60.0 * x**3 + 30.0 * x**4)
    return start + s * v, sd * v, sdd * v


# ----------------------------------------------------------------------------- the arm


class NumpyArm:
    """Kinematics, dynamics, impact index and KD-JSD control of a planar n-link arm.

    Every configuration-level method accepts real arrays. The private `_...` helpers
    also accept complex ones; the complex-step derivatives rely on this.
    """

    def __init__(self, spec: RobotSpec) -> None:
        if spec.n < TASK_DIM + 1:
            raise ValueError(f"{spec.name}: n = {spec.n} joints, need at least {TASK_DIM + 1}")
        self.spec = spec
        n = self.n = spec.n
        self.r = n - TASK_DIM
        self.length = np.array([lk.length for lk in spec.links])
        self.com = np.array([lk.com for lk in spec.links])
        self.mass = np.array([lk.mass for lk in spec.links])
        self.inertia = np.array([lk.inertia for lk in spec.links])
        # theta = D q (absolute angles), D[a, s] = 1 if s <= a
        self._D = np.tril(np.ones((n, n)))
        # rho[i, a]: lever of e(theta_a) in the vector from the base joint to COM i
        rho = np.zeros((n, n))
        for i in range(n):
            rho[i, :i] = self.length[:i]
            rho[i, i] = self.com[i]
        # W[j, k, a, b] = sum_i m_i rho_ia rho_ib [a >= j][b >= k]
        upper = np.triu(np.ones((n, n))).astype(bool)  # upper[j, a] = a >= j
        W = np.einsum("i,ia,ib->ab", self.mass, rho, rho)
        W = W[None, None, :, :] * upper[:, None, :, None] * upper[None, :, None, :]
        self._W = W.reshape(n * n, n * n)  # rows (j, k), columns (a, b)
        # I[j, k] = sum_{i >= max(j, k)} I_i
        idx = np.arange(n)
        self._Iconst = np.array(
            [[self.inertia[max(j, k):].sum() for k in idx] for j in idx], dtype=float
        )
        # E[a, b, s] = d(theta_a - theta_b)/dq_s
        self._E = self._D[:, None, :] - self._D[None, :, :]
        self._maxidx = np.maximum.outer(idx, idx)

    def __repr__(self) -> str:
        return f"NumpyArm({self.spec.name!r}, n={self.n})"

    # -- kinematics -------------------------------------------------------------------

    def _angles(self, q: np.ndarray) -> np.ndarray:
        return self._D @ q

    def _tails(self, q: np.ndarray) -> np.ndarray:
        """(2, n): column s is p - o_s, the vector from joint s to the tip."""
        th = self._angles(q)
        seg = self.length * np.stack([np.cos(th), np.sin(th)])
        return seg @ self._D  # sum over links a >= s

    def fk(self, q: np.ndarray) -> np.ndarray:
        """End-effector position p(q)."""
        return self._tails(np.asarray(q, dtype=float))[:, 0]

    def _jacobian(self, q: np.ndarray) -> np.ndarray:
        return _S @ self._tails(q)

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """J(q) = dp/dq (2 x n): column s is S (p - o_s), S the +90 degree rotation."""
        return self._jacobian(np.asarray(q, dtype=float))

    def _jacobian_derivative(self, q: np.ndarray) -> np.ndarray:
        return -self._tails(q)[:, self._maxidx]

    def jacobian_derivative(self, q: np.ndarray) -> np.ndarray:
        """dJ/dq as a (2, n, n) array H with H[:, j, s] = d J[:, j] / d q_s."""
        return self._jacobian_derivative(np.asarray(q, dtype=float))

    def jdot_qd(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Jdot(q, qd) qd = -sum_i l_i omega_i^2 e(theta_i) (centripetal tip acceleration)."""
        th, om = self._angles(q), self._D @ qd
        return -np.stack([np.cos(th), np.sin(th)]) @ (self.length * om**2)

    # -- dynamics ---------------------------------------------------------------------

    def _inertia_terms(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """M and dM/dq from one evaluation of cos/sin(theta_a - theta_b)."""
        th = self._angles(q)
        diff = th[:, None] - th[None, :]
        n = self.n
        M = (self._W @ np.cos(diff).reshape(n * n)).reshape(n, n) + self._Iconst
        dcos = -np.sin(diff)[:, :, None] * self._E  # d cos(theta_a - theta_b) / dq_s
        G = (self._W @ dcos.reshape(n * n, n)).reshape(n, n, n)
        return M, G

    def _mass_matrix(self, q: np.ndarray) -> np.ndarray:
        th = self._angles(q)
        diff = th[:, None] - th[None, :]
        n = self.n
        return (self._W @ np.cos(diff).reshape(n * n)).reshape(n, n) + self._Iconst

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M(q) = sum_i m_i Jc_i^T Jc_i + I_i Jw_i^T Jw_i, by the closed form (n x n)."""
        return self._mass_matrix(np.asarray(q, dtype=float))

    def mass_matrix_derivative(self, q: np.ndarray) -> np.ndarray:
        """dM/dq as an (n, n, n) array G with G[j, k, s] = d M_jk / d q_s (analytic)."""
        return self._inertia_terms(np.asarray(q, dtype=float))[1]

    def mass_matrix_dot(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Mdot = sum_s dM/dq_s qd_s."""
        return self.mass_matrix_derivative(q) @ np.asarray(qd, dtype=float)

    def christoffel(self, q: np.ndarray) -> np.ndarray:
        """Gamma[j, k, s] = 1/2 (dM_jk/dq_s + dM_js/dq_k - dM_ks/dq_j), so C = Gamma . qd."""
        G = self.mass_matrix_derivative(q)
        return 0.5 * (G + np.transpose(G, (0, 2, 1)) - np.transpose(G, (2, 0, 1)))

    def coriolis_matrix(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """C(q, qd) from the Christoffel symbols (Mdot - 2C is skew-symmetric)."""
        return self.christoffel(q) @ np.asarray(qd, dtype=float)

    @staticmethod
    def _bias_from(G: np.ndarray, qd: np.ndarray) -> np.ndarray:
        # h_j = sum_{k,s} (dM_jk/dq_s - 1/2 dM_ks/dq_j) qd_k qd_s  (= C qd, Gamma symmetric in k, s)
        Gqd = G @ qd
        return Gqd @ qd - 0.5 * (qd @ (qd @ G))  # second term: qd^T (dM/dq_j) qd

    def _bias(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return self._bias_from(self._inertia_terms(q)[1], qd)

    def bias(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """h(q, qd) = C(q, qd) qd (Coriolis and centrifugal torque, no gravity)."""
        return self._bias(np.asarray(q, dtype=float), np.asarray(qd, dtype=float))

    def kinetic_energy(self, q: np.ndarray, qd: np.ndarray) -> float:
        """T = 1/2 qd^T M qd."""
        qd = np.asarray(qd, dtype=float)
        return 0.5 * float(qd @ self.mass_matrix(q) @ qd)

    def inverse_dynamics(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """tau = M qdd + h by the recursive Newton–Euler algorithm (planar, no gravity).

        A second, independent route to M (columns at qd = 0) and h (at qdd = 0).
        """
        q, qd, qdd = (np.asarray(a, dtype=float) for a in (q, qd, qdd))
        n = self.n
        th, om, al = self._D @ q, self._D @ qd, self._D @ qdd
        e = np.stack([np.cos(th), np.sin(th)], axis=1)
        ep = e @ _S.T  # S e_i
        a_joint = np.zeros(2)
        a_com = np.zeros((n, 2))
        for i in range(n):  # outward: accelerations
            a_com[i] = a_joint + self.com[i] * (al[i] * ep[i] - om[i] ** 2 * e[i])
            a_joint = a_joint + self.length[i] * (al[i] * ep[i] - om[i] ** 2 * e[i])
        tau = np.zeros(n)
        f_next, n_next = np.zeros(2), 0.0
        for i in reversed(range(n)):  # inward: force and moment that link i-1 exerts on link i
            f_in = self.mass[i] * a_com[i]
            r_c, r_e = self.com[i] * e[i], self.length[i] * e[i]
            moment = (
                self.inertia[i] * al[i]
                + n_next
                + (r_c[0] * f_in[1] - r_c[1] * f_in[0])
                + (r_e[0] * f_next[1] - r_e[1] * f_next[0])
            )
            f_next, n_next = f_in + f_next, moment
            tau[i] = moment
        return tau

    # -- impact index -----------------------------------------------------------------

    def _minv_jt(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        J, M = self._jacobian(q), self._mass_matrix(q)
        return J, M, np.linalg.solve(M, J.T)

    def inverse_task_inertia(self, q: np.ndarray) -> np.ndarray:
        """Lambda^-1 = J M^-1 J^T (2 x 2)."""
        J, _, X = self._minv_jt(np.asarray(q, dtype=float))
        return J @ X

    def index(self, q: np.ndarray, u: np.ndarray) -> float:
        """Impact index m(q; u) = u^T J M^-1 J^T u."""
        u = np.asarray(u, dtype=float)
        return float(u @ self.inverse_task_inertia(q) @ u)

    def _index_gradient(self, q: np.ndarray, u: np.ndarray) -> np.ndarray:
        tails = self._tails(q)
        J, H = _S @ tails, -tails[:, self._maxidx]
        M, G = self._inertia_terms(q)
        w = np.linalg.solve(M, J.T @ u)
        # dm/dq_s = 2 u^T (dJ/dq_s) w - w^T (dM/dq_s) w
        return 2.0 * np.einsum("a,ajs,j->s", u, H, w) - np.einsum("j,jks,k->s", w, G, w)

    def index_gradient(self, q: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Exact grad_q m(q; u) (analytic)."""
        return self._index_gradient(np.asarray(q, dtype=float), np.asarray(u, dtype=float))

    # -- KD-JSD -----------------------------------------------------------------------

    def _null_basis(self, q: np.ndarray) -> np.ndarray:
        J = self._jacobian(q)
        Ja, Jb = J[:, :TASK_DIM], J[:, TASK_DIM:]
        return np.vstack([-np.linalg.solve(Ja, Jb), np.eye(self.r)])

    def _zhat(self, q: np.ndarray) -> np.ndarray:
        Z, M = self._null_basis(q), self._mass_matrix(q)
        ZtM = Z.T @ M
        return np.linalg.solve(ZtM @ Z, ZtM)

    def _nu_d(self, q: np.ndarray, u: np.ndarray, kappa: float) -> np.ndarray:
        return kappa * (self._null_basis(q).T @ self._index_gradient(q, u))

    def _null_pair(self, q: np.ndarray, qd: np.ndarray, u: np.ndarray, kappa: float) -> np.ndarray:
        """[nu_d(q), Zhat(q) qd] with qd held fixed: holomorphic in q, so one complex-step
        evaluation at q + i eps qd gives both values (real part) and both time
        derivatives nu_d_dot and Zhat_dot qd (imaginary part / eps)."""
        return np.concatenate([self._nu_d(q, u, kappa), self._zhat(q) @ qd])

    def _null_terms(self, q: np.ndarray, qd: np.ndarray, u: np.ndarray, kappa: float):
        val = self._null_pair(q + 1j * COMPLEX_STEP * qd, qd, u, kappa)
        r = self.r
        value, deriv = val.real, val.imag / COMPLEX_STEP
        return value[r:], value[:r], deriv[:r], deriv[r:]  # nu, nu_d, nu_d_dot, Zhat_dot qd

    def _check_regular(self, J: np.ndarray) -> float:
        cond = float(np.linalg.cond(J[:, :TASK_DIM], 2))
        if not np.isfinite(cond) or cond > SINGULAR_COND:
            raise SingularityError(
                f"J_a = J[:, :2] is singular (cond = {cond:.3g} > {SINGULAR_COND:g}); "
                "joint 1, joint 2 and the tip are (nearly) collinear, so the KD-JSD null basis "
                "Z = [-J_a^-1 J_b; I] is undefined there"
            )
        return cond

    def decomposition(self, q: np.ndarray) -> dict[str, Any]:
        """KD-JSD matrices: Z, J# = M^-1 J^T Lambda, Zhat = (Z^T M Z)^-1 Z^T M, Lambda, J_a,
        and the 2-norm condition numbers of J_a and Lambda^-1 (same keys as the generated
        `kdjsd` function, plus "Ja" and "Lambda"). Raises `SingularityError` if J_a is singular.
        """
        q = np.asarray(q, dtype=float)
        J, M, X = self._minv_jt(q)
        cond_ja = self._check_regular(J)
        Linv = J @ X
        Lam = np.linalg.inv(Linv)
        Z = self._null_basis(q)
        ZtM = Z.T @ M
        return {
            "Z": Z,
            "Jsharp": X @ Lam,
            "Zhat": np.linalg.solve(ZtM @ Z, ZtM),
            "cond_ja": cond_ja,
            "cond_linv": float(np.linalg.cond(Linv, 2)),
            "Ja": J[:, :TASK_DIM],
            "Lambda": Lam,
        }

    def null_terms(
        self, q: np.ndarray, qd: np.ndarray, u: np.ndarray, kappa: float
    ) -> dict[str, np.ndarray]:
        """nu = Zhat qd, nu_d = kappa Z^T grad m, and (complex step) nu_d_dot and Zhat_dot qd."""
        q, qd, u = (np.asarray(a, dtype=float) for a in (q, qd, u))
        nu, nu_d, nu_d_dot, zhat_dot_qd = self._null_terms(q, qd, u, float(kappa))
        return {"nu": nu, "nu_d": nu_d, "nu_d_dot": nu_d_dot, "zhat_dot_qd": zhat_dot_qd}

    # -- environment, control, dynamics -------------------------------------------------

    def contact_force(self, q: np.ndarray, qd: np.ndarray, params: Mapping[str, Any] | np.ndarray) -> np.ndarray:
        """Wall force on the tip: max(0, Ks delta - D pdot.n) n while the tip is behind the wall."""
        prm = _as_params(params)
        q, qd = np.asarray(q, dtype=float), np.asarray(qd, dtype=float)
        return self._force(self.fk(q), self.jacobian(q) @ qd, prm)

    @staticmethod
    def _force(p: np.ndarray, pdot: np.ndarray, prm: Mapping[str, Any]) -> np.ndarray:
        """The wall: linear K δ − D ṗ·n or Hunt-Crossley δⁿ (k − λ ṗ·n), clipped at 0, plus
        regularised Coulomb friction −μ φ v_t/√(‖v_t‖² + ε²) (docs/sensing.md, "Walls")."""
        normal = prm["wall_normal"]
        gap = float((p - prm["wall_point"]) @ normal)
        if gap >= 0.0:
            return np.zeros(2)
        speed = float(pdot @ normal)
        if prm["hc"] > 0.5:
            push = (-gap) ** prm["hc_exponent"] * (prm["wall_stiffness"] - prm["hc_damping"] * speed)
        else:
            push = prm["wall_stiffness"] * (-gap) - prm["wall_damping"] * speed
        phi = max(push, 0.0)
        slip = pdot - speed * normal
        rub = -prm["friction"] * phi * slip / np.sqrt(float(slip @ slip) + prm["slip_velocity"] ** 2)
        return phi * normal + rub

    def control(
        self,
        q: np.ndarray,
        qd: np.ndarray,
        t: float,
        u: np.ndarray,
        params: Mapping[str, Any] | np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """KD-JSD torque tau = M qdd* + h and the control-log row
        [tau, u, m(q; u), nu, nu_d, cond(J_a), cond(Lambda^-1)] (layout `control_layout(n)`).
        """
        prm = _as_params(params)
        q, qd, u = (np.asarray(a, dtype=float) for a in (q, qd, u))
        J, M, X = self._minv_jt(q)
        cond_ja = self._check_regular(J)
        Linv = J @ X
        Jsharp = X @ np.linalg.inv(Linv)
        Z = self._null_basis(q)
        nu, nu_d, nu_d_dot, zhat_dot_qd = self._null_terms(q, qd, u, prm["kappa"])
        p_d, pd_dot, pd_ddot = desired(t, prm)
        p, pdot = self.fk(q), J @ qd
        a_p = pd_ddot + prm["kd"] * (pd_dot - pdot) + prm["kp"] * (p_d - p)
        a_nu = nu_d_dot + prm["kn"] * (nu_d - nu)
        qdd_star = Jsharp @ (a_p - self.jdot_qd(q, qd)) + Z @ (a_nu - zhat_dot_qd)
        tau = M @ qdd_star + self._bias(q, qd)
        row = np.concatenate(
            [tau, u, [float(u @ Linv @ u)], nu, nu_d, [cond_ja, float(np.linalg.cond(Linv, 2))]]
        )
        return tau, row

    def forward_dynamics(
        self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, params: Mapping[str, Any] | np.ndarray
    ) -> np.ndarray:
        """qdd = M^-1 (tau + J^T F - h), with the wall force F from params."""
        prm = _as_params(params)
        return self._qdd(np.asarray(q, float), np.asarray(qd, float), np.asarray(tau, float), prm)

    def _qdd(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, prm: Mapping[str, Any]) -> np.ndarray:
        tails = self._tails(q)
        J = _S @ tails
        F = self._force(tails[:, 0], J @ qd, prm)
        M, G = self._inertia_terms(q)
        return np.linalg.solve(M, tau + J.T @ F - self._bias_from(G, qd))


# ----------------------------------------------------------------------------- simulation


@dataclass
class SimulationResult:
    """Logs of `simulate`, in the generated `period` layouts.

    - `log_sub`: (n_periods * substeps, 2n + 6) rows [q, qd, p, p_d, F] at the start of
      each RK4 substep (`substep_layout(n)`), at times `t_sub`.
    - `log_ctrl`: (n_periods, control_layout(n).size) rows at each control sample, at `t_ctrl`.
    - `x`, `z`: (n_periods + 1, ...) state [q, qd] and memory [u, impacted, t] at each
      period boundary (row 0 is the initial value).
    """

    t_sub: np.ndarray
    log_sub: np.ndarray
    t_ctrl: np.ndarray
    log_ctrl: np.ndarray
    x: np.ndarray
    z: np.ndarray


def simulate(
    spec: RobotSpec,
    params: Mapping[str, Any] | np.ndarray,
    x0: np.ndarray,
    z0: np.ndarray,
    n_periods: int,
    substeps: int = 5,
    arm: NumpyArm | None = None,
) -> SimulationResult:
    """Run `n_periods` control periods: sense, switch the index direction, control, and
    `substeps` RK4 steps with the torque held (zero-order hold).

    `x0 = [q, qd]`, `z0 = [u, impacted, t]` (`IDEAL_MEMORY`). Each period mirrors
    the generated `period`: F at the sample; if |F| > threshold and force_switch > 0.5,
    u = F/|F|; impacted = max(impacted, |F| > threshold); then tau = control(...).
    """
    arm = arm or NumpyArm(spec)
    prm = _as_params(params)
    n = arm.n
    x = np.asarray(x0, dtype=float).reshape(-1).copy()
    z = np.asarray(z0, dtype=float).reshape(-1).copy()
    if x.size != 2 * n or z.size != IDEAL_MEMORY.size:
        raise ValueError(f"x0 needs {2 * n} entries and z0 {IDEAL_MEMORY.size}, got {x.size} and {z.size}")
    other = {k: prm[k] for k, v in IDEAL_SENSOR.items() if prm[k] != v}
    if other or np.any(prm["bias"]) or not np.array_equal(prm["lowpass"], [1.0, 0.0, 0.0]):
        raise ValueError("the NumPy reference has the ideal sensor and drives, a fixed wall and the nominal path only, "
                         f"got {other or 'a bias or a filter'}")
    mem = IDEAL_MEMORY.offsets()
    ua, ub = mem["u"]
    i_imp, i_t = mem["impacted"][0], mem["t"][0]
    dt = prm["dt"]
    h = dt / substeps
    n_sub, n_ctrl = substep_layout(n).size, control_layout(n).size
    log_sub = np.empty((n_periods * substeps, n_sub))
    t_sub = np.empty(n_periods * substeps)
    log_ctrl = np.empty((n_periods, n_ctrl))
    t_ctrl = np.empty(n_periods)
    xs = np.empty((n_periods + 1, 2 * n))
    zs = np.empty((n_periods + 1, IDEAL_MEMORY.size))
    xs[0], zs[0] = x, z

    def rhs(state: np.ndarray, tau: np.ndarray) -> np.ndarray:
        return np.concatenate([state[n:], arm._qdd(state[:n], state[n:], tau, prm)])

    for k in range(n_periods):
        q, qd, t = x[:n], x[n:], z[i_t]
        force = arm._force(arm.fk(q), arm.jacobian(q) @ qd, prm)
        fnorm = float(np.hypot(force[0], force[1]))
        hit = fnorm > prm["threshold"]
        trusted = fnorm > prm["trust_force"]
        u = force / fnorm if (hit and trusted and prm["force_switch"] > 0.5) else z[ua:ub].copy()
        impacted = max(z[i_imp], 1.0 if hit else 0.0)
        tau, law_row = arm.control(q, qd, t, u, prm)
        log_ctrl[k] = np.concatenate([law_row, force, tau])  # the force read and the torque acting: the true ones
        t_ctrl[k] = t
        for j in range(substeps):
            tj = t + j * h
            qj, qdj = x[:n], x[n:]
            row = k * substeps + j
            t_sub[row] = tj
            log_sub[row] = np.concatenate(
                [qj, qdj, arm.fk(qj), desired(tj, prm)[0], arm._force(arm.fk(qj), arm.jacobian(qj) @ qdj, prm)]
            )
            k1 = rhs(x, tau)
            k2 = rhs(x + 0.5 * h * k1, tau)
            k3 = rhs(x + 0.5 * h * k2, tau)
            k4 = rhs(x + h * k3, tau)
            x = x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        z = np.concatenate([u, [impacted, t + dt]])
        xs[k + 1], zs[k + 1] = x, z
    return SimulationResult(t_sub, log_sub, t_ctrl, log_ctrl, xs, zs)

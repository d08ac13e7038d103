"""The simulation loop: generated `chunk` calls on buffers allocated once.

Everything per step (sensing, the eq. 18 index switch, control, 5 RK4 substeps,
contact, logging) happens inside the generated code. Python only moves the
output pointers along preallocated logs and, once per chunk, checks the last
state so a diverging run stops early. After the loop one vectorised scan finds
the first step that is non-finite, too fast or too ill-conditioned.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from nullimpact.errors import ConfigError
from nullimpact.build.layouts import control_layout, memory_layout, substep_layout
from nullimpact.description.planar import STABLE_MAX_JOINTS

from nullimpact.budget import check_memory
from nullimpact.model import Model
from nullimpact.description.scenario import NULL_FLOWS, Scenario

STATUS_OK = "ok"
STATUS_DIVERGED = "diverged"
STATUS_SINGULAR = "singular"
STATUS_JOINT_LIMIT = "joint_limit"


def over_speed(qd: np.ndarray, limit: float, limit_sq: float) -> bool:
    """Some |q̇_i| over the limit, or a non-finite q̇: the verdict `finish_run` gives.

    The norm test is the cheap pre-filter (‖q̇‖ < limit means every joint is under it);
    only past it are the joints looked at, so a fast but legal run is not cut short.
    """
    return not qd.dot(qd) < limit_sq and not bool((np.abs(qd) <= limit).all())


@dataclass
class RawRun:
    """Logs of one run, truncated at the first bad step if any.

    `sub` has one row per RK4 substep (state at its start; columns per
    `model.substep_layout`), `ctrl` one row per control period
    (`model.control_layout`), `z` the controller memory after each period.
    """

    t_sub: np.ndarray
    sub: np.ndarray
    t_ctrl: np.ndarray
    ctrl: np.ndarray
    z: np.ndarray
    x_final: np.ndarray
    status: str
    message: str
    wall_time_s: float


LOG_OVERHEAD = 6.0
"""Peak bytes per logged byte: the log buffers, the copies a result keeps, the scan's masks, the CSV
and the figure. Measured 4.7 for `nullimpact run` (peak RSS of a 200 s run minus a 2 s run's:
594 MB for 127 MB of logs), rounded up so the estimate is an upper bound."""


def _log_bytes(n_periods: int, chunk: int, per_period: int) -> float:
    cap = -(-n_periods // chunk) * chunk  # whole chunks are allocated
    return LOG_OVERHEAD * 8.0 * cap * per_period


def log_bytes(model: Model, n_periods: int) -> float:
    """Estimated peak memory of a run of `n_periods` control periods, before allocating any of it."""
    per_period = (2 * model.n + model.memory_layout.size + model.control_layout.size
                  + model.substeps * model.substep_layout.size)
    return _log_bytes(n_periods, model.chunk_periods, per_period)


def planned_log_bytes(n: int, substeps: int, n_periods: int) -> float:
    """The same estimate before a library exists (the planar layouts), for planning a sweep."""
    per_period = 2 * n + memory_layout().size + control_layout(n).size + substeps * substep_layout(n).size
    return _log_bytes(n_periods, 1, per_period)


def check_run_size(nbytes: float, duration: float, dt: float, substeps: int, what: str = "") -> None:
    """Refuse a run whose logs would exceed the memory budget, saying how large it is."""
    periods = int(round(duration / dt))
    check_memory(nbytes, f"{what}timing.duration = {duration:g} s at timing.dt = {dt:g} s is {periods:,} "
                         f"control periods ({periods * substeps:,} RK4 substeps); their logs need")


class Simulator:
    """Runs scenarios on one model, reusing its log buffers between runs."""

    def __init__(self, model: Model) -> None:
        self.model = model
        self._fn = model.library["chunk"]
        self._k = model.chunk_periods
        self._periods = -1
        n = model.n
        self._x0 = np.zeros(2 * n)
        self._z0 = np.zeros(model.memory_layout.size)

    def _allocate(self, n_periods: int) -> None:
        if n_periods == self._periods:
            return
        m, k = self.model, self._k
        self._chunks = -(-n_periods // k)
        cap = self._chunks * k
        self._periods = n_periods
        # column-major (CasADi) = row-major with one row per step
        self._xs = np.zeros((cap, 2 * m.n))
        self._zs = np.zeros((cap, m.memory_layout.size))
        self._sub = np.zeros((cap * m.substeps, m.substep_layout.size))
        self._ctrl = np.zeros((cap, m.control_layout.size))
        bases = [a.ctypes.data for a in (self._xs, self._zs, self._sub, self._ctrl)]
        strides = [a.strides[0] * rows for a, rows in ((self._xs, k), (self._zs, k), (self._sub, k * m.substeps), (self._ctrl, k))]
        self._out_ptrs = [[b + c * s for b, s in zip(bases, strides)] for c in range(self._chunks)]
        row_x, row_z = self._xs.strides[0], self._zs.strides[0]
        self._in_ptrs = [(self._x0.ctypes.data, self._z0.ctypes.data)] + [
            (bases[0] + (c * k - 1) * row_x, bases[1] + (c * k - 1) * row_z) for c in range(1, self._chunks)
        ]
        self._last_qd = [self._xs[(c + 1) * k - 1, m.n :] for c in range(self._chunks)]

    def run(self, theta: np.ndarray, x0: np.ndarray, z0: np.ndarray, n_periods: int, sc: Scenario) -> RawRun:
        """Simulate `n_periods` control periods from (x0, z0)."""
        check_run_size(log_bytes(self.model, n_periods), sc.timing.duration, sc.timing.dt, self.model.substeps)
        self._allocate(n_periods)
        self._x0[:] = x0
        self._z0[:] = z0
        fn = self._fn
        fn.inputs[2][:, 0] = theta
        fn.bind_input(2, fn.inputs[2].ctypes.data)
        limit_sq = sc.limits.max_joint_speed**2
        arg, res, call = fn.arg_table, fn.res_table, fn.call
        last_qd, in_ptrs, out_ptrs = self._last_qd, self._in_ptrs, self._out_ptrs
        start = time.perf_counter()
        done = 0
        for c in range(self._chunks):
            arg[0:2] = in_ptrs[c]
            res[0:4] = out_ptrs[c]
            call()
            done = c + 1
            qd = last_qd[c]
            if over_speed(qd, sc.limits.max_joint_speed, limit_sq):  # early stop
                break
        wall = time.perf_counter() - start
        return self._finish(min(done * self._k, n_periods), sc, wall)

    def _finish(self, periods: int, sc: Scenario, wall: float) -> RawRun:
        return finish_run(self.model, sc, periods, self._sub, self._ctrl, self._zs, self._xs, self._x0, wall)


def first_outside_limits(m: Model, sub: np.ndarray) -> tuple[int, int] | None:
    """(substep, joint) of the first joint angle outside its URDF range; None for a planar arm."""
    if not m.spatial:
        return None
    q = sub[:, : m.n]
    outside = (q < m.robot.lower) | (q > m.robot.upper)
    rows = outside.any(axis=1)
    if not rows.any():
        return None
    row = int(np.argmax(rows))
    return row, int(np.argmax(outside[row]))


def _times(count: int, step: float) -> np.ndarray:
    """k·step for k < count: the values of np.arange(count) * step, without the integer temporary."""
    t = np.arange(count, dtype=float)
    t *= step
    return t


def finish_run(
    m: Model, sc: Scenario, periods: int, sub_log: np.ndarray, ctrl_log: np.ndarray,
    zs: np.ndarray, xs: np.ndarray, x0: np.ndarray, wall: float,
) -> RawRun:
    """Cut logs of `periods` finished periods at the first bad step and copy them out.

    Shared by every plant: `sub_log` has one row per substep, `ctrl_log`, `zs` and `xs`
    (the state after each period) one row per period; they may be longer than needed.
    """
    N = m.substeps
    dt = sc.timing.dt
    sub = sub_log[: periods * N]
    ctrl = ctrl_log[:periods]
    status, message, cut = STATUS_OK, "", periods
    # first substep with a non-finite value or a joint speed over the limit
    qd_a, qd_b = m.substep_layout.offsets()["qd"]
    speed_limit = sc.limits.max_joint_speed
    first_state = None
    # two reductions decide the usual case (a clean log); NaN fails the `<=`. The q̇ columns are
    # reduced as one contiguous copy (a third of the time of the strided block; no BLAS, whose
    # threads stall on a busy machine)
    qd_block = sub[:, qd_a:qd_b].T.copy()
    if not (np.isfinite(sub).all() and np.abs(qd_block, out=qd_block).max(initial=0.0) <= speed_limit):
        too_fast = np.zeros(sub.shape, dtype=bool)
        too_fast[:, qd_a:qd_b] = np.abs(sub[:, qd_a:qd_b]) > speed_limit
        bad_cells = ~np.isfinite(sub) | too_fast
        first_state = int(np.argmax(bad_cells.any(axis=1)))
    limit_hit = first_outside_limits(m, sub)
    if limit_hit is not None and (first_state is None or limit_hit[0] < first_state):
        first_state = None  # the joint left its range first: that is the verdict
    else:
        limit_hit = None
    # first control period whose decomposition is too ill-conditioned
    offs = m.control_layout.offsets()
    # the J_a guard only for laws that use the partition (the stable flow's law does not); the
    # larger of two columns by np.maximum (a row-wise max over two columns takes 15× as long)
    cond_ja, cond_linv = ctrl[:, offs["cond_ja"][0]], ctrl[:, offs["cond_linv"][0]]
    cond = np.maximum(cond_ja, cond_linv) if sc.uses_partition else cond_linv
    bad_cond = ~(cond <= sc.limits.max_condition)
    first_cond = int(np.argmax(bad_cond)) if bad_cond.any() else None
    first_bad = first_state if limit_hit is None else limit_hit[0]
    if first_cond is not None and (first_bad is None or first_cond <= first_bad // N):
        cut = first_cond
        q = sub[first_cond * N, : m.n]
        which = "J_a" if sc.uses_partition and cond_ja[first_cond] > sc.limits.max_condition else "J M^-1 J^T"
        status = STATUS_SINGULAR
        message = singular_message(f"{first_cond * dt:.4f} s", which, float(cond[first_cond]), sc, q)
    elif limit_hit is not None:
        row, j = limit_hit
        cut = row // N
        joint = m.robot.joints[j]
        status = STATUS_JOINT_LIMIT
        message = (
            f"joint {joint.name} left its range [{joint.lower:.4f}, {joint.upper:.4f}] rad at "
            f"t = {row * dt / N:.5f} s: q = {float(sub[row, j]):.4f} rad"
        )
    elif first_state is not None:
        cut = first_state // N
        col = int(np.argmax(bad_cells[first_state]))
        names = [f"{name}[{i}]" for name, size in m.substep_layout.fields for i in range(size)]
        status = STATUS_DIVERGED
        message = (
            f"diverged at substep {first_state} (t = {first_state * dt / N:.5f} s): "
            f"{names[col]} = {float(sub[first_state, col]):.6g} (must be finite, |qd| <= {speed_limit:g} rad/s)"
        )
    x_final = xs[cut - 1] if cut > 0 else np.array(x0, dtype=float)
    return _cut(sub_log, ctrl_log, zs, x_final, cut, N, dt, status, message, wall)


def _cut(sub: np.ndarray, ctrl: np.ndarray, z: np.ndarray, x_final: np.ndarray, cut: int, N: int,
         dt: float, status: str, message: str, wall: float) -> RawRun:
    """The first `cut` control periods of the logs (copied out), with the run's verdict."""
    n_sub = cut * N
    return RawRun(t_sub=_times(n_sub, dt / N), sub=sub[:n_sub].copy(), t_ctrl=_times(cut, dt),
                  ctrl=ctrl[:cut].copy(), z=z[:cut].copy(), x_final=x_final.copy(), status=status,
                  message=message, wall_time_s=wall)


def singular_message(when: str, which: str, cond: float, sc: Scenario, q: np.ndarray) -> str:
    """The `singular` verdict's message: when, which matrix, its condition and q."""
    return (f"stopped at t = {when}: cond({which}) = {cond:.3e} exceeds limits.max_condition = "
            f"{sc.limits.max_condition:g} at q = {np.round(q, 6).tolist()}")


def stopped_earlier(m: Model, sc: Scenario, raw: RawRun, cut: int, status: str, message: str) -> RawRun:
    """`raw` cut to its first `cut` control periods, with a new verdict (a post-hoc guard)."""
    n_sub = cut * m.substeps
    x_final = raw.sub[n_sub, : 2 * m.n] if n_sub < len(raw.sub) else raw.x_final
    return _cut(raw.sub, raw.ctrl, raw.z, x_final, cut, m.substeps, sc.timing.dt, status, message, raw.wall_time_s)

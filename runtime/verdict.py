"""The verdict of a run: its status, and the logs cut at the first step that broke a limit.

Shared by every plant, so a run ends the same way whatever integrated it: `finish_run` scans
the logs once, vectorised, for the first non-finite or too-fast substep, the first joint out of
its range and the first ill-conditioned control period, and names the earliest; the post-hoc
guards (`nullimpact.experiment.diagnosis`) cut a run again with `stopped_earlier`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from nullimpact.description.scenario import Scenario
from nullimpact.model import Model
from nullimpact.vocab import Status

if TYPE_CHECKING:
    pass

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


def first_outside_limits(m: Model, sub: np.ndarray) -> tuple[int, int] | None:
    """(substep, joint) of the first joint angle outside its range (none for unbounded joints)."""
    if m.joint_limits is None:
        return None
    lower, upper = m.joint_limits
    q = sub[:, : m.n]
    outside = (q < lower) | (q > upper)
    rows = outside.any(axis=1)
    if not rows.any():
        return None
    row = int(np.argmax(rows))
    return row, int(np.argmax(outside[row]))


def first_over_velocity(m: Model, sc: Scenario, sub: np.ndarray) -> tuple[int, int] | None:
    """(substep, joint) of the first joint faster than (1 + limits.velocity_tolerance) × its URDF
    velocity limit, where the drives are as on the datasheet (a real drive faults there); else None."""
    if not sc.datasheet_drives:
        return None
    limits = np.asarray(m.robot.velocity_limits, float) * (1.0 + sc.limits.velocity_tolerance)
    a, b = m.substep_layout.offsets()["qd"]
    over = np.abs(sub[:, a:b]) > limits
    rows = over.any(axis=1)
    if not rows.any():
        return None
    row = int(np.argmax(rows))
    return row, int(np.argmax(over[row]))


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
    status, message, cut = Status.OK, "", periods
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
    fault = first_over_velocity(m, sc, sub)
    limit_status = Status.JOINT_LIMIT
    if fault is not None and (limit_hit is None or fault[0] < limit_hit[0]):
        limit_hit, limit_status = fault, Status.VELOCITY_LIMIT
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
        status = Status.SINGULAR
        message = singular_message(f"{first_cond * dt:.4f} s", which, float(cond[first_cond]), sc, q)
    elif limit_hit is not None:
        row, j = limit_hit
        cut = row // N
        status = limit_status
        if status == Status.VELOCITY_LIMIT:
            limit = float(m.robot.velocity_limits[j])
            message = (
                f"joint {m.robot.joint_names[j]} exceeded its velocity limit {limit:.4f} rad/s by more than "
                f"limits.velocity_tolerance = {sc.limits.velocity_tolerance:g} at t = {row * dt / N:.5f} s: "
                f"q̇ = {float(sub[row, qd_a + j]):.4f} rad/s (a drive fault)"
            )
        else:
            lower, upper = float(m.robot.lower[j]), float(m.robot.upper[j])
            message = (
                f"joint {m.robot.joint_names[j]} left its range [{lower:.4f}, {upper:.4f}] rad at "
                f"t = {row * dt / N:.5f} s: q = {float(sub[row, j]):.4f} rad"
            )
    elif first_state is not None:
        cut = first_state // N
        col = int(np.argmax(bad_cells[first_state]))
        names = [f"{name}[{i}]" for name, size in m.substep_layout.fields for i in range(size)]
        status = Status.DIVERGED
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

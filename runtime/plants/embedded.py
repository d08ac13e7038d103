"""The simulation loop: generated `chunk` calls on buffers allocated once.

Everything per step (sensing, the eq. 18 index switch, control, the drives, 5 RK4 substeps,
contact, logging) happens inside the generated code. Python draws the sensor's noise
samples once per run (from the scenario's seed, into a buffer allocated once) and moves the
output pointers along preallocated logs and, once per chunk, checks the last
state so a diverging run stops early. After the loop one vectorised scan finds
the first step that is non-finite, too fast or too ill-conditioned.
"""

from __future__ import annotations

import time

import numpy as np

from nullimpact.budget import check_memory
from nullimpact.build.layouts import control_layout, memory_layout, substep_layout
from nullimpact.description.scenario import Scenario
from nullimpact.description.sensors import noise_samples
from nullimpact.model import Model
from nullimpact.verdict import RawRun, finish_run, over_speed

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
    per_period = 2 * n + memory_layout(2, n).size + control_layout(n).size + substeps * substep_layout(n).size
    return _log_bytes(n_periods, 1, per_period)


def check_run_size(nbytes: float, duration: float, dt: float, substeps: int, what: str = "") -> None:
    """Refuse a run whose logs would exceed the memory budget, saying how large it is."""
    periods = int(round(duration / dt))
    check_memory(nbytes, f"{what}timing.duration = {duration:g} s at timing.dt = {dt:g} s is {periods:,} "
                         f"control periods ({periods * substeps:,} RK4 substeps); their logs need")


class EmbeddedPlant:
    """The project's own plant: the generated chunk loop, reusing its log buffers between runs."""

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
        self._noise = np.zeros((cap, m.task_dim))  # column-major m × cap: one column per period
        bases = [a.ctypes.data for a in (self._xs, self._zs, self._sub, self._ctrl)]
        strides = [a.strides[0] * rows for a, rows in ((self._xs, k), (self._zs, k), (self._sub, k * m.substeps), (self._ctrl, k))]
        self._out_ptrs = [[b + c * s for b, s in zip(bases, strides, strict=False)] for c in range(self._chunks)]
        row_x, row_z = self._xs.strides[0], self._zs.strides[0]
        noise, row_w = self._noise.ctypes.data, self._noise.strides[0]
        self._in_ptrs = [(self._x0.ctypes.data, self._z0.ctypes.data, noise)] + [
            (bases[0] + (c * k - 1) * row_x, bases[1] + (c * k - 1) * row_z, noise + c * k * row_w)
            for c in range(1, self._chunks)
        ]
        self._last_qd = [self._xs[(c + 1) * k - 1, m.n :] for c in range(self._chunks)]

    def run(self, theta: np.ndarray, x0: np.ndarray, z0: np.ndarray, n_periods: int, sc: Scenario) -> RawRun:
        """Simulate `n_periods` control periods from (x0, z0)."""
        check_run_size(log_bytes(self.model, n_periods), sc.timing.duration, sc.timing.dt, self.model.substeps)
        self._allocate(n_periods)
        self._x0[:] = x0
        self._z0[:] = z0
        noise_samples(sc.sensor.noise_std, sc.sensor.seed, self._noise)
        fn = self._fn
        fn.inputs[2][:, 0] = theta
        fn.bind_input(2, fn.inputs[2].ctypes.data)
        limit_sq = sc.limits.max_joint_speed**2
        arg, res, call = fn.arg_table, fn.res_table, fn.call
        last_qd, in_ptrs, out_ptrs = self._last_qd, self._in_ptrs, self._out_ptrs
        start = time.perf_counter()
        done = 0
        for c in range(self._chunks):
            arg[0], arg[1], arg[3] = in_ptrs[c]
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

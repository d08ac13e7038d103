"""`make bench`: what a period of the stable flow costs against one of the paper's, on one library.

Both flows are in every library up to STABLE_MAX_JOINTS joints, selected by theta's `null_flow`,
so the two are timed on the same compiled code, interleaved in one process: a ratio that the
machine's load of the day cancels out of.
"""

from __future__ import annotations

import statistics
import time
from dataclasses import replace

import numpy as np

from nullimpact.experiment.parameters import initial_memory, scenario_theta


def flow_periods_us(model, thetas: dict[str, np.ndarray], x0: np.ndarray, z0: np.ndarray,
                    calls: int = 200, rounds: int = 7) -> dict[str, float]:
    """µs per bare `period` call for each theta (one per null flow), interleaved A B A B … in
    `rounds` rounds after a warm-up round, the median of each: a ratio from one run."""
    fn = model.library["period"]
    call = fn.call
    runs: dict[str, list[float]] = {k: [] for k in thetas}
    for r in range(rounds + 1):
        for key, theta in thetas.items():
            fn.inputs[0][:, 0], fn.inputs[1][:, 0], fn.inputs[2][:, 0] = x0, z0, theta
            t = time.perf_counter()
            for _ in range(calls):
                call()
            if r:
                runs[key].append((time.perf_counter() - t) / calls * 1e6)
    return {k: statistics.median(v) for k, v in runs.items()}


def flow_cost_row(model, sc, q0: np.ndarray) -> dict[str, float]:
    """The per-period cost of the stable flow against the paper's on one library: both µs and the ratio."""
    flows = {flow: scenario_theta(model, replace(sc, gains=replace(sc.gains, null_flow=flow))) for flow in ("paper", "stable")}
    x0 = np.concatenate([q0, np.zeros(model.n)])
    z0 = initial_memory(model, sc)
    us = flow_periods_us(model, flows, x0, z0)
    return {"period_paper_us": us["paper"], "period_stable_us": us["stable"], "stable_ratio": us["stable"] / us["paper"]}



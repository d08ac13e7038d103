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




SENSING_OVERHEAD_TARGET = 0.15
"""The sensor model, the drives' delay line and the wall law with friction may cost at most this
share of a paper-flow period (issue 26)."""


def sensing_cost_row(model, sc, q0: np.ndarray) -> dict[str, float]:
    """What the sensor, the drives' delay lines and the wall law (Hunt-Crossley, friction) add to a
    paper-flow period, as a share of the period's operations: machine-independent, and what a
    timing cannot resolve here (a ctypes call costs ~0.5 µs ± 0.05, the sensor ~0.05 µs).

    Counted on the library's own CasADi functions, rebuilt at bench time: `sense` and `actuate`
    once per period, and per RK4 stage (4 × substeps) the wall law's operations over the paper's
    linear, frictionless law; the period is the paper flow's `control` kernel plus `substeps`
    `rk4_step`s plus those. pow, sqrt and division count as 10 operations (their latency against a
    multiply-add), the rest as 1."""
    import casadi as ca

    from nullimpact.symbolic import contact

    f = _functions(model)
    m = model.task_dim
    p, pdot, point, normal = (ca.SX.sym(k, m) for k in ("p", "pdot", "point", "normal"))
    syms = [ca.SX.sym(k) for k in ("k", "d", "hc", "e", "lam", "mu", "eps")]
    law = contact.WallLaw(*syms)
    new = ca.Function("new", [p, pdot, point, normal, *syms], [contact.wall_force(p, pdot, point, normal, law)])
    depth = ca.fmax(0, -ca.dot(p - point, normal))
    old_phi = ca.if_else(ca.dot(p - point, normal) < 0, ca.fmax(0, syms[0] * depth - syms[1] * ca.dot(pdot, normal)), 0)
    old = ca.Function("old", [p, pdot, point, normal, *syms], [old_phi * normal])
    stage = ops(new) - ops(old)
    added = ops(f["sense"]) + ops(f["actuate"]) + 4 * model.substeps * stage
    period = _period_ops(f, model)
    return {"sense_ops": ops(f["sense"]), "actuate_ops": ops(f["actuate"]), "wall_law_extra_ops": stage,
            "period_ops": period, "sensing_overhead": added / period}


SPEED_LIMIT_OVERHEAD_TARGET = 0.10
"""The speed limit (the worst reflected mass in the cone, the permissible speed, the paced path)
may cost at most this share of a paper-flow period (issue 27)."""


def speed_limit_cost_row(model, sc, q0: np.ndarray) -> dict[str, float]:
    """What the speed limit adds to a paper-flow period, as a share of its weighted operations
    (as `sensing_cost_row`): `pacing.pace` on a given Λ⁻¹ (the law computes Λ⁻¹ anyway), less the
    nominal path it replaces; both run every period, the limit's switch only selects one."""
    import casadi as ca

    from nullimpact.build.layouts import PATH_STATE, theta_layout
    from nullimpact.symbolic import pacing, trajectory

    m = model.task_dim
    theta = ca.SX.sym("theta", theta_layout(m).size)
    th = theta_layout(m).split(theta)
    linv, path, t = ca.SX.sym("linv", m, m), ca.SX.sym("path", PATH_STATE), ca.SX.sym("t")
    ref = pacing.pace(t, linv, path, th)
    paced = ca.Function("paced", [t, linv, path, theta], [ref.p_d, ref.pd_dot, ref.pd_ddot, ref.path_next, ref.arc])
    nominal = ca.Function("nominal", [t, theta],
                          list(trajectory.desired(t, th["start"], th["direction"], th["speed"], th["ramp_time"])))
    added = ops(paced) - ops(nominal)
    period = _period_ops(_functions(model), model)
    return {"speed_limit_ops": added, "speed_limit_overhead": added / period}


def ops(fn) -> float:
    """Weighted operations of a CasADi Function (SX kernels summed through MX calls): pow, sqrt and
    division 10, the rest 1."""
    import casadi as ca

    if not fn.is_a("SXFunction"):
        return sum(ops(g) for g in fn.find_functions() if g.is_a("SXFunction"))
    heavy = {ca.OP_POW, ca.OP_SQRT, ca.OP_DIV, ca.OP_CONSTPOW}
    return float(sum(10 if fn.instruction_id(k) in heavy else 1 for k in range(fn.n_instructions())
                     if fn.instruction_id(k) not in (ca.OP_INPUT, ca.OP_OUTPUT, ca.OP_CONST, ca.OP_PARAMETER)))


def _functions(model) -> dict:
    """The library's CasADi functions, rebuilt (cached per robot: the cost rows share them)."""
    from nullimpact.build.key import BuildOptions
    from nullimpact.symbolic.functions import build_functions

    key = (model.robot, model.substeps)
    if key not in _FUNCTIONS:
        _FUNCTIONS[key] = build_functions(model.robot, BuildOptions(substeps=model.substeps), "cost")
    return _FUNCTIONS[key]


_FUNCTIONS: dict = {}


def _period_ops(f: dict, model) -> float:
    """A paper-flow period: the fused `control_paper` kernel, `substeps` RK4 substeps, the sample's force."""
    control = next(g for g in f["control"].find_functions() if g.name().endswith("control_paper"))
    return ops(control) + model.substeps * ops(f["rk4_step"]) + ops(f["partner_force"])

"""The exported controller as CasADi functions: sensing, the eq. 18 switch, the control law.

Built from the symbolic control law (`kdjsd.decompose`, `kdjsd.control_law`) directly, so
the export follows the model rather than the simulator's fused period. The wall and the
integrator are not part of it: a real robot senses the force instead.
"""

from __future__ import annotations

import re

import casadi as ca

from .. import kdjsd, trajectory
from ..functions import ModelKit
from ..params import Layout
from ..sensing import index_switch

STEP = "ni_k_step"
FK = "ni_k_fk"
"""C symbols: the step dispatcher (one kernel per null flow behind it) and p(q); prefixed,
so they never clash with the runtime's."""


def flow_identifier(flow: str) -> str:
    """A C identifier for the name of one entry of `kdjsd.NULL_FLOWS`."""
    return re.sub(r"[^0-9A-Za-z]", "_", flow)


def step_symbol(flow: str) -> str:
    """C symbol of the step kernel of one entry of `kdjsd.NULL_FLOWS`."""
    return f"{STEP}_{flow_identifier(flow)}"


def controller_params(m: int) -> Layout:
    """The kernel's parameter vector for task dimension m (packed by nullimpact_controller.c)."""
    return Layout(
        (
            ("start", m),  # p_d(0) (m, base frame)
            ("direction", m),  # unit commanded direction v
            ("speed", 1),  # cruise speed (m/s)
            ("ramp_time", 1),  # quintic speed blend (s)
            ("kp", m),  # task stiffness diag (1/s^2)
            ("kd", m),  # task damping diag (1/s)
            ("kn", 1),  # null-velocity gain (1/s)
            ("kappa", 1),  # gradient-projection rate (0 for strategy none)
            ("threshold", 1),  # impact detection force (N)
            ("force_switch", 1),  # 1: u follows the sensed force (eq. 18)
            ("dt", 1),  # control period (s), for the null flows that use it
        )
    )


def memory_layout(m: int) -> Layout:
    """Controller memory between samples: index direction and first-impact flag."""
    return Layout((("u", m), ("impacted", 1)))


DIAG = Layout((("index", 1), ("cond_ja", 1), ("cond_linv", 1), ("force_norm", 1)))
"""Diagnostics of one step: m(q; u), the two condition numbers, ‖F‖."""


EXPORT_STABLE_MAX_JOINTS = 6
"""The export inlines each flow into one step kernel; the stable flow's inlined graph is too big
for gcc past 6 joints (`stable_kernels`), so larger arms export the paper's flow only."""


def exported_flows(arm) -> dict:
    """The flows the exported package carries, in the order of `kdjsd.NULL_FLOWS`."""
    flows = kdjsd.flows_for(arm)
    return flows if arm.n <= EXPORT_STABLE_MAX_JOINTS else {"paper": flows["paper"]}


def controller_functions(kit: ModelKit) -> dict[str, ca.Function]:
    """The kernels of the exported package keyed by C symbol: p(q), then one step kernel
    per null flow, in the order of `kdjsd.NULL_FLOWS` (the C code of the flow).

    `kit` is the robot's model family (`functions.model_kit`: planar arm or spatial chain);
    τ = M q̈* + h, plus the model's own g when it has gravity, as in the runtime's law.
    """
    arm, dec, m = kit.model, kit.dec, kit.m
    par_layout, mem_layout = controller_params(m), memory_layout(m)
    t = ca.SX.sym("t")
    force = ca.SX.sym("f", m)
    mem = ca.SX.sym("mem", mem_layout.size)
    par = ca.SX.sym("par", par_layout.size)
    p, z = par_layout.split(par), mem_layout.split(mem)
    u, impacted, fnorm = index_switch(force, z["u"], z["impacted"], p["threshold"], p["force_switch"])
    gains = kdjsd.Gains(kp=p["kp"], kd=p["kd"], kn=p["kn"], kappa=p["kappa"])
    p_d, pd_dot, pd_ddot = trajectory.desired(t, p["start"], p["direction"], p["speed"], p["ramp_time"])
    cond_ja, cond_linv = kdjsd.condition(dec.Ja), kdjsd.condition(arm.Linv)
    out = {FK: _function(FK, [arm.q], [arm.p], ["q"], ["p"])}
    for name, flow in exported_flows(arm).items():
        null = flow(arm, dec, u, p["kappa"], p["dt"])
        law = kdjsd.control_law(arm, dec, gains, u, p_d, pd_dot, pd_ddot, null)
        diag = ca.vertcat(null.index, cond_ja, cond_linv, fnorm)
        assert diag.shape[0] == DIAG.size
        out[step_symbol(name)] = _function(
            step_symbol(name),
            [arm.q, arm.qd, t, force, mem, par],
            [law.tau + arm.g if kit.gravity else law.tau, ca.vertcat(u, impacted), diag],
            ["q", "qd", "t", "f", "mem", "par"],
            ["tau", "mem_next", "diag"],
        )
    return out


def _function(name: str, ins: list, outs: list, in_names: list, out_names: list) -> ca.Function:
    """A dense SX function with common subexpressions eliminated."""
    return ca.Function(name, ins, [ca.densify(o) for o in ca.cse(list(outs))], in_names, out_names)

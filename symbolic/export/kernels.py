"""The exported controller as CasADi functions: the sensor, the eq. 18 switch, the control
law and the control delay.

Built from the symbolic definitions directly: the sensor and the switch are `sensing.sense`,
the law `kdjsd.decompose`/`kdjsd.control_law`, the control delay `sensing.actuate` (without
the drives' torque limit: a real robot's drive applies its own), so the step does exactly what
the simulator's period does between the true contact force and the torque that acts. The
wall, the torque limit and the integrator are not part of it: a real robot senses the force
and its drives saturate on their own.
"""

from __future__ import annotations

import re

import casadi as ca

from nullimpact.build.layouts import MAX_DELAY, PATH_STATE, SPEED_LIMIT_FIELDS, Layout
from nullimpact.errors import BuildError
from nullimpact.symbolic import kdjsd, pacing, sensing
from nullimpact.symbolic.functions import LAW_INPUTS, NULL_OUTPUTS, ModelKit, _null_outputs, split_mx
from nullimpact.symbolic.stable_kernels import kernel_names, stable_flow_function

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
    """The kernel's parameter vector for task dimension m (packed by nullimpact_controller.c).

    The sensor's fields carry the names of the runtime's theta (`layouts.theta_layout`), so
    `sensing.sense` and `sensing.actuate` read them from either."""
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
            ("trust_force", 1),  # N: u follows F/|F| only for a read |F| above this (>= threshold)
            ("noise_std", 1),  # N: σ scaling the unit-variance noise samples of the step
            ("bias", m),  # N: the sensor's constant offset per task axis
            ("lowpass", 3),  # (b0, b1, a1) of the first-order filter y = b0 x + b1 x' + a1 y' ((1, 0, 0): none)
            ("resolution", 1),  # N: quantisation step (0: none)
            ("sense_delay", 1),  # periods between the force's sample and the controller reading it
            ("control_delay", 1),  # periods between the torque computed and the torque out
            ("speed_cap", 1),  # 1: the null flows keep each joint under its velocity limit (no effect without limits)
            *SPEED_LIMIT_FIELDS,  # the approach's speed limit for a body region (symbolic/pacing.py)
        )
    )


def memory_layout(m: int, n: int) -> Layout:
    """Controller memory between samples, with the runtime's field names (`layouts.memory_layout`
    without t, which `ni_step` takes as an argument): index direction, first-impact flag, the
    filter's last input and output, the delay lines of the read force and of the torque (slot j:
    j + 1 periods old), the number of periods so far and the paced path's s, ṡ, s̈."""
    return Layout((("u", m), ("impacted", 1), ("sensor_in", m), ("sensor_out", m),
                   ("force_line", MAX_DELAY * m), ("torque_line", MAX_DELAY * n), ("periods", 1),
                   ("path", PATH_STATE)))


def diag_layout(m: int, n: int) -> Layout:
    """Diagnostics of one step: m(q; u), the two condition numbers, ‖F read‖, the force the
    switch read (after noise, filter, quantisation and the sensing delay) and the torque the law
    computed (which acts `control_delay` periods later)."""
    return Layout((("index", 1), ("cond_ja", 1), ("cond_linv", 1), ("force_norm", 1), ("force_read", m),
                   ("tau_law", n)))


def controller_functions(kit: ModelKit) -> dict[str, ca.Function]:
    """The kernels of the exported package keyed by C symbol: p(q), then one step kernel
    per null flow, in the order of `kdjsd.flows_for` (the C code of the flow).

    A step kernel is (q, q̇, t, F, w, mem, par) → (τ out, mem next, diag): F the true contact
    force (on a real robot the sensor's reading), w the period's unit-variance noise samples;
    τ out is the torque the law computed `control_delay` periods ago.

    `kit` is the robot's model family (`functions.model_kit`: planar arm or spatial chain);
    τ = M q̈* + h, plus the model's own g when it has gravity, as in the runtime's law. A flow
    that gives SX null terms is fused with the sensor, the law and the delay into one SX kernel
    (M, J and their factorisations computed once); a flow that is a CasADi Function (an MX
    function calling SX sub-kernels, say) is called from an MX step kernel between the sensor's
    and the law's.
    """
    arm, dec, n, m = kit.model, kit.dec, kit.n, kit.m
    t = ca.SX.sym("t")
    force, noise = ca.SX.sym("f", m), ca.SX.sym("noise", m)
    mem = ca.SX.sym("mem", memory_layout(m, n).size)
    par = ca.SX.sym("par", controller_params(m).size)
    z, p = memory_layout(m, n).split(mem), controller_params(m).split(par)
    s = sensing.sense(force, noise, z, p)
    out = {FK: _function(FK, [arm.q], [arm.p], ["q"], ["p"])}
    ins = [arm.q, arm.qd, t, force, noise, mem, par]
    for name, flow in kdjsd.flows_for(arm).items():  # the library's flows: null_flow exports as it runs
        symbol = step_symbol(name)
        kernel = flow_kernel(kit, name, flow)
        if kernel is not None:
            out[symbol] = _composed_step(kit, symbol, kernel)
            continue
        terms = flow(arm, dec, s.u, p["kappa"], p["dt"], p["speed_cap"])
        tau, cond_ja, cond_linv, path_next = _law(kit, t, s.u, p, z["path"], terms)
        applied, torque_line = sensing.actuate(tau, z, p, None)
        mem_next = _memory_next(s.u, s.impacted, s.sensor_in, s.sensor_out, s.force_line, torque_line, z["periods"],
                                path_next)
        out[symbol] = _function(symbol, ins, [applied, mem_next, _diag(terms.index, cond_ja, cond_linv, s.force, tau)],
                                STEP_INPUTS, STEP_OUTPUTS)
    return out


STEP_INPUTS = ["q", "qd", "t", "f", "noise", "mem", "par"]
STEP_OUTPUTS = ["tau", "mem_next", "diag"]


def flow_kernel(kit: ModelKit, name: str, flow) -> ca.Function | None:
    """The flow as a CasADi Function (q, q̇, u, κ, dt[, cap]) → NULL_OUTPUTS when it comes as one:
    a Function itself, or the stable flow, which the runtime's library builds as small SX
    kernels under an MX function (`stable_kernels`; inlined, it is ~342k operations for the
    Panda). None: a flow of SX null terms, which the caller fuses with the law."""
    if isinstance(flow, ca.Function):
        return flow
    if flow is kdjsd.stable_exact_null_terms:
        return stable_flow_function(kit.model, kit.dec, _function, _flow_name(name), _null_outputs, NULL_OUTPUTS)
    return None


def _flow_name(name: str) -> str:
    return f"{STEP}_null_{flow_identifier(name)}"


def cheap_kernels(flows: dict) -> list[str]:
    """Names of the stable flow's sub-kernels among `flows`: off the paper's hot path and large,
    so cgen compiles them as the runtime's library does (`large_kernels`: gcc time linear)."""
    return [k for name, flow in flows.items() if flow is kdjsd.stable_exact_null_terms for k in kernel_names(_flow_name(name))]


def _memory_next(u, impacted, sensor_in, sensor_out, force_line, torque_line, periods, path):
    """The memory after a step, in `memory_layout`'s order."""
    return ca.vertcat(u, impacted, sensor_in, sensor_out, force_line, torque_line, periods + 1, path)


def _law(kit: ModelKit, t, u, p: dict, path, null: kdjsd.NullTerms) -> tuple:
    """(τ, cond J_a, cond J M⁻¹Jᵀ, the paced path's next state) of the KD-JSD law with the flow's
    null terms `null`, on the path reference of `pacing.pace` (the nominal one when the speed
    limit is off), as the runtime's law."""
    arm, dec = kit.model, kit.dec
    gains = kdjsd.Gains(kp=p["kp"], kd=p["kd"], kn=p["kn"], kappa=p["kappa"])
    ref = pacing.pace(t, arm.Linv, path, p)
    law = kdjsd.control_law(arm, dec, gains, u, ref.p_d, ref.pd_dot, ref.pd_ddot, null)
    tau = law.tau + arm.g if kit.gravity else law.tau
    return tau, kdjsd.condition(dec.Ja), kdjsd.condition(arm.Linv), ref.path_next


def _diag(index, cond_ja, cond_linv, force_read, tau):
    diag = ca.vertcat(index, cond_ja, cond_linv, ca.norm_2(force_read), force_read, tau)
    assert diag.shape[0] == diag_layout(force_read.shape[0], tau.shape[0]).size
    return diag


def _composed_step(kit: ModelKit, symbol: str, flow: ca.Function) -> ca.Function:
    """MX step kernel: sensor and switch (SX) → the flow Function (q, qd, u, κ, dt[, cap]) → law
    and control delay (SX). A flow of five inputs has no speed cap.

    The flow's outputs are `functions.NULL_OUTPUTS`; the law reads the first LAW_INPUTS.
    CasADi's code generator emits the called functions as static C functions of ni_kernels.c
    that work in the caller's arg/res/iw/w arrays (sizes in ni_config.h).
    """
    arm, n, m = kit.model, kit.n, kit.m
    expected = [n, n, m, 1, 1, 1][:flow.n_in()]
    if flow.n_in() not in (5, 6) or [flow.nnz_in(i) for i in range(flow.n_in())] != expected \
            or flow.n_out() < LAW_INPUTS:
        raise BuildError(f"null flow kernel {flow.name()}: expected inputs (q, qd, u, kappa, dt[, cap]) of sizes "
                         f"{[n, n, m, 1, 1, 1]} and at least {LAW_INPUTS} outputs, got {flow}")
    mem_layout, par_layout = memory_layout(m, n), controller_params(m)
    force, noise = ca.SX.sym("f", m), ca.SX.sym("noise", m)
    mem, par = ca.SX.sym("mem", mem_layout.size), ca.SX.sym("par", par_layout.size)
    z, p = mem_layout.split(mem), par_layout.split(par)
    s = sensing.sense(force, noise, z, p)
    sense = _function(f"{symbol}_sense", [force, noise, mem, par],
                      [s.u, s.impacted, s.force, s.sensor_in, s.sensor_out, s.force_line],
                      ["f", "noise", "mem", "par"], ["u", "impacted", "f_read", "sensor_in", "sensor_out", "force_line"])
    sizes = [flow.nnz_out(i) for i in range(LAW_INPUTS)]
    null_in = [ca.SX.sym(name, size) for name, size in zip(NULL_OUTPUTS[:LAW_INPUTS], sizes, strict=False)]
    nu, nu_d, nu_d_dot, zhat_dot_qd, index, track_a, track_b, basis_free = null_in
    null = kdjsd.NullTerms(nu=nu, nu_d=nu_d, nu_d_dot=nu_d_dot, Zhat_dot_qd=zhat_dot_qd, index=index, grad=None,
                           tracking=(track_a, track_b), basis_free=basis_free)
    t, u_sym, path = ca.SX.sym("t"), ca.SX.sym("u", m), ca.SX.sym("path", PATH_STATE)
    tau, cond_ja, cond_linv, path_next = _law(kit, t, u_sym, p, path, null)
    law = _function(f"{symbol}_law", [arm.q, arm.qd, t, u_sym, par, path, *null_in], [tau, cond_ja, cond_linv, path_next],
                    ["q", "qd", "t", "u", "par", "path", *NULL_OUTPUTS[:LAW_INPUTS]],
                    ["tau", "cond_ja", "cond_linv", "path_next"])
    tau_sym = ca.SX.sym("tau", n)
    applied, torque_line = sensing.actuate(tau_sym, z, p, None)
    actuate = _function(f"{symbol}_actuate", [tau_sym, mem, par], [applied, torque_line], ["tau", "mem", "par"],
                        ["tau_applied", "torque_line"])
    q, qd, t_mx = ca.MX.sym("q", n), ca.MX.sym("qd", n), ca.MX.sym("t")
    f_mx, w_mx, mem_mx = ca.MX.sym("f", m), ca.MX.sym("noise", m), ca.MX.sym("mem", mem_layout.size)
    par_mx = ca.MX.sym("par", par_layout.size)
    pm, zm = split_mx(par_layout, par_mx), split_mx(mem_layout, mem_mx)
    u_mx, impacted_mx, f_read, sensor_in, sensor_out, force_line = sense(f_mx, w_mx, mem_mx, par_mx)
    res = flow(q, qd, u_mx, pm["kappa"], pm["dt"], *([pm["speed_cap"]] if flow.n_in() == 6 else []))
    tau_mx, cja, clinv, path_next_mx = law(q, qd, t_mx, u_mx, par_mx, zm["path"], *res[:LAW_INPUTS])
    applied_mx, torque_line_mx = actuate(tau_mx, mem_mx, par_mx)
    mem_next = _memory_next(u_mx, impacted_mx, sensor_in, sensor_out, force_line, torque_line_mx, zm["periods"],
                            path_next_mx)
    return ca.Function(symbol, [q, qd, t_mx, f_mx, w_mx, mem_mx, par_mx],
                       [applied_mx, mem_next, _diag(res[4], cja, clinv, f_read, tau_mx)],
                       STEP_INPUTS, STEP_OUTPUTS)


def _function(name: str, ins: list, outs: list, in_names: list, out_names: list) -> ca.Function:
    """A dense SX function with common subexpressions eliminated."""
    return ca.Function(name, ins, [ca.densify(o) for o in ca.cse(list(outs))], in_names, out_names)

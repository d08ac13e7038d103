"""The exported controller as CasADi functions: sensing, the eq. 18 switch, the control law.

Built from the symbolic control law (`kdjsd.decompose`, `kdjsd.control_law`) directly, so
the export follows the model rather than the simulator's fused period. The wall and the
integrator are not part of it: a real robot senses the force instead.
"""

from __future__ import annotations

import re

import casadi as ca

from nullimpact.build.layouts import Layout
from nullimpact.errors import BuildError
from nullimpact.symbolic import kdjsd, trajectory
from nullimpact.symbolic.functions import LAW_INPUTS, NULL_OUTPUTS, ModelKit, _null_outputs, split_mx
from nullimpact.symbolic.sensing import index_switch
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


def controller_functions(kit: ModelKit) -> dict[str, ca.Function]:
    """The kernels of the exported package keyed by C symbol: p(q), then one step kernel
    per null flow, in the order of `kdjsd.flows_for` (the C code of the flow).

    `kit` is the robot's model family (`functions.model_kit`: planar arm or spatial chain);
    τ = M q̈* + h, plus the model's own g when it has gravity, as in the runtime's law. A flow
    that gives SX null terms is fused with the law into one SX kernel (M, J and their
    factorisations computed once); a flow that is a CasADi Function (an MX function calling
    SX sub-kernels, say) is called from an MX step kernel between the switch and the law.
    """
    arm, dec, m = kit.model, kit.dec, kit.m
    t = ca.SX.sym("t")
    force = ca.SX.sym("f", m)
    mem = ca.SX.sym("mem", memory_layout(m).size)
    par = ca.SX.sym("par", controller_params(m).size)
    p = controller_params(m).split(par)
    u, impacted, fnorm = _switch(force, mem, p)
    out = {FK: _function(FK, [arm.q], [arm.p], ["q"], ["p"])}
    ins, in_names = [arm.q, arm.qd, t, force, mem, par], ["q", "qd", "t", "f", "mem", "par"]
    for name, flow in kdjsd.flows_for(arm).items():  # the library's flows: null_flow exports as it runs
        symbol = step_symbol(name)
        kernel = flow_kernel(kit, name, flow)
        if kernel is not None:
            out[symbol] = _composed_step(kit, symbol, kernel)
            continue
        terms = flow(arm, dec, u, p["kappa"], p["dt"])
        tau, cond_ja, cond_linv = _law(kit, t, u, p, terms)
        out[symbol] = _function(symbol, ins, [tau, ca.vertcat(u, impacted), _diag(terms.index, cond_ja, cond_linv, fnorm)],
                                in_names, STEP_OUTPUTS)
    return out


STEP_OUTPUTS = ["tau", "mem_next", "diag"]


def flow_kernel(kit: ModelKit, name: str, flow) -> ca.Function | None:
    """The flow as a CasADi Function (q, q̇, u, κ, dt) → NULL_OUTPUTS when it comes as one:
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


def _switch(force, mem, p: dict) -> tuple:
    """(u, impacted, ‖F‖) after the eq. 18 switch on the sample's force."""
    z = memory_layout(force.shape[0]).split(mem)
    return index_switch(force, z["u"], z["impacted"], p["threshold"], p["force_switch"])


def _law(kit: ModelKit, t, u, p: dict, null: kdjsd.NullTerms) -> tuple:
    """(τ, cond J_a, cond J M⁻¹Jᵀ) of the KD-JSD law with the flow's null terms `null`."""
    arm, dec = kit.model, kit.dec
    gains = kdjsd.Gains(kp=p["kp"], kd=p["kd"], kn=p["kn"], kappa=p["kappa"])
    p_d, pd_dot, pd_ddot = trajectory.desired(t, p["start"], p["direction"], p["speed"], p["ramp_time"])
    law = kdjsd.control_law(arm, dec, gains, u, p_d, pd_dot, pd_ddot, null)
    tau = law.tau + arm.g if kit.gravity else law.tau
    return tau, kdjsd.condition(dec.Ja), kdjsd.condition(arm.Linv)


def _diag(index, cond_ja, cond_linv, fnorm):
    diag = ca.vertcat(index, cond_ja, cond_linv, fnorm)
    assert diag.shape[0] == DIAG.size
    return diag


def _composed_step(kit: ModelKit, symbol: str, flow: ca.Function) -> ca.Function:
    """MX step kernel: switch (SX) → the flow Function (q, qd, u, κ, dt) → law (SX).

    The flow's outputs are `functions.NULL_OUTPUTS`; the law reads the first LAW_INPUTS.
    CasADi's code generator emits the called functions as static C functions of ni_kernels.c
    that work in the caller's arg/res/iw/w arrays (sizes in ni_config.h).
    """
    arm, n, m = kit.model, kit.n, kit.m
    expected = [n, n, m, 1, 1]
    if flow.n_in() != 5 or [flow.nnz_in(i) for i in range(5)] != expected or flow.n_out() < LAW_INPUTS:
        raise BuildError(f"null flow kernel {flow.name()}: expected inputs (q, qd, u, kappa, dt) of sizes {expected} "
                         f"and at least {LAW_INPUTS} outputs, got {flow}")
    t, force = ca.SX.sym("t"), ca.SX.sym("f", m)
    mem, par = ca.SX.sym("mem", memory_layout(m).size), ca.SX.sym("par", controller_params(m).size)
    p = controller_params(m).split(par)
    u, impacted, fnorm = _switch(force, mem, p)
    switch = _function(f"{symbol}_switch", [force, mem, par], [u, impacted, fnorm], ["f", "mem", "par"],
                       ["u", "impacted", "force_norm"])
    sizes = [flow.nnz_out(i) for i in range(LAW_INPUTS)]
    null_in = [ca.SX.sym(name, size) for name, size in zip(NULL_OUTPUTS[:LAW_INPUTS], sizes, strict=False)]
    nu, nu_d, nu_d_dot, zhat_dot_qd, index, track_a, track_b, basis_free = null_in
    null = kdjsd.NullTerms(nu=nu, nu_d=nu_d, nu_d_dot=nu_d_dot, Zhat_dot_qd=zhat_dot_qd, index=index, grad=None,
                           tracking=(track_a, track_b), basis_free=basis_free)
    u_sym = ca.SX.sym("u", m)
    tau, cond_ja, cond_linv = _law(kit, t, u_sym, p, null)
    law = _function(f"{symbol}_law", [arm.q, arm.qd, t, u_sym, par, *null_in], [tau, cond_ja, cond_linv],
                    ["q", "qd", "t", "u", "par", *NULL_OUTPUTS[:LAW_INPUTS]], ["tau", "cond_ja", "cond_linv"])
    q, qd, t_mx = ca.MX.sym("q", n), ca.MX.sym("qd", n), ca.MX.sym("t")
    f_mx, mem_mx = ca.MX.sym("f", m), ca.MX.sym("mem", memory_layout(m).size)
    par_mx = ca.MX.sym("par", controller_params(m).size)
    pm = split_mx(controller_params(m), par_mx)
    u_mx, impacted_mx, fnorm_mx = switch(f_mx, mem_mx, par_mx)
    res = flow(q, qd, u_mx, pm["kappa"], pm["dt"])
    tau_mx, cja, clinv = law(q, qd, t_mx, u_mx, par_mx, *res[:LAW_INPUTS])
    return ca.Function(symbol, [q, qd, t_mx, f_mx, mem_mx, par_mx],
                       [tau_mx, ca.vertcat(u_mx, impacted_mx), _diag(res[4], cja, clinv, fnorm_mx)],
                       ["q", "qd", "t", "f", "mem", "par"], STEP_OUTPUTS)


def _function(name: str, ins: list, outs: list, in_names: list, out_names: list) -> ca.Function:
    """A dense SX function with common subexpressions eliminated."""
    return ca.Function(name, ins, [ca.densify(o) for o in ca.cse(list(outs))], in_names, out_names)

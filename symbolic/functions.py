"""The function set that gets generated: every quantity the runtime and tests call.

Each function is a CasADi Function named `<prefix>_<name>`, so the C symbols of two
libraries never clash in one process. The hot path is split into small SX kernels,
each generated once, and thin MX functions that call them (the calls stay calls in C):

- `null_<flow>` (one per `kdjsd.NULL_FLOWS` entry): index, ν, ν_d and the exact ν̇_d, Ẑ̇q̇;
- `control_law`: task PD + null velocity loop → τ and the control-log row, given the null terms;
- `contact_force`: the wall force at the sample;
- `rk4_step`: one RK4 substep with τ held: four articulated-body forward dynamics, the log row;
- `control` (MX) = selected null kernel + `control_law`; `rk4_period` (MX) = a loop of
  `rk4_step`; `period` (MX) = sense, switch (eq. 18), control, integrate; `chunk` = K periods.

So the C grows with one copy of each kernel, not with substeps × stages, and gcc's time
does not depend on the number of substeps.
"""

from __future__ import annotations

import casadi as ca

from . import contact, kdjsd, trajectory
from .arm import ArmExpressions, articulated_body, build_arm, chain_motion, impact_index, kinetic_energy
from .manifest import BuildOptions
from .params import MEMORY, THETA, control_layout, substep_layout
from .robot import RobotSpec


def _gains(th: dict) -> kdjsd.Gains:
    return kdjsd.Gains(kp=th["kp"], kd=th["kd"], kn=th["kn"], kappa=th["kappa"])


def _wall(p: ca.SX, pdot: ca.SX, th: dict) -> ca.SX:
    return contact.wall_force(
        p, pdot, th["wall_point"], th["wall_normal"], th["wall_stiffness"], th["wall_damping"]
    )


def _null_outputs(null: kdjsd.NullTerms, n: int) -> list[ca.SX]:
    zero = ca.SX.zeros(n)
    a, b = null.tracking if null.tracking is not None else (zero, zero)
    basis_free = [a, b, ca.SX(null.basis_free)]
    extra = ([null.flow, null.flow_dot, null.rate_bound, null.scale] if null.flow is not None
             else [zero, zero, ca.SX(0.0), ca.SX(1.0)])
    return [null.nu, null.nu_d, null.nu_d_dot, null.Zhat_dot_qd, null.index, *basis_free, *extra]


NULL_OUTPUTS = ["nu", "nu_d", "nu_d_dot", "zhat_dot_qd", "index", "track_a", "track_b", "basis_free",
                "flow", "flow_dot", "rate_bound", "scale"]
"""Outputs of every null-flow kernel, in order (the inputs are q, qd, u, kappa, dt). The first
eight feed `control_law`; a basis-free flow (the stable one) tracks V with a + K_n b, and
reports V, V̇, its rate bound ρ̄ and scale s (zeros and s = 1 for the paper's flow)."""

LAW_INPUTS = 8


def build_functions(spec: RobotSpec, options: BuildOptions, prefix: str) -> dict[str, ca.Function]:
    """All generated functions for `spec`, keyed by their short name (kernels first)."""
    n = spec.n
    arm = build_arm(spec)
    dec = kdjsd.decompose(arm)
    q, qd = arm.q, arm.qd
    u = ca.SX.sym("u", 2)
    t = ca.SX.sym("t")
    tau = ca.SX.sym("tau", n)
    theta = ca.SX.sym("theta", THETA.size)
    kappa = ca.SX.sym("kappa")
    dt = ca.SX.sym("dt")
    th = THETA.split(theta)

    def fn(name, ins, outs, in_names, out_names):
        return _function(f"{prefix}_{name}", ins, outs, in_names, out_names)

    out: dict[str, ca.Function] = {}
    out["fk"] = fn("fk", [q], [arm.p], ["q"], ["p"])
    out["jacobian"] = fn("jacobian", [q], [arm.J], ["q"], ["J"])
    out["jdot_qd"] = fn("jdot_qd", [q, qd], [arm.Jdot_qd], ["q", "qd"], ["jdot_qd"])
    out["mass_matrix"] = fn("mass_matrix", [q], [arm.M], ["q"], ["M"])
    out["bias"] = fn("bias", [q, qd], [arm.h], ["q", "qd"], ["h"])
    out["kinetic_energy"] = fn("kinetic_energy", [q, qd], [kinetic_energy(arm)], ["q", "qd"], ["T"])
    out["inverse_task_inertia"] = fn("inverse_task_inertia", [q], [arm.Linv], ["q"], ["Linv"])
    index = impact_index(arm, u)
    out["index"] = fn("index", [q, u], [index], ["q", "u"], ["m"])
    out["index_gradient"] = fn(
        "index_gradient", [q, u], [ca.gradient(index, q)], ["q", "u"], ["grad"]
    )
    out["kdjsd"] = fn(
        "kdjsd",
        [q],
        [dec.Z, dec.Jsharp, dec.Zhat, kdjsd.cond2(dec.Ja), kdjsd.cond2(arm.Linv)],
        ["q"],
        ["Z", "Jsharp", "Zhat", "cond_ja", "cond_linv"],
    )
    flows = []
    for name, flow in kdjsd.NULL_FLOWS.items():
        kernel = fn(
            f"null_{name}",
            [q, qd, u, kappa, dt],
            _null_outputs(flow(arm, dec, u, kappa, dt), n),
            ["q", "qd", "u", "kappa", "dt"],
            NULL_OUTPUTS,
        )
        out[f"null_{name}"] = kernel
        flows.append(kernel)
    out["null_terms"] = _null_terms(out["null_paper"], n, prefix)
    out["null_terms_stable"] = _null_terms_stable(out["null_stable"], n, prefix)
    p_d, pd_dot, pd_ddot = trajectory.desired(
        t, th["start"], th["direction"], th["speed"], th["ramp_time"]
    )
    out["desired"] = fn(
        "desired", [t, theta], [p_d, pd_dot, pd_ddot], ["t", "theta"], ["p_d", "pd_dot", "pd_ddot"]
    )
    motion = chain_motion(spec, q, qd)
    force = _wall(motion.p, motion.pdot, th)
    out["contact_force"] = fn("contact_force", [q, qd, theta], [force], ["q", "qd", "theta"], ["F"])
    qdd = articulated_body(spec, motion, qd, tau, force)
    out["forward_dynamics"] = fn(
        "forward_dynamics", [q, qd, tau, theta], [qdd], ["q", "qd", "tau", "theta"], ["qdd"]
    )
    out["control_law"] = _control_law(arm, dec, th, theta, u, t, n, prefix)
    out["rk4_step"] = _rk4_step(spec, n, options.substeps, prefix)
    out["control"] = _control(out["control_law"], flows, n, prefix)
    out["rk4_period"] = _rk4_period(out["rk4_step"], n, options.substeps, prefix)
    out["period"] = _period(out, n, prefix)
    out["chunk"] = _chunk(out["period"], n, options.chunk, prefix)
    return out


def _function(name, ins, outs, in_names, out_names) -> ca.Function:
    """An SX Function with common subexpressions eliminated (about 25% fewer operations).

    Outputs are densified: structural zeros (e.g. the identity block of Z for n >= 4)
    would otherwise make the C layout sparse, and the runtime's buffers are dense.
    """
    return ca.Function(name, ins, [ca.densify(o) for o in ca.cse(list(outs))], in_names, out_names)


def _null_terms(kernel: ca.Function, n: int, prefix: str) -> ca.Function:
    """The paper flow's null terms with the analysis API's inputs (q, qd, u, kappa)."""
    q, qd, u, kappa = ca.MX.sym("q", n), ca.MX.sym("qd", n), ca.MX.sym("u", 2), ca.MX.sym("kappa")
    res = kernel(q, qd, u, kappa, 0)
    return ca.Function(
        f"{prefix}_null_terms", [q, qd, u, kappa], res[:4], ["q", "qd", "u", "kappa"], NULL_OUTPUTS[:4]
    )


def _null_terms_stable(kernel: ca.Function, n: int, prefix: str) -> ca.Function:
    """The stable flow's terms for analysis: (q, qd, u, kappa, dt) → ν, ν_d, ν̇_d, Ẑ̇q̇, V, V̇, ρ̄, s."""
    ins = [ca.MX.sym("q", n), ca.MX.sym("qd", n), ca.MX.sym("u", 2), ca.MX.sym("kappa"), ca.MX.sym("dt")]
    res = kernel(*ins)
    keep = [0, 1, 2, 3, 8, 9, 10, 11]
    return ca.Function(f"{prefix}_null_terms_stable", ins, [res[i] for i in keep],
                       ["q", "qd", "u", "kappa", "dt"], [NULL_OUTPUTS[i] for i in keep])


def _control_law(arm: ArmExpressions, dec, th: dict, theta, u, t, n: int, prefix: str) -> ca.Function:
    """Kernel: τ and the control-log row from the state, the path and a flow's null terms."""
    r = n - 2
    sizes = (r, r, r, r, 1, n, n, 1)
    null_in = [ca.SX.sym(name, size) for name, size in zip(NULL_OUTPUTS[:LAW_INPUTS], sizes)]
    nu, nu_d, nu_d_dot, zhat_dot_qd, index, track_a, track_b, basis_free = null_in
    null = kdjsd.NullTerms(nu=nu, nu_d=nu_d, nu_d_dot=nu_d_dot, Zhat_dot_qd=zhat_dot_qd, index=index, grad=None,
                           tracking=(track_a, track_b), basis_free=basis_free)
    p_d, pd_dot, pd_ddot = trajectory.desired(t, th["start"], th["direction"], th["speed"], th["ramp_time"])
    law = kdjsd.control_law(arm, dec, _gains(th), u, p_d, pd_dot, pd_ddot, null)
    ctrl_row = ca.vertcat(law.tau, u, index, nu, nu_d, kdjsd.cond2(dec.Ja), kdjsd.cond2(arm.Linv))
    assert ctrl_row.shape[0] == control_layout(n).size
    return _function(
        f"{prefix}_control_law",
        [arm.q, arm.qd, t, u, theta, *null_in],
        [law.tau, ctrl_row],
        ["q", "qd", "t", "u", "theta", *NULL_OUTPUTS[:LAW_INPUTS]],
        ["tau", "log_ctrl"],
    )


def _control(law: ca.Function, flows: list[ca.Function], n: int, prefix: str) -> ca.Function:
    """MX: the null kernel that theta's `null_flow` selects (only that one runs), then the law."""
    q, qd, t, u = ca.MX.sym("q", n), ca.MX.sym("qd", n), ca.MX.sym("t"), ca.MX.sym("u", 2)
    theta = ca.MX.sym("theta", THETA.size)
    th = THETA.split(theta)
    if len(flows) == 1:
        select = flows[0]
    else:  # a C switch on the code; codes past the last select the last flow
        select = ca.Function.conditional(f"{prefix}_null_flow", flows[:-1], flows[-1])
    args = [q, qd, u, th["kappa"], th["dt"]]
    null = select(th["null_flow"], *args) if len(flows) > 1 else select(*args)
    tau, row = law(q, qd, t, u, theta, *null[:LAW_INPUTS])
    return ca.Function(
        f"{prefix}_control", [q, qd, t, u, theta], [tau, row], ["q", "qd", "t", "u", "theta"], ["tau", "log_ctrl"]
    )


def _rk4_step(spec: RobotSpec, n: int, substeps: int, prefix: str) -> ca.Function:
    """Kernel: one RK4 substep with τ held (x = [q; qd]) and the log row at its start.

    The four stages inline the articulated-body forward dynamics (O(n) each); the log
    row's tip position and wall force share the first stage's kinematics.
    """
    x0 = ca.SX.sym("x", 2 * n)
    tau = ca.SX.sym("tau", n)
    t = ca.SX.sym("t")
    theta = ca.SX.sym("theta", THETA.size)
    th = THETA.split(theta)
    h = th["dt"] / substeps

    def rhs(x):
        q, qd = x[:n], x[n:]
        motion = chain_motion(spec, q, qd)
        force = _wall(motion.p, motion.pdot, th)
        return ca.vertcat(qd, articulated_body(spec, motion, qd, tau, force)), motion.p, force

    k1, p, force = rhs(x0)
    k2 = rhs(x0 + 0.5 * h * k1)[0]
    k3 = rhs(x0 + 0.5 * h * k2)[0]
    k4 = rhs(x0 + h * k3)[0]
    x = x0 + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    p_d = trajectory.desired(t, th["start"], th["direction"], th["speed"], th["ramp_time"])[0]
    row = ca.vertcat(x0, p, p_d, force)
    assert row.shape[0] == substep_layout(n).size
    return _function(
        f"{prefix}_rk4_step", [x0, tau, t, theta], [x, row], ["x", "tau", "t", "theta"], ["x_next", "log_sub"]
    )


def _rk4_period(step: ca.Function, n: int, substeps: int, prefix: str) -> ca.Function:
    """MX: `substeps` calls of `rk4_step` in a C loop; substep j starts at t + j·dt/substeps."""
    x0 = ca.MX.sym("x", 2 * n)
    tau = ca.MX.sym("tau", n)
    t0 = ca.MX.sym("t")
    theta = ca.MX.sym("theta", THETA.size)
    h = THETA.split(theta)["dt"] / substeps
    times = t0 + ca.DM(range(substeps)).T * h
    loop = step.mapaccum(f"{prefix}_rk4_loop", substeps, [0], [0])
    xs, rows = loop(x0, ca.repmat(tau, 1, substeps), times, ca.repmat(theta, 1, substeps))
    return ca.Function(
        f"{prefix}_rk4_period",
        [x0, tau, t0, theta],
        [xs[:, -1], rows],
        ["x", "tau", "t", "theta"],
        ["x_next", "log_sub"],
    )


def _period(f: dict[str, ca.Function], n: int, prefix: str) -> ca.Function:
    """MX: sense, switch the index direction (eq. 18), control, integrate one period."""
    x = ca.MX.sym("x", 2 * n)
    z = ca.MX.sym("z", MEMORY.size)
    theta = ca.MX.sym("theta", THETA.size)
    th = THETA.split(theta)
    mem = MEMORY.split(z)
    q, qd, t = x[:n], x[n:], mem["t"]
    force = f["contact_force"](q, qd, theta)
    fnorm = ca.norm_2(force)
    hit = fnorm > th["threshold"]
    switch = ca.logic_and(hit, th["force_switch"] > 0.5)
    u = ca.if_else(switch, force / ca.fmax(fnorm, 1e-300), mem["u"])
    impacted = ca.fmax(mem["impacted"], hit)
    tau, ctrl_row = f["control"](q, qd, t, u, theta)
    x_next, log_sub = f["rk4_period"](x, tau, t, theta)
    z_next = ca.vertcat(u, impacted, t + th["dt"])
    return ca.Function(
        f"{prefix}_period",
        [x, z, theta],
        [x_next, z_next, log_sub, ctrl_row],
        ["x", "z", "theta"],
        ["x_next", "z_next", "log_sub", "log_ctrl"],
    )


def _chunk(period: ca.Function, n: int, k: int, prefix: str) -> ca.Function:
    """K periods in one call: states after each period plus the stacked logs."""
    acc = period.mapaccum(f"{prefix}_chunk_acc", k, [0, 1], [0, 1])
    x = ca.MX.sym("x", 2 * n)
    z = ca.MX.sym("z", MEMORY.size)
    theta = ca.MX.sym("theta", THETA.size)
    xs, zs, log_sub, log_ctrl = acc(x, z, ca.repmat(theta, 1, k))
    return ca.Function(
        f"{prefix}_chunk",
        [x, z, theta],
        [xs, zs, log_sub, log_ctrl],
        ["x", "z", "theta"],
        ["xs", "zs", "log_sub", "log_ctrl"],
    )

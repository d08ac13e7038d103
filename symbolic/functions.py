"""The function set that gets generated: every quantity the runtime and tests call.

Each function is a CasADi SX Function named `<prefix>_<name>`, so the C symbols
of two libraries never clash in one process. `period` is the hot call: control
at the sample, torque held (zero-order hold), N RK4 substeps with per-substep
logging; `chunk` runs K periods in one C call.
"""

from __future__ import annotations

import casadi as ca

from . import contact, kdjsd, trajectory
from .manifest import BuildOptions
from .arm import ArmExpressions, build_arm, impact_index, kinetic_energy
from .params import MEMORY, THETA, control_layout, substep_layout
from .robot import RobotSpec

def _wall_and_gains(theta: ca.SX):
    th = THETA.split(theta)
    gains = kdjsd.Gains(kp=th["kp"], kd=th["kd"], kn=th["kn"], kappa=th["kappa"],
                        null_flow=th["null_flow"], dt=th["dt"])
    return th, gains


def _force(arm: ArmExpressions, th: dict) -> ca.SX:
    return contact.wall_force(
        arm.p,
        arm.J @ arm.qd,
        th["wall_point"],
        th["wall_normal"],
        th["wall_stiffness"],
        th["wall_damping"],
    )


def build_functions(spec: RobotSpec, options: BuildOptions, prefix: str) -> dict[str, ca.Function]:
    """All generated functions for `spec`, keyed by their short name."""
    n = spec.n
    arm = build_arm(spec)
    dec = kdjsd.decompose(arm)
    q, qd = arm.q, arm.qd
    u = ca.SX.sym("u", 2)
    t = ca.SX.sym("t")
    tau = ca.SX.sym("tau", n)
    theta = ca.SX.sym("theta", THETA.size)
    kappa = ca.SX.sym("kappa")
    th, gains = _wall_and_gains(theta)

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
    null = kdjsd.null_terms(arm, dec, u, kappa)
    out["null_terms"] = fn(
        "null_terms",
        [q, qd, u, kappa],
        [null.nu, null.nu_d, null.nu_d_dot, null.Zhat_dot_qd],
        ["q", "qd", "u", "kappa"],
        ["nu", "nu_d", "nu_d_dot", "zhat_dot_qd"],
    )
    dt = ca.SX.sym("dt")
    stable = kdjsd.stable_null_terms(arm, dec, u, kappa, dt)
    out["null_terms_stable"] = fn(
        "null_terms_stable",
        [q, qd, u, kappa, dt],
        [stable.nu, stable.nu_d, stable.nu_d_dot, stable.Zhat_dot_qd, stable.flow, stable.flow_dot,
         stable.rate_bound, stable.scale],
        ["q", "qd", "u", "kappa", "dt"],
        ["nu", "nu_d", "nu_d_dot", "zhat_dot_qd", "flow", "flow_dot", "rate_bound", "scale"],
    )
    p_d, pd_dot, pd_ddot = trajectory.desired(
        t, th["start"], th["direction"], th["speed"], th["ramp_time"]
    )
    out["desired"] = fn(
        "desired", [t, theta], [p_d, pd_dot, pd_ddot], ["t", "theta"], ["p_d", "pd_dot", "pd_ddot"]
    )
    force = _force(arm, th)
    out["contact_force"] = fn("contact_force", [q, qd, theta], [force], ["q", "qd", "theta"], ["F"])
    qdd = ca.solve(arm.M, tau + arm.J.T @ force - arm.h)
    out["forward_dynamics"] = fn(
        "forward_dynamics", [q, qd, tau, theta], [qdd], ["q", "qd", "tau", "theta"], ["qdd"]
    )
    law = kdjsd.control_law(arm, dec, gains, u, p_d, pd_dot, pd_ddot)
    ctrl_row = ca.vertcat(
        law.tau,
        u,
        law.null.index,
        law.null.nu,
        law.null.nu_d,
        kdjsd.cond2(dec.Ja),
        kdjsd.cond2(arm.Linv),
    )
    assert ctrl_row.shape[0] == control_layout(n).size
    out["control"] = fn(
        "control", [q, qd, t, u, theta], [law.tau, ctrl_row], ["q", "qd", "t", "u", "theta"],
        ["tau", "log_ctrl"],
    )
    out["rk4_period"] = _rk4_period(out, n, options.substeps, prefix)
    out["period"] = _period(out, n, options.substeps, prefix)
    out["chunk"] = _chunk(out["period"], n, options.chunk, prefix)
    return out


def _function(name, ins, outs, in_names, out_names) -> ca.Function:
    """An SX Function with common subexpressions eliminated (about 25% fewer operations).

    Outputs are densified: structural zeros (e.g. the identity block of Z for n >= 4)
    would otherwise make the C layout sparse, and the runtime's buffers are dense.
    """
    return ca.Function(name, ins, [ca.densify(o) for o in ca.cse(list(outs))], in_names, out_names)


def _substep_row(f: dict[str, ca.Function], q, qd, t, theta) -> ca.SX:
    p_d = f["desired"](t, theta)[0]
    return ca.vertcat(q, qd, f["fk"](q), p_d, f["contact_force"](q, qd, theta))


def _rk4_period(f: dict[str, ca.Function], n: int, substeps: int, prefix: str) -> ca.Function:
    """One control period: `substeps` RK4 steps with the torque held (x = [q; qd])."""
    x0 = ca.SX.sym("x", 2 * n)
    tau = ca.SX.sym("tau", n)
    t0 = ca.SX.sym("t")
    theta = ca.SX.sym("theta", THETA.size)
    h = THETA.split(theta)["dt"] / substeps
    fd = f["forward_dynamics"]

    def rhs(x):
        return ca.vertcat(x[n:], fd(x[:n], x[n:], tau, theta))

    x, rows = x0, []
    for j in range(substeps):
        rows.append(_substep_row(f, x[:n], x[n:], t0 + j * h, theta))
        k1 = rhs(x)
        k2 = rhs(x + 0.5 * h * k1)
        k3 = rhs(x + 0.5 * h * k2)
        k4 = rhs(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert rows[0].shape[0] == substep_layout(n).size
    return _function(
        f"{prefix}_rk4_period",
        [x0, tau, t0, theta],
        [x, ca.horzcat(*rows)],
        ["x", "tau", "t", "theta"],
        ["x_next", "log_sub"],
    )


def _period(f: dict[str, ca.Function], n: int, substeps: int, prefix: str) -> ca.Function:
    """Sense, switch the index direction (eq. 18), control, integrate one period."""
    x = ca.SX.sym("x", 2 * n)
    z = ca.SX.sym("z", MEMORY.size)
    theta = ca.SX.sym("theta", THETA.size)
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
    return _function(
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

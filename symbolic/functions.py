"""The function set that gets generated: every quantity the runtime and tests call.

Each function is a CasADi Function named `<prefix>_<name>`, so the C symbols of two
libraries never clash in one process. The hot path is split into small SX kernels,
each generated once, and thin MX functions that call them (the calls stay calls in C):

- `null_<flow>` (one per `kdjsd.NULL_FLOWS` entry): index, ν, ν_d and the exact ν̇_d, Ẑ̇q̇;
- `control_law`: task PD + null velocity loop → τ and the control-log row, given the null terms;
- `contact_force`: the wall force at the sample; `wall_law`: the same law on a point (p, ṗ);
- `rk4_step`: one RK4 substep with τ held: four forward dynamics, the log row;
- `sense` and `actuate`: the sensor, the eq. 18 switch, the control delay and the torque limit
  (sensing.py), which `period` inlines and the MuJoCo plant calls;
- `control` (MX) = the control of the flow theta selects: one fused SX kernel of its null
  terms and the law (`control_<flow>`: the spatial flows, the planar paper flow up to
  `FUSED_PLANAR_UP_TO` links), or its null kernel, then `control_law`; `rk4_period` (MX) = `substeps`
  calls of `rk4_step`; `period` (MX) = sense, switch (eq. 18), control, actuate, integrate; `chunk` = K
  periods, with the sensor's noise samples of each period as an input.

So the C grows with one copy of each kernel, not with substeps × stages, and gcc's time
does not depend on the number of substeps.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, cast

import casadi as ca

from nullimpact.build.key import BuildOptions
from nullimpact.build.layouts import (
    ARC_STATE,
    PARTNER_STATE,
    PATH_STATE,
    Layout,
    control_layout,
    memory_layout,
    substep_layout,
    theta_layout,
)
from nullimpact.description.planar import RobotSpec
from nullimpact.description.robot import Robot
from nullimpact.description.urdf_chain import SpatialChain
from nullimpact.symbolic import contact, kdjsd, pacing, sensing, trajectory
from nullimpact.symbolic.models.interface import ModelExpressions, kinetic_energy
from nullimpact.symbolic.models.planar import build_arm, impact_index, planar_plant
from nullimpact.symbolic.models.spatial import body_points, build_spatial
from nullimpact.symbolic.models.spatial_aba import plant_dynamics
from nullimpact.symbolic.stable_kernels import stable_flow_function
from nullimpact.vocab import NullFlow, RobotKind, flow_analysis, flow_kernel


def _gains(th: dict) -> kdjsd.Gains:
    return kdjsd.Gains(kp=th["kp"], kd=th["kd"], kn=th["kn"], kappa=th["kappa"])


def _wall(p: ca.SX, pdot: ca.SX, th: dict) -> ca.SX:
    return contact.wall_force(p, pdot, th["wall_point"], th["wall_normal"], contact.WallLaw.from_theta(th))


NO_PARTNER = ca.SX.zeros(2)
"""The contact partner at rest where it started: the fixed wall's (d, ḋ)."""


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

STABLE_ANALYSIS_OUTPUTS = ("nu", "nu_d", "nu_d_dot", "zhat_dot_qd", "flow", "flow_dot", "rate_bound", "scale")
"""What `null_terms_stable` (the analysis API) returns of a stable-flow kernel, by name."""



@dataclass(frozen=True)
class ModelKit:
    """What the function set needs from a model family (planar arm or spatial chain)."""

    model: ModelExpressions
    dec: kdjsd.Decomposition
    theta: Layout
    memory: Layout
    dynamics: Callable  # (q, qd, tau, th, partner) -> (q̈, p, F, φ) at any SX arguments (the plant; partner = (d, ḋ))
    gravity: bool  # the plant has g, so the law adds it (τ = M q̈* + h + g)
    tau_max: tuple[float, ...] | None = None  # drive limits (spatial: URDF efforts), for `torque_clip`
    points: Callable | None = None  # q -> 3×k points to draw the arm (spatial only)

    @property
    def n(self) -> int:
        return self.model.n

    @property
    def m(self) -> int:
        return self.model.task_dim


def _planar_kit(spec: RobotSpec) -> ModelKit:
    arm = build_arm(spec)

    def dynamics(q, qd, tau, th, partner):
        normal, phi = th["wall_normal"], []

        def wall(p, pdot):  # the wall's surface displaced by d along its normal, moving at ḋ
            force, magnitude = contact.wall_contact(p - partner[0] * normal, pdot - partner[1] * normal,
                                                    th["wall_point"], normal, contact.WallLaw.from_theta(th))
            phi.append(magnitude)
            return force

        qdd, p, force = planar_plant(spec, q, qd, tau, wall)
        return qdd, p, force, phi[0]

    return ModelKit(arm, kdjsd.decompose(arm), theta_layout(2), memory_layout(2, spec.n), dynamics, False)


def _spatial_kit(chain: SpatialChain) -> ModelKit:
    """Plant q̈ = M⁻¹(τ + JᵀF − h − g) by the articulated-body algorithm in body frames
    (models/spatial_aba.py: a third of the operations of CRBA + LDLᵀ, the same dynamics)."""
    model = build_spatial(chain)
    plant = plant_dynamics(chain)
    fk = ca.Function("fk", [model.q], [model.p])  # for the log row only (the plant needs no world pose)

    def dynamics(q, qd, tau, th, partner):
        law, phi = contact.WallLaw.from_theta(th), []

        def magnitude(gap, speed):  # against the partner's surface, displaced by d and moving at ḋ
            phi.append(contact.normal_force(gap - partner[0], speed - partner[1], law))
            return phi[0]

        qdd, force = plant(q, qd, tau, th["wall_normal"], th["wall_point"], magnitude,
                           lambda phi, v, n: contact.friction_force(phi, v, n, law))
        return qdd, fk(q), force, phi[0]

    gravity = any(chain.gravity)
    efforts = tuple(float(j.effort) for j in chain.joints)
    return ModelKit(model, kdjsd.decompose(model), theta_layout(3), memory_layout(3, chain.n), dynamics, gravity,
                    efforts, lambda q: body_points(chain, q))


KITS: dict[RobotKind, Callable[[Any], ModelKit]] = {RobotKind.PLANAR: _planar_kit, RobotKind.SPATIAL: _spatial_kit}
"""The symbolic model of each robot kind. A table, not methods on the descriptions: those are
CasADi-free and must stay so (the runtime imports them)."""


def split_mx(layout: Layout, vec: ca.MX) -> dict[str, ca.MX]:
    """`layout.split` of an MX vector (it slices MX as it slices SX)."""
    return layout.split(vec)  # type: ignore[arg-type, return-value]  # Layout.split is annotated for SX only


def model_kit(robot: Robot) -> ModelKit:
    """The kit of a robot of either kind."""
    return KITS[robot.kind](robot)


def layouts(robot: Robot) -> dict[str, Layout]:
    """The vector layouts of `robot`'s library (written to its manifest)."""
    m = robot.task_dim
    return {
        "theta": theta_layout(m),
        "memory": memory_layout(m, robot.n),
        "substep": substep_layout(robot.n, m),
        "control": control_layout(robot.n, m),
    }


def build_functions(spec: Robot, options: BuildOptions, prefix: str) -> dict[str, ca.Function]:
    """All generated functions for `spec`, keyed by their short name (kernels first)."""
    kit = model_kit(spec)
    arm, dec, n, m = kit.model, kit.dec, kit.n, kit.m
    q, qd = arm.q, arm.qd
    u = ca.SX.sym("u", m)
    t = ca.SX.sym("t")
    tau = ca.SX.sym("tau", n)
    theta = ca.SX.sym("theta", kit.theta.size)
    kappa = ca.SX.sym("kappa")
    dt = ca.SX.sym("dt")
    cap = ca.SX.sym("cap")
    th = kit.theta.split(theta)

    def fn(name, ins, outs, in_names, out_names):
        return _function(f"{prefix}_{name}", ins, outs, in_names, out_names)

    out: dict[str, ca.Function] = {}
    out["fk"] = fn("fk", [q], [arm.p], ["q"], ["p"])
    out["jacobian"] = fn("jacobian", [q], [arm.J], ["q"], ["J"])
    out["jdot_qd"] = fn("jdot_qd", [q, qd], [arm.Jdot_qd], ["q", "qd"], ["jdot_qd"])
    out["mass_matrix"] = fn("mass_matrix", [q], [arm.M], ["q"], ["M"])
    out["bias"] = fn("bias", [q, qd], [arm.h], ["q", "qd"], ["h"])
    if kit.gravity:
        out["gravity"] = fn("gravity", [q], [arm.g], ["q"], ["g"])
    if kit.points is not None:
        out["body_points"] = fn("body_points", [q], [kit.points(q)], ["q"], ["points"])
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
        [dec.Z, dec.Jsharp, dec.Zhat, kdjsd.condition(dec.Ja), kdjsd.condition(arm.Linv)],
        ["q"],
        ["Z", "Jsharp", "Zhat", "cond_ja", "cond_linv"],
    )
    flows = {}
    for name, flow in kdjsd.flows_for(arm, options.stable_exact).items():
        if flow is kdjsd.stable_exact_null_terms:  # small kernels that call each other (stable_kernels.py)
            kernel = stable_flow_function(arm, dec, fn, flow_kernel(name), _null_outputs, NULL_OUTPUTS, prefix)
        else:
            kernel = fn(
                flow_kernel(name),
                [q, qd, u, kappa, dt, cap],
                _null_outputs(flow(arm, dec, u, kappa, dt, cap), n),
                kdjsd.FLOW_INPUTS,
                NULL_OUTPUTS,
            )
        out[flow_kernel(name)] = kernel
        flows[name] = kernel
        if name != NullFlow.PAPER:
            out[flow_analysis(name)] = _null_terms_stable(kernel, n, m, prefix, flow_analysis(name))
    out["null_terms"] = _null_terms(out["null_paper"], n, m, prefix)
    p_d, pd_dot, pd_ddot = trajectory.desired(
        t, th["start"], th["direction"], th["speed"], th["ramp_time"]
    )
    out["desired"] = fn(
        "desired", [t, theta], [p_d, pd_dot, pd_ddot], ["t", "theta"], ["p_d", "pd_dot", "pd_ddot"]
    )
    qdd, _, force, _ = kit.dynamics(q, qd, tau, th, NO_PARTNER)
    out["contact_force"] = fn("contact_force", [q, qd, theta], [force], ["q", "qd", "theta"], ["F"])
    partner = ca.SX.sym("partner", 2)
    out["partner_force"] = fn("partner_force", [q, qd, partner, theta], [kit.dynamics(q, qd, tau, th, partner)[2]],
                              ["q", "qd", "partner", "theta"], ["F"])
    point, velocity = ca.SX.sym("p", m), ca.SX.sym("pdot", m)  # the law on a point (the MuJoCo plant's wall)
    out["wall_law"] = fn("wall_law", [point, velocity, theta], [_wall(point, velocity, th)], ["p", "pdot", "theta"], ["F"])
    out["forward_dynamics"] = fn(
        "forward_dynamics", [q, qd, tau, theta], [qdd], ["q", "qd", "tau", "theta"], ["qdd"]
    )
    out["control_law"] = _control_law(kit, th, theta, u, t, prefix)
    out["rk4_step"] = _rk4_step(kit, options.substeps, prefix)
    out["sense"] = _sense(kit, prefix)
    out["actuate"] = _actuate(kit, prefix)
    if spec.kind is RobotKind.SPATIAL:
        fused = tuple(flows)
    else:
        fused = FUSED_PLANAR_FLOWS if n <= FUSED_PLANAR_UP_TO else ()
    out["control"] = _control(out["control_law"], flows, kit, prefix, fused)
    out["rk4_period"] = _rk4_period(out["rk4_step"], kit, options.substeps, prefix)
    out["period"] = _period(out, kit, prefix)
    out["chunk"] = _chunk(out["period"], kit, options.chunk, prefix)
    return out


HOT_ENTRIES = ("chunk", "period", "control", "desired", "sense", "actuate", "wall_law")
"""The functions a simulation step calls: the embedded plant's `chunk`, and `control`, `desired`,
`sense`, `actuate` and `wall_law` on the MuJoCo plant (and `period` for one-step use)."""


def analysis_functions(functions: dict[str, ca.Function]) -> list[str]:
    """The C names of the functions that no `HOT_ENTRIES` function calls, directly or through
    MX calls, and that call none that one does: codegen puts them in the analysis unit, compiled
    without optimisation. (A wrapper of a hot kernel, such as `null_terms_stable` where the law
    calls `null_stable`, stays with it: in the other unit it would be a second copy to compile.)"""
    hot = {name for entry in HOT_ENTRIES if entry in functions
           for name in [functions[entry].name(), *(g.name() for g in functions[entry].find_functions())]}
    return [f.name() for f in functions.values()
            if f.name() not in hot and not any(g.name() in hot for g in f.find_functions())]


def _function(name, ins, outs, in_names, out_names) -> ca.Function:
    """An SX Function with common subexpressions eliminated (about 25% fewer operations).

    Outputs are densified: structural zeros (e.g. the identity block of Z for n >= 4)
    would otherwise make the C layout sparse, and the runtime's buffers are dense.
    """
    return ca.Function(name, ins, [ca.densify(o) for o in ca.cse(list(outs))], in_names, out_names)


def _null_terms(kernel: ca.Function, n: int, m: int, prefix: str) -> ca.Function:
    """The paper flow's null terms with the analysis API's inputs (q, qd, u, kappa)."""
    q, qd, u, kappa = ca.MX.sym("q", n), ca.MX.sym("qd", n), ca.MX.sym("u", m), ca.MX.sym("kappa")
    res = cast("Sequence[ca.MX]", kernel(q, qd, u, kappa, 0, 0))  # a tuple of outputs (the stubs say one MX)
    return ca.Function(
        f"{prefix}_null_terms", [q, qd, u, kappa], res[:4], ["q", "qd", "u", "kappa"], NULL_OUTPUTS[:4]
    )


def _null_terms_stable(kernel: ca.Function, n: int, m: int, prefix: str, name: str) -> ca.Function:
    """A basis-free flow's terms for analysis: (q, qd, u, kappa, dt) → ν, ν_d, ν̇_d, Ẑ̇q̇, V, V̇, ρ̄, s,
    with the joints' speed caps on (drives as on the datasheet)."""
    ins = [ca.MX.sym("q", n), ca.MX.sym("qd", n), ca.MX.sym("u", m), ca.MX.sym("kappa"), ca.MX.sym("dt")]
    res = kernel(*ins, 1)
    keep = [NULL_OUTPUTS.index(name) for name in STABLE_ANALYSIS_OUTPUTS]
    return ca.Function(f"{prefix}_{name}", ins, [res[i] for i in keep],
                       ["q", "qd", "u", "kappa", "dt"], list(STABLE_ANALYSIS_OUTPUTS))


def _control_law(kit: ModelKit, th: dict, theta, u, t, prefix: str) -> ca.Function:
    """Kernel: τ and the control-log row from the state, the path and a flow's null terms; the
    paced path's next state and the sample's arc (pacing.pace: the speed limit reads Λ⁻¹, which
    the law has already).

    τ = M q̈* + h, plus the model's own g when the plant has gravity (spatial.md).
    """
    arm, dec, n, m = kit.model, kit.dec, kit.n, kit.m
    r = n - m
    sizes = (r, r, r, r, 1, n, n, 1)
    null_in = [ca.SX.sym(name, size) for name, size in zip(NULL_OUTPUTS[:LAW_INPUTS], sizes, strict=False)]
    nu, nu_d, nu_d_dot, zhat_dot_qd, index, track_a, track_b, basis_free = null_in
    null = kdjsd.NullTerms(nu=nu, nu_d=nu_d, nu_d_dot=nu_d_dot, Zhat_dot_qd=zhat_dot_qd, index=index, grad=None,
                           tracking=(track_a, track_b), basis_free=basis_free)
    path = ca.SX.sym("path", PATH_STATE)
    ref = pacing.pace(t, arm.Linv, path, th)
    law = kdjsd.control_law(arm, dec, _gains(th), u, ref.p_d, ref.pd_dot, ref.pd_ddot, null)
    tau = law.tau + arm.g if kit.gravity else law.tau
    ctrl_row = ca.vertcat(tau, u, index, nu, nu_d, kdjsd.condition(dec.Ja), kdjsd.condition(arm.Linv))
    assert ctrl_row.shape[0] == control_layout(n, m).size - m - n  # the period appends F sensed, τ applied
    return _function(
        f"{prefix}_control_law",
        [arm.q, arm.qd, t, u, theta, path, *null_in],
        [tau, ctrl_row, ref.path_next, ref.arc],
        ["q", "qd", "t", "u", "theta", "path", *NULL_OUTPUTS[:LAW_INPUTS]],
        CONTROL_OUTPUTS,
    )


CONTROL_OUTPUTS = ["tau", "log_ctrl", "path_next", "arc"]
"""What `control_law` and `control` return: τ, the law's log row, the paced path's next state and
the sample's (s, ṡ, s̈ held) for the plant's log."""


def _flow_then_law(law: ca.Function, flow: ca.Function, kit: ModelKit, name: str, fuse: bool) -> ca.Function:
    """A flow's null terms, then the law. `fuse`: one SX kernel, so that M, J, Z, J# and their
    factorisations are computed once for both (12 934 against 14 246 operations, Panda); else an
    MX function of two calls (for an MX flow, whose kernels fusing would inline)."""
    sym: Any = ca.SX if fuse else ca.MX  # SX or MX symbols: the same code builds either
    q, qd, t, u = sym.sym("q", kit.n), sym.sym("qd", kit.n), sym.sym("t"), sym.sym("u", kit.m)
    theta, path = sym.sym("theta", kit.theta.size), sym.sym("path", PATH_STATE)
    th = kit.theta.split(theta)
    null = flow(q, qd, u, th["kappa"], th["dt"], th.get("speed_cap", 0))
    outs = law(q, qd, t, u, theta, path, *null[:LAW_INPUTS])
    make = _function if fuse else ca.Function
    return make(name, [q, qd, t, u, theta, path], list(outs), CONTROL_INPUTS, CONTROL_OUTPUTS)


CONTROL_INPUTS = ["q", "qd", "t", "u", "theta", "path"]


FUSED_PLANAR_FLOWS = ("paper", "stable")
"""Flows whose null terms a planar library fuses with the law (a spatial library fuses every SX flow)."""

FUSED_PLANAR_UP_TO = 6
"""Planar chains up to this many links fuse `FUSED_PLANAR_FLOWS`. Beyond, the paper flow's null
kernel is one of the largest parts of the C (n = 12: 15k instructions) and a fused copy adds 17k
more: codegen from clean took 28 s against 11–16 s (n = 12, paper flow only), for a few per cent
of a period, and the n = 8 and 12 builds are close to their time targets already."""


def _control(law: ca.Function, flows: dict[str, ca.Function], kit: ModelKit, prefix: str,
             fused: tuple[str, ...]) -> ca.Function:
    """MX: the control of the flow theta's `null_flow` selects (only that one runs).

    A flow in `fused` whose kernel is SX runs as one SX kernel of its null terms and the law, so
    M, J, Z, J# and their factorisations are computed once for both: 9% fewer operations for the
    Panda's controller, 11% for the 3-link paper flow (17% less time, 6% of a period). Any other
    flow calls its null kernel, then `control_law`: an MX flow (the stable one, whose kernels
    fusing would inline), and on planar arms every flow but the paper's.
    """
    n = kit.n
    q, qd, t, u = ca.MX.sym("q", n), ca.MX.sym("qd", n), ca.MX.sym("t"), ca.MX.sym("u", kit.m)
    theta, path = ca.MX.sym("theta", kit.theta.size), ca.MX.sym("path", PATH_STATE)
    th = split_mx(kit.theta, theta)
    args = [q, qd, t, u, theta, path]
    kernels = [_flow_then_law(law, flow, kit, f"{prefix}_control_{name.replace('-', '_')}", name in fused and flow.is_a("SXFunction"))
               for name, flow in flows.items()]
    if len(kernels) == 1:
        outs = kernels[0](*args)
    else:  # a C switch on the code; codes past the last select the last flow
        outs = ca.Function.conditional(f"{prefix}_null_flow", kernels[:-1], kernels[-1])(th["null_flow"], *args)
    return ca.Function(f"{prefix}_control", args, list(outs), CONTROL_INPUTS, CONTROL_OUTPUTS)


def _rk4_step(kit: ModelKit, substeps: int, prefix: str) -> ca.Function:
    """Kernel: one RK4 substep with τ held (x = [q; qd], the contact partner (d, ḋ) beside it) and
    the log row at its start (p_d at time t, or at arc length s when the path is paced).

    The four stages inline the forward dynamics (O(n) each for long chains); the log row's
    tip position and wall force share the first stage's kinematics. The partner is integrated
    with the arm, m_H d̈ = −φ (contact.partner_acceleration; 1/m_H = 0 leaves it at rest).
    """
    n = kit.n
    x0 = ca.SX.sym("x", 2 * n)
    partner0 = ca.SX.sym("partner", PARTNER_STATE)
    tau = ca.SX.sym("tau", n)
    t, s = ca.SX.sym("t"), ca.SX.sym("s")
    theta = ca.SX.sym("theta", kit.theta.size)
    th = kit.theta.split(theta)
    h = th["dt"] / substeps

    def rhs(x, partner):
        q, qd = x[:n], x[n:]
        qdd, p, force, phi = kit.dynamics(q, qd, tau, th, partner)
        partner_rate = ca.vertcat(partner[1], contact.partner_acceleration(phi, th["partner_inv_mass"]))
        return ca.vertcat(qd, qdd), partner_rate, p, force

    k1, l1, p, force = rhs(x0, partner0)
    k2, l2 = rhs(x0 + 0.5 * h * k1, partner0 + 0.5 * h * l1)[:2]
    k3, l3 = rhs(x0 + 0.5 * h * k2, partner0 + 0.5 * h * l2)[:2]
    k4, l4 = rhs(x0 + h * k3, partner0 + h * l3)[:2]
    x = x0 + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    partner_next = partner0 + h / 6 * (l1 + 2 * l2 + 2 * l3 + l4)
    row = ca.vertcat(x0, p, pacing.logged_target(t, s, th), force)
    assert row.shape[0] == substep_layout(n, kit.m).size
    return _function(
        f"{prefix}_rk4_step", [x0, partner0, tau, t, s, theta], [x, partner_next, row],
        ["x", "partner", "tau", "t", "s", "theta"], ["x_next", "partner_next", "log_sub"]
    )


def _rk4_period(step: ca.Function, kit: ModelKit, substeps: int, prefix: str) -> ca.Function:
    """MX: `substeps` calls of `rk4_step`; substep j starts at t + j·dt/substeps (and at arc length
    s + ṡτ + s̈τ²/2 of the sample's `arc`, τ = j·dt/substeps, for the log of a paced path).

    Unrolled calls, not `mapaccum`: each call reads τ and θ in place (a map would first copy
    them once per substep), and the C grows by one call site per substep, not by a kernel.
    """
    n = kit.n
    x = ca.MX.sym("x", 2 * n)
    partner = ca.MX.sym("partner", PARTNER_STATE)
    tau = ca.MX.sym("tau", n)
    t0 = ca.MX.sym("t")
    arc = ca.MX.sym("arc", ARC_STATE)
    theta = ca.MX.sym("theta", kit.theta.size)
    h = split_mx(kit.theta, theta)["dt"] / substeps
    x0, partner0, rows = x, partner, []
    for j in range(substeps):
        x, partner, row = step(x, partner, tau, t0 + j * h, pacing.arc_at(arc, j * h), theta)
        rows.append(row)
    return ca.Function(
        f"{prefix}_rk4_period",
        [x0, partner0, tau, t0, arc, theta],
        [x, partner, ca.horzcat(*rows)],
        ["x", "partner", "tau", "t", "arc", "theta"],
        ["x_next", "partner_next", "log_sub"],
    )


def _sense(kit: ModelKit, prefix: str) -> ca.Function:
    """Kernel: the sensor and the eq. 18 switch at one sample (sensing.sense): (F, w, z, θ) →
    (F read, the memory's u, impacted and sensor fields after it). The MuJoCo plant calls it."""
    m = kit.m
    force, noise = ca.SX.sym("f", m), ca.SX.sym("noise", m)
    z, theta = ca.SX.sym("z", kit.memory.size), ca.SX.sym("theta", kit.theta.size)
    s = sensing.sense(force, noise, kit.memory.split(z), kit.theta.split(theta))
    return _function(f"{prefix}_sense", [force, noise, z, theta],
                     [s.force, s.u, s.impacted, s.sensor_in, s.sensor_out, s.force_line],
                     ["f", "noise", "z", "theta"], ["f_read", *SENSE_MEMORY])


SENSE_MEMORY = ["u", "impacted", "sensor_in", "sensor_out", "force_line"]
"""The memory fields `sense` updates, in its output order (after the force read)."""


def _actuate(kit: ModelKit, prefix: str) -> ca.Function:
    """Kernel: (τ computed, z, θ) → (τ acting, torque line): the control delay, then the drives'
    torque limit where the robot has one (sensing.actuate)."""
    tau = ca.SX.sym("tau", kit.n)
    z, theta = ca.SX.sym("z", kit.memory.size), ca.SX.sym("theta", kit.theta.size)
    limit = ca.DM(kit.tau_max) if kit.tau_max is not None else None
    applied, line = sensing.actuate(tau, kit.memory.split(z), kit.theta.split(theta), limit)
    return _function(f"{prefix}_actuate", [tau, z, theta], [applied, line], ["tau", "z", "theta"],
                     ["tau_applied", "torque_line"])


def _period(f: dict[str, ca.Function], kit: ModelKit, prefix: str) -> ca.Function:
    """MX: sense, switch the index direction (eq. 18), control (and pace the path), actuate,
    integrate one period (the arm and its contact partner).

    The sensor reads the true force at the sample with this period's noise samples `noise`
    (unit variance; theta's σ scales them); the log keeps the demanded τ, the force the
    controller read and the τ that acted."""
    n, m = kit.n, kit.m
    x = ca.MX.sym("x", 2 * n)
    z = ca.MX.sym("z", kit.memory.size)
    theta = ca.MX.sym("theta", kit.theta.size)
    noise = ca.MX.sym("noise", m)
    th = split_mx(kit.theta, theta)
    mem = split_mx(kit.memory, z)
    q, qd, t = x[:n], x[n:], mem["t"]
    force = f["partner_force"](q, qd, mem["partner"], theta)
    read, u, impacted, sensor_in, sensor_out, force_line = f["sense"](force, noise, z, theta)
    tau, ctrl_row, path_next, arc = f["control"](q, qd, t, u, theta, mem["path"])
    applied, torque_line = f["actuate"](tau, z, theta)
    x_next, partner_next, log_sub = f["rk4_period"](x, mem["partner"], applied, t, arc, theta)
    z_next = ca.vertcat(u, impacted, t + th["dt"], sensor_in, sensor_out, force_line, torque_line, mem["periods"] + 1,
                        path_next, partner_next)
    return ca.Function(
        f"{prefix}_period",
        [x, z, theta, noise],
        [x_next, z_next, log_sub, ca.vertcat(ctrl_row, read, applied)],
        ["x", "z", "theta", "noise"],
        ["x_next", "z_next", "log_sub", "log_ctrl"],
    )


def _chunk(period: ca.Function, kit: ModelKit, k: int, prefix: str) -> ca.Function:
    """K periods in one call: states after each period plus the stacked logs (`noise`: m × K, the
    sensor's unit-variance samples, one column per period)."""
    acc = period.mapaccum(f"{prefix}_chunk_acc", k, [0, 1], [0, 1])
    x = ca.MX.sym("x", 2 * kit.n)
    z = ca.MX.sym("z", kit.memory.size)
    theta = ca.MX.sym("theta", kit.theta.size)
    noise = ca.MX.sym("noise", kit.m, k)
    xs, zs, log_sub, log_ctrl = acc(x, z, ca.repmat(theta, 1, k), noise)
    return ca.Function(
        f"{prefix}_chunk",
        [x, z, theta, noise],
        [xs, zs, log_sub, log_ctrl],
        ["x", "z", "theta", "noise"],
        ["xs", "zs", "log_sub", "log_ctrl"],
    )

"""The `stable-exact` null-space flow as three small SX kernels that an MX function calls.

Inlined as one graph (`kdjsd.stable_exact_null_terms`), the flow grows as n × (third derivatives
of m): 36k operations at n = 3, 264k at n = 7, 342k for the Panda, and gcc needs minutes and GB
for one such function. Split, the C holds one copy of each kernel whatever n is:

- `stable_base(q, q̇, u)`: m, V₀ = P M⁻¹∇m, V̇₀, P, Ṗ, M, Ṁ, Ẑ, Ẑ̇ (first and second
  derivatives of m, once);
- `stable_direction(q, q̇, u, w, ẇ)`: D w = (∂V₀/∂q) w and its exact time derivative
  d/dt[D(q) w(t)], one Hessian-vector product and its forward derivative. The MX function maps
  it over the n columns w = P e_i (ẇ = Ṗ e_i), a loop in C that gives C = D P and Ċ;
- `stable_assemble(...)`: K = P C, ρ̄² = (κ I_ref)² tr(K M⁻¹ Kᵀ M) and its exact derivative
  (forward mode over K, M, V₀), s, V = κ I_ref s V₀, V̇, the tracking terms and the logged ν, ν_d.

The arithmetic is the inlined graph's, reordered (tests/integration/test_stable_kernels.py compares them).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import cast

import casadi as ca

from nullimpact.symbolic import kdjsd
from nullimpact.symbolic.models.interface import ModelExpressions

KernelFactory = Callable[[str, list, list, list, list], ca.Function]
"""(name, inputs, outputs, input names, output names) -> Function (prefixed, CSE'd, dense)."""

KERNELS = ("base", "direction", "assemble")
"""The kernels `<name>_<kernel>` that `stable_flow_function` makes (codegen compiles them cheaply)."""


def kernel_names(name: str) -> list[str]:
    """The C names of the kernels of the stable flow function named `name` (prefix included)."""
    return [f"{name}_{kernel}" for kernel in KERNELS]

BASE_OUTPUTS = ["index", "V0", "V0_dot", "P", "P_dot", "M", "M_dot", "Zhat", "Zhat_dot"]


def _vec(*mats: ca.SX) -> ca.SX:
    return ca.vertcat(*[ca.vec(A) for A in mats])


def stable_flow_function(arm: ModelExpressions, dec: kdjsd.Decomposition, fn: KernelFactory, name: str,
                         outputs: Callable[[kdjsd.NullTerms, int], list], out_names: list[str],
                         prefix: str = "") -> ca.Function:
    """MX `<prefix>_<name>`: (q, q̇, u, κ, dt, cap) → `outputs(null terms, n)` (named `out_names`),
    calling the three kernels `<name>_base|direction|assemble`, which `fn` makes (it adds the
    caller's prefix and eliminates common subexpressions)."""
    q, qd, n, r = arm.q, arm.qd, arm.n, arm.n - arm.task_dim
    u = ca.SX.sym("u", arm.task_dim)
    index, _, P, V0 = kdjsd.stable_base(arm, dec, u)
    base = fn(f"{name}_base", [q, qd, u],
              [index, V0, ca.jtimes(V0, q, qd), P, ca.jtimes(P, q, qd), arm.M, ca.jtimes(arm.M, q, qd),
               dec.Zhat, ca.jtimes(dec.Zhat, q, qd)],
              ["q", "qd", "u"], BASE_OUTPUTS)

    w, w_dot = ca.SX.sym("w", n), ca.SX.sym("w_dot", n)
    Dw = ca.jtimes(V0, q, w)
    direction = fn(f"{name}_direction", [q, qd, u, w, w_dot],
                   [Dw, ca.jtimes(Dw, ca.vertcat(q, w), ca.vertcat(qd, w_dot))],
                   ["q", "qd", "u", "w", "w_dot"], ["Dw", "Dw_dot"])

    sym = {key: ca.SX.sym(key, *shape) for key, shape in
           [("qd", (n, 1)), ("V0", (n, 1)), ("V0_dot", (n, 1)), ("P", (n, n)), ("P_dot", (n, n)),
            ("C", (n, n)), ("C_dot", (n, n)), ("M", (n, n)), ("M_dot", (n, n)),
            ("Zhat", (r, n)), ("Zhat_dot", (r, n)), ("kappa", (1, 1)), ("dt", (1, 1)), ("cap", (1, 1))]}
    s = sym  # short: the formulas below read as the math
    K = s["P"] @ s["C"]
    gain = s["kappa"] * kdjsd.model_reference_inertia(arm)
    rate_sq = kdjsd.stable_rate_sq(K, s["M"], gain)
    scale = kdjsd.stable_flow_scale(arm, rate_sq, s["V0"], gain, s["dt"], s["cap"])
    scale_dot = ca.jtimes(scale, _vec(s["P"], s["C"], s["M"], s["V0"]),
                          _vec(s["P_dot"], s["C_dot"], s["M_dot"], s["V0_dot"]))
    V = gain * scale * s["V0"]
    V_dot = gain * (scale_dot * s["V0"] + scale * s["V0_dot"])
    Pqd = s["P"] @ s["qd"]
    null = kdjsd.NullTerms(
        nu=s["Zhat"] @ s["qd"],
        nu_d=s["Zhat"] @ V,
        nu_d_dot=s["Zhat_dot"] @ V + s["Zhat"] @ V_dot,
        Zhat_dot_qd=s["Zhat_dot"] @ s["qd"],
        index=ca.SX.sym("index"),
        grad=None,
        flow=V,
        flow_dot=V_dot,
        rate_bound=ca.sqrt(ca.fmax(rate_sq, 0.0)),
        scale=scale,
        tracking=(s["P"] @ (V_dot - s["P_dot"] @ s["qd"]), V - Pqd),
        basis_free=1.0,
    )
    assemble = fn(f"{name}_assemble", [null.index, *sym.values()], outputs(null, n), ["m", *sym], out_names)

    mq, mqd, mu = ca.MX.sym("q", n), ca.MX.sym("qd", n), ca.MX.sym("u", arm.task_dim)
    mkappa, mdt, mcap = ca.MX.sym("kappa"), ca.MX.sym("dt"), ca.MX.sym("cap")
    b = dict(zip(BASE_OUTPUTS, base(mq, mqd, mu), strict=False))
    C, C_dot = direction.map(n, "serial")(mq, mqd, mu, b["P"], b["P_dot"])
    res = cast("Sequence[ca.MX]",  # a tuple of outputs (the stubs say one MX)
               assemble(b["index"], mqd, b["V0"], b["V0_dot"], b["P"], b["P_dot"], C, C_dot, b["M"], b["M_dot"],
                        b["Zhat"], b["Zhat_dot"], mkappa, mdt, mcap))
    full = f"{prefix}_{name}" if prefix else name
    return ca.Function(full, [mq, mqd, mu, mkappa, mdt, mcap], res, kdjsd.FLOW_INPUTS, out_names)

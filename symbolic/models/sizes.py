"""Sizes of a model's expressions: SX instruction counts after common-subexpression elimination.

Used to report how big the generated kernels of a robot will be (docs/spatial-arms.md).
"""

from __future__ import annotations

import casadi as ca

from nullimpact.symbolic.models.interface import ModelExpressions, forward_dynamics, index_gradient


def expression_sizes(model: ModelExpressions) -> dict[str, int]:
    """Instruction count of each interface quantity (and of q̈ and ∇m), each as its own Function."""
    q, qd = model.q, model.qd
    u = ca.SX.sym("u", model.task_dim)
    tau = ca.SX.sym("tau", model.n)
    quantities = {
        "p": ([q], model.p),
        "J": ([q], model.J),
        "Jdot_qd": ([q, qd], model.Jdot_qd),
        "M": ([q], model.M),
        "h": ([q, qd], model.h),
        "g": ([q], model.g),
        "Linv": ([q], model.Linv),
        "qdd": ([q, qd, tau], forward_dynamics(model, tau)),
        "index_gradient": ([q, u], index_gradient(model, u)),
    }
    return {
        name: ca.Function(name, ins, [out], {"cse": True}).n_instructions()
        for name, (ins, out) in quantities.items()
    }

"""The spatial model against Pinocchio, which reads the same URDF files itself.

Pinocchio (pin) parses the URDF with its own parser, locks the same joints with
buildReducedModel, and computes M (CRBA), h and g (RNEA), the frame Jacobian and classical
acceleration (LOCAL_WORLD_ALIGNED) and q̈ (ABA) by its own recursions in local frames; ours are
world-frame Plücker recursions in CasADi SX. Both are exact algorithms in double precision, so
they differ by rounding only: ~1e-15 relative for M, h, g, J, J̇q̇ (chains of ~100 products of
O(1) factors), and cond(M)·1e-16 for q̈ and the impulse, which go through a solve
(cond(M) < 1e5 at every sampled q here). 1e-10 relative (per quantity, in the 2-norm) is
five orders above the first and one above the second, and any modelling difference (a
dropped finger mass: 1e-3; a mis-merged fixed joint or inertia frame: 1e-2 or more) is far
above it.
"""

from __future__ import annotations

from typing import cast

import numpy as np
import pytest

from _spatial import ROBOTS, USER_TOOL_OFFSET, pinocchio_arm, robot

pin = pytest.importorskip("pinocchio")

N_SAMPLES = 200
RTOL = 1e-10
IMPULSE_RTOL = 1e-9
SEED = 3


@pytest.fixture(scope="module", params=ROBOTS)
def pair(request, tmp_path_factory):
    arm = robot(request.param, str(tmp_path_factory.getbasetemp()))
    offset = USER_TOOL_OFFSET if request.param == "user" else (0.0, 0.0, 0.0)
    return arm, pinocchio_arm(arm.chain, offset)


def _rel(a, b):
    a, b = np.atleast_1d(np.asarray(a, float)), np.atleast_1d(np.asarray(b, float))
    return np.linalg.norm(a - b) / cast(float, max(np.linalg.norm(b), 1e-300))


def _state(arm, rng):
    q = arm.sample(rng)
    vmax = np.array([min(j.velocity, 3.0) for j in arm.chain.joints])
    qd = rng.uniform(-vmax, vmax)
    emax = np.array([min(j.effort, 300.0) for j in arm.chain.joints])
    tau = rng.uniform(-emax, emax)
    return q, qd, tau


def test_model_matches_pinocchio(pair):
    arm, ref = pair
    model, data = ref.model, ref.data
    rng = np.random.default_rng(SEED)
    worst: dict[str, float] = {}
    for _ in range(N_SAMPLES):
        q, qd, tau = _state(arm, rng)
        qp = ref.q(q)
        p, J, Jdot_qd = arm("kin", q, qd)
        M, h, g = arm("dyn", q, qd)
        (qdd,) = arm("fd", q, qd, tau, np.zeros(3))
        (qdd_plant,) = arm("plant_free", q, qd, tau)
        normal = rng.normal(size=3)
        normal /= np.linalg.norm(normal)
        point = rng.uniform(-0.5, 0.5, 3)
        qdd_plant_F, F_plant = arm("plant_wall", q, qd, tau, normal, point)
        p_ours, J_ours, _ = arm("kin", q, qd)
        F = (normal @ (p_ours.ravel() - point) + 2 * normal @ (J_ours @ qd)) * normal  # φ = gap + 2·speed
        (qdd_crba_F,) = arm("fd", q, qd, tau, F)

        M_ref = pin.crba(model, data, qp)
        M_ref = np.triu(M_ref) + np.triu(M_ref, 1).T
        g_ref = pin.computeGeneralizedGravity(model, data, qp)
        h_ref = pin.nonLinearEffects(model, data, qp, qd) - g_ref
        pin.forwardKinematics(model, data, qp, qd, np.zeros(arm.n))
        pin.updateFramePlacements(model, data)
        pin.computeJointJacobians(model, data, qp)
        J_ref = pin.getFrameJacobian(model, data, ref.tool, pin.LOCAL_WORLD_ALIGNED)[:3]
        acc_ref = pin.getFrameClassicalAcceleration(model, data, ref.tool, pin.LOCAL_WORLD_ALIGNED).linear
        p_ref = data.oMf[ref.tool].translation
        qdd_ref = pin.aba(model, data, qp, qd, tau)
        (Linv,) = arm("linv", q)
        Linv_ref = J_ref @ np.linalg.solve(M_ref, J_ref.T)
        checks = {
            "p": (p, p_ref),
            "M": (M, M_ref),
            "h": (h, h_ref),
            "g": (g, g_ref),
            "J": (J, J_ref),
            "Jdot_qd": (Jdot_qd, acc_ref),
            "qdd (aba)": (qdd, qdd_ref),
            "qdd (plant: body-frame ABA)": (qdd_plant, qdd_ref),
            "F (plant's own gap and speed)": (F_plant, F),
            "qdd with F (plant vs CRBA)": (qdd_plant_F, qdd_crba_F),  # JᵀF: J is checked above
            "Linv = J M^-1 J^T": (Linv, Linv_ref),
        }
        for name, (ours, theirs) in checks.items():
            err = _rel(ours.ravel(), np.asarray(theirs).ravel())
            if name == "g" and not np.any(arm.chain.gravity):
                err = np.abs(ours).max()
            assert err <= RTOL, f"{arm.chain.name} {name}: relative error {err:.2e} at q={q}"
            worst[name] = max(worst.get(name, 0.0), err)
    print(arm.chain.name, {k: f"{v:.1e}" for k, v in worst.items()})


def test_eq10_impulse_matches_pinocchio(pair):
    """Eq. 10: a point impact with restitution e along the wall normal n transfers the impulse
    P = (1 + e)·v_n / (nᵀΛ⁻¹n), v_n the approach speed. pinocchio.impulseDynamics solves the
    same impact (contact Jacobian nᵀJ, restitution 1) by its own factorisation."""
    arm, ref = pair
    model, data = ref.model, ref.data
    rng = np.random.default_rng(SEED + 1)
    e = 1.0
    worst = 0.0
    for _ in range(N_SAMPLES):
        q, qd, _ = _state(arm, rng)
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        _, J, _ = arm("kin", q, qd)
        v_n = n @ J @ qd
        if v_n > 0:  # approach the wall: the tool moves against its normal
            qd, v_n = -qd, -v_n
        (Linv,) = arm("linv", q)
        predicted = (1 + e) * (-v_n) / (n @ Linv @ n)
        qp = ref.q(q)
        pin.computeJointJacobians(model, data, qp)
        pin.updateFramePlacements(model, data)
        Jc = (n @ pin.getFrameJacobian(model, data, ref.tool, pin.LOCAL_WORLD_ALIGNED)[:3])[None, :]
        pin.impulseDynamics(model, data, qp, qd, Jc, e, 0.0)
        impulse = float(data.impulse_c[0])
        err = abs(impulse - predicted) / abs(predicted)
        assert err <= IMPULSE_RTOL, f"{arm.chain.name}: impulse {impulse} vs eq. 10 {predicted} ({err:.1e})"
        worst = max(worst, err)
    print(arm.chain.name, f"impulse {worst:.1e}")

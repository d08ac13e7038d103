"""The generated library agrees with an independent NumPy implementation (runtime/oracle/numpy_reference.py).

The two sides share no formula code. The library evaluates CasADi's symbolic
differentiation of the textbook definitions: M from COM Jacobians, h in Christoffel form
via jtimes, grad m and the time derivatives via AD. The NumPy side uses other algorithms:
a closed-form M(q) and analytic dM/dq, a recursive Newton–Euler cross-check, an analytic
grad m, and complex-step time derivatives. Agreement therefore checks the mathematics,
not only the transcription.

Tolerance. Agreement is normwise relative: the max |difference| of an output over the max
|value| of the reference output. Both sides evaluate mathematically identical quantities in
IEEE double, so they differ only by rounding. First-order error analysis bounds the
relative forward error of each output by c u kappa, with u = 1.1e-16, c a modest constant
and kappa the conditioning of the computation:
- M, h, J, p, Lambda^-1, grad m, F and qdd: kappa <= cond(M) ~ 1e2. The tolerance is
  RTOL = 1e-10; the observed worst is 1e-13.
- Z, J#, Zhat, nu, nu_d, their time derivatives and the control torque: these involve
  J_a^-1 and (Z^T M Z)^-1, so kappa_Z = cond(J_a) cond(Z^T M Z). For n >= 4 this reaches
  1e8 at cond(J_a) ~ 1e4. There, *both* implementations are off by ~1e-4 against a
  60-digit mpmath reference: the loss is in the formulation's numerics, not in either
  code. The tolerance is RTOL * kappa_Z. Over 8000 random configurations the observed
  error / kappa_Z was <= 2e-12, a margin above 50x.

Samples with cond(J_a) > 1e4 or kappa_Z > 1e5 are redrawn (3.5 % for the 4-link arm, none
for DDArm-II). The median kappa_Z is ~4 (n = 3) and ~60 (n = 4), so most samples are held
to 1e-10 .. 1e-8. Any mistake in a formula (a sign, a missing Coriolis term, a transposed
Jacobian, another convention) is an O(1e-3 .. 1) relative error and fails by orders of
magnitude.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from nullimpact import load_model
from nullimpact.build.layouts import Layout
from nullimpact.description.planar import DDARM_II, Link, RobotSpec
from nullimpact.errors import NullimpactError
from nullimpact.oracle.numpy_reference import NumpyArm, SingularityError, pack_params, unpack_params

RTOL = 1e-10
COND_MAX = 1e4  # redraw configurations with cond(J_a) above this
KAPPA_Z_MAX = 1e5  # ... or with cond(J_a) cond(Z^T M Z) above this
N_CONFIGS = 60
SEED = 20251212

FOUR_LINK = RobotSpec(
    name="test-4link",
    links=(
        Link(length=0.30, com=0.13, mass=6.0, inertia=0.080),
        Link(length=0.28, com=0.12, mass=4.0, inertia=0.050),
        Link(length=0.24, com=0.11, mass=2.5, inertia=0.030),
        Link(length=0.18, com=0.09, mass=1.2, inertia=0.010),
    ),
)
"""A plausible 4-link arm (1.0 m reach, masses and inertias decreasing outward)."""

WALL_NORMAL = np.array([1.0, -1.0]) / np.sqrt(2.0)


@pytest.fixture(scope="module", params=[DDARM_II, FOUR_LINK], ids=["n3", "n4"])
def spec(request) -> RobotSpec:
    return request.param


@pytest.fixture(scope="module")
def arm(spec) -> NumpyArm:
    return NumpyArm(spec)


@pytest.fixture(scope="module")
def model(spec):
    """The generated library for `spec` (built on demand); a load failure is a test failure."""
    try:
        return load_model(spec)
    except NullimpactError as exc:
        pytest.fail(f"the generated library for {spec.name} (n={spec.n}) cannot be loaded: {exc}")


def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def _params(arm: NumpyArm, q: np.ndarray, rng: np.random.Generator) -> dict:
    """Paper gains around configuration q. Half of the samples penetrate the wall by up to
    2 mm (up to 400 N) with damping 0 or 50 N s/m; the others have the wall 1 m away."""
    p = arm.fk(q)
    normal = WALL_NORMAL if rng.random() < 0.5 else _unit(rng.normal(size=2))
    gap = -rng.uniform(0.0, 2e-3) if rng.random() < 0.5 else 1.0
    return dict(
        start=p + rng.uniform(-0.01, 0.01, 2),
        direction=_unit(rng.normal(size=2)),
        speed=0.4,
        ramp_time=0.2,
        kp=np.array([150.0, 150.0]),
        kd=np.array([30.0, 30.0]),
        kn=50.0,
        kappa=float(rng.uniform(0.0, 30.0)),
        wall_point=p - gap * normal,
        wall_normal=normal,
        wall_stiffness=2e5,
        wall_damping=float(rng.choice([0.0, 50.0])),
        threshold=1.0,
        force_switch=1.0,
        dt=1e-3,
    )


@pytest.fixture(scope="module")
def samples(arm):
    """N_CONFIGS seeded samples (q uniform in [-pi, pi]^n, cond(J_a) <= COND_MAX and
    kappa_Z <= KAPPA_Z_MAX); `rtol_z` is the tolerance of the Z-dependent outputs."""
    rng = np.random.default_rng(SEED + arm.n)
    out: list[dict[str, Any]] = []
    while len(out) < N_CONFIGS:
        q = rng.uniform(-np.pi, np.pi, arm.n)
        cond_ja = np.linalg.cond(arm.jacobian(q)[:, :2])
        if cond_ja > COND_MAX:
            continue
        Z = arm.decomposition(q)["Z"]
        kappa_z = cond_ja * np.linalg.cond(Z.T @ arm.mass_matrix(q) @ Z)
        if kappa_z > KAPPA_Z_MAX:
            continue
        out.append(
            dict(
                rtol_z=RTOL * kappa_z,
                q=q,
                qd=rng.normal(0.0, 1.0, arm.n),
                qdd=rng.normal(0.0, 5.0, arm.n),
                u=_unit(rng.normal(size=2)),
                kappa=float(rng.uniform(0.0, 50.0)),
                t=float(rng.uniform(0.0, 0.5)),
                tau=rng.uniform(-20.0, 20.0, arm.n),
                params=_params(arm, q, rng),
            )
        )
    return out


def _close(name: str, got, want, rtol: float = RTOL) -> float:
    """Assert the normwise relative agreement and return the relative error."""
    got = np.asarray(got, dtype=float)
    want = np.asarray(want, dtype=float)
    if got.shape != want.shape:  # the runtime returns (k, 1) outputs as 1-D vectors
        got = got.reshape(want.shape)
    assert np.all(np.isfinite(want)), f"{name}: reference not finite"
    scale = max(float(np.max(np.abs(want))), 1e-300)
    err = float(np.max(np.abs(got - want))) / scale
    assert err <= rtol, f"{name}: relative difference {err:.3e} > {rtol:g}\n got  {got}\n want {want}"
    return err


def _report(name: str, errs: list) -> None:
    """Print the worst relative difference (and, for (err, tol) pairs, the worst err/tol)."""
    if errs and isinstance(errs[0], tuple):
        worst = max(e for e, _ in errs)
        ratio = max(e / t for e, t in errs)
        print(f"{name}: max relative difference {worst:.2e}, max difference/tolerance {ratio:.2e}")
    else:
        print(f"{name}: max relative difference {max(errs):.2e}")


# ------------------------------------------------------------------ generated vs NumPy


def test_kinematics(model, arm, samples):
    errs = []
    for s in samples:
        q, qd = s["q"], s["qd"]
        errs.append(_close("fk", arm.fk(q), model.fk(q)))
        errs.append(_close("jacobian", arm.jacobian(q), model.jacobian(q)))
        errs.append(_close("jdot_qd", arm.jdot_qd(q, qd), model.jdot_qd(q, qd)))
    _report("kinematics", errs)


def test_mass_matrix_and_bias(model, arm, samples):
    errs = []
    for s in samples:
        q, qd = s["q"], s["qd"]
        errs.append(_close("mass_matrix", model.mass_matrix(q), arm.mass_matrix(q)))
        errs.append(_close("bias", model.bias(q, qd), arm.bias(q, qd)))
        errs.append(_close("kinetic_energy", model.kinetic_energy(q, qd), arm.kinetic_energy(q, qd)))
    _report("M, h, T", errs)


def test_task_inertia_and_index(model, arm, samples):
    errs = []
    for s in samples:
        q, u = s["q"], s["u"]
        errs.append(_close("inverse_task_inertia", model.inverse_task_inertia(q), arm.inverse_task_inertia(q)))
        errs.append(_close("index", model.index(q, u), arm.index(q, u)))
        errs.append(_close("index_gradient", model.index_gradient(q, u), arm.index_gradient(q, u)))
    _report("Linv, m, grad m", errs)


def test_decomposition(model, arm, samples):
    errs = []
    for s in samples:
        got, want = model.decomposition(s["q"]), arm.decomposition(s["q"])
        for key in ("Z", "Jsharp", "Zhat", "cond_ja", "cond_linv"):
            errs.append((_close(f"decomposition[{key}]", got[key], want[key], s["rtol_z"]), s["rtol_z"]))
    _report("Z, J#, Zhat, conds", errs)


def test_null_terms(model, arm, samples):
    """nu, nu_d and the exact time derivatives (CasADi jtimes vs the NumPy complex step)."""
    null = model.function("null_terms")
    errs = []
    for s in samples:
        got = null(s["q"], s["qd"], s["u"], s["kappa"])
        want = arm.null_terms(s["q"], s["qd"], s["u"], s["kappa"])
        for key, g in zip(("nu", "nu_d", "nu_d_dot", "zhat_dot_qd"), got, strict=False):
            errs.append((_close(f"null_terms[{key}]", g, want[key], s["rtol_z"]), s["rtol_z"]))
    _report("null terms", errs)


def test_null_flow_rate(model, arm, samples):
    """The gradient flow's rate ρ(κ ∂(Zᵀ∇m)/∂q Z) behind the divergence diagnosis, with the
    NumPy Z and complex-step ν̇_d along each column of Z."""
    errs = []
    for s in samples:
        q, u, kappa = s["q"], s["u"], s["kappa"]
        Z = arm.decomposition(q)["Z"].reshape(arm.n, arm.n - 2)
        A = np.column_stack([np.atleast_1d(arm.null_terms(q, Z[:, j], u, kappa)["nu_d_dot"]) for j in range(arm.n - 2)])
        want = np.abs(np.linalg.eigvals(A)).max()
        errs.append((_close("null_flow_rate", model.null_flow_rate(q, u, kappa), want, s["rtol_z"]), s["rtol_z"]))
    _report("null flow rate", errs)


def test_contact_force_and_forward_dynamics(model, arm, samples):
    contact = model.function("contact_force")
    errs, in_contact = [], 0
    for s in samples:
        theta = model.theta(**unpack_params(s["params"]))  # the reference's defaults for the keys not given
        np.testing.assert_array_equal(theta, pack_params(s["params"]))
        want_f = arm.contact_force(s["q"], s["qd"], s["params"])
        in_contact += bool(np.any(want_f))
        got_f = contact(s["q"], s["qd"], theta)
        if np.any(want_f):
            errs.append(_close("contact_force", got_f, want_f))
        else:
            np.testing.assert_array_equal(got_f, 0.0)
        got = model.forward_dynamics(s["q"], s["qd"], s["tau"], theta)
        errs.append(_close("forward_dynamics", got, arm.forward_dynamics(s["q"], s["qd"], s["tau"], s["params"])))
    assert in_contact >= 10, "the samples should exercise the wall force"
    _report("F, qdd", errs)


def test_control(model, arm, samples):
    """KD-JSD torque and the whole control-log row [tau, u, m, nu, nu_d, cond_ja, cond_linv]."""
    errs = []
    for s in samples:
        theta = model.theta(**unpack_params(s["params"]))
        tau, row = model.control(s["q"], s["qd"], s["t"], s["u"], theta)
        tau_np, row_np = arm.control(s["q"], s["qd"], s["t"], s["u"], s["params"])
        tol = s["rtol_z"]
        errs.append((_close("control tau", tau, tau_np, tol), tol))
        law = Layout(model.control_layout.fields[:-2])  # the law's row; the period appends the force read and τ applied
        assert row.shape == row_np.shape == (law.size,)
        for name, (a, b) in law.offsets().items():
            errs.append((_close(f"control log[{name}]", row[a:b], row_np[a:b], tol), tol))
    _report("control", errs)


# ------------------------------------------------------------------ structural properties


def test_mass_matrix_symmetric_positive_definite(model, arm, samples):
    for s in samples:
        for M in (arm.mass_matrix(s["q"]), model.mass_matrix(s["q"])):
            np.testing.assert_allclose(M, M.T, rtol=0, atol=1e-14 * np.abs(M).max())
            assert np.linalg.eigvalsh(0.5 * (M + M.T)).min() > 0.0


def test_newton_euler_agrees_with_closed_form(arm, samples):
    """Recursive Newton–Euler (a third algorithm): columns of M at qd = 0, h at qdd = 0,
    and tau = M qdd + h in general. The Christoffel route C qd gives the same h."""
    n = arm.n
    for s in samples:
        q, qd, qdd = s["q"], s["qd"], s["qdd"]
        M, h = arm.mass_matrix(q), arm.bias(q, qd)
        cols = np.column_stack([arm.inverse_dynamics(q, np.zeros(n), e) for e in np.eye(n)])
        _close("RNEA M", cols, M, 1e-13)
        _close("RNEA h", arm.inverse_dynamics(q, qd, np.zeros(n)), h, 1e-13)
        _close("RNEA M qdd + h", arm.inverse_dynamics(q, qd, qdd), M @ qdd + h, 1e-13)
        _close("C qd", arm.coriolis_matrix(q, qd) @ qd, h, 1e-13)


def test_mdot_minus_2c_is_skew(model, arm, samples):
    """Passivity: N = Mdot - 2C is skew-symmetric, with C from the Christoffel symbols and
    Mdot from the analytic dM/dq along qd. Mdot is also checked against a central finite
    difference of the *generated* M along qd, with step e = 1e-5: truncation error
    ~ e^2 |M'''| ~ 1e-10, rounding error ~ 1e-16 |M| / e ~ 1e-11. So 1e-8 relative, while a
    wrong dM/dq (e.g. a missing sin term) would be O(1) off."""
    eps = 1e-5
    errs = []
    for s in samples:
        q, qd = s["q"], s["qd"]
        Mdot = arm.mass_matrix_dot(q, qd)
        C = arm.coriolis_matrix(q, qd)
        N = Mdot - 2.0 * C
        scale = max(np.abs(Mdot).max(), np.abs(C).max())
        assert np.abs(N + N.T).max() <= 1e-13 * scale, "Mdot - 2C is not skew-symmetric"
        assert np.abs(Mdot - (C + C.T)).max() <= 1e-13 * scale  # the same identity, as Mdot = C + C^T
        fd = (model.mass_matrix(q + eps * qd) - model.mass_matrix(q - eps * qd)) / (2 * eps)
        errs.append(_close("Mdot vs central difference of generated M", fd, Mdot, 1e-8))
    _report("Mdot finite-difference cross-check", errs)


def test_singular_ja_is_reported(model, arm):
    """J_a = J[:, :2] is singular where joint 1, joint 2 and the tip are collinear:
    det J_a = l_1 sum_{i>=2} l_i sin(theta_i - theta_1). (For n >= 3 that is not "q_2 = 0":
    at q_2 = 0 with the distal joints bent, J_a is regular.) Build such a configuration,
    with the distal joints q_4.. = 0 so that links 3..n act as one straight link of length L.
    The NumPy side raises; the library reports cond_ja = inf or huge. The full J stays
    regular, so this is a singularity of the decomposition, not of the arm."""
    l2, rest = arm.length[1], arm.length[2:].sum()
    q = np.zeros(arm.n)
    q[0], q[1] = 0.3, 0.5
    q[2] = -np.arcsin(l2 * np.sin(q[1]) / rest) - q[1]
    with pytest.raises(SingularityError, match="collinear"):
        arm.decomposition(q)
    cond = model.decomposition(q)["cond_ja"]
    assert not np.isfinite(cond) or cond > 1e12
    assert np.linalg.cond(arm.jacobian(q)) < 1e3  # the arm itself is not singular
    # and at q_2 = 0 with a bent distal joint, J_a is regular
    q_bent = np.array([0.3, 0.0, 0.8] + [0.0] * (arm.n - 3))
    assert arm.decomposition(q_bent)["cond_ja"] < 1e3


def test_reference_is_casadi_free():
    """The oracle must not lean on the symbolic layer: importing it loads no CasADi."""
    code = "import sys, nullimpact.oracle.numpy_reference; assert 'casadi' not in sys.modules, 'casadi imported'"
    subprocess.run([sys.executable, "-c", code], check=True, cwd=Path(__file__).resolve().parents[2])

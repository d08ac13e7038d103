"""Exact (CasADi AD) derivatives in the library agree with central finite differences.

Central difference with step h:  D_h f = (f(x + h) - f(x - h)) / (2h), whose error is

    |D_h f - f'| <= h^2/6 max|f'''|  (truncation)  +  ~eps max|f| / h  (roundoff).

With h = 1e-6 and eps = 2.2e-16 the roundoff term is ~2e-10 |f| and the truncation term is
~2e-13 |f'''|. All functions differenced here are smooth trigonometric/rational expressions
whose derivatives (per radian) are of the size of the function itself away from singularities,
so the total is < 1e-9 relative to the scale max(|f'|, |f|). We allow RTOL = 1e-6 of that scale:
three orders of margin above the bound, and still five or more orders below the O(1) relative
error that any wrong or missing term in an analytic derivative produces.

Quantities that involve Z = [-J_a^-1 J_b; I] (nu_d_dot, zhat_dot_qd) have a pole where J_a is
singular: at distance d ~ 1/cond(J_a) from it, f''' / f' ~ 1/d^2, so the truncation error grows
like (h cond(J_a))^2. We skip configurations with cond(J_a) > 1e4 (there nu_d itself reaches
~1e4 rad/s for kappa = 30 and the FD loses its meaning), and add 10 (h cond)^2 to the tolerance
for the rest: ~1e-9 at the typical cond ~ 10, 1e-3 at the skip limit (observed: 4e-7 at
cond = 9.5e3, so the allowance is an upper bound, not a fudge). The other quantities (p, J qd,
M, h and m = u^T J M^-1 J^T u) do not involve J_a^-1 (M is positive definite everywhere), so
they are tested at every random configuration.
"""

from __future__ import annotations

import numpy as np
import pytest

from _common import unit

N_CONFIGS = 200
H = 1e-6
RTOL = 1e-6
COND_SKIP = 1e4
SEED = 7


def central(f, x, direction, h=H):
    """Central difference of f along `direction` at x."""
    return (np.asarray(f(x + h * direction)) - np.asarray(f(x - h * direction))) / (2 * h)


@pytest.fixture(scope="module")
def configs(model):
    rng = np.random.default_rng(SEED)
    n = model.n
    out = []
    for _ in range(N_CONFIGS):
        q = rng.uniform(-np.pi, np.pi, n)
        qd = unit(rng.normal(size=n)) * rng.uniform(0.2, 2.0)  # |qd| in 0.2 .. 2 rad/s
        u = unit(rng.normal(size=2))
        out.append((q, qd, u, float(model.decomposition(q)["cond_ja"])))
    return out


class Check:
    """Collect |fd - exact| / scale over configurations and assert against per-sample bounds."""

    def __init__(self, what):
        self.what, self.errors, self.differs = what, [], []

    def add(self, fd, exact, f_scale, extra_rtol=0.0, context=""):
        fd, exact = np.atleast_1d(np.asarray(fd, float)), np.atleast_1d(np.asarray(exact, float))
        scale = max(np.max(np.abs(exact)), f_scale)
        err = float(np.max(np.abs(fd - exact)))
        rel = err / scale
        assert rel <= RTOL + extra_rtol, (
            f"{self.what}: |FD - exact| = {err:.3e}, {rel:.2e} of scale {scale:.3e} "
            f"(allowed {RTOL + extra_rtol:.1e}) {context}"
        )
        self.errors.append(rel)
        self.differs.append(bool(np.any(fd != exact)))

    def finish(self, minimum=N_CONFIGS // 2):
        assert len(self.errors) >= minimum, f"{self.what}: only {len(self.errors)} configurations"
        # the comparison is not vacuous: FD is an approximation, not a copy of the exact value
        assert np.mean(self.differs) > 0.9, f"{self.what}: FD bit-identical to the analytic result"
        print(f"{self.what}: {len(self.errors)} configs, max rel FD error {max(self.errors):.2e}")


def test_jacobian_is_dp_dq(model, configs):
    chk = Check("J vs FD of p")
    n = model.n
    for q, _, _, _ in configs:
        J = model.jacobian(q)
        fd = np.column_stack([central(model.fk, q, e) for e in np.eye(n)])
        chk.add(fd, J, np.max(np.abs(model.fk(q))), context=f"q={q}")
    chk.finish()


def test_index_gradient_is_dm_dq(model, configs):
    chk = Check("grad m vs FD of m")
    n = model.n
    for q, _, u, _ in configs:
        grad = model.index_gradient(q, u)
        fd = np.array([central(lambda x: model.index(x, u), q, e) for e in np.eye(n)])
        chk.add(fd, grad, model.index(q, u), context=f"q={q} u={u}")
    chk.finish()


def test_jdot_qd_is_time_derivative_of_J_qd(model, configs):
    chk = Check("Jdot qd vs d/ds J(q + s qd) qd")
    for q, qd, _, _ in configs:
        fd = central(lambda x: model.jacobian(x) @ qd, q, qd)
        chk.add(fd, model.jdot_qd(q, qd), np.max(np.abs(model.jacobian(q) @ qd)), context=f"q={q}")
    chk.finish()


def test_bias_is_christoffel_form(model, configs):
    """h = Mdot qd - 1/2 d(qd^T M qd)/dq, both terms by finite differences of M."""
    chk = Check("h vs FD Christoffel form")
    n = model.n
    for q, qd, _, _ in configs:
        mdot_qd = central(lambda x: model.mass_matrix(x) @ qd, q, qd)
        dT = np.array([central(lambda x: qd @ model.mass_matrix(x) @ qd, q, e) for e in np.eye(n)])
        fd = mdot_qd - 0.5 * dT
        chk.add(fd, model.bias(q, qd), np.max(np.abs(model.mass_matrix(q) @ qd)) * np.max(np.abs(qd)),
                context=f"q={q} qd={qd}")
    chk.finish()


def _pole_rtol(cond):
    """Truncation-error allowance near the J_a pole, (h cond)^2 with a factor 10 of margin."""
    return 10.0 * (H * cond) ** 2


def test_nu_d_dot_is_time_derivative_of_nu_d(model, configs):
    chk = Check("nu_d_dot vs d/ds nu_d(q + s qd)")
    null = model.function("null_terms")
    kappa = 30.0
    for q, qd, u, cond in configs:
        if cond > COND_SKIP:
            continue
        _, nu_d, nu_d_dot, _ = null(q, qd, u, kappa)
        fd = central(lambda x: null(x, qd, u, kappa)[1], q, qd)
        chk.add(fd, nu_d_dot, abs(nu_d) * np.linalg.norm(qd), _pole_rtol(cond), context=f"q={q} cond={cond:.1e}")
    chk.finish()


def test_zhat_dot_qd_is_time_derivative_of_zhat_qd(model, configs):
    chk = Check("Zhat_dot qd vs d/ds Zhat(q + s qd) qd")
    null = model.function("null_terms")
    for q, qd, u, cond in configs:
        if cond > COND_SKIP:
            continue
        zhat_dot_qd = null(q, qd, u, 0.0)[3]
        fd = central(lambda x: model.decomposition(x)["Zhat"] @ qd, q, qd)
        nu = model.decomposition(q)["Zhat"] @ qd
        chk.add(fd, zhat_dot_qd, np.max(np.abs(nu)) * np.linalg.norm(qd), _pole_rtol(cond),
                context=f"q={q} cond={cond:.1e}")
    chk.finish()

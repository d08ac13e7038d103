"""An independent check that q is a local maximiser of m(q; u) on p(q) = p0 (within joint bounds).

IPOPT's `success` flag is one way to accept the initial configuration; when IPOPT stops without
it (a step below what double precision resolves, an iteration limit, …), the point may still be
the maximiser. This module decides from the optimality conditions themselves, evaluated with
exact derivatives (a CasADi Function the caller builds once per robot; numbers only here):

- first order (KKT): p(q) = p0 and ∇m = Jᵀλ + ν. The index gradient has no component along
  the self-motion manifold of the free joints; a joint at (or within BOUND_ZONE of) a bound
  may carry a multiplier ν only of the sign that holds it against the index's pull, and only
  as much as its gap to the bound allows (complementarity, ν·gap ≈ 0);
- second order: the Lagrangian's Hessian ∇²m − Σ λ_i ∇²p_i, reduced to the free joints'
  tangent space Z, is negative semidefinite (the necessary condition of a local maximum, to
  rounding): a minimum or a saddle along the manifold has a positive eigenvalue. Semidefinite,
  not definite: a joint that moves neither the tool point nor the index (a spatial arm's last
  axis through the tool point) is an exactly flat direction of every maximum.

A joint near a bound whose multiplier is ≈ 0 stays free in both tests (its directions are
checked on the whole tangent space, a stronger test than needed).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

REDUCED_GRADIENT_TOL = 1e-6
"""|Zᵀ∇m| / |∇m| above this is not a stationary point. The floor set by double precision is
‖∇²m‖·ulp(|q|) / |∇m|: 2e-8 for the unknown-wall sample (seed 11, #1831) that IPOPT left at
|q| ≈ 2e5 rad (|∇m| = 4.5e-4, ‖∇²L‖ = 2.8); IPOPT's own converged answers reach 1e-8 over
10,000 planar samples. Accepting r costs at most ½ r²|∇m|²/|κ| of index (second order in r),
and 1e-6 is IPOPT's default `acceptable_tol`. The same bound limits a wrong-signed multiplier."""

CURVATURE_TOL = 1e-6
"""The reduced Hessian's largest eigenvalue may exceed 0 by CURVATURE_TOL·‖∇²L‖: the eigenvalues
move by the Hessian's error (Weyl), rounding (1e-15 relative) plus the point's distance from the
stationary point times ∇³L (≲ REDUCED_GRADIENT_TOL relative). A minimum or saddle is far above:
at DDArm-II's maxima over 10,000 unknown-wall samples the eigenvalue is below −0.047·‖∇²L‖."""

RANK_TOL = 1e-6
"""σ_min/σ_max of the free joints' J below this: the null basis from the SVD is off by
≈ ε/(σ_min/σ_max) (Wedin), which must stay far below REDUCED_GRADIENT_TOL; LICQ fails anyway."""

BOUND_ZONE = 1e-2
"""rad: a joint this close to a bound (or past it) may be held by it. IPOPT's interior point
stops μ/ν short of a bound that pulls with ν (μ ≈ tol): 6.7e-5 and 1.7e-3 rad on Panda
unknown-wall samples with weak pulls, where the unaccounted pull shows as a reduced gradient
μ/(gap·|∇m|), 3e-7 at 1.7e-3 rad; beyond 1e-2 rad it stays below 1e-7 for |∇m| ≥ 1e-2.
1e-2 rad is a fifth of the least LIMIT_MARGIN. Whether a gap is small enough for its pull is the
complementarity test's to decide."""

COMPLEMENTARITY_TOL = 1e-6
"""rad: ν·gap / |∇m|, the index that closing the gap would gain, over |∇m|; at most what a
reduced gradient at REDUCED_GRADIENT_TOL gains over one radian (IPOPT's sample: 7e-10 rad)."""

Terms = Callable[[np.ndarray, np.ndarray, np.ndarray], tuple]
"""(q, par, λ) -> (∇m, J, p(q) − p0, ∇²L) with L = m − λᵀ(p(q) − p0): exact derivatives."""


@dataclass(frozen=True)
class Optimality:
    """The measured optimality of one point; `failure` says what is wrong ("" when it passes)."""

    residual: float  # |p(q) − p0|, m
    reduced_gradient: float  # |Zᵀ∇m| / |∇m| over the free joints
    curvature: float  # largest eigenvalue of ZᵀHZ / ‖H‖, ≤ 0 at a maximum (-inf: no free direction)
    rank_ratio: float  # σ_min/σ_max of J over the free joints
    bound_failures: tuple[str, ...] = ()  # joints a bound cannot hold, each said why

    def failure(self, residual_tol: float) -> str:
        """The tests that fail, one phrase each ("" when q passes as a local maximum)."""
        if not np.all(np.isfinite([self.residual, self.reduced_gradient, self.rank_ratio])) or np.isnan(self.curvature):
            return "non-finite q or derivatives"
        reasons = []
        if self.residual > residual_tol:
            reasons.append(f"residual {self.residual:.3e} m > {residual_tol:g} m")
        if self.rank_ratio < RANK_TOL:
            reasons.append(f"J rank-deficient (σ_min/σ_max = {self.rank_ratio:.1e})")
        if self.reduced_gradient > REDUCED_GRADIENT_TOL:
            reasons.append(f"reduced gradient {self.reduced_gradient:.1e} of |∇m| (tolerance {REDUCED_GRADIENT_TOL:g})")
        if self.curvature > CURVATURE_TOL:
            reasons.append(
                f"reduced Hessian eigenvalue {self.curvature:+.1e} of |∇²L| (a minimum or saddle along p(q) = p0)"
            )
        reasons.extend(self.bound_failures)
        return ", ".join(reasons)


NOT_FINITE = Optimality(np.nan, np.nan, np.nan, np.nan)


def _reduced(J: np.ndarray, grad: np.ndarray, free: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """(λ, Z over all joints, σ_min/σ_max) for the free columns of J (Z is zero on fixed joints)."""
    Jf = J[:, free]
    rows = J.shape[0]
    if Jf.shape[1] < rows:
        return np.zeros(rows), np.zeros((J.shape[1], 0)), 0.0
    _, s, vt = np.linalg.svd(Jf)
    ratio = float(s[-1] / s[0]) if s[0] > 0 else 0.0
    lam = np.linalg.lstsq(Jf.T, grad[free], rcond=None)[0]
    Z = np.zeros((J.shape[1], Jf.shape[1] - rows))
    Z[free] = vt[rows:].T
    return lam, Z, ratio


def _bound_gaps(q: np.ndarray, lower: np.ndarray | None, upper: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """(gap to the nearer bound in rad, < 0 past it; +1 where that is the upper bound, −1 the lower)."""
    to_upper = upper - q if upper is not None else np.full(q.size, np.inf)
    to_lower = q - lower if lower is not None else np.full(q.size, np.inf)
    return np.minimum(to_upper, to_lower), np.where(to_upper <= to_lower, 1.0, -1.0)


def _bound_failures(held: np.ndarray, gap: np.ndarray, side: np.ndarray, fixed: np.ndarray, wrong: np.ndarray):
    """One phrase per joint whose bound multiplier has the wrong sign or exceeds what its gap allows."""
    name = {1.0: "upper", -1.0: "lower"}
    out = [f"joint {i + 1} at its {name[side[i]]} bound is pulled off it ({-held[i]:.1e} of |∇m|)" for i in np.flatnonzero(wrong)]
    closing_gain = np.where(fixed, held * np.clip(gap, 0.0, BOUND_ZONE), 0.0)  # ν·gap / |∇m|, rad (fixed: gap ≤ zone)
    for i in np.flatnonzero(closing_gain > COMPLEMENTARITY_TOL):
        out.append(f"joint {i + 1} stops {gap[i]:.1e} rad short of its {name[side[i]]} bound against a pull of {held[i]:.1e} of |∇m|")
    return tuple(out)


def certify_maximum(
    terms: Terms,
    q: np.ndarray,
    par: np.ndarray,
    lower: np.ndarray | None = None,
    upper: np.ndarray | None = None,
) -> Optimality:
    """Measure the first- and second-order optimality of q for max m s.t. p(q) = p0 (lower ≤ q ≤ upper)."""
    grad, J, g, _ = (np.array(x, float) for x in terms(q, par, np.zeros(len(par) // 2)))  # par = (p0, u)
    grad, g = grad.ravel(), g.ravel()
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(grad)) and np.all(np.isfinite(J))):
        return NOT_FINITE
    scale = max(float(np.linalg.norm(grad)), np.finfo(float).tiny)
    gap, side = _bound_gaps(q, lower, upper)
    near = gap <= BOUND_ZONE
    lam, _, _ = _reduced(J, grad, ~near)
    held = side * (grad - J.T @ lam) / scale  # ν / |∇m|, > 0 where the bound holds the joint against the index
    wrong = near & (held < -REDUCED_GRADIENT_TOL)
    fixed = near & (held > REDUCED_GRADIENT_TOL)  # held; a joint with ν ≈ 0 stays free
    lam, Z, ratio = _reduced(J, grad, ~fixed)
    H = np.array(terms(q, par, lam)[3], float)
    if not np.all(np.isfinite(H)):
        return NOT_FINITE
    h_scale = max(float(np.linalg.norm(H, 2)), np.finfo(float).tiny)
    curvature = float(np.linalg.eigvalsh(Z.T @ H @ Z).max()) / h_scale if Z.shape[1] else -np.inf
    return Optimality(
        residual=float(np.linalg.norm(g)),
        reduced_gradient=float(np.linalg.norm(Z.T @ grad)) / scale,
        curvature=curvature,
        rank_ratio=ratio,
        bound_failures=_bound_failures(held, gap, side, fixed, wrong),
    )

"""An independent certificate that q is a strict local maximiser of m(q; u) on p(q) = p0.

IPOPT's `success` flag is one way to accept the initial configuration; when IPOPT stops without
it (a step below what double precision resolves, an iteration limit, …), the point may still be
the maximiser. This module decides from the optimality conditions themselves, evaluated with
exact derivatives (a CasADi Function the caller builds once per robot, numbers only here):

- first order: p(q) = p0, and ∇m = Jᵀλ + ν, i.e. the index gradient has no component along
  the self-motion manifold of the free joints, and a joint held at a bound (ν ≠ 0) is held
  against the pull of the index (the bound's multiplier has the sign of a maximum);
- second order: the Lagrangian's Hessian ∇²m − Σ λ_i ∇²p_i, reduced to that manifold's tangent
  space Z, is negative definite (the sufficient condition for a strict local maximum; a
  minimum or a saddle along the manifold has a non-negative eigenvalue).

Joints at a bound whose multiplier is ≈ 0 stay free in both tests (their critical directions
are checked on the whole tangent space, a stronger test than needed, so still sufficient).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

REDUCED_GRADIENT_TOL = 1e-6
"""|Zᵀ∇m| / |∇m| above this is not a stationary point. The floor set by double precision is
‖∇²m‖·ulp(|q|) / |∇m|: 2e-8 for the unknown-wall sample (seed 11, #1831) IPOPT left at
|q| ≈ 2e5 rad (|∇m| = 4.5e-4, ‖H‖ = 2.8); 1e-6 leaves a factor 50 above it. Accepting r costs
at most ½ r²|∇m|²/|κ| of index (second order in r, < 1e-16 there), and it is the default
`acceptable_tol` IPOPT itself would stop at."""

CURVATURE_TOL = 1e-6
"""The reduced Hessian's largest eigenvalue must be below −CURVATURE_TOL·‖∇²L‖ (definite, not
merely semidefinite): an eigenvalue that small can be rounding or the point's distance from the
maximiser (both ≲ REDUCED_GRADIENT_TOL), so it certifies nothing."""

RANK_TOL = 1e-6
"""σ_min/σ_max of the free joints' J below this: the null basis from the SVD is off by
≈ ε/(σ_min/σ_max) (Wedin), which must stay far below REDUCED_GRADIENT_TOL; LICQ fails anyway."""

ACTIVE_BOUND_TOL = 1e-7
"""rad: a joint this close to a bound (or past it) is at it. IPOPT relaxes bounds by
1e-8·max(1, |bound|) ≤ 6.3e-8 rad for bounds within ±2π."""

Terms = Callable[[np.ndarray, np.ndarray, np.ndarray], tuple]
"""(q, par, λ) -> (∇m, J, p(q) − p0, ∇²L) with L = m − λᵀ(p(q) − p0): exact derivatives."""


@dataclass(frozen=True)
class Optimality:
    """The measured optimality of one point; `failure` says what is wrong ("" when certified)."""

    residual: float  # |p(q) − p0|, m
    reduced_gradient: float  # |Zᵀ∇m| / |∇m| over the free joints
    curvature: float  # largest eigenvalue of ZᵀHZ / ‖H‖ (-inf: no free direction)
    rank_ratio: float  # σ_min/σ_max of J over the free joints
    wrong_bounds: tuple[str, ...] = ()  # "joint 3 (upper)": held at a bound the index pulls it off

    def failure(self, residual_tol: float) -> str:
        """The tests that fail, one phrase each ("" when q is a certified strict local maximum)."""
        if not np.all(np.isfinite([self.residual, self.reduced_gradient, self.rank_ratio])) or np.isnan(self.curvature):
            return "non-finite q or derivatives"
        reasons = []
        if self.residual > residual_tol:
            reasons.append(f"residual {self.residual:.3e} m > {residual_tol:g} m")
        if self.rank_ratio < RANK_TOL:
            reasons.append(f"J rank-deficient (σ_min/σ_max = {self.rank_ratio:.1e})")
        if self.reduced_gradient > REDUCED_GRADIENT_TOL:
            reasons.append(f"reduced gradient {self.reduced_gradient:.1e} of |∇m| (tolerance {REDUCED_GRADIENT_TOL:g})")
        if self.curvature >= -CURVATURE_TOL:
            reasons.append(
                f"reduced Hessian eigenvalue {self.curvature:+.1e} of |∇²L| (not a strict maximum along p(q) = p0)"
            )
        if self.wrong_bounds:
            reasons.append(f"held at a bound the index pulls it away from: {', '.join(self.wrong_bounds)}")
        return ", ".join(reasons)


def _reduced(J: np.ndarray, grad: np.ndarray, free: np.ndarray):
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


def certify_maximum(
    terms: Terms,
    q: np.ndarray,
    par: np.ndarray,
    lower: np.ndarray | None = None,
    upper: np.ndarray | None = None,
) -> Optimality:
    """Measure the first- and second-order optimality of q for max m s.t. p(q) = p0 (lower ≤ q ≤ upper)."""
    n = q.size
    grad, J, g, _ = (np.array(x, float) for x in terms(q, par, np.zeros(len(par) // 2)))  # par = (p0, u)
    grad, g = grad.ravel(), g.ravel()
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(grad)) and np.all(np.isfinite(J))):
        return Optimality(np.nan, np.nan, np.nan, np.nan)
    scale = max(float(np.linalg.norm(grad)), np.finfo(float).tiny)
    at_upper = q >= upper - ACTIVE_BOUND_TOL if upper is not None else np.zeros(n, bool)
    at_lower = q <= lower + ACTIVE_BOUND_TOL if lower is not None else np.zeros(n, bool)
    # ν = ∇m − Jᵀλ on a joint at a bound, signed so that > 0 means "the bound holds it against the index"
    lam, _, _ = _reduced(J, grad, ~(at_upper | at_lower))
    held = (grad - J.T @ lam) * np.where(at_upper, 1.0, -1.0) / scale
    wrong = (at_upper | at_lower) & (held < -REDUCED_GRADIENT_TOL)
    fixed = (at_upper | at_lower) & (held > REDUCED_GRADIENT_TOL)  # strongly active; weakly active stay free
    lam, Z, ratio = _reduced(J, grad, ~fixed)
    H = np.array(terms(q, par, lam)[3], float)
    reduced_hessian = Z.T @ H @ Z
    if not np.all(np.isfinite(H)):
        return Optimality(np.nan, np.nan, np.nan, np.nan)
    h_scale = max(float(np.linalg.norm(H, 2)), np.finfo(float).tiny)
    curvature = float(np.linalg.eigvalsh(reduced_hessian).max()) / h_scale if Z.shape[1] else -np.inf
    return Optimality(
        residual=float(np.linalg.norm(g)),
        reduced_gradient=float(np.linalg.norm(Z.T @ grad)) / scale,
        curvature=curvature,
        rank_ratio=ratio,
        wrong_bounds=tuple(f"joint {i + 1} ({'upper' if at_upper[i] else 'lower'})" for i in np.flatnonzero(wrong)),
    )

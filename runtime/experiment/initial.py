"""Initial configuration: the index maximiser on the self-motion manifold through p(0).

Solves  max_q m(q; u)  s.t.  p(q) = p(0)  with CasADi's IPOPT and exact derivatives
(CasADi differentiates the symbolic model). The solver is built once per robot,
with p(0) and u as parameters, so sweeps pay only the solve. A solution is accepted on
IPOPT's success, or, when IPOPT stops without it, on an independent check of the first- and
second-order optimality conditions (optimality.py).
"""

from __future__ import annotations

import io
import math
import re
import signal
import threading
from contextlib import contextmanager, redirect_stderr, redirect_stdout
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING, Any

import numpy as np

from nullimpact.description.planar import DDARM_II, PAPER_Q0, RobotSpec
from nullimpact.errors import NullimpactError
from nullimpact.experiment.optimality import certify_maximum

if TYPE_CHECKING:
    from nullimpact.description.robot import Robot

RESIDUAL_TOL = 1e-8  # m: p(q0) must hit the start point this closely


class InitialConfigError(NullimpactError):
    """The start point is unreachable or the optimiser failed."""


def workspace_bounds(spec: RobotSpec) -> tuple[float, float]:
    """Inner and outer radius of the annulus the tip can reach."""
    lengths = [link.length for link in spec.links]
    outer = sum(lengths)
    inner = max(0.0, 2 * max(lengths) - outer)
    return inner, outer


def check_reachable(spec: RobotSpec, point: np.ndarray, margin: float = 1e-6) -> None:
    """Raise with the reach and the distance when `point` is outside the workspace."""
    inner, outer = workspace_bounds(spec)
    dist = float(np.hypot(*point))
    if dist > outer - margin or dist < inner + margin:
        raise InitialConfigError(
            f"start point ({point[0]:g}, {point[1]:g}) is at distance {dist:.4f} m from the base, "
            f"outside the workspace of {spec.name!r} (reach {inner:.4f} to {outer:.4f} m)"
        )


def path_arc_length(t: np.ndarray, speed: float, ramp: float) -> np.ndarray:
    """Arc length s(t) of the desired path: `nullimpact.symbolic.trajectory.speed_profile` in numpy, for checks
    before a run (tests/integration/test_run_guards.py compares the two)."""
    tau = np.clip(t / ramp, 0.0, 1.0)
    return np.where(t >= ramp, 0.5 * speed * ramp + speed * (t - ramp), speed * ramp * tau**4 * (2.5 - 3 * tau + tau**2))


def path_leaves_workspace(spec: RobotSpec, start: np.ndarray, direction: np.ndarray, speed: float, ramp: float,
                          duration: float, wall_point: np.ndarray, wall_normal: np.ndarray,
                          points: int = 400) -> tuple[float, float] | None:
    """(t, distance from the base) where the point the task law pulls the tip to first leaves the
    workspace annulus, or None: p_d(t), or past the wall its projection on the wall, where the
    tip slides. Out there the arm can only stretch or fold into a singular configuration."""
    inner, outer = workspace_bounds(spec)
    t = np.linspace(0.0, duration, points)
    p = start[None, :] + path_arc_length(t, speed, ramp)[:, None] * direction[None, :]
    depth = (p - wall_point[None, :]) @ wall_normal
    p = p - np.minimum(depth, 0.0)[:, None] * wall_normal[None, :]  # held on the wall's surface
    dist = np.hypot(p[:, 0], p[:, 1])
    out = np.flatnonzero((dist > outer) | (dist < inner))
    return (float(t[out[0]]), float(dist[out[0]])) if out.size else None


def paper_q0(spec: Robot) -> np.ndarray:
    """The paper's q(0); defined for DDArm-II only."""
    if spec != DDARM_II:
        raise InitialConfigError(f"q0 = 'paper' is defined only for DDArm-II, not {spec.name!r}")
    return np.array(PAPER_Q0)


def seed_configuration(spec: RobotSpec, point: np.ndarray) -> np.ndarray:
    """A starting guess for IPOPT: the paper's q(0) for DDArm-II, else an elbow-up fold."""
    if spec == DDARM_II:
        return np.array(PAPER_Q0)
    n = spec.n
    q = np.full(n, 2.0 / n)
    q[0] = math.atan2(point[1], point[0]) - 0.5
    return q


@contextmanager
def _deferred_interrupt():
    """Hold Ctrl-C until a CasADi exchange (an IPOPT solve, a few ms) returns, then raise it.

    CasADi would otherwise catch the KeyboardInterrupt inside the solve and report
    it as a solver failure, or re-raise it from its wrappers as a SystemError.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: pending.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if pending:
        raise KeyboardInterrupt


def _first_warning(text: str) -> str:
    """CasADi's first warning, cut to its message ("…: NaN detected for output grad_f_x …")."""
    match = re.search(r'WARNING\("(.*?)"\)', text)
    return f" (CasADi: {match[1][:160]})" if match else ""


@dataclass(frozen=True)
class IndexMaxProblem:
    """IPOPT for max m(q; u) s.t. p(q) = p0, and the exact terms that certify its answer."""

    solver: Any  # CasADi nlpsol: x0, p = (p0, u), lbg = ubg = 0 (lbx, ubx) -> x, g
    terms: Any  # CasADi Function (q, par, λ) -> (∇m, J, p(q) − p0, ∇²(m − λᵀ(p − p0)))
    robust: Any  # the same NLP with IPOPT's adaptive barrier: the fallback when `solver`'s answer is refused


def _index_max_problem(model, impact_index, name: str, tol: float) -> IndexMaxProblem:
    """The problem with p0 and u (m each) as the parameter vector."""
    import casadi as ca

    m = model.p.shape[0]
    par = ca.SX.sym("par", 2 * m)  # p0 (m), u (m)
    u = par[m:] / ca.norm_2(par[m:])
    index, constraint = impact_index(model, u), model.p - par[:m]
    lam = ca.SX.sym("lam", m)
    lagrangian_hessian = ca.hessian(index - ca.dot(lam, constraint), model.q)[0]
    terms = ca.Function(
        f"{name}_terms", [model.q, par, lam], [ca.gradient(index, model.q), model.J, constraint, lagrangian_hessian]
    )
    nlp = {"x": model.q, "p": par, "f": -index, "g": constraint}
    opts: dict[str, Any] = {
        "ipopt.print_level": 0,
        "ipopt.tol": tol,
        "ipopt.constr_viol_tol": 1e-12,
        "ipopt.max_iter": 500,
        "ipopt.sb": "yes",
        "print_time": False,
    }
    robust = ca.nlpsol(f"{name}_adaptive", "ipopt", nlp, {**opts, "ipopt.mu_strategy": "adaptive"})
    return IndexMaxProblem(ca.nlpsol(name, "ipopt", nlp, opts), terms, robust)


def _solve(solver, seed: np.ndarray, par: np.ndarray, **bounds) -> tuple[np.ndarray, float, dict, str]:
    """(q, |p(q) − p0|, IPOPT stats, CasADi's first warning) of one solve, Ctrl-C held, output captured."""
    casadi_says = io.StringIO()  # CasADi's warning lines must not precede (or replace) our one line
    with _deferred_interrupt():  # CasADi's own conversions turn a Ctrl-C into a SystemError too
        with redirect_stdout(casadi_says), redirect_stderr(casadi_says):
            sol = solver(x0=seed, p=par, lbg=0, ubg=0, **bounds)
        q = np.array(sol["x"]).ravel()
        residual = float(np.linalg.norm(np.array(sol["g"]).ravel()))
        stats = solver.stats()
    ok = stats.get("success", False) and np.all(np.isfinite(q)) and residual <= RESIDUAL_TOL
    return q, residual, stats if ok else {**stats, "failed": True}, _first_warning(casadi_says.getvalue())


def _certified_solve(problem: IndexMaxProblem, seed: np.ndarray, par: np.ndarray, wrap: bool,
                     **bounds) -> tuple[np.ndarray | None, float, dict, str, str]:
    """(q or None, and the first solve's residual, stats, warning and refusal): IPOPT's answer if
    accepted, else the first accepted of two retries, the same solver from that answer (thousands
    of turns away sin and cos lose digits: wrapped, it polishes), then IPOPT's adaptive barrier from
    the seed (the monotone one can end in a local infeasibility, e.g. iiwa14 study sample 57)."""
    q, residual, stats, warning = _solve(problem.solver, seed, par, **bounds)
    q = _wrapped(q) if wrap else q  # checked as returned: IPOPT may end many turns away
    refusal = _refusal(problem, q, par, stats, **bounds)
    if not refusal:
        return q, residual, stats, warning, ""
    for solver, start in ((problem.solver, q), (problem.robust, seed)):
        again, _, stats_again, _ = _solve(solver, start, par, **bounds)
        again = _wrapped(again) if wrap else again
        if not _refusal(problem, again, par, stats_again, **bounds):
            return again, residual, stats, warning, ""
    return None, residual, stats, warning, refusal


def _refusal(problem: IndexMaxProblem, q: np.ndarray, par: np.ndarray, stats: dict, **bounds) -> str:
    """Why q is refused ("" when accepted): IPOPT succeeded, or the optimality check passes."""
    if not stats.get("failed"):
        return ""
    with _deferred_interrupt():
        certificate = certify_maximum(problem.terms, q, par, bounds.get("lbx"), bounds.get("ubx"))
    failure = certificate.failure(RESIDUAL_TOL)
    return failure and f"; independent optimality check: {failure}"


@lru_cache(maxsize=16)
def _problem(spec: RobotSpec) -> IndexMaxProblem:
    from nullimpact.symbolic.models.planar import build_arm, impact_index

    return _index_max_problem(build_arm(spec), impact_index, "q0_index_max", 1e-12)


def _wrapped(q: np.ndarray) -> np.ndarray:
    """The same configuration with every angle in [−π, π)."""
    return (q + np.pi) % (2 * np.pi) - np.pi


def optimal_q0(
    spec: RobotSpec, point: np.ndarray, u: np.ndarray, seed: np.ndarray | None = None
) -> np.ndarray:
    """Local maximiser of m(q; u) with p(q) = point, started from `seed`."""
    point = np.asarray(point, float)
    check_reachable(spec, point)
    seed = seed_configuration(spec, point) if seed is None else np.asarray(seed, float)
    problem, par = _problem(spec), np.concatenate([point, u])
    q, residual, stats, warning, refusal = _certified_solve(problem, seed, par, wrap=True)
    if q is None:
        raise InitialConfigError(
            f"IPOPT could not place the tip at ({point[0]:g}, {point[1]:g}) while maximising the "
            f"index: status {stats.get('return_status')!r}, residual |p(q) - p0| = {residual:.3e} m"
            + refusal + warning
        )
    return q


LIMIT_MARGIN_SHARE = 0.05
"""Share of each joint's range that IPOPT's bounds keep from either limit, so a run starts with
room to move: the null motion and the impact push joints, and a start on the limit's edge stops
the run at once (`joint_limit`)."""
LIMIT_MARGIN = 0.05  # rad: the least margin, for joints with a narrow range


@lru_cache(maxsize=8)
def _spatial_problem(chain) -> IndexMaxProblem:
    from nullimpact.symbolic.models.interface import impact_index
    from nullimpact.symbolic.models.spatial import build_spatial

    return _index_max_problem(build_spatial(chain), impact_index, "q0_index_max_spatial", 1e-10)


def spatial_bounds(chain) -> tuple[np.ndarray, np.ndarray]:
    """IPOPT's box: each joint's URDF range shrunk at both ends by LIMIT_MARGIN_SHARE of its
    width, at least LIMIT_MARGIN (continuous: ±2π)."""
    finite = np.isfinite(chain.lower) & np.isfinite(chain.upper)
    width = np.where(finite, chain.upper - chain.lower, 0.0)
    margin = np.maximum(LIMIT_MARGIN, LIMIT_MARGIN_SHARE * width)
    lower = np.where(finite, chain.lower + margin, -2 * np.pi)
    upper = np.where(finite, chain.upper - margin, 2 * np.pi)
    return lower, upper


def optimal_q0_spatial(chain, point: np.ndarray, u: np.ndarray, seed: np.ndarray) -> np.ndarray:
    """Local maximiser of m(q; u) with p(q) = point within the joint limits (less a margin), from `seed`."""
    point = np.asarray(point, float)
    lower, upper = spatial_bounds(chain)
    seed = np.clip(np.asarray(seed, float), lower, upper)
    problem, par, bounds = _spatial_problem(chain), np.concatenate([point, u]), {"lbx": lower, "ubx": upper}
    q, residual, stats, warning, refusal = _certified_solve(problem, seed, par, wrap=False, **bounds)
    if q is None:
        raise InitialConfigError(
            f"IPOPT could not place the tool point at {np.round(point, 4).tolist()} within the joint "
            f"limits from the seed {np.round(seed, 3).tolist()} (q0_seed): status "
            f"{stats.get('return_status')!r}, residual |p(q) - p0| = {residual:.3e} m" + refusal + warning
        )
    return q

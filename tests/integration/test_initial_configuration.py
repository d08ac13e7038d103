"""The initial configuration: IPOPT's answer, or, when IPOPT stops without success, one that an
independent optimality check (runtime/experiment/optimality.py) accepts as a local maximum.

The facts are checked with the compiled runtime model (fk, J, m, ∇m from the generated C), not
with the check's own CasADi terms: the tangent of the self-motion manifold from the SVD of J,
motion along it by a tangent step and a Gauss-Newton re-projection onto p(q) = p0.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from nullimpact.description.planar import DDARM_II
from nullimpact.description.scenario import default_scenario
from nullimpact.experiment import initial
from nullimpact.experiment.initial import RESIDUAL_TOL, InitialConfigError, optimal_q0, optimal_q0_spatial
from nullimpact.experiment.optimality import REDUCED_GRADIENT_TOL, certify_maximum
from nullimpact.studies.unknown_wall import unknown_wall_spec
from nullimpact.sweeps.spec import apply_parameters, sample_parameters

STEP = 1e-3
"""rad along the manifold for the local-maximum test. Near a maximum with curvature κ ≈ 0.05–0.2
(DDArm-II at its maxima) m drops by ½κ·STEP² ≈ 3e-8–1e-7, eight orders above the rounding of m
(≈ 1e-16), while the first-order term r·|∇m|·STEP at r ≤ 1e-6 is ≤ 1e-12."""


def _sample(seed: int, index: int) -> tuple[np.ndarray, np.ndarray]:
    """(start point, u) of one unknown-wall sample, as the velocity strategies use them."""
    spec = unknown_wall_spec(2500, seed)
    sc = apply_parameters(spec.base.to_dict(), {**sample_parameters(spec)[index], "strategy": "velocity"})
    return np.asarray(sc.trajectory.start, float), sc.initial_index_direction()


def _tangent(model, q: np.ndarray, like: np.ndarray | None = None) -> np.ndarray:
    """The unit tangent of the (1-D) self-motion manifold at q, oriented like `like`."""
    t = np.linalg.svd(model.jacobian(q))[2][-1]
    return -t if like is not None and t @ like < 0 else t


def _project(model, q: np.ndarray, point: np.ndarray) -> np.ndarray:
    """Gauss-Newton back onto p(q) = point (quadratic: a few steps reach rounding)."""
    for _ in range(12):
        q = q - np.linalg.lstsq(model.jacobian(q), model.fk(q) - point, rcond=None)[0]
    assert np.linalg.norm(model.fk(q) - point) < 1e-13
    return q


def _along(model, q: np.ndarray, point: np.ndarray, s: float, like: np.ndarray | None = None) -> np.ndarray:
    return _project(model, q + s * _tangent(model, q, like), point)


def _slope(model, q: np.ndarray, u: np.ndarray, like: np.ndarray | None = None) -> float:
    """dm/ds along the manifold's unit tangent, relative to |∇m|."""
    grad = model.index_gradient(q, u)
    return float(grad @ _tangent(model, q, like)) / float(np.linalg.norm(grad))


def _assert_local_max(model, q: np.ndarray, point: np.ndarray, u: np.ndarray) -> None:
    assert np.linalg.norm(model.fk(q) - point) <= RESIDUAL_TOL
    assert abs(_slope(model, q, u)) <= REDUCED_GRADIENT_TOL
    m0 = model.index(q, u)
    for s in (STEP, -STEP):
        assert model.index(_along(model, q, point, s), u) < m0 - 1e-9, f"m does not fall at s = {s}"


def _problem_and_par(point: np.ndarray, u: np.ndarray):
    return initial._problem(DDARM_II), np.concatenate([point, u])


def test_sample_1831_of_seed_11_is_accepted_as_the_local_maximum(model):
    """IPOPT ends this one with 'Search_Direction_Becomes_Too_Small' at |q| ≈ 2e5 rad (where
    double precision cannot resolve its 1e-12 tolerance); the point is the maximiser."""
    point, u = _sample(11, 1831)
    problem, par = _problem_and_par(point, u)
    _, _, stats, _ = initial._solve(problem.solver, initial.seed_configuration(DDARM_II, point), par)
    assert stats.get("failed"), "the regression case: IPOPT must stop without success here"
    q0 = optimal_q0(DDARM_II, point, u)
    assert np.all(np.abs(q0) <= np.pi)
    _assert_local_max(model, q0, point, u)


def test_a_refused_answer_many_turns_away_is_polished_from_its_wrapped_angles(tmp_path):
    """A 5-link arm with 0.05 m links (inside the robot property's bounds): from the elbow-up seed
    IPOPT drifts to |q| ≈ 5e3 rad and stops with 'Search_Direction_Becomes_Too_Small', its point
    refused by the check (reduced gradient 2.2e-6 of |∇m| there). The same point with its angles
    wrapped, solved again, is the local maximum by the independent test."""
    from _common import odd_five_link
    from conftest import SPATIAL_TEST_FLAGS
    from nullimpact import load_model
    from nullimpact.build.key import BuildOptions

    spec = odd_five_link()
    study = unknown_wall_spec(150, None, default_scenario(spec))  # its study's sample 64 (seed 2026)
    sc = apply_parameters(study.base.to_dict(), {**sample_parameters(study)[64], "strategy": "velocity"})
    point, u = np.asarray(sc.trajectory.start, float), sc.initial_index_direction()
    problem, par = initial._problem(spec), np.concatenate([point, u])
    q, _, stats, _ = initial._solve(problem.solver, initial.seed_configuration(spec, point), par)
    assert stats.get("failed") and np.abs(q).max() > 100, "the regression case: IPOPT must end far away, unsuccessful"
    assert initial._refusal(problem, (q + np.pi) % (2 * np.pi) - np.pi, par, stats), "…and its point must be refused"
    q0 = optimal_q0(spec, point, u)
    assert np.all(np.abs(q0) <= np.pi)
    _assert_local_max(load_model(spec, options=BuildOptions(flags=SPATIAL_TEST_FLAGS), root=tmp_path), q0, point, u)


def test_the_paper_scenario_keeps_ipopts_answer_bit_for_bit(model):
    """Where IPOPT succeeds nothing changes: optimal_q0 returns IPOPT's solution (wrapped to
    (−π, π]) exactly, and that solution is a local maximum by the independent test."""
    sc = replace(default_scenario(), trajectory=replace(default_scenario().trajectory, alpha_deg=45.0))
    point, u = np.asarray(sc.trajectory.start, float), sc.initial_index_direction()
    problem, par = _problem_and_par(point, u)
    q, _, stats, _ = initial._solve(problem.solver, initial.seed_configuration(DDARM_II, point), par)
    assert stats["success"] and not stats.get("failed")
    q0 = optimal_q0(DDARM_II, point, u)
    assert np.array_equal(q0, (q + np.pi) % (2 * np.pi) - np.pi)
    _assert_local_max(model, q0, point, u)


def _walk_to_minimum(model, q_max: np.ndarray, point: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The nearest local minimum of m along the manifold from a maximum: walk downhill in steps of
    0.05 rad until the slope turns, then bisect the slope's sign change to rounding."""
    t = _tangent(model, q_max)
    q = _along(model, q_max, point, 0.05, t)
    t = _tangent(model, q, t)
    for _ in range(400):
        if _slope(model, q, u, t) > 0:  # walk so that m falls
            t = -t
        q_next = _along(model, q, point, 0.05, t)
        if _slope(model, q_next, u, t) > 0:
            break
        q = q_next
    else:
        pytest.fail("no minimum within 20 rad of travel")
    lo, hi = 0.0, 0.05
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if _slope(model, _along(model, q, point, mid, t), u, t) > 0 else (mid, hi)
    return _along(model, q, point, lo, t)


def test_the_check_refuses_points_that_are_not_a_local_maximum(model):
    point, u = _sample(11, 1831)
    problem, par = _problem_and_par(point, u)
    q_max = optimal_q0(DDARM_II, point, u)
    assert certify_maximum(problem.terms, q_max, par).failure(RESIDUAL_TOL) == ""

    off = q_max + np.array([1e-6, 0.0, 0.0])  # off the manifold by ~1e-7 m
    assert "residual" in certify_maximum(problem.terms, off, par).failure(RESIDUAL_TOL)

    sloped = _along(model, q_max, point, 0.3)  # on the manifold, not stationary
    assert abs(_slope(model, sloped, u)) > 1e-3
    assert "reduced gradient" in certify_maximum(problem.terms, sloped, par).failure(RESIDUAL_TOL)

    q_min = _walk_to_minimum(model, q_max, point, u)  # stationary, but m rises both ways
    assert abs(_slope(model, q_min, u)) <= REDUCED_GRADIENT_TOL
    for s in (STEP, -STEP):
        assert model.index(_along(model, q_min, point, s), u) > model.index(q_min, u)
    failure = certify_maximum(problem.terms, q_min, par).failure(RESIDUAL_TOL)
    assert "reduced Hessian" in failure and "reduced gradient" not in failure


def test_a_bound_must_hold_the_joint_against_the_index(model):
    """A non-stationary point on the manifold with joint 1 pinned by a bound: 3 joints − 2
    constraints − 1 pinned leave no free direction, so it is a (vertex) maximum of the bounded
    problem exactly when the one feasible move (q1 back inside) lowers m."""
    point, u = _sample(11, 1831)
    problem, par = _problem_and_par(point, u)
    q = _along(model, optimal_q0(DDARM_II, point, u), point, 0.3)
    t_down = _tangent(model, q)
    t_down = -t_down if t_down[0] > 0 else t_down  # moves q1 down: inside from an upper bound
    rate_down = float(model.index_gradient(q, u) @ t_down)
    assert abs(rate_down) > 1e-6
    inf = np.full(3, np.inf)
    at_q1 = np.array([q[0], np.inf, np.inf])
    upper = certify_maximum(problem.terms, q, par, lower=-inf, upper=at_q1).failure(RESIDUAL_TOL)
    lower = certify_maximum(problem.terms, q, par, lower=at_q1 * [1, -1, -1], upper=inf).failure(RESIDUAL_TOL)
    held, pulled = (upper, lower) if rate_down < 0 else (lower, upper)
    assert held == ""
    assert "pulled off it" in pulled

    # the holding bound 1 mrad beyond q1: m still rises towards it, so q is short of the maximum
    toward = -t_down if rate_down < 0 else t_down
    assert model.index(_along(model, q, point, 1e-4, toward), u) > model.index(q, u)
    beyond = at_q1 + np.array([1e-3 if rate_down < 0 else -1e-3, 0.0, 0.0])
    bounds = {"lower": -inf, "upper": beyond} if rate_down < 0 else {"lower": beyond * [1, -1, -1], "upper": inf}
    assert "short of its" in certify_maximum(problem.terms, q, par, **bounds).failure(RESIDUAL_TOL)


def test_a_refused_point_keeps_the_one_line_error_and_says_why(model, monkeypatch):
    point, u = _sample(11, 1831)
    sloped = _along(model, optimal_q0(DDARM_II, point, u), point, 0.3)
    stats = {"failed": True, "return_status": "Maximum_Iterations_Exceeded"}
    monkeypatch.setattr(initial, "_solve", lambda *args, **kw: (sloped, 1e-15, stats, ""))
    with pytest.raises(InitialConfigError) as err:
        optimal_q0(DDARM_II, point, u)
    text = str(err.value)
    assert "\n" not in text and text.startswith("IPOPT could not place the tip at (0, 0.15)")
    assert "'Maximum_Iterations_Exceeded'" in text and "independent optimality check: reduced gradient" in text


def test_spatial_ipopt_answer_passes_the_check_and_a_failed_status_is_checked(monkeypatch):
    """Panda's default scenario: IPOPT's converged answer passes the bounded check too, so a
    non-success status with that same point is accepted; a point off the manifold is refused."""
    from nullimpact.description.robot import load_robot

    chain = load_robot("panda")
    sc = default_scenario(chain)
    point, u, seed = np.asarray(sc.trajectory.start, float), sc.initial_index_direction(), np.asarray(sc.q0_seed)
    q = optimal_q0_spatial(chain, point, u, seed)
    lower, upper = initial.spatial_bounds(chain)
    problem = initial._spatial_problem(chain)
    assert certify_maximum(problem.terms, q, np.concatenate([point, u]), lower, upper).failure(RESIDUAL_TOL) == ""
    stats = {"failed": True, "return_status": "Search_Direction_Becomes_Too_Small"}
    monkeypatch.setattr(initial, "_solve", lambda *args, **kw: (q, 0.0, stats, ""))
    assert np.array_equal(optimal_q0_spatial(chain, point, u, seed), q)
    monkeypatch.setattr(initial, "_solve", lambda *args, **kw: (q + 1e-4, 0.0, stats, ""))
    with pytest.raises(InitialConfigError, match="independent optimality check: residual"):
        optimal_q0_spatial(chain, point, u, seed)


def test_a_local_infeasibility_is_retried_with_the_adaptive_barrier(monkeypatch):
    """iiwa14, its study's sample 57 (seed 2026): from the robot's seed, whose tool point is the
    start, IPOPT's monotone barrier ends 'Infeasible_Problem_Detected' 0.23 m off the point. The
    adaptive barrier from the same seed finds the constrained maximum, which the check accepts.
    The case was found with the bounds 0.05 rad inside every limit, which it keeps (the retry is
    what is tested; the default margin, a share of each range, no longer meets this sample)."""
    monkeypatch.setattr(initial, "LIMIT_MARGIN_SHARE", 0.0)
    from nullimpact.description.robot import load_robot

    chain = load_robot("iiwa14")
    study = unknown_wall_spec(200, None, default_scenario(chain))
    sc = apply_parameters(study.base.to_dict(), {**sample_parameters(study)[57], "strategy": "velocity"})
    point, u, seed = np.asarray(sc.trajectory.start, float), sc.initial_index_direction(), np.asarray(sc.q0_seed)
    lower, upper = initial.spatial_bounds(chain)
    problem, par = initial._spatial_problem(chain), np.concatenate([point, u])
    q, residual, stats, _ = initial._solve(problem.solver, np.clip(seed, lower, upper), par, lbx=lower, ubx=upper)
    assert stats.get("failed") and residual > 0.1, "the regression case: the first solve must end infeasible"
    q0 = optimal_q0_spatial(chain, point, u, seed)
    assert np.all((lower <= q0) & (q0 <= upper))
    assert certify_maximum(problem.terms, q0, par, lower, upper).failure(RESIDUAL_TOL) == ""

"""Drives as on the datasheet (issue 26) on the session's Panda library (conftest `panda_model`):
torques clipped at the URDF effort, the null flows' joint speeds capped at the URDF velocity, and
the `velocity_limit` fault past (1 + limits.velocity_tolerance) × the limit; drives "ideal" leave
the paper flow as it was.

The Panda runs here take 0.1–0.5 s each (1.5 s of simulated time, -O0 build)."""

from __future__ import annotations

import re

import numpy as np
import pytest

from nullimpact.description.scenario import Scenario, default_scenario, with_values
from nullimpact.experiment.run import RunResult, run_scenario
from nullimpact.vocab import Status

FAULT = re.compile(
    r"joint (?P<joint>\S+) exceeded its velocity limit (?P<limit>[\d.]+) rad/s by more than "
    r"limits\.velocity_tolerance = (?P<tol>\S+) at t = (?P<t>[\d.]+) s: q̇ = (?P<value>-?[\d.]+) rad/s"
)


@pytest.fixture(scope="module")
def base(panda_model) -> Scenario:
    sc = default_scenario(panda_model.robot)
    assert sc.limits.drives == "datasheet" and sc.limits.clip_torques and sc.datasheet_drives
    return sc


def _column(res: RunResult, name: str) -> np.ndarray:
    a, b = res.model.control_layout.offsets()[name]
    return res.raw.ctrl[:, a:b]


def _qd(res: RunResult) -> np.ndarray:
    a, b = res.model.substep_layout.offsets()["qd"]
    return res.raw.sub[:, a:b]


def _limits(model) -> tuple[np.ndarray, np.ndarray]:
    """(velocity, effort) per joint, from the URDF joints the chain was read from."""
    joints = model.robot.joints
    velocity, effort = np.array([j.velocity for j in joints]), np.array([j.effort for j in joints])
    np.testing.assert_array_equal(velocity, np.asarray(model.robot.velocity_limits, float))
    return velocity, effort


def _null_joint_speeds(res: RunResult) -> np.ndarray:
    """|Z ν_d| per period and joint: the joint velocity the null flow commands (the paper flow's
    ν_d lives in Z's coordinates; the stable flow logs ν_d = ẐV with V in the null space, and
    ZẐ = I − J#J is the projector on it, so Z ν_d = V)."""
    m, N = res.model, res.model.substeps
    r = m.n - m.task_dim
    nu_d = _column(res, "nu_d")
    out = np.empty((len(nu_d), m.n))
    for k in range(len(nu_d)):
        Z = np.reshape(m.decomposition(res.raw.sub[k * N, : m.n])["Z"], (m.n, r))
        out[k] = np.abs(Z @ nu_d[k])
    return out


OK_RUNS: dict[str, dict[str, object]] = {
    "default": {},  # the stable flow, the default Panda scenario
    "stiff-gains": {"gains.kp": [600.0] * 3, "gains.kd": [50.0] * 3},  # demands ~2.3× the efforts: the clip binds
    "paper-flow": {"gains.null_flow": "paper", "limits.velocity_tolerance": 0.5},  # capped paper flow, 1.24× a limit
}


@pytest.mark.parametrize("case", list(OK_RUNS))
def test_an_ok_run_stays_within_the_datasheet(panda_model, base, case):
    """No substep's |q̇_i| above (1 + tolerance)·limit_i, no applied |τ_i| above the effort (the
    clip is exact: no slack), τ_applied = clip(τ) exactly, and the null flow's commanded joint
    speeds under the caps (null_speed_share × limit)."""
    sc = with_values(base, OK_RUNS[case], "test")
    res = run_scenario(sc)
    assert res.raw.status == Status.OK, res.raw.message
    assert len(res.raw.ctrl) == sc.timing.n_periods and res.episodes, "a whole run with impacts"
    velocity, effort = _limits(panda_model)
    speed = np.abs(_qd(res)).max(axis=0)
    assert np.all(speed <= (1 + sc.limits.velocity_tolerance) * velocity), speed / velocity
    tau, applied = _column(res, "tau"), _column(res, "tau_applied")
    assert np.all(np.abs(applied) <= effort)
    np.testing.assert_array_equal(applied, np.clip(tau, -effort, effort))
    if case == "stiff-gains":
        assert (np.abs(tau) > effort).any(axis=1).sum() > 100, "the clip binds in many periods"
    caps = panda_model.robot.null_speed_share * velocity
    assert np.all(_null_joint_speeds(res) <= caps * (1 + 1e-9))


def _fault_reference(sc: Scenario) -> RunResult:
    """The same run with the largest tolerance (10: 11× the limit): the speed caps and clipping
    are the same (they follow `drives`, not the tolerance), so the motion is the same and only
    the verdict's cut moves, later (on the fast path the arm goes on to 24 rad/s on joint 3)."""
    return run_scenario(with_values(sc, {"limits.velocity_tolerance": 10.0}, "test"))


@pytest.mark.parametrize("values", [{"limits.velocity_tolerance": 0.0}, {"trajectory.speed": 0.8}],
                         ids=["no-tolerance", "fast-path"])
def test_a_joint_past_its_limit_ends_the_run_velocity_limit(panda_model, base, values):
    """The status, and a message naming the joint, the time and q̇ that the full log confirms:
    the first substep where some |q̇_i| > (1 + tol)·limit_i, of that joint, at that time, with that
    value (to the message's digits); the fault run's log is the full one cut before that period."""
    sc = with_values(base, values, "test")
    res = run_scenario(sc)
    assert res.raw.status == Status.VELOCITY_LIMIT, (res.raw.status, res.raw.message)
    match = FAULT.fullmatch(res.raw.message.split(" (a drive fault)")[0])
    assert match and res.raw.message.endswith("(a drive fault)"), res.raw.message
    ref = _fault_reference(sc)
    velocity, _ = _limits(panda_model)
    tol = sc.limits.velocity_tolerance
    qd = _qd(ref)
    over = np.abs(qd) > (1 + tol) * velocity
    row = int(np.flatnonzero(over.any(axis=1))[0])
    assert len(qd) > row + panda_model.substeps, "the reference runs past the fault"
    joint = int(np.flatnonzero(over[row])[0])
    N, h = panda_model.substeps, sc.timing.dt / panda_model.substeps
    assert match["joint"] == panda_model.robot.joint_names[joint]
    assert match["limit"] == f"{velocity[joint]:.4f}" and float(match["tol"]) == tol
    assert match["t"] == f"{row * h:.5f}" and match["value"] == f"{qd[row, joint]:.4f}"
    assert abs(float(match["value"])) > (1 + tol) * velocity[joint] - 5e-5  # the value printed is past the limit
    kept = len(res.raw.sub)
    assert kept == (row // N) * N
    np.testing.assert_array_equal(res.raw.sub, ref.raw.sub[:kept])
    assert np.all(np.abs(_qd(res)) <= (1 + tol) * velocity), "the kept log is within the limits"


def test_a_velocity_fault_needs_datasheet_drives(base):
    """With drives "ideal" the same fast path is not cut: no drive, no fault (max_joint_speed still guards)."""
    res = run_scenario(with_values(base, {"trajectory.speed": 0.8, "limits.drives": "ideal"}, "test"))
    assert res.raw.status != Status.VELOCITY_LIMIT, res.raw.message


def _paper_scales(res: RunResult) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per period: the paper flow's raw ν_d = κZᵀ∇m (the analysis function `null_terms`, cap off) at
    the logged state and u, the cap's z, z² = Σ_i ((Z ν_d)_i / cap_i)², and its scale
    s = (1 + z⁴)^(−1/4) (symbolic/kdjsd.py, paper_null_terms)."""
    m, N, sc = res.model, res.model.substeps, res.scenario
    r = m.n - m.task_dim
    caps = m.robot.null_speed_share * np.asarray(m.robot.velocity_limits, float)
    u = _column(res, "u")
    raw, z, scale = np.empty((len(u), r)), np.empty(len(u)), np.empty(len(u))
    for k in range(len(u)):
        q, qd = res.raw.sub[k * N, : m.n], res.raw.sub[k * N, m.n : 2 * m.n]
        raw[k] = np.ravel(m.null_terms(q, qd, u[k], sc.kappa_applied)["nu_d"])
        Z = np.reshape(m.decomposition(q)["Z"], (m.n, r))
        z_sq = float(np.sum((Z @ raw[k] / caps) ** 2))
        z[k], scale[k] = np.sqrt(z_sq), (1.0 + z_sq**2) ** -0.25
    return raw, z, scale


def test_ideal_drives_leave_the_paper_flow_as_it_was(panda_model, base):
    """Paper flow, drives "ideal" + clip_torques (A) against "datasheet" (B): they differ in the
    speed cap only. A's ν_d is κZᵀ∇m (eq. 17) at every period; B's is s·κZᵀ∇m with the cap's
    scale s = (1 + z⁴)^(−1/4). The two runs differ only where the cap binds:

    - bit for bit equal while z⁴ < 1e-18: the cap changes ν_d by z⁴/4 and, through ṡ ~ z³ż,
      ν̇_d by about as much relatively, both far below the 2⁻⁵³ = 1.1e-16 a double resolves (the
      first bit flips where z⁴ reaches ~1e-16: measured at period 8, z = 1.05e-4);
    - within 1e-5 rad while 1 − s < 1e-3 (the flow scaled by less than 0.1%: measured 1.3e-6 rad);
    - more than 1e-3 rad apart once s < 0.5 (measured 0.18 rad).

    A's null motion asks for more than the limits; B's never does."""
    paper = with_values(base, {"gains.null_flow": "paper", "limits.velocity_tolerance": 10.0}, "test")
    A = run_scenario(with_values(paper, {"limits.drives": "ideal", "limits.clip_torques": True}, "test"))
    B = run_scenario(paper)
    assert A.raw.status == B.raw.status == Status.OK, (A.raw.message, B.raw.message)
    assert A.scenario.limits.clip_torques and not A.scenario.datasheet_drives and B.scenario.datasheet_drives
    raw_a, _, _ = _paper_scales(A)
    raw_b, z_b, scale_b = _paper_scales(B)
    # relative 1e-12: the logged ν_d comes from the fused control kernel, the reference from the
    # separate analysis function (the same expressions; measured equal to the last bit)
    np.testing.assert_allclose(_column(A, "nu_d"), raw_a, rtol=1e-12, atol=1e-12 * np.abs(raw_a).max())
    np.testing.assert_allclose(_column(B, "nu_d"), scale_b[:, None] * raw_b, rtol=1e-12, atol=1e-12 * np.abs(raw_b).max())
    N, n = panda_model.substeps, panda_model.n
    assert scale_b.min() < 0.5, "the cap binds, and hard, in this run"
    unseen = int(np.flatnonzero(z_b**4 >= 1e-18)[0])
    assert unseen >= 3, "some periods before the cap shows"
    np.testing.assert_array_equal(A.raw.sub[: unseen * N + 1], B.raw.sub[: unseen * N + 1])
    np.testing.assert_array_equal(A.raw.ctrl[:unseen], B.raw.ctrl[:unseen])
    slight = int(np.flatnonzero(1 - scale_b >= 1e-3)[0])
    apart = np.abs(A.raw.sub[:, :n] - B.raw.sub[:, :n]).max(axis=1)
    assert apart[: slight * N + 1].max() < 1e-5, apart[: slight * N + 1].max()
    hard = int(np.flatnonzero(scale_b < 0.5)[0])
    assert apart[hard * N :].max() > 1e-3, apart[hard * N :].max()
    velocity, _ = _limits(panda_model)
    caps = panda_model.robot.null_speed_share * velocity
    assert (_null_joint_speeds(A) > caps).any(), "uncapped, the paper flow asks a joint for more than its limit"
    assert np.all(_null_joint_speeds(B) <= caps * (1 + 1e-9))
    # with the default tolerance the paper flow's run faults, and its log is B's, cut
    faulted = run_scenario(with_values(paper, {"limits.velocity_tolerance": 0.1}, "test"))
    assert faulted.raw.status == Status.VELOCITY_LIMIT
    np.testing.assert_array_equal(faulted.raw.sub, B.raw.sub[: len(faulted.raw.sub)])

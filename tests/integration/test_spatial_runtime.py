"""The spatial runtime on the session's Panda library (conftest `panda_model`: built once, -O0).

Model against the CasADi expressions and against Pinocchio; a short free-motion run with
gravity; the joint-limit verdict; demanded torque ratios and the clipping switch, checked by
re-integrating a period with the clipped torque; the 3-D figure; scenario keys that are refused.
"""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from nullimpact.description.scenario import default_scenario, scenario_from_dict
from nullimpact.description.spatial_setup import chain_points
from nullimpact.description.urdf_chain import SpatialChain
from nullimpact.errors import ConfigError
from nullimpact.experiment.parameters import scenario_theta
from nullimpact.experiment.run import run_scenario
from nullimpact.reports.summary import run_summary
from nullimpact.verdict import finish_run
from nullimpact.vocab import Status

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.filterwarnings("ignore:the desired path never reaches the wall")


@pytest.fixture(scope="module")
def base(panda_model):
    return default_scenario(panda_model.robot)


def test_model_matches_casadi_expressions_and_numpy_kinematics(panda_model):
    import casadi as ca

    from nullimpact.symbolic.models.spatial import body_points, build_spatial

    chain = panda_model.robot
    expr = build_spatial(chain)
    ref = ca.Function("ref", [expr.q, expr.qd], [expr.p, expr.J, expr.M, expr.h, expr.g, expr.Linv, body_points(chain, expr.q)])
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = rng.uniform(chain.lower, chain.upper)
        qd = rng.normal(size=chain.n)
        p, J, M, h, g, Linv, pts = (np.array(x) for x in ref(q, qd))
        # both are IEEE double evaluations of the same expression graph: rounding-order differences only
        for got, want in ((panda_model.fk(q), p), (panda_model.jacobian(q), J), (panda_model.mass_matrix(q), M),
                          (panda_model.bias(q, qd), h), (panda_model.gravity(q), g),
                          (panda_model.inverse_task_inertia(q), Linv), (panda_model.body_points(q), pts)):
            np.testing.assert_allclose(np.reshape(got, np.shape(want)), want, rtol=1e-12, atol=1e-12)
        # an independent numpy forward kinematics (spatial_setup.chain_points) draws the same arm
        np.testing.assert_allclose(panda_model.body_points(q), chain_points(chain, q), atol=1e-12)
        np.testing.assert_allclose(panda_model.body_points(q)[:, -1], panda_model.fk(q), atol=1e-14)


def test_gravity_against_pinocchio(panda_build, panda_model):
    """The library's g(q) (which the law adds) against Pinocchio's own reading of the URDF."""
    pin = pytest.importorskip("pinocchio")
    from _spatial import pinocchio_arm

    chain = panda_build[0]
    arm = pinocchio_arm(chain)
    rng = np.random.default_rng(5)
    for _ in range(10):
        q = rng.uniform(chain.lower, chain.upper)
        want = pin.computeGeneralizedGravity(arm.model, arm.data, arm.q(q))
        # 1e-10 relative as the Pinocchio oracle tests (two double evaluations of the same physics)
        np.testing.assert_allclose(panda_model.gravity(q), want, rtol=1e-10, atol=1e-10 * np.abs(want).max())


def test_short_panda_run_tracks_the_line_with_gravity_compensated(panda_model, base):
    sc = dataclasses.replace(base, timing=dataclasses.replace(base.timing, duration=0.3))
    res = run_scenario(sc)
    s = run_summary(res)
    assert s["status"] == Status.OK and not res.episodes, "0.3 s covers 0.08 m of the 0.15 m gap"
    q0 = res.q0
    # q0 from IPOPT: on the start point, inside the limits by the margin, and a maximiser from the seed
    np.testing.assert_allclose(panda_model.fk(q0), sc.trajectory.start, atol=1e-8)
    assert np.all(q0 >= panda_model.robot.lower + 0.05 - 1e-9) and np.all(q0 <= panda_model.robot.upper - 0.05 + 1e-9)
    v = sc.direction
    assert panda_model.index(q0, v) >= panda_model.index(np.array(sc.q0_seed), v) - 1e-12
    offs = panda_model.substep_layout.offsets()
    err = np.linalg.norm(res.raw.sub[:, slice(*offs["p_d"])] - res.raw.sub[:, slice(*offs["p"])], axis=1)
    # Exact model, τ held for 1 ms: the error comes from the zero-order hold only (~dt²·|p⃛_d| plus
    # the null motion's coupling), far below 1 mm. Without gravity compensation the arm would sag
    # by ½·g·t² ≈ 0.4 m in 0.3 s, so this bound checks that g is cancelled.
    assert err.max() < 1e-4, f"largest tracking error {err.max():.3e} m"  # measured 5.2e-5 m
    # at rest at t = 0 the law demands exactly the gravity torque (q̈* = 0: the quintic starts at
    # zero acceleration, and ν_d = κZᵀ∇m vanishes at the index maximiser, to IPOPT's tolerance)
    tau0 = res.raw.ctrl[0, slice(*panda_model.control_layout.offsets()["tau"])]
    # (measured 2e-8 N m against |g| = 22 N m)
    np.testing.assert_allclose(tau0, panda_model.gravity(q0), atol=1e-6 * np.abs(panda_model.gravity(q0)).max())
    # the path: α = 45° from −n, β = 0 from +y
    np.testing.assert_allclose(v, [np.sqrt(0.5), np.sqrt(0.5), 0.0], atol=1e-15)


def test_joint_leaving_its_range_gets_its_own_status(panda_model, base):
    m, N = panda_model, panda_model.substeps
    periods = 20
    sub = np.zeros((periods * N, m.substep_layout.size))
    q = np.array(base.q0_seed)
    sub[:, : m.n] = q
    j, row = 3, 37  # joint 4 (upper limit −0.0698 rad) steps past its limit at substep 37
    sub[row:, j] = m.robot.upper[j] + 0.01
    ctrl = np.zeros((periods, m.control_layout.size))
    zs, xs = np.zeros((periods, m.memory_layout.size)), np.zeros((periods, 2 * m.n))
    raw = finish_run(m, base, periods, sub, ctrl, zs, xs, np.zeros(2 * m.n), 0.0)
    assert raw.status == Status.JOINT_LIMIT
    assert "panda_joint4" in raw.message and f"t = {row * base.timing.dt / N:.5f} s" in raw.message
    assert f"q = {m.robot.upper[j] + 0.01:.4f}" in raw.message
    assert raw.sub.shape[0] == (row // N) * N, "the logs end with the last whole period inside the range"


def _impact_soon(base, clip: bool):
    """The wall 0.04 m ahead: the first impact at ~0.2 s, where the law demands more than the efforts."""
    d = base.to_dict()
    inward = -np.asarray(base.wall.normal)
    d["wall"]["point"] = (np.asarray(base.trajectory.start) + 0.04 * inward).tolist()
    d["timing"]["duration"] = 0.3
    d["limits"]["clip_torques"] = clip
    return scenario_from_dict(d, "test")


def _paper_flow(sc):
    """The paper flow with the paper's idealised drives (no speed caps): its impacts ask more than
    the drives give, which the mechanics below need. (Capped to the joints' velocity limits, as the
    default datasheet drives do, its impacts ask less than 0.4 of the efforts.)"""
    return dataclasses.replace(sc, gains=dataclasses.replace(sc.gains, null_flow="paper"),
                               limits=dataclasses.replace(sc.limits, drives="ideal"))


def test_torque_ratio_and_clipping_in_the_plant(panda_model, base):
    base = _paper_flow(base)
    free = run_scenario(_impact_soon(base, clip=False))
    clipped = run_scenario(_impact_soon(base, clip=True))
    ratio = run_summary(free)["torque_ratio"]
    assert list(ratio) == list(panda_model.robot.joint_names)
    assert max(ratio.values()) > 1, "the impact demands more than a drive gives"
    m, N = panda_model, panda_model.substeps
    tau_slice = slice(*m.control_layout.offsets()["tau"])
    effort = np.array([j.effort for j in m.robot.joints])
    theta = scenario_theta(m, clipped.scenario)
    tau = clipped.raw.ctrl[:, tau_slice]
    k = int(np.argmax((np.abs(tau) / effort).max(axis=1)))  # the period that saturates most
    assert (np.abs(tau[k]) > effort).any()
    x_k = clipped.raw.sub[k * N, : 2 * m.n]
    x_next = clipped.raw.sub[(k + 1) * N, : 2 * m.n]
    t_k = k * clipped.scenario.timing.dt
    # the plant integrated the clipped torque, exactly (same generated RK4), not the demanded one
    with_clip = m.rk4_period(x_k, np.clip(tau[k], -effort, effort), t_k, theta)[0]
    without = m.rk4_period(x_k, tau[k], t_k, theta)[0]
    np.testing.assert_allclose(x_next, with_clip, rtol=0, atol=1e-12)
    assert np.abs(without - x_next).max() > 1e-6
    # the ratio in the summary is the demanded |τ|/τ_max (logged before the clip)
    np.testing.assert_allclose(max(run_summary(free)["torque_ratio"].values()),
                               (np.abs(free.raw.ctrl[:, tau_slice]) / effort).max(), rtol=1e-15)


def test_speed_ratio_is_the_largest_joint_speed_over_its_urdf_limit(panda_model, base):
    """Per joint max |q̇_i|/q̇_max,i over the logged substeps; the impact drives some joint past
    its limit with the paper flow (the simulation does not enforce joint speeds, the summary says so)."""
    res = run_scenario(_impact_soon(_paper_flow(base), clip=False))
    ratio = run_summary(res)["speed_ratio"]
    assert list(ratio) == list(panda_model.robot.joint_names)
    n = panda_model.n
    qd = res.raw.sub[:, n : 2 * n]  # the substep row is (q, q̇, …): the state at each substep's start
    limits = np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61])  # Franka's datasheet, rad/s
    np.testing.assert_allclose(list(ratio.values()), np.abs(qd).max(axis=0) / limits, rtol=1e-12)
    assert max(ratio.values()) > 1, ratio


def test_arm_figure_3d_artists(panda_model, base):
    from matplotlib.figure import Figure
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from nullimpact.reports.plots import snapshot_rows
    from nullimpact.reports.plots3d import plot_arm_3d, plot_run_3d

    sc = dataclasses.replace(base, timing=dataclasses.replace(base.timing, duration=0.2))
    res = run_scenario(sc)
    ax = Figure().add_subplot(projection="3d")
    assert plot_arm_3d(res, panda_model, ax=ax) is ax
    snapshots = len(snapshot_rows(res, 0.1))
    assert len(ax.lines) == snapshots + 2, "one line per snapshot, the desired path, the tool path"
    tool = ax.lines[-1]
    xs, ys, zs = tool.get_data_3d()
    np.testing.assert_allclose(xs, res.raw.sub[:, 2 * panda_model.n], atol=0)
    assert sum(isinstance(c, Poly3DCollection) for c in ax.collections) == 1, "the wall plane"
    fig = plot_run_3d(res, panda_model)
    assert len(fig.axes) == 3 and fig.axes[0].name == "3d"
    with pytest.raises(ValueError, match="3-D axes"):
        plot_arm_3d(res, panda_model, ax=Figure().add_subplot())


@pytest.mark.parametrize(
    "patch, key",
    [
        ({"wall": {"point": [0.4, 0.0]}}, "wall.point"),
        ({"wall": {"normal": [0.0, 0.0, 0.0]}}, "wall.normal"),
        ({"trajectory": {"azimuth_reference": [-1.0, 0.0, 0.0]}}, "trajectory.azimuth_reference"),
        ({"trajectory": {"start": [0.3, 0.0]}}, "trajectory.start"),
        ({"gains": {"kp": [100.0, 100.0]}}, "gains.kp"),
        ({"limits": {"clip_torques": "yes"}}, "limits.clip_torques"),
        ({"q0_seed": [0.0] * 7}, "q0_seed"),  # joint 4's range is [−3.07, −0.07]: 0 is outside
        ({"q0_seed": [0.0] * 3}, "q0_seed"),
        ({"q0": "paper"}, "q0"),
        ({"robot": {"urdf": "panda", "tool_lnk": "x"}}, "robot.tool_lnk"),
        ({"robot": {"urdf": "panda", "null_speed_share": 1.5}}, "robot.null_speed_share"),
        ({"wall": {"model": "mujoco"}}, "wall.model"),  # MuJoCo contact on the embedded plant
    ],
)
def test_spatial_scenario_errors_name_the_key(patch, key):
    data = {"robot": "panda", **patch}
    with pytest.raises(ConfigError) as err:
        scenario_from_dict(data, "s.toml")
    message = str(err.value)
    assert key in message and "\n" not in message, message


def test_null_speed_share_reaches_the_chain_and_zero_turns_the_cap_off():
    from nullimpact.symbolic.kdjsd import joint_speed_caps
    from nullimpact.symbolic.models.spatial import build_spatial

    default = scenario_from_dict({"robot": "panda"}, "s.toml").robot
    off = scenario_from_dict({"robot": {"urdf": "panda", "null_speed_share": 0.0}}, "s.toml").robot
    assert isinstance(default, SpatialChain) and isinstance(off, SpatialChain)
    assert default.null_speed_share == 1.0 and off.null_speed_share == 0.0
    assert off.task_joints == default.task_joints  # the built-in split still applies
    assert default.digest() != off.digest()  # another flow: another library
    caps = joint_speed_caps(build_spatial(default))
    assert caps is not None
    assert [i for i, _ in caps] == list(range(default.n))
    assert [c for _, c in caps] == pytest.approx([j.velocity for j in default.joints])
    assert joint_speed_caps(build_spatial(off)) is None
    again = type(default).from_dict(default.to_dict())
    assert again.null_speed_share == 1.0 and again.digest() == default.digest()


def test_planar_scenario_refuses_spatial_keys():
    with pytest.raises(ConfigError, match="beta_deg"):
        scenario_from_dict({"trajectory": {"beta_deg": 10.0}}, "s.toml")
    with pytest.raises(ConfigError, match="q0_seed"):
        scenario_from_dict({"q0_seed": [0.0, 1.0, 1.0]}, "s.toml")


def test_robot_option_takes_a_toml_file_holding_a_spatial_robot_table(tmp_path):
    """`--robot my_arm.toml` with a [robot] table (`urdf` relative to that file), as a scenario has it."""
    import shutil

    from nullimpact.description.builtin import builtin_urdf
    from nullimpact.description.robot import load_robot

    shutil.copy(builtin_urdf("panda"), tmp_path / "arm.urdf")
    (tmp_path / "arm.toml").write_text('[robot]\nurdf = "arm.urdf"\ntool_link = "panda_hand_tcp"\nnull_speed_share = 0.25\n')
    chain = load_robot(str(tmp_path / "arm.toml"))
    assert isinstance(chain, SpatialChain)
    assert chain.n == 7 and chain.null_speed_share == 0.25 and chain.tool_link == "panda_hand_tcp"
    (tmp_path / "bad.toml").write_text('[robot]\nurdf = "arm.urdf"\ntool_link = "panda_hand_tcp"\nnull_speed_share = -1\n')
    with pytest.raises(ConfigError, match=r"bad\.toml: robot\.null_speed_share = -1"):
        load_robot(str(tmp_path / "bad.toml"))


def test_stored_chain_is_the_parsed_chain_without_reading_the_urdf(tmp_path):
    """A second resolve comes from the store (no yourdfpy import) and equals a fresh parse."""
    code = (
        "import sys, json; from pathlib import Path\n"
        "from nullimpact.description.chain_store import resolve_spatial\n"
        "chain = resolve_spatial('panda')\n"
        "print('yourdfpy' in sys.modules); print(chain.digest())\n"
    )
    env = {"NULLIMPACT_CACHE": str(tmp_path), "PATH": "/usr/bin:/bin"}
    first = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT, env=env)
    second = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT, env=env)
    assert first.stdout.split()[0] == "True" and second.stdout.split()[0] == "False"
    from nullimpact.description.robot import load_robot

    assert first.stdout.split()[1] == second.stdout.split()[1] == load_robot("panda").digest()


def test_simulating_a_spatial_library_does_not_import_casadi(panda_build, panda_model, base):
    chain, result = panda_build
    q0 = run_scenario(dataclasses.replace(base, timing=dataclasses.replace(base.timing, duration=0.01))).q0
    code = f"""
import sys, dataclasses
from conftest import SPATIAL_TEST_OPTIONS
from nullimpact import load_model
from nullimpact.experiment.run import run_scenario
from nullimpact.loader import remember
from nullimpact.description.scenario import default_scenario
from nullimpact.description.chain_store import resolve_spatial
from nullimpact.reports.summary import run_summary
model = load_model(resolve_spatial("panda"), options=SPATIAL_TEST_OPTIONS, root={str(result.directory.parent)!r}, build=False)
remember(model)
sc = default_scenario(model.robot)
sc = dataclasses.replace(sc, q0={tuple(q0.tolist())!r}, timing=dataclasses.replace(sc.timing, duration=0.05))
assert run_summary(run_scenario(sc))["status"] == "ok"
print("casadi" in sys.modules)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=ROOT / "tests")
    assert out.stdout.strip() == "False"


def test_spatial_unknown_wall_study_plans_and_runs(panda_model, base):
    """Random planes (tilt ≤ 30° from facing the arm, 0.10–0.20 m ahead) and paths (α ≤ 45°, any β),
    checked geometrically on the planned scenarios; two of its runs go through the worker path."""
    from nullimpact.studies.unknown_wall import unknown_wall_spec
    from nullimpact.sweeps.runner import plan_runs, run_chunk

    spec = unknown_wall_spec(6, seed=3, base=base)
    runs = plan_runs(spec)
    assert len(runs) == 6 * 4
    start = np.asarray(base.trajectory.start)
    for run in runs:
        sc = scenario_from_dict(run["scenario"], "test")
        n = np.asarray(sc.wall.normal)
        p = run["params"]
        assert abs(np.linalg.norm(n) - 1) < 1e-15
        tilt = np.degrees(np.arccos(np.clip(-n @ [1.0, 0.0, 0.0], -1, 1)))
        np.testing.assert_allclose(tilt, p["wall.tilt_deg"], atol=1e-9)
        assert 0 <= tilt <= 30
        np.testing.assert_allclose((start - np.asarray(sc.wall.point)) @ n, p["wall.distance"], atol=1e-12)
        v = sc.direction
        np.testing.assert_allclose(np.degrees(np.arccos(np.clip(-n @ v, -1, 1))), sc.trajectory.alpha_deg, atol=1e-6)
        assert 0 <= sc.trajectory.alpha_deg <= 45 and 0 <= sc.trajectory.beta_deg <= 360
    rows = run_chunk(runs[:2])
    assert [r["status"] for r in rows] == ["ok", "ok"], [r["message"] for r in rows]
    assert rows[0]["peak1"] > 0 and rows[0]["wall_distance"] == pytest.approx(runs[0]["params"]["wall.distance"])


def test_printed_spatial_config_reads_back_as_the_default(base):
    """`run --robot panda --print-config` writes TOML that loads as the same scenario."""
    import tomllib

    from nullimpact.description.scenario import default_toml

    again = scenario_from_dict(tomllib.loads(default_toml(base, "panda")), "printed")
    assert again == base and again.digest() == base.digest()

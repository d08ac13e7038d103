"""MuJoCo as a second, independent plant (runtime/plants/): the same arm, the same controller.

MuJoCo's mass matrix (its own CRBA on the generated MJCF) against the project's M;
the penalty wall (the project's spring law inside MuJoCo's RK4) against the embedded
plant on the paper's α = 45° run; MuJoCo's native contact at the wall line with the
stiffness K_s, at rest and through the first impact; and the refusal, with a one-line
install hint, when MuJoCo is missing.
"""

from __future__ import annotations

import json
import subprocess
import sys
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from test_dynamics_independent import FOUR_LINK

from nullimpact.description.planar import DDARM_II
from nullimpact.description.scenario import PAPER_SCENARIO, Scenario, scenario_from_dict
from nullimpact.errors import ConfigError
from nullimpact.experiment.run import model_for, run_scenario

pytestmark = pytest.mark.mujoco

mujoco = pytest.importorskip("mujoco")

from nullimpact.plants.mujoco_plant import MujocoPlant, _NativeWall, build_mj_model  # noqa: E402
from nullimpact.reports.outputs import OWNER_MARKER  # noqa: E402

PAPER = replace(PAPER_SCENARIO, q0="paper")  # the paper's method, eq. 17's null flow
PENALTY = replace(PAPER, plant="mujoco")
NATIVE = replace(PENALTY, wall=replace(PAPER.wall, model="mujoco"))


@pytest.fixture(scope="module")
def embedded_run():
    return run_scenario(PAPER)


@pytest.mark.parametrize("sc", [PENALTY, NATIVE, replace(PENALTY, robot=FOUR_LINK)], ids=["penalty", "native", "n4"])
def test_mass_matrix_matches_the_project(sc):
    """mj_fullM against M(q) at 200 random q: both are exact rigid-body inertia, so only
    rounding differs (~1e-16 relative); 1e-10 is the issue's target. The native model also
    carries the tool sphere, whose geometry must add no mass (inertia comes from <inertial>);
    the 4-link arm (built by test_dynamics_independent too) checks the chain for n > 3."""
    model = model_for(sc)
    m, _ = build_mj_model(mujoco, sc)
    d = mujoco.MjData(m)
    full = np.zeros((m.nv, m.nv))
    rng = np.random.default_rng(13)
    worst = 0.0
    for q in rng.uniform(-np.pi, np.pi, size=(200, model.n)):
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, full)
        ref = model.mass_matrix(q)
        worst = max(worst, float(np.abs(full - ref).max() / np.abs(ref).max()))
    assert worst <= 1e-10, worst


def test_penalty_wall_agrees_with_the_embedded_plant(model, embedded_run):
    """α = 45°, the paper's method. Before the first impact both integrate the same ODE with
    the same RK4 tableau and step, so the joint paths agree to rounding (~1e-15 measured);
    the issue's targets are 1e-6 rad and 1% on the peaks (~1e-13 measured)."""
    mj = run_scenario(PENALTY)
    ref = embedded_run
    assert mj.raw.status == "ok" and len(mj.episodes) >= 2
    n = model.n
    stop = int(np.searchsorted(ref.raw.t_sub, ref.episodes[0].t_onset))
    assert stop > 1000  # the comparison covers the whole approach (0.7 s)
    assert np.abs(mj.raw.sub[:stop, :n] - ref.raw.sub[:stop, :n]).max() <= 1e-6
    assert mj.first_impact_time == ref.first_impact_time
    for i in (0, 1):
        assert mj.episodes[i].peak_force == pytest.approx(ref.episodes[i].peak_force, rel=0.01)


def test_penalty_damping_is_evaluated_like_the_embedded_wall(model):
    """With Kelvin-Voigt damping the callback also needs the site velocity; the first episode
    (onset 0.726 s) must match the embedded plant as closely as without damping."""
    sc = replace(PAPER, wall=replace(PAPER.wall, damping=300.0), timing=replace(PAPER.timing, duration=0.8))
    ref, mj = run_scenario(sc), run_scenario(replace(sc, plant="mujoco"))
    assert ref.episodes and mj.episodes
    assert mj.episodes[0].peak_force == pytest.approx(ref.episodes[0].peak_force, rel=0.01)
    assert mj.episodes[0].impulse == pytest.approx(ref.episodes[0].impulse, rel=0.01)


@pytest.mark.parametrize("depth", [1e-4, -1e-4])
def test_native_contact_starts_at_the_wall_line_with_stiffness_ks(model, q0, depth):
    """Tool point 0.1 mm inside (outside) the wall, at rest, no torque: the unconstrained
    acceleration a₀ is zero, so MuJoCo's contact force (a_ref − a₀)/(A + R) is m_eff·k·δ = K_s δ
    along the normal exactly once Ã = A (to the solver tolerance 1e-12; with MuJoCo's own
    Ã = body_invweight0 it would be off by the ratio of Ã to A), and zero outside although the
    contact is listed (it is within the detection band)."""
    q = q0
    p = model.fk(q)
    normal = np.asarray(PAPER.wall.normal)
    sc = replace(NATIVE, wall=replace(NATIVE.wall, point=tuple(p + depth * normal)))
    sim = MujocoPlant(model)
    m, d = sim.mj_model(sc)
    d.qpos[:] = q
    d.qvel[:] = 0.0
    wall = _NativeWall(mujoco, m, d, sc, model, [])
    mujoco.mj_forward(m, d)
    wall.after_forward(0.0)
    assert d.ncon == 1
    if depth > 0:
        assert wall.force[:2] == pytest.approx(sc.wall.stiffness * depth * normal, rel=1e-8)
    else:
        assert not wall.force.any()


def _first_episode_stiffness(res, sc: Scenario) -> tuple[float, float]:
    """Least-squares slope of |F| against the penetration δ through the first episode, and the largest δ."""
    offs = model_for(sc).substep_layout.offsets()
    sub = res.raw.sub
    depth = -(sub[:, slice(*offs["p"])] - np.asarray(sc.wall.point)) @ np.asarray(sc.wall.normal)
    force = np.linalg.norm(sub[:, slice(*offs["force"])], axis=1)
    ep = res.episodes[0]
    inside = (res.raw.t_sub >= ep.t_onset) & (res.raw.t_sub <= ep.t_onset + ep.duration) & (depth > 0)
    x, y = depth[inside], force[inside]
    return float(x @ y / (x @ x)), float(x.max())


def test_native_wall_is_ks_through_the_first_impact(embedded_run):
    """α = 45°, the paper's method, through the first episode: MuJoCo's contact force against the
    penetration has the slope K_s (the spring wall's, exactly K_s by construction) and the tip goes
    as deep as into the embedded wall (no leak). The residual is the push share d = 1e-4
    (measured slope +1.2e-5, depth −1e-6, peak +8e-6); 1e-3 catches the old d = 0.9999
    (slope +9…28%, depth −1…7%), a stiffness k = K_s/(d·m_eff) (slope 1/d) and MuJoCo's own Ã
    (slope off by Ã/A)."""
    sc = replace(NATIVE, timing=replace(NATIVE.timing, duration=0.76))
    mj = run_scenario(sc)
    assert mj.raw.status == "ok" and mj.episodes
    slope, depth = _first_episode_stiffness(mj, sc)
    _, depth_ref = _first_episode_stiffness(embedded_run, PAPER)
    assert slope == pytest.approx(sc.wall.stiffness, rel=1e-3)
    assert depth == pytest.approx(depth_ref, rel=1e-3)
    assert mj.episodes[0].peak_force == pytest.approx(embedded_run.episodes[0].peak_force, rel=1e-3)


def test_missing_mujoco_is_refused_with_an_install_hint(monkeypatch, capsys, tmp_path):
    """Simulate the missing extra: `import mujoco` raises ImportError (sys.modules entry None)."""
    monkeypatch.setitem(sys.modules, "mujoco", None)
    with pytest.raises(ConfigError, match=r"pip install 'nullimpact\[mujoco\]'"):
        run_scenario(scenario_from_dict({"plant": "mujoco", "q0": "paper"}))
    from nullimpact.commands.cli import main

    assert main(["run", "--plant", "mujoco", "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "nullimpact[mujoco]" in err
    assert not (tmp_path / "run").exists()  # refused before any work


def test_embedded_runs_do_not_import_mujoco(model):
    code = ("import sys\nfrom nullimpact.experiment.run import run_scenario\nfrom nullimpact.description.scenario import Scenario\n"
            "run_scenario(Scenario(q0='paper'))\nprint('mujoco' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=Path(__file__).resolve().parents[2])
    assert out.stdout.strip() == "False"


def test_native_wall_needs_the_mujoco_plant():
    with pytest.raises(ConfigError, match="wall.model"):
        scenario_from_dict({"wall": {"model": "mujoco"}})


def test_compare_plants_side_by_side(tmp_path):
    """One run (α = 45°, the paper's method) through compare-plants with both wall models: the
    files are written, the penalty row agrees to the 1e-6 rad / 1% targets, and the native
    first peak agrees to 1e-3: the contact still cancels the share d = 1e-4 of the controller's
    push, about 0.8·K_d/ω·d = 1e-5 of the peak (measured +8e-6; +8.5% at the old d = 0.9999),
    docs/plants.md)."""
    from nullimpact.studies.plant_comparison import compare_plants

    by_model = compare_plants(tmp_path / "cmp", PAPER, echo=lambda _: None, alphas=(45.0,), strategies=("velocity+force",))
    written = {p.name for p in (tmp_path / "cmp").iterdir()} - {OWNER_MARKER}
    assert written == {"compare.md", "compare.json", "forces.png"}
    penalty, native = by_model["penalty"][0].row(), by_model["mujoco"][0].row()
    assert penalty["max_dq_pre_impact_rad"] <= 1e-6 and abs(penalty["peak1_rel"]) <= 0.01 and abs(penalty["peak2_rel"]) <= 0.01
    assert native["max_dq_pre_impact_rad"] <= 1e-6 and abs(native["peak1_rel"]) <= 1e-3
    # k was set from m_eff 1 mm before contact: within ~1% of m_eff = 1/(nᵀΛ⁻¹n) just before the
    # embedded plant's impact (eq. 10: J = 2 v_n m_eff), the configuration moves little in 3.5 ms
    first = by_model["mujoco"][0].embedded.episodes[0]
    m_eff_impact = first.predicted_impulse / (2 * first.pre_impact_normal_speed)
    assert native["m_eff_first_contact"] == pytest.approx(m_eff_impact, rel=0.02)


def test_cli_runs_on_mujoco(tmp_path, capsys):
    from nullimpact.commands.cli import main

    out = tmp_path / "run"
    assert main(["run", "--plant", "mujoco", "--q0", "paper", "--duration", "0.8", "--no-plot", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["plant"] == "mujoco/penalty" and summary["status"] == "ok" and summary["n_episodes"] >= 1


def _ddarm_urdf(wrist_type: str = "revolute") -> str:
    """DDArm-II as URDF, plus a tool link behind a wrist joint that is to be locked, with meshes
    that do not exist (the import must strip them)."""
    links, joints, parent, x = [], [], "base", 0.0
    links.append('<link name="base"><visual><geometry><mesh filename="package://absent/base.stl"/></geometry></visual></link>')
    for i, L in enumerate(DDARM_II.links):
        links.append(
            f'<link name="l{i}"><inertial><origin xyz="{L.com} 0 0"/><mass value="{L.mass}"/>'
            f'<inertia ixx="{L.inertia}" iyy="{L.inertia}" izz="{L.inertia}" ixy="0" ixz="0" iyz="0"/></inertial>'
            f'<collision><geometry><mesh filename="package://absent/l{i}.stl"/></geometry></collision></link>')
        joints.append(f'<joint name="j{i}" type="revolute"><parent link="{parent}"/><child link="l{i}"/>'
                      f'<origin xyz="{x} 0 0"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="50" velocity="2"/>'
                      '<dynamics damping="0.7" friction="0.2"/></joint>')
        parent, x = f"l{i}", L.length
    links.append('<link name="tool"/>')
    joints.append(f'<joint name="wrist" type="{wrist_type}"><parent link="{parent}"/><child link="tool"/>'
                  f'<origin xyz="{x} 0 0" rpy="0 0 0.1"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="5" velocity="1"/></joint>')
    return f'<robot name="ddarm_urdf">{"".join(links)}{"".join(joints)}</robot>'


def test_urdf_import_strips_meshes_fixes_locked_joints_and_keeps_the_inertia(model):
    """The URDF path a spatial robot will take: MuJoCo's import of DDArm-II written as URDF has the
    project's M (to rounding), no damping or friction, and the wrist locked at 0.4 rad is fixed
    with its angle folded into the tool frame (tool point = tip + R(Σq + 0.1 + 0.4)·offset)."""
    from nullimpact.plants.mjcf import urdf_spec

    robot = urdf_spec(mujoco, _ddarm_urdf(), "tool", (0.05, 0.0, 0.0), {"wrist": 0.4}, (0.0, 0.0, 0.0))
    robot.spec.body(robot.tool_body).add_site(name="tool", pos=list(robot.tool_offset))
    m = robot.spec.compile()
    d = mujoco.MjData(m)
    assert m.nv == DDARM_II.n and not m.dof_damping.any() and not m.dof_frictionloss.any()
    full = np.zeros((m.nv, m.nv))
    for q in np.random.default_rng(5).uniform(-np.pi, np.pi, size=(50, m.nv)):
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, full)
        assert np.abs(full - model.mass_matrix(q)).max() <= 1e-10 * np.abs(full).max()
        angle = q.sum() + 0.1 + 0.4
        expected = model.fk(q) + 0.05 * np.array([np.cos(angle), np.sin(angle)])
        assert d.site_xpos[m.site("tool").id][:2] == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize("change", [
    {"gains": {"kp": [1e8, 1e8]}},  # far beyond the sampled loop's stability: diverges
    {"strategy": "none", "wall": {"point": [-5.0, 0.0]}, "timing": {"duration": 3.0}},  # stretches into J's singularity
], ids=["diverged", "singular"])
def test_guards_stop_both_plants_alike(change):
    """The run guards are shared (finish_run): a blow-up or a singularity stops the MuJoCo plant
    with the same status at the same step, naming the same joint or condition."""
    sc = scenario_from_dict({"q0": "paper", **change})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref, mj = run_scenario(sc), run_scenario(replace(sc, plant="mujoco"))
    assert ref.raw.status in ("diverged", "singular") and mj.raw.status == ref.raw.status
    assert mj.raw.t_sub.size == ref.raw.t_sub.size
    assert mj.raw.message.split(":")[0] == ref.raw.message.split(":")[0]  # same step or time


def test_speed_guard_tripping_on_a_period_boundary_is_reported(model, embedded_run):
    """Both loops check the state after each period (chunk); when that state is the first over
    limits.max_joint_speed it must still be logged, so the run ends `diverged` there (and a
    norm ‖q̇‖ over the limit with every joint under it must not stop the run). The limit is
    placed between the running maximum of max|q̇_i| and its value at a period start during the
    speed ramp, so both plants must stop at exactly that substep."""
    n, N = model.n, model.substeps
    speed = np.abs(embedded_run.raw.sub[:, n:2 * n]).max(axis=1)
    before = np.maximum.accumulate(speed)
    k = next(k for k in range(20, 200) if speed[k * N] > before[k * N - 1] * (1 + 1e-6))
    limit = 0.5 * (before[k * N - 1] + speed[k * N])
    sc = replace(PAPER, limits=replace(PAPER.limits, max_joint_speed=limit), timing=replace(PAPER.timing, duration=0.3))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # 0.3 s never reach the wall
        ref, mj = run_scenario(sc), run_scenario(replace(sc, plant="mujoco"))
    assert ref.raw.message.startswith(f"diverged at substep {k * N} ")
    assert mj.raw.status == "diverged" and mj.raw.message == ref.raw.message

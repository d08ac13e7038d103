"""`nullimpact safety`: ISO/TS 15066 permissible speeds from the reflected mass at contact (docs/safety.md).

The reflected mass is checked against Pinocchio, which reads the Panda's URDF itself: Λ⁻¹ =
J M⁻¹ Jᵀ from its CRBA and the tool point's linear frame Jacobian. Both are exact in double
precision; Λ⁻¹ agrees to ~1e-15 relative (test_spatial_pinocchio.py holds it to 1e-10), so the
masses 1/(uᵀΛ⁻¹u) and the speeds F/√(μk) (a square root halves a relative error) agree to well
under the 1e-9 asked here, while any modelling difference (a dropped finger: 1e-3) is far above.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from typing import cast

import numpy as np
import pytest

from _spatial import pinocchio_arm
from nullimpact.commands.cli import main
from nullimpact.description.body_model import load_body_model
from nullimpact.description.robot import load_robot
from nullimpact.description.scenario import Scenario, default_scenario
from nullimpact.description.urdf_chain import SpatialChain
from nullimpact.experiment.reflected_mass import reflected_mass, reflected_masses, worst_cone_mass
from nullimpact.experiment.run import NullimpactWarning, force_norm, run_scenario
from nullimpact.studies.safety_speeds import STRATEGY_ORDER, clamped_scenario, contact_start, safety_speeds

pin = pytest.importorskip("pinocchio")

ROOT = Path(__file__).resolve().parents[2]
RTOL = 1e-9
TWELVE = tuple(r.name for r in load_body_model().regions)


def _pinocchio_linv(ref, q: np.ndarray) -> np.ndarray:
    qp = ref.q(q)
    M = pin.crba(ref.model, ref.data, qp)
    M = np.triu(M) + np.triu(M, 1).T
    pin.computeJointJacobians(ref.model, ref.data, qp)
    pin.updateFramePlacements(ref.model, ref.data)
    J = pin.getFrameJacobian(ref.model, ref.data, ref.tool, pin.LOCAL_WORLD_ALIGNED)[:3]
    return J @ np.linalg.solve(M, J.T)


def _rel(a: float, b: float) -> float:
    return abs(a - b) / abs(b)


@pytest.fixture(scope="module")
def panda_study(panda_model):
    sc = default_scenario(panda_model.robot)
    return sc, safety_speeds(sc, load_body_model())


def test_reflected_mass_and_speeds_match_pinocchio_on_the_panda(panda_model, panda_study):
    """At random Panda configurations and at the four strategies' contact postures: the mass
    along v and along random directions, the cone's worst case and every region's v_max from the
    project's Λ⁻¹ equal those from Pinocchio's J M⁻¹ Jᵀ to 1e-9 relative."""
    sc, study = panda_study
    ref = pinocchio_arm(cast(SpatialChain, load_robot("panda")))  # the manifest's chain does not keep its file name
    rng = np.random.default_rng(27)
    lo, hi = np.asarray(panda_model.robot.lower), np.asarray(panda_model.robot.upper)
    postures = [rng.uniform(lo, hi) for _ in range(8)] + [m.q_contact for m in study.masses]
    regions = [r for r in load_body_model().regions if r.transient]
    v = sc.direction
    worst = 0.0
    for q in postures:
        theirs = _pinocchio_linv(ref, q)
        ours = reflected_masses(panda_model, q, v, 45.0)
        pairs = [(ours.along, 1.0 / float(v @ theirs @ v)),
                 (ours.cone.mass, worst_cone_mass(theirs, v, 45.0).mass)]
        for _ in range(5):
            u = rng.normal(size=3)
            pairs.append((reflected_mass(panda_model.inverse_task_inertia(q), u), reflected_mass(theirs, u)))
        for region in regions:  # v_max = F_max/√(μ k), μ = (1/m_H + 1/m_R)⁻¹, k in N/m
            m_r = 1.0 / float(v @ theirs @ v)
            mu = 1.0 / (1.0 / region.mass + 1.0 / m_r)
            speed = region.permissible_speed(ours.along)
            assert speed is not None
            pairs.append((speed, 2 * region.force / math.sqrt(mu * region.stiffness * 1e3)))
        for a, b in pairs:
            worst = max(worst, _rel(a, b))
    assert worst <= RTOL, worst
    print(f"worst relative difference to Pinocchio: {worst:.1e}")


def test_the_records_hold_the_masses_of_the_contact_posture(panda_model, panda_study):
    """Each record's mass is the one at its run's first substep in contact, its speeds follow from
    that mass by the two-body formula, the gains are over `none`, and the clamped push is checked."""
    sc, study = panda_study
    ref = pinocchio_arm(cast(SpatialChain, load_robot("panda")))  # the manifest's chain does not keep its file name
    assert len(study.records) == len(TWELVE) * len(STRATEGY_ORDER)
    region_of = {r.name: r for r in load_body_model().regions}
    by = {(r.region, r.strategy): r for r in study.records}
    for rec in study.records:
        region = region_of[rec.region]
        linv = _pinocchio_linv(ref, np.array(rec.q_contact))
        assert _rel(rec.m_reflected_kg, 1.0 / float(sc.direction @ linv @ sc.direction)) <= RTOL
        assert rec.m_reflected_cone_kg >= rec.m_reflected_kg * (1 - 1e-12)
        assert rec.m_crude_kg == pytest.approx(16.822132 / 2, rel=1e-12)  # Σ of the moving links' masses / 2
        if region.transient:
            assert rec.v_max_true == pytest.approx(region.permissible_speed(rec.m_reflected_kg), rel=1e-14)
            assert rec.v_max_cone is not None and rec.v_max_true is not None and rec.v_max_cone <= rec.v_max_true
            base = by[(rec.region, "none")]
            assert rec.gain_true == pytest.approx(rec.v_max_true / base.v_max_true, rel=1e-14)
            assert rec.f_transient_limit == 2 * region.force
        else:
            assert rec.v_max_true is rec.v_max_cone is rec.v_max_crude is rec.gain_true is None
            assert rec.f_transient_limit is None
        assert rec.quasi_static_ok == (rec.status_clamped == "ok" and rec.final_force_n <= region.force)
        assert rec.clamped_stiffness_n_per_m == region.stiffness * 1e3
        assert rec.contact and rec.contact_time_s is not None
    # the null-space strategies meet the wall lighter than the arm that keeps its posture
    none, vf = by[("chest", "none")], by[("chest", "velocity+force")]
    assert vf.m_reflected_kg < none.m_reflected_kg and vf.gain_true is not None and vf.gain_true > 1
    # the masses are the contact posture's, not the start's: without null motion the posture drifted
    assert none.m_reflected_kg > 2 * none.m_reflected_start_kg
    for m in study.masses:
        assert m.contact_time_s is not None and m.contact_time_s > 0.5  # the wall: 0.21 m along the 45° path at 0.4 m/s
        assert np.linalg.norm(m.q_contact - m.q0) > 1e-3


def test_contact_start_is_the_first_substep_with_force(model):
    """Planar: the posture taken is the first logged substep whose force is non-zero; a run that
    never reaches its wall gives its last configuration and says so."""
    sc = Scenario(strategy="none")
    result = run_scenario(sc)
    start = contact_start(result)
    f = force_norm(result)
    assert start.time_s is not None and f[start.row] > 0 and np.all(f[: start.row] == 0)
    np.testing.assert_array_equal(start.q, result.raw.sub[start.row, : model.n])
    with pytest.warns(NullimpactWarning, match="never reaches the wall"):
        short = run_scenario(replace(sc, timing=replace(sc.timing, duration=0.3)), q0=result.q0)
    miss = contact_start(short)
    assert miss.time_s is None and miss.row == short.raw.sub.shape[0] - 1


def test_the_clamped_rerun_is_a_rigid_spring_of_the_region_on_the_same_wall():
    sc = Scenario()
    hand = load_body_model().region("hands and fingers")
    clamped = clamped_scenario(sc, hand)
    assert (clamped.wall.model, clamped.wall.stiffness, clamped.wall.damping) == ("penalty", 75.0e3, 0.0)
    assert (clamped.wall.point, clamped.wall.normal) == (sc.wall.point, sc.wall.normal)
    assert clamped.trajectory == sc.trajectory and clamped.gains == sc.gains


def test_planar_cone_worst_at_the_contact_posture_matches_sampling(model):
    """The default planar arm's contact postures: the cone's worst case against 1,000,001 sampled
    normals within 45° of v (spacing 1.6e-6 rad, so a sample is within 4e-12 relative of the worst)."""
    sc = Scenario()
    study = safety_speeds(sc, load_body_model(), [load_body_model().region("chest")])
    v = sc.direction
    w = np.array([-v[1], v[0]])
    phi = np.linspace(-math.pi / 4, math.pi / 4, 1_000_001)
    n = np.cos(phi)[:, None] * v + np.sin(phi)[:, None] * w
    for m in study.masses:
        linv = model.inverse_task_inertia(m.q_contact)
        brute = float(1.0 / ((n @ linv) * n).sum(axis=1).min())
        assert m.cone.mass >= brute * (1 - 1e-13)
        assert m.cone.mass == pytest.approx(brute, rel=1e-10)


def test_cli_safety_panda_prints_every_region_and_writes_the_figure(panda_model, tmp_path, capsys):
    out, js = tmp_path / "safety", tmp_path / "speeds.json"
    assert main(["safety", "--robot", "panda", "--out", str(out), "--json", str(js)]) == 0
    printed = capsys.readouterr().out
    for name in TWELVE:
        assert name in printed
    assert printed.count("not permitted") == 2 * 4 * 3  # skull and face: three masses, four strategies
    assert (out / "safety_speeds.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    records = json.loads(js.read_text())
    assert len(records) == 48 and {r["strategy"] for r in records} == set(STRATEGY_ORDER)
    assert all(r["gain_true"] == 1.0 for r in records if r["strategy"] == "none" and r["transient_permitted"])
    assert not list(tmp_path.glob(".*.tmp"))


def test_cli_safety_regions_and_cone_on_the_planar_arm(model, tmp_path, capsys):
    js = tmp_path / "speeds.json"
    code = main(["safety", "--region", "Hands-and-fingers", "chest", "--cone-deg", "30", "--out",
                 str(tmp_path / "out"), "--json", str(js)])
    assert code == 0
    records = json.loads(js.read_text())
    assert [r["region"] for r in records] == ["hands and fingers"] * 4 + ["chest"] * 4
    assert {r["cone_deg"] for r in records} == {30.0}
    assert "neck" not in capsys.readouterr().out


def test_the_figure_draws_into_a_given_axes_and_the_table_marks_the_forbidden_regions(panda_study):
    from matplotlib.figure import Figure

    from nullimpact.reports.safety_plots import format_table, plot_safety_speeds

    _, study = panda_study
    records = [r.to_dict() for r in study.records]
    json.dumps(records, allow_nan=False)  # the records are JSON as they are
    ax = Figure().add_subplot()
    assert plot_safety_speeds(records, ax=ax) is ax
    bars = [p for c in ax.containers for p in c]
    assert len(ax.containers) == 5 and len(bars) == 5 * len(TWELVE)  # crude, and true and cone of two strategies
    heights = np.array([b.get_height() for b in bars]).reshape(5, len(TWELVE))
    forbidden = [i for i, name in enumerate(TWELVE) if name in ("skull and forehead", "face")]
    assert np.isnan(heights[:, forbidden]).all() and np.isfinite(np.delete(heights, forbidden, axis=1)).all()
    chest = TWELVE.index("chest")
    by = {(r["region"], r["strategy"]): r for r in records}
    assert heights[3, chest] == by[("chest", "velocity+force")]["v_max_true"]
    lines = format_table(records).splitlines()
    assert sum("not permitted" in line for line in lines) == 8 and len(lines) == 3 + len(records)


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "nullimpact.commands.cli", "safety", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=120)


@pytest.mark.parametrize("args, named", [
    (("--region", "elbow"), "--region = 'elbow'"),
    (("--cone-deg", "0"), "option --cone-deg: safety.cone_deg = 0.0"),
    (("--cone-deg", "90"), "option --cone-deg: safety.cone_deg = 90.0"),
    (("--cone-deg", "-5"), "option --cone-deg: safety.cone_deg = -5.0"),
    (("--cone-deg", "nan"), "option --cone-deg: safety.cone_deg = nan"),
    (("--json", "."), "--json = '.' is a directory"),
])
def test_bad_inputs_give_one_line_and_exit_2(tmp_path, args, named):
    proc = _cli(*args, "--out", str(tmp_path / "out"), cwd=tmp_path)
    lines = proc.stderr.splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert named in lines[0], lines[0]
    if args[0] == "--region":
        assert "known: skull and forehead, face" in lines[0]  # the known regions are listed
    assert not (tmp_path / "out").exists()


def test_a_body_model_with_a_negative_k_is_refused_in_one_line(tmp_path):
    (tmp_path / "negative.toml").write_text('[[regions]]\nname = "hands and fingers"\nstiffness = -75.0\n'
                                            'mass = 0.6\nforce = 140.0\n', encoding="utf-8")
    (tmp_path / "scenario.toml").write_text('[safety]\nbody_model = "negative.toml"\n', encoding="utf-8")
    proc = _cli("--config", "scenario.toml", "--out", str(tmp_path / "out"), cwd=tmp_path)
    lines = proc.stderr.splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert "safety.body_model" in lines[0] and "stiffness = -75.0" in lines[0] and "N/mm" in lines[0]

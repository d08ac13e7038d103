"""Impossible or doubtful scenarios: clear errors, warnings and run statuses, never NaN."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from nullimpact.description.planar import RobotSpec
from nullimpact.description.scenario import Scenario
from nullimpact.errors import ConfigError
from nullimpact.experiment.initial import InitialConfigError
from nullimpact.experiment.run import NullimpactWarning, run_scenario
from nullimpact.reports.summary import run_summary

BASE = Scenario()
ROOT = Path(__file__).resolve().parents[2]


def test_unreachable_start_names_reach_and_distance():
    sc = replace(BASE, trajectory=replace(BASE.trajectory, start=(1.2, 0.0)))
    with pytest.raises(InitialConfigError, match=r"start point \(1\.2, 0\) is at distance 1\.2000 m .*\(reach 0\.0000 to 0\.9600 m\)"):
        run_scenario(sc)


def test_start_inside_the_wall_is_an_error():
    sc = replace(BASE, wall=replace(BASE.wall, point=(0.1, 0.0)))
    with pytest.raises(ConfigError, match=r"already in the wall \(signed distance -0\.1768 m"):
        run_scenario(sc)


def test_wall_never_reached_warns_and_records_no_impact():
    sc = replace(BASE, wall=replace(BASE.wall, point=(-3.0, 0.0)))
    with pytest.warns(NullimpactWarning, match="never reaches the wall"):
        res = run_scenario(sc)
    s = run_summary(res)
    assert s["status"] == "ok" and s["episodes"] == [] and s["max_force"] == 0.0
    assert s["first_impact_time"] is None and "never reaches" in s["warnings"][0]


def test_the_preflight_arc_length_is_the_generated_path_s():
    """The numpy s(t) of the path check and the CasADi speed blend the library is generated from."""
    import casadi as ca

    from nullimpact.experiment.initial import path_arc_length
    from nullimpact.symbolic.trajectory import speed_profile

    t, v, r = ca.SX.sym("t"), ca.SX.sym("v"), ca.SX.sym("r")
    f = ca.Function("s", [t, v, r], [speed_profile(t, v, r)[0]])
    times = np.linspace(0.0, 1.5, 301)
    want = np.array([float(f(x, 0.4, 0.2)) for x in times])
    assert np.allclose(path_arc_length(times, 0.4, 0.2), want, rtol=1e-14, atol=1e-16)


def test_a_path_that_leaves_the_workspace_warns_when_and_where():
    """The wall far off and a 4 s run: the desired path crosses the reach R = 0.96 m. The warning
    must name the time of the crossing, here checked against the root of |start + s·v| = R
    (s = 0.5·speed·ramp + speed·(t − ramp) past the ramp), to within the check's 400 samples."""
    sc = replace(BASE, wall=replace(BASE.wall, point=(-3.0, 0.0)), timing=replace(BASE.timing, duration=4.0))
    start, v, tr = np.asarray(sc.trajectory.start), sc.direction, sc.trajectory
    assert isinstance(sc.robot, RobotSpec)
    b, c = float(start @ v), float(start @ start) - sc.robot.reach**2
    s_cross = -b + math.sqrt(b * b - c)  # the positive root of s² + 2bs + c = 0 (|v| = 1)
    t_cross = tr.ramp_time + (s_cross - 0.5 * tr.speed * tr.ramp_time) / tr.speed
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = run_scenario(sc)
    notes = [str(w.message) for w in caught if "leaves the workspace" in str(w.message)]
    assert len(notes) == 1 and notes[0] in res.warnings
    t = float(notes[0].split("at t = ")[1].split(" s")[0])
    assert abs(t - t_cross) <= sc.timing.duration / 399 + 1e-3, (t, t_cross)
    assert "(reach 0.000 to 0.960 m)" in notes[0]
    short = replace(sc, timing=replace(sc.timing, duration=0.9 * t_cross))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        run_scenario(short)
    assert not [w for w in caught if "leaves the workspace" in str(w.message)]


def test_step_unstable_for_the_wall_stiffness_is_refused():
    # h ω = 2e-4 · √(2e9 / 1.35) ≈ 7.7 > 2.785: RK4 is unstable on the contact oscillation
    sc = replace(BASE, wall=replace(BASE.wall, stiffness=2e9))
    with pytest.raises(ConfigError, match=r"h·ω = 7\.\d+ > 2\.785 \(RK4 unstable"):
        run_scenario(sc)


def test_coarse_step_for_the_wall_stiffness_warns():
    # ω ≈ √(2e7 / 1.35) ≈ 3.8e3 rad/s: π/(ω h) ≈ 4 substeps per contact half-period (< 10)
    sc = replace(BASE, wall=replace(BASE.wall, stiffness=2e7))
    with pytest.warns(NullimpactWarning, match=r"only 4\.\d substeps fall in one contact half-period"):
        res = run_scenario(sc)
    assert run_summary(res)["status"] == "ok"


def test_divergence_stops_with_step_time_joint_value():
    # k_p = 1e8 with a 1 ms zero-order hold is far beyond the sampled loop's stability
    sc = replace(BASE, gains=replace(BASE.gains, kp=(1e8, 1e8)))
    with pytest.warns(NullimpactWarning, match=r"feedback loop unstable under the held torque: gains\.kp\[0\] = 1e\+08"):
        res = run_scenario(sc)
    s = run_summary(res)
    assert s["status"] == "diverged"
    assert s["message"].startswith("diverged at substep ") and "qd[" in s["message"] and "rad/s" in s["message"]
    assert res.raw.sub.shape[0] > 0 and np.all(np.isfinite(res.raw.sub)), "the kept log is the part before the blow-up"
    assert s["simulated_s"] < 0.1


def test_singularity_stops_with_condition_and_q():
    # the target runs out of the workspace: the arm stretches into the J singularity. Without
    # null motion (strategy none) cond(J M^-1 J^T) grows steadily to the limit; with the index
    # flow on, the stretched arm's flow rate crosses rho*dt = 2 at nearly the same moment, so
    # which guard fires first would be decided by rounding.
    sc = replace(BASE, strategy="none", wall=replace(BASE.wall, point=(-5.0, 0.0)),
                 timing=replace(BASE.timing, duration=3.0))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NullimpactWarning)
        res = run_scenario(sc)
    s = run_summary(res)
    assert s["status"] == "singular"
    assert "exceeds limits.max_condition = 1000 at q = [" in s["message"]
    offs = res.raw.ctrl[:, -2:]
    assert np.all(offs <= 1e3), "every kept period is below the condition limit"
    assert np.all(np.isfinite(res.raw.sub))


CROSSINGS = {
    "seed 3, sample 651": {"wall.angle_deg": -19.364035220555387, "wall.distance": 0.11775288423787414,
                           "trajectory.alpha_deg": -40.872649114096966},
    "seed 7, sample 788": {"wall.angle_deg": -26.614353993050244, "wall.distance": 0.16729976803142443,
                           "trajectory.alpha_deg": -32.74183844181413},
}
"""Unknown-wall study samples whose `none` run (stable flow) crosses a fold between two samples. At
651 the joint speeds pass 1000 rad/s within 10 periods of the crossing; at 788 the arm flails at
~400 rad/s for 14 periods first."""


@pytest.mark.parametrize("name", sorted(CROSSINGS))
def test_singularity_crossed_between_samples_stops_the_run_there(name):
    """`none` with the stable flow: pushed along a shallow wall the arm folds (q₂ → −π, links
    aligned) and crosses the singularity of J M⁻¹ Jᵀ between two control samples (at 651: cond
    143 at one sample, ~10⁴ between, 16 at the next), then the joint speeds blow up, at 788 only
    14 periods later. The guard must stop it `singular` where cond first passes the limit, not
    `diverged`, however long the arm took to blow up."""
    from nullimpact.experiment.run import model_for
    from nullimpact.studies.unknown_wall import unknown_wall_spec
    from nullimpact.sweeps.spec import apply_parameters

    sample = CROSSINGS[name]
    sc = apply_parameters(unknown_wall_spec(1).base.to_dict(), sample)
    sc = replace(sc, strategy="none", gains=replace(sc.gains, null_flow="stable"))
    res = run_scenario(sc)
    s = run_summary(res)
    assert s["status"] == "singular", s["message"]
    assert "between two control samples: cond(J M^-1 J^T)" in s["message"] and "it then diverged" in s["message"]
    model = model_for(sc)
    q = np.array(s["message"].split("at q = ")[1].split("]")[0].strip("[").split(", "), float)
    assert np.linalg.cond(model.inverse_task_inertia(q)) > 1e3  # independent: numpy's cond of Λ⁻¹ there
    kept = res.raw.sub
    assert np.all(np.isfinite(kept)) and np.abs(kept[:, 3:6]).max() <= sc.limits.max_joint_speed
    assert res.raw.t_ctrl[-1] < float(s["message"].split("t = ")[1].split(" s")[0])


def test_cli_run_writes_partial_log_of_a_diverged_run(tmp_path):
    cfg = tmp_path / "bad_gains.toml"
    cfg.write_text("[gains]\nkp = [1e8, 1e8]\n")
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "nullimpact.commands.cli", "run", "--config", str(cfg), "--out", str(out), "--no-plot"],
        capture_output=True, text=True, cwd=ROOT,
    )
    assert proc.returncode == 1, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "diverged"
    rows = (out / "trajectory.csv").read_text().splitlines()
    assert rows[0].startswith("t,q1,q2,q3") and len(rows) > 2
    assert "Traceback" not in proc.stderr


@pytest.mark.parametrize(
    "args, match",
    [
        (["--alpha", "95"], r"option --alpha: trajectory\.alpha_deg = 95\.0: expected a finite number > -90 and < 90 degrees"),
        (["--duration", "-1"], r"option --duration: timing\.duration = -1\.0: expected a finite number > 0 and <= 1e\+06 s"),
        (["--duration", "inf"], r"option --duration: timing\.duration = inf: expected a finite number"),
        (["--q0", "1,2"], r"option --q0: q0 = \[1\.0, 2\.0\]: expected a list of 3"),
        (["--config", "/no/such/file.toml"], r"scenario file /no/such/file\.toml does not exist"),
    ],
)
def test_cli_bad_arguments_give_one_line(tmp_path, args, match):
    proc = subprocess.run(
        [sys.executable, "-m", "nullimpact.commands.cli", "run", "--out", str(tmp_path / "o"), "--no-plot", *args],
        capture_output=True, text=True, cwd=ROOT,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    import re

    assert re.search(match, proc.stderr), proc.stderr


@pytest.mark.parametrize(
    "command, match",
    [
        (["run", "--no-plot", "--out", "{blocker}/run"], r"cannot write to output directory .*blocker/run: Not a directory"),
        (["bench", "--rounds", "1", "--json", "{blocker}/b.json"], r"output path .*blocker exists and is not a directory"),
        (["bench", "--rounds", "0"], r"option --rounds: rounds = 0: expected an integer >= 1 and <= 1000"),
        (["study", "unknown-wall", "--samples", "2", "--scheduler", "bogus", "--out", "{tmp}/s"],
         r"--scheduler = 'bogus': expected an address like tcp://host:8786"),
    ],
)
def test_cli_unusable_outputs_and_addresses_fail_before_any_work(tmp_path, command, match):
    """Checked up front: a bench or sweep must not run for minutes and then fail to write."""
    blocker = tmp_path / "blocker"
    blocker.write_text("a file where a directory is expected")  # works as root too, unlike chmod
    args = [a.format(blocker=blocker, tmp=tmp_path) for a in command]
    proc = subprocess.run([sys.executable, "-m", "nullimpact.commands.cli", *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    import re

    assert re.search(match, proc.stderr), proc.stderr


def test_sampled_pd_radius_matches_the_simulated_double_integrator():
    """The ZOH task-loop radius against an independent simulation of ë = −k_d ė − k_p e held
    per period and integrated exactly: growth over 200 periods follows radius^200."""
    from nullimpact.experiment.diagnosis import sampled_pd_radius

    dt = 1e-3
    for kp, kd in ((150.0, 30.0), (1e7, 10.0), (4e6, 3000.0)):
        e, v = 1.0, 0.0
        for _ in range(200):
            a = -kp * e - kd * v  # held over the period
            e, v = e + v * dt + 0.5 * a * dt * dt, v + a * dt
        growth = math.hypot(e, v * dt) ** (1 / 200)
        radius = sampled_pd_radius(kp, kd, dt)
        assert growth == pytest.approx(radius, rel=0.05), (kp, kd, growth, radius)
    assert sampled_pd_radius(150.0, 30.0, dt) < 1 < sampled_pd_radius(1e8, 30.0, dt)


def test_gains_unstable_under_the_held_torque_warn_and_name_the_cause():
    """k_n·dt = 3: the null velocity loop's pole is −2 whatever the flow; the run is warned about
    before it starts and its divergence is diagnosed with the gain, not left unexplained."""
    sc = replace(BASE, gains=replace(BASE.gains, kn=3000.0))
    with pytest.warns(NullimpactWarning, match=r"feedback loop unstable under the held torque: gains\.kn·dt = 3"):
        res = run_scenario(sc)
    assert res.raw.status == "diverged"
    assert "cause: feedback loop unstable under the held torque: gains.kn·dt = 3 ≥ 2" in run_summary(res)["message"]
    with warnings.catch_warnings():
        warnings.simplefilter("error", NullimpactWarning)  # the paper's gains raise no such warning
        assert run_scenario(BASE).raw.status == "ok"

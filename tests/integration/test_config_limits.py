"""Issue 9, classes 8-11 and 13: absurd sizes are refused by estimate, every numeric key has a range,
wrong-shape tables are ConfigErrors, CLI options are checked as their TOML keys, messages stay short.

Examples differ from the issue's on purpose (the class is fixed, not the example). The CLI is driven
in-process through `main` (stderr captured), so a case costs milliseconds.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np
import pytest

from _common import TEXT_KEYS
from nullimpact.budget import ENV
from nullimpact.commands.cli import main
from nullimpact.description import validation as v
from nullimpact.description.planar import DDARM_II, robot_from_dict
from nullimpact.description.scenario import FIELDS, Scenario, scenario_from_dict, with_values
from nullimpact.errors import ConfigError, clip_text
from nullimpact.reports.summary import run_summary
from nullimpact.sweeps.spec import sweep_from_dict


@pytest.fixture(autouse=True)
def _default_budget():
    """Each test starts at the default budget, and --max-memory set in-process is undone after it
    (monkeypatch.delenv of an absent variable records nothing, so it would not undo a later set)."""
    saved = os.environ.pop(ENV, None)
    yield
    os.environ.pop(ENV, None)
    if saved is not None:
        os.environ[ENV] = saved


def _cli(capsys, *args: str) -> tuple[int, str]:
    code = main(list(args))
    err = capsys.readouterr().err
    return code, err


# ---- class 8: absurd sizes are refused by estimate, before allocating ----------------------------

def test_run_with_absurd_step_count_is_refused_with_the_estimate(tmp_path, capsys):
    cfg = tmp_path / "fine.toml"
    cfg.write_text("[timing]\ndt = 1e-7\nduration = 50.0\n")  # valid types; 5e8 periods
    code, err = _cli(capsys, "run", "--config", str(cfg), "--out", str(tmp_path / "o"), "--no-plot")
    assert code == 2 and err.count("\n") == 1
    assert "is 500,000,000 control periods (2,500,000,000 RK4 substeps); their logs need about" in err
    assert "over the memory budget of 2 GB; raise it with --max-memory GB" in err
    assert not (tmp_path / "o" / "summary.json").exists()


def test_budget_option_lowers_and_raises_the_limit(tmp_path, capsys, monkeypatch):
    # 20 s at the default 1 kHz: 20,000 periods x 146 doubles (the memory has the sensor's and the
    # drives' delay lines, the paced path and the contact partner) x 8 B x 6 (overhead) ~ 140 MB estimated
    out = str(tmp_path / "o")
    code, err = _cli(capsys, "run", "--duration", "20", "--max-memory", "0.05", "--out", out, "--no-plot")
    assert code == 2 and "about 140 MB, over the memory budget of 50 MB" in err
    code, err = _cli(capsys, "run", "--duration", "20", "--max-memory", "0.2", "--out", out, "--no-plot", "--force")
    assert code in (0, 1) and "memory budget" not in err  # runs (status may be diverged: not this test's point)


@pytest.mark.parametrize(
    "sweep, match",
    [
        # a grid of three 10,000-value ranges: 1e12 samples, refused before the product is formed
        ({"sampling": "grid", "parameters": {k: {"min": 0.1, "max": 0.2, "num": 10_000} for k in
                                             ("trajectory.speed", "gains.kn", "wall.distance")}},
         r"1,000,000,000,000 samples x 4 strategies = 4,000,000,000,000 runs need about 32\.8 PB"),
        ({"sampling": "lhs", "samples": 300_000_000}, r"300,000,000 samples x 4 strategies = 1,200,000,000 runs"),
        ({"sampling": "grid", "parameters": {"gains.kn": {"min": 1, "max": 2, "num": 900_000_000}}},
         r"sweep\.parameters\.'gains\.kn'\.num = 900,000,000 grid values need about 7\.37 TB"),
    ],
)
def test_sweep_of_absurd_size_is_refused_with_the_estimate(sweep, match):
    with pytest.raises(ConfigError, match=match + r".*over the memory budget of 2 GB"):
        sweep_from_dict({"sweep": sweep}, source="big.toml")


def test_sweep_whose_longest_run_is_over_the_budget_is_refused_up_front():
    # the runs are few, but one may last 10 h at 2 kHz: refused before any run starts
    with pytest.raises(ConfigError, match=r"sw\.toml: the longest run, timing\.duration = 36000 s at timing\.dt = "
                                          r"0\.0005 s is 72,000,000 control periods \(360,000,000 RK4 substeps\); "
                                          r"their logs need about 505 GB, over the memory budget"):
        sweep_from_dict({"sweep": {"samples": 3, "parameters": {"timing.duration": {"min": 1.0, "max": 36000.0},
                                                                "timing.dt": [0.001, 0.0005]}}}, source="sw.toml")


def test_planned_estimate_equals_the_simulators(model):
    # the sweep plans with the planar layouts, the simulator with the library's: the same bytes
    from nullimpact.plants.embedded import log_bytes, planned_log_bytes

    periods = 40 * model.chunk_periods
    assert planned_log_bytes(model.n, model.substeps, periods) == log_bytes(model, periods)


def test_study_sample_count_over_the_budget_is_refused(tmp_path, capsys):
    code, err = _cli(capsys, "study", "unknown-wall", "--samples", "400000000", "--out", str(tmp_path / "s"))
    assert code == 2 and "study unknown-wall: 400,000,000 samples x 4 strategies" in err and "memory budget" in err


# ---- class 9: every numeric key has a physical range, stated in the message -----------------------

NUMERIC_KEYS = [(section, key) for section, keys in FIELDS.items() for key in keys if key not in TEXT_KEYS]


@pytest.mark.parametrize("section, key", NUMERIC_KEYS, ids=[f"{s}.{k}" for s, k in NUMERIC_KEYS])
@pytest.mark.parametrize("huge", [1e200, -1e200])
def test_every_scenario_key_refuses_values_beyond_its_range(section, key, huge):
    default = Scenario().to_dict()[section][key]
    value = [huge, huge] if isinstance(default, list) else (10**200 if isinstance(default, int) and huge > 0 else huge)
    with pytest.raises(ConfigError) as err:
        scenario_from_dict({section: {key: value}}, source="big.toml")
    text = str(err.value)
    assert text.startswith(f"big.toml: {section}.{key} = ")
    assert re.search(r"expected (a list of 2 finite numbers|a finite number|an integer) .*(<=?|>=?) ", text), text


@pytest.mark.parametrize(
    "link, match",
    [
        ({"mass": 1e300}, r"links\[0\]\.mass = 1e\+300: expected a finite number >= 1e-06 and <= 1e\+06 kg"),
        ({"inertia": 1e30}, r"links\[0\]\.inertia = 1e\+30: expected a finite number >= 0 and <= 1e\+06 kg m\^2"),
        ({"length": 1e-300, "com": 0.0}, r"links\[0\]\.length = 1e-300: expected a finite number >= 0\.001"),
        ({"mass": 10**400}, r"links\[0\]\.mass = <an integer of 1329 bits>: expected a finite number"),
    ],
)
def test_robot_values_beyond_their_range(link, match):
    data = DDARM_II.to_dict()
    data["links"][0].update(link)
    with pytest.raises(ConfigError, match=match):
        robot_from_dict(data, source="arm.toml")


def test_values_at_the_top_of_the_ranges_run_without_overflow():
    # the largest accepted speed limit, gains and wall stiffness: no OverflowError, no NaN status;
    # the run stops on its own guards or finishes
    from nullimpact.experiment.run import run_scenario

    top = with_values(Scenario(), {"limits.max_joint_speed": 1e6, "limits.max_condition": 1e16,
                                   "gains.kp": [1e12, 1e12]}, "test")
    from nullimpact.experiment.run import NullimpactWarning

    with pytest.warns(NullimpactWarning, match=r"task loop's sampled radius"):  # said before it runs
        res = run_scenario(top)
    s = run_summary(res)
    # k_p = 1e12 with a held torque is far past the sampled loop's stability: it must diverge,
    # and be stopped by the speed guard (limit² = 1e12, no overflow), keeping a finite log
    assert s["status"] == "diverged" and "|qd| <= 1e+06 rad/s" in s["message"]
    assert np.all(np.isfinite(res.raw.sub)), "the kept log is finite: a guard stopped the run first"


# ---- class 10: wrong-shape structures are refused before they are walked -------------------------

def _deep(depth: int, leaf=1.0):
    out = leaf
    for _ in range(depth):
        out = [out]
    return out


def test_deeply_nested_toml_array_is_a_config_error(tmp_path):
    path = tmp_path / "deep.toml"
    path.write_text("[gains]\nkd = " + "[" * 5000 + "1.0" + "]" * 5000 + "\n")
    with pytest.raises(ConfigError, match=rf"{path}: not usable TOML: arrays or tables nested too deeply"):
        v.read_toml(path, "scenario")


def test_deeply_nested_table_given_in_python_is_a_short_config_error():
    deep: dict = {}
    node = deep
    for _ in range(20_000):  # beyond the recursion limit of repr()
        node["x"] = {}
        node = node["x"]
    with pytest.raises(ConfigError) as err:
        scenario_from_dict({"wall": {"point": deep}}, source="api")
    assert "wall.point = <a dict nested too deeply to print>: expected a list of 2" in str(err.value)
    with pytest.raises(ConfigError, match=r"trajectory\.start = \[\[\[\[\[\[.*…: expected a list of 2"):
        scenario_from_dict({"trajectory": {"start": _deep(50)}}, source="api")


@pytest.mark.parametrize(
    "data, match",
    [
        ({"sweep": {"parameters": [["gains.kappa", 1.0]]}}, r"sweep\.parameters = \[\['gains\.kappa', 1\.0\]\]: expected a table"),
        ({"sweep": {"parameters": "gains.kappa"}}, r"sweep\.parameters = 'gains\.kappa': expected a table"),
        ({"sweep": {"parameters": {3: [1.0]}}}, r"sweep\.parameters = 3: expected keys that are strings"),
        ({"sweep": {"strategies": "none"}}, r"sweep\.strategies = 'none': expected a non-empty list"),
        ({"sweep": [1, 2]}, r"sweep = \[1, 2\]: expected a table"),
        ({"base": 7}, r"base = 7: expected a scenario TOML path or a \[base\] table"),
        ({"name": {"a": 1}}, r"name = \{'a': 1\}: expected a non-empty string"),
        ({"sweep": {"parameters": {"gains.kappa": {"min": [1], "max": 2}}}}, r"\.min = \[1\]: expected a finite number"),
    ],
)
def test_wrong_shape_sweep_tables(data, match):
    with pytest.raises(ConfigError, match=match):
        sweep_from_dict(data, source="sw.toml")


@pytest.mark.parametrize(
    "data, match",
    [
        ({"links": {"length": 1.0}}, r"links = \{'length': 1\.0\}: expected an array of link tables"),
        ({"links": [[0.3, 0.1, 1.0, 0.01]] * 3}, r"links\[0\] = \[0\.3, 0\.1, 1\.0, 0\.01\]: expected a table"),
        ({"name": ["arm"], "links": []}, r"name = \['arm'\]: expected a non-empty printable string"),
        ({"name": "x */ int y; /*", "links": []}, r"without \*/"),
    ],
)
def test_wrong_shape_robot_tables(data, match):
    with pytest.raises(ConfigError, match=match):
        robot_from_dict(data, source="arm.toml")


def test_scenario_sections_of_the_wrong_type(tmp_path):
    for text, match in [("timing = [1, 2]\n", r"timing = \[1, 2\]: expected a table"),
                        ("[limits.max_condition]\nx = 1\n", r"limits\.max_condition = \{'x': 1\}: expected a finite number"),
                        ("robot = 3.5\n", r"robot = 3\.5: expected a robot TOML path or a \[robot\] table")]:
        path = tmp_path / "s.toml"
        path.write_text(text)
        with pytest.raises(ConfigError, match=match):
            scenario_from_dict(v.read_toml(path, "scenario"), source=str(path))


# ---- class 11: CLI options get the checks of their TOML keys -------------------------------------

@pytest.mark.parametrize(
    "option, value, toml",
    [
        ("--duration", "1e-5", {"timing": {"duration": 1e-5}}),  # below one control period
        ("--duration", "5e6", {"timing": {"duration": 5e6}}),  # beyond the range
        ("--alpha", "-90", {"trajectory": {"alpha_deg": -90.0}}),
        ("--q0", "0.1,0.2,1e9", {"q0": [0.1, 0.2, 1e9]}),
    ],
)
def test_run_option_and_toml_key_give_the_same_verdict(tmp_path, capsys, option, value, toml):
    with pytest.raises(ConfigError) as err:
        scenario_from_dict(toml, source="s.toml")
    verdict = str(err.value).split("s.toml: ", 1)[1]
    code, out = _cli(capsys, "run", f"{option}={value}", "--out", str(tmp_path / "o"), "--no-plot")
    assert code == 2 and out.strip() == f"nullimpact run: error: option {option}: {verdict}"


@pytest.mark.parametrize(
    "args, match",
    [
        (["codegen", "--substeps", "101"], r"option --substeps: timing\.substeps = 101: expected an integer >= 1 and <= 100"),
        (["codegen", "--substeps", "-3"], r"option --substeps: timing\.substeps = -3: expected an integer >= 1"),
        (["bench", "--duration", "1e-9"], r"option --duration: timing\.duration = 1e-09: expected at least one control period"),
        (["bench", "--rounds", "100000"], r"option --rounds: rounds = 100000: expected an integer >= 1 and <= 1000"),
        (["study", "unknown-wall", "--samples", "1"], r"option --samples: sweep\.samples = 1: expected an integer >= 2"),
        (["study", "unknown-wall", "--seed", "-4"], r"study unknown-wall: sweep\.seed = -4: expected an integer >= 0"),
        (["study", "unknown-wall", "--workers", "0"], r"option --workers: workers = 0: expected an integer >= 1 and <= \d+"),
        (["study", "unknown-wall", "--samples", "4", "--workers", "50000"], r"workers = 50000: expected an integer >= 1 and <= \d+"),
        (["run", "--max-memory", "nan"], r"option --max-memory: memory budget = nan: expected a finite number > 0 and <= 1e\+06 GB"),
        (["run", "--max-memory", "-2"], r"option --max-memory: memory budget = -2\.0: expected a finite number > 0"),
    ],
)
def test_cli_options_are_checked_before_any_work(tmp_path, capsys, args, match):
    code, err = _cli(capsys, *args, *(["--out", str(tmp_path / "o")] if args[0] in ("run", "study") else []))
    assert code == 2 and err.count("\n") == 1
    assert re.search(match, err), err


def test_budget_in_the_environment_is_checked(monkeypatch, tmp_path, capsys):
    monkeypatch.setenv(ENV, "lots")
    code, err = _cli(capsys, "run", "--out", str(tmp_path / "o"), "--no-plot")
    assert code == 2 and "NULLIMPACT_MAX_MEMORY = 'lots': expected a number of GB" in err


# ---- class 13: messages stay readable ------------------------------------------------------------

@pytest.mark.parametrize(
    "data",
    [
        {"gains": {"kp": [1.0] * 2_000_000}},  # a 2-million-entry gain vector
        {"strategy": "v" * 5_000_000},  # a 5 MB strategy name
        {"x" * 3_000_000: 1},  # a 3 MB unknown key
        {"wall": {"stiffness": 10**5000}},  # an integer Python will not print
    ],
    ids=["long-list", "long-string", "long-key", "huge-int"],
)
def test_messages_about_huge_values_are_short(data):
    with pytest.raises(ConfigError) as err:
        scenario_from_dict(data, source="big.toml")
    assert len(str(err.value)) < 400 and "\n" not in str(err.value)


def test_long_compiler_output_is_clipped():
    text = "\n".join(f"warning {i}: something" for i in range(100_000))
    clipped = clip_text(text)
    assert clipped.startswith("[… earlier output cut]") and clipped.endswith("warning 99999: something")
    assert len(clipped) < 4100


def test_casadi_warnings_do_not_precede_our_error(capfd):
    # a robot below the validated ranges (built in Python, bypassing the checks): IPOPT meets NaN
    from nullimpact.description.planar import Link, RobotSpec
    from nullimpact.experiment.initial import InitialConfigError, optimal_q0

    spec = RobotSpec("thin", (Link(1.0, 0.0, 1.0, 1e-300), Link(1e-300, 0.0, 1.0, 0.0), Link(1.0, 1.0, 1.0, 0.0)))
    with pytest.raises(InitialConfigError) as err:
        optimal_q0(spec, np.array([0.0, 0.15]), np.array([0.0, 1.0]))
    out, errout = capfd.readouterr()
    assert "CasADi" not in out and "CasADi" not in errout, "CasADi's lines must not reach the terminal"
    assert "(CasADi: " in str(err.value) and "NaN detected" in str(err.value)  # its reason, inside our line


@pytest.mark.parametrize("special", ["/dev/zero", "fifo", "directory"])
def test_config_path_that_is_not_a_regular_file_is_refused_without_reading(tmp_path, capsys, special):
    # /dev/zero or a FIFO would make read_text() run forever (or wait for a writer)
    if special == "fifo":
        path = tmp_path / "scenario.toml"
        os.mkfifo(path)
    elif special == "directory":
        path = tmp_path
    else:
        path = Path(special)
        if not path.exists():
            pytest.skip("no /dev/zero")
    code, err = _cli(capsys, "run", "--config", str(path), "--out", str(tmp_path / "o"), "--no-plot")
    assert code == 2 and err.strip() == f"nullimpact run: error: scenario file {str(path)!r} is not a regular file"


def test_empty_root_option_is_refused(capsys):
    code, err = _cli(capsys, "codegen", "--root", "")
    assert code == 2 and "--root is empty" in err

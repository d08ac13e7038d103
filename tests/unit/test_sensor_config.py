"""The `[sensor]`, `[timing] control_delay`, wall-law and drives keys of issue 26: each bad value
gets one clear `ConfigError` line naming its key; presets fill in values that explicit keys
override; a scenario keeps its sensor through `with_values`, `to_dict` and the printed TOML.
No compiler and no library: only `scenario_from_dict` and the CLI's refusal before any build."""

from __future__ import annotations

import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from nullimpact.build.layouts import MAX_DELAY
from nullimpact.description.scenario import (
    Scenario,
    default_scenario,
    default_toml,
    scenario_from_dict,
    with_values,
)
from nullimpact.description.sensors import PRESETS
from nullimpact.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]
SHORT = (MAX_DELAY - 2) * 1e-3  # s: a run of MAX_DELAY − 2 periods at the default dt


def _one_line(exc: pytest.ExceptionInfo[ConfigError], key: str) -> str:
    message = str(exc.value)
    assert key in message, message
    assert "\n" not in message and "Traceback" not in message, message
    return message


@pytest.mark.parametrize(
    "data, key, value, needs",
    [
        # `needs`: what the line must say besides "key = value" (the range, the rate, the run's length),
        # loose on the wording around it
        ({"sensor": {"noise_std": -0.1}}, "sensor.noise_std", "-0.1", [">= 0"]),
        # at the Nyquist rate itself (0.5/dt = 500 Hz) and above: K = tan(π f_c dt) is infinite or negative there
        ({"sensor": {"cutoff_hz": 500.0}}, "sensor.cutoff_hz", "500.0", ["500 Hz", "Nyquist", "timing.dt = 0.001"]),
        ({"sensor": {"cutoff_hz": 750.0}}, "sensor.cutoff_hz", "750.0", ["500 Hz", "Nyquist"]),
        ({"sensor": {"cutoff_hz": 50.0}, "timing": {"dt": 0.01}}, "sensor.cutoff_hz", "50.0", ["50 Hz", "Nyquist", "timing.dt = 0.01"]),
        # a preset's cutoff above a slow controller's Nyquist rate: the message says the preset set it
        ({"sensor": {"preset": "wrist-ft"}, "timing": {"dt": 0.004}}, "sensor.cutoff_hz", "152.0",
         ["125 Hz", "Nyquist", "preset 'wrist-ft' sets it"]),
        # delays longer than the run (MAX_DELAY periods in a run of MAX_DELAY − 2), and beyond the delay lines' slots
        ({"sensor": {"delay": MAX_DELAY}, "timing": {"duration": SHORT}}, "sensor.delay", str(MAX_DELAY),
         [f"timing.duration = {SHORT:g} s", "timing.dt = 0.001 s"]),
        ({"sensor": {"delay": MAX_DELAY + 1}}, "sensor.delay", str(MAX_DELAY + 1), [f"<= {MAX_DELAY}"]),
        ({"sensor": {"delay": 1.5}}, "sensor.delay", "1.5", ["integer"]),
        ({"timing": {"control_delay": MAX_DELAY, "duration": SHORT}}, "timing.control_delay", str(MAX_DELAY),
         [f"timing.duration = {SHORT:g} s", "timing.dt = 0.001 s"]),
        ({"timing": {"control_delay": MAX_DELAY + 1}}, "timing.control_delay", str(MAX_DELAY + 1), [f"<= {MAX_DELAY}"]),
        ({"timing": {"control_delay": -1}}, "timing.control_delay", "-1", [">= 0"]),
        ({"wall": {"friction": -0.1}}, "wall.friction", "-0.1", [">= 0"]),
        ({"wall": {"hc_exponent": 0.0}}, "wall.hc_exponent", "0.0", ["> 0"]),
        ({"wall": {"hc_exponent": -1.5}}, "wall.hc_exponent", "-1.5", ["> 0"]),
        ({"wall": {"hc_damping": -1.0}}, "wall.hc_damping", "-1.0", [">= 0"]),
        ({"wall": {"slip_velocity": 0.0}}, "wall.slip_velocity", "0.0", ["> 0"]),
        ({"wall": {"model": "hunt-crossley", "damping": 5.0}}, "wall.damping", "5.0", ["hunt-crossley", "hc_damping"]),
        ({"wall": {"model": "coulomb"}}, "wall.model", "'coulomb'", ["'hunt-crossley'", "'penalty'"]),
        ({"sensor": {"preset": "ati-mini45"}}, "sensor.preset", "'ati-mini45'", ["'ideal'", "'wrist-ft'", "'joint-torque-estimate'"]),
        ({"sensor": {"bias": [0.1]}}, "sensor.bias", "[0.1]", ["list of 2 "]),
        ({"sensor": {"bias": [0.1, 0.2, 0.3]}}, "sensor.bias", "[0.1, 0.2, 0.3]", ["list of 2 "]),
        ({"sensor": {"resolution": -0.01}}, "sensor.resolution", "-0.01", [">= 0"]),
        ({"sensor": {"seed": -1}}, "sensor.seed", "-1", [">= 0"]),
    ],
)
def test_bad_sensor_and_wall_keys_get_one_line_naming_the_key(data, key, value, needs):
    with pytest.raises(ConfigError, match=rf"^s\.toml: {re.escape(key)} = {re.escape(value)}: ") as exc:
        scenario_from_dict(data, "s.toml")
    message = _one_line(exc, key)
    for part in needs:
        assert part in message, (part, message)


def test_an_unknown_sensor_key_is_refused():
    with pytest.raises(ConfigError, match=r"unknown key 'sensor\.noise'") as exc:
        scenario_from_dict({"sensor": {"noise": 0.1}}, "s.toml")
    _one_line(exc, "sensor.noise")


@pytest.mark.parametrize(
    "limits, key, match",
    [
        ({"drives": "real"}, "limits.drives", r"limits\.drives = 'real': expected one of 'ideal', 'datasheet'"),
        ({"velocity_tolerance": -0.1}, "limits.velocity_tolerance", r"limits\.velocity_tolerance = -0\.1: expected a finite number >= 0"),
    ],
)
def test_bad_drive_keys_on_a_spatial_arm(limits, key, match):
    with pytest.raises(ConfigError, match=match) as exc:
        scenario_from_dict({"robot": "panda", "limits": limits}, "s.toml")
    _one_line(exc, key)


@pytest.mark.parametrize("key", ["drives", "velocity_tolerance"])
def test_drive_keys_are_spatial_only(key):
    """A planar arm has no URDF limits: the drive keys are unknown keys there, not ignored."""
    with pytest.raises(ConfigError, match=rf"unknown key 'limits\.{key}'") as exc:
        scenario_from_dict({"limits": {key: "ideal" if key == "drives" else 0.1}}, "s.toml")
    _one_line(exc, f"limits.{key}")


def test_the_spatial_bias_has_three_values():
    with pytest.raises(ConfigError, match=r"sensor\.bias = \[0\.1, 0\.2\]: expected a list of 3") as exc:
        scenario_from_dict({"robot": "panda", "sensor": {"bias": [0.1, 0.2]}}, "s.toml")
    _one_line(exc, "sensor.bias")


def test_cutoff_just_below_nyquist_and_delay_one_short_of_the_run_are_accepted():
    """The boundaries of the two joint checks: 499.9 Hz at dt = 1 ms, d periods of delay in a (d + 1)-period run."""
    d = min(9, MAX_DELAY)
    sc = scenario_from_dict({"sensor": {"cutoff_hz": 499.9, "delay": d}, "timing": {"duration": (d + 1) * 1e-3, "control_delay": d}})
    assert (sc.sensor.cutoff_hz, sc.sensor.delay, sc.timing.control_delay, sc.timing.n_periods) == (499.9, d, d, d + 1)


@pytest.mark.parametrize("preset", ["ideal", "wrist-ft", "joint-torque-estimate"])
def test_a_preset_fills_in_its_figures(preset):
    f = PRESETS[preset]
    for robot, m in ((None, 2), ("panda", 3)):
        data = {"sensor": {"preset": preset}} | ({"robot": robot} if robot else {})
        s = scenario_from_dict(data).sensor
        assert s.preset == preset
        assert (s.noise_std, s.bias, s.cutoff_hz, s.delay, s.resolution, s.seed) == \
            (f.noise_std, (f.bias,) * m, f.cutoff_hz, f.delay, f.resolution, 0)
        assert s.ideal == (preset == "ideal")


def test_explicit_keys_override_the_preset():
    s = scenario_from_dict({"sensor": {"preset": "wrist-ft", "noise_std": 2.5, "bias": [0.0, -1.0], "seed": 9}}).sensor
    wrist = PRESETS["wrist-ft"]
    assert (s.noise_std, s.bias, s.seed) == (2.5, (0.0, -1.0), 9)  # given
    assert (s.cutoff_hz, s.delay, s.resolution) == (wrist.cutoff_hz, wrist.delay, wrist.resolution)  # the preset's
    # every value of a preset overridden to zero is the ideal sensor, whatever the preset's name
    zero = {"noise_std": 0.0, "bias": [0.0, 0.0], "cutoff_hz": 0.0, "delay": 0, "resolution": 0.0}
    assert scenario_from_dict({"sensor": {"preset": "joint-torque-estimate", **zero}}).sensor.ideal


def test_with_values_takes_the_new_presets_values_and_keeps_the_seed():
    sc = scenario_from_dict({"sensor": {"preset": "joint-torque-estimate", "noise_std": 5.0, "seed": 7}})
    wrist = PRESETS["wrist-ft"]
    s = with_values(sc, {"sensor.preset": "wrist-ft"}, "option --sensor").sensor
    assert s.preset == "wrist-ft"
    assert (s.noise_std, s.bias, s.cutoff_hz, s.delay, s.resolution, s.seed) == \
        (wrist.noise_std, (wrist.bias,) * 2, wrist.cutoff_hz, wrist.delay, wrist.resolution, 7)
    # a key given with the new preset wins over it
    s2 = with_values(sc, {"sensor.preset": "wrist-ft", "sensor.noise_std": 1.0}, "options").sensor
    assert (s2.noise_std, s2.cutoff_hz) == (1.0, wrist.cutoff_hz)
    # a key alone keeps the preset's other values (to_dict writes them out)
    s3 = with_values(with_values(sc, {"sensor.preset": "wrist-ft"}, "o"), {"sensor.noise_std": 0.3}, "o").sensor
    assert (s3.preset, s3.noise_std, s3.cutoff_hz, s3.resolution) == ("wrist-ft", 0.3, wrist.cutoff_hz, wrist.resolution)
    # and a bad value through with_values is the same one line as from a file
    with pytest.raises(ConfigError, match=r"^option: sensor\.noise_std = -1\.0") as exc:
        with_values(sc, {"sensor.noise_std": -1.0}, "option")
    _one_line(exc, "sensor.noise_std")


def _sensor_scenarios() -> list[Scenario]:
    planar = scenario_from_dict({
        "sensor": {"preset": "wrist-ft", "noise_std": 0.7, "bias": [0.25, -0.5], "seed": 123456789, "delay": 3},
        "timing": {"control_delay": 2},
        "wall": {"model": "hunt-crossley", "friction": 0.5, "hc_exponent": 1.25, "hc_damping": 3e4, "slip_velocity": 0.02},
    })
    spatial = with_values(default_scenario(scenario_from_dict({"robot": "panda"}).robot),
                          {"sensor.preset": "joint-torque-estimate", "sensor.seed": 5, "limits.velocity_tolerance": 0.25,
                           "wall.friction": 0.2}, "test")
    return [planar, spatial]


@pytest.mark.parametrize("index", [0, 1], ids=["planar", "panda"])
def test_round_trips_keep_the_sensor_the_delays_and_the_wall_law(index):
    sc = _sensor_scenarios()[index]
    again = scenario_from_dict(sc.to_dict(), "dict")
    assert again == sc and again.digest() == sc.digest()
    printed = scenario_from_dict(tomllib.loads(default_toml(sc, "panda" if sc.spatial else None)), "printed")
    assert printed.sensor == sc.sensor and printed.timing == sc.timing and printed.wall == sc.wall
    assert printed.limits == sc.limits
    # the digest (a sweep's resume key) sees the sensor
    assert with_values(sc, {"sensor.seed": sc.sensor.seed + 1}, "t").digest() != sc.digest()


def test_spatial_default_drives_are_the_datasheets_and_planar_has_none():
    spatial = default_scenario(scenario_from_dict({"robot": "panda"}).robot)
    assert spatial.limits.drives == "datasheet" and spatial.limits.clip_torques and spatial.datasheet_drives
    assert spatial.limits.velocity_tolerance == 0.1
    ideal = scenario_from_dict({"robot": "panda", "limits": {"drives": "ideal"}})
    assert not ideal.limits.clip_torques and not ideal.datasheet_drives  # "ideal" alone turns the clipping off too
    assert not Scenario().datasheet_drives


@pytest.mark.parametrize(
    "toml, key",
    [
        ("[sensor]\nnoise_std = -1.0\n", "sensor.noise_std"),
        ("[sensor]\ncutoff_hz = 600.0\n", "sensor.cutoff_hz"),
        ('[sensor]\npreset = "ati"\n', "sensor.preset"),
        ("[wall]\nfriction = -0.5\n", "wall.friction"),
        ("[timing]\nduration = 0.005\ncontrol_delay = 5\n", "timing.control_delay"),
    ],
)
def test_cli_refuses_a_bad_sensor_file_in_one_line(tmp_path, toml, key):
    """`nullimpact run --config`: exit status 2 (main's NullimpactError path), one stderr line
    naming the file and the key, no traceback, nothing written."""
    cfg = tmp_path / "bad.toml"
    cfg.write_text(toml)
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "nullimpact.commands.cli", "run", "--config", str(cfg), "--out", str(out), "--no-plot"],
        capture_output=True, text=True, cwd=ROOT, timeout=120,
    )
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("nullimpact run: error: ") and str(cfg) in lines[0] and key in lines[0], lines[0]
    assert "Traceback" not in proc.stderr
    assert not out.exists()

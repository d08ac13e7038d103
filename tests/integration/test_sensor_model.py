"""The force sensor and the control delay of issue 26 (symbolic/sensing.py, description/sensors.py)
on the default planar library (conftest `model`; sensor and delays are theta fields, so every
case here runs on that one build).

- the low-pass: Tustin's prewarped first-order filter has |H| = 1/√2 at the cutoff, from its
  coefficients and through the compiled `sense` driven sample by sample;
- the delays: the read force is the true one exactly d periods old, the applied torque the
  demanded one exactly d rows old;
- the noise: reproducible from the seed, σ as configured, paired across σ;
- the ideal preset: the true force and the demanded torque, bit for bit;
- the switch's thresholds: no impact detected before the tool touches the wall.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from nullimpact.description.scenario import Scenario, scenario_from_dict, with_values
from nullimpact.description.sensors import (
    DETECT_SIGMAS,
    filtered_noise_std,
    noise_samples,
    thresholds,
    tustin_lowpass,
)
from nullimpact.experiment.parameters import controller_params, initial_memory, scenario_theta
from nullimpact.experiment.run import NullimpactWarning, RunResult, run_scenario

BASE = Scenario()  # the paper's planar scenario: ideal sensor, no delays, first contact at ~0.725 s
SENSE_FIELDS = ("u", "impacted", "sensor_in", "sensor_out", "force_line")  # `sense`'s outputs after the read force


def _column(res: RunResult, name: str) -> np.ndarray:
    a, b = res.model.control_layout.offsets()[name]
    return res.raw.ctrl[:, a:b]


def _true_force_at_samples(res: RunResult) -> np.ndarray:
    """The plant's force at each period's first substep: what the sensor is sampling."""
    a, b = res.model.substep_layout.offsets()["force"]
    return res.raw.sub[:: res.model.substeps, a:b]


def _first_contact_time(res: RunResult) -> float:
    a, b = res.model.substep_layout.offsets()["force"]
    touching = np.flatnonzero(np.abs(res.raw.sub[:, a:b]).max(axis=1) > 0)
    assert touching.size, "the run reaches the wall"
    return float(res.raw.t_sub[touching[0]])


def _run(sc: Scenario) -> RunResult:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NullimpactWarning)  # the far wall's "never reaches the wall"
        res = run_scenario(sc)
    assert res.raw.status == "ok", res.raw.message
    return res


def _sensor(**values) -> Scenario:
    return with_values(BASE, {f"sensor.{k}": v for k, v in values.items()}, "test")


def _drive_sense(model, sc: Scenario, forces: np.ndarray, noise: np.ndarray | None = None) -> np.ndarray:
    """Call the compiled `sense` once per period on the rows of `forces` (periods × m), carrying
    the memory fields it returns and the period count (which `period` advances), from the run's
    initial memory; the forces read."""
    sense = model.library["sense"]
    theta = scenario_theta(model, sc)
    z = initial_memory(model, sc)
    offs = model.memory_layout.offsets()
    noise = np.zeros_like(forces) if noise is None else noise
    reads = np.empty_like(forces)
    for k, (f, w) in enumerate(zip(forces, noise, strict=True)):
        out = sense(f, w, z, theta)
        reads[k] = np.ravel(out[0])
        for name, value in zip(SENSE_FIELDS, out[1:], strict=True):
            z[slice(*offs[name])] = np.ravel(value)
        z[slice(*offs["periods"])] += 1.0
        z[slice(*offs["t"])] += sc.timing.dt
    return reads


def _gain(b0: float, b1: float, a1: float, f: float, dt: float) -> float:
    """|H(e^{jωdt})| of y = b0 x + b1 x' + a1 y': H(z) = (b0 + b1 z⁻¹)/(1 − a1 z⁻¹)."""
    zinv = np.exp(-2j * np.pi * f * dt)
    return float(abs((b0 + b1 * zinv) / (1 - a1 * zinv)))


def _amplitude(y: np.ndarray, f: float, dt: float, start: int) -> float:
    """The amplitude of the sinusoid at f in y[start:], by least squares on sin and cos (exact for a
    steady-state sinusoid, whatever the phase and the number of periods covered)."""
    k = np.arange(start, y.size)
    basis = np.column_stack([np.sin(2 * np.pi * f * k * dt), np.cos(2 * np.pi * f * k * dt)])
    coef, *_ = np.linalg.lstsq(basis, y[start:], rcond=None)
    return float(np.hypot(*coef))


# -- (a) the low-pass ---------------------------------------------------------------------------


@pytest.mark.parametrize("cutoff, dt", [(152.0, 1e-3), (30.0, 1e-3), (1.0, 1e-3), (400.0, 1e-3), (499.0, 1e-3),
                                        (20.0, 1e-2), (3000.0, 1e-4)])
def test_tustin_lowpass_is_minus_3_db_at_the_cutoff(cutoff, dt):
    b0, b1, a1 = tustin_lowpass(cutoff, dt)
    assert _gain(b0, b1, a1, cutoff, dt) == pytest.approx(1 / math.sqrt(2), abs=1e-12)
    # unit DC gain, a bias passes unchanged: up to 1 − a1 = 2K/(1 + K), which loses log10(1/K) digits
    k = math.tan(math.pi * cutoff * dt)
    assert (b0 + b1) / (1 - a1) == pytest.approx(1.0, abs=1e-15 / min(k, 1.0))
    assert abs(b0 - b1) == 0 and _gain(b0, b1, a1, 0.5 / dt, dt) < 1e-12  # the Tustin zero at Nyquist
    freqs = np.linspace(0, 0.5 / dt, 200)
    gains = np.array([_gain(b0, b1, a1, f, dt) for f in freqs])
    assert np.all(np.diff(gains) <= 1e-15), "a low-pass: the gain falls monotonically to Nyquist"
    # the white-noise gain: Σ h_k² of the impulse response = filtered_noise_std² / σ²
    h, y, x_prev = [], 0.0, 0.0
    for k in range(200_000):
        x = 1.0 if k == 0 else 0.0
        y = b0 * x + b1 * x_prev + a1 * y
        x_prev = x
        h.append(y)
        if k > 10 and abs(y) < 1e-300:
            break
    assert filtered_noise_std(1.0, cutoff, dt) ** 2 == pytest.approx(float(np.sum(np.square(h))), rel=1e-9)


def test_no_cutoff_is_no_filter():
    assert tustin_lowpass(0.0, 1e-3) == (1.0, 0.0, 0.0) and filtered_noise_std(0.7, 0.0, 1e-3) == 0.7


@pytest.mark.parametrize("cutoff", [30.0, 152.0])
def test_compiled_sense_attenuates_a_sine_at_the_cutoff_to_one_over_root_two(model, cutoff):
    """Axis 0: a unit sine at the cutoff; axis 1: one at 1 Hz ≪ f_c, through the compiled `sense`
    for 3 s (3000 calls). After 1 s (the transient decays as a1^k: a1 = 0.83 at 30 Hz, so
    a1^1000 ~ 1e-81) the fitted amplitude is |H|: 1/√2 at f_c, ~1 at 1 Hz. The issue asks
    ~1%; the filter is linear and exact, so the measured agreement is ~1e-12 and 1e-9 is asserted."""
    sc = _sensor(cutoff_hz=cutoff)
    dt, periods, low = sc.timing.dt, 3000, 1.0
    k = np.arange(periods)
    forces = np.column_stack([np.sin(2 * np.pi * cutoff * k * dt), np.sin(2 * np.pi * low * k * dt)])
    reads = _drive_sense(model, sc, forces)
    at_cutoff, at_low = _amplitude(reads[:, 0], cutoff, dt, 1000), _amplitude(reads[:, 1], low, dt, 1000)
    assert at_cutoff == pytest.approx(1 / math.sqrt(2), rel=0.01)
    assert at_cutoff == pytest.approx(1 / math.sqrt(2), abs=1e-9)
    assert at_low == pytest.approx(1.0, rel=0.01)
    assert at_low == pytest.approx(_gain(*tustin_lowpass(cutoff, dt), low, dt), abs=1e-9)
    # and sample by sample it is the difference equation y = b0 x + b1 x' + a1 y' from rest
    b0, b1, a1 = tustin_lowpass(cutoff, dt)
    want, x_prev, y_prev = np.empty_like(forces), np.zeros(2), np.zeros(2)
    for i, x in enumerate(forces):
        y_prev = b0 * x + b1 * x_prev + a1 * y_prev
        x_prev = x
        want[i] = y_prev
    np.testing.assert_allclose(reads, want, rtol=1e-13, atol=1e-15)


def test_filter_starts_settled_on_the_bias(model):
    """The run's initial memory holds the filter at its bias: with no force the reading is the bias
    from the first sample on, no start-up transient that could trip the switch."""
    sc = _sensor(cutoff_hz=30.0, bias=[2.0, -1.5])
    reads = _drive_sense(model, sc, np.zeros((50, 2)))
    np.testing.assert_allclose(reads, np.tile([2.0, -1.5], (50, 1)), rtol=1e-15)


# -- (b) the delays -----------------------------------------------------------------------------


@pytest.mark.parametrize("delay", [0, 1, 3])
def test_compiled_sense_reads_the_force_exactly_d_periods_old(model, delay):
    sc = _sensor(delay=delay)
    rng = np.random.default_rng(delay)
    step = np.zeros((40, 2))
    step[10:] = [3.7, -1.2345678901234567]
    reads = _drive_sense(model, sc, step)
    assert int(np.flatnonzero(reads.any(axis=1))[0]) == 10 + delay
    assert np.array_equal(reads[10 + delay:], step[10: 40 - delay])
    forces = rng.normal(size=(60, 2)) * 10.0 ** rng.uniform(-3, 3, size=(60, 1))
    reads = _drive_sense(model, sc, forces)
    # before d periods have passed the oldest value there is is read: period 0's
    shifted = forces[np.maximum(np.arange(60) - delay, 0)]
    assert np.array_equal(reads, shifted)


@pytest.mark.parametrize("delay", [0, 1, 3])
def test_a_runs_sensed_force_is_the_true_force_d_periods_old(delay):
    res = _run(_sensor(delay=delay))
    true, sensed = _true_force_at_samples(res), _column(res, "force_sensed")
    assert np.abs(true).max() > 100, "the run has an impact to delay"
    assert np.array_equal(sensed, true[np.maximum(np.arange(len(true)) - delay, 0)])


@pytest.mark.parametrize("delay", [0, 1, 3])
def test_the_applied_torque_is_the_demanded_one_d_rows_old(delay):
    sc = with_values(BASE, {"timing.control_delay": delay}, "test")
    res = _run(sc)
    tau, applied = _column(res, "tau"), _column(res, "tau_applied")
    assert np.array_equal(applied, tau[np.maximum(np.arange(len(tau)) - delay, 0)])
    if delay:
        assert not np.array_equal(applied, tau)
        # and the plant integrated the applied torque: the state after period k is RK4 with τ_applied[k]
        m, N = res.model, res.model.substeps
        theta = scenario_theta(m, sc)
        for k in (0, delay, 500, int(_first_contact_time(res) / sc.timing.dt) + 2):
            x_k, x_next = res.raw.sub[k * N, : 2 * m.n], res.raw.sub[(k + 1) * N, : 2 * m.n]
            np.testing.assert_array_equal(m.rk4_period(x_k, applied[k], k * sc.timing.dt, theta)[0], x_next)


# -- (c) the noise ------------------------------------------------------------------------------

FAR_WALL = {"wall.point": [-3.0, 0.0]}  # never reached in 1.5 s: every period is before contact


def test_noise_is_reproducible_from_the_seed_and_has_the_configured_sigma():
    """σ = 0.5 N, bias (0.3, −0.2) N, no filter, no delay, 1500 periods × 2 axes = 3000 samples
    before any contact. σ̂'s relative standard error is 1/√(2·3000) = 1.3%, so 5% is ~4 standard
    errors (and the seed is fixed: the same verdict every time); the mean's standard error is
    σ/√3000 = 0.009 N, 4 of them asserted."""
    sigma, bias = 0.5, np.array([0.3, -0.2])
    sc = with_values(BASE, {**FAR_WALL, "sensor.noise_std": sigma, "sensor.bias": bias.tolist(), "sensor.seed": 1}, "t")
    first, again = _run(sc), _run(sc)
    other = _run(with_values(sc, {"sensor.seed": 2}, "t"))
    sensed = _column(first, "force_sensed")
    assert np.array_equal(sensed, _column(again, "force_sensed"))
    assert np.array_equal(first.raw.sub, again.raw.sub) and np.array_equal(first.raw.ctrl, again.raw.ctrl)
    assert (sensed != _column(other, "force_sensed")).mean() > 0.99
    true = _true_force_at_samples(first)
    assert not true.any(), "no contact in this run"
    residual = sensed - (true + bias)
    samples = residual.size
    assert samples == 3000
    assert np.std(residual, ddof=1) == pytest.approx(sigma, rel=0.05)
    assert np.all(np.abs(residual.mean(axis=0)) < 4 * sigma / math.sqrt(len(residual)))
    # exactly the runtime's draw from the seed, scaled by σ in the generated code
    w = noise_samples(sigma, 1, np.zeros((sc.timing.n_periods, 2)))
    np.testing.assert_allclose(residual, sigma * w, rtol=0, atol=1e-15)
    # the same seed gives the same samples at another σ (paired comparisons across noise levels)
    louder = _run(with_values(sc, {"sensor.noise_std": 2.0}, "t"))
    np.testing.assert_allclose((_column(louder, "force_sensed") - bias) / 2.0, residual / sigma, rtol=0, atol=1e-15)


def test_noisy_runs_through_the_impact_are_reproducible():
    sc = _sensor(preset="joint-torque-estimate", seed=42)
    a, b = _run(sc), _run(sc)
    assert np.array_equal(a.raw.sub, b.raw.sub) and np.array_equal(a.raw.ctrl, b.raw.ctrl) and np.array_equal(a.raw.z, b.raw.z)
    c = _run(with_values(sc, {"sensor.seed": 43}, "t"))
    assert not np.array_equal(_column(a, "force_sensed"), _column(c, "force_sensed"))


# -- (d) the ideal preset -----------------------------------------------------------------------


def test_ideal_sensor_reads_the_true_force_and_the_drives_apply_the_demanded_torque():
    res = _run(BASE)
    assert BASE.sensor.ideal and BASE.sensor.preset == "ideal" and BASE.timing.control_delay == 0
    true = _true_force_at_samples(res)
    assert np.abs(true).max() > 100
    assert np.array_equal(_column(res, "force_sensed"), true)
    assert np.array_equal(_column(res, "tau_applied"), _column(res, "tau"))
    # the switch's forces are the configured threshold itself
    c = controller_params(BASE)
    assert c["impact_threshold"] == c["trust_force"] == BASE.impact_threshold
    # the first impact is the first sample whose true |F| passes the threshold
    first = int(np.flatnonzero(np.hypot(true[:, 0], true[:, 1]) > BASE.impact_threshold)[0])
    assert res.first_impact_time == pytest.approx(first * BASE.timing.dt, abs=1e-15)


@pytest.mark.parametrize("preset", ["wrist-ft", "joint-torque-estimate"])
def test_a_preset_with_every_figure_zeroed_is_the_ideal_sensor(preset):
    zeroed = scenario_from_dict({"sensor": {"preset": preset, "noise_std": 0.0, "bias": [0.0, 0.0], "cutoff_hz": 0.0,
                                            "delay": 0, "resolution": 0.0, "seed": 99}})
    assert zeroed.sensor.ideal
    ideal, explicit = _run(BASE), _run(zeroed)
    for a, b in ((ideal.raw.sub, explicit.raw.sub), (ideal.raw.ctrl, explicit.raw.ctrl), (ideal.raw.z, explicit.raw.z)):
        assert np.array_equal(a, b)
    assert ideal.first_impact_time == explicit.first_impact_time
    assert [e.peak_force for e in ideal.episodes] == [e.peak_force for e in explicit.episodes]


# -- (e) the switch's thresholds ----------------------------------------------------------------


NOISY = [
    {"preset": "wrist-ft"},
    {"preset": "joint-torque-estimate"},
    {"preset": "joint-torque-estimate", "noise_std": 5.0},  # the study's largest σ, behind the 30 Hz filter
    {"noise_std": 5.0},  # unfiltered 5 N noise, no bias, no delay
    {"noise_std": 1.0, "bias": [3.0, -3.0], "resolution": 0.5},
]


@pytest.mark.parametrize("values", NOISY, ids=lambda v: ",".join(f"{k}={x}" for k, x in v.items()))
def test_no_impact_is_detected_before_the_tool_touches_the_wall(values):
    """Five seeds each (~725 samples before contact per run): the first impact is never before
    the first substep with a contact force, and it is detected (the threshold is not so high that
    the impact goes unseen). Before it, u stays the commanded direction (eq. 18 only follows a
    force above the trust force)."""
    for seed in range(5):
        sc = _sensor(**values, seed=seed)
        res = _run(sc)
        t_contact = _first_contact_time(res)
        assert res.first_impact_time is not None, (values, seed)
        assert res.first_impact_time >= t_contact, (values, seed, res.first_impact_time, t_contact)
        before = res.raw.t_ctrl < t_contact
        c = controller_params(sc)
        sensed = _column(res, "force_sensed")[before]
        assert np.hypot(sensed[:, 0], sensed[:, 1]).max() <= c["impact_threshold"]
        np.testing.assert_array_equal(_column(res, "u")[before], np.tile(sc.direction, (int(before.sum()), 1)))
        assert c["trust_force"] >= c["impact_threshold"] >= sc.impact_threshold


def test_detection_threshold_sits_above_the_noise_floor():
    """thresholds(): detect = max(threshold, floor + DETECT_SIGMAS·σ_f·√m), floor = ‖b‖ + (res/2)√m."""
    th = thresholds(1.0, 1.0, (2.0, 2.0), 30.0, 0.0, 1e-3)
    sigma_f = filtered_noise_std(1.0, 30.0, 1e-3)
    assert th.detect == pytest.approx(math.hypot(2.0, 2.0) + DETECT_SIGMAS * sigma_f * math.sqrt(2), rel=1e-15)
    assert th.trust >= th.detect
    ideal = thresholds(1.0, 0.0, (0.0, 0.0), 0.0, 0.0, 1e-3)
    assert ideal.detect == ideal.trust == 1.0

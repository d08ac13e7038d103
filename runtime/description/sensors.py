"""Force-sensor presets and the detection thresholds a noisy sensor needs (CasADi-free).

A preset is a set of `[sensor]` values with their sources (docs/sensing.md); explicit keys in a
scenario override them. The figures:

- `wrist-ft`, an ATI Mini45-class 6-axis F/T sensor at the wrist: resolution 1/16 N (ATI's
  datasheet for the SI-145-5 calibration), white noise σ = 0.02 N per sample (lab-measured at
  2 kHz), a bias of 0.1 N per axis (a sensor zeroed before the motion, within the 0.17 N drift
  measured over 10 minutes), the Net F/T box's 152 Hz low-pass (one of its settings, group delay
  about 1 ms) and one control period of transport delay.
- `joint-torque-estimate`, the external force a Panda-like arm estimates from its joint torques.
  No official noise figure exists; we assume σ = 1 N per axis, a bias of 2 N per axis and a
  30 Hz low-pass with one period of delay. Why: the estimate is J⁺ᵀ(τ_measured − τ_model), and
  residual joint friction and model error of a few tenths of a N m at lever arms of 0.3–0.6 m
  give offsets of one to a few N (franka_ros issue 404 reports errors of this size, worse near
  singular J); users low-pass it at tens of Hz. The study sweeps σ to 5 N around this choice.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nullimpact.vocab import SensorPreset


@dataclass(frozen=True)
class SensorFigures:
    """A preset's values: the same keys as `[sensor]` (bias one value, for every task axis)."""

    noise_std: float  # N per axis
    bias: float  # N per axis
    cutoff_hz: float  # 0: no filter
    delay: int  # control periods
    resolution: float  # N, 0: none


PRESETS: dict[str, SensorFigures] = {
    SensorPreset.IDEAL: SensorFigures(0.0, 0.0, 0.0, 0, 0.0),
    SensorPreset.WRIST_FT: SensorFigures(0.02, 0.1, 152.0, 1, 1.0 / 16.0),
    SensorPreset.JOINT_TORQUE_ESTIMATE: SensorFigures(1.0, 2.0, 30.0, 1, 0.0),
}

DETECT_SIGMAS = 4.0
"""An impact is a sensed |F| above the noise floor by this many σ·√m (the filtered noise's
norm): a false detection on χ²_m noise is then below 1e-7 per sample for m = 2 and 3."""

TRUST_FACTOR = 10.0
"""F/|F| steers the index (eq. 18) only above this many times the floor plus one σ·√m: the bias
then tilts the direction by at most 1/10 rad (6°) and the noise by about as much."""


def tustin_lowpass(cutoff_hz: float, dt: float) -> tuple[float, float, float]:
    """(b0, b1, a1) of y = b0 x + b1 x' + a1 y': Tustin's first-order low-pass prewarped so that
    its gain is exactly 1/√2 at the cutoff; (1, 0, 0), no filter, for a cutoff of 0."""
    if cutoff_hz <= 0:
        return 1.0, 0.0, 0.0
    k = math.tan(math.pi * cutoff_hz * dt)
    return k / (1 + k), k / (1 + k), (1 - k) / (1 + k)


def filtered_noise_std(noise_std: float, cutoff_hz: float, dt: float) -> float:
    """σ of white noise after the low-pass: Σh² = K/(1+K) for Tustin's first-order filter."""
    if cutoff_hz <= 0:
        return noise_std
    k = math.tan(math.pi * cutoff_hz * dt)
    return noise_std * math.sqrt(k / (1 + k))


@dataclass(frozen=True)
class Thresholds:
    """The switch's two forces for a sensor: detect an impact above `detect`, trust F/|F| above `trust`."""

    detect: float
    trust: float


def thresholds(impact_threshold: float, noise_std: float, bias: tuple[float, ...], cutoff_hz: float,
               resolution: float, dt: float) -> Thresholds:
    """The detection and trust forces of the eq. 18 switch behind this sensor.

    floor = ‖b‖ + (resolution/2)√m is what the sensor reports with no contact, σ_f√m the norm of
    its filtered noise. detect = max(threshold, floor + DETECT_SIGMAS σ_f√m), trust = max(detect,
    TRUST_FACTOR (floor + σ_f√m)). The ideal sensor gives both = impact.threshold: the paper's switch."""
    m = len(bias)
    sigma = filtered_noise_std(noise_std, cutoff_hz, dt) * math.sqrt(m)
    floor = math.sqrt(sum(b * b for b in bias)) + 0.5 * resolution * math.sqrt(m)
    detect = max(impact_threshold, floor + DETECT_SIGMAS * sigma)
    return Thresholds(detect, max(detect, TRUST_FACTOR * (floor + sigma)))


def noise_samples(noise_std: float, seed: int, out: np.ndarray) -> np.ndarray:
    """Fill `out` (periods × m, row k: period k) with the sensor's unit-variance noise samples
    of `seed`; zeros for a noiseless sensor. The generated code scales them by σ, so one seed
    gives the same samples at every σ (paired comparisons across noise levels)."""
    if noise_std > 0:
        np.random.default_rng(seed).standard_normal(out=out)
    else:
        out[...] = 0.0
    return out

"""What stands between the plant and the controller, at one control sample (SX or MX).

The force sensor (bias, white noise, a first-order low-pass, quantisation, a transport delay),
the eq. 18 index switch on what it reports, and the drives' side (a control delay, then the
torque limit). One definition, used by the generated period, by the MuJoCo plant through the
generated `sense` and `actuate` functions, and by the exported controller; docs/sensing.md.

The noise is an input: the runtime draws unit-variance samples from the scenario's seed and
the generated code scales them by σ, so the C stays a pure function and the export replays
the same samples.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca

Sym = Any  # ca.SX or ca.MX: every function here builds either


def index_switch(force, u, impacted, threshold, force_switch, trust=None):
    """(u_next, impacted_next, ‖F‖) for the sensed force F at one sample.

    A sample with ‖F‖ > threshold is an impact (the first one is the first impact); with the
    force switch on, u becomes F/‖F‖ at every such sample whose ‖F‖ also exceeds `trust`
    (the force the direction of a noisy sensor is trusted from; `threshold` when None);
    otherwise u is held.
    """
    fnorm = ca.norm_2(force)
    hit = fnorm > threshold
    follow = hit if trust is None else ca.logic_and(hit, fnorm > trust)
    switch = ca.logic_and(follow, force_switch > 0.5)
    u_next = ca.if_else(switch, force / ca.fmax(fnorm, 1e-300), u)
    return u_next, ca.fmax(impacted, hit), fnorm


def delayed(current: Sym, line: Sym, delay: Sym, count: Sym) -> tuple[Sym, Sym]:
    """(the value `delay` periods old, the line after this period) of a delay line.

    `line` holds the last L values, newest first (slot j is j + 1 periods old). Before `delay`
    periods have passed the oldest value there is is read, the one of period 0 (`count` is the
    number of periods so far). The selection is a sum of if_else terms of which one is not
    zero, so the value read is bit-exact.
    """
    size = current.shape[0]
    slots = line.shape[0] // size
    age = ca.fmin(delay, count)
    zero = ca.DM.zeros(size, 1)
    out = ca.if_else(age < 0.5, current, zero)
    for j in range(slots):
        out = out + ca.if_else(ca.fabs(age - (j + 1)) < 0.5, line[j * size:(j + 1) * size], zero)
    shifted = ca.vertcat(current, line[: (slots - 1) * size]) if slots > 1 else current
    return out, shifted


@dataclass(frozen=True)
class Sensed:
    """One sample through the sensor and the switch."""

    u: Sym  # the index direction after eq. 18
    impacted: Sym  # the latched impact flag
    force: Sym  # what the controller read
    sensor_in: Sym  # the filter's input this period (its next x')
    sensor_out: Sym  # the filter's output this period (its next y')
    force_line: Sym  # the delay line after this period


def sense(force: Sym, noise: Sym, mem: dict, th: dict) -> Sensed:
    """The sensor and the switch at one sample: `force` is the true contact force, `noise` the
    unit-variance samples of this period, `mem` and `th` the split memory and parameters.

    raw = F + b + σw; y = b0·raw + b1·raw' + a1·y' (Tustin's first-order low-pass, prewarped to the
    cutoff: b0 = b1 = K/(1+K), a1 = (1−K)/(1+K), K = tan(π f_c dt); 1, 0, 0 without a filter);
    quantised to the resolution; read `sense_delay` periods later. With the ideal sensor
    (b = 0, σ = 0, no filter, no resolution, no delay) the value read is F, bit for bit."""
    raw = force + th["bias"] + th["noise_std"] * noise
    lp = th["lowpass"]
    filtered = lp[0] * raw + lp[1] * mem["sensor_in"] + lp[2] * mem["sensor_out"]
    res = th["resolution"]
    quantised = ca.if_else(res > 0, res * ca.floor(filtered / ca.fmax(res, 1e-300) + 0.5), filtered)
    read, line = delayed(quantised, mem["force_line"], th["sense_delay"], mem["periods"])
    u, impacted, _ = index_switch(read, mem["u"], mem["impacted"], th["threshold"], th["force_switch"],
                                  th["trust_force"])
    return Sensed(u, impacted, read, raw, filtered, line)


def actuate(tau: Sym, mem: dict, th: dict, limit: ca.DM | None) -> tuple[Sym, Sym]:
    """(the torque that acts this period, the torque line after it): the torque computed
    `control_delay` periods ago, clipped to ±`limit` when theta's `torque_clip` asks (a drive
    saturates; None: a robot without effort limits)."""
    applied, line = delayed(tau, mem["torque_line"], th["control_delay"], mem["periods"])
    if limit is not None:
        applied = ca.if_else(th["torque_clip"] > 0.5, ca.fmin(ca.fmax(applied, -limit), limit), applied)
    return applied, line

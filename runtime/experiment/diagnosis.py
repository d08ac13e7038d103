"""Why a run diverged. Runs on the failure path only, after the loop, never inside it.

The KD-JSD null loop makes the self-motion follow the gradient flow ν_d = κZᵀ∇m. Near
a maximum of the index that flow relaxes at the rate ρ = spectral radius of
κ(∂(Zᵀ∇m)/∂q)Z (`Model.null_flow_rate`), which grows with ‖Z‖², so it can grow many
times over along a path while J_a is still well conditioned. The torque is held for
one control period, which acts on that mode like one explicit Euler step: its pole per
period is 1 − ρ·dt, stable only while ρ·dt < 2. Past that the torque flips sign and
grows each period until the joint-speed guard stops the run. A smaller dt only
postpones the crossing. tests/integration/test_null_flow_stability.py checks both numbers against
the Jacobian of the generated one-period map.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from nullimpact.description.scenario import Scenario
from nullimpact.model import Model
from nullimpact.verdict import RawRun, singular_message, stopped_earlier
from nullimpact.vocab import NullFlow, Status

HELD_INPUT_STABILITY_LIMIT = 2.0
"""|λ|·dt bound for a first-order mode driven by a zero-order-hold input."""

STIFF_NULL_FLOW = "null-space gradient flow too stiff for the control period"
"""Tag that starts the diagnosis message (the sweep report counts runs by it)."""

WINDOW_PERIODS = 300
"""How far before the divergence to look (s = WINDOW_PERIODS · dt)."""

COARSE_STRIDE = 10
"""The rate changes by a few % per period, so scan every 10th sample, then refine."""


def null_flow_rates(model: Model, raw: RawRun, kappa: float, periods: range, flow: str = "paper",
                    dt: float | None = None) -> np.ndarray:
    """ρ(t_k) of the null-space flow at the control samples `periods` of a finished run."""
    n, N = model.n, model.substeps
    u_a, u_b = model.control_layout.offsets()["u"]
    return np.array([model.null_flow_rate(raw.sub[k * N, :n], raw.ctrl[k, u_a:u_b], kappa, flow, dt)
                     for k in periods])


def initial_null_flow_note(model: Model, sc: Scenario, q0: np.ndarray) -> str | None:
    """A preflight warning when the flow is already too fast for dt at the start."""
    kappa = sc.kappa_applied
    if kappa == 0.0:
        return None
    dt = sc.timing.dt
    rate_dt = model.null_flow_rate(q0, sc.initial_index_direction(), kappa, sc.gains.null_flow, dt) * dt
    if rate_dt <= HELD_INPUT_STABILITY_LIMIT:
        return None
    return (f"{STIFF_NULL_FLOW} at q0: rate·dt = {rate_dt:.2f} > {HELD_INPUT_STABILITY_LIMIT:g}; the null "
            f"motion will be unstable from the first periods: lower gains.kappa or timing.dt"
            + (', or set gains.null_flow = "stable"' if sc.gains.null_flow == NullFlow.PAPER else ""))


SAMPLED_LOOP_UNSTABLE = "feedback loop unstable under the held torque"
"""Tag that starts the message for gains whose sampled loop diverges whatever the flow."""


def sampled_pd_radius(kp: float, kd: float, dt: float) -> float:
    """Spectral radius of the task loop ë = −k_d ė − k_p e with the command held for dt.

    Inverse dynamics makes each task axis a double integrator; its exact zero-order-hold map is
    [[1, dt], [0, 1]] + [dt²/2, dt]ᵀ [−k_p, −k_d]. Stable iff the radius is below 1.
    """
    A = np.array([[1.0 - 0.5 * kp * dt * dt, dt - 0.5 * kd * dt * dt], [-kp * dt, 1.0 - kd * dt]])
    return float(np.abs(np.linalg.eigvals(A)).max())


def unstable_gains(sc: Scenario) -> str | None:
    """Gains whose sampled loop is unstable before any null-space flow acts (the null velocity
    loop ν̇ = −k_n(ν − ν_d) held for dt has the pole 1 − k_n·dt; the task loop `sampled_pd_radius`)."""
    dt = sc.timing.dt
    problems = []
    kn_dt = sc.gains.kn * dt
    if kn_dt >= HELD_INPUT_STABILITY_LIMIT:
        problems.append(f"gains.kn·dt = {kn_dt:.3g} ≥ {HELD_INPUT_STABILITY_LIMIT:g} (the null velocity loop's "
                        f"pole 1 − kn·dt = {1 - kn_dt:.3g})")
    for axis, (kp, kd) in enumerate(zip(sc.gains.kp, sc.gains.kd, strict=False)):
        radius = sampled_pd_radius(kp, kd, dt)
        if radius >= 1.0:
            problems.append(f"gains.kp[{axis}] = {kp:g}, gains.kd[{axis}] = {kd:g} at dt = {dt:g} s (the task "
                            f"loop's sampled radius {radius:.3g} ≥ 1)")
    if not problems:
        return None
    return (f"{SAMPLED_LOOP_UNSTABLE}: " + "; ".join(problems)
            + "; lower the gains or timing.dt (no null-space flow can fix this)")


def stiff_null_flow(model: Model, raw: RawRun, sc: Scenario) -> str | None:
    """If the gradient flow outran the control period before a divergence, say when and by how much."""
    kappa = sc.kappa_applied
    if kappa == 0.0 or not len(raw.t_ctrl):
        return None
    dt, end = sc.timing.dt, len(raw.t_ctrl)
    start = max(0, end - WINDOW_PERIODS)

    def first_over(periods: range) -> tuple[int, float] | None:
        rate_dt = null_flow_rates(model, raw, kappa, periods, sc.gains.null_flow, dt) * dt
        over = np.flatnonzero(rate_dt > HELD_INPUT_STABILITY_LIMIT)
        return (periods[over[0]], float(rate_dt[over[0]])) if over.size else None

    coarse = range(start, end, COARSE_STRIDE)
    hit = first_over(coarse)
    if hit is None:  # only the samples after the last coarse one are left
        hit = first_over(range(coarse[-1] + 1, end))
    else:  # the first crossing lies in the stride that ends at the coarse hit
        hit = first_over(range(max(start, hit[0] - COARSE_STRIDE + 1), hit[0] + 1))
    if hit is None:
        return None
    k, rate_dt = hit
    cond_a = model.control_layout.offsets()["cond_ja"][0]
    fix = ('lower gains.kappa or timing.dt (the rate grows with ‖Z‖², so either may only delay it), '
           'or set gains.null_flow = "stable"' if sc.gains.null_flow == NullFlow.PAPER else "lower gains.kappa or timing.dt")
    return (
        f"{STIFF_NULL_FLOW}: rate·dt = ρ(∂ν_d/∂q Z)·dt = {rate_dt:.2f} > "
        f"{HELD_INPUT_STABILITY_LIMIT:g} from t = {k * dt:.4f} s (cond(J_a) = {raw.ctrl[k, cond_a]:.3g}); {fix}"
    )


SWITCH_RUNAWAY = "null-space flow ran away after the force switch"
"""Tag of the second failure mode: eq. 18's switch of u far from the index maximum."""

SWITCH_WINDOW_PERIODS = 50
"""A divergence this soon after the switch is attributed to it."""

SWITCH_JUMP = 5.0
"""ν_d growing by this factor at the switch marks the jump (a slow path changes it by ~1%/period)."""


def switch_runaway(model: Model, raw: RawRun, sc: Scenario) -> str | None:
    """If ν_d jumped when u switched to F/‖F‖ (eq. 18) shortly before the divergence, say so.

    After the switch the index is far from its maximum in the new direction, so the paper's
    flow q̇ = κZZᵀ∇m starts fast, and its speed grows with ‖Z‖² along the way: a runaway,
    not a period-doubling, so ρ·dt may stay below 2.
    """
    if sc.kappa_applied == 0.0 or len(raw.t_ctrl) < 2:
        return None
    offs = model.control_layout.offsets()
    (ua, ub), (da, db) = offs["u"], offs["nu_d"]
    u, nu_d = raw.ctrl[:, ua:ub], np.linalg.norm(raw.ctrl[:, da:db], axis=1)
    turned = np.flatnonzero(np.abs(np.einsum("ij,ij->i", u[1:], u[:-1])) < 1.0 - 1e-9) + 1
    end = len(raw.t_ctrl)
    turned = turned[turned >= end - SWITCH_WINDOW_PERIODS]
    if not turned.size:
        return None
    k = int(turned[0])
    before, after = float(nu_d[k - 1]), float(nu_d[k])
    if not after > SWITCH_JUMP * max(before, 1e-12):
        return None
    angle = math.degrees(math.acos(float(np.clip(u[k] @ u[k - 1], -1.0, 1.0))))
    fix = ' (its speed grows with ‖Z‖²): set gains.null_flow = "stable"' if sc.gains.null_flow == NullFlow.PAPER else ""
    return (f"{SWITCH_RUNAWAY}: at t = {k * sc.timing.dt:.4f} s u turned by {angle:.0f}° to F/‖F‖ (eq. 18) and "
            f"‖ν_d‖ jumped from {before:.3g} to {after:.3g}; the self-motion then accelerated until "
            f"the joint-speed guard{fix}")


NEAR_SINGULAR = "diverged near a singularity of J M⁻¹ Jᵀ"
"""Tag of the third failure mode: the task law close to a singular arm, torque held for a period."""

NEAR_SINGULAR_PERIODS = 50
"""How far before the divergence (in control periods) a near-singular arm is looked for."""

NEAR_SINGULAR_CONDITION = 100.0
"""cond(J M⁻¹ Jᵀ) from which the arm counts as near-singular: the task law's joint accelerations
along the weak direction are this many times those along the strong one. Over 1,195 runs of the
unknown-wall study that ended ok, the largest value per run had a median of 3.6 and a 99th percentile
of 38; 0.5% passed 100 (one reached 879) and still ended ok, so this names a likely cause."""


def near_singularity(model: Model, raw: RawRun, sc: Scenario) -> str | None:
    """If the arm was close to a singularity of J M⁻¹ Jᵀ shortly before the divergence, say so.

    There the task law asks for joint accelerations that grow with the condition number, and
    a torque held for one period no longer fits the arm that moves under it (q̈* changes within
    the period by far more than the task's own dynamics), so the loop can blow up while the
    sampled condition number is still below limits.max_condition: a light distal link pressed
    into a fold reached 530 to 860 before its joint speeds passed 1000 rad/s.
    """
    offs = model.control_layout.offsets()
    if "cond_linv" not in offs or not len(raw.t_ctrl):
        return None
    cond = raw.ctrl[-NEAR_SINGULAR_PERIODS:, offs["cond_linv"][0]]
    k = int(np.argmax(cond))
    worst = float(cond[k])
    if not worst >= NEAR_SINGULAR_CONDITION:
        return None
    t = float(raw.t_ctrl[len(raw.t_ctrl) - len(cond) + k])
    return (f"{NEAR_SINGULAR}: cond(J M^-1 J^T) reached {worst:.3g} at t = {t:.4f} s "
            f"(limits.max_condition = {sc.limits.max_condition:g}); close to a singular arm the task law's "
            f"joint accelerations grow with it and a torque held for a period no longer fits the moving arm; "
            f"set limits.max_condition below {worst:.3g} to stop such runs as `singular` first")


def diagnose(model: Model, raw: RawRun, sc: Scenario) -> str | None:
    """Why a diverged run diverged, when one of the known causes explains it."""
    return unstable_gains(sc) or stiff_null_flow(model, raw, sc) or switch_runaway(model, raw, sc)


def explain_divergence(model: Model, raw: RawRun, sc: Scenario) -> tuple[RawRun, str | None]:
    """(the run, why it diverged): a known cause; else a singularity crossed between two samples,
    a fact, which makes the run `singular` there; else, the likely cause, a near-singular arm."""
    cause = diagnose(model, raw, sc)
    if cause:
        return replace(raw, message=f"{raw.message}; cause: {cause}"), cause
    crossed = singular_crossing(model, raw, sc)
    if crossed is not None:
        return crossed, None
    cause = near_singularity(model, raw, sc)
    return (replace(raw, message=f"{raw.message}; cause: {cause}"), cause) if cause else (raw, None)


def singular_crossing(model: Model, raw: RawRun, sc: Scenario) -> RawRun | None:
    """The run as the condition guard would have stopped it, had it looked between two samples.

    The guard reads cond(J M⁻¹ Jᵀ) (and cond(J_a) for the laws that use it) at the control
    samples. An arm pushed along the wall into a fold (e.g. q₂ → −π with the links aligned) can
    cross the singular configuration inside a few ms: cond goes 19 → 143 → singular → 16 from
    one sample to the next, the task inverse blows the joint speeds up, and the run ends
    `diverged`, up to tens of periods later (14 on the unknown-wall study's seed 7, sample 788,
    where the arm flailed at 400 rad/s before passing 1000). So this searches every substep of
    the diverged run, from its start (~5 µs each, about ten times the cost of simulating it); the
    first one past limits.max_condition makes the run `singular` there.
    """
    n, N, limit = model.n, model.substeps, sc.limits.max_condition
    for row in range(len(raw.sub)):
        q = raw.sub[row, :n]
        d = model.decomposition(q)
        conds = {"J M^-1 J^T": float(np.squeeze(d["cond_linv"]))}
        if sc.uses_partition:
            conds["J_a"] = float(np.squeeze(d["cond_ja"]))
        which, worst = max(conds.items(), key=lambda kv: kv[1])
        if not worst <= limit:
            when = f"{row * sc.timing.dt / N:.5f} s, between two control samples"
            message = (singular_message(when, which, worst, sc, q)
                       + f" (the arm crossed a singular configuration within a period; it then {raw.message})")
            return stopped_earlier(model, sc, raw, row // N, Status.SINGULAR, message)
    return None

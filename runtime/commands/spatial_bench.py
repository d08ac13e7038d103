"""`make bench`, spatial rows: the project on a 7-DOF arm against what a user would write instead.

For each robot (panda, iiwa14), one process, interleaved rounds after a warm-up:

- run_ms: `Simulator.run` of the robot's default scenario (α = 45°, velocity+force, 1.5 s,
  1 kHz control, 5 RK4 substeps, logged): the full KD-JSD controller with the null terms;
- control_us: one generated `control` call (null terms + law) on bound buffers;
- mujoco_ms: MuJoCo stepping the same URDF (MjSpec import, runtime/plants/mjcf.py) with its RK4
  at the same substep, a joint PD torque (plus gravity) computed in Python once per 1 ms period;
- pinocchio_ms: `pinocchio.aba` in a Python RK4 loop (4 calls per substep), the same PD + gravity.

Both alternatives are lower bounds on a user's own loop (a PD is far cheaper than KD-JSD in
Python). codegen_clean_s / codegen_noop_s: `nullimpact codegen --robot R` into an empty cache,
then again, each in a subprocess.
"""

from __future__ import annotations

import statistics
import time
import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np

from runtime.experiment.run import model_for, resolve_q0
from runtime.experiment.scenario import Scenario, default_scenario
from runtime.loader import resolve_any_robot
from runtime.model import Model
from runtime.simulate import Simulator, scenario_theta

SPATIAL_TARGETS = {
    "codegen_clean_s": ("<=", 60.0),
    "codegen_noop_s": ("<=", 1.0),
    "run_ms": ("<=", 60.0),  # Panda; reported for every robot
    "control_us": ("<=", 15.0),
    "speedup_mujoco": (">=", 5.0),
    "speedup_pinocchio": (">=", 5.0),
}
PD_KP, PD_KD = 50.0, 1.0
"""Joint PD of the alternatives (N m/rad, N m s/rad), plus gravity compensation, held for each 1 ms
period. A held PD is a discrete controller: it is stable only while kd·dt/I < 2 for the smallest
joint inertia I (the Panda's wrist with the hand: ~0.01 kg m²), so kd = 20 diverges within 20 ms
and kd = 1 does not. The gains do not change the cost per step; staying near q0 keeps MuJoCo's
joint-limit constraints inactive, so its timing is that of free motion, as the project's is."""


def _scenario(robot, duration: float) -> Scenario:
    sc = default_scenario(robot)
    return replace(sc, timing=replace(sc.timing, duration=duration))


def _project(model: Model, sc: Scenario, q0: np.ndarray) -> Callable[[], float]:
    sim = Simulator(model)
    theta = scenario_theta(model, sc)
    x0 = np.concatenate([q0, np.zeros(model.n)])
    z0 = np.concatenate([sc.initial_index_direction(), [0.0, 0.0]])

    def once() -> float:
        t = time.perf_counter()
        sim.run(theta, x0, z0, sc.timing.n_periods, sc)
        return time.perf_counter() - t

    return once


def control_call_us(model: Model, sc: Scenario, q0: np.ndarray, calls: int = 20000) -> float:
    """Median-of-5 µs per generated `control` call on its bound buffers (the hot path's call)."""
    fn = model.library["control"]
    fn(q0, np.zeros(model.n), 0.1, sc.initial_index_direction(), scenario_theta(model, sc))  # fills the inputs
    call = fn.call
    samples = []
    for _ in range(5):
        t = time.perf_counter()
        for _ in range(calls):
            call()
        samples.append((time.perf_counter() - t) / calls * 1e6)
    return statistics.median(samples)


def _moving_and_locked(urdf_text: str, chain) -> dict[str, float]:
    """Every non-fixed URDF joint off the chain, locked where the chain locks it (else 0 clipped)."""
    locked = dict(chain.locked)
    out = {}
    for joint in ET.fromstring(urdf_text).iter("joint"):
        name, kind = joint.get("name"), joint.get("type")
        if kind == "fixed" or name in chain.joint_names:
            continue
        limit = joint.find("limit")
        lo = float(limit.get("lower", 0.0)) if limit is not None else 0.0
        hi = float(limit.get("upper", 0.0)) if limit is not None else 0.0
        out[name] = locked.get(name, float(np.clip(0.0, lo, hi)))
    return out


def _mujoco(sc: Scenario, q0: np.ndarray) -> Callable[[], float] | None:
    try:
        import mujoco
    except ImportError:
        return None
    from runtime.plants.mjcf import urdf_spec

    chain = sc.robot
    text = Path(chain.urdf).read_text()
    robot = urdf_spec(mujoco, text, chain.tool_link, chain.tool_point, _moving_and_locked(text, chain), chain.gravity)
    m = robot.spec.compile()
    if m.nv != chain.n:
        raise RuntimeError(f"MuJoCo's import of {chain.name} has {m.nv} dofs, the chain {chain.n}")
    m.opt.timestep = sc.timing.dt / sc.timing.substeps
    m.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    m.opt.gravity[:] = chain.gravity
    d = mujoco.MjData(m)
    order = [m.joint(name).dofadr[0] for name in chain.joint_names]
    steps, substeps = sc.timing.n_periods, sc.timing.substeps

    def once() -> float:
        mujoco.mj_resetData(m, d)
        d.qpos[order] = q0
        t = time.perf_counter()
        for _ in range(steps):
            # qfrc_bias (gravity + Coriolis) is from the last step's forward pass: free to read
            d.qfrc_applied[:] = PD_KP * (q0 - d.qpos) - PD_KD * d.qvel + d.qfrc_bias
            for _ in range(substeps):
                mujoco.mj_step(m, d)
        return time.perf_counter() - t

    return once


def _pinocchio(sc: Scenario, q0: np.ndarray) -> Callable[[], float] | None:
    try:
        import pinocchio as pin
    except ImportError:
        return None
    chain = sc.robot
    full = pin.buildModelFromUrdf(chain.urdf)
    locked = _moving_and_locked(Path(chain.urdf).read_text(), chain)
    ref = pin.neutral(full)
    ids = []
    for name, value in locked.items():
        jid = full.getJointId(name)
        ref[full.joints[jid].idx_q] = value
        ids.append(jid)
    model = pin.buildReducedModel(full, ids, ref) if ids else full
    model.gravity.linear = np.array(chain.gravity)
    data = model.createData()
    if model.nv != chain.n:
        raise RuntimeError(f"Pinocchio's reduction of {chain.name} has {model.nv} dofs, the chain {chain.n}")
    h = sc.timing.dt / sc.timing.substeps
    steps, substeps = sc.timing.n_periods, sc.timing.substeps
    aba, gravity = pin.aba, pin.computeGeneralizedGravity

    def once() -> float:
        q, v = q0.copy(), np.zeros(chain.n)
        t = time.perf_counter()
        for _ in range(steps):
            tau = PD_KP * (q0 - q) - PD_KD * v + gravity(model, data, q)
            for _ in range(substeps):
                a1 = aba(model, data, q, v, tau)
                q2, v2 = q + 0.5 * h * v, v + 0.5 * h * a1
                a2 = aba(model, data, q2, v2, tau)
                q3, v3 = q + 0.5 * h * v2, v + 0.5 * h * a2
                a3 = aba(model, data, q3, v3, tau)
                q4, v4 = q + h * v3, v + h * a3
                a4 = aba(model, data, q4, v4, tau)
                q = q + h / 6 * (v + 2 * v2 + 2 * v3 + v4)
                v = v + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
        return time.perf_counter() - t

    return once


def spatial_row(robot: str, rounds: int, duration: float, codegen: Callable[[str], tuple[float, float]] | None,
                model: Model | None = None) -> dict:
    """One `spatial` row of bench.json; `codegen(robot)` gives (clean s, no-op s) when timed."""
    clean_s, noop_s = codegen(robot) if codegen is not None else (None, None)
    sc = _scenario(resolve_any_robot(robot), duration)  # the chain with its URDF path (for MuJoCo, Pinocchio)
    model = model or model_for(sc)
    q0 = resolve_q0(model, sc)
    impls = {"run": _project(model, sc, q0), "mujoco": _mujoco(sc, q0), "pinocchio": _pinocchio(sc, q0)}
    times: dict[str, list[float]] = {k: [] for k, f in impls.items() if f is not None}
    for r in range(rounds + 1):  # round 0 is the warm-up
        for name in times:
            elapsed = impls[name]()
            if r:
                times[name].append(elapsed * 1e3)
    med = {k: statistics.median(v) for k, v in times.items()}
    row = {
        "robot": sc.robot.name,
        "codegen_clean_s": clean_s,
        "codegen_noop_s": noop_s,
        "run_ms": med["run"],
        "control_us": control_call_us(model, sc, q0),
        "mujoco_ms": med.get("mujoco"),
        "pinocchio_ms": med.get("pinocchio"),
    }
    row["speedup_mujoco"] = row["mujoco_ms"] / row["run_ms"] if row["mujoco_ms"] else None
    row["speedup_pinocchio"] = row["pinocchio_ms"] / row["run_ms"] if row["pinocchio_ms"] else None
    row["targets"] = {
        k: {"target": f"{op} {lim:g}", "value": row[k], "met": row[k] <= lim if op == "<=" else row[k] >= lim}
        for k, (op, lim) in SPATIAL_TARGETS.items() if row[k] is not None and not (k == "run_ms" and robot != "panda")
    }
    return row


def format_spatial(rows: list[dict]) -> str:
    """The spatial rows as a table plus their target verdicts."""
    head = f"{'robot':<8} {'codegen s':>9} {'no-op s':>8} {'run ms':>8} {'control µs':>10} {'mujoco ms':>10} {'pin ms':>8} {'×mujoco':>8} {'×pin':>6}"
    lines = ["spatial (default scenario, α = 45°, velocity+force):", head]

    def f(x, spec):
        return "—" if x is None else format(x, spec)

    for r in rows:
        lines.append(f"{r['robot']:<8} {f(r['codegen_clean_s'], '9.2f')} {f(r['codegen_noop_s'], '8.2f')} {r['run_ms']:>8.2f} "
                     f"{r['control_us']:>10.2f} {f(r['mujoco_ms'], '10.1f')} {f(r['pinocchio_ms'], '8.1f')} "
                     f"{f(r['speedup_mujoco'], '8.1f')} {f(r['speedup_pinocchio'], '6.1f')}")
    for r in rows:
        for k, t in r["targets"].items():
            lines.append(f"{'PASS' if t['met'] else 'FAIL'}  {r['robot']} {k:<18} {t['value']:>10.3f}   target {t['target']}")
    return "\n".join(lines)

"""`make bench`, spatial rows: the project on a 7-DOF arm against what a user would write instead.

For each robot (panda, iiwa14), one process, interleaved rounds after a warm-up:

- run_ms: `EmbeddedPlant.run` of the robot's default scenario (α = 45°, velocity+force, 1.5 s,
  1 kHz control, 5 RK4 substeps, logged): the full KD-JSD controller with the null terms;
- control_us: one generated `control` call (null terms + law) on bound buffers;
- mujoco_ms: MuJoCo stepping the same URDF (MjSpec import, runtime/plants/mjcf.py) with its RK4
  at the same step (dt/substeps = 0.2 ms, 7500 `mj_step` calls), a joint PD torque plus gravity and
  Coriolis (`qfrc_bias` of the last step, free to read) computed in Python before every step;
- pinocchio_ms: `pinocchio.aba` in a Python RK4 loop at the same step (4 calls per step), the same
  PD plus `computeGeneralizedGravity` computed before every step and held over its 4 stages.

Both loops are what a competent user writes: numpy in place on arrays allocated once, views of
MuJoCo's buffers fetched once, no per-step allocation beyond what the libraries return.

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
from typing import Any, cast

import numpy as np

from nullimpact.bench.flow_cost import flow_cost_row, sensing_cost_row, speed_limit_cost_row
from nullimpact.build.layouts import PATH_STATE
from nullimpact.description.robot import load_robot
from nullimpact.description.scenario import Scenario, default_scenario
from nullimpact.description.urdf_chain import SpatialChain
from nullimpact.experiment.parameters import initial_memory, scenario_theta
from nullimpact.experiment.run import model_for, resolve_q0
from nullimpact.model import Model
from nullimpact.plants.embedded import EmbeddedPlant

SPATIAL_TARGETS = {
    "codegen_clean_s": ("<=", 60.0),
    "codegen_noop_s": ("<=", 1.0),
    "run_ms": ("<=", 60.0),  # Panda; reported for every robot
    "control_us": ("<=", 15.0),
    "speedup_mujoco": (">=", 5.0),
    "speedup_pinocchio": (">=", 5.0),
}
PD_KP, PD_KD = 50.0, 1.0
"""Joint PD of the alternatives (N m/rad, N m s/rad), plus gravity compensation, computed each
0.2 ms RK4 step and held over it. A held PD is a discrete controller: it is stable only while
kd·h/I < 2 for the step h and the smallest joint inertia I (the Panda's wrist with the hand:
~0.01 kg m²); kd = 1 is far inside that. The gains do not change the cost per step; staying near q0 keeps MuJoCo's
joint-limit constraints inactive, so its timing is that of free motion, as the project's is."""


def _scenario(robot, duration: float) -> Scenario:
    sc = default_scenario(robot)
    return replace(sc, timing=replace(sc.timing, duration=duration))


def _project(model: Model, sc: Scenario, q0: np.ndarray) -> Callable[[], float]:
    sim = EmbeddedPlant(model)
    theta = scenario_theta(model, sc)
    x0 = np.concatenate([q0, np.zeros(model.n)])
    z0 = initial_memory(model, sc)

    def once() -> float:
        t = time.perf_counter()
        sim.run(theta, x0, z0, sc.timing.n_periods, sc)
        return time.perf_counter() - t

    return once


def control_call_us(model: Model, sc: Scenario, q0: np.ndarray, calls: int = 20000) -> float:
    """Median-of-5 µs per generated `control` call on its bound buffers (the hot path's call)."""
    fn = model.library["control"]
    fn(q0, np.zeros(model.n), 0.1, sc.initial_index_direction(), scenario_theta(model, sc), np.zeros(PATH_STATE))  # fills the inputs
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
        name, kind = cast(str, joint.get("name")), joint.get("type")  # URDF joints are named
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
    from nullimpact.plants.mjcf import urdf_spec

    chain = cast(SpatialChain, sc.robot)  # the spatial bench
    text = Path(chain.urdf).read_text(encoding="utf-8")
    robot = urdf_spec(mujoco, text, chain.tool_link, chain.tool_point, _moving_and_locked(text, chain), chain.gravity)
    m = robot.spec.compile()
    if m.nv != chain.n:
        raise RuntimeError(f"MuJoCo's import of {chain.name} has {m.nv} dofs, the chain {chain.n}")
    m.opt.timestep = sc.timing.dt / sc.timing.substeps
    m.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    m.opt.gravity[:] = chain.gravity
    d = mujoco.MjData(m)
    order = [m.joint(name).dofadr[0] for name in chain.joint_names]
    q_ref = np.empty(m.nq)
    q_ref[order] = q0  # m.nq == m.nv == n (hinges only): the PD in MuJoCo's own joint order
    total = sc.timing.n_periods * sc.timing.substeps
    qpos, qvel, qfrc, bias = d.qpos, d.qvel, d.qfrc_applied, d.qfrc_bias  # views, fetched once
    tmp = np.empty(m.nv)
    step = mujoco.mj_step

    def once() -> float:
        mujoco.mj_resetData(m, d)
        qpos[:] = q_ref
        t = time.perf_counter()
        for _ in range(total):  # the PD each RK4 step, in place on preallocated arrays
            # qfrc_bias (gravity + Coriolis) is from the last step's forward pass: free to read
            np.subtract(q_ref, qpos, out=qfrc)
            np.multiply(qfrc, PD_KP, out=qfrc)
            np.multiply(qvel, PD_KD, out=tmp)
            np.subtract(qfrc, tmp, out=qfrc)
            np.add(qfrc, bias, out=qfrc)
            step(m, d)
        return time.perf_counter() - t

    return once


def _pinocchio(sc: Scenario, q0: np.ndarray) -> Callable[[], float] | None:
    try:
        import pinocchio as pin
    except ImportError:
        return None
    chain = cast(SpatialChain, sc.robot)  # the spatial bench
    full = pin.buildModelFromUrdf(chain.urdf)
    locked = _moving_and_locked(Path(chain.urdf).read_text(encoding="utf-8"), chain)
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
    n, h = chain.n, sc.timing.dt / sc.timing.substeps
    total = sc.timing.n_periods * sc.timing.substeps
    aba, gravity = pin.aba, pin.computeGeneralizedGravity
    x, xs, K = np.empty(2 * n), np.empty(2 * n), np.empty((4, 2 * n))  # x = (q, v); K's rows = RK4 slopes
    e, dx = np.empty(n), np.empty(2 * n)
    q, v = x[:n], x[n:]
    stage = (0.5 * h, 0.5 * h, h)
    weights = np.array([1.0, 2.0, 2.0, 1.0]) * h / 6

    def once() -> float:
        x[:n], x[n:] = q0, 0.0
        t = time.perf_counter()
        for _ in range(total):  # the PD each RK4 step, held over its 4 stages
            tau = gravity(model, data, q)
            np.subtract(q0, q, out=e)
            np.multiply(e, PD_KP, out=e)
            np.add(tau, e, out=tau)
            np.multiply(v, PD_KD, out=e)
            np.subtract(tau, e, out=tau)
            K[0, :n] = v
            K[0, n:] = aba(model, data, q, v, tau)
            for i, c in enumerate(stage):
                np.multiply(K[i], c, out=xs)
                np.add(xs, x, out=xs)
                K[i + 1, :n] = xs[n:]
                K[i + 1, n:] = aba(model, data, xs[:n], xs[n:], tau)
            np.dot(weights, K, out=dx)
            np.add(x, dx, out=x)
        return time.perf_counter() - t

    return once


def spatial_row(robot: str, rounds: int, duration: float, codegen: Callable[[str], tuple[float, float]] | None,
                model: Model | None = None) -> dict:
    """One `spatial` row of bench.json; `codegen(robot)` gives (clean s, no-op s) when timed."""
    clean_s, noop_s = codegen(robot) if codegen is not None else (None, None)
    sc = _scenario(load_robot(robot), duration)  # the chain with its URDF path (for MuJoCo, Pinocchio)
    model = model or model_for(sc)
    q0 = resolve_q0(model, sc)
    impls = {"run": _project(model, sc, q0), "mujoco": _mujoco(sc, q0), "pinocchio": _pinocchio(sc, q0)}
    times: dict[str, list[float]] = {k: [] for k, f in impls.items() if f is not None}
    for r in range(rounds + 1):  # round 0 is the warm-up
        for name in times:
            elapsed = cast("Callable[[], float]", impls[name])()  # `times` holds only the available ones
            if r:
                times[name].append(elapsed * 1e3)
    med = {k: statistics.median(v) for k, v in times.items()}
    row: dict[str, Any] = {
        "robot": sc.robot.name,
        "codegen_clean_s": clean_s,
        "codegen_noop_s": noop_s,
        "run_ms": med["run"],
        "control_us": control_call_us(model, sc, q0),
        **flow_cost_row(model, sc, q0),
        **sensing_cost_row(model, sc, q0),
        **speed_limit_cost_row(model, sc, q0),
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
    head = (f"{'robot':<8} {'codegen s':>9} {'no-op s':>8} {'run ms':>8} {'control µs':>10} "
            f"{'mujoco ms':>10} {'pin ms':>8} {'×mujoco':>8} {'×pin':>6} {'period paper/stable µs':>23} {'ratio':>6}")
    lines = ["spatial (default scenario, α = 45°, velocity+force):", head]

    def f(x, spec):
        return "—" if x is None else format(x, spec)

    for r in rows:
        lines.append(f"{r['robot']:<8} {f(r['codegen_clean_s'], '9.2f')} {f(r['codegen_noop_s'], '8.2f')} {r['run_ms']:>8.2f} "
                     f"{r['control_us']:>10.2f} {f(r['mujoco_ms'], '10.1f')} {f(r['pinocchio_ms'], '8.1f')} "
                     f"{f(r['speedup_mujoco'], '8.1f')} {f(r['speedup_pinocchio'], '6.1f')} "
                     f"{r['period_paper_us']:>11.2f} / {r['period_stable_us']:<9.2f} {r['stable_ratio']:>6.2f}")
    for r in rows:
        for k, t in r["targets"].items():
            lines.append(f"{'PASS' if t['met'] else 'FAIL'}  {r['robot']} {k:<18} {t['value']:>10.3f}   target {t['target']}")
    return "\n".join(lines)

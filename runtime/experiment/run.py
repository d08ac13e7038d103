"""One scenario end to end: checks, initial configuration, simulation, measurements."""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field
from typing import cast

import numpy as np

from nullimpact.build.key import BuildOptions
from nullimpact.build.layouts import memory_layout
from nullimpact.description import workspace
from nullimpact.description.planar import RobotSpec
from nullimpact.description.scenario import Scenario, default_scenario
from nullimpact.description.urdf_chain import SpatialChain
from nullimpact.errors import ConfigError
from nullimpact.experiment.diagnosis import explain_divergence, initial_null_flow_note, unstable_gains
from nullimpact.experiment.episodes import Episode, find_episodes, row_norm
from nullimpact.experiment.initial import (
    check_reachable,
    optimal_q0,
    optimal_q0_spatial,
    paper_q0,
    path_leaves_workspace,
    workspace_bounds,
)
from nullimpact.experiment.parameters import initial_memory, scenario_theta, wall_params
from nullimpact.loader import load_model
from nullimpact.model import Model
from nullimpact.plants import Plant, plant_for
from nullimpact.verdict import RawRun
from nullimpact.vocab import NullFlow, Status

RK4_STABILITY_LIMIT = 2.785  # |hω| bound of classical RK4 on the imaginary axis
MIN_SUBSTEPS_PER_CONTACT = 10


class NullimpactWarning(UserWarning):
    """A scenario that runs but probably does not do what the user meant."""


@dataclass
class RunResult:
    scenario: Scenario
    q0: np.ndarray
    raw: RawRun
    model: Model  # the generated model the run used (its layouts read the logs)
    episodes: list[Episode]
    warnings: list[str] = field(default_factory=list)
    setup_s: float = 0.0
    diagnosis: str | None = None  # why a diverged run diverged, when known (nullimpact.experiment.diagnosis)

    @property
    def first_impact_time(self) -> float | None:
        m = len(self.scenario.trajectory.start)  # task dimension: the flag follows u (m entries)
        hit = np.flatnonzero(self.raw.z[:, memory_layout(m).offsets()["impacted"][0]] > 0.5)
        return float(self.raw.t_ctrl[hit[0]]) if hit.size else None


@dataclass(frozen=True)
class Approach:
    """The approach up to the first contact: when it began and how fast the tool got there."""

    time_to_contact: float  # s: the first substep with a contact force
    mean_speed: float  # m/s: the tool's straight-line distance from its start over that time


def approach(result: RunResult) -> Approach | None:
    """The run's approach, None if the tool never touched."""
    touching = np.flatnonzero(force_norm(result) > 0)
    if not touching.size or touching[0] == 0:
        return None
    i = touching[0]
    a, b = result.model.substep_layout.offsets()["p"]
    t = float(result.raw.t_sub[i])
    return Approach(t, float(np.linalg.norm(result.raw.sub[i, a:b] - result.raw.sub[0, a:b])) / t)


def force_norm(result: RunResult) -> np.ndarray:
    """|F| at every substep of a run."""
    a, b = result.model.substep_layout.offsets()["force"]
    f = result.raw.sub[:, a:b]
    return row_norm(f)


def _limit_ratios(log: np.ndarray, columns: tuple[int, int], limits: list[float]) -> np.ndarray:
    """max_t |x_i(t)| / limit_i per joint over the logged rows (0 for a joint without a limit)."""
    values = log[:, slice(*columns)]
    return np.abs(values).max(axis=0) / np.array(limits) if values.size else np.zeros(len(limits))


def torque_ratios(result: RunResult) -> np.ndarray:
    """max_t |τ_i(t)| / τ_max,i per joint (τ as the law demanded it, before any clipping)."""
    model = result.model
    return _limit_ratios(result.raw.ctrl, model.control_layout.offsets()["tau"],
                         [j.effort for j in cast(SpatialChain, result.scenario.robot).joints])  # spatial only


def speed_ratios(result: RunResult) -> np.ndarray:
    """max_t |q̇_i(t)| / q̇_max,i per joint, over the logged substeps: a real arm's drives would
    refuse (or fault on) a ratio over 1; the simulation does not limit joint speeds."""
    model = result.model
    return _limit_ratios(result.raw.sub, model.substep_layout.offsets()["qd"],
                         [j.velocity for j in cast(SpatialChain, result.scenario.robot).joints])  # spatial only


def model_for(sc: Scenario) -> Model:
    """The generated model for a scenario's robot and substep count (`load_model`'s cache)."""
    return load_model(sc.robot, options=build_options(sc))


def build_options(sc: Scenario) -> BuildOptions:
    """What a scenario asks of its library: the substeps, and the `stable-exact` flow if it runs it."""
    return BuildOptions(substeps=sc.timing.substeps, stable_exact=sc.gains.null_flow == NullFlow.STABLE_EXACT)


def resolve_q0(model: Model, sc: Scenario) -> np.ndarray:
    """The initial joint angles the scenario asks for; p(q0) must be the start point."""
    start = np.asarray(sc.trajectory.start, float)
    if sc.spatial:
        if sc.q0 == "optimal":
            seed = sc.q0_seed if sc.q0_seed is not None else default_scenario(sc.robot).q0_seed
            return optimal_q0_spatial(sc.robot, start, sc.initial_index_direction(), np.asarray(seed))
    else:
        check_reachable(cast(RobotSpec, sc.robot), start)
    if sc.q0 == "paper":
        q0 = paper_q0(sc.robot)
    elif sc.q0 == "optimal":
        # "none" starts where "velocity" starts, so the comparison is fair
        u = sc.initial_index_direction()
        q0 = optimal_q0(cast(RobotSpec, sc.robot), start, u)  # planar: the spatial optimum returned above
    else:
        q0 = np.asarray(sc.q0, float)
        err = float(np.linalg.norm(model.fk(q0) - start))
        if err > 1e-6:
            raise ConfigError(
                f"q0 = {q0.tolist()} puts the tip at {np.round(model.fk(q0), 6).tolist()}, "
                f"{err:.3e} m from trajectory.start = {start.tolist()}"
            )
    return q0


def workspace_note(model: Model, sc: Scenario, q0: np.ndarray) -> str | None:
    """A preflight warning when the desired path leaves the arm's reach: for a planar arm the
    whole path held on the wall past it; for a spatial arm the path from q0 to the wall, walked
    within the joint limits (and, for the paper flow, away from the split's singularity)."""
    if sc.spatial:
        return _spatial_path_note(model, sc, q0)
    tr = sc.trajectory
    robot = cast(RobotSpec, sc.robot)  # planar
    left = path_leaves_workspace(robot, np.asarray(tr.start), sc.direction, tr.speed, tr.ramp_time,
                                 sc.timing.duration, np.asarray(sc.wall.point), np.asarray(sc.wall.normal))
    if left is None:
        return None
    inner, outer = workspace_bounds(robot)
    return (f"the desired path (held on the wall past it) leaves the workspace of {sc.robot.name!r} "
            f"(reach {inner:.3f} to {outer:.3f} m) at t = {left[0]:.3f} s ({left[1]:.3f} m from the base): "
            f"the arm will be pulled into a stretched or folded singular configuration; expect a "
            f"`singular` stop or a divergence near it; shorten timing.duration or move the start or the wall")


SPATIAL_PATH_STEP = 0.02
"""m between the checked points of a spatial path (the walk's cost is per point)."""


def _spatial_path_note(model: Model, sc: Scenario, q0: np.ndarray) -> str | None:
    chain = cast(SpatialChain, sc.robot)
    start, n_w = np.asarray(sc.trajectory.start, float), np.asarray(sc.wall.normal, float)
    approach = -float(sc.direction @ n_w)
    if approach <= 0:
        return None  # the path never meets the wall: the reach note below says so
    gap = float((start - np.asarray(sc.wall.point)) @ n_w) / approach
    path = workspace.straight(start, sc.direction, gap + workspace.PAST_THE_WALL, SPATIAL_PATH_STEP)
    limit = sc.limits.max_condition if sc.uses_partition else float("inf")
    check = workspace.walk_path(chain, q0, path, margin_share=0.0, condition_limit=limit,
                                kinematics=lambda q: (model.jacobian(q), model.fk(q)))  # the compiled C
    if check.reachable:
        return None
    return (f"the desired path from trajectory.start to the wall may not be followed by {chain.name!r}: "
            f"{check.reason}; expect a `joint_limit` or `singular` stop; move trajectory.start, the wall "
            f"or q0_seed (docs/spatial-arms.md)")


def preflight(model: Model, sc: Scenario, q0: np.ndarray) -> list[str]:
    """Reject impossible set-ups, and return warnings for doubtful ones."""
    notes = []
    n_w = np.asarray(sc.wall.normal)
    start = np.asarray(sc.trajectory.start)
    gap0 = float((start - np.asarray(sc.wall.point)) @ n_w)
    if gap0 <= 0:
        raise ConfigError(
            f"trajectory.start = {start.tolist()} is already in the wall (signed distance {gap0:.4g} m "
            f"along wall.normal); the free side is where (p - wall.point)·normal > 0"
        )
    # step size against the contact frequency, with the stiffest direction at q0
    linv = model.inverse_task_inertia(q0)
    m_eff_min = 1.0 / float(np.linalg.eigvalsh(linv).max())
    omega = math.sqrt(sc.wall.stiffness / m_eff_min)
    h = sc.timing.dt / sc.timing.substeps
    if h * omega > RK4_STABILITY_LIMIT:
        raise ConfigError(
            f"timing: substep h = {h:.3g} s with wall.stiffness = {sc.wall.stiffness:g} N/m gives "
            f"h·ω = {h * omega:.2f} > {RK4_STABILITY_LIMIT} (RK4 unstable; ω = √(K_s/m_eff) = "
            f"{omega:.1f} rad/s, m_eff = {m_eff_min:.3f} kg); raise timing.substeps or lower dt"
        )
    per_contact = math.pi / (omega * h)
    if per_contact < MIN_SUBSTEPS_PER_CONTACT:
        notes.append(
            f"only {per_contact:.1f} substeps fall in one contact half-period (π/ω = "
            f"{math.pi / omega * 1e3:.2f} ms); peaks and impulses will be coarse: raise timing.substeps"
        )
    for note in (workspace_note(model, sc, q0), unstable_gains(sc), initial_null_flow_note(model, sc, q0)):
        if note:
            notes.append(note)
    # does the commanded path reach the wall at all?
    v = sc.direction
    approach = -float(v @ n_w)
    tr = sc.trajectory
    travel = 0.5 * tr.speed * tr.ramp_time + tr.speed * max(sc.timing.duration - tr.ramp_time, 0.0)
    if gap0 / approach > travel:  # approach > 0: |α| < 90° points v into the wall
        notes.append(
            f"the desired path never reaches the wall within {sc.timing.duration:g} s "
            f"(gap {gap0:.3f} m, path travels {travel:.3f} m); expect no impact"
        )
    return notes


def run_scenario(sc: Scenario, simulator: Plant | None = None, q0: np.ndarray | None = None) -> RunResult:
    """Simulate one scenario on its plant (`sc.plant`, unless a plant is given) and measure its contact episodes."""
    t0 = time.perf_counter()
    model = simulator.model if simulator is not None else model_for(sc)
    if q0 is None:
        q0 = resolve_q0(model, sc)
    notes = preflight(model, sc, q0)
    for note in notes:
        warnings.warn(note, NullimpactWarning, stacklevel=2)
    sim = simulator or plant_for(model, sc)
    theta = scenario_theta(model, sc)
    x0 = np.concatenate([q0, np.zeros(model.n)])
    z0 = initial_memory(model, sc)
    setup = time.perf_counter() - t0
    raw = sim.run(theta, x0, z0, sc.timing.n_periods, sc)
    diagnosis = None
    if raw.status == Status.DIVERGED:
        raw, diagnosis = explain_divergence(model, raw, sc)
    wall = wall_params(sc)  # a body wall's k and m_H, not the unused wall.stiffness
    episodes = find_episodes(model, raw.t_sub, raw.sub, np.asarray(sc.wall.normal), wall["wall_stiffness"], sc.direction,
                             sc.impact_threshold, wall["partner_inv_mass"])
    return RunResult(sc, q0, raw, model, episodes, notes, setup, diagnosis)

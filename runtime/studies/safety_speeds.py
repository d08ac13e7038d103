"""ISO/TS 15066 permissible speeds per body region and strategy (`nullimpact safety`, docs/safety.md).

Each strategy runs the scenario once, on its own wall and path; the configuration at the start
of contact (the first logged substep with a non-zero contact force) is the posture that hits,
and its reflected masses, along the path direction and the worst over the cone of possible
normals, give the two-body model's permissible speeds beside the standard's posture-free one.
The quasi-static check reruns the strategy against each region clamped: a rigid spring wall of
the region's stiffness on the same geometry, whose sustained push is held against the region's
quasi-static limit.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, replace

import numpy as np

from nullimpact.description.body_model import BodyModel, BodyRegion, load_body_model
from nullimpact.description.scenario import Scenario
from nullimpact.errors import ConfigError
from nullimpact.experiment.reflected_mass import (
    ConeWorst,
    crude_mass,
    reflected_mass,
    worst_cone_mass,
)
from nullimpact.experiment.run import RunResult, force_norm, run_scenario
from nullimpact.reports.safety_stats import quasi_static_ok
from nullimpact.vocab import Status, Strategy, WallModel

STRATEGY_ORDER: tuple[str, ...] = (Strategy.NONE, Strategy.VELOCITY, Strategy.VELOCITY_FORCE, Strategy.NORMAL)
"""The strategies compared, the baseline first (the gains are over it)."""


@dataclass(frozen=True)
class ContactStart:
    """Where a run's contact begins: the first logged substep with a non-zero contact force."""

    q: np.ndarray  # the configuration there (the last logged one if the run never touched)
    time_s: float | None  # None: the run never touched the wall
    row: int  # the substep's row in the log


def contact_start(result: RunResult) -> ContactStart:
    """The configuration at the start of contact, or the last one of a run that never touched."""
    n = result.model.n
    touching = np.flatnonzero(force_norm(result) > 0)
    if touching.size:
        row = int(touching[0])
        return ContactStart(result.raw.sub[row, :n].copy(), float(result.raw.t_sub[row]), row)
    if result.raw.sub.shape[0]:
        row = result.raw.sub.shape[0] - 1
        return ContactStart(result.raw.sub[row, :n].copy(), None, row)
    return ContactStart(np.asarray(result.q0, float).copy(), None, -1)


@dataclass(frozen=True)
class StrategyMasses:
    """One strategy's run and the reflected masses of its contact posture."""

    strategy: str
    status: str
    contact_time_s: float | None
    q0: np.ndarray
    q_contact: np.ndarray
    m_start: float  # kg, along v at q0
    m_along: float  # kg, along v at contact start
    cone: ConeWorst  # the worst normal within the cone at contact start


@dataclass(frozen=True)
class SafetyRecord:
    """One body region against one strategy (a row of `--json`; docs/safety.md)."""

    region: str
    strategy: str
    transient_permitted: bool
    cone_deg: float
    m_crude_kg: float
    m_reflected_start_kg: float
    m_reflected_kg: float
    m_reflected_cone_kg: float
    cone_worst_angle_deg: float
    v_max_true: float | None  # m/s; None where transient contact is not permitted
    v_max_cone: float | None
    v_max_crude: float | None
    gain_true: float | None  # this strategy's v_max over `none`'s, from the same mass
    gain_cone: float | None
    f_transient_limit: float | None  # N
    f_quasi_static_limit: float  # N
    clamped_stiffness_n_per_m: float
    final_force_n: float  # the clamped rerun's sustained push at its end
    quasi_static_ok: bool  # the clamped rerun ended ok with its push within the quasi-static limit
    contact: bool  # the strategy's run touched its wall
    contact_time_s: float | None
    q_contact: tuple[float, ...]  # the configuration at contact start (rad)
    status: str  # the strategy's run on the scenario's wall
    status_clamped: str  # its rerun against the clamped region
    note: str

    def to_dict(self) -> dict[str, object]:
        """The JSON record: every number finite, or null."""
        d = {k: None if isinstance(x, float) and not math.isfinite(x) else x for k, x in asdict(self).items()}
        d["q_contact"] = list(self.q_contact)
        return d


@dataclass(frozen=True)
class SafetyStudy:
    robot: str
    body_model: str
    cone_deg: float
    records: tuple[SafetyRecord, ...]
    masses: tuple[StrategyMasses, ...]
    warnings: tuple[str, ...]


def clamped_scenario(sc: Scenario, region: BodyRegion) -> Scenario:
    """The scenario against `region` clamped: a penalty wall on the same geometry (point, normal,
    friction) whose spring is the region's k (N/mm × 1e3 = N/m), undamped, that does not recoil."""
    wall = replace(sc.wall, model=WallModel.PENALTY, stiffness=region.stiffness * 1e3, damping=0.0,
                   region="", body_model="")
    return replace(sc, wall=wall)


def _run(sc: Scenario, q0: np.ndarray | None, notes: list[str]) -> RunResult:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = run_scenario(sc, q0=q0)
    for w in caught:
        text = f"{sc.strategy}: {w.message}"
        if text not in notes:
            notes.append(text)
    return result


def strategy_masses(result: RunResult, cone_deg: float) -> StrategyMasses:
    """The reflected masses of a run's start and of its contact posture."""
    sc, model = result.scenario, result.model
    start = contact_start(result)
    v = sc.direction
    linv = model.inverse_task_inertia(start.q)
    return StrategyMasses(sc.strategy, result.raw.status, start.time_s, np.asarray(result.q0, float), start.q,
                          reflected_mass(model.inverse_task_inertia(np.asarray(result.q0, float)), v),
                          reflected_mass(linv, v), worst_cone_mass(linv, v, cone_deg))


def _ratio(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None else a / b


@dataclass(frozen=True)
class ClampedPush:
    """What the quasi-static check keeps of a clamped rerun."""

    status: str
    final_force: float  # N, |F| at the last logged substep (0 if nothing was logged)

    @classmethod
    def of(cls, result: RunResult) -> ClampedPush:
        push = force_norm(result)
        return cls(result.raw.status, float(push[-1]) if push.size else 0.0)


def _note(masses: StrategyMasses, clamped: ClampedPush, region: BodyRegion) -> str:
    parts = []
    if masses.contact_time_s is None:
        parts.append("the run never touched its wall: the masses are at its last configuration")
    if not region.transient:
        parts.append("transient contact is not permitted here (ISO/TS 15066 Annex A)")
    if clamped.status != Status.OK:
        parts.append(f"the clamped rerun stopped ({clamped.status}): its last force is not a sustained push")
    elif clamped.final_force == 0.0:
        parts.append("the clamped rerun ends off the wall")
    return "; ".join(parts)


def region_names(model: BodyModel, names: Iterable[str] | None, where: str = "--region") -> tuple[BodyRegion, ...]:
    """The regions named (matched as `BodyModel.region` does), or all of them; each once."""
    if not names:
        return model.regions
    out: list[BodyRegion] = []
    for name in names:
        region = model.region(name, where)
        if region not in out:
            out.append(region)
    return tuple(out)


def body_model_of(sc: Scenario, source: str = "scenario") -> BodyModel:
    """The scenario's `[safety] body_model`, else the shipped one; a bad file in one line."""
    try:
        return load_body_model(sc.safety.body_model or None)
    except ConfigError as exc:
        raise ConfigError(f"{source}: safety.body_model: {exc}") from None


def safety_speeds(sc: Scenario, body_model: BodyModel, regions: Sequence[BodyRegion] | None = None,
                  cone_deg: float | None = None) -> SafetyStudy:
    """Per region of `body_model` (default: all) and strategy: the permissible speeds from the three
    masses and the quasi-static check; `cone_deg` (default `safety.cone_deg`) bounds the normals."""
    regions = body_model.regions if regions is None else tuple(regions)
    theta = sc.safety.cone_deg if cone_deg is None else cone_deg
    if not 0.0 < theta < 90.0:
        raise ConfigError(f"cone_deg = {theta!r}: expected an angle in (0, 90) degrees")
    m_crude = crude_mass(sc.robot)
    notes: list[str] = []
    masses: list[StrategyMasses] = []
    pushes: dict[tuple[str, float], ClampedPush] = {}
    for strategy in STRATEGY_ORDER:
        run = _run(replace(sc, strategy=strategy), None, notes)
        masses.append(strategy_masses(run, theta))
        for region in regions:
            key = (strategy, region.stiffness)
            if key not in pushes:  # regions of one stiffness share their clamped rerun
                pushes[key] = ClampedPush.of(_run(clamped_scenario(run.scenario, region), run.q0, notes))
    by_strategy = {m.strategy: m for m in masses}
    records = []
    for region in regions:
        base = by_strategy[Strategy.NONE]
        base_true, base_cone = region.permissible_speed(base.m_along), region.permissible_speed(base.cone.mass)
        for m in masses:
            clamped = pushes[(m.strategy, region.stiffness)]
            final = clamped.final_force
            v_true, v_cone = region.permissible_speed(m.m_along), region.permissible_speed(m.cone.mass)
            records.append(SafetyRecord(
                region=region.name, strategy=m.strategy, transient_permitted=region.transient, cone_deg=theta,
                m_crude_kg=m_crude, m_reflected_start_kg=m.m_start, m_reflected_kg=m.m_along,
                m_reflected_cone_kg=m.cone.mass, cone_worst_angle_deg=m.cone.angle_deg,
                v_max_true=v_true, v_max_cone=v_cone, v_max_crude=region.permissible_speed(m_crude),
                gain_true=_ratio(v_true, base_true), gain_cone=_ratio(v_cone, base_cone),
                f_transient_limit=region.transient_force, f_quasi_static_limit=region.force,
                clamped_stiffness_n_per_m=region.stiffness * 1e3, final_force_n=final,
                quasi_static_ok=quasi_static_ok(clamped.status, final, region),
                contact=m.contact_time_s is not None, contact_time_s=m.contact_time_s,
                q_contact=tuple(float(x) for x in m.q_contact),
                status=m.status, status_clamped=clamped.status, note=_note(m, clamped, region)))
    return SafetyStudy(sc.robot.name, body_model.name, theta, tuple(records), tuple(masses), tuple(notes))

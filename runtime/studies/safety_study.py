"""The safety study: ISO/TS 15066 body regions as the unknown walls (`nullimpact study safety`).

The unknown-wall study's random walls and paths (its parameters, sampler and seed), the same for
every strategy and every case, so runs pair wall by wall. Each body region where transient
contact is permitted gives three sweep cases (`nullimpact.sweeps.spec.Case`):

- **transient** (`wall.model = "body"`): the wall is the region (its spring in series with the
  free mass that recoils) at the scenario's nominal speed, the speed limit off: does the first
  transient peak stay under the region's transient limit?
- **clamped**: the region clamped at the same nominal speed, the quasi-static case of
  `nullimpact safety` (`safety_speeds.clamped_scenario`: a penalty wall of the region's k on the
  same geometry), whose sustained push (`final_force`) is held against the quasi-static limit.
  Regions of one stiffness are one case (the same scenario).
- **limited** (`safety.mode = "limit"`, the wall's region): the same body wall approached at a
  cruise speed high enough that the region's permissible speed binds; the controller paces the
  path under it. Does the peak stay under the limit, how much of it is used, and how much sooner
  does each strategy get there than `none`?

docs/safety.md, "The safety study", says why these choices.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

from nullimpact.budget import SWEEP_RUN_BYTES, check_memory
from nullimpact.description.body_model import BodyModel, BodyRegion
from nullimpact.description.scenario import Scenario
from nullimpact.errors import ConfigError
from nullimpact.studies.safety_speeds import STRATEGY_ORDER, clamped_scenario, region_names
from nullimpact.studies.unknown_wall import unknown_wall_spec
from nullimpact.sweeps.spec import Case, SweepSpec, apply_parameters
from nullimpact.vocab import Drives, SafetyMode, WallModel

TRANSIENT, CLAMPED, LIMITED = "transient", "clamped", "limited"
KINDS = (TRANSIENT, CLAMPED, LIMITED)

PLANAR_SAMPLES = 30
SPATIAL_SAMPLES = 20
"""Walls by default: 30 x 28 cases x 4 strategies = 3,360 planar runs, 20 x 28 x 4 = 2,240 on the
Panda; a few minutes each on 2 cores (docs/results/2026-12-21-safety-study.md)."""

PLANAR_CRUISE = 1.5
SPATIAL_CRUISE = 1.5
"""m/s: the limited case's cruise speed (docs/safety.md, "The safety study": chosen so that the
limit binds for every strategy in every region; the Panda's is below the 1.7 m/s Cartesian
translational limit the Franka FCI documents)."""

PLANAR_LIMITED_DURATION = 1.2
SPATIAL_LIMITED_DURATION = 1.0
"""s: the limited runs' duration: every run reaches its wall inside it, and the path (which runs
on into the region as it recoils) does not leave the workspace first."""


@dataclass(frozen=True)
class SafetyDesign:
    """The study: the sweep to run and which case is which region's transient, clamped and limited one."""

    spec: SweepSpec
    body_model: BodyModel
    regions: tuple[BodyRegion, ...]
    nominal_speed: float  # m/s, the transient and clamped cases
    cruise_speed: float  # m/s, the limited case
    limited_duration: float  # s
    drives: str | None  # spatial: the drives every case runs with
    cases: Mapping[tuple[str, str], str]  # (kind, region name) -> case label

    def case(self, kind: str, region: BodyRegion | str) -> str:
        return self.cases[kind, region if isinstance(region, str) else region.name]


def transient_regions(model: BodyModel, names: Sequence[str] | None, where: str = "--region") -> tuple[BodyRegion, ...]:
    """The regions named (default: every region where transient contact is permitted); a named
    region where it is not is refused in one line."""
    if not names:
        return tuple(r for r in model.regions if r.transient)
    regions = region_names(model, names, where)
    for r in regions:
        if not r.transient:
            raise ConfigError(f"{where}: {r.name!r}: transient contact is not permitted there (ISO/TS 15066 Annex A); "
                              f"the study needs regions with a transient limit")
    return regions


def clamped_values(base: Scenario, region: BodyRegion) -> dict[str, Any]:
    """The case values that turn `base` into the region clamped (`safety_speeds.clamped_scenario`)."""
    wall, clamped = asdict(base.wall), asdict(clamped_scenario(base, region).wall)
    return {f"wall.{k}": x for k, x in clamped.items() if wall[k] != x}


def body_values(region: BodyRegion, model: BodyModel, shipped: bool) -> dict[str, Any]:
    values: dict[str, Any] = {"wall.model": WallModel.BODY.value, "wall.region": region.name}
    if not shipped:
        values["wall.body_model"] = model.source
    return values


class _CaseSet:
    """Cases by scenario: two sets of values that give the same scenario are one case."""

    def __init__(self, base: Scenario) -> None:
        self.base = base.to_dict()
        self.by_digest: dict[str, Case] = {}

    def add(self, label: str, values: Mapping[str, Any]) -> str:
        digest = apply_parameters(self.base, values, source=f"study safety case {label}").digest()
        return self.by_digest.setdefault(digest, Case(label, tuple(values.items()))).label

    def all(self) -> tuple[Case, ...]:
        return tuple(self.by_digest.values())


def safety_design(samples: int, seed: int | None, base: Scenario | None, model: BodyModel,
                  regions: Sequence[BodyRegion], *, cruise: float | None = None, duration: float | None = None,
                  drives: str | None = None, shipped: bool = True) -> SafetyDesign:
    """The study on `base` (default: the planar paper arm), `samples` unknown walls."""
    walls = unknown_wall_spec(samples, seed, base)
    sc = walls.base
    spatial = sc.spatial
    if spatial:
        drives = drives or Drives.IDEAL.value
        if sc.limits.drives != drives:
            sc = apply_parameters(sc.to_dict(), {"limits.drives": drives}, source="study safety")
    else:
        drives = None
    cruise = cruise if cruise is not None else (SPATIAL_CRUISE if spatial else PLANAR_CRUISE)
    duration = duration if duration is not None else (SPATIAL_LIMITED_DURATION if spatial else PLANAR_LIMITED_DURATION)
    cases = _CaseSet(sc)
    labels: dict[tuple[str, str], str] = {}
    for region in regions:
        body = body_values(region, model, shipped)
        labels[TRANSIENT, region.name] = cases.add(f"{TRANSIENT} {region.name}", body)
        labels[CLAMPED, region.name] = cases.add(f"{CLAMPED} k={region.stiffness:g}", clamped_values(sc, region))
        labels[LIMITED, region.name] = cases.add(f"{LIMITED} {region.name}", {
            **body, "safety.mode": SafetyMode.LIMIT.value, "trajectory.speed": cruise, "timing.duration": duration})
    runs = samples * len(cases.all()) * len(STRATEGY_ORDER)
    check_memory(runs * SWEEP_RUN_BYTES, f"study safety: {samples:,} walls x {len(cases.all())} cases x "
                 f"{len(STRATEGY_ORDER)} strategies = {runs:,} runs need")
    spec = SweepSpec(sc, walls.dimensions, walls.sampling, samples, walls.seed, STRATEGY_ORDER, walls.chunk,
                     "safety", "study safety", cases=cases.all())
    return SafetyDesign(spec, model, tuple(regions), sc.trajectory.speed, cruise, duration, drives, labels)


def default_samples(base: Scenario | None) -> int:
    return SPATIAL_SAMPLES if base is not None and base.spatial else PLANAR_SAMPLES

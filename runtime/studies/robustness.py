"""The robustness study (issue 26): does the paper's method survive a real sensor, latency,
friction, a Hunt-Crossley wall and real drives?

The unknown-wall study's random walls (its parameters, sampler and seed) run at a set of sweep
cases (`nullimpact.sweeps.spec.Case`): a nominal point, one-factor-at-a-time lines through it and
one sensor × μ grid. Every case runs the same walls, so cases compare wall by wall as strategies do.

- **The nominal point is the ideal world**: the ideal sensor, no latency, a frictionless linear
  wall and ideal drives. On the planar arm it is the unknown-wall study itself, run for run, so
  each line shows what one departure from it costs. A spatial arm's default drives are as on the
  datasheet; the nominal point runs them ideal (the unknown-wall study with `limits.drives =
  "ideal"`) and the drives line adds the datasheet: with them most of the Panda's runs fault
  (`velocity_limit`) on the task motion alone, `none` as well, which would leave the other lines
  without pairs to compare (docs/results/2026-12-21-robustness.md).
- **The lines** (each value a case; a value equal to the nominal point is the nominal case):
  the sensor preset; the noise σ with each non-ideal preset's other values; the sensing delay
  (`sensor.delay`) and the control delay (`timing.control_delay`) as separate lines, in control
  periods (= ms at the default dt = 1 ms); the friction μ; the wall law; the drives (spatial).
- **The grid** is the sensor preset × μ: friction tilts the force that eq. 18 steers by, and
  each preset's noise, bias, filter and delay act on the same direction, so the grid says up to
  which μ the switch helps with each sensor (a line only shows it for the ideal one).

The Hunt-Crossley wall is as stiff as the linear wall at the nominal penetration: the same force
at δ₀ (k δ₀ⁿ = K δ₀, so k = K δ₀^(1−n)), with δ₀ = 1 mm, the linear wall's penetration at its
typical first peak of 200 N; its damping λ = 1.5 α k with α = 0.2 s/m (Marhefka and Orin: a
restitution of about 1 − α v, 0.94 at a normal speed of 0.3 m/s).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from nullimpact.budget import SWEEP_RUN_BYTES, check_memory
from nullimpact.description.scenario import Scenario
from nullimpact.studies.unknown_wall import unknown_wall_spec
from nullimpact.sweeps.spec import Case, SweepSpec, apply_parameters
from nullimpact.vocab import Drives, SensorPreset, Strategy, WallModel

STRATEGIES = (Strategy.NONE, Strategy.VELOCITY, Strategy.VELOCITY_FORCE)
"""What the report compares: velocity+force against none (the method) and against velocity (the switch)."""

PLANAR_SAMPLES = 100
SPATIAL_SAMPLES = 30
"""Walls per case by default: 16,800 planar runs, 5,220 on the Panda, about 2 minutes each on 2 cores
(docs/results/2026-12-21-robustness.md)."""

NOMINAL = "nominal"
SIGMAS = (0.0, 0.5, 1.0, 2.0, 5.0)  # N per axis
DELAYS = (0, 1, 2, 5)  # control periods (ms at dt = 1 ms)
FRICTIONS = (0.0, 0.2, 0.5, 1.0)  # μ
NOISY_PRESETS = (SensorPreset.WRIST_FT, SensorPreset.JOINT_TORQUE_ESTIMATE)

HC_EXPONENT = 1.5
NOMINAL_PENETRATION = 1e-3  # m: the 2e5 N/m linear wall at its typical first peak, 200 N
HC_ALPHA = 0.2  # s/m: λ = 1.5 α k


def hunt_crossley_values(stiffness: float) -> dict[str, Any]:
    """The Hunt-Crossley wall as stiff as a linear wall of `stiffness` at NOMINAL_PENETRATION."""
    k = stiffness * NOMINAL_PENETRATION ** (1.0 - HC_EXPONENT)
    return {"wall.model": WallModel.HUNT_CROSSLEY.value, "wall.stiffness": k, "wall.hc_exponent": HC_EXPONENT,
            "wall.hc_damping": 1.5 * HC_ALPHA * k}


@dataclass(frozen=True)
class Axis:
    """One line through the nominal point: a value per case."""

    name: str  # file-name friendly: "friction"
    title: str  # "wall friction μ"
    values: tuple[Any, ...]  # as plotted (numbers, or names on a categorical axis)
    cases: tuple[str, ...]  # the case of each value
    say: str = "`{}`"  # how a sentence names values: "μ = {}", "{} ms of control delay"

    @property
    def numeric(self) -> bool:
        return all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in self.values)

    def named(self, values: Sequence[Any]) -> str:
        """Values as a sentence names them: "μ = 0.5 and 1", "`ideal`, `wrist-ft` and `joint-torque-estimate`"."""
        shown = [f"{x:g}" if isinstance(x, float) else str(x) for x in values]
        each = "`" in self.say  # names: each in its own quotes; numbers: one unit for all
        if each:
            shown = [self.say.format(x) for x in shown]
        listed = shown[0] if len(shown) == 1 else ", ".join(shown[:-1]) + " and " + shown[-1]
        return listed if each else self.say.format(listed)


@dataclass(frozen=True)
class Grid:
    """A 2-D grid of cases: cases[i][j] at rows[i], columns[j]."""

    name: str
    title: str
    row_title: str
    rows: tuple[Any, ...]  # numbers or names
    column_title: str
    columns: tuple[float, ...]
    cases: tuple[tuple[str, ...], ...]
    row_say: str = "`{}`"  # how a sentence names a row: "σ = {} N", "`{}`"


@dataclass(frozen=True)
class Design:
    """The study: the sweep to run and how its cases lie on the axes and the grid."""

    spec: SweepSpec
    axes: tuple[Axis, ...]
    grid: Grid | None
    nominal: str = NOMINAL


class _Cases:
    """Cases by scenario: two sets of values that give the same scenario are one case."""

    def __init__(self, base: Scenario) -> None:
        self.base = base.to_dict()
        self.by_digest: dict[str, Case] = {}
        self.add(NOMINAL, {})

    def add(self, label: str, values: Mapping[str, Any]) -> str:
        """The label of the case these values give (a new case named `label` if it is new)."""
        digest = apply_parameters(self.base, values, source=f"robustness case {label}").digest()
        case = self.by_digest.setdefault(digest, Case(label, tuple(values.items())))
        return case.label

    def all(self) -> tuple[Case, ...]:
        return tuple(self.by_digest.values())


def _line(cases: _Cases, name: str, title: str, values: tuple[Any, ...], label: str, make: Any,
          say: str = "`{}`") -> Axis:
    return Axis(name, title, values, tuple(cases.add(label.format(x), make(x)) for x in values), say)


def robustness_design(samples: int, seed: int | None = None, base: Scenario | None = None) -> Design:
    """The study on `base` (default: the planar paper arm), `samples` unknown walls per case."""
    walls = unknown_wall_spec(samples, seed, base)
    sc = walls.base
    if sc.spatial:  # the ideal world: ideal drives (the datasheet is a line of its own)
        sc = apply_parameters(sc.to_dict(), {"limits.drives": Drives.IDEAL.value}, source="study robustness")
    cases = _Cases(sc)
    hc = hunt_crossley_values(sc.wall.stiffness)
    periods = "ms" if sc.timing.dt == 1e-3 else "control periods"
    axes = [
        _line(cases, "sensor", "sensor preset", tuple(x.value for x in SensorPreset), "sensor={}",
              lambda p: {"sensor.preset": p}),
        *(_line(cases, f"noise-{p.value}", f"noise σ (N), {p.value}'s other values", SIGMAS, f"{p.value} σ={{:g}}",
                lambda s, p=p: {"sensor.preset": p.value, "sensor.noise_std": s}, "σ = {} N") for p in NOISY_PRESETS),
        _line(cases, "sensing-delay", "sensing delay (control periods)", DELAYS, "sensing delay={}",
              lambda d: {"sensor.delay": d}, f"{{}} {periods} of sensing delay"),
        _line(cases, "control-delay", "control delay (control periods)", DELAYS, "control delay={}",
              lambda d: {"timing.control_delay": d}, f"{{}} {periods} of control delay"),
        _line(cases, "friction", "wall friction μ", FRICTIONS, "μ={:g}", lambda mu: {"wall.friction": mu}, "μ = {}"),
        _line(cases, "wall-law", "wall law", ("linear", "hunt-crossley"), "wall={}",
              lambda law: hc if law == "hunt-crossley" else {}),
    ]
    if sc.spatial:
        axes.append(_line(cases, "drives", "drives", tuple(x.value for x in Drives), "drives={}",
                          lambda d: {"limits.drives": d}))
    presets = tuple(x.value for x in SensorPreset)
    grid_cases = tuple(tuple(cases.add(f"{p} μ={mu:g}", {"sensor.preset": p, "wall.friction": mu}) for mu in FRICTIONS)
                       for p in presets)
    grid = Grid("sensor-friction", "sensor preset × friction μ", "sensor preset", presets, "friction μ", FRICTIONS,
                grid_cases)
    runs = samples * len(cases.all()) * len(STRATEGIES)
    check_memory(runs * SWEEP_RUN_BYTES, f"study robustness: {samples:,} walls x {len(cases.all())} cases x "
                 f"{len(STRATEGIES)} strategies = {runs:,} runs need")
    spec = SweepSpec(sc, walls.dimensions, walls.sampling, samples, walls.seed, tuple(s.value for s in STRATEGIES),
                     walls.chunk, "robustness", "study robustness", cases=cases.all())
    return Design(spec, tuple(axes), grid)


def default_samples(base: Scenario | None) -> int:
    """Walls per case when --samples is not given."""
    return SPATIAL_SAMPLES if base is not None and base.spatial else PLANAR_SAMPLES

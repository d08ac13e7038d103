"""Sweep files: a base scenario, parameters to vary, a sampling plan, strategies to pair.

```toml
base = "scenario.toml"            # optional; or a [base] table in the scenario layout
[sweep]
sampling = "uniform"              # grid | uniform | lhs | sobol
samples = 1000                    # uniform, lhs and sobol (sobol is balanced at powers of 2)
seed = 0
strategies = ["none", "normal", "velocity", "velocity+force"]   # each sample runs all (paired)
chunk = 25                        # samples per task sent to a worker
[sweep.parameters]
"trajectory.alpha_deg" = {min = -45.0, max = 45.0}
"wall.angle_deg" = {min = -80.0, max = -10.0}    # direction of the wall normal (derived)
"wall.distance" = {min = 0.10, max = 0.25}       # start point to wall, m (derived)
"gains.kappa" = [10.0, 30.0]                     # a list: grid values, or a random choice
"sensor.delay" = [0, 1, 2, 5]                    # integer keys take integers (a range draws integers)
"sensor.preset" = ["ideal", "wrist-ft"]          # a new preset brings its own values, as in a scenario file
[sweep.cases]                                    # optional: every sample also runs at each case (paired)
nominal = {}
"mu=0.5" = {"wall.friction" = 0.5}
```

Every sample is a full scenario, validated by the same checks as a scenario file.
"""

from __future__ import annotations

import itertools
import math
import re
import warnings
from collections.abc import Mapping
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, cast

import numpy as np

from nullimpact.budget import SWEEP_RUN_BYTES, check_memory
from nullimpact.description import validation as v
from nullimpact.description.scenario import (
    FIELDS,
    MAX_COORDINATE,
    SPATIAL_FIELDS,
    STRATEGIES,
    Scenario,
    load_scenario,
    preset_sensor,
    scenario_from_dict,
)
from nullimpact.errors import ConfigError
from nullimpact.paths import read_regular_text
from nullimpact.plants.embedded import check_run_size, planned_log_bytes

SAMPLINGS = ("grid", "uniform", "lhs", "sobol")
MAX_SAMPLES = 10**9  # samples, grid values or chunk size: the memory budget usually refuses far fewer
MAX_RANGE = 1e12  # |min|, |max| of a range: keeps max - min finite
DERIVED = ("wall.angle_deg", "wall.distance", "wall.tilt_deg", "wall.azimuth_deg")
"""Wall placement relative to the start point: normal (cos φ, sin φ), start − d·normal on it."""

CASE = "case"
"""The parameter that names a sweep case (`[sweep.cases]`): a label kept in the runs table as
`param:case`, never a scenario key."""

PLANAR_DERIVED = ("wall.angle_deg",)
SPATIAL_DERIVED = ("wall.tilt_deg", "wall.azimuth_deg")
"""Derived parameters that apply to one robot kind only (wall.distance applies to both)."""


def _check_derived_kind(base: dict, derived: Mapping[str, Any], source: str) -> None:
    """Refuse a derived parameter of the other robot kind, naming it as the user wrote it (not the
    wall.normal it would have produced, which the user never wrote)."""
    spatial = len(base["trajectory"]["start"]) == 3
    wrong = [p for p in (PLANAR_DERIVED if spatial else SPATIAL_DERIVED) if p in derived]
    if not wrong:
        return
    if spatial:
        raise ConfigError(f"{source}: sweep parameter {wrong[0]}: a planar parameter; a spatial arm's wall is set by "
                          "wall.tilt_deg and wall.azimuth_deg")
    raise ConfigError(f"{source}: sweep parameter {wrong[0]}: a spatial parameter; a planar arm's wall is set by "
                      "wall.angle_deg")


_PATH = re.compile(r"^(?P<section>[a-z_]+)\.(?P<key>[a-z_]+)(\[(?P<index>\d+)\])?$")
_ROBOT_PATH = re.compile(r"^robot\.links\[(?P<link>\d+)\]\.(?P<key>length|com|mass|inertia)$")


@dataclass(frozen=True)
class Dimension:
    """One swept parameter: a list of values, or a [min, max] range."""

    path: str
    values: tuple[Any, ...] | None = None
    low: float | None = None
    high: float | None = None


@dataclass(frozen=True)
class Case:
    """Fixed scenario values that every sample also runs with (`[sweep.cases]`): the same random
    walls at each case, so cases compare paired, wall by wall."""

    label: str
    values: tuple[tuple[str, Any], ...] = ()  # (key path, value), applied like a swept parameter


@dataclass(frozen=True)
class SweepSpec:
    base: Scenario
    dimensions: tuple[Dimension, ...]
    sampling: str = "uniform"
    samples: int = 100
    seed: int = 0
    strategies: tuple[str, ...] = STRATEGIES
    chunk: int = 25
    name: str = "sweep"
    source: str = ""  # the sweep file's path, or what built the spec
    source_text: str | None = None  # the sweep file as written (kept in the runs table's metadata)
    null_flows: tuple[str, ...] = ()  # each sample runs every flow listed (paired); () = the base's
    cases: tuple[Case, ...] = ()  # each drawn sample runs at every case; () = one case, the base itself

    def __post_init__(self) -> None:
        """Strategies and flows key the runs table with the sample: a repeated one would plan two runs
        under one key, found only after every run, so it is refused when the spec is made."""
        _check_distinct(self.strategies, self.source or self.name, "sweep.strategies")
        _check_distinct(self.null_flows, self.source or self.name, "null flows (--null-flow)")
        _check_distinct(tuple(c.label for c in self.cases), self.source or self.name, "sweep.cases")

    @property
    def flows(self) -> tuple[str, ...]:
        """The null-space flows every sample runs with."""
        return self.null_flows or (self.base.gains.null_flow,)


def _check_distinct(entries: tuple[str, ...], source: str, where: str) -> None:
    """Refuse a list whose entries repeat: each entry is one column of the runs table's key."""
    for i, entry in enumerate(entries):
        if entry in entries[:i]:
            raise ConfigError(f"{source}: {where}[{i}] = {entry!r} repeats {where}[{entries.index(entry)}]: "
                              "each entry runs once per sample, list it once")


def apply_parameters(base: dict, params: Mapping[str, Any], source: str = "sweep") -> Scenario:
    """A validated Scenario: `base` (Scenario.to_dict layout) with `params` applied.

    As in a scenario file and `with_values`: a swept `sensor.preset` brings that preset's values
    (the other `sensor.*` parameters of the sample override them), a swept `limits.drives` its
    torque clipping (unless `limits.clip_torques` is swept too); an integral float for an integer
    key (a {min, max, num} grid of `sensor.delay`) is that integer."""
    data = {k: (dict(x) if isinstance(x, dict) else x) for k, x in base.items()}
    if "links" in base["robot"]:  # planar: link parameters can be swept
        data["robot"] = {"name": base["robot"]["name"], "links": [dict(link) for link in base["robot"]["links"]]}
    if "sensor.preset" in params and isinstance(base.get("sensor"), dict):
        data["sensor"] = _preset_section(params["sensor.preset"], base["sensor"], source)
    if "limits.drives" in params and "limits.clip_torques" not in params and isinstance(base.get("limits"), dict):
        data["limits"] = {k: x for k, x in base["limits"].items() if k != "clip_torques"}
    derived = {}
    for path, value in params.items():
        if path in DERIVED:
            derived[path] = value
            continue
        if path == "strategy":
            data["strategy"] = value  # set by the sweep's pairing, never by a parameter
            continue
        if path == CASE:  # the case's label: its values are parameters of their own
            continue
        m = _ROBOT_PATH.match(path)
        if m:
            links = data["robot"]["links"]
            i = int(m["link"])
            if i >= len(links):
                raise ConfigError(f"{source}: {path}: the robot has {len(links)} links")
            links[i][m["key"]] = value
            continue
        m = _PATH.match(path)
        if not m or m["section"] not in data or not isinstance(data[m["section"]], dict):
            raise ConfigError(f"{source}: unknown sweep parameter {path!r}")
        known = base[m["section"]]
        if m["key"] not in known:
            raise ConfigError(f"{source}: unknown sweep parameter {path!r} (no key {m['key']!r} in [{m['section']}]"
                              f"{_spatial_only(m['section'], m['key'])})")
        section = data[m["section"]] = dict(data[m["section"]])
        value = _integral(value, known[m["key"]])
        if m["index"] is not None:
            vec, i = section[m["key"]], int(m["index"])
            if not isinstance(vec, (list, tuple)) or i >= len(vec):
                size = f"has {len(vec)} entries" if isinstance(vec, (list, tuple)) else "is a scalar"
                raise ConfigError(f"{source}: sweep parameter {path!r}: [{m['section']}] {m['key']} {size}")
            vec = list(vec)
            vec[i] = value
            section[m["key"]] = vec
        else:
            section[m["key"]] = value
    _check_derived_kind(base, derived, source)
    if derived and ("wall.tilt_deg" in derived or "wall.azimuth_deg" in derived):
        _spatial_wall(data, derived, source)
    elif derived:
        wall = data["wall"] = dict(data["wall"])
        angle = derived.get("wall.angle_deg")
        if angle is not None:
            phi = math.radians(v.number(angle, source, "wall.angle_deg", ge=-360, le=360, unit="degrees"))
            wall["normal"] = [math.cos(phi), math.sin(phi)]
        dist = derived.get("wall.distance")
        if dist is not None:
            d = v.number(dist, source, "wall.distance", gt=0, le=MAX_COORDINATE, unit="m")
            n = np.asarray(v.unit_vector(wall["normal"], source, "wall.normal"))
            start = np.asarray(data["trajectory"]["start"], float)
            wall["point"] = (start - d * n).tolist()
    return scenario_from_dict(data, source=source)


def _preset_section(preset: Any, sensor: Mapping[str, Any], source: str) -> dict[str, Any]:
    """`[sensor]` as the preset `preset` sets it, keeping the base's noise seed."""
    name = FIELDS["sensor"]["preset"](preset, source, "sensor.preset")
    values = asdict(preset_sensor(name, len(sensor["bias"]), seed=sensor.get("seed", 0)))
    return {k: list(x) if isinstance(x, tuple) else x for k, x in values.items()}


def _integral(value: Any, like: Any) -> Any:
    """`value` as an int where the key takes integers (`like`, the base's value, is one) and it is
    an integral float; anything else unchanged, for the scenario's own check to judge."""
    if isinstance(like, int) and not isinstance(like, bool) and isinstance(value, float) and value.is_integer():
        return int(value)
    return value


def _spatial_only(section: str, key: str) -> str:
    """', a spatial arm's key' for a key that only spatial scenarios have (limits.drives on a planar base)."""
    planar, spatial = FIELDS.get(section, {}), SPATIAL_FIELDS.get(section, {})
    return "; it is a spatial arm's key" if key in spatial and key not in planar else ""


def _spatial_wall(data: dict, derived: Mapping[str, Any], source: str) -> None:
    """A plane whose inward normal −n is +x tilted by `wall.tilt_deg` towards the azimuth
    `wall.azimuth_deg` (from +y about +x), `wall.distance` ahead of the start point along −n."""
    tilt = math.radians(v.number(derived.get("wall.tilt_deg", 0.0), source, "wall.tilt_deg", ge=0, lt=90))
    phi = math.radians(v.number(derived.get("wall.azimuth_deg", 0.0), source, "wall.azimuth_deg"))
    inward = np.array([math.cos(tilt), math.sin(tilt) * math.cos(phi), math.sin(tilt) * math.sin(phi)])
    start = np.asarray(data["trajectory"]["start"], float)
    if start.size != 3:
        raise ConfigError(f"{source}: wall.tilt_deg / wall.azimuth_deg need a spatial robot (3-D start point)")
    d = v.number(derived.get("wall.distance", 0.15), source, "wall.distance", gt=0)
    data["wall"] = {**data["wall"], "normal": (-inward).tolist(), "point": (start + d * inward).tolist()}


def _dimension(path: str, raw: Any, source: str) -> Dimension:
    where = f"sweep.parameters.{path!r}"
    if isinstance(raw, list):
        if not raw:
            raise v.fail(source, where, raw, "a non-empty list of values or {min, max}")
        return Dimension(path, values=tuple(raw))
    if isinstance(raw, Mapping):
        v.check_keys(raw, ("min", "max", "num"), source, where)
        low = v.number(raw.get("min"), source, f"{where}.min", ge=-MAX_RANGE, le=MAX_RANGE)
        high = v.number(raw.get("max"), source, f"{where}.max", ge=-MAX_RANGE, le=MAX_RANGE)
        if not high > low:
            raise v.fail(source, f"{where}.max", high, f"a number > min = {low:g}")
        if "num" in raw:
            num = v.integer(raw["num"], source, f"{where}.num", ge=2, le=MAX_SAMPLES)
            check_memory(num * SWEEP_RUN_BYTES, f"{source}: {where}.num = {num:,} grid values need")
            return Dimension(path, values=tuple(np.linspace(low, high, num).tolist()), low=low, high=high)
        return Dimension(path, low=low, high=high)
    raise v.fail(source, where, raw, "a list of values or a {min, max} table")


def sweep_from_dict(data: Mapping[str, Any], source: str = "sweep", base_dir: Path | None = None) -> SweepSpec:
    v.check_keys(data, ("base", "sweep", "name"), source, "")
    raw_base = data.get("base", {})
    if isinstance(raw_base, str):
        path = Path(raw_base)
        base = load_scenario(base_dir / path if base_dir and not path.is_absolute() else path)
    elif isinstance(raw_base, Mapping):
        base = scenario_from_dict(raw_base, source=f"{source} [base]", base_dir=base_dir)
    else:
        raise v.fail(source, "base", raw_base, "a scenario TOML path or a [base] table")
    sw = data.get("sweep", {})
    v.check_keys(sw, ("sampling", "samples", "seed", "strategies", "chunk", "parameters", "cases"), source, "sweep")
    name = data.get("name", "sweep")
    if not isinstance(name, str) or not 0 < len(name) <= 200:
        raise v.fail(source, "name", name, "a non-empty string of at most 200 characters")
    sampling = v.choice(sw.get("sampling", "uniform"), SAMPLINGS, source, "sweep.sampling")
    samples = v.integer(sw.get("samples", 100), source, "sweep.samples", ge=1, le=MAX_SAMPLES)
    seed = v.integer(sw.get("seed", 0), source, "sweep.seed", ge=0, le=2**64 - 1)
    chunk = v.integer(sw.get("chunk", 25), source, "sweep.chunk", ge=1, le=MAX_SAMPLES)
    strategies = sw.get("strategies", list(STRATEGIES))
    if not isinstance(strategies, list) or not strategies:
        raise v.fail(source, "sweep.strategies", strategies, "a non-empty list of strategies")
    strategies = tuple(v.choice(s, STRATEGIES, source, f"sweep.strategies[{i}]") for i, s in enumerate(strategies))
    _check_distinct(strategies, source, "sweep.strategies")
    params = sw.get("parameters", {})
    if not isinstance(params, Mapping):
        raise v.fail(source, "sweep.parameters", params, 'a table of "section.key" = values or {min, max}')
    for path in params:
        if not isinstance(path, str):
            raise v.fail(source, "sweep.parameters", path, 'keys that are strings ("section.key")')
    if "strategy" in params:
        raise v.fail(source, "sweep.parameters.'strategy'", params["strategy"],
                     "no strategy parameter: list them in sweep.strategies (every sample runs each)")
    dims = tuple(_dimension(path, raw, source) for path, raw in params.items())
    if sampling == "grid":
        for d in dims:
            if d.values is None:
                raise v.fail(source, f"sweep.parameters.{d.path!r}", {"min": d.low, "max": d.high},
                             "a list of values or {min, max, num} for grid sampling")
    base_values = base.to_dict()
    for d in dims:
        _check_integer_range(d, base_values, source)
    cases = _cases(sw.get("cases"), dims, source)
    # grid: every dimension has its values (checked above)
    count = math.prod(len(cast("tuple[Any, ...]", d.values)) for d in dims) if sampling == "grid" and dims else samples
    count *= max(1, len(cases))
    check_memory(count * len(strategies) * SWEEP_RUN_BYTES,
                 f"{source}: {count:,} samples x {len(strategies)} strategies = {count * len(strategies):,} runs need")
    _check_longest_run(base, dims, source)
    spec = SweepSpec(base, dims, sampling, samples, seed, strategies, chunk, name, source, cases=cases)
    for params in sample_parameters(replace(spec, samples=1)):  # fail early on a bad path or value
        apply_parameters(base.to_dict(), params, source)
    return spec


def _cases(raw: Any, dims: tuple[Dimension, ...], source: str) -> tuple[Case, ...]:
    """`[sweep.cases]`: label = {"section.key" = value, ...}; every sample runs at each case."""
    if raw is None:
        return ()
    expected = 'a non-empty table of label = {"section.key" = value, ...}'
    if not isinstance(raw, Mapping) or not raw:
        raise v.fail(source, "sweep.cases", raw, expected)
    swept = {d.path for d in dims}
    out = []
    for label, values in raw.items():
        where = f"sweep.cases.{label!r}"
        if not isinstance(label, str) or not 0 < len(label) <= 200:
            raise v.fail(source, "sweep.cases", label, "labels that are non-empty strings of at most 200 characters")
        if not isinstance(values, Mapping):
            raise v.fail(source, where, values, 'a table of "section.key" = value (an empty one: the base itself)')
        for path in values:
            if not isinstance(path, str) or path in ("strategy", CASE):
                raise v.fail(source, where, path, 'keys that are scenario keys ("section.key"), not strategy or case')
            if path in swept:
                raise v.fail(source, f"{where}.{path!r}", values[path],
                             "a key the samples do not draw: it is also in sweep.parameters")
        out.append(Case(label, tuple(values.items())))
    return tuple(out)


def _base_value(base: Mapping[str, Any], path: str) -> Any:
    """The base scenario's value of a `section.key` parameter (None for a derived or robot one)."""
    m = _PATH.match(path)
    section = base.get(m["section"]) if m else None
    return section.get(m["key"]) if isinstance(section, Mapping) and m and m["index"] is None else None


def _takes_integers(base: Mapping[str, Any], path: str) -> bool:
    value = _base_value(base, path)
    return isinstance(value, int) and not isinstance(value, bool)


def _check_integer_range(d: Dimension, base: Mapping[str, Any], source: str) -> None:
    """A {min, max} range of an integer key (sensor.delay) draws integers: it must hold one."""
    if d.values is None and _takes_integers(base, d.path):
        assert d.low is not None and d.high is not None
        if math.ceil(d.low) > math.floor(d.high):
            raise v.fail(source, f"sweep.parameters.{d.path!r}", {"min": d.low, "max": d.high},
                         f"a range that holds an integer ({d.path} takes integers)")


def _check_longest_run(base: Scenario, dims: tuple[Dimension, ...], source: str) -> None:
    """Refuse up front a sweep whose longest run (largest duration at the smallest dt and most
    substeps it can draw) would not fit the memory budget, instead of failing every such run."""
    def extreme(path: str, default: float, pick) -> float:
        for d in dims:
            if d.path == path:
                drawn = d.values if d.values is not None else (d.low, d.high)
                ok = [x for x in drawn if isinstance(x, (int, float)) and not isinstance(x, bool) and 0 < x < math.inf]
                return pick(ok) if ok else default
        return default

    duration = extreme("timing.duration", base.timing.duration, max)
    dt = extreme("timing.dt", base.timing.dt, min)
    substeps = int(extreme("timing.substeps", base.timing.substeps, max))
    periods = int(round(duration / dt))
    check_run_size(planned_log_bytes(base.robot.n, substeps, periods), duration, dt, substeps,
                   f"{source}: the longest run, ")


def load_sweep(path: str | Path) -> SweepSpec:
    path = Path(path)
    data = v.read_toml(path, "sweep")
    spec = sweep_from_dict(data, source=str(path), base_dir=path.parent)
    return replace(spec, source_text=read_regular_text(path, "sweep", v.MAX_TOML_BYTES, errors="replace"))


def sample_parameters(spec: SweepSpec) -> list[dict[str, Any]]:
    """The parameter sets, deterministic in the seed (one per sample, before pairing).

    With cases, sample c·N + i is drawn sample i at case c (its label under `case`): the same N
    draws at every case, so a case's runs pair with another's wall by wall."""
    drawn = _drawn_parameters(spec)
    if not spec.cases:
        return drawn
    return [{CASE: c.label, **dict(c.values), **p} for c in spec.cases for p in drawn]


def _drawn_parameters(spec: SweepSpec) -> list[dict[str, Any]]:
    """The swept parameters' values, one set per drawn sample."""
    dims = spec.dimensions
    if not dims:
        return [{}]
    if spec.sampling == "grid":
        # grid: every dimension has its values (sweep_from_dict)
        return [dict(zip((d.path for d in dims), combo, strict=False))
                for combo in itertools.product(*(cast("tuple[Any, ...]", d.values) for d in dims))]
    unit = unit_samples(spec.sampling, spec.samples, len(dims), spec.seed)
    base = spec.base.to_dict()
    integers = {d.path for d in dims if _takes_integers(base, d.path)}
    out = []
    for row in unit:
        params: dict[str, Any] = {}
        for d, x in zip(dims, row, strict=False):
            if d.values is not None:
                params[d.path] = d.values[min(int(x * len(d.values)), len(d.values) - 1)]
            elif d.path in integers:  # each integer in [min, max] equally likely
                assert d.low is not None and d.high is not None
                low, high = math.ceil(d.low), math.floor(d.high)
                params[d.path] = low + min(int(x * (high - low + 1)), high - low)
            else:
                assert d.low is not None and d.high is not None  # a dimension without values is a range
                params[d.path] = float(d.low + x * (d.high - d.low))
        out.append(params)
    return out


def unit_samples(sampling: str, n: int, d: int, seed: int) -> np.ndarray:
    """`n` points in the unit cube [0, 1)^d, a function of the seed only (never of the workers).

    uniform: independent draws; lhs: scipy's Latin hypercube (one sample per stratum
    in every dimension); sobol: scipy's scrambled Sobol sequence, which fills the cube
    more evenly, exactly balanced when `n` is a power of 2.
    """
    from scipy.stats import qmc

    rng = np.random.default_rng(seed)
    if sampling == "lhs":
        return qmc.LatinHypercube(d, rng=rng).random(n)
    if sampling == "sobol":
        with warnings.catch_warnings():  # scipy warns when n is not a power of 2 (documented above)
            warnings.simplefilter("ignore", UserWarning)
            return qmc.Sobol(d, scramble=True, rng=rng).random(n)
    return rng.random((n, d))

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
```

Every sample is a full scenario, validated by the same checks as a scenario file.
"""

from __future__ import annotations

import itertools
import math
import re
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, cast

import numpy as np

from nullimpact.budget import SWEEP_RUN_BYTES, check_memory
from nullimpact.description import validation as v
from nullimpact.description.scenario import MAX_COORDINATE, STRATEGIES, Scenario, load_scenario, scenario_from_dict
from nullimpact.errors import ConfigError
from nullimpact.paths import read_regular_text
from nullimpact.plants.embedded import check_run_size, planned_log_bytes

SAMPLINGS = ("grid", "uniform", "lhs", "sobol")
MAX_SAMPLES = 10**9  # samples, grid values or chunk size: the memory budget usually refuses far fewer
MAX_RANGE = 1e12  # |min|, |max| of a range: keeps max - min finite
DERIVED = ("wall.angle_deg", "wall.distance", "wall.tilt_deg", "wall.azimuth_deg")
"""Wall placement relative to the start point: normal (cos φ, sin φ), start − d·normal on it."""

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

    def __post_init__(self) -> None:
        """Strategies and flows key the runs table with the sample: a repeated one would plan two runs
        under one key, found only after every run, so it is refused when the spec is made."""
        _check_distinct(self.strategies, self.source or self.name, "sweep.strategies")
        _check_distinct(self.null_flows, self.source or self.name, "null flows (--null-flow)")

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
    """A validated Scenario: `base` (Scenario.to_dict layout) with `params` applied."""
    data = {k: (dict(x) if isinstance(x, dict) else x) for k, x in base.items()}
    if "links" in base["robot"]:  # planar: link parameters can be swept
        data["robot"] = {"name": base["robot"]["name"], "links": [dict(link) for link in base["robot"]["links"]]}
    derived = {}
    for path, value in params.items():
        if path in DERIVED:
            derived[path] = value
            continue
        if path == "strategy":
            data["strategy"] = value  # set by the sweep's pairing, never by a parameter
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
        section = data[m["section"]] = dict(data[m["section"]])
        if m["key"] not in section:
            raise ConfigError(f"{source}: unknown sweep parameter {path!r} (no key {m['key']!r} in [{m['section']}])")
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
    v.check_keys(sw, ("sampling", "samples", "seed", "strategies", "chunk", "parameters"), source, "sweep")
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
    # grid: every dimension has its values (checked above)
    count = math.prod(len(cast("tuple[Any, ...]", d.values)) for d in dims) if sampling == "grid" and dims else samples
    check_memory(count * len(strategies) * SWEEP_RUN_BYTES,
                 f"{source}: {count:,} samples x {len(strategies)} strategies = {count * len(strategies):,} runs need")
    _check_longest_run(base, dims, source)
    spec = SweepSpec(base, dims, sampling, samples, seed, strategies, chunk, name, source)
    for params in sample_parameters(replace(spec, samples=1)):  # fail early on a bad path or value
        apply_parameters(base.to_dict(), params, source)
    return spec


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
    """The parameter sets, deterministic in the seed (one per sample, before pairing)."""
    dims = spec.dimensions
    if not dims:
        return [{}]
    if spec.sampling == "grid":
        # grid: every dimension has its values (sweep_from_dict)
        return [dict(zip((d.path for d in dims), combo, strict=False))
                for combo in itertools.product(*(cast("tuple[Any, ...]", d.values) for d in dims))]
    unit = unit_samples(spec.sampling, spec.samples, len(dims), spec.seed)
    out = []
    for row in unit:
        params = {}
        for d, x in zip(dims, row, strict=False):
            if d.values is not None:
                params[d.path] = d.values[min(int(x * len(d.values)), len(d.values) - 1)]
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

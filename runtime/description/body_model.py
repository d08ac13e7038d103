"""Body models for power and force limiting (ISO/TS 15066 Annex A) and the permissible speed.

A body model is a TOML file of regions, each with its effective spring k (N/mm), effective mass
m_H (kg), quasi-static force limit (N), whether transient contact is permitted there, and its
specific areas with their quasi-static pressure limits (N/cm²). The shipped one
(`body_models/iso_ts_15066.toml`) is the standard's Tables A.2 and A.3 as open sources
reproduce them; a user's file in the same format (newer pain-threshold studies, national
variants) is validated key by key like every other input.

The two-body transient model of Annex A: the robot of reflected mass m_R meets the body part
(m_H behind the spring k, free to recoil) at speed v; the reduced mass μ = (1/m_H + 1/m_R)⁻¹
takes all the kinetic energy into the spring, ½ μ v² = F²/(2k), so the peak force is v √(μ k) and
the permissible speed v_max = F_max / √(μ k), F_max the transient limit (2× the quasi-static one).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from nullimpact.description import validation as v
from nullimpact.errors import ConfigError

SHIPPED = Path(__file__).parent / "body_models" / "iso_ts_15066.toml"
"""The shipped body model."""


@dataclass(frozen=True)
class SpecificArea:
    name: str
    pressure: float  # N/cm², quasi-static


@dataclass(frozen=True)
class BodyRegion:
    """One body region of Annex A."""

    name: str
    stiffness: float  # N/mm, the effective spring k
    mass: float  # kg, the effective mass m_H
    force: float  # N, the quasi-static limit
    transient: bool  # whether transient contact is permitted at all
    areas: tuple[SpecificArea, ...]
    transient_factor: float = 2.0  # the transient limit over the quasi-static one

    @property
    def transient_force(self) -> float | None:
        """F_max of transient contact (N), None where it is not permitted (skull, forehead, face)."""
        return self.transient_factor * self.force if self.transient else None

    def reduced_mass(self, robot_mass: float) -> float:
        """μ = (1/m_H + 1/m_R)⁻¹ (kg); m_R = inf gives m_H."""
        return 1.0 / (1.0 / self.mass + 1.0 / robot_mass)

    def permissible_speed(self, robot_mass: float) -> float | None:
        """v_max = F_max / √(μ k) (m/s) for a robot of reflected mass `robot_mass` (kg); None where
        transient contact is not permitted."""
        limit = self.transient_force
        if limit is None:
            return None
        return limit / math.sqrt(self.reduced_mass(robot_mass) * self.stiffness * 1e3)

    def peak_force(self, robot_mass: float, speed: float) -> float:
        """The two-body model's peak force v √(μ k) (N) at `speed` (m/s)."""
        return speed * math.sqrt(self.reduced_mass(robot_mass) * self.stiffness * 1e3)


@dataclass(frozen=True)
class BodyModel:
    name: str
    regions: tuple[BodyRegion, ...]
    source: str

    def region(self, name: str, where: str = "region") -> BodyRegion:
        """A region by name, matched case-insensitively with hyphens or underscores for spaces."""
        key = normalise(name)
        for r in self.regions:
            if normalise(r.name) == key:
                return r
        raise ConfigError(f"{where} = {v.show(name)}: no such region in {self.source} "
                          f"(known: {', '.join(r.name for r in self.regions)})")


def normalise(name: str) -> str:
    """A region name as matched: lower case, hyphens and underscores as spaces, spaces collapsed."""
    return " ".join(name.lower().replace("-", " ").replace("_", " ").split())


def _number(table: Mapping[str, Any], key: str, source: str, path: str, unit: str) -> float:
    if key not in table:
        raise ConfigError(f"{source}: {path}.{key} is missing ({unit})")
    return v.number(table[key], source, f"{path}.{key}", unit=unit, gt=0, le=1e6)


def body_model_from_dict(data: Mapping[str, Any], source: str) -> BodyModel:
    """Validate a body-model table: every key named in its error, with its unit."""
    v.check_keys(data, ("name", "transient_factor", "regions"), source, "")
    factor = v.number(data.get("transient_factor", 2.0), source, "transient_factor", unit="", ge=1, le=100)
    raw = data.get("regions")
    if not isinstance(raw, list) or not raw:
        raise v.fail(source, "regions", raw, "a non-empty array of [[regions]] tables")
    regions, seen = [], set()
    for i, table in enumerate(raw):
        path = f"regions[{i}]"
        if not isinstance(table, Mapping):
            raise v.fail(source, path, table, "a table")
        v.check_keys(table, ("name", "stiffness", "mass", "force", "transient", "areas"), source, path)
        name = table.get("name")
        if not isinstance(name, str) or not name.strip():
            raise v.fail(source, f"{path}.name", name, "a non-empty string")
        if normalise(name) in seen:
            raise v.fail(source, f"{path}.name", name, "a name no other region has")
        seen.add(normalise(name))
        transient = table.get("transient", True)
        if not isinstance(transient, bool):
            raise v.fail(source, f"{path}.transient", transient, "true or false")
        areas = []
        for j, area in enumerate(table.get("areas", [])):
            apath = f"{path}.areas[{j}]"
            if not isinstance(area, Mapping):
                raise v.fail(source, apath, area, "a table {name, pressure}")
            v.check_keys(area, ("name", "pressure"), source, apath)
            if not isinstance(area.get("name"), str):
                raise v.fail(source, f"{apath}.name", area.get("name"), "a string")
            areas.append(SpecificArea(area["name"], _number(area, "pressure", source, apath, "N/cm²")))
        clamped = table.get("mass") == math.inf  # inf: the region cannot recoil (a fixed wall of its k)
        regions.append(BodyRegion(name, _number(table, "stiffness", source, path, "N/mm"),
                                  math.inf if clamped else _number(table, "mass", source, path, "kg (or inf: clamped)"),
                                  _number(table, "force", source, path, "N"), transient, tuple(areas), factor))
    model_name = data.get("name", source)
    if not isinstance(model_name, str):
        raise v.fail(source, "name", model_name, "a string")
    return BodyModel(model_name, tuple(regions), source)


def load_body_model(path: str | Path | None = None) -> BodyModel:
    """The shipped body model, or a user's file in its format."""
    file = SHIPPED if path is None else Path(path)
    return body_model_from_dict(v.read_toml(file, "body model"), str(file))

"""Find, verify and load the generated library for a robot; build it only when asked.

The build-time layer (`symbolic.codegen`, which imports CasADi) is imported only
when a library is missing or corrupt and `build=True`.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from symbolic.errors import NullimpactError
from symbolic.manifest import BuildOptions, CorruptBuild, MissingBuild, build_key, cache_roots, find_build, key_hash
from symbolic.models.chain_store import load_chain, resolve_spatial
from symbolic.models.spatial_robot import is_spatial_robot
from symbolic.models.urdf_chain import SpatialChain
from symbolic.robot import RobotSpec, resolve_robot
from symbolic.validation import read_toml

from runtime.model import Model

log = logging.getLogger("nullimpact")

_LOADED: dict[tuple[str, str], Model] = {}


class StaleLibraryError(NullimpactError):
    """No valid library for these inputs, and building was not allowed."""


Robot = RobotSpec | SpatialChain


def resolve_any_robot(robot: Robot | str | Path | Mapping[str, Any] | None, base_dir: Path | None = None) -> Robot:
    """One dispatch for every `--robot`/`robot =`: planar (None, a spec, a TOML path, a [robot]
    table with links) or spatial (a chain, panda, iiwa14, a .urdf path, a table with `urdf`, or
    a TOML file holding such a [robot] table, its `urdf` relative to that file)."""
    if is_spatial_robot(robot) or (isinstance(robot, Mapping) and "urdf" in robot):
        return resolve_spatial(robot, base_dir)
    if isinstance(robot, (str, Path)) and Path(robot).suffix.lower() == ".toml":
        table = read_toml(robot, "robot").get("robot")
        if isinstance(table, Mapping) and "urdf" in table:  # a file holding a spatial [robot] table
            return load_chain(table, source=str(robot), base_dir=Path(robot).parent)
    return resolve_robot(robot)


def load_model(
    robot: Robot | str | Path | Mapping[str, Any] | None = None,
    *,
    options: BuildOptions | None = None,
    root: str | Path | None = None,
    build: bool = True,
) -> Model:
    """The `Model` for `robot` (default DDArm-II; see `resolve_any_robot`).

    The library is looked up by the hash of its inputs (in `root`, or the default caches). A
    missing, truncated, corrupt or unloadable one is rebuilt when `build` is true and refused
    otherwise.
    """
    spec = resolve_any_robot(robot)
    options = options or BuildOptions()
    roots = cache_roots(root)
    digest = key_hash(build_key(spec, options))
    cache_key = (tuple(str(r.path.absolute()) for r in roots), digest)
    if cache_key in _LOADED:
        return _LOADED[cache_key]
    try:
        directory, manifest = find_build(roots, digest)
    except CorruptBuild as exc:
        directory, manifest = _build(spec, options, root, build, exc, None)
    try:
        model = Model(directory, manifest)
    except NullimpactError as exc:  # verified but unusable: e.g. not a loadable ELF, a wrong probe
        directory, manifest = _build(spec, options, root, build, exc, manifest["library_sha256"])
        try:
            model = Model(directory, manifest)
        except NullimpactError as again:
            raise StaleLibraryError(f"generated library for {spec.name!r} cannot be loaded: {again}") from None
    _LOADED[cache_key] = model
    return model


def _build(spec, options, root, build: bool, reason: Exception, reject: str | None):
    """Build (or rebuild) after `reason`, or refuse when building is not allowed."""
    if not build:
        raise StaleLibraryError(
            f"no valid generated library for robot {spec.name!r}: {reason}. "
            "Run `make codegen` (or `nullimpact codegen`) to build it."
        ) from None
    if not isinstance(reason, MissingBuild):
        log.warning("rebuilding the library for %s: %s", spec.name, reason)
    from symbolic.codegen import ensure_built  # build-time world, imported on demand

    result = ensure_built(spec, options, root, reject=reject)
    return result.directory, result.manifest

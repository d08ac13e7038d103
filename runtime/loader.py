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
from symbolic.manifest import BuildOptions, CorruptBuild, build_key, default_root, key_hash, prefix_for, verify_build
from symbolic.models.chain_store import resolve_spatial
from symbolic.models.spatial_robot import is_spatial_robot
from symbolic.models.urdf_chain import SpatialChain
from symbolic.robot import RobotSpec, resolve_robot

from runtime.model import Model

log = logging.getLogger("nullimpact")

_LOADED: dict[tuple[str, str], Model] = {}


class StaleLibraryError(NullimpactError):
    """No valid library for these inputs, and building was not allowed."""


Robot = RobotSpec | SpatialChain


def resolve_any_robot(robot: Robot | str | Path | Mapping[str, Any] | None, base_dir: Path | None = None) -> Robot:
    """One dispatch for every `--robot`/`robot =`: planar (None, a spec, a TOML path, a [robot]
    table with links) or spatial (a chain, panda, iiwa14, a .urdf path, a table with `urdf`)."""
    if is_spatial_robot(robot) or (isinstance(robot, Mapping) and "urdf" in robot):
        return resolve_spatial(robot, base_dir)
    return resolve_robot(robot)


def load_model(
    robot: Robot | str | Path | Mapping[str, Any] | None = None,
    *,
    options: BuildOptions | None = None,
    root: str | Path | None = None,
    build: bool = True,
) -> Model:
    """The `Model` for `robot` (default DDArm-II; see `resolve_any_robot`).

    The library is looked up by the hash of its inputs. A missing, truncated or
    corrupt one is rebuilt when `build` is true and refused otherwise.
    """
    spec = resolve_any_robot(robot)
    options = options or BuildOptions()
    root = Path(root) if root is not None else default_root()
    digest = key_hash(build_key(spec, options))
    cache_key = (str(root.resolve()), digest)
    if cache_key in _LOADED:
        return _LOADED[cache_key]
    directory = root / prefix_for(digest)
    try:
        manifest = verify_build(directory, digest)
    except CorruptBuild as exc:
        if not build:
            raise StaleLibraryError(
                f"no valid generated library for robot {spec.name!r}: {exc}. "
                "Run `make codegen` (or `nullimpact codegen`) to build it."
            ) from None
        if directory.exists():
            log.warning("rebuilding %s: %s", directory.name, exc)
        from symbolic.codegen import ensure_built  # build-time world, imported on demand

        manifest = ensure_built(spec, options, root).manifest
    try:
        model = Model(directory, manifest)
    except CorruptBuild as exc:
        raise StaleLibraryError(f"generated library for {spec.name!r} cannot be loaded: {exc}") from None
    _LOADED[cache_key] = model
    return model

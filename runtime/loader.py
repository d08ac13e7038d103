"""Find, verify and load the generated library for a robot; build it only when asked.

The build-time layer (`nullimpact.symbolic.codegen`, which imports CasADi) is imported only
when a library is missing or corrupt and `build=True`.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from functools import lru_cache
from pathlib import Path
from typing import Any

from nullimpact.build.cache import cache_roots, find_build
from nullimpact.build.key import BuildOptions, build_key, key_hash
from nullimpact.build.manifest import CorruptBuild, MissingBuild
from nullimpact.description.robot import Robot, load_robot
from nullimpact.errors import NullimpactError
from nullimpact.model import Model

log = logging.getLogger("nullimpact")

_LOADED: dict[tuple[tuple[str, ...], str], Model] = {}


class StaleLibraryError(NullimpactError):
    """No valid library for these inputs, and building was not allowed."""


def load_model(
    robot: Robot | str | Path | Mapping[str, Any] | None = None,
    *,
    options: BuildOptions | None = None,
    root: str | Path | None = None,
    build: bool = True,
) -> Model:
    """The `Model` for `robot` (default DDArm-II; see `nullimpact.description.robot.load_robot`).

    The library is looked up by the hash of its inputs (in `root`, or the default caches). A
    missing, truncated, corrupt or unloadable one is rebuilt when `build` is true and refused
    otherwise.
    """
    spec = load_robot(robot)
    options = options or BuildOptions()
    roots = cache_roots(root)
    digest = _digest(spec, options, options.resolved_compiler())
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


@lru_cache(maxsize=64)
def _digest(spec: Robot, options: BuildOptions, compiler: str) -> str:
    """The build key's hash, memoised: a sweep asks for the same model thousands of times, and
    the key of a 7-joint chain takes most of a millisecond. `compiler` is the resolved compiler,
    so a changed $NULLIMPACT_CC is a new key."""
    return key_hash(build_key(spec, options))


def remember(model: Model, options: BuildOptions | None = None, root: str | Path | None = None) -> None:
    """Serve `model` (e.g. one built into another cache, as tests do) to `load_model` calls for
    its robot with `options` (default: its substeps) in the cache `root`."""
    options = options or BuildOptions(substeps=model.substeps)
    roots = cache_roots(root)
    digest = _digest(model.robot, options, options.resolved_compiler())
    _LOADED[(tuple(str(r.path.absolute()) for r in roots), digest)] = model


def _build(spec, options, root, build: bool, reason: Exception, reject: str | None):
    """Build (or rebuild) after `reason`, or refuse when building is not allowed."""
    if not build:
        raise StaleLibraryError(
            f"no valid generated library for robot {spec.name!r}: {reason}. "
            "Run `make codegen` (or `nullimpact codegen`) to build it."
        ) from None
    if not isinstance(reason, MissingBuild):
        log.warning("rebuilding the library for %s: %s", spec.name, reason)
    from nullimpact.symbolic.codegen import ensure_built  # build-time world, imported on demand

    result = ensure_built(spec, options, root, reject=reject)
    return result.directory, result.manifest

"""Where builds live: the cache roots, in the order they are searched, and which one is written.

A build lives in `<root>/<prefix>/` (`nullimpact.build.manifest`); the roots are the user's
choice (`--root`, `$NULLIMPACT_CACHE`), else the source checkout's `generated/`, else the
user cache. A root the user chose is never silently replaced by another.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from nullimpact.build.manifest import CorruptBuild, prefix_for, verify_build
from nullimpact.errors import BuildError
from nullimpact.paths import path_length_problem, shown_path, write_error

log = logging.getLogger("nullimpact")

@dataclass(frozen=True)
class CacheRoot:
    """A directory builds may live in, how it was chosen, and what to do if it is unusable."""

    path: Path
    label: str  # how the user named it: "--root", "NULLIMPACT_CACHE", "generated/", "user cache"
    chosen: bool  # the user asked for it: refuse if unusable (never silently build elsewhere)
    fix: str


USER_CACHE_FIX = "set NULLIMPACT_CACHE (or --root) to a writable directory"


def _check_length(root: str | Path, label: str) -> None:
    """Refuse a chosen root whose path is too long for the builds under it (else ENAMETOOLONG, deep inside)."""
    problem = path_length_problem(root)
    if problem:
        raise BuildError(f"cannot use the build cache {label} = {shown_path(root)}: {problem}")


def cache_roots(root: str | Path | None = None) -> list[CacheRoot]:
    """Where builds are looked up, in order: the given root; else $NULLIMPACT_CACHE; else the source
    checkout's `generated/` (if it is a directory) and then ~/.cache/nullimpact as a fallback."""
    if root is not None:
        if not str(root):
            raise BuildError("--root is empty: give the build cache directory (or leave --root out)")
        _check_length(root, "--root")
        return [CacheRoot(Path(root), "--root", True, "point --root at a writable directory")]
    env = os.environ.get("NULLIMPACT_CACHE")
    if env:
        _check_length(env, "NULLIMPACT_CACHE")
        return [CacheRoot(Path(env), "NULLIMPACT_CACHE", True, "unset NULLIMPACT_CACHE or point it at a writable directory")]
    roots = []
    repo = Path(__file__).resolve().parents[2]  # runtime/build/cache.py -> the checkout
    if (repo / "pyproject.toml").exists() and (repo / "generated").is_dir():
        roots.append(CacheRoot(repo / "generated", "generated/", False, "make generated/ writable"))
    roots.append(CacheRoot(Path.home() / ".cache" / "nullimpact", "user cache", False, USER_CACHE_FIX))
    return roots


def default_root() -> Path:
    """The first place a build is looked up (see `cache_roots`)."""
    return cache_roots()[0].path


def _write_problem(path: Path) -> str | None:
    """Why builds cannot be written under `path` (None: they can), naming a blocking file."""
    problem = path_length_problem(path)
    if problem:
        return problem
    ancestor = path
    while not ancestor.exists() and ancestor.parent != ancestor:
        ancestor = ancestor.parent
    if ancestor.exists() and not ancestor.is_dir():
        return f"{ancestor} is a file, not a directory"
    exc = write_error(path)
    return f"cannot write there ({exc.strerror or exc})" if exc else None


def writable_root(roots: list[CacheRoot]) -> Path:
    """The first root a build can be written to; a one-line BuildError naming the path if none."""
    tried: list[tuple[str, str]] = []
    for r in roots:
        problem = _write_problem(r.path)
        if problem is None:
            if tried:
                log.warning("build cache %s is unusable (%s); building into %s", *tried[-1], r.path)
            return r.path
        if r.chosen:
            raise BuildError(f"cannot use the build cache {r.label} = {r.path}: {problem}; {r.fix}")
        tried.append((f"{r.label} {r.path}", problem))
    listing = "; ".join(f"{where}: {problem}" for where, problem in tried)
    raise BuildError(f"no usable build cache ({listing}); {USER_CACHE_FIX}")


def find_build(roots: list[CacheRoot], digest: str) -> tuple[Path, dict[str, Any]]:
    """The verified build for `digest` in the first root that holds one, else CorruptBuild
    (with the reason from the first root, where a build would normally be)."""
    first: CorruptBuild | None = None
    for r in roots:
        try:
            directory = r.path / prefix_for(digest)
            return directory, verify_build(directory, digest)
        except CorruptBuild as exc:
            first = first or exc
        except OSError as exc:  # e.g. the root is a regular file: nothing can be found there
            first = first or CorruptBuild(f"{r.path}: {exc.strerror or exc}")
    assert first is not None  # roots is never empty (cache_roots), and each one failed
    raise first


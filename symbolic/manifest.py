"""The build key, the manifest and their checks: the contract between codegen and runtime.

CasADi-free on purpose: the runtime imports this to find, verify and load a
library without touching the symbolic layer.

A build lives in `<root>/<prefix>/` with `<prefix>.c`, `<prefix>.h`,
`lib<prefix>.so` and `manifest.json`; `prefix = "ni_" + hash[:16]` where the hash
covers everything the output depends on. The manifest is written last, so its
presence (with a matching library checksum) marks a complete build.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import platform
import shutil
import subprocess
import sys
from dataclasses import dataclass
from functools import lru_cache
from importlib import metadata
from pathlib import Path
from typing import Any

from .child import run_tied
from .errors import BuildError, NullimpactError
from .paths import write_error
from .robot import RobotSpec
from .validation import clip_text

log = logging.getLogger("nullimpact")

MANIFEST_NAME = "manifest.json"
FUNCTION_SET_VERSION = 1
"""Bump when the meaning of a generated function changes without a source change."""

DEFAULT_FLAGS = (
    "-std=c99",
    "-O3",
    "-march=native",
    "-fPIC",
    "-fno-semantic-interposition",
    "-fno-math-errno",
    "-shared",
    "-Wall",
    "-Wextra",
    "-pedantic",
    "-Wno-unused-parameter",
    "-Werror",
)
"""Strict: every warning except CasADi's unused work-vector parameters is an error.
`-march=native` is worth about 20% on the hot loop; the CPU is therefore part of the key."""


class CorruptBuild(NullimpactError):
    """A build directory is incomplete, tampered with or from other inputs."""


class MissingBuild(CorruptBuild):
    """No build at all where one was looked for (nothing to warn about: just build it)."""


@dataclass(frozen=True)
class BuildOptions:
    """What besides the robot shapes the generated library."""

    substeps: int = 5  # RK4 substeps per control period
    chunk: int = 50  # control periods per `chunk` call (3-link run: 25 was −4% against 10, 50 −1.6% against 25)
    compiler: str | None = None  # None: $NULLIMPACT_CC, else "gcc"
    flags: tuple[str, ...] = DEFAULT_FLAGS

    def resolved_compiler(self) -> str:
        return self.compiler or os.environ.get("NULLIMPACT_CC") or "gcc"


@dataclass(frozen=True)
class CacheRoot:
    """A directory builds may live in, how it was chosen, and what to do if it is unusable."""

    path: Path
    label: str  # how the user named it: "--root", "NULLIMPACT_CACHE", "generated/", "user cache"
    chosen: bool  # the user asked for it: refuse if unusable (never silently build elsewhere)
    fix: str


USER_CACHE_FIX = "set NULLIMPACT_CACHE (or --root) to a writable directory"


def cache_roots(root: str | Path | None = None) -> list[CacheRoot]:
    """Where builds are looked up, in order: the given root; else $NULLIMPACT_CACHE; else the source
    checkout's `generated/` (if it is a directory) and then ~/.cache/nullimpact as a fallback."""
    if root is not None:
        if not str(root):
            raise BuildError("--root is empty: give the build cache directory (or leave --root out)")
        return [CacheRoot(Path(root), "--root", True, "point --root at a writable directory")]
    env = os.environ.get("NULLIMPACT_CACHE")
    if env:
        return [CacheRoot(Path(env), "NULLIMPACT_CACHE", True, "unset NULLIMPACT_CACHE or point it at a writable directory")]
    roots = []
    repo = Path(__file__).resolve().parent.parent
    if (repo / "pyproject.toml").exists() and (repo / "generated").is_dir():
        roots.append(CacheRoot(repo / "generated", "generated/", False, "make generated/ writable"))
    roots.append(CacheRoot(Path.home() / ".cache" / "nullimpact", "user cache", False, USER_CACHE_FIX))
    return roots


def default_root() -> Path:
    """The first place a build is looked up (see `cache_roots`)."""
    return cache_roots()[0].path


def _write_problem(path: Path) -> str | None:
    """Why builds cannot be written under `path` (None: they can), naming a blocking file."""
    ancestor = path
    while not ancestor.exists() and ancestor.parent != ancestor:
        ancestor = ancestor.parent
    if ancestor.exists() and not ancestor.is_dir():
        return f"{ancestor} is a file, not a directory"
    exc = write_error(path)
    return f"cannot write there ({exc.strerror or exc})" if exc else None


def writable_root(roots: list[CacheRoot]) -> Path:
    """The first root a build can be written to; a one-line BuildError naming the path if none."""
    tried = []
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
    first = None
    for r in roots:
        try:
            directory = r.path / prefix_for(digest)
            return directory, verify_build(directory, digest)
        except CorruptBuild as exc:
            first = first or exc
        except OSError as exc:  # e.g. the root is a regular file: nothing can be found there
            first = first or CorruptBuild(f"{r.path}: {exc.strerror or exc}")
    raise first


SOURCE_SUFFIXES = (".py", ".urdf", ".xacro", ".xml", ".mjcf", ".toml", ".json", ".yaml", ".yml")
"""What in symbolic/ (recursively) shapes the generated code: Python and robot descriptions."""


def source_files(base: Path | None = None) -> list[Path]:
    """The symbolic layer's source files (under `base`, default symbolic/), subpackages included."""
    base = base or Path(__file__).parent
    return sorted(
        p for p in base.rglob("*")
        if p.suffix in SOURCE_SUFFIXES and p.is_file()
        and not any(part.startswith((".", "__pycache__")) for part in p.relative_to(base).parts)
    )


def sources_on_disk_digest(base: Path | None = None) -> str:
    """Hash of the symbolic layer's source files as they are on disk now (names and contents)."""
    base = base or Path(__file__).parent
    digest = hashlib.sha256()
    for path in source_files(base):
        digest.update(path.relative_to(base).as_posix().encode() + b"\0")
        digest.update(hashlib.sha256(path.read_bytes()).digest())
    return digest.hexdigest()


@lru_cache(maxsize=None)
def source_digest() -> str:
    """Hash of the symbolic sources this process runs: a code change never reuses an old build.

    Cached at first use; `symbolic.codegen` refuses to build if the files changed since,
    because the code it would run could then differ from the code the hash names.
    """
    return sources_on_disk_digest()


@lru_cache(maxsize=None)
def cpu_identity() -> str:
    """Machine and CPU model: code built with -march=native is only valid on this CPU."""
    model = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith(("model name", "cpu model", "hardware")):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{platform.machine()} {model or platform.processor()}".strip()


@lru_cache(maxsize=None)
def compiler_identity(compiler: str) -> str:
    """First line of `<compiler> --version`; a clear BuildError if it cannot run."""
    exe = shutil.which(compiler)
    cmd = f"{compiler} --version"
    if exe is None:
        raise BuildError(
            f"C compiler {compiler!r} not found (command: {cmd}; stderr: none, no such program on "
            f"PATH). Install gcc (apt-get install gcc) or point NULLIMPACT_CC / --cc at a compiler."
        )
    try:
        res = run_tied([exe, "--version"], timeout=30)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise BuildError(f"C compiler {compiler!r} cannot run (command: {cmd}): {exc}") from None
    if res.returncode != 0:
        raise BuildError(
            f"C compiler {compiler!r} failed (command: {cmd}, exit {res.returncode}); "
            f"stderr:\n{clip_text(res.stderr)}"
        )
    first = res.stdout.strip().splitlines()[0].strip() if res.stdout.strip() else ""
    return first[:200] if first else exe


PARALLEL_LTO_FLAG = "-flto=auto"
"""gcc compiles a library's functions in parallel link-time partitions (one job per core).

CasADi writes one C file, so a plain build runs one gcc process on one core; the large stable
kernels then dominate (n = 12: 35 s). With LTO the same C is split into partitions compiled at
once: 23.5 s for n = 12, 4.4 → 3.0 s for n = 3, bit-identical results and the same run time
(measured; no -ffast-math, and -std=c99 keeps contraction off, so the arithmetic is fixed)."""


def compile_flags(options: BuildOptions, identity: str) -> tuple[str, ...]:
    """The flags the compiler gets: `options.flags`, plus PARALLEL_LTO_FLAG for gcc at an
    optimising level (clang's LTO needs a linker plugin that may be missing; the user's own
    -flto/-fno-lto choice wins)."""
    flags = tuple(options.flags)
    is_gcc = "gcc" in identity.lower() and "clang" not in identity.lower()
    if not is_gcc or "-O0" in flags or any(f.startswith(("-flto", "-fno-lto")) for f in flags):
        return flags
    return (*flags, PARALLEL_LTO_FLAG)


def casadi_version() -> str:
    try:
        return metadata.version("casadi")
    except metadata.PackageNotFoundError:
        raise BuildError("CasADi is not installed: pip install casadi") from None


def build_key(spec: RobotSpec, options: BuildOptions) -> dict[str, Any]:
    """Everything the generated library depends on."""
    compiler = options.resolved_compiler()
    return {
        "robot": spec.to_dict(),
        "function_set": {
            "version": FUNCTION_SET_VERSION,
            "substeps": options.substeps,
            "chunk": options.chunk,
            "sources": source_digest(),
        },
        "casadi": casadi_version(),
        "python": f"{sys.version_info.major}.{sys.version_info.minor}",
        "compiler": {"command": compiler, "identity": compiler_identity(compiler)},
        "flags": list(options.flags),
        "cpu": cpu_identity(),
    }


def key_hash(key: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()


def prefix_for(digest: str) -> str:
    """C symbol prefix and directory name of a build."""
    return "ni_" + digest[:16]


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _is_int(x: Any, low: int = 0) -> bool:
    return isinstance(x, int) and not isinstance(x, bool) and x >= low


def _is_hex(x: Any) -> bool:
    return isinstance(x, str) and len(x) == 64 and all(c in "0123456789abcdef" for c in x)


def _is_numbers(x: Any) -> bool:
    return isinstance(x, list) and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in x)


def _io_problem(entries: Any) -> str | None:
    if not isinstance(entries, list):
        return "is not a list"
    for i, e in enumerate(entries):
        ok = (isinstance(e, dict) and isinstance(e.get("name"), str) and isinstance(e.get("shape"), list)
              and len(e["shape"]) == 2 and all(_is_int(d) for d in e["shape"]) and _is_int(e.get("nnz")))
        if not ok:
            return f"[{i}] is not {{name, shape = [rows, cols], nnz}}"
    return None


def manifest_problem(m: Any) -> str | None:
    """What is wrong with the shape of a manifest (None when it has the shape the runtime reads).

    The checksum only proves the library matches the manifest; this proves the manifest is one
    the loader can use, so a valid-JSON manifest of the wrong shape is a corrupt build, rebuilt.
    """
    if not isinstance(m, dict):
        return "is not a JSON object"
    if not _is_hex(m.get("hash")):
        return "hash is not a 64-digit hex string"
    prefix = prefix_for(m["hash"])
    checks = [
        ("prefix", m.get("prefix") == prefix, f"the string {prefix!r}"),
        ("library", m.get("library") == f"lib{prefix}.so", f"the file name 'lib{prefix}.so'"),
        ("library_size", _is_int(m.get("library_size"), 1), "a positive integer"),
        ("library_sha256", _is_hex(m.get("library_sha256")), "a 64-digit hex string"),
        ("key", isinstance(m.get("key"), dict), "a table"),
        ("robot", isinstance(m.get("robot"), dict), "a table"),
        ("n", _is_int(m.get("n"), 1), "a positive integer"),
        ("substeps", _is_int(m.get("substeps"), 1), "a positive integer"),
        ("chunk", _is_int(m.get("chunk"), 1), "a positive integer"),
        ("abi", isinstance(m.get("abi"), dict) and all(_is_int(m["abi"].get(k), 1) for k in ("int_size", "real_size")),
         "a table with integer int_size and real_size"),
        ("layouts", isinstance(m.get("layouts"), dict) and all(
            isinstance(m["layouts"].get(k), list) and all(
                isinstance(e, list) and len(e) == 2 and isinstance(e[0], str) and _is_int(e[1], 1)
                for e in m["layouts"][k])
            for k in ("theta", "memory", "substep", "control")),
         "a table of theta, memory, substep and control layouts ([[name, size], ...])"),
        ("functions", isinstance(m.get("functions"), dict) and len(m["functions"]) > 0, "a non-empty table"),
        ("probe", isinstance(m.get("probe"), dict) and isinstance(m["probe"].get("function"), str)
         and isinstance(m["probe"].get("inputs"), list) and all(_is_numbers(x) for x in m["probe"]["inputs"])
         and isinstance(m["probe"].get("outputs"), list) and all(_is_numbers(x) for x in m["probe"]["outputs"]),
         "a table {function, inputs, outputs} with lists of numbers"),
    ]
    for key, ok, expected in checks:
        if not ok:
            return f"{key} is {'missing' if key not in m else 'not ' + expected}"
    for name, info in m["functions"].items():
        if not isinstance(info, dict) or not isinstance(info.get("symbol"), str) or not info["symbol"].startswith(prefix):
            return f"functions.{name} has no symbol starting with {prefix!r}"
        for side in ("inputs", "outputs"):
            problem = _io_problem(info.get(side))
            if problem:
                return f"functions.{name}.{side} {problem}"
    return None


def verify_build(directory: Path, expected_hash: str | None = None) -> dict[str, Any]:
    """Return the manifest of a complete, untampered build, or raise CorruptBuild."""
    path = directory / MANIFEST_NAME
    try:
        manifest = json.loads(path.read_text())
    except FileNotFoundError:
        raise MissingBuild(f"{path} is missing (no complete build here)") from None
    except (OSError, ValueError, RecursionError) as exc:
        raise CorruptBuild(f"{path} is unreadable or not JSON: {exc}") from None
    problem = manifest_problem(manifest)
    if problem:
        raise CorruptBuild(f"{path} has the wrong shape: {problem}")
    digest, library = manifest["hash"], manifest["library"]
    size, sha = manifest["library_size"], manifest["library_sha256"]
    if expected_hash is not None and digest != expected_hash:
        raise CorruptBuild(
            f"{path} is from other inputs (hash {digest[:16]}…, expected {expected_hash[:16]}…): "
            "stale build"
        )
    lib = directory / library
    if not lib.is_file():
        raise CorruptBuild(f"library {lib} is missing")
    actual_size = lib.stat().st_size
    if actual_size != size:
        raise CorruptBuild(f"library {lib} has {actual_size} bytes, manifest says {size} (truncated?)")
    if file_sha256(lib) != sha:
        raise CorruptBuild(f"library {lib} does not match its manifest checksum (corrupt)")
    return manifest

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

from .errors import BuildError, NullimpactError
from .robot import RobotSpec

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


@dataclass(frozen=True)
class BuildOptions:
    """What besides the robot shapes the generated library."""

    substeps: int = 5  # RK4 substeps per control period
    chunk: int = 10  # control periods per `chunk` call
    compiler: str | None = None  # None: $NULLIMPACT_CC, else "gcc"
    flags: tuple[str, ...] = DEFAULT_FLAGS

    def resolved_compiler(self) -> str:
        return self.compiler or os.environ.get("NULLIMPACT_CC") or "gcc"


def default_root() -> Path:
    """`generated/` of the source checkout; else $NULLIMPACT_CACHE or ~/.cache/nullimpact."""
    env = os.environ.get("NULLIMPACT_CACHE")
    if env:
        return Path(env)
    repo = Path(__file__).resolve().parent.parent
    if (repo / "pyproject.toml").exists() and (repo / "generated").is_dir():
        return repo / "generated"
    return Path.home() / ".cache" / "nullimpact"


def sources_on_disk_digest() -> str:
    """Hash of the symbolic layer's source files as they are on disk now."""
    digest = hashlib.sha256()
    for path in sorted(Path(__file__).parent.glob("*.py")):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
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
        res = subprocess.run([exe, "--version"], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise BuildError(f"C compiler {compiler!r} cannot run (command: {cmd}): {exc}") from None
    if res.returncode != 0:
        raise BuildError(
            f"C compiler {compiler!r} failed (command: {cmd}, exit {res.returncode}); "
            f"stderr:\n{res.stderr.strip()}"
        )
    return res.stdout.splitlines()[0].strip() if res.stdout else exe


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


def verify_build(directory: Path, expected_hash: str | None = None) -> dict[str, Any]:
    """Return the manifest of a complete, untampered build, or raise CorruptBuild."""
    path = directory / MANIFEST_NAME
    try:
        manifest = json.loads(path.read_text())
    except FileNotFoundError:
        raise CorruptBuild(f"{path} is missing (no complete build here)") from None
    except (OSError, ValueError) as exc:
        raise CorruptBuild(f"{path} is unreadable or not JSON: {exc}") from None
    try:
        digest, library = manifest["hash"], manifest["library"]
        size, sha = manifest["library_size"], manifest["library_sha256"]
        manifest["functions"]
    except (KeyError, TypeError) as exc:
        raise CorruptBuild(f"{path} lacks the entry {exc}") from None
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

"""The build key: everything that shapes a generated library, hashed into its name.

CasADi-free, so the runtime can compute the key of the library it needs without the
build-time layer. Two builds with the same key are interchangeable; anything that can
change the C or how it is compiled (robot, function set, sources, CasADi, compiler,
flags, CPU) is in the key, and nothing else is: a changed docstring or error message
leaves every library valid (`normalised_source`).
"""

from __future__ import annotations

import ast
import hashlib
import importlib.util
import json
import os
import platform
import shlex
import shutil
import subprocess
import sys
from dataclasses import dataclass
from functools import cache
from importlib import metadata
from pathlib import Path
from typing import Any, Protocol

from nullimpact.build.child import run_tied
from nullimpact.errors import BuildError, clip_text
from nullimpact.paths import read_regular_bytes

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



@dataclass(frozen=True)
class BuildOptions:
    """What besides the robot shapes the generated library."""

    substeps: int = 5  # RK4 substeps per control period
    chunk: int = 50  # control periods per `chunk` call (3-link run: 25 was −4% against 10, 50 −1.6% against 25)
    compiler: str | None = None  # None: $NULLIMPACT_CC, else "gcc"
    flags: tuple[str, ...] = DEFAULT_FLAGS
    stable_exact: bool = False  # also carry the `stable-exact` flow (kdjsd.flows_for): built only when a run asks for it

    def resolved_compiler(self) -> str:
        return self.compiler or os.environ.get("NULLIMPACT_CC") or "gcc"




SOURCE_SUFFIXES = (".py", ".urdf", ".xacro", ".xml", ".mjcf", ".toml", ".json", ".yaml", ".yml")
"""What in the symbolic layer (recursively) shapes the generated code: Python and robot descriptions."""

SHAPING_MODULES = (
    "build/layouts.py",
    "description/planar.py",
    "description/urdf_chain.py",
    "description/builtin.py",
)
"""CasADi-free modules of the `nullimpact` package (paths under its folder) whose code the
symbolic layer evaluates while it builds: the vector layouts, the two robot descriptions and the built-in arms' choices."""


class _KeyedRobot(Protocol):
    def to_dict(self) -> dict[str, Any]: ...


def _package_dir(name: str) -> Path:
    """The folder of package `name`, found without importing it (the key stays CasADi-free)."""
    spec = importlib.util.find_spec(name)
    if spec is None or not spec.submodule_search_locations:
        raise BuildError(f"package {name} is not installed: reinstall nullimpact (make install)")
    return Path(next(iter(spec.submodule_search_locations)))


def _strip(body: list[ast.stmt]) -> list[ast.stmt]:
    """`body` without its leading docstring."""
    if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) \
            and isinstance(body[0].value.value, str):
        return body[1:] or [ast.Pass()]
    return body


class _Normaliser(ast.NodeTransformer):
    """Drops what cannot change the generated C: docstrings and the messages of raised errors."""

    def generic_visit(self, node: ast.AST) -> ast.AST:
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            node.body = _strip(node.body)
        return super().generic_visit(node)

    def visit_Raise(self, node: ast.Raise) -> ast.AST:
        if isinstance(node.exc, ast.Call):
            node.exc = ast.Call(func=node.exc.func, args=[], keywords=[])
        return node


def normalised_source(path: Path) -> bytes:
    """The bytes of a source file that shape the C: for Python, its syntax tree without
    docstrings, comments, layout or error messages; any other file as it is."""
    data = path.read_bytes()
    if path.suffix != ".py":
        return data
    try:
        tree = ast.parse(data)
    except (SyntaxError, ValueError):
        return data  # hashed verbatim: the build will fail on it anyway
    return ast.dump(_Normaliser().visit(tree)).encode()


def source_files(base: Path | None = None) -> list[Path]:
    """The symbolic layer's source files (under `base`, default its package folder), subpackages included."""
    base = base or _package_dir("nullimpact.symbolic")
    return sorted(
        p for p in base.rglob("*")
        if p.suffix in SOURCE_SUFFIXES and p.is_file()
        and not any(part.startswith((".", "__pycache__")) for part in p.relative_to(base).parts)
    )


NORMALISED_MEMO = "sources-v1"
"""Folder under the first cache root remembering normalised digests by the raw bytes' digest.
Normalising (parse, strip, dump) costs ~0.2 s for the whole tree, and every process that
computes a key would pay it; a file's raw bytes decide its normalised digest, so the memo
cannot go stale. Bump the version when `_Normaliser` changes."""


def _normalised_digest(path: Path) -> bytes:
    """sha256 of `normalised_source(path)`, through the memo when it can be read or written."""
    from nullimpact.build.cache import default_root  # the cache policy is the cache module's

    raw = hashlib.sha256(path.read_bytes()).hexdigest()
    memo = default_root() / NORMALISED_MEMO / raw
    try:
        known = read_regular_bytes(memo, "digest memo", 64).decode("ascii")
        if len(known) == 64:
            return bytes.fromhex(known)
    except (OSError, ValueError):
        pass  # not remembered yet (or unreadable): compute it
    digest = hashlib.sha256(normalised_source(path)).digest()
    try:
        memo.parent.mkdir(parents=True, exist_ok=True)
        tmp = memo.with_name(f".{raw}.{os.getpid()}")
        tmp.write_text(digest.hex(), encoding="utf-8")
        os.replace(tmp, memo)
    except OSError:
        pass  # a read-only cache: the digest is only recomputed next time
    return digest


def _tree_digest(digest: Any, base: Path, files: list[Path]) -> None:
    for path in files:
        digest.update(path.relative_to(base).as_posix().encode() + b"\0")
        digest.update(_normalised_digest(path))


def sources_on_disk_digest(base: Path | None = None) -> str:
    """Hash of the sources that shape the C, as they are on disk now (names and normalised contents).

    With `base`, only that tree; by default the symbolic package and `SHAPING_MODULES`.
    """
    digest = hashlib.sha256()
    if base is not None:
        _tree_digest(digest, base, source_files(base))
        return digest.hexdigest()
    symbolic = _package_dir("nullimpact.symbolic")
    _tree_digest(digest, symbolic, source_files(symbolic))
    package = _package_dir("nullimpact")
    _tree_digest(digest, package, [package / rel for rel in SHAPING_MODULES])
    return digest.hexdigest()


@cache
def source_digest() -> str:
    """Hash of the shaping sources this process runs: a code change never reuses an old build.

    Cached at first use; `nullimpact.symbolic.codegen` refuses to build if the files changed
    since, because the code it would run could then differ from the code the hash names.
    """
    return sources_on_disk_digest()


@cache
def cpu_identity() -> str:
    """Machine and CPU model: code built with -march=native is only valid on this CPU."""
    model = ""
    try:
        for line in Path("/proc/cpuinfo").read_text(encoding="utf-8").splitlines():
            if line.lower().startswith(("model name", "cpu model", "hardware")):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{platform.machine()} {model or platform.processor()}".strip()


def compiler_command(compiler: str) -> list[str]:
    """The compiler as a command line: NULLIMPACT_CC / --cc may carry arguments ('ccache gcc',
    'gcc -O0'), split as a shell would split words but never run through a shell."""
    try:
        words = shlex.split(compiler)
    except ValueError as exc:
        raise BuildError(f"C compiler {compiler!r} (NULLIMPACT_CC / --cc) cannot be split into words: {exc}") from None
    if not words:
        raise BuildError("C compiler '' (NULLIMPACT_CC / --cc) is empty: name a compiler, e.g. gcc")
    return words


@cache
def compiler_identity(compiler: str) -> str:
    """First line of `<compiler> --version`; a clear BuildError if it cannot run."""
    words = compiler_command(compiler)
    exe = shutil.which(words[0])
    cmd = f"{words[0]} --version"
    if exe is None:
        raise BuildError(
            f"C compiler {words[0]!r} not found ({f'from {compiler!r}; ' if len(words) > 1 else ''}command: {cmd}; "
            f"stderr: none, no such program on PATH). Install gcc (apt-get install gcc) or point NULLIMPACT_CC / --cc "
            f"at a compiler."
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


def build_key(spec: _KeyedRobot, options: BuildOptions) -> dict[str, Any]:
    """Everything the generated library depends on."""
    compiler = options.resolved_compiler()
    return {
        "robot": spec.to_dict(),
        "function_set": {
            "version": FUNCTION_SET_VERSION,
            "substeps": options.substeps,
            "chunk": options.chunk,
            "stable_exact": options.stable_exact,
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

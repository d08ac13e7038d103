"""Issue 9, classes 4-7: a bad build is never cached, a wrong-shape manifest is rebuilt, an unusable
cache gets one line, and a killed builder leaves no compiler running.

Fake compilers are shell scripts: they answer `--version` and then misbehave in one way each. All
builds go to private tmp roots, with a small robot of their own (never the default library).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from nullimpact import loader
from nullimpact.build.key import BuildOptions
from nullimpact.build.manifest import MANIFEST_NAME, CorruptBuild, file_sha256, verify_build
from nullimpact.description.planar import Link, RobotSpec
from nullimpact.errors import BuildError
from nullimpact.loader import StaleLibraryError, load_model
from nullimpact.symbolic.codegen import ensure_built

pytestmark = pytest.mark.slow

ROBOT = RobotSpec("hardening", (Link(0.31, 0.1, 3.0, 0.05), Link(0.27, 0.12, 2.0, 0.03), Link(0.2, 0.08, 1.0, 0.01)))
ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(autouse=True)
def _fresh_loader_cache(monkeypatch):
    monkeypatch.setattr(loader, "_LOADED", {})


def _fake_cc(tmp_path: Path, body: str, version: str = "echo 'fakecc 1.0'") -> str:
    """A compiler script: `--version` runs `version`, anything else runs `body` ($OUT is the -o path)."""
    script = tmp_path / "fakecc"
    script.write_text(
        "#!/bin/sh\n"
        f'if [ "$1" = "--version" ]; then {version}; exit 0; fi\n'
        'OUT=""; prev=""; for a in "$@"; do [ "$prev" = "-o" ] && OUT="$a"; prev="$a"; done\n'
        f"{body}\n"
    )
    script.chmod(script.stat().st_mode | stat.S_IXUSR)
    return str(script)


def _fk_reference(q: np.ndarray) -> np.ndarray:
    """Planar chain tip from the link lengths (independent of the generated code)."""
    theta = np.cumsum(q)
    lengths = np.array([link.length for link in ROBOT.links])
    return np.array([lengths @ np.cos(theta), lengths @ np.sin(theta)])


# ---- class 4: a bad build is never cached ---------------------------------------------------------

@pytest.mark.parametrize(
    "body, match",
    [
        # exits 0 and writes a valid shared library of something else: loads, but has no functions
        ("printf 'int x;\\n' > \"$OUT.c\" && gcc -shared -fPIC -o \"$OUT\" \"$OUT.c\"",
         r"fails its load check, so it was not cached: .*lacks symbol|has no ABI probe"),
        # exits 0 and writes nothing
        ("exit 0", r"exited 0 but wrote no object file to .*ni_[0-9a-f]+(_analysis)?\.o"),
        # exits 0 with the real code, except every cos is a sin: the library loads, the numbers are wrong
        ("src=\"\"; for a in \"$@\"; do case \"$a\" in *.c) src=\"$a\";; esac; done; "
         "if [ -n \"$src\" ]; then sed -i 's/\\bcos(/sin(/g' \"$src\"; fi; exec gcc \"$@\"",
         r"fails its load check, so it was not cached: .*computes fk p = .*the compiled code is wrong"),
    ],
    ids=["other-library", "no-output", "wrong-numbers"],
)
def test_a_compiler_that_exits_0_with_a_bad_library_is_not_cached(tmp_path, body, match):
    cc = _fake_cc(tmp_path, body)
    root = tmp_path / "cache"
    with pytest.raises(BuildError, match=match) as err:
        ensure_built(ROBOT, BuildOptions(compiler=cc), root)
    assert "\n" not in str(err.value), "one line"
    assert not list(root.glob("ni_*")) and not list(root.glob(".tmp-*")), "nothing is cached, nothing left over"


def test_compiler_version_in_invalid_utf8_is_not_a_crash(tmp_path):
    from nullimpact.build.key import compiler_identity

    # a working compiler (gcc underneath) whose --version is not UTF-8
    cc = _fake_cc(tmp_path, 'exec gcc "$@"', version=r"printf 'gcc \377\376 version\n'")
    identity = compiler_identity(cc)
    assert identity == "gcc \ufffd\ufffd version", "the bad bytes are replaced, not fatal"
    result = ensure_built(ROBOT, BuildOptions(compiler=cc), tmp_path / "cache")
    assert result.built and result.manifest["key"]["compiler"]["identity"] == identity
    broken = _fake_cc(tmp_path, r"printf 'error: \377 bad\n' >&2; exit 1", version=r"printf '\377\n'")
    with pytest.raises(BuildError, match=r"(?s)compilation failed \(exit 1\).*stderr:\nerror: \ufffd bad"):
        ensure_built(ROBOT, BuildOptions(compiler=broken), tmp_path / "cache2")


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """One good build of ROBOT, copied by the tests that damage it."""
    root = tmp_path_factory.mktemp("good")
    return ensure_built(ROBOT, BuildOptions(), root)


def _copy(built, tmp_path: Path) -> tuple[Path, Path]:
    root = tmp_path / "root"
    shutil.copytree(built.directory, root / built.directory.name)
    return root, root / built.directory.name


def test_library_that_became_garbage_with_a_matching_checksum_is_rebuilt(built, tmp_path, caplog):
    # The cache holds garbage whose size and checksum the manifest agrees with (as a compiler that
    # exited 0 used to leave): verify_build passes, loading fails, and the loader rebuilds it.
    root, d = _copy(built, tmp_path)
    manifest = json.loads((d / MANIFEST_NAME).read_text())
    lib = d / manifest["library"]
    lib.unlink()
    lib.write_bytes(b"\x7fELF but not really" * 100)
    manifest["library_size"], manifest["library_sha256"] = lib.stat().st_size, file_sha256(lib)
    (d / MANIFEST_NAME).write_text(json.dumps(manifest))
    verify_build(d, manifest["hash"])  # consistent on paper
    with pytest.raises(StaleLibraryError, match=r"no valid generated library for robot 'hardening': cannot load"):
        load_model(ROBOT, root=root, build=False)
    model = load_model(ROBOT, root=root)
    q = np.array([0.4, -1.2, 0.9])
    np.testing.assert_allclose(model.fk(q), _fk_reference(q), rtol=1e-14, atol=1e-15)
    assert file_sha256(lib) != manifest["library_sha256"]
    assert "rebuilding the library for hardening" in caplog.text


# ---- class 5: a wrong-shape manifest is a corrupt build -------------------------------------------

WRONG_SHAPES = {
    "layouts-missing": lambda m: m.pop("layouts"),
    "functions-empty": lambda m: m.update(functions={}),
    "n-a-string": lambda m: m.update(n="3"),
    "substep-layout-of-strings": lambda m: m["layouts"].update(substep=[["q", "3"]]),
    "abi-a-list": lambda m: m.update(abi=[8, 8]),
    "io-shape-of-one-number": lambda m: m["functions"]["fk"]["inputs"][0].update(shape=[3]),
    "library-outside-the-directory": lambda m: m.update(library="../../libc.so.6"),
    "probe-missing": lambda m: m.pop("probe"),
    "chunk-a-bool": lambda m: m.update(chunk=True),
}


@pytest.mark.parametrize("name", sorted(WRONG_SHAPES))
def test_manifest_of_the_wrong_shape_is_corrupt(built, tmp_path, name):
    _, d = _copy(built, tmp_path)
    manifest = json.loads((d / MANIFEST_NAME).read_text())
    WRONG_SHAPES[name](manifest)
    (d / MANIFEST_NAME).write_text(json.dumps(manifest))  # hash and library checksum untouched
    with pytest.raises(CorruptBuild, match="has the wrong shape: "):
        verify_build(d, manifest["hash"])


INCONSISTENT = {  # each of the right shape, but the C would write past buffers sized from it
    "substep-layout-too-small": lambda m: m["layouts"].update(substep=[["q", 1]]),
    "n-of-another-robot": lambda m: m.update(n=4),
    "chunk-smaller-than-built": lambda m: m.update(chunk=m["chunk"] // 2),
    "substeps-fewer-than-built": lambda m: m.update(substeps=m["substeps"] - 1),
}


@pytest.mark.parametrize("name", sorted(INCONSISTENT))
def test_manifest_inconsistent_with_its_library_is_refused(built, tmp_path, name):
    root, d = _copy(built, tmp_path)
    manifest = json.loads((d / MANIFEST_NAME).read_text())
    INCONSISTENT[name](manifest)
    (d / MANIFEST_NAME).write_text(json.dumps(manifest))
    verify_build(d, manifest["hash"])  # passes: only loading can tell
    expected = r"no valid generated library for robot 'hardening': .*(inconsistent|n = 4 for a robot of 3)"
    with pytest.raises(StaleLibraryError, match=expected):
        load_model(ROBOT, root=root, build=False)


def test_manifest_of_the_wrong_shape_is_rebuilt_not_up_to_date(built, tmp_path):
    root, d = _copy(built, tmp_path)
    manifest = json.loads((d / MANIFEST_NAME).read_text())
    del manifest["functions"]["chunk"]["outputs"]
    (d / MANIFEST_NAME).write_text(json.dumps(manifest))
    result = ensure_built(ROBOT, BuildOptions(), root)
    assert result.built, "a wrong-shape manifest must not count as up to date"
    assert result.manifest["functions"]["chunk"]["outputs"], "the rebuilt manifest is complete"
    q = np.array([-0.3, 0.8, 1.7])
    np.testing.assert_allclose(load_model(ROBOT, root=root, build=False).fk(q), _fk_reference(q), rtol=1e-14, atol=1e-15)


# ---- class 6: an unusable cache gets one line (or the fallback) -----------------------------------

def _cli(*args: str, env: dict | None = None, user: int | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "nullimpact.commands.cli", *args], capture_output=True, text=True, cwd=ROOT,
        env={**os.environ, **(env or {})}, user=user, timeout=300,
    )


def _robot_file(tmp_path: Path) -> Path:
    path = tmp_path / "robot.toml"
    path.write_text("name = 'hardening'\n" + "".join(
        f"[[links]]\nlength = {k.length}\ncom = {k.com}\nmass = {k.mass}\ninertia = {k.inertia}\n" for k in ROBOT.links))
    return path


@pytest.mark.parametrize("how", ["env", "root-option", "under-a-file"])
def test_cache_path_that_is_a_file_gives_one_line(tmp_path, how):
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("a regular file")
    robot = str(_robot_file(tmp_path))
    if how == "env":
        res = _cli("codegen", "--robot", robot, env={"NULLIMPACT_CACHE": str(blocker)})
        expected = f"cannot use the build cache NULLIMPACT_CACHE = {blocker}: {blocker} is a file, not a directory; unset NULLIMPACT_CACHE"
    elif how == "root-option":
        res = _cli("codegen", "--robot", robot, "--root", str(blocker))
        expected = f"cannot use the build cache --root = {blocker}: {blocker} is a file, not a directory; point --root"
    else:
        res = _cli("codegen", "--robot", robot, "--root", str(blocker / "sub" / "cache"))
        expected = f"{blocker} is a file, not a directory"
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert res.stderr.count("\n") == 1 and expected in res.stderr


@pytest.mark.skipif(not hasattr(os, "geteuid"), reason="POSIX permissions")
def test_read_only_cache_gives_one_line(tmp_path):
    # Root ignores permission bits: then the read-only directory is one of sysfs (writable by no one).
    if os.geteuid() == 0:
        cache = Path("/sys/fs")
        if not cache.is_dir():
            pytest.skip("needs sysfs for a directory that root cannot write")
    else:
        cache = tmp_path / "ro"
        cache.mkdir()
        cache.chmod(0o555)
    res = _cli("codegen", "--robot", str(_robot_file(tmp_path)), "--root", str(cache))
    assert res.returncode == 2 and "Traceback" not in res.stderr, res.stderr
    assert res.stderr.count("\n") == 1
    assert f"cannot use the build cache --root = {cache}: cannot write there (" in res.stderr
    assert "point --root at a writable directory" in res.stderr
    assert not list(cache.glob("ni_*")) and not list(cache.glob(".*lock"))


def test_unwritable_default_cache_falls_back_to_the_user_cache(tmp_path, monkeypatch, caplog):
    from nullimpact.build import cache as mf

    generated, user = tmp_path / "generated", tmp_path / "home" / ".cache" / "nullimpact"
    roots = [mf.CacheRoot(generated, "generated/", False, "make generated/ writable"),
             mf.CacheRoot(user, "user cache", False, mf.USER_CACHE_FIX)]
    read_only = "cannot write there (Read-only file system)"  # as on a read-only mount
    real = mf._write_problem
    monkeypatch.setattr(mf, "_write_problem", lambda p: read_only if p == generated else real(p))
    assert mf.writable_root(roots) == user and user.is_dir()
    assert f"build cache generated/ {generated} is unusable ({read_only}); building into {user}" in caplog.text
    monkeypatch.setattr(mf, "_write_problem", lambda p: read_only)
    expected = r"no usable build cache \(generated/ .*Read-only.*; user cache .*Read-only.*\); set NULLIMPACT_CACHE"
    with pytest.raises(BuildError, match=expected):
        mf.writable_root(roots)


# ---- class 7 (compiler part): a killed builder leaves no compiler running --------------------------

def _alive(pid: int) -> bool:
    """Running (a zombie nobody reaped yet counts as dead: it runs no code)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state != "Z"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="parent-death signal is Linux-only")
def test_kill_9_of_codegen_leaves_no_compiler_running(tmp_path):
    pids = tmp_path / "pids"
    # the compiler and a child of its own (as gcc has cc1 and as): both record their PID and sleep
    cc = _fake_cc(tmp_path, f"sleep 300 & echo $! >> {pids}; echo $$ >> {pids}; wait")
    builder = subprocess.Popen(
        [sys.executable, "-m", "nullimpact.commands.cli", "codegen", "--robot", str(_robot_file(tmp_path)),
         "--root", str(tmp_path / "cache"), "--cc", cc], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and (not pids.exists() or len(pids.read_text().split()) < 2):
        assert builder.poll() is None, "the builder ended before the compiler started"
        time.sleep(0.05)
    time.sleep(0.5)  # the library is two units compiled at once: let the second compiler start too
    children = [int(p) for p in pids.read_text().split()]
    assert len(children) >= 2 and all(_alive(p) for p in children)
    os.kill(builder.pid, signal.SIGKILL)
    builder.wait()
    children = [int(p) for p in pids.read_text().split()]  # any that started in between
    deadline = time.time() + 10  # the kernel signals at once; allow for a loaded machine
    while time.time() < deadline and any(_alive(p) for p in children):
        time.sleep(0.05)
    survivors = [p for p in children if _alive(p)]
    for p in survivors:  # do not leave them behind even when the test fails
        os.kill(p, signal.SIGKILL)
    assert not survivors, f"compiler processes {survivors} outlived the killed builder"


def test_source_hash_covers_subpackages_and_robot_descriptions(tmp_path):
    from nullimpact.build.key import sources_on_disk_digest

    tree = tmp_path / "symbolic"
    shutil.copytree(ROOT / "symbolic", tree, ignore=shutil.ignore_patterns("__pycache__"))
    base = sources_on_disk_digest(tree)
    assert base == sources_on_disk_digest(ROOT / "symbolic"), "the same files give the same hash"
    (tree / "models" / "panda").mkdir(parents=True, exist_ok=True)
    (tree / "models" / "extra").mkdir()
    (tree / "models" / "extra" / "__init__.py").write_text("X = 1\n")
    with_package = sources_on_disk_digest(tree)
    assert with_package != base, "a new subpackage module changes the hash"
    (tree / "models" / "panda" / "test-only.urdf").write_text("<robot name='panda'/>")
    with_urdf = sources_on_disk_digest(tree)
    assert with_urdf != with_package, "a robot description file changes the hash"
    (tree / "models" / "panda" / "test-only.urdf").write_text("<robot name='panda2'/>")
    assert sources_on_disk_digest(tree) != with_urdf, "so does editing it"
    (tree / "models" / "__pycache__").mkdir(exist_ok=True)
    (tree / "models" / "__pycache__" / "x.py").write_text("junk")
    (tree / "models" / "panda" / "test-only.urdf").write_text("<robot name='panda'/>")
    assert sources_on_disk_digest(tree) == with_urdf, "caches are not sources"

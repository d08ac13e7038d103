"""Broken builds and a damaged cache get a clear answer, never stale or corrupt code."""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from nullimpact import loader
from nullimpact.build.key import DEFAULT_FLAGS, BuildOptions, build_key, key_hash
from nullimpact.build.manifest import MANIFEST_NAME, prefix_for
from nullimpact.description.planar import Link, RobotSpec
from nullimpact.errors import BuildError
from nullimpact.loader import StaleLibraryError, load_model

pytestmark = pytest.mark.slow

# A small robot of its own so these builds never touch the default library.
ROBOT = RobotSpec("robustness", tuple(Link(0.3, 0.12, 2.0 + i, 0.02) for i in range(3)))
Q = np.array([0.3, 1.1, -0.7])


def _dir(root: Path, options: BuildOptions | None = None) -> Path:
    return root / prefix_for(key_hash(build_key(ROBOT, options or BuildOptions())))


@pytest.fixture(autouse=True)
def _fresh_loader_cache(monkeypatch):
    monkeypatch.setattr(loader, "_LOADED", {})


def test_missing_compiler_names_compiler_and_command(tmp_path):
    with pytest.raises(BuildError, match=r"C compiler '/nonexistent/bin/cc' not found \(command: /nonexistent/bin/cc --version"):
        load_model(ROBOT, options=BuildOptions(compiler="/nonexistent/bin/cc"), root=tmp_path)
    assert not any(tmp_path.glob("ni_*")), "a failed build must leave no library behind"


def test_missing_compiler_via_environment(tmp_path, monkeypatch):
    monkeypatch.setenv("NULLIMPACT_CC", "no-such-compiler-xyz")
    with pytest.raises(BuildError, match="no-such-compiler-xyz"):
        load_model(ROBOT, root=tmp_path)


def test_compile_error_reports_command_and_stderr(tmp_path):
    bad = BuildOptions(flags=DEFAULT_FLAGS + ("-fno-such-option-xyz",))
    with pytest.raises(BuildError) as err:
        load_model(ROBOT, options=bad, root=tmp_path)
    text = str(err.value)
    assert "compilation failed" in text and "command: gcc" in text
    assert "-fno-such-option-xyz" in text.split("stderr:")[1], "stderr must be quoted"
    assert not any(tmp_path.glob("ni_*")) and not any(tmp_path.glob(".tmp-*"))


@pytest.fixture(scope="module")
def built_root(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("cache")
    loader._LOADED.clear()
    load_model(ROBOT, root=root)
    return root


def _reference_M() -> np.ndarray:
    from nullimpact.oracle.numpy_reference import NumpyArm

    return NumpyArm(ROBOT).mass_matrix(Q)


@pytest.mark.parametrize("damage", ["truncate", "flip", "manifest_garbage", "manifest_missing", "manifest_other_hash"])
def test_damaged_build_is_detected_and_rebuilt(built_root, damage):
    d = _dir(built_root)
    manifest = json.loads((d / MANIFEST_NAME).read_text())
    lib = d / manifest["library"]
    # Damage a copy and rename it over the library: this process has the original mapped,
    # and rewriting a mapped file in place would crash it (SIGBUS), not test the loader.
    if damage in ("truncate", "flip"):
        data = bytearray(lib.read_bytes())
        if damage == "truncate":
            del data[len(data) // 2 :]
        else:
            data[len(data) // 2] ^= 0xFF
        tmp = lib.with_suffix(".damaged")
        tmp.write_bytes(bytes(data))
        os.replace(tmp, lib)
    elif damage == "manifest_garbage":
        (d / MANIFEST_NAME).write_text("{ not json")
    elif damage == "manifest_missing":
        (d / MANIFEST_NAME).unlink()
    else:
        manifest["hash"] = "0" * 64
        (d / MANIFEST_NAME).write_text(json.dumps(manifest))
    with pytest.raises(StaleLibraryError, match=r"no valid generated library for robot 'robustness'.*make codegen"):
        load_model(ROBOT, root=built_root, build=False)
    model = load_model(ROBOT, root=built_root)  # rebuilds
    np.testing.assert_allclose(model.mass_matrix(Q), _reference_M(), rtol=1e-12)
    fresh = json.loads((d / MANIFEST_NAME).read_text())
    assert fresh["hash"] == key_hash(build_key(ROBOT, BuildOptions()))


def _build_in_child(root: str) -> tuple[bool, list]:
    from nullimpact.symbolic.codegen import ensure_built

    res = ensure_built(ROBOT, BuildOptions(), Path(root))
    from nullimpact.loader import load_model as lm

    return res.built, lm(ROBOT, root=root).mass_matrix(Q).tolist()


def test_four_concurrent_builders_make_one_build(tmp_path):
    ctx = mp.get_context("spawn")
    with ctx.Pool(4) as pool:
        results = pool.map(_build_in_child, [str(tmp_path)] * 4)
    assert sum(built for built, _ in results) == 1, "exactly one process may build"
    for _, M in results:
        np.testing.assert_allclose(M, _reference_M(), rtol=1e-12)
    assert len(list(tmp_path.glob("ni_*"))) == 1 and not list(tmp_path.glob(".tmp-*"))


def test_killed_builder_does_not_block_the_next_build(tmp_path):
    code = (
        f"import sys; from pathlib import Path; sys.path[:0] = [{str(Path(__file__).parent)!r}];"
        "from nullimpact.symbolic.codegen import ensure_built; from test_build_robustness import ROBOT;"
        f"ensure_built(ROBOT, root=Path({str(tmp_path)!r}))"
    )
    child = subprocess.Popen([sys.executable, "-c", code])
    deadline = time.time() + 60
    while not list(tmp_path.glob(".tmp-*")) and time.time() < deadline and child.poll() is None:
        time.sleep(0.01)
    assert child.poll() is None, "the builder finished before it could be killed"
    os.kill(child.pid, signal.SIGKILL)
    child.wait()
    assert list(tmp_path.glob(".tmp-*")), "the killed builder should have left its temporary directory"
    assert not _dir(tmp_path).exists()
    model = load_model(ROBOT, root=tmp_path)
    np.testing.assert_allclose(model.mass_matrix(Q), _reference_M(), rtol=1e-12)
    assert not list(tmp_path.glob(".tmp-*")), "leftovers are swept by the next builder"


def test_abi_and_work_sizes_are_checked_at_load(built_root, monkeypatch):
    from nullimpact.build.library import Library, LibraryError

    d = _dir(built_root)
    manifest = json.loads((d / MANIFEST_NAME).read_text())
    bad = json.loads(json.dumps(manifest))
    bad["abi"]["int_size"] = 4
    with pytest.raises(LibraryError, match="casadi_int is 8 bytes"):
        Library(d, bad)
    bad = json.loads(json.dumps(manifest))
    bad["functions"]["mass_matrix"]["outputs"][0]["shape"] = [3, 2]
    with pytest.raises(LibraryError, match=r"mass_matrix output 'M': library has 3x3"):
        Library(d, bad)


def test_sources_edited_after_import_refuse_to_build(tmp_path, monkeypatch):
    from nullimpact.symbolic import codegen

    monkeypatch.setattr(codegen, "sources_on_disk_digest", lambda: "edited-on-disk")
    with pytest.raises(BuildError, match=r"sources in symbolic/ changed after this process loaded them"):
        codegen.ensure_built(ROBOT, root=tmp_path)
    assert not any(tmp_path.glob("ni_*"))

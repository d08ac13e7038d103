"""The build cache: keyed by every input, no rebuild when nothing changed, damage detected.

Builds go to private tmp roots (never generated/). Each build costs ~5 s, so the module makes
four: the base DDArm-II build, one with a heavier link 3, and the two rebuilds after damage.
Damaged libraries are written as new files (os.replace) rather than modified in place, so a
library this process may have mapped is never changed underneath it; the damaged copies live in
their own roots and are never loaded before the rebuild.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import nullimpact.loader
from nullimpact import StaleLibraryError, load_model
from nullimpact.build.key import BuildOptions, build_key, key_hash
from nullimpact.build.manifest import CorruptBuild, file_sha256, verify_build
from nullimpact.description.planar import DDARM_II, RobotSpec
from nullimpact.symbolic.codegen import ensure_built

SEED = 5
EXTRA_MASS = 1.0  # kg added to link 3


@pytest.fixture(autouse=True)
def fresh_model_cache(monkeypatch):
    """Each test starts with an empty in-process model cache."""
    monkeypatch.setattr(nullimpact.loader, "_LOADED", {})


@pytest.fixture(scope="module")
def root(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("cache")


@pytest.fixture(scope="module")
def base_build(root):
    """The first build of DDArm-II in an empty root."""
    return ensure_built(DDARM_II, BuildOptions(), root)


def heavier(spec: RobotSpec) -> RobotSpec:
    links = list(spec.links)
    links[2] = replace(links[2], mass=links[2].mass + EXTRA_MASS)
    return RobotSpec(name=spec.name, links=tuple(links))


def library_path(result_or_dir, manifest=None) -> Path:
    if manifest is None:
        return result_or_dir.directory / result_or_dir.manifest["library"]
    return Path(result_or_dir) / manifest["library"]


def test_unchanged_inputs_do_not_rebuild(root, base_build):
    assert base_build.built is True  # the root was empty
    lib = library_path(base_build)
    stat = lib.stat()
    again = ensure_built(DDARM_II, BuildOptions(), root)
    assert again.built is False
    assert again.directory == base_build.directory
    assert again.manifest == base_build.manifest
    assert lib.stat().st_mtime_ns == stat.st_mtime_ns
    assert lib.stat().st_ino == stat.st_ino  # not replaced by an identical copy either
    assert not list(root.glob(".tmp-*"))  # no leftovers of the build
    # the runtime finds the same build without building (build=False would raise otherwise)
    model = load_model(DDARM_II, root=root, build=False)
    assert model.library.directory == base_build.directory


def _com3_jacobian(spec: RobotSpec, q: np.ndarray) -> np.ndarray:
    """Jacobian of link 3's centre of mass, from the planar geometry (independent of CasADi)."""
    theta = np.cumsum(q)
    l1, l2, h3 = spec.links[0].length, spec.links[1].length, spec.links[2].com
    arms = [l1, l2, h3]
    J = np.zeros((2, spec.n))
    for j in range(3):
        for k in range(j, 3):
            J[:, j] += arms[k] * np.array([-np.sin(theta[k]), np.cos(theta[k])])
    return J


def test_changed_robot_parameter_gives_new_library(root, base_build):
    old_spec, new_spec = DDARM_II, heavier(DDARM_II)
    old_hash = key_hash(build_key(old_spec, BuildOptions()))
    new_hash = key_hash(build_key(new_spec, BuildOptions()))
    assert new_hash != old_hash
    old = load_model(old_spec, root=root, build=False)
    new = load_model(new_spec, root=root)  # builds it
    assert new.hash == new_hash and old.hash == old_hash
    assert new.library.directory != old.library.directory
    assert new.manifest["library"] != old.manifest["library"]
    assert new.manifest["prefix"] != old.manifest["prefix"]  # no C symbol clash in one process
    assert isinstance(new.robot, RobotSpec)
    assert new.robot.links[2].mass == pytest.approx(DDARM_II.links[2].mass + EXTRA_MASS)
    assert base_build.directory.is_dir()  # the old build is kept alongside
    rng = np.random.default_rng(SEED)
    for _ in range(20):
        q = rng.uniform(-np.pi, np.pi, 3)
        M_old, M_new = old.mass_matrix(q), new.mass_matrix(q)
        # M is affine in m_3: the change is exactly dm * Jc3^T Jc3 (link 3's COM Jacobian)
        Jc3 = _com3_jacobian(DDARM_II, q)
        expected = EXTRA_MASS * Jc3.T @ Jc3
        np.testing.assert_allclose(M_new - M_old, expected, rtol=0, atol=1e-13 * np.abs(M_new).max())
        assert np.abs(M_new - M_old).max() > 0.01  # a real difference (kg m^2)
        np.testing.assert_array_equal(old.fk(q), new.fk(q))  # kinematics unchanged
    # loading the old one again in the same process still gives the old values
    nullimpact.loader._LOADED.clear()
    again = load_model(old_spec, root=root, build=False)
    np.testing.assert_array_equal(again.mass_matrix(q), M_old)


def _damaged_copy(base_build, tmp_path: Path, damage) -> tuple[Path, Path, dict]:
    """Copy the base build into a fresh root and damage its library with `damage(bytes)`."""
    root = tmp_path / "root"
    directory = root / base_build.directory.name
    shutil.copytree(base_build.directory, directory)
    manifest = verify_build(directory, base_build.manifest["hash"])  # the copy is valid
    lib = library_path(directory, manifest)
    data = lib.read_bytes()
    tmp = lib.with_name(lib.name + ".damaged")
    tmp.write_bytes(damage(data))
    os.replace(tmp, lib)
    return root, directory, manifest


def _assert_rebuilt_and_correct(root, directory, manifest, model_ref, damaged_sha):
    with pytest.raises(StaleLibraryError) as info:
        load_model(DDARM_II, root=root, build=False)
    message = str(info.value)
    assert "DDArm-II" in message and "codegen" in message  # which robot, and how to fix it
    rebuilt = load_model(DDARM_II, root=root)
    assert rebuilt.library.directory == directory
    fresh = verify_build(directory, manifest["hash"])  # the new file verifies
    lib = library_path(directory, fresh)
    assert lib.stat().st_size == fresh["library_size"]
    assert file_sha256(lib) == fresh["library_sha256"] != damaged_sha
    assert not list(root.glob(".tmp-*"))
    rng = np.random.default_rng(SEED)
    for _ in range(10):
        q, qd = rng.uniform(-np.pi, np.pi, 3), rng.normal(size=3)
        # same source, compiler and flags: the rebuilt library computes the same numbers
        np.testing.assert_allclose(rebuilt.mass_matrix(q), model_ref.mass_matrix(q), rtol=1e-14, atol=0)
        np.testing.assert_allclose(rebuilt.bias(q, qd), model_ref.bias(q, qd), rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(rebuilt.fk(q), model_ref.fk(q), rtol=1e-14, atol=1e-16)
    return message


def test_truncated_library_is_detected_and_rebuilt(base_build, tmp_path, model):
    root, directory, manifest = _damaged_copy(base_build, tmp_path, lambda b: b[: len(b) // 2])
    with pytest.raises(CorruptBuild, match="truncated"):
        verify_build(directory, manifest["hash"])
    damaged_sha = file_sha256(library_path(directory, manifest))
    message = _assert_rebuilt_and_correct(root, directory, manifest, model, damaged_sha)
    assert "truncated" in message


def test_corrupted_library_is_detected_and_rebuilt(base_build, tmp_path, model):
    def flip(data: bytes) -> bytes:
        out = bytearray(data)
        middle = len(out) // 2
        for i in range(middle, middle + 64):
            out[i] ^= 0xFF
        return bytes(out)

    root, directory, manifest = _damaged_copy(base_build, tmp_path, flip)
    lib = library_path(directory, manifest)
    assert lib.stat().st_size == manifest["library_size"]  # same size: only the checksum can tell
    with pytest.raises(CorruptBuild, match="checksum"):
        verify_build(directory, manifest["hash"])
    message = _assert_rebuilt_and_correct(root, directory, manifest, model, file_sha256(lib))
    assert "checksum" in message


def test_parallel_lto_only_for_gcc_at_an_optimising_level_and_never_over_the_users_choice():
    """gcc gets -flto=auto (its partitions compile in parallel); clang, -O0 builds and a user's own
    -flto / -fno-lto keep exactly the flags they asked for."""
    from nullimpact.build.key import DEFAULT_FLAGS, PARALLEL_LTO_FLAG, compile_flags

    gcc = "gcc (Debian 12.2.0-14+deb12u1) 12.2.0"
    clang = "Debian clang version 14.0.6"
    default = BuildOptions()
    assert compile_flags(default, gcc) == (*DEFAULT_FLAGS, PARALLEL_LTO_FLAG)
    assert compile_flags(default, clang) == DEFAULT_FLAGS
    for flags in (("-O0", "-fPIC", "-shared"), (*DEFAULT_FLAGS, "-fno-lto"), (*DEFAULT_FLAGS, "-flto=4")):
        assert compile_flags(BuildOptions(flags=flags), gcc) == flags


def test_the_built_library_records_the_flags_it_was_compiled_with(base_build):
    from nullimpact.build.key import compile_flags, compiler_identity

    compiler = BuildOptions().resolved_compiler()
    assert base_build.manifest["compile_flags"] == list(compile_flags(BuildOptions(), compiler_identity(compiler)))

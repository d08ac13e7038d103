"""A spatial (Panda) unknown-wall sweep interrupted by Ctrl-C after its first chunk and resumed gives
the rows of a clean run, end to end through the command line.

The command runs in a subprocess (and spawns its worker), so the -O0 test library of `panda_build` is
handed over as the cache (`NULLIMPACT_CACHE`) plus a `sitecustomize` that makes the test build options
the default in every process (the CLI has no option for compiler flags); the test checks that nothing
was built besides it.
"""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from typing import Any

import pytest

from conftest import SPATIAL_TEST_OPTIONS
from nullimpact.studies.unknown_wall import SPATIAL_UNKNOWN_WALL_PARAMETERS

ROOT = Path(__file__).resolve().parents[2]
SAMPLES = 3


def _sweep_file(path: Path) -> Path:
    """The spatial unknown-wall study as a sweep file, one sample per chunk (the study's chunk is 25)."""
    lines = ['name = "unknown-wall"', "[base]", 'robot = "panda"', "[sweep]", 'sampling = "uniform"',
             f"samples = {SAMPLES}", "seed = 2026", "chunk = 1", "[sweep.parameters]"]
    lines += [f'"{k}" = {{min = {r["min"]}, max = {r["max"]}}}' for k, r in SPATIAL_UNKNOWN_WALL_PARAMETERS.items()]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def _env(tmp_path: Path, cache: Path) -> dict[str, str]:
    hook = tmp_path / "hook"
    hook.mkdir(exist_ok=True)
    o = SPATIAL_TEST_OPTIONS
    (hook / "sitecustomize.py").write_text(textwrap.dedent(f"""\
        import nullimpact.build.key as key
        key.BuildOptions.__init__.__defaults__ = ({o.substeps!r}, {o.chunk!r}, {o.compiler!r}, {o.flags!r}, {o.stable_exact!r})
        """), encoding="utf-8")
    env = dict(os.environ, NULLIMPACT_CACHE=str(cache), PYTHONPATH=os.pathsep.join(filter(None, [str(hook),
               os.environ.get("PYTHONPATH")])))
    return env


def _command(config: Path, out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "nullimpact.commands.cli", "sweep", "--config", str(config), "--workers", "1",
            "--out", str(out), "--format", "csv", "--no-progress", *extra]


def _rows(out: Path) -> list[dict[str, Any]]:
    with open(out / "runs.csv", newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


@pytest.mark.slow
def test_interrupted_panda_sweep_resumes_to_the_clean_rows(tmp_path: Path, panda_build: Any) -> None:
    _, result = panda_build
    cache = result.directory.parent
    builds_before = sorted(p.name for p in cache.iterdir() if p.name.startswith("ni_"))
    env = _env(tmp_path, cache)
    config = _sweep_file(tmp_path / "sweep.toml")

    clean = tmp_path / "clean"
    done = subprocess.run(_command(config, clean), cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr

    cut = tmp_path / "cut"
    proc = subprocess.Popen(_command(config, cut), cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    deadline = time.monotonic() + 600
    while not list((cut / "chunks").glob("chunk-*.csv")) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, "the sweep ended before its first chunk could be interrupted"
    os.killpg(proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C: the whole process group
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    kept = sorted((cut / "chunks").glob("chunk-*.csv"))
    assert 1 <= len(kept) < SAMPLES, f"interrupted after {len(kept)} of {SAMPLES} chunks: nothing left to resume"
    assert not (cut / "runs.csv").exists()

    resumed = subprocess.run(_command(config, cut, "--resume"), cwd=ROOT, env=env, capture_output=True, text=True,
                             timeout=900)
    assert resumed.returncode == 0, resumed.stderr

    a, b = _rows(clean), _rows(cut)
    assert len(a) == SAMPLES * 4 and len(b) == len(a)
    assert list(a[0]) == list(b[0])  # same columns, same order
    for x, y in zip(a, b, strict=True):
        assert x == y  # no timing columns: every field must agree
    assert sorted(p.name for p in cache.iterdir() if p.name.startswith("ni_")) == builds_before  # nothing rebuilt

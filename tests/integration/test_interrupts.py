"""Killed and interrupted processes (issue 9, items 3, 7 and 12): a run's files are
replaced as a set, pool workers never outlive a killed parent, and repeated Ctrl-C
stays quiet. Real processes, real signals; PIDs checked with psutil afterwards."""

from __future__ import annotations

import json
import os
import signal
import stat
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import psutil
import pytest

from nullimpact.reports.outputs import OWNER_MARKER, clean_leftovers, prepare_out_dir

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
CLI = [sys.executable, "-m", "nullimpact.commands.cli"]
SET = ("summary.json", "trajectory.csv", "run.png")

WRITER = textwrap.dedent("""
    import os, sys
    from pathlib import Path
    from nullimpact.reports import outputs

    out, kill_at = Path(sys.argv[1]), int(sys.argv[2])
    def write_set(tag, figure=True):
        with outputs.file_set(out, {names!r}, marker="summary.json") as staging:
            for name in {names!r}:
                if name != "run.png" or figure:
                    outputs.write_text(staging / name, tag)
    write_set("old")
    calls = [0]
    real = os.replace
    def replace(a, b):
        calls[0] += 1
        if calls[0] == kill_at:
            os._exit(9)  # kill -9: no handler, no cleanup runs
        real(a, b)
    os.replace = replace
    write_set("new", figure=False)  # the new set has no figure: the old one must go with it
""").format(names=SET)


def _contents(out: Path) -> dict[str, str]:
    return {p.name: p.read_text() for p in out.iterdir() if p.name in SET}


def test_a_file_set_killed_at_any_rename_is_never_mixed_after_the_next_start(tmp_path):
    outcomes = set()
    for kill_at in range(1, 20):
        out = tmp_path / f"k{kill_at}"
        proc = subprocess.run([sys.executable, "-c", WRITER, str(out), str(kill_at)], cwd=ROOT,
                              capture_output=True, text=True)
        killed = proc.returncode == 9
        seen = _contents(out)
        if "summary.json" in seen:  # the marker present: the files beside it are of its run
            tag = seen["summary.json"]
            assert set(seen.values()) == {tag}, (kill_at, seen)
            assert ("run.png" in seen) == (tag == "old"), (kill_at, seen)
        prepare_out_dir(out, set(SET), force=False)  # the next start
        after = _contents(out)
        assert after in ({n: "old" for n in SET}, {"summary.json": "new", "trajectory.csv": "new"}), (kill_at, after)
        assert sorted(p.name for p in out.iterdir() if p.name != OWNER_MARKER) == sorted(after), "no leftovers"
        outcomes.add(after["summary.json"])
        if not killed:
            break
    assert outcomes == {"old", "new"}, "kills landed both before and after the commit point"


def test_leftovers_of_a_live_writer_are_kept(tmp_path):
    mine = tmp_path / f".summary.json.{os.getpid()}.abc123.tmp"
    dead = tmp_path / ".summary.json.999999999.abc123.tmp"  # above pid_max: no such process
    mine.write_text("")
    dead.write_text("")
    assert clean_leftovers(tmp_path) == [f"removed {dead.name}"]
    assert mine.exists() and not dead.exists()


def _run_cli(args, umask=0o022, **kw):
    return subprocess.Popen(CLI + args, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            umask=umask, **kw)


def test_run_force_killed_while_writing_keeps_the_old_set_and_the_next_start_cleans(tmp_path):
    out = tmp_path / "run"
    first = _run_cli(["run", "--alpha", "30", "--duration", "0.5", "--out", str(out)], umask=0o027)
    assert first.wait(timeout=300) == 0, first.communicate()
    modes = {p.name: stat.S_IMODE(p.stat().st_mode) for p in out.iterdir() if p.name != OWNER_MARKER}
    assert modes == {n: 0o640 for n in SET}, "files follow the umask (0666 & ~027), not mkstemp's 0600"
    old = json.loads((out / "summary.json").read_text())

    second = _run_cli(["run", "--force", "--alpha", "0", "--duration", "0.5", "--out", str(out)])
    deadline = time.time() + 300
    while not list(out.glob(".staging-*")) and time.time() < deadline and second.poll() is None:
        time.sleep(0.005)
    second.kill()
    second.wait()
    summary = json.loads((out / "summary.json").read_text())
    if list(out.glob(".staging-*/.complete")):
        pytest.skip("the kill landed inside the commit (covered by the file-set test)")
    assert summary == old, "killed before its commit: the old run is untouched"
    q_start = [float(x) for x in (out / "trajectory.csv").read_text().splitlines()[1].split(",")[1:4]]
    assert q_start == pytest.approx(old["q0"], rel=1e-9), "the trajectory beside it is the old run's (its q0)"

    third = _run_cli(["run", "--force", "--alpha", "0", "--duration", "0.5", "--out", str(out)])
    assert third.wait(timeout=300) == 0, third.communicate()
    assert sorted(p.name for p in out.iterdir() if p.name != OWNER_MARKER) == sorted(SET), "the staging leftovers are gone"
    assert json.loads((out / "summary.json").read_text())["alpha_deg"] == 0.0


SWEEP = """
[base]
q0 = "paper"
[base.timing]
duration = 1.5
[sweep]
sampling = "uniform"
samples = 400
chunk = 4
[sweep.parameters]
"trajectory.alpha_deg" = {min = -30.0, max = 30.0}
"""


def _descendants(proc: subprocess.Popen, at_least: int, timeout: float = 120) -> list[psutil.Process]:
    parent = psutil.Process(proc.pid)
    deadline = time.time() + timeout
    while time.time() < deadline:
        kids = parent.children(recursive=True)
        if len(kids) >= at_least:
            return kids
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    raise AssertionError(f"only {len(parent.children(recursive=True))} child processes after {timeout} s")


def _gone(procs: list[psutil.Process], timeout: float = 15) -> list[psutil.Process]:
    """Those of `procs` still alive after `timeout` s (a zombie has exited: counts as gone)."""
    deadline = time.time() + timeout
    alive = procs
    while alive and time.time() < deadline:
        alive = [p for p in alive if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]
        time.sleep(0.1)
    return alive


def _sweep(tmp_path: Path, workers: int = 2) -> subprocess.Popen:
    cfg = tmp_path / "sweep.toml"
    cfg.write_text(SWEEP)
    return _run_cli(["sweep", "--config", str(cfg), "--workers", str(workers), "--out", str(tmp_path / "out"),
                     "--no-progress"], start_new_session=True)


def test_kill_9_of_a_sweep_takes_its_workers_and_resource_tracker_with_it(tmp_path):
    proc = _sweep(tmp_path)
    kids = _descendants(proc, at_least=3)  # two workers and the resource tracker
    while not list((tmp_path / "out" / "chunks").glob("chunk-*.csv")) and proc.poll() is None:
        time.sleep(0.05)  # workers busy simulating, not starting up
    kids = psutil.Process(proc.pid).children(recursive=True)
    assert len(kids) >= 3
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    alive = _gone(kids)
    for p in alive:
        p.kill()
    assert not alive, f"outlived the parent: {[(p.pid, p.cmdline()[-2:]) for p in alive]}"


ORPHAN = textwrap.dedent("""
    import os, subprocess, sys, time
    child = subprocess.Popen([sys.executable, "-c",
        "import os, time; from nullimpact.sweeps.pool import _die_with_parent; "
        "_die_with_parent(os.getppid(), use_prctl=False); print(os.getpid(), flush=True); time.sleep(600)"],
        stdout=subprocess.PIPE, text=True)
    print(child.stdout.readline().strip(), flush=True)
    time.sleep(600)
""")


def test_without_prctl_the_watchdog_ends_an_orphaned_worker():
    parent = subprocess.Popen([sys.executable, "-c", ORPHAN], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    assert parent.stdout is not None
    worker = psutil.Process(int(parent.stdout.readline()))
    parent.kill()
    parent.wait()
    alive = _gone([worker], timeout=10)  # the watchdog polls every 0.5 s
    for p in alive:
        p.kill()
    assert not alive


@pytest.mark.parametrize("when", ["starting", "running"])
def test_three_ctrl_c_are_as_quiet_as_one(tmp_path, when):
    proc = _sweep(tmp_path)
    kids = _descendants(proc, at_least=2)
    if when == "running":
        while not list((tmp_path / "out" / "chunks").glob("chunk-*.csv")) and proc.poll() is None:
            time.sleep(0.05)
        kids = psutil.Process(proc.pid).children(recursive=True)
    for _ in range(3):  # as a terminal does: to the whole foreground process group
        try:
            os.killpg(proc.pid, signal.SIGINT)
        except ProcessLookupError:
            break
        time.sleep(0.3)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("nullimpact sweep: interrupted"), err
    assert not _gone(kids), "workers stopped with the parent"

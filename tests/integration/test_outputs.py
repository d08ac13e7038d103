"""Result files are complete or absent, and an interrupted study keeps what finished."""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from nullimpact.errors import interrupt_behind
from nullimpact.reports.outputs import OutputDirError, OutputWriteError, atomic_write, prepare_out_dir, write_json

ROOT = Path(__file__).resolve().parents[2]


def test_interrupted_write_keeps_the_previous_file(tmp_path):
    path = tmp_path / "summary.json"
    write_json(path, {"run": 1})

    def half_then_ctrl_c(fh):
        fh.write('{"run": 2, "episodes": [')
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic_write(path, half_then_ctrl_c)
    assert json.loads(path.read_text()) == {"run": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["summary.json"], "no temporary file is left behind"


def test_disk_full_is_a_clear_error_and_keeps_the_previous_file(tmp_path):
    path = tmp_path / "summary.json"
    write_json(path, {"run": 1})

    def disk_full(fh):
        fh.write('{"run": 2')
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    with pytest.raises(OutputWriteError, match=r"cannot write .*summary\.json: No space left on device"):
        atomic_write(path, disk_full)
    assert json.loads(path.read_text()) == {"run": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["summary.json"]


def test_interrupted_first_write_leaves_no_file(tmp_path):
    def boom(fh):
        fh.write("t,q1\n0,")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic_write(tmp_path / "trajectory.csv", boom)
    assert list(tmp_path.iterdir()) == []


def test_nan_is_refused_in_json(tmp_path):
    with pytest.raises(ValueError):
        write_json(tmp_path / "s.json", {"peak": float("nan")})
    assert list(tmp_path.iterdir()) == []


def test_output_dir_with_other_files_needs_force(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(OutputDirError, match=r"already holds other files \(notes\.txt\); .*--force"):
        prepare_out_dir(tmp_path, {"summary.json"}, force=False)
    prepare_out_dir(tmp_path, {"summary.json"}, force=True)
    assert (tmp_path / "notes.txt").read_text() == "mine", "--force never deletes anything"
    own = prepare_out_dir(tmp_path / "own", {"summary.json"}, force=False)
    (own / "summary.json").write_text("{}")
    prepare_out_dir(own, {"summary.json"}, force=False)  # our own previous result: fine


def test_a_same_named_file_of_the_user_is_not_overwritten_without_force(tmp_path):
    """`run` into a directory where the user keeps a trajectory.csv of their own: the name is one
    run writes, but no marker says nullimpact wrote it, so it is refused, naming the file."""
    out = tmp_path / "mine"
    out.mkdir()
    (out / "trajectory.csv").write_text("t,q\n0,1\n")
    proc = subprocess.run([sys.executable, "-m", "nullimpact.commands.cli", "run", "--out", str(out), "--no-plot",
                           "--duration", "0.05"], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "holds trajectory.csv, which nullimpact did not write" in proc.stderr
    assert (out / "trajectory.csv").read_text() == "t,q\n0,1\n"
    again = [sys.executable, "-m", "nullimpact.commands.cli", "run", "--out", str(tmp_path / "ours"), "--no-plot",
             "--duration", "0.05"]
    for _ in range(2):  # a directory the same command wrote before is rewritten without --force
        proc = subprocess.run(again, capture_output=True, text=True, cwd=ROOT)
        assert proc.returncode == 0, proc.stderr


def test_force_adopts_the_overwritten_files_only(tmp_path):
    (tmp_path / "summary.json").write_text("{}")
    (tmp_path / "notes.txt").write_text("mine")
    prepare_out_dir(tmp_path, {"summary.json"}, force=True)
    with pytest.raises(OutputDirError, match=r"other files \(notes\.txt\)"):
        prepare_out_dir(tmp_path, {"summary.json"}, force=False)
    (tmp_path / "notes.txt").unlink()
    prepare_out_dir(tmp_path, {"summary.json"}, force=False)  # summary.json was overwritten: it is ours now


def test_cli_refuses_foreign_output_dir(tmp_path):
    (tmp_path / "thesis.tex").write_text("precious")
    proc = subprocess.run([sys.executable, "-m", "nullimpact.commands.cli", "run", "--out", str(tmp_path), "--no-plot"],
                          capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 2 and "already holds other files (thesis.tex)" in proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["thesis.tex"]


def test_ctrl_c_during_reproduce_keeps_finished_runs(tmp_path):
    cfg = tmp_path / "long.toml"
    cfg.write_text("[timing]\nduration = 30.0\n[limits]\nmax_condition = 1e12\nmax_joint_speed = 1e6\n")
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "nullimpact.commands.cli", "reproduce", "--config", str(cfg), "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    deadline = time.time() + 120
    while not (out / "summary.json").exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.02)
    assert proc.poll() is None, f"reproduce ended before it could be interrupted: {proc.communicate()}"
    os.kill(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    lines = [line for line in err.strip().splitlines() if line]
    assert len(lines) == 1 and "interrupted: stopped after" in lines[0], err
    kept = json.loads((out / "summary.json").read_text())
    assert isinstance(kept, list) and 1 <= len(kept) < 16
    assert all(r["status"] in ("ok", "diverged", "singular") and "episodes" in r for r in kept)
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]


class _InterruptingArray:
    """A solver output whose conversion to numpy is hit by a Ctrl-C halfway, as CasADi's DM can be."""

    def __init__(self, values):
        self.values, self.converted = np.asarray(values, float), False

    def __array__(self, dtype=None, copy=None):
        os.kill(os.getpid(), signal.SIGINT)  # delivered now: Python runs handlers between bytecodes
        out = self.values.copy()
        self.converted = True
        return out


class _FakeSolver:
    def __init__(self):
        self.x, self.g = _InterruptingArray([0.1, 0.2, 0.3]), _InterruptingArray([0.0, 0.0])

    def __call__(self, **_):
        return {"x": self.x, "g": self.g}

    def stats(self):
        return {"success": True}


def test_ctrl_c_in_the_solver_output_conversion_waits_until_it_returns():
    # CASE: CI saw a Ctrl-C land inside CasADi's DM.__array__, which re-raised it as a SystemError.
    from nullimpact.experiment.initial import _solve

    solver = _FakeSolver()
    with pytest.raises(KeyboardInterrupt):
        _solve(solver, np.zeros(3), np.zeros(4))
    assert solver.x.converted and solver.g.converted, "the interrupt was raised inside the conversion"


def _interrupted_in_c():
    """What CasADi raises when Ctrl-C lands inside one of its wrappers."""
    try:
        raise KeyboardInterrupt
    except KeyboardInterrupt as exc:
        raise SystemError("<method 'get' of 'dict' objects> returned a result with an exception set") from exc


def test_interrupt_behind_finds_ctrl_c_through_causes_and_contexts():
    with pytest.raises(SystemError) as caught:
        _interrupted_in_c()
    assert isinstance(interrupt_behind(caught.value), KeyboardInterrupt)
    plain = KeyboardInterrupt("stopped")
    assert interrupt_behind(plain) is plain
    try:
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt:
            raise RuntimeError("during handling")  # noqa: B904 (implicit chaining, __context__ only, is the case under test)
    except RuntimeError as exc:
        assert isinstance(interrupt_behind(exc), KeyboardInterrupt)
    looped = ValueError("a")
    looped.__context__ = TypeError("b")
    looped.__context__.__context__ = looped
    assert interrupt_behind(looped) is None


def test_an_interrupt_re_raised_by_casadi_still_exits_130_with_one_line(monkeypatch, capsys):
    from nullimpact.commands import cli

    monkeypatch.setattr(cli, "_cmd_reproduce", lambda args: _interrupted_in_c())
    previous = signal.getsignal(signal.SIGINT)
    try:
        assert cli.main(["reproduce", "--out", "unused"]) == 130
    finally:
        signal.signal(signal.SIGINT, previous)  # main() ignores later Ctrl-Cs; pytest's must come back
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert err == ["nullimpact reproduce: interrupted"]


def test_reproduce_keeps_finished_runs_when_casadi_re_raises_the_interrupt(tmp_path, monkeypatch):
    from nullimpact.studies import paper as rep

    def grid(base, progress):
        progress(object())  # a finished run, as far as the study's bookkeeping can tell
        _interrupted_in_c()

    monkeypatch.setattr(rep, "run_summary", lambda result: {"status": "ok", "episodes": []})
    monkeypatch.setattr(rep, "run_grid", grid)
    with pytest.raises(KeyboardInterrupt, match="stopped after 1 of"):
        rep.reproduce(tmp_path / "out")
    assert json.loads((tmp_path / "out" / "summary.json").read_text()) == [{"status": "ok", "episodes": []}]


def test_other_errors_are_not_taken_for_interrupts(monkeypatch):
    from nullimpact.commands import cli

    def broken(args):
        raise SystemError("a real bug")

    monkeypatch.setattr(cli, "_cmd_reproduce", broken)
    with pytest.raises(SystemError, match="a real bug"):
        cli.main(["reproduce", "--out", "unused"])

"""`bench` checks its output path and robot list before any timing, and never writes a NaN."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from nullimpact.bench import planar
from nullimpact.commands import cli

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("args, match", [
    (["--json", "{tmp}"], r"--json = '.*' is a directory"),
    (["--json", "{tmp}/sub/"], r"--json = '.*sub/' is a directory"),
    (["--robots", "5,8,5"], r"--robots = '5,8,5': 5 is listed twice"),
    (["--robots", "5,,8"], r"--robots = '5,,8': expected comma-separated link counts"),
])
def test_bad_output_or_robots_are_refused_before_any_timing(tmp_path, args, match):
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "nullimpact.commands.cli", "bench", *args],
                          capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert time.perf_counter() - start < 30
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    import re
    assert re.search(match, proc.stderr), proc.stderr


def test_one_size_gives_no_exponent_and_no_nan_in_the_json(tmp_path, monkeypatch, capsys):
    assert planar.period_exponent([{"n": 5, "period_us": 9.0}]) is None
    assert planar.period_exponent([{"n": 5, "period_us": 9.0}, {"n": 5, "period_us": 9.5}]) is None

    def fake_bench(rounds, duration, robots):
        return {"period_exponent": planar.period_exponent([{"n": robots[0], "period_us": 9.0}]),
                "speedup_numpy": float("inf"), "rows": [{"ratio": float("nan")}]}

    monkeypatch.setattr(planar, "run_bench", fake_bench)
    out = tmp_path / "bench.json"
    assert cli.main(["bench", "--robots", "5", "--json", str(out)]) == 0
    record = json.loads(out.read_text(encoding="utf-8"))  # strict JSON: NaN would not parse back as null
    assert record["period_exponent"] is None and record["speedup_numpy"] is None and record["rows"] == [{"ratio": None}]
    assert any("speedup_numpy" in note for note in record["notes"])
    assert "no period_exponent fit" in capsys.readouterr().err


def test_format_bench_shows_a_missing_target_value():
    assert planar._target(None, "<=", 2.0) == {"target": "<= 2", "value": None, "met": None}

"""Every text file is UTF-8 and every message reaches the terminal whatever the locale.

Under LC_ALL=C with UTF-8 mode off (PYTHONUTF8=0), Python's default text encoding is ASCII:
a file opened without an encoding, or a print of α, ×, — to stdout, would raise
UnicodeEncodeError after the work is done. The CLI is run in a subprocess with that locale.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def c_locale() -> dict[str, str]:
    env = {k: x for k, x in os.environ.items() if k not in ("PYTHONIOENCODING", "LANG", "LANGUAGE")}
    return {**env, "LC_ALL": "C", "PYTHONUTF8": "0"}


def cli(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "nullimpact.commands.cli", *args], capture_output=True,
                          cwd=cwd, env=c_locale(), timeout=600)


def test_the_locale_is_really_ascii():
    proc = subprocess.run([sys.executable, "-c", "import locale, sys; print(locale.getpreferredencoding(False), sys.stdout.encoding)"],
                          capture_output=True, text=True, env=c_locale())
    assert "utf" not in proc.stdout.lower(), proc.stdout


def test_a_sweep_writes_its_utf8_summary_under_the_c_locale(tmp_path):
    sweep = tmp_path / "small.toml"
    sweep.write_text('name = "ascii-locale"\n[base]\nq0 = "paper"\n[base.timing]\nduration = 0.6\n'
                     '[sweep]\nsampling = "uniform"\nsamples = 2\nstrategies = ["none", "velocity+force"]\n'
                     '[sweep.parameters]\n"trajectory.alpha_deg" = {min = 0.0, max = 30.0}\n', encoding="utf-8")
    proc = cli("sweep", "--config", str(sweep), "--out", str(tmp_path / "out"), "--workers", "1", "--no-progress",
               "--format", "csv")
    assert proc.returncode == 0, proc.stderr.decode(errors="replace")
    assert b"Traceback" not in proc.stderr
    summary = (tmp_path / "out" / "summary.md").read_text(encoding="utf-8")
    assert "×" in summary


def test_a_message_with_non_ascii_reaches_stderr_under_the_c_locale(tmp_path):
    missing = tmp_path / "szenario-α.toml"
    proc = cli("run", "--config", str(missing), "--out", str(tmp_path / "out"))
    assert proc.returncode == 2 and b"Traceback" not in proc.stderr
    assert proc.stderr.count(b"\n") == 1


def test_reproduce_prints_and_writes_alpha_under_the_c_locale(tmp_path):
    cfg = tmp_path / "short.toml"
    cfg.write_text("[timing]\nduration = 0.3\n", encoding="utf-8")
    proc = cli("reproduce", "--config", str(cfg), "--out", str(tmp_path / "out"))
    assert proc.returncode == 0, proc.stderr.decode(errors="replace")
    assert b"\\u03b1" in proc.stdout or "α".encode() in proc.stdout  # escaped on an ASCII terminal
    assert "α" in (tmp_path / "out" / "report.md").read_text(encoding="utf-8")

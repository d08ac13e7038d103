"""`--scheduler` at an address that accepts connections and never answers: one line within ~20 s.

distributed bounds its TCP connect, not the wait for the scheduler's reply; the sweep must not hang."""

from __future__ import annotations

import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def silent_server():
    """A TCP port whose listener accepts every connection and never sends a byte."""
    pytest.importorskip("distributed")
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(16)
    held: list[socket.socket] = []
    stop = threading.Event()

    def accept() -> None:
        server.settimeout(0.2)
        while not stop.is_set():
            try:
                held.append(server.accept()[0])
            except OSError:
                continue

    thread = threading.Thread(target=accept, daemon=True)
    thread.start()
    yield f"tcp://127.0.0.1:{server.getsockname()[1]}"
    stop.set()
    thread.join(2)
    for conn in held:
        conn.close()
    server.close()


def test_a_scheduler_that_never_answers_is_reported_in_one_line(tmp_path, silent_server):
    start = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "nullimpact.commands.cli", "study", "unknown-wall", "--samples", "2",
                           "--out", str(tmp_path / "out"), "--scheduler", silent_server, "--no-progress"],
                          capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert time.monotonic() - start < 25
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "no answer within 10 s" in proc.stderr and silent_server in proc.stderr

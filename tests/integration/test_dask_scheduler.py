"""`--scheduler` at an address that is not a usable Dask scheduler: one that accepts and never
answers, one that answers HTTP or garbage bytes that read as an exabyte frame length, or a `tls://`
address without a TLS context: one line and exit 2, quickly (distributed bounds its TCP connect,
not the wait for the scheduler's reply; the sweep must not hang)."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _serve(reply: bytes) -> Iterator[str]:
    """A TCP listener that sends `reply` (maybe nothing) to every connection, then keeps it open."""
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
                conn = server.accept()[0]
            except OSError:
                continue
            held.append(conn)
            try:
                if reply:
                    conn.sendall(reply)
            except OSError:
                pass

    thread = threading.Thread(target=accept, daemon=True)
    thread.start()
    yield f"tcp://127.0.0.1:{server.getsockname()[1]}"
    stop.set()
    thread.join(2)
    for conn in held:
        conn.close()
    server.close()


@pytest.fixture
def silent_server() -> Iterator[str]:
    yield from _serve(b"")


@pytest.fixture
def http_server() -> Iterator[str]:
    yield from _serve(b"HTTP/1.1 200 OK\r\n\r\n")


@pytest.fixture
def huge_length_server() -> Iterator[str]:
    yield from _serve(b"\xff" * 8)


def _study(tmp_path: Path, address: str) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("DASK_DISTRIBUTED__COMM__TLS")}
    start = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "nullimpact.commands.cli", "study", "unknown-wall", "--samples", "2",
                           "--out", str(tmp_path / "out"), "--scheduler", address, "--no-progress"],
                          capture_output=True, text=True, cwd=ROOT, timeout=60, env=env)
    assert time.monotonic() - start < 25
    return proc


def test_http_reply_is_one_line(tmp_path: Path, http_server: str) -> None:
    proc = _study(tmp_path, http_server)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "cannot reach the Dask scheduler at" in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr


def test_huge_length_prefix_is_one_line(tmp_path: Path, huge_length_server: str) -> None:
    proc = _study(tmp_path, huge_length_server)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and huge_length_server in proc.stderr, proc.stderr
    assert "EiB" not in proc.stderr and "Traceback" not in proc.stderr


def test_tls_without_context_is_refused(tmp_path: Path, http_server: str) -> None:
    proc = _study(tmp_path, http_server.replace("tcp://", "tls://"))
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "needs a TLS security context" in proc.stderr, proc.stderr
    assert "DASK_DISTRIBUTED__COMM__TLS__CA_FILE" in proc.stderr


def test_a_scheduler_that_never_answers_is_reported_in_one_line(tmp_path: Path, silent_server: str) -> None:
    proc = _study(tmp_path, silent_server)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "no answer within 10 s" in proc.stderr and silent_server in proc.stderr

"""Run a build tool (the C compiler, the load check) as a child that cannot outlive us.

`kill -9` of the parent must not leave gcc running. Two guards, both needed:
- the child gets a parent-death signal (Linux `prctl(PR_SET_PDEATHSIG, SIGKILL)`), so the
  direct child dies with this thread;
- the child leads a new process group, and a tiny watchdog process holds a pipe from us: when we
  die the pipe closes and the watchdog kills the whole group (gcc's own children cc1, as, ld,
  which the death signal does not reach because it is not inherited across fork).
Output is captured as bytes and decoded leniently: a tool printing non-UTF-8 is not a crash.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass

_PR_SET_PDEATHSIG = 1
_LIBC = ctypes.CDLL(None, use_errno=True) if sys.platform.startswith("linux") else None

WATCHDOG = (
    "import os, sys\n"
    "sys.stdin.buffer.read()\n"  # returns when our end of the pipe closes: we exited or were killed
    "try: os.killpg(int(sys.argv[1]), 9)\n"
    "except OSError: pass\n"
)
"""The watchdog (Python: `sh`'s `kill` cannot signal a group portably); -S -I: starts in ~20 ms."""


@dataclass(frozen=True)
class Finished:
    returncode: int
    stdout: str
    stderr: str


def arm_parent_death_signal() -> bool:
    """Ask the kernel to SIGKILL this process when its parent dies (Linux); False elsewhere."""
    if _LIBC is None:
        return False
    try:
        return _LIBC.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _die_with_parent(parent: int) -> None:
    """Runs in the child between fork and exec."""
    os.setpgid(0, 0)  # lead a new group, so the watchdog can kill gcc's children too
    arm_parent_death_signal()
    if os.getppid() != parent:  # the parent died before prctl took effect
        os.kill(os.getpid(), signal.SIGKILL)


def run_tied(cmd: Sequence[str], *, timeout: float, env: dict[str, str] | None = None) -> Finished:
    """Run `cmd` to completion, tied to this process; raise OSError or TimeoutExpired like `run`."""
    parent = os.getpid()
    posix = os.name == "posix"
    child = subprocess.Popen(
        list(cmd),
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=env,
        preexec_fn=(lambda: _die_with_parent(parent)) if posix else None,
    )
    watchdog = None
    if posix:
        watchdog = subprocess.Popen(
            [sys.executable, "-S", "-I", "-c", WATCHDOG, str(child.pid)],
            stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            start_new_session=True,  # a Ctrl-C to our group must not fire it early
        )
    try:
        out, err = child.communicate(timeout=timeout)
    except BaseException:  # timeout, Ctrl-C: take the whole group down with us
        if posix:
            try:
                os.killpg(child.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        else:
            child.kill()
        child.wait()
        raise
    finally:
        if watchdog is not None:  # done: stop the watchdog without letting it fire
            watchdog.kill()
            watchdog.wait()
            assert watchdog.stdin is not None  # opened with stdin=PIPE
            watchdog.stdin.close()
    return Finished(child.returncode, out.decode(errors="replace"), err.decode(errors="replace"))

"""Atomic result files: write to a temporary sibling, fsync, then rename.

An interrupted write leaves the previous complete file or none, never half a file.
A set of files that belong together (one run's summary, trajectory and figure) is
written into a staging directory first and committed by `commit_file_set`, so a
killed process never leaves a new file beside an old one that the next start does
not repair. Temporary names carry the writer's PID: `clean_leftovers` removes the
ones whose writer is gone.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import tempfile
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

from nullimpact.errors import NullimpactError
from nullimpact.paths import path_length_problem, read_regular_bytes, shown_path, write_error


class OutputDirError(NullimpactError):
    """The output directory cannot be used: it holds other files (and no --force), or cannot be written."""


class OutputWriteError(NullimpactError):
    """A result file could not be written (disk full, permissions); the previous file is intact."""


STAGING_PREFIX = ".staging-"
COMPLETE = ".complete"
"""Marker written last into a staging directory: its file set is whole and may be committed."""

PROBE_PREFIX = ".write-probe-"
_LEFTOVER = re.compile(r"^\.(?:.+\.(?P<pid>\d+)\.[^.]+\.tmp|(?:staging|write-probe)-(?P<pid2>\d+)-.+)$")


def _umask() -> int:
    """The process umask, read without changing it where /proc allows."""
    try:
        for line in Path("/proc/self/status").read_text(encoding="utf-8", errors="replace").splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def ensure_writable_dir(path: Path) -> Path:
    """Create `path` if needed and prove that files can be created in it."""
    path = Path(path)
    problem = path_length_problem(path)
    if problem:
        raise OutputDirError(f"output directory (--out) {shown_path(path)}: {problem}")
    if path.exists() and not path.is_dir():
        raise OutputDirError(f"output path {path} exists and is not a directory")
    exc = write_error(path, prefix=f"{PROBE_PREFIX}{os.getpid()}-")
    if exc is not None:
        raise OutputDirError(f"cannot write to output directory {path}: {exc.strerror or exc}")
    return path


def atomic_write(path: Path, write: Callable[[IO], object], mode: str = "w") -> None:
    """Call `write(fh)` on a temporary file next to `path`, then rename it over `path`.

    The file gets the permissions of a normally created file (0666 minus the umask),
    not mkstemp's 0600.
    """
    path = Path(path)
    ensure_writable_dir(path.parent)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, mode, encoding=None if "b" in mode else "utf-8") as fh:  # text: UTF-8 whatever the locale
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        if isinstance(exc, OSError):
            raise OutputWriteError(f"cannot write {path}: {exc.strerror or exc}") from None
        raise


def write_json(path: Path, data: Any) -> None:
    atomic_write(path, lambda fh: json.dump(data, fh, indent=2, allow_nan=False))


def write_text(path: Path, text: str) -> None:
    atomic_write(path, lambda fh: fh.write(text))


def save_figure(fig: Any, path: Path, dpi: int = 110) -> None:
    """Save a matplotlib figure atomically (PNG)."""
    atomic_write(path, lambda fh: fig.savefig(fh, format="png", dpi=dpi), mode="wb")


# ---- file sets -----------------------------------------------------------------


@contextmanager
def file_set(out: Path, names: Iterable[str], marker: str) -> Iterator[Path]:
    """Write one set of files into the yielded staging directory; on success the set
    replaces the files `names` in `out` as a whole (`commit_file_set`).

    Interrupted while writing: the staging directory goes and `out` is untouched.
    Interrupted while committing: the journal stays for `clean_leftovers` to finish.
    """
    out = ensure_writable_dir(out)
    staging = Path(tempfile.mkdtemp(dir=out, prefix=f"{STAGING_PREFIX}{os.getpid()}-"))
    try:
        yield staging
        commit_file_set(staging, out, names, marker)
        record_owned(out, set(names))
    except BaseException:
        if not (staging / COMPLETE).exists():
            shutil.rmtree(staging, ignore_errors=True)
        raise


def commit_file_set(staging: Path, out: Path, names: Iterable[str], marker: str) -> None:
    """Move the files staged in `staging` into `out`, replacing the set `names` as a whole.

    `marker` (e.g. summary.json) is the file readers trust: it is removed first and
    moved in last, so whenever it is present the files of `names` beside it are of one
    run. A journal is written into `staging` before any file in `out` is touched, so a
    commit cut short is finished by the next `clean_leftovers`.
    """
    files = sorted(p.name for p in staging.iterdir())
    if marker not in files:
        raise ValueError(f"the staged set lacks its marker {marker}")
    journal = {"marker": marker, "files": files, "remove": sorted(set(names) - set(files))}
    path = staging / COMPLETE
    path.write_text(json.dumps(journal), encoding="utf-8")
    _roll_forward(staging, out)


def _roll_forward(staging: Path, out: Path) -> None:
    journal = json.loads(read_regular_bytes(staging / COMPLETE, "staging journal"))
    marker = journal["marker"]
    if (staging / marker).exists():  # else the marker is in: the commit had finished
        (out / marker).unlink(missing_ok=True)
        for name in journal["remove"]:  # files of the old set the new one lacks
            (out / name).unlink(missing_ok=True)
        for name in journal["files"]:
            if name != marker and (staging / name).exists():
                os.replace(staging / name, out / name)
        os.replace(staging / marker, out / marker)
    shutil.rmtree(staging, ignore_errors=True)


def clean_leftovers(out: Path) -> list[str]:
    """Finish or drop what a killed writer left in `out`; returns what was done.

    A staging directory with its journal is committed (its writer died mid-commit),
    one without is removed (the old set was never touched), and temporary files of
    dead writers are deleted. Files of a live writer are left alone.
    """
    out = Path(out)
    done: list[str] = []
    if not out.is_dir():
        return done
    for p in sorted(out.iterdir()):
        m = _LEFTOVER.match(p.name)
        if not m or _pid_alive(int(m["pid"] or m["pid2"])):
            continue
        if p.is_dir():
            if (p / COMPLETE).exists():
                _roll_forward(p, out)
                done.append(f"completed the interrupted write of {p.name}")
            else:
                shutil.rmtree(p, ignore_errors=True)
                done.append(f"removed the incomplete {p.name}")
        else:
            p.unlink(missing_ok=True)
            done.append(f"removed {p.name}")
    return done


OWNER_MARKER = ".nullimpact-out.json"
"""Written into every output directory a command accepts: the files that command writes there.
Only files it lists may be rewritten without --force; a same-named file without it is the user's."""


def _owned_names(path: Path) -> set[str] | None:
    """The file names the marker of `path` lists, or None when there is no readable marker."""
    try:
        data = json.loads(read_regular_bytes(path / OWNER_MARKER, "output marker"))
    except (OSError, ValueError):
        return None
    files = data.get("files") if isinstance(data, dict) else None
    return {f for f in files if isinstance(f, str)} if isinstance(files, list) else None


def prepare_out_dir(path: Path, expected: set[str], force: bool, adopt: bool = False) -> Path:
    """Create `path` and clean a killed writer's leftovers; refuse a non-empty one holding files
    that this command would not write, or that nullimpact did not write (no marker lists them),
    unless forced. `adopt`: a directory without a marker is taken as ours (a resumed sweep, whose
    sweep.json is checked instead). The marker is updated before any result is written, so an
    interrupted command's directory is still recognised."""
    path = ensure_writable_dir(path)
    clean_leftovers(path)
    present = sorted(p.name for p in path.iterdir() if not p.name.startswith("."))
    owned = _owned_names(path)
    if owned is None:
        owned = set(present) if adopt else set()
    if not force and present:
        others = [name for name in present if name not in expected]
        if others:
            shown = ", ".join(others[:5]) + (" …" if len(others) > 5 else "")
            raise OutputDirError(
                f"output directory {path} already holds other files ({shown}); "
                "choose another --out or pass --force"
            )
        foreign = [name for name in present if name not in owned]
        if foreign:
            raise OutputDirError(
                f"output directory {path} holds {foreign[0]}, which nullimpact did not write there "
                f"(no {OWNER_MARKER} lists it); choose another --out or pass --force to overwrite it"
            )
    record_owned(path, expected | (owned & set(present)), replace=True)
    return path


def record_owned(path: Path, names: set[str], replace: bool = False) -> None:
    """Record in the marker of `path` that nullimpact writes the files `names` there (added to
    the names it lists, or instead of them with `replace`)."""
    if not replace:
        names = names | (_owned_names(path) or set())
    write_json(path / OWNER_MARKER, {"written_by": "nullimpact", "files": sorted(names)})

"""Filesystem checks shared by the build cache and the result directories (no CasADi)."""

from __future__ import annotations

import os
import stat
import tempfile
from pathlib import Path

from nullimpact.errors import ConfigError


def write_error(path: Path, prefix: str = ".write-probe-") -> OSError | None:
    """Create `path` if needed and prove a file can be created in it; the OSError if not.

    Tried for real, because os.access is wrong for root and for read-only mounts.
    """
    try:
        path.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=path, prefix=prefix)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        return exc
    return None


_FILE_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a device"),
               (stat.S_ISBLK, "a device"), (stat.S_ISSOCK, "a socket"))


class NotRegularFile(ConfigError):
    """A file nullimpact reads is a FIFO, device, directory or socket (or larger than its bound).

    A ConfigError (so a ValueError): callers that turn unreadable files into their own one-line
    errors (a damaged build, a damaged chunk) catch it with the OSErrors they already handle. `kind`
    says what it is ("a FIFO"); `size` is set instead when it is a regular file over the bound.
    """

    def __init__(self, message: str, kind: str | None = None, size: int | None = None) -> None:
        super().__init__(message)
        self.kind, self.size = kind, size


def file_kind(mode: int) -> str:
    """What a file that is not regular is, in words ("a FIFO"), for messages."""
    return next((kind for test, kind in _FILE_KINDS if test(mode)), "not a regular file")


def _check_regular(info: os.stat_result, path: Path, what: str, limit: int | None) -> None:
    if not stat.S_ISREG(info.st_mode):
        kind = file_kind(info.st_mode)
        raise NotRegularFile(f"{what} {path} is {kind}, not a regular file: refused unread", kind=kind)
    if limit is not None and info.st_size > limit:
        raise NotRegularFile(f"{what} {path} has {info.st_size:,} bytes, more than the {limit:,} it may have", size=info.st_size)


def read_regular_bytes(path: str | Path, what: str, limit: int | None = None) -> bytes:
    """The bytes of `path`, refusing (NotRegularFile, one line naming `what` and the path) anything but
    a regular file of at most `limit` bytes.

    Opening a FIFO blocks until a writer comes and reading /dev/zero never ends, so the kind is checked
    with `stat` before opening, the file is opened non-blocking, and the kind is checked again on the
    descriptor (a file swapped in between is refused too). OSErrors (FileNotFoundError, permissions)
    propagate unchanged for the caller to word.
    """
    path = Path(path)
    name = os_path(path)  # messages keep `path` as the user wrote it
    _check_regular(os.stat(name), path, what, limit)
    fd = os.open(name, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    try:
        _check_regular(os.fstat(fd), path, what, limit)
        with os.fdopen(os.dup(fd), "rb") as fh:
            data = fh.read() if limit is None else fh.read(limit + 1)
    finally:
        os.close(fd)
    if limit is not None and len(data) > limit:
        raise NotRegularFile(f"{what} {path} has more than the {limit:,} bytes it may have", size=len(data))
    return data


def read_regular_text(path: str | Path, what: str, limit: int | None = None, errors: str = "strict") -> str:
    """`read_regular_bytes` decoded as UTF-8 (a UnicodeDecodeError, a ValueError, when not and `errors` is strict)."""
    return read_regular_bytes(path, what, limit).decode("utf-8", errors=errors)


NAME_MAX = 255
"""Bytes in one path component on Linux file systems (ext4, xfs, btrfs, tmpfs): longer is ENAMETOOLONG."""
PATH_MAX = 4096
"""Bytes in a whole path the kernel accepts (Linux PATH_MAX)."""
ROOM_BELOW = 256
"""Bytes kept free under a directory nullimpact writes into, for the names it creates there (a build's
`ni_<hash>/` and its files, staging directories, chunk files), so every file below still fits PATH_MAX."""


def shown_path(path: str | Path) -> str:
    """A path for a one-line message: quoted, its middle cut when it is long."""
    text = os.fspath(path)
    return repr(text if len(text) <= 80 else text[:40] + "…" + text[-30:])


def path_length_problem(path: str | Path) -> str | None:
    """Why `path` cannot hold nullimpact's files (a component over NAME_MAX bytes, or a whole absolute
    path leaving less than ROOM_BELOW of PATH_MAX), or None when it fits. Checked before touching the
    file system, whose ENAMETOOLONG would otherwise come as a traceback from deep inside a build or write."""
    text = os.fspath(path)
    longest = max((len(os.fsencode(part)) for part in text.split(os.sep)), default=0)
    if longest > NAME_MAX:
        return (f"a path component has {longest:,} bytes, more than the {NAME_MAX} a file "
                "name may have; choose a shorter path")
    total = len(os.fsencode(os.path.abspath(text)))
    if total > PATH_MAX - ROOM_BELOW:
        return (f"the path has {total:,} bytes, more than the {PATH_MAX - ROOM_BELOW:,} "
                f"allowed (a whole path has at most {PATH_MAX:,}, and the files written under it need room); "
                "choose a shorter path")
    return None


def os_path(text: str | Path) -> str:
    """`text` as the OS functions accept it under any locale: unchanged when the file-system encoding
    can encode it, else its UTF-8 bytes as `os.fsdecode` gives them (surrogate escapes).

    A path read from a UTF-8 file (a TOML `urdf = "/tmp/ärm/arm.urdf"`) holds real non-ASCII characters,
    which under a POSIX locale (`LC_ALL=C PYTHONUTF8=0`: an ASCII file-system encoding) `os.stat` cannot
    encode, so a valid file would be called unreadable; the names on disk are UTF-8 bytes either way.
    """
    text = os.fspath(text)
    try:
        os.fsencode(text)
    except UnicodeEncodeError:
        return os.fsdecode(text.encode("utf-8", "surrogateescape"))
    return text

"""Small checkers for values read from TOML tables.

They raise `ConfigError` with the source, the dotted key path, the value and what
was expected, so that a typo or an out-of-range number is never silently accepted.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from nullimpact.errors import ConfigError
from nullimpact.paths import NotRegularFile, read_regular_text

MAX_SHOWN = 80
"""Characters of a value quoted in a message: a 10-million-element list must not make a 52 MB line."""


def show(value: Any, limit: int = MAX_SHOWN) -> str:
    """A repr for messages: cut to `limit` characters, safe for any nesting depth or int size."""
    if isinstance(value, (list, tuple)) and len(value) > 8:
        head = ", ".join(show(x, limit) for x in value[:3])
        text = f"[{head}, … ({len(value)} items)]"
    elif isinstance(value, Mapping) and len(value) > 8:
        text = f"<a table of {len(value)} keys>"
    elif isinstance(value, str) and len(value) > limit:
        text = repr(value[:limit])
    elif isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 200:
        text = f"<an integer of {value.bit_length()} bits>"
    else:
        try:
            text = repr(value)
        except (RecursionError, ValueError):  # nested thousands deep, or too many digits
            text = f"<a {type(value).__name__} nested too deeply to print>"
    return text if len(text) <= limit else text[: limit - 1] + "…"


def fail(source: str, path: str, value: Any, expected: str) -> ConfigError:
    """Build the one error message format used everywhere."""
    where = f"{source}: " if source else ""
    return ConfigError(f"{where}{path} = {show(value)}: expected {expected}")


def check_keys(table: Mapping[str, Any], allowed: Iterable[str], source: str, path: str) -> None:
    """Reject keys that are not in `allowed` (a typo must not fall back to a default)."""
    if not isinstance(table, Mapping):
        raise fail(source, path or "<top>", table, "a table")
    allowed = list(allowed)
    for key in table:
        if key not in allowed:
            full = f"{path}.{key}" if path else str(key)
            raise ConfigError(
                f"{source + ': ' if source else ''}unknown key {show(full)}; "
                f"allowed here: {', '.join(sorted(allowed))}"
            )


def _range_text(gt=None, ge=None, lt=None, le=None, unit: str = "") -> str:
    bounds = [f"{op} {x}" if isinstance(x, int) else f"{op} {x:g}"  # an int bound exactly (2⁶³ − 1, not 9.22e18)
              for op, x in ((">", gt), (">=", ge), ("<", lt), ("<=", le)) if x is not None]
    return (" " + " and ".join(bounds) if bounds else "") + (f" {unit}" if unit and bounds else "")


def number(
    value: Any,
    source: str,
    path: str,
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    unit: str = "",
) -> float:
    """Return `value` as a finite float inside the given bounds (the message states them), or raise."""
    expected = "a finite number" + _range_text(gt, ge, lt, le, unit)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise fail(source, path, value, expected)
    try:
        x = float(value)
    except OverflowError:  # an int too large for a float
        raise fail(source, path, value, expected) from None
    if not math.isfinite(x):
        raise fail(source, path, value, expected)
    if (gt is not None and not x > gt) or (ge is not None and not x >= ge):
        raise fail(source, path, value, expected)
    if (lt is not None and not x < lt) or (le is not None and not x <= le):
        raise fail(source, path, value, expected)
    return x


def integer(value: Any, source: str, path: str, *, ge: int | None = None, le: int | None = None) -> int:
    """Return `value` as an int (no bools, no floats) in [ge, le]."""
    expected = "an integer" + _range_text(ge=ge, le=le)
    if isinstance(value, bool) or not isinstance(value, int):
        raise fail(source, path, value, expected)
    if (ge is not None and value < ge) or (le is not None and value > le):
        raise fail(source, path, value, expected)
    return value


def vector(value: Any, size: int, source: str, path: str, **bounds: Any) -> tuple[float, ...]:
    """Return a finite float tuple of length `size`, each entry inside `bounds` (as for `number`)."""
    expected = f"a list of {size} finite numbers" + _range_text(**bounds)
    if not isinstance(value, (list, tuple)) or len(value) != size:
        raise fail(source, path, value, expected)
    out = []
    for i, item in enumerate(value):
        try:
            out.append(number(item, source, f"{path}[{i}]", **bounds))
        except ConfigError:
            raise fail(source, path, value, expected) from None
    return tuple(out)


def unit_vector(value: Any, source: str, path: str, size: int = 2) -> tuple[float, ...]:
    """Return a normalised `size`-vector (2: planar, 3: spatial); reject zero, NaN or infinite entries (hypot cannot overflow)."""
    xs = vector(value, size, source, path)
    norm = math.hypot(*xs)
    if not norm > 1e-12:
        raise fail(source, path, value, f"a non-zero {size}-vector")
    if abs(norm - 1.0) <= 4e-16:  # already unit: keep the exact values (round-trips)
        return tuple(xs)
    return tuple(x / norm for x in xs)


def choice(value: Any, options: Iterable[str], source: str, path: str) -> str:
    """Return `value` if it is one of `options`."""
    options = list(options)
    if not isinstance(value, str) or value not in options:
        raise fail(source, path, value, "one of " + ", ".join(repr(o) for o in options))
    return value


MAX_TOML_BYTES = 200_000_000
"""A config file larger than this (200 MB) is not a config file."""


def read_toml(path: str | Path, what: str) -> dict[str, Any]:
    """Parse a TOML file; a missing, unreadable, special (a FIFO, /dev/zero: reading would never
    end), oversized or malformed file is a ConfigError naming it."""
    path = Path(path)
    try:
        text = read_regular_text(path, f"{what} file", MAX_TOML_BYTES)
    except NotRegularFile as exc:  # reworded with the path shown safely (a name may hold control characters)
        if exc.size is None:
            raise ConfigError(f"{what} file {show(str(path))} is not a regular file") from None
        raise ConfigError(f"{what} file {show(str(path))} has {exc.size:,} bytes, more than "
                          f"the {MAX_TOML_BYTES:,} a config file may have") from None
    except FileNotFoundError:
        raise ConfigError(f"{what} file {path} does not exist") from None
    except (OSError, UnicodeDecodeError, ValueError) as exc:  # ValueError: e.g. a NUL byte in the name
        raise ConfigError(f"{what} file {str(path)!r} cannot be read: {exc}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    except RecursionError:
        raise ConfigError(f"{path}: not usable TOML: arrays or tables nested too deeply to read") from None
    except ValueError as exc:  # e.g. an integer literal with more digits than Python converts
        raise ConfigError(f"{path}: not usable TOML: {show(str(exc), 200)}") from None

"""Error types shared by the build-time and run-time halves of nullimpact.

Every failure a user can cause (bad config, unreachable start, missing compiler,
stale library, diverging run) surfaces as a subclass of `NullimpactError`, so the
CLI can print one clear line instead of a traceback.
"""

from __future__ import annotations


class NullimpactError(Exception):
    """Base class of every error nullimpact raises on purpose."""


class ConfigError(NullimpactError, ValueError):
    """A robot, scenario or sweep file (or CLI value) is invalid.

    The message always names the source, the key path, the offending value and
    what was expected.
    """


class BuildError(NullimpactError, RuntimeError):
    """Code generation or compilation failed; the message has the command and stderr."""

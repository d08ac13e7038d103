"""Error types shared by the build-time and run-time halves of nullimpact.

Every failure a user can cause (bad config, unreachable start, missing compiler,
stale library, diverging run) surfaces as a subclass of `NullimpactError`, so the
CLI can print one clear line instead of a traceback.
"""

from __future__ import annotations


def clip_text(text: str, lines: int = 30, chars: int = 4000) -> str:
    """The last `lines` lines (at most `chars` characters) of a tool's output, marked if cut."""
    kept = text.strip().splitlines()
    cut = len(kept) > lines
    body = "\n".join(kept[-lines:])
    if len(body) > chars:
        body, cut = body[-chars:], True
    return ("[… earlier output cut]\n" if cut else "") + body


def interrupt_behind(exc: BaseException | None) -> KeyboardInterrupt | None:
    """The Ctrl-C behind `exc`: itself, or one a C extension re-raised as another error.

    CasADi's Python wrappers, interrupted inside their own code, raise a SystemError
    whose cause is the KeyboardInterrupt; the CLI must still treat it as Ctrl-C.
    """
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return exc
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return None


class NullimpactError(Exception):
    """Base class of every error nullimpact raises on purpose."""


class ConfigError(NullimpactError, ValueError):
    """A robot, scenario or sweep file (or CLI value) is invalid.

    The message always names the source, the key path, the offending value and
    what was expected.
    """


class BuildError(NullimpactError, RuntimeError):
    """Code generation or compilation failed; the message has the command and stderr."""

"""The one exception family of slipcli; the CLI turns it into `Error: ...` and an exit code."""

from __future__ import annotations


class SlipError(Exception):
    """Base of every error a user can act on. `exit_code` is what the CLI exits with."""

    exit_code = 1


class ConfigError(SlipError, ValueError):
    """Bad usage or configuration: robot file, options (exit code 2)."""

    exit_code = 2


class LogFormatError(SlipError, ValueError):
    """A log that cannot be read or makes no sense as slipcli input (exit code 1)."""


class OutputError(SlipError, OSError):
    """An output that cannot be written (exit code 2: the user chose the place)."""

    exit_code = 2


class NoVoError(ConfigError):
    """Estimation B asked for on a log without VO poses."""


class MissingInputError(ConfigError, LogFormatError):
    """An input path that does not exist: a usage error (exit code 2)."""


def printable(text: str) -> str:
    """`text` with control characters (e.g. terminal escapes in a file name) shown as escapes,
    so a message can never drive the user's terminal."""
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode() for c in text)

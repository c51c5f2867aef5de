"""How to read a log (`ReadOptions`): its own module, so that what only passes the options
on (`logs.open_log`, `info`, the CLI) does not import the MCAP readers to name them."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ReadOptions:
    """How to read a log. `skip_damaged`: read past chunks that fail their checks (with a
    warning counting what was lost) instead of refusing the file."""

    skip_damaged: bool = False


DEFAULT_OPTIONS = ReadOptions()

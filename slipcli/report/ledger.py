"""What the output writers finished or could not remove in this command, for the message
after an interrupt (plain lists, so the CLI reads them without loading the writers)."""

from __future__ import annotations

from pathlib import Path

COMPLETED: list[Path] = []  # outputs renamed into place
LEFT_BEHIND: list[Path] = []  # temporary outputs that could not be removed

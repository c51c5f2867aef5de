"""Allow `python -m slipcli`."""

from slipcli.cli import main

main()

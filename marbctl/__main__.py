"""``python -m marbctl``: the command-line interface."""

from marbctl.cli import main

main()

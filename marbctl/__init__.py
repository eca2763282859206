"""marbctl: evolve Moore automata for robot behaviour (MARB) in simulated swarms.

The public API is re-exported here; the command-line interface is :mod:`marbctl.cli`.
"""

from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["__version__"]

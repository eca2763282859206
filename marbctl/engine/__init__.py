"""Running a swarm: the compiled cycle kernel, the pymunk reference world, the evolution run."""

from __future__ import annotations

from typing import Any

__all__ = ["run_simulation"]


def __getattr__(name: str) -> Any:
    # Imported on first use: the kernel pulls in numba, which light users of the settings model
    # (the CLI, experiment files) should not pay for.
    if name == "run_simulation":
        from marbctl.engine.evolution import run_simulation

        return run_simulation
    raise AttributeError(f"module 'marbctl.engine' has no attribute {name!r}")

"""marbctl: evolve Moore automata for robot behaviour (MARB) in simulated swarms.

The public API is re-exported here; the command-line interface is :mod:`marbctl.cli`.
"""

from __future__ import annotations

from marbctl.model import (
    EMPTY,
    FALSE,
    MUTATIONS,
    TRUE,
    And,
    Automaton,
    AutomatonError,
    Command,
    Compare,
    Condition,
    ConditionSyntaxError,
    Const,
    Or,
    Sensor,
    State,
    Transition,
    best_parent,
    clone_best,
    cross,
    cross_parent,
    mutate,
    parse_condition,
)

__version__ = "0.1.0"

__all__ = [
    "EMPTY",
    "FALSE",
    "MUTATIONS",
    "TRUE",
    "And",
    "Automaton",
    "AutomatonError",
    "Command",
    "Compare",
    "Condition",
    "ConditionSyntaxError",
    "Const",
    "Or",
    "Sensor",
    "State",
    "Transition",
    "__version__",
    "best_parent",
    "clone_best",
    "cross",
    "cross_parent",
    "mutate",
    "parse_condition",
    "run_simulation",
    "sense",
]


def __getattr__(name: str) -> object:
    # The engine and the sensor model load numba; import them on first use so that the CLI and
    # the genome stay quick to import.
    if name == "run_simulation":
        from marbctl.engine.evolution import run_simulation

        return run_simulation
    if name == "sense":
        from marbctl.world.sensors import sense

        return sense
    raise AttributeError(f"module 'marbctl' has no attribute {name!r}")

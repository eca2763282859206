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
    clone_best,
    cross,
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
    "clone_best",
    "cross",
    "mutate",
    "parse_condition",
]

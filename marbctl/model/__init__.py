"""The genome in pure Python: conditions, automata, mutation, reproduction (docs/spec.md §1-§6)."""

from __future__ import annotations

from marbctl.model.automaton import (
    COMMANDS,
    EMPTY,
    Automaton,
    AutomatonError,
    Command,
    State,
    Transition,
    automaton_json_schema,
)
from marbctl.model.condition import (
    FALSE,
    SENSORS,
    TRUE,
    And,
    Compare,
    Condition,
    ConditionSyntaxError,
    Const,
    Or,
    Sensor,
    parse_condition,
)
from marbctl.model.mutation import MUTATION_WEIGHTS, MUTATIONS, FreshOperands, mutate
from marbctl.model.recombination import TieRule, best_parent, clone_best, cross, cross_parent

__all__ = [
    "COMMANDS",
    "EMPTY",
    "FALSE",
    "MUTATIONS",
    "MUTATION_WEIGHTS",
    "SENSORS",
    "TRUE",
    "And",
    "Automaton",
    "AutomatonError",
    "Command",
    "Compare",
    "Condition",
    "ConditionSyntaxError",
    "Const",
    "FreshOperands",
    "Or",
    "Sensor",
    "State",
    "TieRule",
    "Transition",
    "automaton_json_schema",
    "best_parent",
    "clone_best",
    "cross",
    "cross_parent",
    "mutate",
    "parse_condition",
]

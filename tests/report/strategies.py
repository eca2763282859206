"""Hypothesis strategies for conditions and automata, biased towards the edge cases that matter
for satisfiability: few distinct sensors, numbers close to each other, constants inside trees."""

from __future__ import annotations

from functools import cache

from hypothesis import strategies as st

from marbctl.model.automaton import Automaton, Command, State, Transition
from marbctl.model.condition import FALSE, OPERATORS, TRUE, And, Compare, Condition, Or, Sensor

NUMBERS = st.one_of(st.integers(1, 255), st.sampled_from([1, 2, 5, 6, 7, 249, 250, 254, 255]))


def conditions(max_sensor: int = 3, max_leaves: int = 8) -> st.SearchStrategy[Condition]:
    sensor = st.integers(1, max_sensor).map(Sensor)
    operand = st.one_of(sensor, NUMBERS)
    compare = st.builds(Compare, st.sampled_from(OPERATORS), operand, operand)
    leaf = st.one_of(compare, compare, compare, st.sampled_from([TRUE, FALSE]))
    return st.recursive(
        leaf,
        lambda inner: st.one_of(st.builds(And, inner, inner), st.builds(Or, inner, inner)),
        max_leaves=max_leaves,
    )


@st.composite
def automata(draw: st.DrawFn, max_states: int = 5, max_sensor: int = 3) -> Automaton:
    condition = _conditions(max_sensor)
    n = draw(st.integers(1, max_states))
    ids = draw(st.lists(st.integers(1, 255), min_size=n, max_size=n, unique=True))
    states = []
    for sid in ids:
        k = draw(st.integers(0, 4))
        transitions = [Transition(draw(condition), draw(st.sampled_from(ids))) for _ in range(k)]
        states.append(
            State(sid, draw(st.sampled_from(list(Command))), draw(st.integers(1, 255)), transitions)
        )
    return Automaton(states, draw(st.sampled_from(ids)))


@cache
def _conditions(max_sensor: int) -> st.SearchStrategy[Condition]:
    # Building a recursive strategy is costly; draw from one per sensor count.
    return conditions(max_sensor, 5)


def vectors(max_sensor: int = 7) -> st.SearchStrategy[tuple[int, ...]]:
    value = st.one_of(st.integers(0, 255), st.sampled_from([0, 1, 5, 6, 250, 255]))
    return st.tuples(*[value] * 7)

"""Hypothesis strategies for conditions and automata, biased towards the edge cases that matter
for satisfiability: few distinct sensors, numbers close to each other, constants inside trees."""

from __future__ import annotations

from functools import cache

from hypothesis import strategies as st

from marbctl.model.automaton import Automaton, Command, State, Transition
from marbctl.model.condition import FALSE, OPERATORS, TRUE, And, Compare, Condition, Or, Sensor

NUMBERS = st.one_of(st.integers(1, 255), st.sampled_from([1, 2, 5, 6, 7, 249, 250, 254, 255]))

#: A few numbers close together: conditions built from them overlap and shadow each other often.
FEW_NUMBERS = st.sampled_from([5, 10, 12, 20])


def conditions(
    max_sensor: int = 3, max_leaves: int = 8, numbers: st.SearchStrategy[int] = NUMBERS
) -> st.SearchStrategy[Condition]:
    sensor = st.integers(1, max_sensor).map(Sensor)
    operand = st.one_of(sensor, numbers)
    compare = st.builds(Compare, st.sampled_from(OPERATORS), operand, operand)
    leaf = st.one_of(compare, compare, compare, st.sampled_from([TRUE, FALSE]))
    return st.recursive(
        leaf,
        lambda inner: st.one_of(st.builds(And, inner, inner), st.builds(Or, inner, inner)),
        max_leaves=max_leaves,
    )


@st.composite
def automata(
    draw: st.DrawFn, max_states: int = 5, max_sensor: int = 3, few_numbers: bool = False
) -> Automaton:
    condition = _conditions(max_sensor, few_numbers)
    n = draw(st.integers(1, max_states))
    ids = draw(st.lists(st.integers(1, 255), min_size=n, max_size=n, unique=True))
    states = []
    for sid in ids:
        k = draw(st.integers(2 if few_numbers else 0, 4))
        transitions = [Transition(draw(condition), draw(st.sampled_from(ids))) for _ in range(k)]
        states.append(
            State(sid, draw(st.sampled_from(list(Command))), draw(st.integers(1, 255)), transitions)
        )
    return Automaton(states, draw(st.sampled_from(ids)))


@cache
def _conditions(max_sensor: int, few_numbers: bool) -> st.SearchStrategy[Condition]:
    # Building a recursive strategy is costly; draw from one per kind.
    if not few_numbers:
        return conditions(max_sensor, 5)
    # Sensor against one of a few close numbers, alone or in pairs: the transitions of a state
    # then overlap in part, which is what shadowing and redundancy are about.
    sensor = st.integers(1, max_sensor).map(Sensor)
    compare = st.builds(Compare, st.sampled_from(OPERATORS), sensor, FEW_NUMBERS)
    pair = st.one_of(st.builds(And, compare, compare), st.builds(Or, compare, compare))
    return st.one_of(compare, compare, pair)


def vectors(max_sensor: int = 7) -> st.SearchStrategy[tuple[int, ...]]:
    value = st.one_of(st.integers(0, 255), st.sampled_from([0, 1, 5, 6, 250, 255]))
    return st.tuples(*[value] * 7)

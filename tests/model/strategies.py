"""Hypothesis strategies for conditions and automata, shared by the genome's tests."""

from __future__ import annotations

import numpy as np
from hypothesis import settings
from hypothesis import strategies as st

from marbctl.model import (
    COMMANDS,
    FALSE,
    SENSORS,
    TRUE,
    And,
    Automaton,
    Compare,
    Condition,
    Or,
    State,
    Transition,
    mutate,
)
from marbctl.model.condition import OPERATORS

operands = st.one_of(st.integers(1, 255), st.sampled_from(SENSORS))
leaves: st.SearchStrategy[Condition] = st.one_of(
    st.sampled_from([TRUE, FALSE]),
    st.builds(Compare, st.sampled_from(OPERATORS), operands, operands),
)
conditions: st.SearchStrategy[Condition] = st.recursive(
    leaves,
    lambda inner: st.one_of(st.builds(And, inner, inner), st.builds(Or, inner, inner)),
    max_leaves=8,
)
small_conditions: st.SearchStrategy[Condition] = st.recursive(
    leaves,
    lambda inner: st.one_of(st.builds(And, inner, inner), st.builds(Or, inner, inner)),
    max_leaves=4,
)
sensor_values = st.lists(st.integers(0, 255), min_size=7, max_size=7)
"""Seven sensor readings h1..h7."""


@st.composite
def automata(draw: st.DrawFn, max_states: int = 5, min_states: int = 0) -> Automaton:
    """Arbitrary valid automata: distinct ids in 1..255 in any order, any initial state."""
    ids = draw(st.lists(st.integers(1, 255), min_size=min_states, max_size=max_states, unique=True))
    states = []
    for sid in ids:
        transitions = draw(
            st.lists(st.builds(Transition, small_conditions, st.sampled_from(ids)), max_size=3)
        )
        op = draw(st.sampled_from(COMMANDS))
        states.append(State(sid, op, draw(st.integers(1, 255)), transitions))
    initial = draw(st.sampled_from(ids)) if ids else None
    return Automaton(states, initial)


@st.composite
def relatives(
    draw: st.DrawFn,
    genomes: tuple[int, int],
    ancestor_states: tuple[int, int],
    mutations: tuple[int, int],
) -> list[Automaton]:
    """Genomes a few mutations from one ancestor, as neighbours in a swarm are (they share state
    objects and ids), the last sometimes a stranger; each bound pair is (least, most)."""
    ancestor = draw(automata(min_states=ancestor_states[0], max_states=ancestor_states[1]))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    family = []
    for _ in range(draw(st.integers(*genomes))):
        a = ancestor
        for _ in range(draw(st.integers(*mutations))):
            a, _, _ = mutate(a, rng)
        family.append(a)
    if draw(st.booleans()):
        family[-1] = draw(automata(max_states=3))
    return family


few_examples = settings(max_examples=40, deadline=None)
"""For the property tests over whole automata, which are slow to generate."""


@st.composite
def siblings(draw: st.DrawFn) -> list[Automaton]:
    """Genomes with one set of state ids whose operations, conditions and transitions differ:
    each state keeps, drops, reorders or adds transitions, so Cross matches some by position
    and some by key."""
    ids = draw(st.lists(st.integers(1, 20), min_size=1, max_size=4, unique=True))
    family = []
    for _ in range(draw(st.integers(2, 5))):
        states = []
        for sid in draw(st.permutations(ids)):
            targets = draw(st.lists(st.sampled_from(ids), max_size=4))
            transitions = [Transition(draw(small_conditions), to) for to in targets]
            op = draw(st.sampled_from(COMMANDS[:2]))
            states.append(State(sid, op, draw(st.integers(1, 3)), transitions))
        family.append(Automaton(states, states[0].id))
    return family

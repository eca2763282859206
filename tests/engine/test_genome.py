"""Automata as arrays: the round trip, and the compiled operators against the model's, exactly."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from marbctl.engine.genome import (
    KIND_COMPARE,
    KIND_FALSE,
    Genome,
    crossed_genome,
    from_genome,
    mutate_arrays,
    mutated_genome,
    to_genome,
)
from marbctl.model import COMMANDS, FALSE, SENSORS, Automaton, Compare, Or, State, Transition
from marbctl.model.mutation import FRESH_OPERANDS, MUTATION_WEIGHTS, mutated
from marbctl.model.recombination import cross_parent
from tests.model.strategies import automata, relatives, siblings

values = st.integers(0, 2**64 - 1)
fresh = st.sampled_from(FRESH_OPERANDS)
# The digit of the kind's draw comes first: x = digit + 49 * rest chooses the atomic mutation.
TOTAL = sum(MUTATION_WEIGHTS.values())


def assert_agrees(a: Automaton, x: int, fresh_operands: str) -> Genome:
    g = to_genome(a)
    expected = mutated(a, x, fresh_operands)  # type: ignore[arg-type]
    got, changed = mutated_genome(g, x, fresh_operands)  # type: ignore[arg-type]
    assert changed == (expected is not a)
    assert from_genome(got) == expected
    if not changed:
        assert got is g
    return got


def test_the_layout_of_a_small_automaton() -> None:
    a = Automaton(
        [
            State(3, COMMANDS[4], 7, [Transition(Or(Compare("<", SENSORS[1], 30), FALSE), 5)]),
            State(5, COMMANDS[0], 1, []),
        ],
        3,
    )
    g = to_genome(a)
    assert g.states.tolist() == [[3, 4, 7], [5, 0, 1]]
    assert g.first.tolist() == [0, 1, 1]
    assert g.targets.tolist() == [5]
    assert g.starts.tolist() == [0, 3]
    assert g.nodes.tolist() == [[3, 0, 0], [KIND_COMPARE, -2, 30], [KIND_FALSE, 0, 0]]
    assert g.initial == 3
    empty = to_genome(Automaton())
    assert (empty.states.shape, empty.nodes.shape, empty.initial) == ((0, 3), (0, 3), 0)


@settings(max_examples=200, deadline=None)
@given(automata(max_states=8))
def test_an_automaton_survives_the_round_trip(a: Automaton) -> None:
    assert from_genome(to_genome(a)) == a


@settings(max_examples=400, deadline=None)
@given(automata(max_states=6), values, fresh)
def test_the_compiled_mutation_is_the_models(a: Automaton, x: int, fresh_operands: str) -> None:
    assert_agrees(a, x, fresh_operands)


@settings(max_examples=400, deadline=None)
@given(automata(max_states=6, min_states=1), st.integers(0, TOTAL - 1), values, fresh)
def test_every_atomic_mutation_agrees(
    a: Automaton, digit: int, rest: int, fresh_operands: str
) -> None:
    assert_agrees(a, digit + TOTAL * (rest % (2**64 // TOTAL)), fresh_operands)


@settings(max_examples=400, deadline=None)
@given(automata(max_states=6, min_states=1), st.integers(0, TOTAL - 1), values)
def test_a_mutant_changes_only_the_state_it_names(a: Automaton, digit: int, rest: int) -> None:
    x = np.uint64(digit + TOTAL * (rest % (2**64 // TOTAL)))
    *arrays, changed, touched = mutate_arrays(*to_genome(a), x, True)
    if not changed:
        return
    m = from_genome(Genome(*arrays[:5], int(arrays[5])))
    if touched < 0:  # M2 or M3: a state removed, the others shifted
        assert len(m.states) == len(a.states) - 1
        return
    assert len(m.states) == len(a.states) + (touched == len(a.states))
    for i, state in enumerate(a.states):
        assert (m.states[i] == state) == (i != touched)


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**32 - 1), fresh)
def test_a_lineage_of_mutants_agrees_step_by_step(seed: int, fresh_operands: str) -> None:
    a = Automaton()
    g = to_genome(a)
    for x in np.random.default_rng(seed).bit_generator.random_raw(300).tolist():
        expected = mutated(a, x, fresh_operands)  # type: ignore[arg-type]
        g, changed = mutated_genome(g, x, fresh_operands)  # type: ignore[arg-type]
        assert changed == (expected is not a)
        a = expected
    assert from_genome(g) == a


def test_a_full_automaton_gets_no_new_state() -> None:
    full = Automaton([State(i, COMMANDS[0], 1, []) for i in range(1, 256)], 1)
    m1 = 0  # the first digit draws M1
    g, changed = mutated_genome(to_genome(full), m1)
    assert not changed
    assert mutated(full, m1) is full
    one_less = Automaton(full.states[:17] + full.states[18:], 1)
    grown, changed = mutated_genome(to_genome(one_less), m1)
    assert changed
    assert from_genome(grown).states[-1].id == 18


@settings(max_examples=300, deadline=None)
@given(
    relatives(genomes=(1, 6), ancestor_states=(0, 5), mutations=(0, 12)),
    st.lists(st.one_of(st.floats(-50, 50), st.integers(-3, 3)), min_size=6, max_size=6),
    st.integers(0, 2**32 - 1),
)
def test_the_compiled_cross_is_the_models(
    parents: list[Automaton], values: list[float], seed: int
) -> None:
    fitness = values[: len(parents)]
    expected, top = cross_parent(parents, fitness, np.random.default_rng(seed))
    got, got_top = crossed_genome(
        [to_genome(a) for a in parents], fitness, np.random.default_rng(seed)
    )
    assert got_top == top
    assert from_genome(got) == expected


@settings(max_examples=200, deadline=None)
@given(st.lists(automata(max_states=4), min_size=2, max_size=4), st.integers(0, 2**32 - 1))
def test_the_compiled_cross_of_strangers_is_the_models(parents: list[Automaton], seed: int) -> None:
    fitness = [float(i) for i in range(len(parents))]
    expected, top = cross_parent(parents, fitness, np.random.default_rng(seed))
    got, got_top = crossed_genome(
        [to_genome(a) for a in parents], fitness, np.random.default_rng(seed)
    )
    assert (got_top, from_genome(got)) == (top, expected)


@settings(max_examples=300, deadline=None)
@given(siblings(), st.lists(st.integers(-2, 4), min_size=5, max_size=5), st.integers(0, 2**32 - 1))
def test_the_compiled_cross_of_siblings_is_the_models(
    parents: list[Automaton], values: list[int], seed: int
) -> None:
    fitness = values[: len(parents)]
    expected, top = cross_parent(parents, fitness, np.random.default_rng(seed))
    got, got_top = crossed_genome(
        [to_genome(a) for a in parents], fitness, np.random.default_rng(seed)
    )
    assert (got_top, from_genome(got)) == (top, expected)

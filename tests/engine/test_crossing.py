"""Cross decided over the pool (marbctl.engine.crossing) against cross_parent, object for object."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from marbctl.engine.compile import Pool
from marbctl.engine.crossing import cross_groups
from marbctl.model import Automaton, Compare, Sensor, State, Transition, cross_parent
from marbctl.model.automaton import EMPTY
from marbctl.model.wire import encode
from tests.model.strategies import relatives


@st.composite
def populations(draw: st.DrawFn) -> list[Automaton]:
    """4-8 genomes: relatives of one ancestor a few mutations apart (sharing objects and state
    ids, as neighbours do), sometimes a stranger or the empty genome."""
    population = draw(relatives(genomes=(4, 8), ancestor_states=(2, 6), mutations=(1, 10)))
    if draw(st.integers(0, 4)) == 0:
        population[0] = EMPTY
    return population


def provenance(child: Automaton, parents: list[Automaton]) -> list[tuple[int, ...]]:
    """Per state of a child: which parent holds the very state object, transitions tuple and
    each transition object (the first such parent, or -1): how the child shares objects."""

    def holder(found: object, kind: str) -> int:
        for d, a in enumerate(parents):
            for s in a.states:
                if kind == "state" and s is found:
                    return d
                if kind == "tuple" and s.transitions is found:
                    return d
                if kind == "transition" and any(t is found for t in s.transitions):
                    return d
        return -1

    return [
        (
            holder(s, "state"),
            holder(s.transitions, "tuple"),
            *(holder(t, "transition") for t in s.transitions),
        )
        for s in child.states
    ]


def check_same_as_cross_parent(
    population: list[Automaton],
    groups: list[list[int]],
    values: list[list[float]],
    seeds: list[int],
    one_generator: bool,
) -> None:
    if one_generator:
        fast_rngs = [np.random.default_rng(seeds[0])] * len(groups)
        reference_rngs = [np.random.default_rng(seeds[0])] * len(groups)
    else:
        fast_rngs = [np.random.default_rng(s) for s in seeds]
        reference_rngs = [np.random.default_rng(s) for s in seeds]
    fast, wire = cross_groups(Pool(), population, groups, values, fast_rngs)
    in_groups = {r for group in groups for r in group}
    assert wire == [len(encode(a)) if r in in_groups else -1 for r, a in enumerate(population)]
    for g, group in enumerate(groups):
        parents = [population[j] for j in group]
        child, t = fast[g]
        expected, expected_t = cross_parent(parents, values[g], reference_rngs[g])
        assert t == expected_t
        assert child == expected
        assert (child is parents[t]) == (expected is parents[t])
        assert provenance(child, parents) == provenance(expected, parents)
    for a, b in zip(fast_rngs, reference_rngs, strict=True):
        assert a.bit_generator.state == b.bit_generator.state


@settings(max_examples=300, deadline=None)
@given(population=populations(), data=st.data(), one_generator=st.booleans())
def test_the_children_are_cross_parents_object_for_object(
    population: list[Automaton], data: st.DataObject, one_generator: bool
) -> None:
    n = len(population)
    groups = [
        data.draw(st.permutations(range(n)))[: data.draw(st.integers(2, n))]
        for _ in range(data.draw(st.integers(1, 6)))
    ]
    value = st.integers(-5, 10) | st.floats(-3.0, 8.0, allow_nan=False)
    values = [data.draw(st.lists(value, min_size=len(g), max_size=len(g))) for g in groups]
    seed = st.integers(0, 2**32 - 1)
    seeds = data.draw(st.lists(seed, min_size=len(groups), max_size=len(groups)))
    check_same_as_cross_parent(population, groups, values, seeds, one_generator)


def test_parallel_and_reordered_transitions_match_as_cross_parent_matches_them() -> None:
    # Versions of state 1 with the same targets in another order, a parallel pair and a missing
    # second parallel transition: Cross matches the k-th transition to a target with the k-th.
    c = [Compare("<", Sensor(i), 30 + i) for i in range(1, 8)]
    a = Automaton(
        [
            State(1, "Move", 1, [Transition(c[0], 1), Transition(c[1], 2), Transition(c[2], 1)]),
            State(2, "TurnLeft", 3, [Transition(c[3], 1)]),
        ],
        1,
    )
    b = Automaton(
        [
            State(1, "Move", 2, [Transition(c[4], 2), Transition(c[5], 1)]),
            State(2, "TurnLeft", 3, [Transition(c[6], 1)]),
        ],
        1,
    )
    d = Automaton(
        [
            State(1, "Stop", 1, [Transition(c[2], 1), Transition(c[1], 2)]),
            State(2, "Move", 3, []),
        ],
        1,
    )
    population = [a, b, d, EMPTY]
    groups = [[0, 1], [1, 0], [0, 1, 2], [2, 0, 1], [3, 0], [0, 3]]
    for seed in range(200):
        values = [[1.0, 2.0, 0.5][: len(g)] for g in groups]
        check_same_as_cross_parent(population, groups, values, [seed] * len(groups), True)


def test_a_group_of_one_keeps_its_genome_and_draws_nothing() -> None:
    a = Automaton([State(1, "Move", 1, [])], 1)
    rng = np.random.default_rng(3)
    before = rng.bit_generator.state
    ((child, t),), _ = cross_groups(Pool(), [a], [[0]], [[1.0]], [rng])
    assert child is a and t == 0
    assert rng.bit_generator.state == before


def test_no_groups_no_children() -> None:
    assert cross_groups(Pool(), [EMPTY, EMPTY], [], [], []) == ([], [-1, -1])


def test_a_pool_without_structures_is_refused() -> None:
    with pytest.raises(ValueError, match="cross=True"):
        cross_groups(Pool(cross=False), [EMPTY], [[0]], [[1.0]], [np.random.default_rng(0)])

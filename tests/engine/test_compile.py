"""The pool of compiled states: what it tells of the automata it holds."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from marbctl.engine.compile import Pool
from marbctl.model import Automaton, Condition, State, Transition, mutate
from marbctl.model.condition import parse_condition
from marbctl.model.wire import condition_size, encode
from tests.model.strategies import automata, conditions, few_examples


@few_examples
@given(st.lists(automata(max_states=6), min_size=1, max_size=4))
def test_the_engines_pool_counts_the_same_size(genomes: list[Automaton]) -> None:
    pool = Pool()
    for a in genomes:
        pool.automaton(a)
    for a in genomes:
        fresh = Automaton(a.states, a.initial)  # no size kept on it yet
        assert pool.wire_size(fresh) == len(encode(a))


@given(st.lists(conditions, min_size=2, max_size=6))
def test_conditions_have_equal_structures_iff_they_are_equal_trees(
    trees: list[Condition],
) -> None:
    pool = Pool()
    structures = [pool.condition(c)[2] for c in trees]
    # Equal trees built apart, constants kept (the code words fold them, the structure must not).
    assert [pool.condition(parse_condition(str(c)))[2] for c in trees] == structures
    for a, sa in zip(trees, structures, strict=True):
        for b, sb in zip(trees, structures, strict=True):
            assert (sa == sb) == (a == b)


def test_a_pool_for_trivial_reproduction_leaves_structures_and_bytes_out() -> None:
    cond = parse_condition("(h1 < 30 AND true)")
    a = Automaton([State(1, "Move", 3, [Transition(cond, 1)])], 1)
    crossing, trivial = Pool(), Pool(cross=False)
    for pool in (crossing, trivial):
        pool.automaton(a)
        pool.flush()
    assert crossing.transitions[0, 4] == 1 + condition_size(cond)
    assert trivial.transitions[0, 3:].tolist() == [0, 0]
    assert trivial.transitions[0, :3].tolist() == crossing.transitions[0, :3].tolist()


def test_structures_tell_and_from_or_and_the_operands_apart() -> None:
    texts = ["(h1 < 30 AND h2 > 4)", "(h1 < 30 OR h2 > 4)", "(h2 > 4 AND h1 < 30)", "h1 < 30"]
    texts += ["h1 <= 30", "30 > h1", "h1 < 31", "h2 < 30", "true", "false", "(h1 < 30 AND true)"]
    pool = Pool()
    structures = [pool.condition(parse_condition(text))[2] for text in texts]
    assert len(set(structures)) == len(texts)


@few_examples
@given(automata(max_states=6), st.integers(0, 2**32 - 1), st.lists(st.booleans(), max_size=12))
def test_a_mutants_entry_derived_from_its_sources_is_the_entry_of_its_states(
    a: Automaton, seed: int, loaded: list[bool]
) -> None:
    # A mutation's result carries its source (take_edit); a pool that loaded the source derives
    # the entry from it, one that did not builds it from the states: the same either way.
    pool = Pool()
    pool.automaton(a)
    rng = np.random.default_rng(seed)
    for load in loaded:
        a, _, _ = mutate(a, rng)
        if load:
            entry = pool.automaton(a)
            assert a._edit is None
            assert entry.ids.tolist() == [s.id for s in a.states]
            assert entry.indices.tolist() == [pool.state(s) for s in a.states]


def _rows(table: np.ndarray, rows: int) -> list[list[int]]:
    # The first ``rows`` rows, zeros where the array ends before: rows beyond the used are zeros.
    padded = np.zeros((max(rows, table.shape[0]), table.shape[1]), dtype=table.dtype)
    padded[: table.shape[0]] = table
    return padded[:rows].tolist()


def _same_arrays(a: Pool, b: Pool) -> None:
    for name in ("states", "transitions", "code"):
        x, y = getattr(a, name), getattr(b, name)
        rows = max(x.shape[0], y.shape[0])
        assert _rows(x, rows) == _rows(y, rows), name


@few_examples
@given(st.lists(automata(max_states=6), min_size=1, max_size=6), st.data())
def test_flushing_in_rounds_gives_the_arrays_of_one_flush(
    genomes: list[Automaton], data: st.DataObject
) -> None:
    # The rows, their sensor masks and the zeros beyond them, whichever blocks they reached the
    # arrays in.
    cuts = data.draw(st.sets(st.integers(0, len(genomes) - 1)))
    rounds, once = Pool(), Pool()
    for k, a in enumerate(genomes):
        if k in cuts:
            rounds.flush()
        rounds.automaton(a)
        once.automaton(a)
    rounds.flush()
    rounds.flush()  # nothing new: unchanged
    once.flush()
    _same_arrays(rounds, once)


def test_arrays_that_grow_keep_their_rows() -> None:
    # Hundreds of mutants, flushed one by one, take the arrays past their first capacity.
    rng = np.random.default_rng(5)
    a = Automaton([], None)
    rounds, once = Pool(), Pool()
    capacities = set()
    for _ in range(600):
        a, _, _ = mutate(a, rng)
        rounds.automaton(a)
        once.automaton(a)
        rounds.flush()
        capacities.add(rounds.states.shape[0])
        for state in a.states:
            # The last genome's states read back from the arrays as they were compiled.
            _, par, first, count, _ = rounds.states[rounds.state(state)].tolist()
            assert (par, count) == (state.par, len(state.transitions))
            targets = rounds.transitions[first : first + count, 0].tolist()
            assert targets == [t.to for t in state.transitions]
    once.flush()
    assert len(capacities) > 1
    _same_arrays(rounds, once)

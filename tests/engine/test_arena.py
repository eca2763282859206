"""The genome arena: genomes read back as added, mutants as the model's, shared rows, compaction."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from marbctl.engine.arena import Arena
from marbctl.engine.genome import from_genome, to_genome
from marbctl.model import Automaton
from marbctl.model.automaton import EMPTY
from marbctl.model.mutation import FRESH_OPERANDS, MUTATION_WEIGHTS, mutated
from marbctl.model.recombination import cross_parent
from marbctl.model.wire import encode, wire_size
from tests.model.strategies import automata, relatives, siblings


@settings(max_examples=100, deadline=None)
@given(st.lists(automata(max_states=6), min_size=1, max_size=6))
def test_every_genome_reads_back_as_it_was_added(family: list[Automaton]) -> None:
    arena = Arena(rows=2)  # grows on the way
    ids = [arena.add(to_genome(a)) for a in family]
    assert [from_genome(arena.genome(g)) for g in ids] == family


@settings(max_examples=100, deadline=None)
@given(automata(max_states=6))
def test_a_genome_added_again_from_itself_shares_every_row(a: Automaton) -> None:
    arena = Arena()
    g = arena.add(to_genome(a))
    before = arena.used
    again = arena.add(to_genome(a), sources=[g])
    assert from_genome(arena.genome(again)) == a
    # One more genome and its members; no state, transition or condition row.
    assert arena.used[2:] == before[2:]
    assert arena.used[:2] == (before[0] + 1, before[1] + len(a.states))


def _state_rows(arena: Arena, g: int) -> list[int]:
    lo, n = arena.arrays.genomes[g, :2]
    return arena.arrays.members[lo : lo + n].tolist()


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_automata_built_from_rows_are_the_genomes_and_share_the_rows_objects(seed: int) -> None:
    arena = Arena()
    held = np.zeros(4, dtype=np.int64)
    held[:] = arena.add(to_genome(Automaton()))
    rng = np.random.default_rng(seed)
    lineage = []
    for _ in range(30):
        arena.mutate(held, np.arange(4), rng.bit_generator.random_raw(4))
        lineage.extend(int(g) for g in held)
    built = {g: arena.automaton(g) for g in lineage}
    assert all(a == from_genome(arena.genome(g)) for g, a in built.items())
    # A state row shared by two genomes is one State object in both automata.
    a, b = built[lineage[-4]], built[lineage[-8]]
    shared = set(_state_rows(arena, lineage[-4])) & set(_state_rows(arena, lineage[-8]))
    objects = {id(s) for s in a.states} & {id(s) for s in b.states}
    assert len(objects) == len(shared)
    # Compaction renumbers the rows: what is built afterwards reads the new ones.
    keep = np.array(sorted(set(lineage[-4:])))
    renumbered = arena.compact(keep)
    for g in keep.tolist():
        assert arena.automaton(int(renumbered[g])) == built[g]


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from(FRESH_OPERANDS), st.integers(1, 8))
def test_robots_mutated_in_the_arena_carry_the_models_mutants(
    seed: int, fresh_operands: str, robots: int
) -> None:
    arena = Arena(rows=4)
    empty = arena.add(to_genome(Automaton()))
    held = np.full(robots, empty, dtype=np.int64)
    model = [Automaton()] * robots
    rng = np.random.default_rng(seed)
    order = np.arange(robots)
    for _ in range(60):
        xs = rng.bit_generator.random_raw(robots)
        before = arena.used[2]
        arena.mutate(held, order, xs, fresh_operands)  # type: ignore[arg-type]
        model = [mutated(a, int(x), fresh_operands) for a, x in zip(model, xs, strict=True)]  # type: ignore[arg-type]
        # A mutant adds at most one state row, but M3's (which changes the states into the one
        # it removes): at most a robot's states per robot.
        assert arena.used[2] - before <= sum(max(1, len(a.states)) for a in model)
    assert [from_genome(arena.genome(g)) for g in held] == model
    assert [arena.arrays.genomes[g, 3:].tolist() for g in held] == [
        [a.n_transitions, wire_size(a), len(a.reachable())] for a in model
    ]


KIND_OF_DIGIT = [k for k, w in MUTATION_WEIGHTS.items() for _ in range(w)]
# The most rows of nodes a mutant adds, where its kind bounds them: its changed state reuses every
# condition it keeps (M4's false transition needs a row unless the state has one already).
NEW_NODE_ROWS = {"M1": 0, "M2": 0, "M3": 0, "M4": 1, "M5": 0, "M6": 0}


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_a_mutant_shares_the_rows_of_what_it_keeps(seed: int) -> None:
    arena = Arena()
    held = np.array([arena.add(to_genome(Automaton()))], dtype=np.int64)
    a = Automaton()
    for x in np.random.default_rng(seed).bit_generator.random_raw(200).tolist():
        before = arena.used
        arena.mutate(held, np.arange(1), np.array([x], dtype=np.uint64))
        b = mutated(a, x)
        added = [after - was for after, was in zip(arena.used, before, strict=True)]
        kind = KIND_OF_DIGIT[x % len(KIND_OF_DIGIT)]
        if b is a:
            assert added == [0, 0, 0, 0, 0, 0]
        else:
            assert added[:2] == [1, len(b.states)]
            if kind != "M3":
                assert added[2] == (0 if kind == "M2" else 1)
            if kind in NEW_NODE_ROWS:
                assert added[5] <= NEW_NODE_ROWS[kind]
        a = b
    assert from_genome(arena.genome(int(held[0]))) == a


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.data())
def test_compaction_keeps_the_genomes_asked_for_and_drops_the_rest(
    seed: int, data: st.DataObject
) -> None:
    arena = Arena()
    held = np.zeros(4, dtype=np.int64)
    held[:] = arena.add(to_genome(Automaton()))
    rng = np.random.default_rng(seed)
    lineage = [int(held[0])]
    for _ in range(40):
        arena.mutate(held, np.arange(4), rng.bit_generator.random_raw(4))
        lineage.append(int(held[0]))
    kept = data.draw(st.lists(st.sampled_from(lineage + held.tolist()), min_size=1, unique=True))
    expected = {g: from_genome(arena.genome(g)) for g in kept}
    before = arena.used
    renumbered = arena.compact(np.array(kept))
    assert {g: from_genome(arena.genome(int(renumbered[g]))) for g in kept} == expected
    assert arena.used[0] == len(kept)
    assert all(after <= was for after, was in zip(arena.used, before, strict=True))
    # Mutating after compaction goes on from the renumbered genomes.
    g = int(renumbered[kept[0]])
    held = np.array([g], dtype=np.int64)
    arena.mutate(held, np.arange(1), np.array([123456789], dtype=np.uint64))
    assert from_genome(arena.genome(int(held[0]))) == mutated(expected[kept[0]], 123456789)


@settings(max_examples=100, deadline=None)
@given(st.lists(automata(max_states=6), min_size=1, max_size=4))
def test_each_genome_carries_the_models_counts(family: list[Automaton]) -> None:
    arena = Arena(rows=2)
    ids = [arena.add(to_genome(a), sources=[0] if i else []) for i, a in enumerate(family)]
    genomes = arena.arrays.genomes
    for g, a in zip(ids, family, strict=True):
        assert genomes[g, 3:].tolist() == [a.n_transitions, wire_size(a), len(a.reachable())]
        assert wire_size(a) == len(encode(a))


@settings(max_examples=50, deadline=None)
@given(st.lists(automata(max_states=4), max_size=3), st.integers(1, 4))
def test_the_empty_genome_written_from_python_is_the_one_append_writes(
    before: list[Automaton], rows: int
) -> None:
    arena = Arena(rows=rows)  # full at times: add_empty grows it as add does
    for a in before:
        arena.add(to_genome(a))
    used = arena.used
    written = arena.add_empty()
    assert arena.used == (used[0] + 1, *used[1:])  # one genome row, nothing else
    appended = arena.add(to_genome(EMPTY))
    genomes = arena.arrays.genomes
    assert written == appended - 1
    assert genomes[written].tolist() == genomes[appended].tolist()
    assert arena.automaton(written) == EMPTY


@st.composite
def swarms(draw: st.DrawFn) -> tuple[list[Automaton], list[list[int]], list[list[float]]]:
    """Robots' genomes (relatives or siblings, some robots sharing one), and parent groups of
    one to five distinct robots, the receiver first, with fitness values."""
    family = draw(
        st.one_of(relatives(genomes=(1, 5), ancestor_states=(0, 5), mutations=(0, 10)), siblings())
    )
    robots = draw(st.lists(st.sampled_from(family), min_size=2, max_size=8))
    groups = [
        draw(st.lists(st.integers(0, len(robots) - 1), min_size=1, max_size=5, unique=True))
        for _ in range(draw(st.integers(1, len(robots))))
    ]
    fitness = st.one_of(st.floats(-50, 50), st.integers(-3, 3).map(float))
    values = [draw(st.lists(fitness, min_size=len(g), max_size=len(g))) for g in groups]
    return robots, groups, values


@settings(max_examples=200, deadline=None)
@given(swarms(), st.integers(0, 2**32 - 1))
def test_robots_crossed_in_the_arena_get_the_models_children(
    swarm: tuple[list[Automaton], list[list[int]], list[list[float]]], seed: int
) -> None:
    robots, groups, values = swarm
    arena = Arena(rows=2)
    distinct = {id(a): arena.add(to_genome(a)) for a in robots}
    held = np.array([distinct[id(a)] for a in robots], dtype=np.int64)
    p = max(map(len, groups))
    rows = np.array([[*g, *[0] * (p - len(g))] for g in groups], dtype=np.int64)
    fitness = np.array([[*v, *[0.0] * (p - len(v))] for v in values])
    sizes = np.array([len(g) for g in groups], dtype=np.int64)
    before = held.copy()
    nodes_before = arena.used[5]
    rng = np.random.default_rng(seed)
    children, topology = arena.cross(held, rows, sizes, fitness, rng)
    model_rng = np.random.default_rng(seed)
    expected = [
        cross_parent([robots[r] for r in g], v, model_rng)
        for g, v in zip(groups, values, strict=True)
    ]
    assert (held == before).all()
    assert topology.tolist() == [t for _, t in expected]
    assert [from_genome(arena.genome(int(c))) for c in children] == [a for a, _ in expected]
    # A child equal to its topology parent is that parent's genome, as the model's is its object.
    for group, child, (a, t) in zip(groups, children, expected, strict=True):
        parent = robots[group[t]]
        assert (child == held[group[t]]) == (a == parent)
    # The same draws, in group order: both generators are where they would be.
    assert rng.bit_generator.random_raw() == model_rng.bit_generator.random_raw()
    # A child's new state writes new condition rows only for the conditions that no parent's
    # state of its id has: the others are read where a parent holds them.
    unknown = 0
    for group, (a, _) in zip(groups, expected, strict=True):
        parents = [robots[r] for r in group]
        for state in a.states:
            versions = [s for parent in parents for s in parent.states if s.id == state.id]
            if state in versions:
                continue
            known = {str(t.cond) for s in versions for t in s.transitions}
            unknown += sum(t.cond.size for t in state.transitions if str(t.cond) not in known)
    assert arena.used[5] - nodes_before <= unknown

"""Reproduction (docs/spec.md §6): clone_best and Cross."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.stats import chisquare

import marbctl
from marbctl.model import (
    TRUE,
    Automaton,
    Compare,
    Condition,
    Sensor,
    State,
    Transition,
    best_parent,
    clone_best,
    cross,
    cross_parent,
)
from tests.model.strategies import few_examples, relatives
from tests.model.test_mutation import check_valid

Shape = tuple[int | None, tuple[tuple[int, tuple[int, ...]], ...]]


def shape_of(a: Automaton) -> Shape:
    """The topology: q0, state ids in order, each with its transition targets in order."""
    return a.initial, tuple((s.id, tuple(t.to for t in s.transitions)) for s in a.states)


def kth_conditions(a: Automaton) -> dict[tuple[int, int, int], Condition]:
    """Each transition's condition keyed by (source, target, k) for the k-th parallel one."""
    out: dict[tuple[int, int, int], Condition] = {}
    for s in a.states:
        seen: Counter[int] = Counter()
        for t in s.transitions:
            out[s.id, t.to, seen[t.to]] = t.cond
            seen[t.to] += 1
    return out


def explained_by(child: Automaton, topology: Automaton, parents: list[Automaton]) -> bool:
    """Whether child is topology with labels taken from parents as Algorithm 3.3 allows."""
    if shape_of(child) != shape_of(topology):
        return False
    for s, c in zip(topology.states, child.states, strict=True):
        allowed = {(s.op, s.par)}
        if all(s.id in p for p in parents):
            allowed |= {(p.state(s.id).op, p.state(s.id).par) for p in parents}
        if (c.op, c.par) not in allowed:
            return False
    maps = [kth_conditions(p) for p in parents]
    for key, cond in kth_conditions(topology).items():
        allowed_conds = [cond]
        if all(key in m for m in maps):
            allowed_conds += [m[key] for m in maps]
        if kth_conditions(child)[key] not in allowed_conds:
            return False
    return True


def families() -> st.SearchStrategy[list[Automaton]]:
    """2-5 parents: relatives of one ancestor (a few mutations apart), sometimes a stranger."""
    return relatives(genomes=(2, 5), ancestor_states=(1, 4), mutations=(0, 6))


fitness_values = st.integers(-5, 10)


@few_examples
@given(parents=families(), data=st.data(), seed=st.integers(0, 2**32 - 1))
def test_the_child_is_a_parent_topology_with_labels_from_the_parents(
    parents: list[Automaton], data: st.DataObject, seed: int
) -> None:
    fitness = data.draw(st.lists(fitness_values, min_size=len(parents), max_size=len(parents)))
    before = [p.to_json() for p in parents]
    rng = np.random.default_rng(seed)
    for _ in range(3):
        child = cross(parents, fitness, rng)
        check_valid(child)
        assert any(explained_by(child, p, parents) for p in parents)
        eligible = [p for p, f in zip(parents, fitness, strict=True) if f > 0] or parents
        assert any(shape_of(child) == shape_of(p) for p in eligible)
    assert [p.to_json() for p in parents] == before, "parents are never changed"


@few_examples
@given(parents=families(), data=st.data(), seed=st.integers(0, 2**32 - 1))
def test_shared_objects_do_not_change_the_child(
    parents: list[Automaton], data: st.DataObject, seed: int
) -> None:
    """Cross skips states that are one object in every parent; copies must give the same child."""
    fitness = data.draw(st.lists(fitness_values, min_size=len(parents), max_size=len(parents)))
    copies = [Automaton.from_json(p.to_json()) for p in parents]
    for k in range(3):
        r1, r2 = np.random.default_rng(seed + k), np.random.default_rng(seed + k)
        assert cross(parents, fitness, r1) == cross(copies, fitness, r2)


def test_with_one_parent_cross_returns_that_parent() -> None:
    a = Automaton([State(1, "Move", 3, [Transition(TRUE, 1)])], 1)
    assert cross([a], [-3], np.random.default_rng(0)) is a
    assert cross([a, a, a], [1, 2, 3], np.random.default_rng(0)) is a
    copies = [Automaton.from_json(a.to_json()) for _ in range(3)]
    child = cross(copies, [1, 0, 2], np.random.default_rng(0))
    assert any(child is c for c in copies)


def _distinct_topologies() -> list[Automaton]:
    return [Automaton([State(i, "Move", 1) for i in range(1, n + 1)], 1) for n in (1, 2, 3, 4)]


@pytest.mark.parametrize(
    ("fitness", "expected"),
    [
        ([3, 1, 0, -2], [0.75, 0.25, 0, 0]),
        ([0, 0, 0, 0], [0.25] * 4),
        ([-1, -4, 0, -2], [0.25] * 4),
        ([0, 0, 5, 0], [0, 0, 1, 0]),
    ],
)
def test_the_topology_is_chosen_fitness_proportionally(
    fitness: list[int], expected: list[float]
) -> None:
    parents = _distinct_topologies()
    rng = np.random.default_rng(33)
    n = 4000
    counts = Counter(len(cross(parents, fitness, rng).states) for _ in range(n))
    observed = [counts[k] for k in (1, 2, 3, 4)]
    for o, e in zip(observed, expected, strict=True):
        if e == 0:
            assert o == 0
    live = [(o, e * n) for o, e in zip(observed, expected, strict=True) if e > 0]
    if len(live) > 1:
        assert chisquare([o for o, _ in live], [e for _, e in live]).pvalue > 0.01


def test_operations_of_shared_states_are_chosen_fitness_proportionally() -> None:
    a = Automaton([State(1, "Move", 10), State(2, "Stop", 1)], 1)
    b = Automaton([State(1, "TurnLeft", 10)], 1)  # same par: the command alone differs
    rng = np.random.default_rng(4)
    cells = Counter()
    for _ in range(4000):
        child = cross([a, b], [3, 1], rng)
        cells[len(child.states), child.state(1).op.value, child.state(1).par] += 1
        # state 2 exists only in a: its operation is never exchanged
        if 2 in child:
            assert (child.state(2).op, child.state(2).par) == ("Stop", 1)
    # topology and operation are chosen independently, each 3 : 1 for a
    observed = [cells[n, op, 10] for n in (2, 1) for op in ("Move", "TurnLeft")]
    expected = [4000 * p * q for p in (0.75, 0.25) for q in (0.75, 0.25)]
    assert sum(observed) == 4000
    assert chisquare(observed, expected).pvalue > 0.01


def test_parallel_transitions_are_matched_k_th_to_k_th() -> None:
    c1, c2, d1 = (Compare("<", Sensor(i), 30) for i in (1, 2, 3))
    a = Automaton([State(1, "Move", 1, [Transition(c1, 1), Transition(c2, 1)])], 1)
    b = Automaton([State(1, "Move", 1, [Transition(d1, 1)])], 1)
    rng = np.random.default_rng(8)
    firsts = Counter()
    for _ in range(2000):
        child = cross([a, b], [1, 0], rng)  # only a can be the topology
        first, second = child.states[0].transitions
        firsts[str(first.cond)] += 1
        assert second.cond == c2  # b has no second transition 1 -> 1: not shared
    assert set(firsts) == {str(c1)}  # fitness 0 never donates
    firsts.clear()
    for _ in range(2000):
        child = cross([a, b], [1, 1], rng)
        if len(child.states[0].transitions) == 2:
            firsts[str(child.states[0].transitions[0].cond)] += 1
            assert child.states[0].transitions[1].cond == c2
    assert set(firsts) == {str(c1), str(d1)}


def test_cross_is_a_function_of_the_generator_state() -> None:
    parents = _distinct_topologies()
    r1, r2 = np.random.default_rng(5), np.random.default_rng(5)
    copies = [Automaton.from_json(p.to_json()) for p in parents]
    for _ in range(50):
        assert cross(parents, [1, 2, 3, 4], r1) == cross(copies, [1, 2, 3, 4], r2)
    # One batch of 1 + max(states + transitions) uniforms per call (here 1 + 4 + 0).
    r4 = np.random.default_rng(5)
    r4.random(5)
    r3 = np.random.default_rng(5)
    cross(parents, [1, 2, 3, 4], r3)
    assert r3.random() == r4.random()


def test_cross_checks_its_arguments() -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="at least one parent"):
        cross([], [], rng)
    with pytest.raises(ValueError, match="one fitness per parent"):
        cross(_distinct_topologies(), [1, 2], rng)
    assert marbctl.cross is cross and marbctl.clone_best is clone_best


# clone_best ----------------------------------------------------------------------------------


def test_clone_best_returns_the_fittest_genome_itself() -> None:
    a, b, c, d = _distinct_topologies()
    assert clone_best([a, b, c], [1, 5, 2]) is b
    assert clone_best([a, b, c], [5, 5, 2]) is a  # a robot tied for the best keeps its own
    assert clone_best([a], [-7]) is a


def test_clone_best_breaks_other_ties_uniformly() -> None:
    a, b, c, d = _distinct_topologies()
    rng = np.random.default_rng(9)
    counts = Counter(len(clone_best([a, b, c, d], [0, 4, 4, 4], rng).states) for _ in range(3000))
    assert set(counts) == {2, 3, 4}
    assert chisquare([counts[2], counts[3], counts[4]]).pvalue > 0.01
    with pytest.raises(ValueError, match="rng"):
        clone_best([a, b, c], [0, 4, 4])


def test_clone_best_lowest_index_rule() -> None:
    a, b, c, d = _distinct_topologies()
    assert clone_best([a, b, c], [5, 5, 2], tie="lowest_index") is a
    assert clone_best([a, b, c], [1, 5, 5], tie="lowest_index") is b
    # parents[0] is the robot itself; the rule is about robot indices
    assert clone_best([a, b, c], [5, 5, 5], tie="lowest_index", indices=[7, 3, 9]) is b
    with pytest.raises(ValueError, match="one index per parent"):
        clone_best([a, b], [1, 1], tie="lowest_index", indices=[1])
    with pytest.raises(ValueError, match="tie rule"):
        clone_best([a, b], [1, 1], tie="random")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="one fitness per parent"):
        clone_best([a, b], [1])


@few_examples
@given(parents=families(), data=st.data(), seed=st.integers(0, 2**32 - 1))
def test_cross_parent_names_the_topology_parent_of_crosss_child(
    parents: list[Automaton], data: st.DataObject, seed: int
) -> None:
    fitness = data.draw(st.lists(fitness_values, min_size=len(parents), max_size=len(parents)))
    r1, r2 = np.random.default_rng(seed), np.random.default_rng(seed)
    child, t = cross_parent(parents, fitness, r1)
    assert child == cross(parents, fitness, r2)
    assert shape_of(child) == shape_of(parents[t])
    assert r1.random() == r2.random(), "both drew the same numbers"
    if any(f > 0 for f in fitness):
        assert fitness[t] > 0


@given(data=st.data(), seed=st.integers(0, 2**32 - 1))
def test_best_parent_is_the_position_clone_best_clones(data: st.DataObject, seed: int) -> None:
    parents = [Automaton() for _ in range(5)]
    fitness = data.draw(st.lists(st.integers(-2, 2), min_size=5, max_size=5))
    for tie in ("self", "lowest_index"):
        r1, r2 = np.random.default_rng(seed), np.random.default_rng(seed)
        i = best_parent(parents, fitness, r1, tie=tie)
        assert fitness[i] == max(fitness)
        assert clone_best(parents, fitness, r2, tie=tie) is parents[i]
        assert r1.random() == r2.random()


def test_a_crossed_transition_list_equal_to_a_parents_is_that_parents_tuple() -> None:
    # Relatives keep sharing objects, so the engine compiles the child's states only once.
    near = Compare("<", Sensor(1), 30)
    far = Compare(">", Sensor(2), 90)
    a = Automaton([State(1, "Move", 3, [Transition(near, 1)])], 1)
    b = Automaton([State(1, "Move", 3, [Transition(far, 1)])], 1)
    seen = set()
    rng = np.random.default_rng(5)
    for _ in range(40):
        child = cross([a, b], [1, 1], rng)
        ts = child.states[0].transitions
        assert ts is a.states[0].transitions or ts is b.states[0].transitions
        seen.add(id(ts))
    assert len(seen) == 2

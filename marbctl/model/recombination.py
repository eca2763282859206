"""Reproduction (MODEL.md §6): trivial reproduction ``clone_best`` and the Cross operator.

Both return one child for the robot whose parent group is given (``parents[0]`` is the robot
itself). Neither changes a parent. A child that equals its topology parent is that parent object
itself, so whatever was derived from it (compiled arrays, indexes) stays valid.
"""

from __future__ import annotations

from bisect import bisect_right
from collections.abc import Sequence
from itertools import accumulate
from typing import Literal

import numpy as np

from marbctl.model.automaton import (
    Automaton,
    State,
    new_automaton,
    new_state,
    new_transition,
)
from marbctl.model.condition import Condition

__all__ = ["TieRule", "clone_best", "cross"]

TieRule = Literal["self", "lowest_index"]
"""How clone_best breaks ties for the best fitness (MODEL.md §10 setting ``tie``)."""


def _check_group(parents: Sequence[Automaton], fitness: Sequence[float]) -> None:
    if not parents:
        raise ValueError("a parent group needs at least one parent")
    if len(fitness) != len(parents):
        raise ValueError(
            f"expected one fitness per parent ({len(parents)}), got {len(fitness)} values"
        )


def clone_best(
    parents: Sequence[Automaton],
    fitness: Sequence[float],
    rng: np.random.Generator | None = None,
    *,
    tie: TieRule = "self",
    indices: Sequence[int] | None = None,
) -> Automaton:
    """Trivial reproduction: the genome of the fittest parent (the object itself, not a copy).

    Args:
        parents: the group's genomes; ``parents[0]`` is the robot's own.
        fitness: the parents' fitness values, same length.
        rng: breaks ties with ``tie="self"`` when the robot itself is not among the best; only
            then is it used (one 64-bit value of its bit stream).
        tie: ``"self"`` (MODEL.md's default): a robot tied for the best keeps its own genome,
            other ties are broken uniformly at random. ``"lowest_index"``: the tied parent with
            the smallest entry in ``indices``.
        indices: the parents' robot indices for ``tie="lowest_index"`` (default: their
            positions in ``parents``).

    Raises:
        ValueError: empty group, mismatched lengths, an unknown tie rule, or a tie to break at
            random without ``rng``.
    """
    _check_group(parents, fitness)
    best = max(fitness)
    if tie == "self":
        if fitness[0] == best:
            return parents[0]
        tied = [i for i, f in enumerate(fitness) if f == best]
        if len(tied) == 1:
            return parents[tied[0]]
        if rng is None:
            raise ValueError("clone_best needs an rng to break a tie between other robots")
        return parents[tied[rng.bit_generator.random_raw() % len(tied)]]
    if tie == "lowest_index":
        order = range(len(parents)) if indices is None else indices
        if len(order) != len(parents):
            raise ValueError(f"expected one index per parent ({len(parents)}), got {len(order)}")
        tied_order = [(order[i], i) for i, f in enumerate(fitness) if f == best]
        return parents[min(tied_order)[1]]
    raise ValueError(f"unknown tie rule {tie!r} (expected 'self' or 'lowest_index')")


def _edges(a: Automaton) -> dict[int, Condition]:
    """Every transition's condition keyed by (source id, target id, k): the k-th parallel one.

    The key is packed into one int (source + 256 * target + 65536 * k) because ids are below
    256; cached in the automaton's index.
    """
    ix = a.index()
    edges: dict[int, Condition] | None = ix.get("edges")
    if edges is None:
        edges = {}
        for s in a.states:
            src = s.id
            for t in s.transitions:
                key = src + (t.to << 8)
                while key in edges:  # parallel transitions src -> to: the next k
                    key += 65536
                edges[key] = t.cond
        ix["edges"] = edges
    return edges


def cross(
    parents: Sequence[Automaton], fitness: Sequence[float], rng: np.random.Generator
) -> Automaton:
    """The Cross operator (Algorithm 3.3 with MODEL.md §6's decisions): one child.

    The child's topology is a fitness-proportionally chosen parent's. For each of its states
    whose id exists in every parent, the operation (cmd, par) is taken from a
    fitness-proportionally chosen parent; for the k-th transition id1 -> id2 of a state, if every
    parent has a k-th transition id1 -> id2, its condition is taken from a fitness-proportionally
    chosen parent. Fitness-proportional: negative fitness counts as 0; if all are 0, uniform.

    Args:
        parents: the group's genomes (``parents[0]`` is the robot's own).
        fitness: the parents' fitness values, same length.
        rng: one batch of uniform floats is drawn, of length 1 + the largest number of states
            plus transitions of any parent: the topology, then the states in order, then the
            transitions in order, each use the next value.

    Returns:
        The child; the topology parent object itself when no label changed.

    Raises:
        ValueError: empty group or mismatched lengths.
    """
    _check_group(parents, fitness)
    p = len(parents)
    if p == 1:
        return parents[0]
    weights = [f if f > 0 else 0 for f in fitness]
    total = sum(weights)
    if total <= 0:
        weights = [1] * p
        total = p
    cum = list(accumulate(weights))
    last = p - 1
    size = 1 + max(len(a.states) + a.n_transitions for a in parents)
    u = rng.random(size).tolist()

    def choose(v: float) -> int:
        # min() guards against v * total rounding up to total.
        return min(bisect_right(cum, v * total), last)

    topology = parents[choose(u[0])]
    if not topology.states:
        return topology
    used = 1

    common = topology.index()["ids"].keys()
    for a in parents:
        if a is not topology:
            common = common & a.index()["ids"].keys()

    labels: dict[int, State] = {}
    if common:
        for s in topology.states:
            if s.id in common:
                donor = parents[choose(u[used])].state(s.id)
                used += 1
                if donor is not s and (donor.op is not s.op or donor.par != s.par):
                    labels[s.id] = donor

    conditions: dict[tuple[int, int], Condition] = {}
    if topology.n_transitions:
        others = [_edges(a) for a in parents if a is not topology]
        parent_edges = [_edges(a) for a in parents]
        for i, s in enumerate(topology.states):
            if not s.transitions:
                continue
            seen: dict[int, int] = {}
            for j, t in enumerate(s.transitions):
                key = s.id + (t.to << 8)
                k = seen.get(key, 0)
                seen[key] = k + 1
                key += k << 16
                if all(key in e for e in others):
                    cond = parent_edges[choose(u[used])][key]
                    used += 1
                    if cond is not t.cond and cond != t.cond:
                        conditions[i, j] = cond

    if not labels and not conditions:
        return topology
    return _child(topology, labels, conditions)


def _child(
    topology: Automaton, labels: dict[int, State], conditions: dict[tuple[int, int], Condition]
) -> Automaton:
    states = []
    for i, s in enumerate(topology.states):
        donor = labels.get(s.id)
        transitions = s.transitions
        if conditions:
            changed = [
                new_transition(conditions[i, j], t.to) if (i, j) in conditions else t
                for j, t in enumerate(transitions)
            ]
            if any(c is not t for c, t in zip(changed, transitions, strict=True)):
                transitions = tuple(changed)
        if donor is None and transitions is s.transitions:
            states.append(s)
        else:
            op, par = (s.op, s.par) if donor is None else (donor.op, donor.par)
            states.append(new_state(s.id, op, par, transitions))
    return new_automaton(tuple(states), topology.initial)

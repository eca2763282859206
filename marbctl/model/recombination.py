"""Reproduction (docs/spec.md §6): trivial reproduction ``clone_best`` and the Cross operator.

Both return one child for the robot whose parent group is given (``parents[0]`` is the robot
itself). Neither changes a parent. A child that equals its topology parent is that parent object
itself, so whatever was derived from it (compiled arrays, indexes) stays valid.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Sequence, Set
from itertools import accumulate
from operator import is_
from typing import Literal

import numpy as np

from marbctl.model.automaton import (
    Automaton,
    State,
    Transition,
    index,
    keyed_transitions,
    new_automaton,
    new_state,
    shape,
    targets,
)

__all__ = ["TieRule", "best_parent", "clone_best", "cross", "cross_parent"]

TieRule = Literal["self", "lowest_index"]
"""How clone_best breaks ties for the best fitness (docs/spec.md §10 setting ``tie``)."""


def _check_group(parents: Sequence[object], fitness: Sequence[float]) -> None:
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

    ``parents[best_parent(parents, fitness, rng, tie=tie, indices=indices)]``; the arguments and
    errors are :func:`best_parent`'s.
    """
    return parents[best_parent(parents, fitness, rng, tie=tie, indices=indices)]


def best_parent(
    parents: Sequence[object],
    fitness: Sequence[float],
    rng: np.random.Generator | None = None,
    *,
    tie: TieRule = "self",
    indices: Sequence[int] | None = None,
) -> int:
    """The position in ``parents`` of the parent that trivial reproduction clones.

    Args:
        parents: the group's genomes (automata, or any tokens of them: only their number
            matters); ``parents[0]`` is the robot's own.
        fitness: the parents' fitness values, same length.
        rng: breaks ties with ``tie="self"`` when the robot itself is not among the best; only
            then is it used (one 64-bit value of its bit stream).
        tie: ``"self"`` (docs/spec.md's default): a robot tied for the best keeps its own genome,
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
            return 0
        tied = [i for i, f in enumerate(fitness) if f == best]
        if len(tied) == 1:
            return tied[0]
        if rng is None:
            raise ValueError("clone_best needs an rng to break a tie between other robots")
        return tied[rng.bit_generator.random_raw() % len(tied)]
    if tie == "lowest_index":
        order = range(len(parents)) if indices is None else indices
        if len(order) != len(parents):
            raise ValueError(f"expected one index per parent ({len(parents)}), got {len(order)}")
        tied_order = [(order[i], i) for i, f in enumerate(fitness) if f == best]
        return min(tied_order)[1]
    raise ValueError(f"unknown tie rule {tie!r} (expected 'self' or 'lowest_index')")


def cross(
    parents: Sequence[Automaton], fitness: Sequence[float], rng: np.random.Generator
) -> Automaton:
    """The Cross operator's child alone: ``cross_parent(parents, fitness, rng)[0]``."""
    return cross_parent(parents, fitness, rng)[0]


def cross_parent(
    parents: Sequence[Automaton], fitness: Sequence[float], rng: np.random.Generator
) -> tuple[Automaton, int]:
    """The Cross operator (Algorithm 3.3 with docs/spec.md §6's decisions): one child and the
    position in ``parents`` of the parent whose topology it has.

    The child's topology is a fitness-proportionally chosen parent's. For each of its states
    whose id exists in every parent, the operation (cmd, par) is taken from a
    fitness-proportionally chosen parent; for the k-th transition id1 -> id2 of such a state, if
    every parent has a k-th transition id1 -> id2, its condition is taken from a
    fitness-proportionally chosen parent. Fitness-proportional: negative fitness counts as 0; if
    all are 0, uniform.

    Args:
        parents: the group's genomes (``parents[0]`` is the robot's own).
        fitness: the parents' fitness values, same length.
        rng: one batch ``u = rng.random(m)`` is drawn, m = 1 + the largest number of states plus
            transitions of any parent. ``u[0]`` picks the topology; for the topology's state at
            position i, ``u[1 + i]`` picks the donor of its operation, and for its j-th
            transition ``u[1 + n_states + starts[i] + j]`` the donor of the condition (starts[i]:
            the number of transitions of the states before i). A uniform u picks the first
            parent whose cumulative weight divided by the total exceeds u. Fixed positions keep
            the child
            a function of the generator's state and the parents' values alone, whatever work is
            skipped.

    Returns:
        The child (the topology parent object itself when no label changed) and the topology
        parent's position in ``parents``.

    Raises:
        ValueError: empty group or mismatched lengths.
    """
    _check_group(parents, fitness)
    p = len(parents)
    if p == 1:
        return parents[0], 0
    weights = [f if f > 0 else 0 for f in fitness]
    if not any(weights):
        weights = [1] * p
    cum = list(accumulate(weights))
    total = cum[-1]
    # Cumulative shares, the last made infinite: bisect_right(shares, u) is the parent whose
    # share interval holds u (a zero weight has an empty interval), never one past the end.
    shares = [c / total for c in cum]
    shares[-1] = math.inf
    shapes = [a._shape or shape(a) for a in parents]
    size = 1 + max(len(a.states) + sh.starts[-1] for a, sh in zip(parents, shapes, strict=True))
    u = rng.random(size).tolist()

    t = bisect_right(shares, u[0])
    topology = parents[t]
    states = topology.states
    if not states or all(a is topology for a in parents):
        return topology, t
    top_shape = shapes[t]
    common: Set[int] = top_shape.ids.keys()
    for sh in shapes:
        if sh is not top_shape:
            common = common & sh.ids.keys()
    if not common:
        return topology, t

    n = len(states)
    starts = top_shape.starts
    maps = [_by_id(a) for a in parents]
    changed: list[State] | None = None
    for i, s in enumerate(states):
        sid = s.id
        if sid not in common:
            continue
        donor = maps[bisect_right(shares, u[1 + i])][sid]
        ts = s.transitions
        if ts:
            versions = [m[sid] for m in maps]
            for v in versions:
                if v.transitions is not ts:
                    ts = _crossed_transitions(s, versions, u, 1 + n + starts[i], shares)
                    break
        else:
            versions = [donor]
        op = donor.op
        par = donor.par
        if op is s.op and par == s.par and ts is s.transitions:
            continue
        if changed is None:
            changed = list(states)
        for v in versions:  # reuse a parent's state object where the result is one
            if v.transitions is ts and v.op is op and v.par == par:
                changed[i] = v
                break
        else:
            changed[i] = new_state(sid, op, par, ts)
    if changed is None:
        return topology, t
    return new_automaton(tuple(changed), topology.initial, top_shape), t


def _by_id(a: Automaton) -> dict[int, State]:
    """State id -> state; cached in the automaton's index (a genome is in several groups)."""
    ix = a._index or index(a)
    by_id: dict[int, State] | None = ix.get("by_id")
    if by_id is None:
        by_id = {s.id: s for s in a.states}
        ix["by_id"] = by_id
    return by_id


def _crossed_transitions(
    s: State, versions: list[State], u: list[float], base: int, shares: list[float]
) -> tuple[Transition, ...]:
    """State s's transitions with each shared condition taken from a chosen parent's version.

    ``versions[d]`` is parent d's state with s's id; ``u[base + j]`` picks the donor of the
    j-th transition's condition. A version whose targets are s's, in order, matches position by
    position (the usual case among relatives); any other is matched k-th parallel transition to
    k-th through its transitions keyed by (target, k). Donated transitions are the donor's own
    objects, and a result equal to some version's transitions is that version's tuple, so
    relatives keep sharing objects.
    """
    ts = s.transitions
    own = s._targets or targets(s)
    # The usual case: every version has s's targets in order, so the j-th transition of the
    # donor's version is the match (for a version with s's very transitions, s's own).
    if all((v._targets or targets(v)) == own for v in versions if v.transitions is not ts):
        changed: list[Transition] | None = None
        for j in range(len(ts)):
            donated = versions[bisect_right(shares, u[base + j])].transitions[j]
            t = ts[j]
            if donated is not t and donated.cond != t.cond:
                if changed is None:
                    changed = list(ts)
                changed[j] = donated
        return ts if changed is None else _shared_tuple(changed, versions)
    # Per version: None (the very same transitions), a tuple (same targets, match by position)
    # or its transitions keyed by target + 256 * k.
    matched: list[tuple[Transition, ...] | dict[int, Transition] | None] = []
    shared: Set[int] | None = None  # keys present in every keyed version
    for v in versions:
        vt = v.transitions
        if vt is ts:
            matched.append(None)
        elif (v._targets or targets(v)) == own:
            matched.append(vt)
        else:
            keyed = v._keyed or keyed_transitions(v)
            matched.append(keyed)
            shared = keyed.keys() if shared is None else shared & keyed.keys()
    changed = None
    for j, (key, t) in enumerate((s._keyed or keyed_transitions(s)).items()):
        if shared is not None and key not in shared:
            continue
        m = matched[bisect_right(shares, u[base + j])]
        if m is None:
            continue
        donated = m[j] if isinstance(m, tuple) else m[key]
        if donated is not t and donated.cond != t.cond:
            if changed is None:
                changed = list(ts)
            changed[j] = donated
    return ts if changed is None else _shared_tuple(changed, versions)


def _shared_tuple(changed: list[Transition], versions: list[State]) -> tuple[Transition, ...]:
    """``changed`` as a tuple: some version's own tuple if it holds the very same transitions."""
    n = len(changed)
    for v in versions:
        vt = v.transitions
        if len(vt) == n and all(map(is_, vt, changed)):
            return vt
    return tuple(changed)

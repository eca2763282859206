"""Reproduction (MODEL.md §6): trivial reproduction ``clone_best`` and the Cross operator.

Both return one child for the robot whose parent group is given (``parents[0]`` is the robot
itself). Neither changes a parent. A child that equals its topology parent is that parent object
itself, so whatever was derived from it (compiled arrays, indexes) stays valid.
"""

from __future__ import annotations

from bisect import bisect_right
from collections.abc import Sequence, Set
from itertools import accumulate
from typing import Literal

import numpy as np

from marbctl.model.automaton import (
    Automaton,
    State,
    Transition,
    new_automaton,
    new_state,
    new_transition,
    shape,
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


def cross(
    parents: Sequence[Automaton], fitness: Sequence[float], rng: np.random.Generator
) -> Automaton:
    """The Cross operator (Algorithm 3.3 with MODEL.md §6's decisions): one child.

    The child's topology is a fitness-proportionally chosen parent's. For each of its states
    whose id exists in every parent, the operation (cmd, par) is taken from a
    fitness-proportionally chosen parent; for the k-th transition id1 -> id2 of such a state, if
    every parent has a k-th transition id1 -> id2, its condition is taken from a
    fitness-proportionally chosen parent. Fitness-proportional: negative fitness counts as 0; if
    all are 0, uniform.

    Args:
        parents: the group's genomes (``parents[0]`` is the robot's own).
        fitness: the parents' fitness values, same length.
        rng: exactly one 64-bit value of its bit stream is consumed. It picks the topology and
            seeds a counter-based stream of uniforms (:func:`_uniform`): for the topology's
            state at position i, uniform 1 + i picks the donor of its operation; uniform
            1 + n_states + (the overall position of the transition) the donor of a condition.
            Fixed positions keep the child a function of the generator's state and the parents'
            values alone, while states that cannot change cost nothing.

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
    pick = _Picker(list(accumulate(weights)), total, rng.bit_generator.random_raw())

    topology = parents[pick(0)]
    states = topology.states
    others = [a for a in parents if a is not topology]
    if not states or not others:
        return topology

    # A state object present in every parent has the same labels everywhere: skip it. (Relatives
    # share most state objects, since the operators rebuild only what they change.)
    same = set(map(id, states))
    top_shape = topology._shape or shape(topology)
    common: Set[int] = top_shape.ids.keys()
    for a in others:
        same.intersection_update(map(id, a.states))
        common = common & (a._shape or shape(a)).ids.keys()
    if len(same) == len(states) or not common:
        return topology

    n = len(states)
    starts = top_shape.starts
    maps = [(a.states, (a._shape or shape(a)).ids) for a in parents]
    changed: list[State] | None = None
    for i, s in enumerate(states):
        sid = s.id
        if id(s) in same or sid not in common:
            continue
        versions = [st[m[sid]] for st, m in maps]
        donor = versions[pick(1 + i)]
        transitions = _crossed_transitions(s, versions, 1 + n + starts[i], pick)
        if donor.op is s.op and donor.par == s.par and transitions is s.transitions:
            continue
        if changed is None:
            changed = list(states)
        changed[i] = new_state(sid, donor.op, donor.par, transitions)
    if changed is None:
        return topology
    return new_automaton(tuple(changed), topology.initial, top_shape)


_MASK64 = (1 << 64) - 1


def _uniform(seed: int, i: int) -> float:
    """The i-th uniform float in [0, 1) of the stream seeded with a 64-bit ``seed``.

    SplitMix64's output function on ``seed + (i + 1) * golden gamma``: a counter-based generator,
    so any value of the stream costs the same few integer operations, whichever were used before.
    """
    z = (seed + (i + 1) * 0x9E3779B97F4A7C15) & _MASK64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK64
    return ((z ^ (z >> 31)) >> 11) * 2.0**-53


class _Picker:
    """Fitness-proportional choice of a parent index for the i-th decision of one Cross call."""

    __slots__ = ("cum", "total", "last", "seed")

    def __init__(self, cum: list[float], total: float, seed: int) -> None:
        self.cum = cum
        self.total = total
        self.last = len(cum) - 1
        self.seed = seed

    def __call__(self, i: int) -> int:
        v = (self.seed >> 11) * 2.0**-53 if i == 0 else _uniform(self.seed, i)
        # Zero-weight parents add nothing to cum, so bisect_right never lands on them; min()
        # guards against v * total rounding up to total.
        return min(bisect_right(self.cum, v * self.total), self.last)


def _keyed(transitions: tuple[Transition, ...]) -> dict[int, Condition]:
    """Conditions keyed by target id + 256 * k for the k-th transition to that target."""
    keyed: dict[int, Condition] = {}
    for t in transitions:
        key = t.to
        while key in keyed:
            key += 256
        keyed[key] = t.cond
    return keyed


def _crossed_transitions(
    s: State, versions: list[State], base: int, pick: _Picker
) -> tuple[Transition, ...]:
    """State s's transitions with each shared condition taken from a chosen parent's version.

    ``versions[d]`` is parent d's state with s's id; decision ``base + j`` picks the donor of the
    j-th transition's condition.
    """
    ts = s.transitions
    if not ts:
        return ts
    keyed: list[dict[int, Condition] | None] = [
        None if v.transitions is ts else _keyed(v.transitions) for v in versions
    ]
    present = [m.keys() for m in keyed if m is not None]
    if not present:
        return ts
    shared: Set[int] = present[0]
    for keys in present[1:]:
        shared = shared & keys
    if not shared:
        return ts
    changed: list[Transition] | None = None
    seen: dict[int, int] = {}
    for j, t in enumerate(ts):
        to = t.to
        k = seen.get(to, 0)
        seen[to] = k + 1
        key = to + (k << 8)
        if key not in shared:
            continue
        m = keyed[pick(base + j)]
        if m is None:
            continue
        cond = m[key]
        if cond is not t.cond and cond != t.cond:
            if changed is None:
                changed = list(ts)
            changed[j] = new_transition(cond, to)
    return ts if changed is None else tuple(changed)

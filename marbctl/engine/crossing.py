"""The Cross operator of a whole reproduction at once, decided in compiled code over the pool.

:func:`marbctl.model.recombination.cross_parent` decides, for every state of the topology parent
and every transition of it, which parent donates it, comparing the parents' versions of the
state object by object: some 35 µs a child in Python, the largest share of a Cross run. Every
genome of a group is compiled in the swarm's :class:`~marbctl.engine.compile.Pool` anyway, with
each transition's target and its condition's structure (equal structures iff equal condition
trees), which is all the decisions read. So :func:`cross_groups` decides the children of all
groups in one compiled call (:func:`cross_plans`) from the same draws, and builds in Python only
the states that change (a few), with :func:`marbctl.model.recombination.crossed_child`: about
13 µs a child when the 26 groups of the clock's reproduction share the call, 40 µs for a group
alone (``benchmarks/bench_genome.py``). The children are those of ``cross_parent``, object for
object (``tests/engine/test_crossing.py``).
"""

from __future__ import annotations

from array import array
from collections.abc import Callable, Sequence
from itertools import accumulate
from typing import Any

import numpy as np
from numba import njit, typeof

from marbctl.engine.compile import Pool
from marbctl.model.automaton import Automaton
from marbctl.model.recombination import crossed_child


@njit(cache=True)
def _pick(shares: np.ndarray, p: int, x: float) -> int:
    # bisect.bisect_right(shares[:p], x): the first parent whose cumulative share exceeds x.
    lo = 0
    hi = p
    while lo < hi:
        mid = (lo + hi) // 2
        if x < shares[mid]:
            hi = mid
        else:
            lo = mid + 1
    return lo


@njit(cache=True)
def _kth(transitions: np.ndarray, first: int, count: int, target: int, k: int) -> int:
    # The position among a state's transitions of its k-th (from 0) transition to ``target``.
    for j in range(count):
        if transitions[first + j, 0] == target:
            if k == 0:
                return j
            k -= 1
    return -1


@njit(cache=True)
def cross_plans(
    groups: np.ndarray,
    sizes: np.ndarray,
    values: np.ndarray,
    u: np.ndarray,
    u_start: np.ndarray,
    entries: np.ndarray,
    entry_start: np.ndarray,
    states: np.ndarray,
    transitions: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Cross's decisions (docs/spec.md §6, as cross_parent takes them) for every group, and the
    size of each genome in the wire encoding.

    Args:
        groups: (G, pmax) robots; group g is ``groups[g, :sizes[g]]``, the receiver first.
        sizes: (G,) group sizes.
        values: (G, pmax) the parents' fitness values.
        u: the uniform draws of all groups; group g's (cross_parent's ``u``) from ``u_start[g]``.
        entries, entry_start: the packed pool entries (marbctl.engine.compile.Entry) of the
            robots' genomes, robot r's from ``entry_start[r]`` (-1: a robot in no group).
        states, transitions: the pool's arrays.

    Returns:
        ``(topology, changes, donors, wire)``: each group's topology parent (a position in it);
        one row (group, state position, operation donor, first donor row or -1, then the
        state's position in each of the group's p parents, in the row's next p columns) per state
        of a child that differs from its topology parent's, by group and position; and, from a
        change's first donor row, one row per transition of that state: (donor, the position of
        the donated transition in the donor's version) or (-1, -1) where it keeps its own; and
        per robot, its genome's bytes in the wire encoding (marbctl.model.wire.wire_size), -1
        for a robot in no group.
    """
    wire = np.full(entry_start.shape[0], -1, dtype=np.int64)
    transition_counts = np.zeros(entry_start.shape[0], dtype=np.int64)
    for r in range(entry_start.shape[0]):
        e = entry_start[r]
        if e < 0:
            continue
        n = entries[e]
        size = 2
        for i in range(n):
            q = entries[e + 1 + n + i]
            count = states[q, 3]
            transition_counts[r] += count
            size += 4  # id, command, par, and the first byte of the transition count
            rest = count >> 7
            while rest > 0:
                size += 1
                rest >>= 7
            for j in range(states[q, 2], states[q, 2] + count):
                size += transitions[j, 4]
        wire[r] = size
    n_groups = groups.shape[0]
    pmax = groups.shape[1]
    # At most one change per state and one donor row per transition of a group's topology.
    rows = 0
    links = 0
    for g in range(n_groups):
        most_states = 0
        most_transitions = 0
        for d in range(sizes[g]):
            r = groups[g, d]
            most_states = max(most_states, entries[entry_start[r]])
            most_transitions = max(most_transitions, transition_counts[r])
        rows += most_states
        links += most_transitions
    topology = np.zeros(n_groups, dtype=np.int64)
    changes = np.empty((rows, 4 + pmax), dtype=np.int64)
    donors = np.empty((links, 2), dtype=np.int64)
    n_changes = 0
    n_donors = 0
    shares = np.empty(pmax)
    position = np.full((pmax, 256), -1, dtype=np.int64)
    version = np.empty(pmax, dtype=np.int64)
    same = np.empty(pmax, dtype=np.bool_)
    for g in range(n_groups):
        p = sizes[g]
        if p == 1:
            continue
        # Fitness-proportional: negative fitness counts as 0; if all are 0, uniform.
        positive = False
        for d in range(p):
            f = values[g, d]
            shares[d] = f if f > 0 else 0.0
            if shares[d] != 0.0:
                positive = True
        if not positive:
            for d in range(p):
                shares[d] = 1.0
        acc = 0.0
        for d in range(p):
            acc += shares[d]
            shares[d] = acc
        for d in range(p):
            shares[d] = shares[d] / acc
        shares[p - 1] = np.inf
        base = u_start[g]
        t = _pick(shares, p, u[base])
        topology[g] = t
        et = entry_start[groups[g, t]]
        n = entries[et]
        for d in range(p):
            e = entry_start[groups[g, d]]
            for q in range(256):
                position[d, q] = -1
            for i in range(entries[e]):
                position[d, entries[e + 1 + i]] = i
        start = 0  # transitions of the topology's states before state i
        for i in range(n):
            sid = entries[et + 1 + i]
            own = entries[et + 1 + n + i]
            first = states[own, 2]
            count = states[own, 3]
            u_transitions = base + 1 + n + start
            start += count
            common = True
            for d in range(p):
                if position[d, sid] < 0:
                    common = False
                    break
            if not common:
                continue
            for d in range(p):
                e = entry_start[groups[g, d]]
                version[d] = entries[e + 1 + entries[e] + position[d, sid]]
            donor = _pick(shares, p, u[base + 1 + i])
            changed = (
                states[version[donor], 0] != states[own, 0]
                or states[version[donor], 1] != states[own, 1]
            )
            donated_from = -1
            if count > 0:
                # A version with the state's targets in order matches position by position;
                # any other matches the k-th transition to a target with its own k-th.
                aligned = True
                for d in range(p):
                    v = version[d]
                    same[d] = states[v, 3] == count
                    if same[d]:
                        vf = states[v, 2]
                        for j in range(count):
                            if transitions[vf + j, 0] != transitions[first + j, 0]:
                                same[d] = False
                                break
                    aligned = aligned and same[d]
                replaced = False
                for j in range(count):
                    donors[n_donors + j, 0] = -1
                    donors[n_donors + j, 1] = -1
                    target = transitions[first + j, 0]
                    k = 0
                    if not aligned:
                        for jj in range(j):
                            if transitions[first + jj, 0] == target:
                                k += 1
                        # Only a transition every differing version has a match for.
                        everywhere = True
                        for d in range(p):
                            v = version[d]
                            if (
                                not same[d]
                                and _kth(transitions, states[v, 2], states[v, 3], target, k) < 0
                            ):
                                everywhere = False
                                break
                        if not everywhere:
                            continue
                    d = _pick(shares, p, u[u_transitions + j])
                    v = version[d]
                    at = j if same[d] else _kth(transitions, states[v, 2], states[v, 3], target, k)
                    if transitions[states[v, 2] + at, 3] != transitions[first + j, 3]:
                        donors[n_donors + j, 0] = d
                        donors[n_donors + j, 1] = at
                        replaced = True
                if replaced:
                    donated_from = n_donors
                    n_donors += count
            if changed or donated_from >= 0:
                changes[n_changes, 0] = g
                changes[n_changes, 1] = i
                changes[n_changes, 2] = donor
                changes[n_changes, 3] = donated_from
                for d in range(p):
                    changes[n_changes, 4 + d] = position[d, sid]
                n_changes += 1
    return topology, changes[:n_changes], donors[:n_donors], wire


_TYPED: dict[str, Callable[..., Any]] = {}


def _typed(function: Any, args: tuple[Any, ...]) -> Callable[..., Any]:
    """``function``'s machine code for arguments of the types of ``args``, compiled (or loaded
    from numba's cache) on first use: calling it skips the dispatcher's typing of the arguments.
    Every call of cross_groups passes the same types."""
    typed = _TYPED.get(function.__name__)
    if typed is None:
        typed = _TYPED[function.__name__] = function.compile(tuple(typeof(a) for a in args))
    return typed


def cross_groups(
    pool: Pool,
    genomes: Sequence[Automaton],
    groups: Sequence[Sequence[int]],
    values: Sequence[Sequence[float]],
    rngs: Sequence[np.random.Generator],
) -> tuple[list[tuple[Automaton, int]], list[int]]:
    """``[cross_parent([genomes[j] for j in group], values[g], rngs[g]) for g, group in ...]``,
    drawing the same values in the same order, decided by :func:`cross_plans`.

    Args:
        pool: the swarm's pool; the groups' genomes are compiled into it (if not yet) and its
            arrays flushed.
        genomes: every robot's genome.
        groups: the parent groups, robot indices, the receiver first.
        values: each group's fitness values, in its order.
        rngs: each group's generator (the same object for all under the clock).

    Returns:
        Per group, the child and the position in the group of its topology parent; and per
        robot, its genome's wire size (marbctl.model.wire.wire_size), -1 for a robot in no group.

    Raises:
        ValueError: the pool leaves the structures out (``Pool(cross=False)``).
    """
    if not pool.cross:
        raise ValueError(
            "Cross reads the conditions' structures: the pool must be Pool(cross=True)"
        )
    if not groups:
        return [], [-1] * len(genomes)
    entry_start = [-1] * len(genomes)
    total = [0] * len(genomes)  # states plus transitions: what cross_parent draws for
    packed = array("q")
    automaton = pool.automaton
    for group in groups:
        for r in group:
            if entry_start[r] < 0:
                entry = automaton(genomes[r])
                entry_start[r] = len(packed)
                packed.extend(entry.packed)
                total[r] = entry.size
    pool.flush()
    sizes = list(map(len, groups))
    pmax = max(sizes)
    draws = [
        1 + max(map(total.__getitem__, group)) if p > 1 else 0
        for group, p in zip(groups, sizes, strict=True)
    ]
    if all(rng is rngs[0] for rng in rngs):
        u = rngs[0].random(sum(draws))  # the groups' draws in turn, as one
    else:
        u = np.concatenate([rng.random(n) for rng, n in zip(rngs, draws, strict=True)])
    planned = (
        np.array(
            [[*group, *[0] * (pmax - p)] for group, p in zip(groups, sizes, strict=True)],
            dtype=np.int64,
        ),
        np.array(sizes, dtype=np.int64),
        np.array(
            [[*v, *[0.0] * (pmax - p)] for v, p in zip(values, sizes, strict=True)],
            dtype=np.float64,
        ),
        u,
        np.array(list(accumulate(draws, initial=0)), dtype=np.int64),
        np.frombuffer(packed, dtype=np.int64),
        np.array(entry_start, dtype=np.int64),
        pool.states,
        pool.transitions,
    )
    topology, changes, donors, wire = _typed(cross_plans, planned)(*planned)
    by_group: list[list[tuple[int, int, int, list[int]]]] = [[] for _ in groups]
    for g, i, donor, first, *positions in changes.tolist():
        by_group[g].append((i, donor, first, positions[: sizes[g]]))
    links: list[list[int]] = donors.tolist()
    children = []
    for g, (group, t) in enumerate(zip(groups, topology.tolist(), strict=True)):
        parents = [genomes[j] for j in group]
        if by_group[g]:
            children.append((crossed_child(parents, t, by_group[g], links), t))
        else:
            children.append((parents[t], t))
    return children, wire.tolist()

"""The genomes of a swarm in one set of growing arrays, appended to by compiled operators.

Step 1 of docs/engine-arrays.md. A genome is an id, a row of ``genomes``; genomes are never
changed once appended, so a robot, its Memory Genome and its neighbours hold ids, and consecutive
genomes share rows as the model's automata share objects:

- ``genomes`` (G, 3) int32: first row of ``members``, number of states, initial state id (0 for
  the genome without states).
- ``members``: the genome's states, rows of ``states``, in the automaton's order.
- ``states`` (S, 5) int32: id, command, par, first row of ``transitions``, number of transitions.
- ``transitions`` (T, 3) int32: target id, first row of ``nodes``, number of rows: the condition
  in preorder, as in :mod:`marbctl.engine.genome`.
- ``nodes`` (N, 3) int32: condition rows (:mod:`marbctl.engine.genome`).
- ``used`` (5,) int64: the rows in use of each of the five arrays, in that order.

An appended genome reuses the state rows of the genomes it came from (a mutant's source, a Cross
child's parents) for every state equal to one of theirs with its id, and a new state reuses the
condition rows of a transition of such a state wherever they are equal (the transition at the
same position is tried first); so a mutation adds one state row at most (M3, which drops the
transitions into the state it removes, changes more). Compiled functions never grow the arrays:
one that lacks room returns -1 without writing, and :func:`grown` makes room (``Arena``'s
methods do both). :func:`compact` keeps only the genomes asked for, renumbered.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numba import njit

from marbctl.engine.genome import Genome, mutate_arrays
from marbctl.model.mutation import FreshOperands

_GENOMES, _MEMBERS, _STATES, _TRANSITIONS, _NODES = range(5)


class Arrays(NamedTuple):
    """The arena's arrays (module docstring)."""

    genomes: np.ndarray
    members: np.ndarray
    states: np.ndarray
    transitions: np.ndarray
    nodes: np.ndarray
    used: np.ndarray


def empty(rows: int = 64) -> Arrays:
    """An arena without genomes, with room for ``rows`` rows of each kind."""
    return Arrays(
        np.zeros((rows, 3), dtype=np.int32),
        np.zeros(rows, dtype=np.int32),
        np.zeros((rows, 5), dtype=np.int32),
        np.zeros((rows, 3), dtype=np.int32),
        np.zeros((rows, 3), dtype=np.int32),
        np.zeros(5, dtype=np.int64),
    )


def grown(a: Arrays) -> Arrays:
    """The arena with twice the room of each kind of row, its rows as they were."""

    def twice(x: np.ndarray) -> np.ndarray:
        out = np.zeros((2 * len(x), *x.shape[1:]), dtype=x.dtype)
        out[: len(x)] = x
        return out

    return Arrays(
        twice(a.genomes),
        twice(a.members),
        twice(a.states),
        twice(a.transitions),
        twice(a.nodes),
        a.used.copy(),
    )


@njit(cache=True)
def extract(
    genomes: np.ndarray,
    members: np.ndarray,
    states: np.ndarray,
    transitions: np.ndarray,
    nodes: np.ndarray,
    g: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """Genome g as :class:`~marbctl.engine.genome.Genome` arrays (states, first, targets,
    starts, nodes) and its initial id."""
    lo = genomes[g, 0]
    n = genomes[g, 1]
    n_transitions = 0
    n_nodes = 0
    for i in range(n):
        s = members[lo + i]
        n_transitions += states[s, 4]
        for t in range(states[s, 3], states[s, 3] + states[s, 4]):
            n_nodes += transitions[t, 2]
    out_states = np.empty((n, 3), dtype=np.int32)
    first = np.empty(n + 1, dtype=np.int32)
    targets = np.empty(n_transitions, dtype=np.int32)
    starts = np.empty(n_transitions + 1, dtype=np.int32)
    out_nodes = np.empty((n_nodes, 3), dtype=np.int32)
    j = 0
    k = 0
    first[0] = 0
    starts[0] = 0
    for i in range(n):
        s = members[lo + i]
        out_states[i, 0] = states[s, 0]
        out_states[i, 1] = states[s, 1]
        out_states[i, 2] = states[s, 2]
        for t in range(states[s, 3], states[s, 3] + states[s, 4]):
            targets[j] = transitions[t, 0]
            size = transitions[t, 2]
            out_nodes[k : k + size] = nodes[transitions[t, 1] : transitions[t, 1] + size]
            k += size
            j += 1
            starts[j] = k
        first[i + 1] = j
    return out_states, first, targets, starts, out_nodes, genomes[g, 2]


@njit(cache=True)
def _same_rows(a: np.ndarray, a_lo: int, b: np.ndarray, b_lo: int, size: int) -> bool:
    k = 0
    while (
        k < size
        and a[a_lo + k, 0] == b[b_lo + k, 0]
        and a[a_lo + k, 1] == b[b_lo + k, 1]
        and a[a_lo + k, 2] == b[b_lo + k, 2]
    ):
        k += 1
    return k == size


@njit(cache=True)
def _same_state(
    states: np.ndarray,
    transitions: np.ndarray,
    nodes: np.ndarray,
    row: int,
    g_states: np.ndarray,
    first: np.ndarray,
    targets: np.ndarray,
    starts: np.ndarray,
    g_nodes: np.ndarray,
    i: int,
) -> bool:
    """Whether state row ``row`` of the arena is state i of the genome arrays."""
    count = first[i + 1] - first[i]
    if (
        states[row, 0] != g_states[i, 0]
        or states[row, 1] != g_states[i, 1]
        or states[row, 2] != g_states[i, 2]
        or states[row, 4] != count
    ):
        return False
    for j in range(count):
        t = states[row, 3] + j
        jj = first[i] + j
        size = starts[jj + 1] - starts[jj]
        if transitions[t, 0] != targets[jj] or transitions[t, 2] != size:
            return False
        if not _same_rows(nodes, transitions[t, 1], g_nodes, starts[jj], size):
            return False
    return True


@njit(cache=True)
def _equal_condition(
    transitions: np.ndarray,
    nodes: np.ndarray,
    first: int,
    count: int,
    j: int,
    g_nodes: np.ndarray,
    lo: int,
    size: int,
) -> int:
    """A transition row of ``first:first + count`` whose condition is rows ``lo:lo + size`` of
    ``g_nodes``, the j-th first (where a mutant keeps it), -1 if none."""
    for k in range(count):
        t = first + (j + k) % count
        if transitions[t, 2] == size and _same_rows(nodes, transitions[t, 1], g_nodes, lo, size):
            return t
    return -1


@njit(cache=True)
def append(
    genomes: np.ndarray,
    members: np.ndarray,
    states: np.ndarray,
    transitions: np.ndarray,
    nodes: np.ndarray,
    used: np.ndarray,
    g_states: np.ndarray,
    first: np.ndarray,
    targets: np.ndarray,
    starts: np.ndarray,
    g_nodes: np.ndarray,
    initial: int,
    sources: np.ndarray,
) -> int:
    """Append the genome of these arrays, reusing the rows of the genomes ``sources`` (module
    docstring); its id, or -1 (nothing written) if some array lacks room."""
    n = len(g_states)
    # Per state: the row reused (>= 0), or -1 - (the source row whose conditions may be reused,
    # or -1 - (-1) = 0 for none) for a new row.
    rows = np.empty(n, dtype=np.int64)
    new_states = 0
    new_transitions = 0
    new_nodes = 0
    for i in range(n):
        sid = g_states[i, 0]
        reused = -1
        similar = -1
        for d in range(len(sources)):
            lo = genomes[sources[d], 0]
            for m in range(genomes[sources[d], 1]):
                row = members[lo + m]
                if states[row, 0] != sid:
                    continue
                if _same_state(
                    states, transitions, nodes, row, g_states, first, targets, starts, g_nodes, i
                ):
                    reused = row
                elif similar < 0:
                    similar = row
                break
            if reused >= 0:
                break
        if reused >= 0:
            rows[i] = reused
            continue
        rows[i] = -2 - similar
        new_states += 1
        new_transitions += first[i + 1] - first[i]
        for jj in range(first[i], first[i + 1]):
            new_nodes += starts[jj + 1] - starts[jj]
    if (
        used[_GENOMES] + 1 > len(genomes)
        or used[_MEMBERS] + n > len(members)
        or used[_STATES] + new_states > len(states)
        or used[_TRANSITIONS] + new_transitions > len(transitions)
        or used[_NODES] + new_nodes > len(nodes)
    ):
        return -1
    for i in range(n):
        if rows[i] >= 0:
            continue
        similar = -2 - rows[i]
        similar_first = states[similar, 3] if similar >= 0 else 0
        similar_count = states[similar, 4] if similar >= 0 else 0
        row = used[_STATES]
        used[_STATES] += 1
        states[row, 0] = g_states[i, 0]
        states[row, 1] = g_states[i, 1]
        states[row, 2] = g_states[i, 2]
        states[row, 3] = used[_TRANSITIONS]
        states[row, 4] = first[i + 1] - first[i]
        for j in range(first[i + 1] - first[i]):
            jj = first[i] + j
            size = starts[jj + 1] - starts[jj]
            t = used[_TRANSITIONS]
            used[_TRANSITIONS] += 1
            transitions[t, 0] = targets[jj]
            transitions[t, 2] = size
            shared = (
                -1
                if similar < 0
                else _equal_condition(
                    transitions, nodes, similar_first, similar_count, j, g_nodes, starts[jj], size
                )
            )
            if shared >= 0:
                transitions[t, 1] = transitions[shared, 1]
            else:
                transitions[t, 1] = used[_NODES]
                nodes[used[_NODES] : used[_NODES] + size] = g_nodes[starts[jj] : starts[jj + 1]]
                used[_NODES] += size
        rows[i] = row
    g = used[_GENOMES]
    used[_GENOMES] += 1
    genomes[g, 0] = used[_MEMBERS]
    genomes[g, 1] = n
    genomes[g, 2] = initial
    for i in range(n):
        members[used[_MEMBERS] + i] = rows[i]
    used[_MEMBERS] += n
    return g


@njit(cache=True)
def mutate_robots(
    genomes: np.ndarray,
    members: np.ndarray,
    states: np.ndarray,
    transitions: np.ndarray,
    nodes: np.ndarray,
    used: np.ndarray,
    held: np.ndarray,
    robots: np.ndarray,
    xs: np.ndarray,
    done: int,
    balanced: bool,
) -> int:
    """Mutate the genome ``held[r]`` of each robot r of ``robots`` from ``done`` on with its value
    of ``xs`` (``model.mutation.mutated``), writing the mutant's id into ``held``; the number of
    robots done, fewer than all if the arena lacked room for the next one's mutant."""
    sources = np.empty(1, dtype=np.int64)
    for k in range(done, len(robots)):
        r = robots[k]
        g = held[r]
        s, f, t, st, n, initial = extract(genomes, members, states, transitions, nodes, g)
        s, f, t, st, n, initial, changed = mutate_arrays(s, f, t, st, n, initial, xs[k], balanced)
        if not changed:
            continue
        sources[0] = g
        mutant = append(
            genomes, members, states, transitions, nodes, used, s, f, t, st, n, initial, sources
        )
        if mutant < 0:
            return k
        held[r] = mutant
    return len(robots)


@njit(cache=True)
def compact(
    genomes: np.ndarray,
    members: np.ndarray,
    states: np.ndarray,
    transitions: np.ndarray,
    nodes: np.ndarray,
    used: np.ndarray,
    keep: np.ndarray,
    out_genomes: np.ndarray,
    out_members: np.ndarray,
    out_states: np.ndarray,
    out_transitions: np.ndarray,
    out_nodes: np.ndarray,
    out_used: np.ndarray,
) -> None:
    """Copy the genomes ``keep`` (distinct ids), in that order, and only the rows they use, into
    the empty ``out`` arrays, which have room for them."""
    state_row = np.full(used[_STATES], -1, dtype=np.int64)
    node_row = np.full(used[_NODES], -1, dtype=np.int64)
    for k in range(len(keep)):
        g = keep[k]
        out_genomes[k, 0] = out_used[_MEMBERS]
        out_genomes[k, 1] = genomes[g, 1]
        out_genomes[k, 2] = genomes[g, 2]
        for m in range(genomes[g, 1]):
            s = members[genomes[g, 0] + m]
            if state_row[s] < 0:
                row = out_used[_STATES]
                out_used[_STATES] += 1
                state_row[s] = row
                out_states[row] = states[s]
                out_states[row, 3] = out_used[_TRANSITIONS]
                for t in range(states[s, 3], states[s, 3] + states[s, 4]):
                    tt = out_used[_TRANSITIONS]
                    out_used[_TRANSITIONS] += 1
                    out_transitions[tt] = transitions[t]
                    lo = transitions[t, 1]
                    if node_row[lo] < 0:
                        node_row[lo] = out_used[_NODES]
                        size = transitions[t, 2]
                        out_nodes[out_used[_NODES] : out_used[_NODES] + size] = nodes[
                            lo : lo + size
                        ]
                        out_used[_NODES] += size
                    out_transitions[tt, 1] = node_row[lo]
            out_members[out_used[_MEMBERS]] = state_row[s]
            out_used[_MEMBERS] += 1
    out_used[_GENOMES] = len(keep)


class Arena:
    """A swarm's genomes (module docstring), growing as operators append to them."""

    def __init__(self, rows: int = 64) -> None:
        self.arrays = empty(rows)

    @property
    def used(self) -> tuple[int, ...]:
        """The rows in use of genomes, members, states, transitions and nodes."""
        return tuple(int(n) for n in self.arrays.used)

    def add(self, g: Genome, sources: Sequence[int] = ()) -> int:
        """Append the genome ``g``, reusing the rows of the genomes ``sources``; its id."""
        keys = np.array(sources, dtype=np.int64)
        while True:
            a = self.arrays
            added = append(*a, *g[:5], g.initial, keys)
            if added >= 0:
                return int(added)
            self.arrays = grown(a)

    def genome(self, g: int) -> Genome:
        """Genome g as arrays."""
        states, first, targets, starts, nodes, initial = extract(*self.arrays[:5], g)
        return Genome(states, first, targets, starts, nodes, int(initial))

    def mutate(
        self,
        held: np.ndarray,
        robots: np.ndarray,
        xs: np.ndarray,
        fresh_operands: FreshOperands = "balanced",
    ) -> None:
        """Mutate robot r's genome ``held[r]`` for each r of ``robots`` with its value of
        ``xs``, in order, in one compiled call (more if the arena must grow)."""
        done = 0
        balanced = fresh_operands == "balanced"
        while True:
            done = mutate_robots(*self.arrays, held, robots, xs, done, balanced)
            if done == len(robots):
                return
            self.arrays = grown(self.arrays)

    def compact(self, keep: np.ndarray) -> np.ndarray:
        """Keep only the genomes ``keep``; the new id of each kept genome, by old id (-1 for the
        others)."""
        keep = np.unique(keep)
        a = self.arrays
        rows = max(64, *(int(n) for n in a.used))
        out = empty(rows)
        compact(*a, keep.astype(np.int64), *out)
        self.arrays = out
        renumbered = np.full(len(a.genomes), -1, dtype=np.int64)
        renumbered[keep] = np.arange(len(keep))
        return renumbered

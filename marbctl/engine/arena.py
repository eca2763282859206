"""The genomes of a swarm in one set of growing arrays, appended to by compiled operators.

The engine's genomes (docs/engine-arrays.md). A genome is an id, a row of ``genomes``; genomes
are never changed once appended, so a robot, its Memory Genome and its neighbours hold ids, and
consecutive genomes share rows as the model's automata share objects:

- ``genomes`` (G, 6) int32: first row of ``members``, number of states, initial state id (0 for
  the genome without states), number of transitions, size in bytes in the wire encoding
  (:mod:`marbctl.model.wire`), number of states reachable from the initial one.
- ``members``: the genome's states, rows of ``states``, in the automaton's order.
- ``states`` (S, 7) int32: command, par, first row of ``transitions``, number of transitions, the
  bit set of the sensors its conditions read (bit k - 1 for h_k), id, bytes in the wire
  encoding.
- ``transitions`` (T, 5) int32: target id, first row of ``code``, number of code rows, first row
  of ``nodes``, number of node rows.
- ``code`` (C, 3) int32: each condition compiled for the kernel (:func:`_compile`): in postfix,
  children before their AND/OR, one row (opcode, x, y) per node, a comparison's operands a
  number 1..255 or -k for sensor h_k (opcodes and commands are :mod:`marbctl.engine.kernel`'s).
- ``nodes`` (N, 3) int32: each condition in preorder (:mod:`marbctl.engine.genome`), what the
  operators read.
- ``used`` (6,) int64: the rows in use of each of the six arrays, in that order.

The first five columns of ``states`` and the first three of ``transitions``, with ``code``, are
what the kernel reads (:class:`marbctl.engine.kernel.Program`): a robot's map from state id to
row points into ``states``.

An appended genome reuses the state rows of the genomes it came from (a mutant's source, a Cross
child's parents) for every state equal to one of theirs with its id, and a new state reuses the
condition rows of a transition of such a state wherever they are equal (the transition at the
same position is tried first); so a mutation adds one state row at most (M3, which drops the
transitions into the state it removes, changes more). A mutant that changes or adds one state
only (every mutation but M2 and M3) is written from the rows of the state it edits, without
reading the genome out or that search: its other rows are its source's, position for position
(:func:`mutate_one`). Compiled functions never grow
the arrays: one that lacks room returns -1 without writing, and :func:`grown` makes room
(``Arena``'s methods do both). :func:`compact` keeps only the genomes asked for, renumbered.

:func:`mutate_robots` and :func:`cross_robots` apply the operators to many robots in one compiled
call, reading each operator's draws from raw 64-bit values of the run's generator
(docs/engine-arrays.md): a mutation takes one, a Cross child of a group of p > 1 takes 1 plus the
largest number of states and transitions of its parents, each read as ``rng.random()`` reads it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numba import njit

from marbctl.engine import codes as k
from marbctl.engine.genome import (
    KIND_AND,
    KIND_COMPARE,
    KIND_FALSE,
    KIND_OR,
    KIND_TRUE,
    Genome,
    added_state,
    condition_of,
    condition_pick,
    cross_arrays,
    kind_of,
    mutate_arrays,
    mutated_condition,
    shifted_par,
    state_pick,
)
from marbctl.model.automaton import (
    COMMANDS,
    MAX_STATES,
    Automaton,
    State,
    new_automaton,
    new_state,
    new_transition,
)
from marbctl.model.condition import Condition
from marbctl.model.mutation import FreshOperands

#: The files this module's compiled code compiles in (marbctl.engine.compiled).
COMPILED_IN = {
    "engine/codes.py": "5c94b703a5e33722ab138d016b60d0b6b8ab9554bd4912a78c1e60e185c6563b",
    "engine/genome.py": "82487dfaa2e9b39f41048b28fb02d535c57f4b47a6ebd04bb4fe6b13496cef72",
}

# Rows in use, by array (``used``).
_GENOMES, _MEMBERS, _STATES, _TRANSITIONS, _CODE, _NODES = range(6)
# Columns of ``states`` and ``transitions``.
_COMMAND, _PAR, _FIRST, _COUNT, _MASK, _ID, _WIRE = range(7)
_AT, _N_STATES, _INITIAL, _N_TRANSITIONS, _BYTES, _REACHABLE = range(6)
_TARGET, _CODE_AT, _CODE_ROWS, _NODES_AT, _NODE_ROWS = range(5)
# A genome's bytes in the wire encoding before its states: the state count and q0's id.
_EMPTY_WIRE_BYTES = 2
# What a compiled AND/OR node is (_compile): one operand's result, or both's and its own word.
_LEFT, _RIGHT, _BOTH = range(3)
# The atomic mutations by kind (marbctl.engine.genome.kind_of): M1, M4..M6 on a state's rows
# (_state_mutant); M7..M11, from _FIRST_CONDITION_KIND on, change one condition.
_M1, _M4, _M5, _M6 = 0, 3, 4, 5
_FIRST_CONDITION_KIND = 6


class Arrays(NamedTuple):
    """The arena's arrays (module docstring)."""

    genomes: np.ndarray
    members: np.ndarray
    states: np.ndarray
    transitions: np.ndarray
    code: np.ndarray
    nodes: np.ndarray
    used: np.ndarray


def empty(rows: int = 64) -> Arrays:
    """An arena without genomes, with room for ``rows`` rows of each kind."""
    return Arrays(
        np.zeros((rows, 6), dtype=np.int32),
        np.zeros(rows, dtype=np.int32),
        np.zeros((rows, 7), dtype=np.int32),
        np.zeros((rows, 5), dtype=np.int32),
        np.zeros((rows, 3), dtype=np.int32),
        np.zeros((rows, 3), dtype=np.int32),
        np.zeros(6, dtype=np.int64),
    )


def _twice(x: np.ndarray) -> np.ndarray:
    out = np.zeros((2 * len(x), *x.shape[1:]), dtype=x.dtype)
    out[: len(x)] = x
    return out


def grown(a: Arrays) -> Arrays:
    """The arena with twice the room of each kind of row that is at least half used (of every
    kind if none is), its rows as they were."""
    arrays = a[:-1]
    full = [int(n) >= len(x) // 2 for n, x in zip(a.used, arrays, strict=True)]
    if not any(full):
        full = [True] * len(arrays)
    genomes, members, states, transitions, code, nodes = (
        _twice(x) if f else x for x, f in zip(arrays, full, strict=True)
    )
    return Arrays(genomes, members, states, transitions, code, nodes, a.used.copy())


@njit(cache=True)
def extract(
    a: Arrays, g: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """Genome g as :class:`~marbctl.engine.genome.Genome` arrays (states, first, targets,
    starts, nodes) and its initial id."""
    genomes, members, states, transitions, _, nodes, _ = a
    lo = genomes[g, _AT]
    n = genomes[g, _N_STATES]
    n_transitions = 0
    n_nodes = 0
    for i in range(n):
        s = members[lo + i]
        n_transitions += states[s, _COUNT]
        for t in range(states[s, _FIRST], states[s, _FIRST] + states[s, _COUNT]):
            n_nodes += transitions[t, _NODE_ROWS]
    out_states = np.empty((n, 3), dtype=np.int32)
    first = np.empty(n + 1, dtype=np.int32)
    targets = np.empty(n_transitions, dtype=np.int32)
    starts = np.empty(n_transitions + 1, dtype=np.int32)
    out_nodes = np.empty((n_nodes, 3), dtype=np.int32)
    j = 0
    m = 0
    first[0] = 0
    starts[0] = 0
    for i in range(n):
        s = members[lo + i]
        out_states[i, 0] = states[s, _ID]
        out_states[i, 1] = states[s, _COMMAND]
        out_states[i, 2] = states[s, _PAR]
        for t in range(states[s, _FIRST], states[s, _FIRST] + states[s, _COUNT]):
            targets[j] = transitions[t, _TARGET]
            size = transitions[t, _NODE_ROWS]
            at = transitions[t, _NODES_AT]
            out_nodes[m : m + size] = nodes[at : at + size]
            m += size
            j += 1
            starts[j] = m
        first[i + 1] = j
    return out_states, first, targets, starts, out_nodes, genomes[g, _INITIAL]


@njit(cache=True, inline="always")
def _same_rows(a: np.ndarray, a_lo: int, b: np.ndarray, b_lo: int, size: int) -> bool:
    r = 0
    while (
        r < size
        and a[a_lo + r, 0] == b[b_lo + r, 0]
        and a[a_lo + r, 1] == b[b_lo + r, 1]
        and a[a_lo + r, 2] == b[b_lo + r, 2]
    ):
        r += 1
    return r == size


@njit(cache=True, inline="always")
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
        states[row, _ID] != g_states[i, 0]
        or states[row, _COMMAND] != g_states[i, 1]
        or states[row, _PAR] != g_states[i, 2]
        or states[row, _COUNT] != count
    ):
        return False
    for j in range(count):
        t = states[row, _FIRST] + j
        jj = first[i] + j
        size = starts[jj + 1] - starts[jj]
        if transitions[t, _TARGET] != targets[jj] or transitions[t, _NODE_ROWS] != size:
            return False
        if not _same_rows(nodes, transitions[t, _NODES_AT], g_nodes, starts[jj], size):
            return False
    return True


@njit(cache=True, inline="always")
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
    for r in range(count):
        t = first + (j + r) % count
        if transitions[t, _NODE_ROWS] == size and _same_rows(
            nodes, transitions[t, _NODES_AT], g_nodes, lo, size
        ):
            return t
    return -1


@njit(cache=True)
def _compile(g_nodes: np.ndarray, lo: int, size: int, code: np.ndarray, at: int) -> int:
    """Write the condition of preorder rows ``lo:lo + size`` at row ``at`` of ``code`` in
    postfix, children before their AND/OR; the number of rows written.

    The constant operands that M8 wraps around a condition fold away exactly ((c AND true) = c,
    (c AND false) = false, (c OR false) = c, (c OR true) = true), so such a node costs neither
    rows nor evaluation time in the kernel."""
    # Reverse preorder: a node meets its left operand's result on top of the stack and its right
    # operand's below. Each result is (first row of its words in scratch, words, value: 0 or 1
    # for a constant, -1 otherwise); a node's words are its operands' copied, then its own.
    scratch = np.empty((size * size + 1, 3), dtype=np.int32)
    used = 0
    stack = np.empty((size, 3), dtype=np.int64)
    top = 0
    for p in range(lo + size - 1, lo - 1, -1):
        kind = g_nodes[p, 0]
        if kind != KIND_AND and kind != KIND_OR:
            if kind <= KIND_TRUE:
                scratch[used, 0] = k.OP_TRUE if kind == KIND_TRUE else k.OP_FALSE
                scratch[used, 1] = 0
                scratch[used, 2] = 0
                value = kind
            else:
                scratch[used, 0] = k.OP_LT + kind - KIND_COMPARE  # both in OPERATORS order
                scratch[used, 1] = g_nodes[p, 1]
                scratch[used, 2] = g_nodes[p, 2]
                value = -1
            stack[top, 0] = used
            stack[top, 1] = 1
            stack[top, 2] = value
            top += 1
            used += 1
            continue
        # The operands' results as scalars (arrays would be allocations per node); the right
        # one's row is where the node's result goes.
        top -= 1
        left_at, left_words, left_value = stack[top, 0], stack[top, 1], stack[top, 2]
        top -= 1
        right_at, right_words, right_value = stack[top, 0], stack[top, 1], stack[top, 2]
        absorbing = 0 if kind == KIND_AND else 1
        if left_value == absorbing:
            take = _LEFT
        elif left_value == 1 - absorbing or right_value == absorbing:
            take = _RIGHT
        elif right_value == 1 - absorbing:
            take = _LEFT
        else:
            take = _BOTH
        if take == _LEFT:
            stack[top, 0] = left_at
            stack[top, 1] = left_words
            stack[top, 2] = left_value
        elif take == _BOTH:
            start = used
            scratch[used : used + left_words] = scratch[left_at : left_at + left_words]
            used += left_words
            scratch[used : used + right_words] = scratch[right_at : right_at + right_words]
            used += right_words
            scratch[used, 0] = k.OP_AND if kind == KIND_AND else k.OP_OR
            scratch[used, 1] = 0
            scratch[used, 2] = 0
            used += 1
            stack[top, 0] = start
            stack[top, 1] = used - start
            stack[top, 2] = -1
        top += 1
    words = stack[0, 1]
    code[at : at + words] = scratch[stack[0, 0] : stack[0, 0] + words]
    return words


@njit(cache=True, inline="always")
def _mask(code: np.ndarray, at: int, words: int) -> int:
    """The bit set of the sensors that code rows ``at:at + words`` read (bit k - 1 for h_k): what
    the kernel's lazy sensing computes for a robot in a state with these conditions."""
    mask = 0
    for w in range(at, at + words):
        if code[w, 0] >= k.OP_LT and code[w, 0] <= k.OP_DISSIM:
            if code[w, 1] < 0:
                mask |= 1 << (-code[w, 1] - 1)
            if code[w, 2] < 0:
                mask |= 1 << (-code[w, 2] - 1)
    return mask


@njit(cache=True, inline="always")
def _write_state(
    a: Arrays,
    g_states: np.ndarray,
    first: np.ndarray,
    targets: np.ndarray,
    starts: np.ndarray,
    g_nodes: np.ndarray,
    i: int,
    alike: np.ndarray,
) -> int:
    """Write state i of the genome arrays as a new state row, reusing the condition rows of the
    state rows ``alike`` (tried in order, -1 for none) wherever equal; its row. The caller made
    the room."""
    states, transitions, code, nodes, used = a.states, a.transitions, a.code, a.nodes, a.used
    row = used[_STATES]
    used[_STATES] += 1
    states[row, _ID] = g_states[i, 0]
    states[row, _COMMAND] = g_states[i, 1]
    states[row, _PAR] = g_states[i, 2]
    states[row, _FIRST] = used[_TRANSITIONS]
    states[row, _COUNT] = first[i + 1] - first[i]
    mask = 0
    count = first[i + 1] - first[i]
    wire = 3 + (1 if count < 128 else 2)  # id, command, par, the count (LEB128; at most 255)
    for j in range(count):
        jj = first[i] + j
        size = starts[jj + 1] - starts[jj]
        wire += 1 + size  # the target, a byte per node
        for r in range(starts[jj], starts[jj + 1]):
            if g_nodes[r, 0] >= KIND_COMPARE:
                wire += 2  # and its two operands
        t = used[_TRANSITIONS]
        used[_TRANSITIONS] += 1
        transitions[t, _TARGET] = targets[jj]
        transitions[t, _NODE_ROWS] = size
        shared = -1
        for c in range(len(alike)):
            if shared >= 0:
                break
            if alike[c] >= 0:
                shared = _equal_condition(
                    transitions,
                    nodes,
                    states[alike[c], _FIRST],
                    states[alike[c], _COUNT],
                    j,
                    g_nodes,
                    starts[jj],
                    size,
                )
        if shared >= 0:
            transitions[t, 1:] = transitions[shared, 1:]
        else:
            transitions[t, _NODES_AT] = used[_NODES]
            nodes[used[_NODES] : used[_NODES] + size] = g_nodes[starts[jj] : starts[jj + 1]]
            used[_NODES] += size
            transitions[t, _CODE_AT] = used[_CODE]
            transitions[t, _CODE_ROWS] = _compile(g_nodes, starts[jj], size, code, used[_CODE])
            used[_CODE] += transitions[t, _CODE_ROWS]
        mask |= _mask(code, transitions[t, _CODE_AT], transitions[t, _CODE_ROWS])
    states[row, _MASK] = mask
    states[row, _WIRE] = wire
    return row


@njit(cache=True, inline="always")
def _room(a: Arrays, n: int, new_states: int, new_transitions: int, new_nodes: int) -> bool:
    """Whether the arena has room for a genome of n states, of which these are new rows (a
    condition of s nodes compiles to at most s words)."""
    used = a.used
    return (
        used[_GENOMES] + 1 <= len(a.genomes)
        and used[_MEMBERS] + n <= len(a.members)
        and used[_STATES] + new_states <= len(a.states)
        and used[_TRANSITIONS] + new_transitions <= len(a.transitions)
        and used[_CODE] + new_nodes <= len(a.code)
        and used[_NODES] + new_nodes <= len(a.nodes)
    )


@njit(cache=True, inline="always")
def _write_genome(
    a: Arrays, rows: np.ndarray, initial: int, n_transitions: int, reachable: int
) -> int:
    """Write the genome of the state rows ``rows`` (its reachable count, -1 to count it); its
    id. The caller made the room."""
    genomes, members, states, used = a.genomes, a.members, a.states, a.used
    n = len(rows)
    g = used[_GENOMES]
    used[_GENOMES] += 1
    genomes[g, _AT] = used[_MEMBERS]
    genomes[g, _N_STATES] = n
    genomes[g, _INITIAL] = initial
    genomes[g, _N_TRANSITIONS] = n_transitions
    wire = _EMPTY_WIRE_BYTES
    for i in range(n):
        members[used[_MEMBERS] + i] = rows[i]
        wire += states[rows[i], _WIRE]
    genomes[g, _BYTES] = wire
    if reachable < 0:
        reachable = _reachable(states, a.transitions, rows, initial)
    genomes[g, _REACHABLE] = reachable
    used[_MEMBERS] += n
    return g


@njit(cache=True)
def append(
    a: Arrays,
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
    genomes, members, states, transitions, _, nodes, _ = a
    n = len(g_states)
    # Per state: the row reused, or -1 for a new row, which may reuse the condition rows of the
    # sources' states of its id (alike, -1 where a source has none).
    rows = np.empty(n, dtype=np.int64)
    alike = np.full((n, len(sources)), -1, dtype=np.int64)
    new_states = 0
    new_transitions = 0
    new_nodes = 0
    for i in range(n):
        sid = g_states[i, 0]
        reused = -1
        for d in range(len(sources)):
            lo = genomes[sources[d], _AT]
            size = genomes[sources[d], _N_STATES]
            # A genome's ids are distinct: its one state of this id.
            m = 0
            while m < size and states[members[lo + m], _ID] != sid:
                m += 1
            if m == size:
                continue
            row = members[lo + m]
            if _same_state(
                states, transitions, nodes, row, g_states, first, targets, starts, g_nodes, i
            ):
                reused = row
                break
            alike[i, d] = row
        if reused >= 0:
            rows[i] = reused
            continue
        rows[i] = -1
        new_states += 1
        new_transitions += first[i + 1] - first[i]
        for jj in range(first[i], first[i + 1]):
            new_nodes += starts[jj + 1] - starts[jj]
    if not _room(a, n, new_states, new_transitions, new_nodes):
        return -1
    for i in range(n):
        if rows[i] < 0:
            rows[i] = _write_state(a, g_states, first, targets, starts, g_nodes, i, alike[i])
    return _write_genome(a, rows, initial, len(targets), -1)


@njit(cache=True)
def _with_state(
    a: Arrays,
    source: int,
    n: int,
    i: int,
    arrays: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    k: int,
    initial: int,
    n_transitions: int,
    reachable: int,
) -> int:
    """Append the genome of n states whose state at position i is state k of the genome arrays
    ``arrays`` (states, first, targets, starts, nodes), written as a new row that may reuse the
    conditions of ``source``'s state at i, and whose every other state is ``source``'s at its
    own position; its id (-1, nothing written, if the arena lacks room)."""
    g_states, first, targets, starts, g_nodes = arrays
    lo = a.genomes[source, _AT]
    similar = a.members[lo + i] if i < a.genomes[source, _N_STATES] else -1
    if not _room(a, n, 1, first[k + 1] - first[k], starts[first[k + 1]] - starts[first[k]]):
        return -1
    rows = np.empty(n, dtype=np.int64)
    for m in range(n):
        rows[m] = a.members[lo + m] if m != i else -1
    rows[i] = _write_state(
        a, g_states, first, targets, starts, g_nodes, k, np.full(1, similar, dtype=np.int64)
    )
    return _write_genome(a, rows, initial, n_transitions, reachable)


@njit(cache=True, inline="always")
def _reachable(states: np.ndarray, transitions: np.ndarray, rows: np.ndarray, initial: int) -> int:
    """The number of the states ``rows`` reachable from the one of id ``initial`` along
    transitions (as :meth:`marbctl.model.Automaton.reachable`; 0 without states)."""
    n = len(rows)
    if n == 0:
        return 0
    top = 0
    for i in range(n):
        top = max(top, states[rows[i], _ID])
    of_id = np.full(top + 1, -1, dtype=np.int64)
    for i in range(n):
        of_id[states[rows[i], _ID]] = i
    seen = np.zeros(n, dtype=np.bool_)
    todo = np.empty(n, dtype=np.int64)
    todo[0] = of_id[initial]
    seen[todo[0]] = True
    size = 1
    at = 0
    while at < size:
        row = rows[todo[at]]
        at += 1
        for t in range(states[row, _FIRST], states[row, _FIRST] + states[row, _COUNT]):
            target = transitions[t, _TARGET]
            i = of_id[target] if target <= top else -1
            if i >= 0 and not seen[i]:
                seen[i] = True
                todo[size] = i
                size += 1
    return size


@njit(cache=True)
def mutate_one(
    a: Arrays,
    g: int,
    x: np.uint64,
    balanced: bool,
) -> int:
    """The mutant of genome g with the raw value x (``model.mutation.mutated``): its id, g itself
    where the mutation changes nothing, -1 (nothing written) if the arena lacks room for it."""
    kind, rest = kind_of(x)
    if kind >= _FIRST_CONDITION_KIND:
        if a.genomes[g, _N_TRANSITIONS] == 0:
            return g  # no condition to change
        j, rest = condition_pick(rest, a.genomes[g, _N_TRANSITIONS])
        return _condition_mutant(a, g, kind, j, rest, balanced)
    if kind == _M1 or _M4 <= kind <= _M6:
        return _state_mutant(a, g, kind, rest)
    # M2 and M3, which remove a state: the genome read out, mutated and appended by search.
    s, f, t, st, n, initial = extract(a, g)
    s, f, t, st, n, initial, changed, _ = mutate_arrays(s, f, t, st, n, initial, x, balanced)
    if not changed:
        return g
    sources = np.empty(1, dtype=np.int64)
    sources[0] = g
    return append(a, s, f, t, st, n, initial, sources)


@njit(cache=True)
def _state_mutant(a: Arrays, g: int, kind: int, x: np.uint64) -> int:
    """:func:`mutate_one` for M1, M4, M5 and M6 (``kind``, x what is left of the raw value after
    it) on genome g's rows where they lie in the arena: the mutant's one new state row is the
    state the mutation adds or edits, its transitions the edited state's own rows (M4 adds a
    false one after them, M5 drops one), the other rows are g's. The rows of the mutant of
    ``mutate_arrays`` appended, but that a transition M5 keeps points at its own condition
    rows, where the general path might take an equal condition's."""
    genomes, members, states, transitions, code, nodes, used = a
    lo = genomes[g, _AT]
    n = genomes[g, _N_STATES]
    initial = genomes[g, _INITIAL]
    n_transitions = genomes[g, _N_TRANSITIONS]
    reachable = genomes[g, _REACHABLE]
    i = n  # the new row's position in the mutant
    row = -1  # the state row it edits
    drop = -1  # M5: the position of the transition dropped
    to = 0  # M4: the target of the transition added
    false_at = -1  # M4: the transition row whose false condition it shares, -1 for new rows
    command = 0
    par = 0
    sid = 0
    if kind == _M1:  # a new state, no transitions, random (cmd, par), the smallest unused id
        if n >= MAX_STATES:
            return g
        taken = np.zeros(MAX_STATES + 2, dtype=np.bool_)
        for m in range(n):
            taken[states[members[lo + m], _ID]] = True
        sid = 1
        while taken[sid]:
            sid += 1
        command, par = added_state(x)
        if initial == 0:
            initial = sid
            reachable = 1
    elif kind == _M4:  # a false transition from a random state to a random state
        if n == 0:
            return g
        i, x = state_pick(x, n)
        to = states[members[lo + state_pick(x, n)[0]], _ID]
        row = members[lo + i]
        reachable = -1
        n_transitions += 1
        # Its false condition: the rows of the state's first false one, if it has one.
        for t in range(states[row, _FIRST], states[row, _FIRST] + states[row, _COUNT]):
            if _is_false(transitions, nodes, t):
                false_at = t
                break
    elif kind == _M5:  # a transition whose condition is exactly false
        false = 0
        for m in range(n):
            r = members[lo + m]
            for t in range(states[r, _FIRST], states[r, _FIRST] + states[r, _COUNT]):
                false += _is_false(transitions, nodes, t)
        if false == 0:
            return g
        pick = int(np.int64(x % np.uint64(false)))
        i = 0
        while drop < 0:
            r = members[lo + i]
            for j in range(states[r, _COUNT]):
                if _is_false(transitions, nodes, states[r, _FIRST] + j):
                    if pick == 0:
                        drop = j
                        break
                    pick -= 1
            if drop < 0:
                i += 1
        row = members[lo + i]
        reachable = -1
        n_transitions -= 1
    else:  # M6: par := |par + c| + 1 (at most 255), c in -5..5; a random cmd if <= 1
        if n == 0:
            return g
        i, x = state_pick(x, n)
        row = members[lo + i]
        command, par = shifted_par(x, states[row, _COMMAND], states[row, _PAR])
        if command == states[row, _COMMAND] and par == states[row, _PAR]:
            return g
    old_count = 0
    if row >= 0:
        sid = states[row, _ID]
        old_count = states[row, _COUNT]
        if kind != _M6:
            command = states[row, _COMMAND]
            par = states[row, _PAR]
    # The one state's change of transitions is the genome's (M4 adds one, M5 drops one).
    count = old_count + n_transitions - genomes[g, _N_TRANSITIONS]
    size = n + 1 if kind == _M1 else n
    if not _room(a, size, 1, count, 1 if kind == _M4 and false_at < 0 else 0):
        return -1
    new = used[_STATES]
    used[_STATES] += 1
    states[new, _ID] = sid
    states[new, _COMMAND] = command
    states[new, _PAR] = par
    states[new, _FIRST] = used[_TRANSITIONS]
    states[new, _COUNT] = count
    # A false condition reads no sensor and is a target and a node in the wire encoding.
    states[new, _MASK] = states[row, _MASK] if row >= 0 else 0
    wire = 3 + (1 if count < 128 else 2) + 2 * (count - old_count)
    if row >= 0:
        wire += states[row, _WIRE] - 3 - (1 if old_count < 128 else 2)
    states[new, _WIRE] = wire
    t = used[_TRANSITIONS]
    for q in range(old_count):
        if q != drop:
            transitions[t] = transitions[states[row, _FIRST] + q]
            t += 1
    if kind == _M4:
        transitions[t, _TARGET] = to
        transitions[t, _NODE_ROWS] = 1
        if false_at >= 0:
            transitions[t, 1:] = transitions[false_at, 1:]
        else:
            transitions[t, _NODES_AT] = used[_NODES]
            nodes[used[_NODES], 0] = KIND_FALSE
            nodes[used[_NODES], 1] = 0
            nodes[used[_NODES], 2] = 0
            used[_NODES] += 1
            transitions[t, _CODE_AT] = used[_CODE]
            transitions[t, _CODE_ROWS] = 1
            code[used[_CODE], 0] = k.OP_FALSE
            code[used[_CODE], 1] = 0
            code[used[_CODE], 2] = 0
            used[_CODE] += 1
        t += 1
    used[_TRANSITIONS] = t
    rows = np.empty(size, dtype=np.int64)
    for m in range(n):
        rows[m] = members[lo + m]
    rows[i] = new
    return _write_genome(a, rows, initial, n_transitions, reachable)


@njit(cache=True, inline="always")
def _is_false(transitions: np.ndarray, nodes: np.ndarray, t: int) -> bool:
    """Whether transition row t's condition is exactly false."""
    return transitions[t, _NODE_ROWS] == 1 and nodes[transitions[t, _NODES_AT], 0] == KIND_FALSE


@njit(cache=True)
def _condition_mutant(a: Arrays, g: int, kind: int, j: int, x: np.uint64, balanced: bool) -> int:
    """:func:`mutate_one` for M7..M11 on genome g's j-th transition, read where it lies in the
    arena rather than out of the whole genome: the mutant's one new state row is the state of
    that transition, the other rows and the reachable count are g's; the same rows as the
    mutant of ``mutate_arrays`` appended."""
    genomes, members, states, transitions, _, nodes, _ = a
    lo = genomes[g, _AT]
    i = 0
    while j >= states[members[lo + i], _COUNT]:
        j -= states[members[lo + i], _COUNT]
        i += 1
    row = members[lo + i]
    count = states[row, _COUNT]
    t0 = states[row, _FIRST]
    at = transitions[t0 + j, _NODES_AT]
    new, changed = mutated_condition(
        nodes[at : at + transitions[t0 + j, _NODE_ROWS]], kind, x, balanced
    )
    if not changed:
        return g
    # The state as genome arrays of one state, its j-th condition the new one.
    g_states = np.empty((1, 3), dtype=np.int32)
    g_states[0, 0] = states[row, _ID]
    g_states[0, 1] = states[row, _COMMAND]
    g_states[0, 2] = states[row, _PAR]
    first = np.empty(2, dtype=np.int32)
    first[0] = 0
    first[1] = count
    targets = np.empty(count, dtype=np.int32)
    starts = np.empty(count + 1, dtype=np.int32)
    starts[0] = 0
    for q in range(count):
        targets[q] = transitions[t0 + q, _TARGET]
        size = len(new) if q == j else transitions[t0 + q, _NODE_ROWS]
        starts[q + 1] = starts[q] + size
    g_nodes = np.empty((starts[count], 3), dtype=np.int32)
    for q in range(count):
        if q == j:
            g_nodes[starts[q] : starts[q + 1]] = new
        else:
            src = transitions[t0 + q, _NODES_AT]
            g_nodes[starts[q] : starts[q + 1]] = nodes[src : src + starts[q + 1] - starts[q]]
    arrays = (g_states, first, targets, starts, g_nodes)
    n = genomes[g, _N_STATES]
    initial = genomes[g, _INITIAL]
    return _with_state(
        a, g, n, i, arrays, 0, initial, genomes[g, _N_TRANSITIONS], genomes[g, _REACHABLE]
    )


@njit(cache=True)
def mutate_robots(
    a: Arrays,
    held: np.ndarray,
    robots: np.ndarray,
    xs: np.ndarray,
    done: int,
    balanced: bool,
) -> int:
    """Mutate the genome ``held[r]`` of each robot r of ``robots`` from ``done`` on with its value
    of ``xs`` (:func:`mutate_one`), writing the mutant's id into ``held``; the number of robots
    done, fewer than all if the arena lacked room for the next one's mutant."""
    for r in range(done, len(robots)):
        robot = robots[r]
        mutant = mutate_one(a, held[robot], xs[r], balanced)
        if mutant < 0:
            return r
        held[robot] = mutant
    return len(robots)


@njit(cache=True)
def _uniform(raw: np.ndarray, lo: int, n: int) -> np.ndarray:
    """``rng.random(n)`` of the n raw values from ``raw[lo]``: PCG64's double is the top 53 bits."""
    u = np.empty(n, dtype=np.float64)
    for i in range(n):
        u[i] = np.float64(raw[lo + i] >> np.uint64(11)) * (1.0 / 9007199254740992.0)
    return u


@njit(cache=True)
def cross_draws(genomes: np.ndarray, held: np.ndarray, groups: np.ndarray, sizes: np.ndarray):
    """The raw values each group's Cross child takes (module docstring), by group: 0 for a group
    of one; ``groups`` (G, p) robot indices, the first ``sizes[g]`` of row g in use."""
    draws = np.zeros(len(sizes), dtype=np.int64)
    for g in range(len(sizes)):
        draws[g] = cross_draws_of(genomes, held, groups[g], sizes[g])
    return draws


@njit(cache=True)
def cross_draws_of(genomes: np.ndarray, held: np.ndarray, group: np.ndarray, size: int) -> int:
    """The raw values the Cross child of the robots ``group[:size]`` takes (module docstring)."""
    if size < 2:
        return 0
    most = 0
    for d in range(size):
        parent = held[group[d]]
        most = max(most, genomes[parent, _N_STATES] + genomes[parent, _N_TRANSITIONS])
    return 1 + most


@njit(cache=True)
def cross_child(
    a: Arrays,
    held: np.ndarray,
    group: np.ndarray,
    p: int,
    values: np.ndarray,
    raw: np.ndarray,
    at: int,
) -> tuple[int, int]:
    """The Cross child (``recombination.cross_parent``) of the robots ``group[:p]``, whose genomes
    are ``held[r]`` and fitness values ``values[:p]``, its :func:`cross_draws_of` draws the raw
    values from ``raw[at]``: the child's id (its topology parent's own id where the child equals
    it; -1, nothing written, if the arena lacks room) and the topology parent's position in the
    group. A group of one gives its robot's own genome."""
    genomes, members, states, transitions, _, nodes, used = a
    if p < 2:
        return held[group[0]], 0
    n = 0
    for d in range(p):
        n += genomes[held[group[d]], _N_STATES]
    group_states = np.empty((n, 3), dtype=np.int32)
    group_transitions = np.empty((n, 2), dtype=np.int32)
    offsets = np.empty(p + 1, dtype=np.int32)
    offsets[0] = 0
    parents = np.empty(p, dtype=np.int64)
    r = 0
    for d in range(p):
        parent = held[group[d]]
        parents[d] = parent
        lo = genomes[parent, _AT]
        for m in range(genomes[parent, _N_STATES]):
            row = members[lo + m]
            group_states[r, 0] = states[row, _ID]
            group_states[r, 1] = states[row, _COMMAND]
            group_states[r, 2] = states[row, _PAR]
            group_transitions[r, 0] = states[row, _FIRST]
            group_transitions[r, 1] = states[row, _COUNT]
            r += 1
        offsets[d + 1] = r
    u = _uniform(raw, at, cross_draws_of(genomes, held, group, p))
    s, f, t, st, child_nodes, top = cross_arrays(
        group_states,
        offsets,
        group_transitions,
        transitions[:, _TARGET],
        transitions[:, _NODES_AT : _NODES_AT + 2],
        nodes,
        values[:p].copy(),
        u,
    )
    # The topology parent first: a child equal to it then reuses its rows, in its order.
    sources = np.empty(p, dtype=np.int64)
    sources[0] = parents[top]
    j = 1
    for d in range(p):
        if d != top:
            sources[j] = parents[d]
            j += 1
    initial = genomes[parents[top], _INITIAL]
    members_before = used[_MEMBERS]
    child = append(a, s, f, t, st, child_nodes, initial, sources)
    if child < 0:
        return -1, top
    parent = parents[top]
    same = genomes[child, _N_STATES] == genomes[parent, _N_STATES]
    for m in range(genomes[child, _N_STATES] if same else 0):
        if members[genomes[child, _AT] + m] != members[genomes[parent, _AT] + m]:
            same = False
            break
    if same:  # drop the copy: its rows are the parent's (append wrote only these two)
        used[_GENOMES] -= 1
        used[_MEMBERS] = members_before
        child = parent
    return child, top


@njit(cache=True)
def cross_robots(
    a: Arrays,
    held: np.ndarray,
    groups: np.ndarray,
    sizes: np.ndarray,
    values: np.ndarray,
    raw: np.ndarray,
    children: np.ndarray,
    topology: np.ndarray,
    done: int,
) -> int:
    """The Cross child (:func:`cross_child`) of each parent group from ``done`` on: group g's
    robots ``groups[g, :sizes[g]]`` with fitness ``values[g, :sizes[g]]``, its draws the next
    :func:`cross_draws` of ``raw`` after the earlier groups'. Writes the child's id into
    ``children[g]`` and the topology parent's position into ``topology[g]``; ``held`` is only
    read, so every group sees the genomes before any child. Returns the number of groups done,
    fewer than all if the arena lacked room for the next one's child."""
    draws = cross_draws(a.genomes, held, groups, sizes)
    at = 0
    for g in range(done):
        at += draws[g]
    for g in range(done, len(sizes)):
        child, top = cross_child(a, held, groups[g], sizes[g], values[g], raw, at)
        if child < 0:
            return g
        children[g] = child
        topology[g] = top
        at += draws[g]
    return len(sizes)


@njit(cache=True)
def compact(a: Arrays, keep: np.ndarray, out: Arrays) -> None:
    """Copy the genomes ``keep`` (distinct ids), in that order, and only the rows they use, into
    the empty arena ``out``, which has room for them."""
    genomes, members, states, transitions, code, nodes, used = a
    out_genomes, out_members, out_states, out_transitions, out_code, out_nodes, out_used = out
    state_row = np.full(used[_STATES], -1, dtype=np.int64)
    node_row = np.full(used[_NODES], -1, dtype=np.int64)
    code_row = np.full(used[_NODES], -1, dtype=np.int64)  # by the condition's first node row
    for r in range(len(keep)):
        g = keep[r]
        out_genomes[r] = genomes[g]
        out_genomes[r, _AT] = out_used[_MEMBERS]
        for m in range(genomes[g, _N_STATES]):
            s = members[genomes[g, _AT] + m]
            if state_row[s] < 0:
                row = out_used[_STATES]
                out_used[_STATES] += 1
                state_row[s] = row
                out_states[row] = states[s]
                out_states[row, _FIRST] = out_used[_TRANSITIONS]
                for t in range(states[s, _FIRST], states[s, _FIRST] + states[s, _COUNT]):
                    tt = out_used[_TRANSITIONS]
                    out_used[_TRANSITIONS] += 1
                    out_transitions[tt] = transitions[t]
                    at = transitions[t, _NODES_AT]
                    if node_row[at] < 0:
                        size = transitions[t, _NODE_ROWS]
                        node_row[at] = out_used[_NODES]
                        out_nodes[out_used[_NODES] : out_used[_NODES] + size] = nodes[
                            at : at + size
                        ]
                        out_used[_NODES] += size
                        words = transitions[t, _CODE_ROWS]
                        w = transitions[t, _CODE_AT]
                        code_row[at] = out_used[_CODE]
                        out_code[out_used[_CODE] : out_used[_CODE] + words] = code[w : w + words]
                        out_used[_CODE] += words
                    out_transitions[tt, _NODES_AT] = node_row[at]
                    out_transitions[tt, _CODE_AT] = code_row[at]
            out_members[out_used[_MEMBERS]] = state_row[s]
            out_used[_MEMBERS] += 1
    out_used[_GENOMES] = len(keep)


class Arena:
    """A swarm's genomes (module docstring), growing as operators append to them."""

    def __init__(self, rows: int = 64) -> None:
        self.arrays = empty(rows)
        # The model's objects of the state rows (until a compaction renumbers them) and of the
        # conditions (by their node rows' bytes, so equal conditions in different rows are one
        # object) built so far: rows never change, so each is built once.
        self._states: dict[int, State] = {}
        self._conditions: dict[bytes, Condition] = {}

    @property
    def rows(self) -> int:
        """The rows in use, of all six kinds together."""
        return int(self.arrays.used.sum())

    @property
    def used(self) -> tuple[int, ...]:
        """The rows in use of genomes, members, states, transitions, code and nodes."""
        return tuple(int(n) for n in self.arrays.used)

    def add(self, g: Genome, sources: Sequence[int] = ()) -> int:
        """Append the genome ``g``, reusing the rows of the genomes ``sources``; its id."""
        keys = np.array(sources, dtype=np.int64)
        while True:
            a = self.arrays
            added = append(a, g.states, g.first, g.targets, g.starts, g.nodes, g.initial, keys)
            if added >= 0:
                return int(added)
            self.arrays = grown(a)

    def add_empty(self) -> int:
        """Append the genome without states, the row that ``add(to_genome(EMPTY))`` writes; its
        id. Written here, not by the compiled ``append``: a run adds no other genome from Python,
        so its worker never loads that machine code (some 5 MB)."""
        a = self.arrays
        if a.used[_GENOMES] == len(a.genomes):
            self.arrays = a = grown(a)
        g = int(a.used[_GENOMES])
        a.genomes[g] = (a.used[_MEMBERS], 0, 0, 0, _EMPTY_WIRE_BYTES, 0)
        a.used[_GENOMES] += 1
        return g

    def genome(self, g: int) -> Genome:
        """Genome g as arrays."""
        a = self.arrays
        states, first, targets, starts, nodes, initial = extract(a, g)
        return Genome(states, first, targets, starts, nodes, int(initial))

    def automaton(self, g: int) -> Automaton:
        """Genome g as an automaton (``from_genome`` of :meth:`genome`, built unchecked: the
        arena holds valid genomes only); the automata of one arena share the objects of the state
        rows they share."""
        a = self.arrays
        lo, n, initial = a.genomes[g, : _INITIAL + 1].tolist()
        known = self._states
        states = tuple(
            known.get(row) or self._state(row) for row in a.members[lo : lo + n].tolist()
        )
        return new_automaton(states, initial or None)

    def _state(self, row: int) -> State:
        a = self.arrays
        command, par, first, count, _, sid, _ = a.states[row].tolist()
        nodes = a.nodes
        conditions = self._conditions
        transitions = []
        for target, _, _, at, size in a.transitions[first : first + count].tolist():
            rows = nodes[at : at + size]
            key = rows.tobytes()
            c = conditions.get(key)
            if c is None:
                c = conditions[key] = condition_of(rows)
            transitions.append(new_transition(c, target))
        s = self._states[row] = new_state(sid, COMMANDS[command], par, tuple(transitions))
        return s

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
            done = mutate_robots(self.arrays, held, robots, xs, done, balanced)
            if done == len(robots):
                return
            self.arrays = grown(self.arrays)

    def cross(
        self,
        held: np.ndarray,
        groups: np.ndarray,
        sizes: np.ndarray,
        values: np.ndarray,
        rngs: np.random.Generator | Sequence[np.random.Generator],
    ) -> tuple[np.ndarray, np.ndarray]:
        """The Cross child of each parent group (:func:`cross_robots`), group g's draws taken
        from ``rngs[g]`` (or all from one generator), in group order, as ``cross_parent`` takes
        them: the children's ids and the topology parents' positions in their groups."""
        draws = cross_draws(self.arrays.genomes, held, groups, sizes)
        if isinstance(rngs, np.random.Generator):
            raw = rngs.bit_generator.random_raw(int(draws.sum()))
        else:
            raw = np.concatenate(
                [
                    rng.bit_generator.random_raw(int(n))
                    for rng, n in zip(rngs, draws.tolist(), strict=True)
                ]
            ).astype(np.uint64)
        children = np.empty(len(sizes), dtype=np.int64)
        topology = np.empty(len(sizes), dtype=np.int64)
        done = 0
        while True:
            done = cross_robots(
                self.arrays, held, groups, sizes, values, raw, children, topology, done
            )
            if done == len(sizes):
                return children, topology
            self.arrays = grown(self.arrays)

    def mutants(
        self, genomes: np.ndarray, xs: np.ndarray, fresh_operands: FreshOperands = "balanced"
    ) -> np.ndarray:
        """The mutant of each genome ``genomes[j]`` with ``xs[j]`` (``model.mutation.mutated``):
        the genome itself where the mutation changes nothing."""
        out = np.array(genomes, dtype=np.int64)
        self.mutate(out, np.arange(len(out)), np.asarray(xs, dtype=np.uint64), fresh_operands)
        return out

    def compact(self, keep: np.ndarray) -> np.ndarray:
        """Keep only the genomes ``keep``; the new id of each kept genome, by old id (-1 for the
        others)."""
        keep = np.unique(keep)
        a = self.arrays
        out = empty(max(64, *(int(n) for n in a.used)))
        compact(a, keep.astype(np.int64), out)
        self.arrays = out
        self._states.clear()
        renumbered = np.full(len(a.genomes), -1, dtype=np.int64)
        renumbered[keep] = np.arange(len(keep))
        return renumbered

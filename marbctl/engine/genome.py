"""Automata as flat integer arrays, and the mutation operator over them in compiled code.

The first piece of an engine whose genomes live in arrays: the eleven atomic mutations of
:mod:`marbctl.model.mutation`, compiled, giving for every automaton and every 64-bit value the
automaton that ``mutated`` gives, as arrays, and whether it changed (where ``mutated`` returns its
input itself). ``tests/engine/test_genome.py`` checks the two against each other.

Layout of a :class:`Genome` (S states, T transitions, N condition nodes in all):

- ``states`` (S, 3) int32: id, command (its index in ``COMMANDS``), par; in the automaton's order.
- ``first`` (S + 1) int32: state i's transitions are ``first[i]:first[i + 1]``.
- ``targets`` (T) int32: each transition's target state id.
- ``starts`` (T + 1) int32: transition j's condition is ``nodes[starts[j]:starts[j + 1]]``.
- ``nodes`` (N, 3) int32: each condition's tree in preorder (a node, its left subtree, its right
  subtree), one row (kind, left operand, right operand) per node. Kinds: ``FALSE``, ``TRUE``,
  ``AND``, ``OR``, and ``COMPARE + k`` for the comparison ``OPERATORS[k]``; an operand is a
  number 1..255 or ``-k`` for the sensor h_k (0 in a row that has none).
- ``initial``: the initial state's id, 0 for the automaton without states.

A parent group for Cross is a :class:`StackedGroup`: its genomes' arrays stacked, with absolute
indices (``stack``), so that one compiled call reads them all.

Preorder makes every random choice of the mutations a scan: the k-th node, leaf, number or sensor
variable of a condition in preorder (what ``mutation._complexify`` and its kin walk to) is the
k-th one met reading the rows in order, and a subtree is a run of rows.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import NamedTuple

import numpy as np
from numba import njit

from marbctl.model.automaton import COMMANDS, MAX_STATES, Automaton, Command, State, Transition
from marbctl.model.condition import (
    FALSE,
    MAX_NUMBER,
    MIN_NUMBER,
    N_SENSORS,
    OPERATORS,
    SENSORS,
    TRUE,
    And,
    Binary,
    Compare,
    Condition,
    Sensor,
    new_and,
    new_compare,
    new_or,
)
from marbctl.model.mutation import (
    _TOWARDS_FALSE,
    _TOWARDS_TRUE,
    MUTATION_WEIGHTS,
    MUTATIONS,
    FreshOperands,
)

KIND_FALSE = 0
KIND_TRUE = 1
KIND_AND = 2
KIND_OR = 3
KIND_COMPARE = 4  # + the operator's index in OPERATORS

_OP_LT, _OP_GT, _OP_LE, _OP_GE, _OP_EQ, _OP_NE, _OP_SIM, _OP_DISSIM = (
    KIND_COMPARE + OPERATORS.index(op) for op in ("<", ">", "<=", ">=", "=", "!=", "~", "!~")
)
_IDLE = COMMANDS.index(Command.Idle)
_N_COMMANDS = len(COMMANDS)
_N_VALUES = MAX_NUMBER - MIN_NUMBER + 1
_N_OPERANDS = _N_VALUES + N_SENSORS
_N_SENSOR_LEFT = N_SENSORS * _N_OPERANDS
_N_FRESH_PAIRS = _N_SENSOR_LEFT + _N_VALUES * N_SENSORS
_DELTAS = 11
_TOTAL_WEIGHT = sum(MUTATION_WEIGHTS.values())
#: The atomic mutation (0 for M1 .. 10 for M11) of each digit of the kind's draw.
_KIND_OF_DIGIT = np.array(
    [MUTATIONS.index(k) for k, w in MUTATION_WEIGHTS.items() for _ in range(w)], dtype=np.int64
)


def _ladder(steps: Mapping[str, tuple[str, ...]]) -> np.ndarray:
    """M9's ladder in one direction: per comparison kind, (number of next steps, first, second),
    a step of 0 steps meaning the constant at the ladder's end."""
    table = np.zeros((len(OPERATORS), 3), dtype=np.int64)
    for op, nxt in steps.items():
        row = table[OPERATORS.index(op)]
        row[0] = len(nxt)
        for i, n in enumerate(nxt):
            row[1 + i] = KIND_COMPARE + OPERATORS.index(n)
    return table


# M9's ladder (model.mutation), as tables.
_UP = _ladder(_TOWARDS_TRUE)
_DOWN = _ladder(_TOWARDS_FALSE)


#: The files this module's compiled code compiles in (marbctl.engine.compiled).
COMPILED_IN = {
    "model/automaton.py": "06a5eb074a933751a4c30294526a5b866e1837968fb35d4a5748f68ac1e4d568",
    "model/condition.py": "148ed204d70a6aba5764d4ef832a1c4e1b3472e47c4af0f5aefc5094ea57bef9",
    "model/mutation.py": "7873d0e25b57da8e1ec28784d5249e1d2ea5b48cb9137121a26bea63bd59bb82",
}


class Genome(NamedTuple):
    """An automaton as arrays (module docstring)."""

    states: np.ndarray
    first: np.ndarray
    targets: np.ndarray
    starts: np.ndarray
    nodes: np.ndarray
    initial: int


# Automata to arrays and back --------------------------------------------------------------------


def _operand(z: int | Sensor) -> int:
    return -z.index if type(z) is Sensor else z  # type: ignore[return-value]


def _preorder(c: Condition, rows: list[tuple[int, int, int]]) -> None:
    stack = [c]
    while stack:
        c = stack.pop()
        if isinstance(c, Binary):
            rows.append((KIND_AND if type(c) is And else KIND_OR, 0, 0))
            stack.append(c.right)
            stack.append(c.left)
        elif type(c) is Compare:
            rows.append((KIND_COMPARE + OPERATORS.index(c.op), _operand(c.left), _operand(c.right)))
        else:
            rows.append((KIND_TRUE if c is TRUE else KIND_FALSE, 0, 0))


def to_genome(a: Automaton) -> Genome:
    """The automaton ``a`` as arrays."""
    states = [(s.id, COMMANDS.index(s.op), s.par) for s in a.states]
    first = [0]
    targets: list[int] = []
    starts = [0]
    rows: list[tuple[int, int, int]] = []
    for s in a.states:
        for t in s.transitions:
            targets.append(t.to)
            _preorder(t.cond, rows)
            starts.append(len(rows))
        first.append(len(targets))
    return Genome(
        np.array(states, dtype=np.int32).reshape(-1, 3),
        np.array(first, dtype=np.int32),
        np.array(targets, dtype=np.int32),
        np.array(starts, dtype=np.int32),
        np.array(rows, dtype=np.int32).reshape(-1, 3),
        0 if a.initial is None else a.initial,
    )


def _from_operand(v: int) -> int | Sensor:
    return SENSORS[-v - 1] if v < 0 else v


def condition_of(rows: np.ndarray) -> Condition:
    """The condition whose preorder rows are ``rows``, built unchecked: the rows of
    :func:`to_genome` and of the compiled operators hold valid operands only."""
    stack: list[Condition] = []
    for kind, left, right in reversed(rows.tolist()):
        if kind == KIND_FALSE:
            stack.append(FALSE)
        elif kind == KIND_TRUE:
            stack.append(TRUE)
        elif kind in (KIND_AND, KIND_OR):
            first_operand = stack.pop()
            second_operand = stack.pop()
            node = new_and if kind == KIND_AND else new_or
            stack.append(node(first_operand, second_operand))
        else:
            op = OPERATORS[kind - KIND_COMPARE]
            stack.append(new_compare(op, _from_operand(left), _from_operand(right)))
    (c,) = stack
    return c


def from_genome(g: Genome) -> Automaton:
    """The automaton whose arrays are ``g`` (checked as ``Automaton(...)`` checks)."""
    states = []
    for i, (sid, command, par) in enumerate(g.states.tolist()):
        transitions = [
            Transition(condition_of(g.nodes[g.starts[j] : g.starts[j + 1]]), int(g.targets[j]))
            for j in range(g.first[i], g.first[i + 1])
        ]
        states.append(State(sid, COMMANDS[command], par, transitions))
    return Automaton(states, g.initial or None)


# Compiled surgery --------------------------------------------------------------------------------


@njit(cache=True)
def _subtree_end(nodes: np.ndarray, p: int) -> int:
    """The row after the subtree whose root is row p."""
    need = 1
    while need:
        if nodes[p, 0] == KIND_AND or nodes[p, 0] == KIND_OR:
            need += 1
        else:
            need -= 1
        p += 1
    return p


@njit(cache=True)
def _replace_rows(
    starts: np.ndarray, nodes: np.ndarray, j: int, lo: int, hi: int, new: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Rows lo:hi (inside transition j's condition) replaced by ``new``."""
    shifted = starts.copy()
    shifted[j + 1 :] += len(new) - (hi - lo)
    return shifted, _spliced(nodes, lo, hi, new)


@njit(cache=True)
def _spliced(nodes: np.ndarray, lo: int, hi: int, new: np.ndarray) -> np.ndarray:
    """The rows with rows lo:hi replaced by ``new``."""
    out = np.empty((len(nodes) + len(new) - (hi - lo), 3), dtype=np.int32)
    out[:lo] = nodes[:lo]
    out[lo : lo + len(new)] = new
    out[lo + len(new) :] = nodes[hi:]
    return out


@njit(cache=True)
def _keep(
    states: np.ndarray,
    first: np.ndarray,
    targets: np.ndarray,
    starts: np.ndarray,
    nodes: np.ndarray,
    keep_state: np.ndarray,
    keep_transition: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The arrays with only the kept states and transitions (a dropped state drops its own)."""
    n_states = 0
    n_transitions = 0
    n_nodes = 0
    for i in range(len(states)):
        if keep_state[i]:
            n_states += 1
            for j in range(first[i], first[i + 1]):
                if keep_transition[j]:
                    n_transitions += 1
                    n_nodes += starts[j + 1] - starts[j]
    new_states = np.empty((n_states, 3), dtype=np.int32)
    new_first = np.empty(n_states + 1, dtype=np.int32)
    new_targets = np.empty(n_transitions, dtype=np.int32)
    new_starts = np.empty(n_transitions + 1, dtype=np.int32)
    new_nodes = np.empty((n_nodes, 3), dtype=np.int32)
    si = 0
    tj = 0
    nk = 0
    new_first[0] = 0
    new_starts[0] = 0
    for i in range(len(states)):
        if not keep_state[i]:
            continue
        new_states[si] = states[i]
        for j in range(first[i], first[i + 1]):
            if keep_transition[j]:
                new_targets[tj] = targets[j]
                size = starts[j + 1] - starts[j]
                new_nodes[nk : nk + size] = nodes[starts[j] : starts[j + 1]]
                nk += size
                tj += 1
                new_starts[tj] = nk
        si += 1
        new_first[si] = tj
    return new_states, new_first, new_targets, new_starts, new_nodes


@njit(cache=True)
def _without_state(
    states: np.ndarray,
    first: np.ndarray,
    targets: np.ndarray,
    starts: np.ndarray,
    nodes: np.ndarray,
    initial: int,
    i: int,
    drop_incoming: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """State i removed with its transitions (and, if asked, those into it); the initial state
    is kept unless no state remains (mutation._without_state)."""
    keep_state = np.ones(len(states), dtype=np.bool_)
    keep_state[i] = False
    keep_transition = np.ones(len(targets), dtype=np.bool_)
    if drop_incoming:
        gone = states[i, 0]
        for j in range(len(targets)):
            if targets[j] == gone:
                keep_transition[j] = False
    kept = _keep(states, first, targets, starts, nodes, keep_state, keep_transition)
    return kept[0], kept[1], kept[2], kept[3], kept[4], initial if len(states) > 1 else 0


@njit(cache=True)
def _with_condition(
    states: np.ndarray,
    first: np.ndarray,
    targets: np.ndarray,
    starts: np.ndarray,
    nodes: np.ndarray,
    initial: int,
    j: int,
    lo: int,
    hi: int,
    new: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, int, bool, int]:
    new_starts, new_nodes = _replace_rows(starts, nodes, j, lo, hi, new)
    return states, first, targets, new_starts, new_nodes, initial, True, _transition_of(first, j)


@njit(cache=True)
def _transition_of(first: np.ndarray, k: int) -> int:
    """The position of the state that holds transition k."""
    i = 0
    while first[i + 1] <= k:
        i += 1
    return i


# The atomic mutations ----------------------------------------------------------------------------


@njit(cache=True)
def _fresh_uniform(x: np.uint64) -> tuple[np.uint64, int, int]:
    r = int(x % np.uint64(_N_FRESH_PAIRS))
    x = x // np.uint64(_N_FRESH_PAIRS)
    if r < _N_SENSOR_LEFT:
        i = r // _N_OPERANDS
        j = r % _N_OPERANDS
        right = -(j + 1) if j < N_SENSORS else j - N_SENSORS + MIN_NUMBER
        return x, -(i + 1), right
    r -= _N_SENSOR_LEFT
    return x, r // N_SENSORS + MIN_NUMBER, -(r % N_SENSORS + 1)


@njit(cache=True)
def _fresh_balanced(x: np.uint64) -> tuple[np.uint64, int, int]:
    sensors = np.uint64(N_SENSORS)
    values = np.uint64(_N_VALUES)
    kind = int(x % np.uint64(3))
    x = x // np.uint64(3)
    if kind == 0:
        i = int(x % sensors)
        x = x // sensors
        j = int(x % sensors)
        return x // sensors, -(i + 1), -(j + 1)
    if kind == 1:
        i = int(x % sensors)
        x = x // sensors
        n = int(x % values)
        return x // values, -(i + 1), n + MIN_NUMBER
    n = int(x % values)
    x = x // values
    j = int(x % sensors)
    return x // sensors, n + MIN_NUMBER, -(j + 1)


@njit(cache=True)
def kind_of(x: np.uint64) -> tuple[int, np.uint64]:
    """The atomic mutation (0 for M1 .. 10 for M11) that the raw value x chooses, and what is
    left of x for its own choices."""
    return _KIND_OF_DIGIT[int(x % np.uint64(_TOTAL_WEIGHT))], x // np.uint64(_TOTAL_WEIGHT)


@njit(cache=True)
def condition_pick(x: np.uint64, n_transitions: int) -> tuple[int, np.uint64]:
    """The transition (of ``n_transitions``, in the genome's order) whose condition M7..M11
    change, and what is left of x."""
    return int(np.int64(x % np.uint64(n_transitions))), x // np.uint64(n_transitions)


@njit(cache=True)
def state_pick(x: np.uint64, n_states: int) -> tuple[int, np.uint64]:
    """The state (of ``n_states``, by position) that M4 and M6 draw, and what is left of x."""
    return int(np.int64(x % np.uint64(n_states))), x // np.uint64(n_states)


@njit(cache=True)
def added_state(x: np.uint64) -> tuple[int, int]:
    """M1's new state's command (its index in COMMANDS) and par, from what is left of the raw
    value after the kind."""
    command = int(np.int64(x % np.uint64(_N_COMMANDS)))
    x = x // np.uint64(_N_COMMANDS)
    return command, int(np.int64(x % np.uint64(_N_VALUES))) + MIN_NUMBER


@njit(cache=True)
def shifted_par(x: np.uint64, command: int, par: int) -> tuple[int, int]:
    """M6 on a state of this command and par, from what is left of the raw value after the
    state: par := |par + c| + 1 (at most 255), c in -5..5, and a random command where the
    shifted par is at most 1."""
    d = int(np.int64(x % np.uint64(_DELTAS)))
    x = x // np.uint64(_DELTAS)
    shifted = par + d - 5
    if shifted <= 1:
        command = int(np.int64(x % np.uint64(_N_COMMANDS)))
    return command, min(abs(shifted) + 1, MAX_NUMBER)


@njit(cache=True)
def mutated_condition(
    nodes: np.ndarray, kind: int, x: np.uint64, balanced: bool
) -> tuple[np.ndarray, bool]:
    """M7..M11 (``kind`` 6..10) on one condition, its preorder rows ``nodes``, with what is left
    of the raw value after the kind and the transition: the new condition's rows, and whether it
    changed (``nodes`` itself where not)."""
    lo = 0
    hi = len(nodes)
    if kind == 6:  # M7: simplify one (c AND/OR true/false) node, the k-th in preorder
        n = 0
        for p in range(lo, hi):
            if nodes[p, 0] == KIND_AND or nodes[p, 0] == KIND_OR:
                right = _subtree_end(nodes, p + 1)
                if nodes[p + 1, 0] <= KIND_TRUE or nodes[right, 0] <= KIND_TRUE:
                    n += 1
        if n == 0:
            return nodes, False
        k = int(x % np.uint64(n))
        for p in range(lo, hi):
            if nodes[p, 0] != KIND_AND and nodes[p, 0] != KIND_OR:
                continue
            left = p + 1
            right = _subtree_end(nodes, left)
            if nodes[left, 0] > KIND_TRUE and nodes[right, 0] > KIND_TRUE:
                continue
            if k:
                k -= 1
                continue
            end = _subtree_end(nodes, right)
            # The right operand is checked first (mutation._simplified).
            if nodes[right, 0] <= KIND_TRUE:
                other_lo, other_hi, const = left, right, nodes[right, 0]
            else:
                other_lo, other_hi, const = right, end, nodes[left, 0]
            is_and = nodes[p, 0] == KIND_AND
            if is_and == (const == KIND_TRUE):
                new = nodes[other_lo:other_hi].copy()
            else:
                new = np.zeros((1, 3), dtype=np.int32)
                new[0, 0] = const
            return _spliced(nodes, p, end, new), True

    if kind == 7:  # M8: the k-th node c in preorder becomes (c AND true) or (c OR false)
        size = hi - lo
        p = lo + int(x % np.uint64(size))
        x = x // np.uint64(size)
        with_and = x % np.uint64(2) == np.uint64(1)
        end = _subtree_end(nodes, p)
        new = np.zeros((end - p + 2, 3), dtype=np.int32)
        new[0, 0] = KIND_AND if with_and else KIND_OR
        new[1 : end - p + 1] = nodes[p:end]
        new[end - p + 1, 0] = KIND_TRUE if with_and else KIND_FALSE
        return _spliced(nodes, p, end, new), True

    if kind == 8:  # M9: the k-th leaf in preorder one step along the ladder
        leaves = (hi - lo + 1) // 2
        k = int(x % np.uint64(leaves))
        x = x // np.uint64(leaves)
        p = lo
        while True:
            if nodes[p, 0] != KIND_AND and nodes[p, 0] != KIND_OR:
                if k == 0:
                    break
                k -= 1
            p += 1
        up = x % np.uint64(2) == np.uint64(1)
        x = x // np.uint64(2)
        leaf = nodes[p, 0]
        new = np.zeros((1, 3), dtype=np.int32)
        if leaf <= KIND_TRUE:
            if (leaf == KIND_TRUE) == up:
                return nodes, False
            if balanced:
                _, left_operand, right_operand = _fresh_balanced(x)
            else:
                _, left_operand, right_operand = _fresh_uniform(x)
            new[0, 0] = _OP_EQ if up else _OP_NE
            new[0, 1] = left_operand
            new[0, 2] = right_operand
        else:
            step = _UP[leaf - KIND_COMPARE] if up else _DOWN[leaf - KIND_COMPARE]
            if step[0] == 0:
                new[0, 0] = KIND_TRUE if up else KIND_FALSE
            else:
                new[0, 0] = step[1 + int(x % np.uint64(2))] if step[0] == 2 else step[1]
                new[0, 1] = nodes[p, 1]
                new[0, 2] = nodes[p, 2]
        return _spliced(nodes, p, p + 1, new), True

    # M10: add rand(-5..5) to the k-th number in preorder; M11: the k-th sensor becomes rand(H).
    numbers = kind == 9
    n = 0
    for p in range(lo, hi):
        if nodes[p, 0] >= KIND_COMPARE:
            for side in range(1, 3):
                if (nodes[p, side] > 0) == numbers:
                    n += 1
    if n == 0:
        return nodes, False
    k = int(x % np.uint64(n))
    x = x // np.uint64(n)
    for p in range(lo, hi):
        if nodes[p, 0] < KIND_COMPARE:
            continue
        for side in range(1, 3):
            if (nodes[p, side] > 0) != numbers:
                continue
            if k:
                k -= 1
                continue
            old = nodes[p, side]
            if numbers:
                value = min(max(old + int(x % np.uint64(_DELTAS)) - 5, MIN_NUMBER), MAX_NUMBER)
            else:
                value = -(int(x % np.uint64(N_SENSORS)) + 1)
            if value == old:
                return nodes, False
            new = nodes[p : p + 1].copy()
            new[0, side] = value
            return _spliced(nodes, p, p + 1, new), True
    return nodes, False


@njit(cache=True)
def mutate_arrays(
    states: np.ndarray,
    first: np.ndarray,
    targets: np.ndarray,
    starts: np.ndarray,
    nodes: np.ndarray,
    initial: int,
    x: np.uint64,
    balanced: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, int, bool, int]:
    """``mutation.mutated`` over arrays: the mutant's arrays and its initial id, whether it
    differs from the input (the input's own arrays are returned where it does not), and the
    position of the one state it changed or added where every other state is the input's at
    its own position (-1 where not: M2 and M3 remove a state)."""
    unchanged = (states, first, targets, starts, nodes, initial, False, -1)
    kind, x = kind_of(x)
    n_states = len(states)
    n_transitions = len(targets)

    if kind == 0:  # M1: a new state, no transitions, random (cmd, par), the smallest unused id
        if n_states >= MAX_STATES:
            return unchanged
        used = np.zeros(MAX_STATES + 2, dtype=np.bool_)
        for i in range(n_states):
            used[states[i, 0]] = True
        new_id = 1
        while used[new_id]:
            new_id += 1
        command, par = added_state(x)
        new_states = np.empty((n_states + 1, 3), dtype=np.int32)
        new_states[:n_states] = states
        new_states[n_states, 0] = new_id
        new_states[n_states, 1] = command
        new_states[n_states, 2] = par
        new_first = np.empty(n_states + 2, dtype=np.int32)
        new_first[: n_states + 1] = first
        new_first[n_states + 1] = first[n_states]
        return (
            new_states,
            new_first,
            targets,
            starts,
            nodes,
            new_id if initial == 0 else initial,
            True,
            n_states,
        )

    if kind == 1 or kind == 2:  # M2: a state without incoming transitions; M3: an idle state
        candidates = np.empty(n_states, dtype=np.int64)
        n = 0
        for i in range(n_states):
            sid = states[i, 0]
            if n_states > 1 and sid == initial:
                continue
            if kind == 1:
                ok = True
                for j in range(n_transitions):
                    if targets[j] == sid:
                        ok = False
                        break
            else:
                ok = states[i, 1] == _IDLE
                for j in range(first[i], first[i + 1]):
                    if starts[j + 1] - starts[j] != 1 or nodes[starts[j], 0] != KIND_FALSE:
                        ok = False
                        break
            if ok:
                candidates[n] = i
                n += 1
        if n == 0:
            return unchanged
        i = candidates[int(x % np.uint64(n))]
        kept = _without_state(states, first, targets, starts, nodes, initial, i, kind == 2)
        return kept[0], kept[1], kept[2], kept[3], kept[4], kept[5], True, -1

    if kind == 3:  # M4: a false transition from a random state to a random state
        if n_states == 0:
            return unchanged
        i, x = state_pick(x, n_states)
        to = states[state_pick(x, n_states)[0], 0]
        p = first[i + 1]
        new_first = first.copy()
        new_first[i + 1 :] += 1
        new_targets = np.empty(n_transitions + 1, dtype=np.int32)
        new_targets[:p] = targets[:p]
        new_targets[p] = to
        new_targets[p + 1 :] = targets[p:]
        at = starts[p]
        new_starts = np.empty(n_transitions + 2, dtype=np.int32)
        new_starts[: p + 1] = starts[: p + 1]
        new_starts[p + 1 :] = starts[p:] + 1
        new_nodes = np.empty((len(nodes) + 1, 3), dtype=np.int32)
        new_nodes[:at] = nodes[:at]
        new_nodes[at, 0] = KIND_FALSE
        new_nodes[at, 1] = 0
        new_nodes[at, 2] = 0
        new_nodes[at + 1 :] = nodes[at:]
        return states, new_first, new_targets, new_starts, new_nodes, initial, True, i

    if kind == 4:  # M5: a transition whose condition is exactly false
        n = 0
        for j in range(n_transitions):
            if starts[j + 1] - starts[j] == 1 and nodes[starts[j], 0] == KIND_FALSE:
                n += 1
        if n == 0:
            return unchanged
        pick = int(x % np.uint64(n))
        keep_transition = np.ones(n_transitions, dtype=np.bool_)
        dropped = 0
        for j in range(n_transitions):
            if starts[j + 1] - starts[j] == 1 and nodes[starts[j], 0] == KIND_FALSE:
                if pick == 0:
                    keep_transition[j] = False
                    dropped = j
                    break
                pick -= 1
        keep_state = np.ones(n_states, dtype=np.bool_)
        fewer = _keep(states, first, targets, starts, nodes, keep_state, keep_transition)
        touched = _transition_of(first, dropped)
        return fewer[0], fewer[1], fewer[2], fewer[3], fewer[4], initial, True, touched

    if kind == 5:  # M6: par := |par + c| + 1 (at most 255), c in -5..5; a random cmd if <= 1
        if n_states == 0:
            return unchanged
        i, x = state_pick(x, n_states)
        command, par = shifted_par(x, states[i, 1], states[i, 2])
        if par == states[i, 2] and command == states[i, 1]:
            return unchanged
        new_states = states.copy()
        new_states[i, 1] = command
        new_states[i, 2] = par
        return new_states, first, targets, starts, nodes, initial, True, i

    # M7..M11 change one condition: a uniformly random transition's.
    if n_transitions == 0:
        return unchanged
    j, x = condition_pick(x, n_transitions)
    new, changed = mutated_condition(nodes[starts[j] : starts[j + 1]], kind, x, balanced)
    if not changed:
        return unchanged
    return _with_condition(
        states, first, targets, starts, nodes, initial, j, starts[j], starts[j + 1], new
    )


def mutated_genome(
    g: Genome, x: int, fresh_operands: FreshOperands = "balanced"
) -> tuple[Genome, bool]:
    """``mutation.mutated`` over arrays: the mutant of ``g`` for the 64-bit value ``x``, and
    whether it differs from ``g`` (``g`` itself where it does not)."""
    s, f, t, st, n, initial, changed, _ = mutate_arrays(
        *g, np.uint64(x), fresh_operands == "balanced"
    )
    return (Genome(s, f, t, st, n, int(initial)), True) if changed else (g, False)


# Cross over arrays -------------------------------------------------------------------------------


class StackedGroup(NamedTuple):
    """A parent group's genomes stacked (``stack``): parent d's states are rows
    ``offsets[d]:offsets[d + 1]`` of ``states`` (id, command, par); state row r's transitions are
    the ``transitions[r, 1]`` entries of ``targets`` and ``conditions`` from
    ``transitions[r, 0]``; transition j's condition is the ``conditions[j, 1]`` rows of ``nodes``
    from ``conditions[j, 0]``. ``sizes[d]`` is parent d's number of states plus transitions.
    (A state's transitions need not follow the previous state's: a genome arena's do not.)"""

    states: np.ndarray
    offsets: np.ndarray
    transitions: np.ndarray
    targets: np.ndarray
    conditions: np.ndarray
    nodes: np.ndarray
    sizes: np.ndarray


def stack(genomes: list[Genome]) -> StackedGroup:
    """The parent group of these genomes, in this order."""
    offsets = np.cumsum([0] + [len(g.states) for g in genomes]).astype(np.int32)
    t0 = np.cumsum([0] + [len(g.targets) for g in genomes])
    n0 = np.cumsum([0] + [len(g.nodes) for g in genomes])
    transitions = np.concatenate(
        [np.stack([g.first[:-1] + t0[d], np.diff(g.first)], axis=1) for d, g in enumerate(genomes)]
    ).astype(np.int32)
    conditions = np.concatenate(
        [
            np.stack([g.starts[:-1] + n0[d], np.diff(g.starts)], axis=1)
            for d, g in enumerate(genomes)
        ]
    ).astype(np.int32)
    return StackedGroup(
        np.concatenate([g.states for g in genomes]).astype(np.int32).reshape(-1, 3),
        offsets,
        transitions.reshape(-1, 2),
        np.concatenate([g.targets for g in genomes]).astype(np.int32),
        conditions.reshape(-1, 2),
        np.concatenate([g.nodes for g in genomes]).astype(np.int32).reshape(-1, 3),
        np.array([len(g.states) + len(g.targets) for g in genomes], dtype=np.int64),
    )


@njit(cache=True)
def _pick(shares: np.ndarray, x: float) -> int:
    # bisect.bisect_right(shares, x): the first parent whose cumulative share exceeds x.
    lo = 0
    hi = len(shares)
    while lo < hi:
        mid = (lo + hi) // 2
        if x < shares[mid]:
            hi = mid
        else:
            lo = mid + 1
    return lo


@njit(cache=True)
def _same_targets(targets: np.ndarray, a: np.ndarray, b: np.ndarray) -> bool:
    """Whether the transitions (first, count) a and b have the same targets in the same order."""
    count = a[1]
    if b[1] != count:
        return False
    j = 0
    while j < count and targets[a[0] + j] == targets[b[0] + j]:
        j += 1
    return j == count


@njit(cache=True)
def _keyed(targets: np.ndarray, span: np.ndarray, key: int) -> int:
    """The transition of ``span`` (first, count) that has ``key`` (its target + 256 * k for the
    k-th to that target, automaton.keyed_transitions), -1 if none."""
    target = key % 256
    k = key // 256
    for j in range(span[0], span[0] + span[1]):
        if targets[j] == target:
            if k == 0:
                return j
            k -= 1
    return -1


@njit(cache=True)
def cross_arrays(
    states: np.ndarray,
    offsets: np.ndarray,
    transitions: np.ndarray,
    targets: np.ndarray,
    conditions: np.ndarray,
    nodes: np.ndarray,
    fitness: np.ndarray,
    u: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """``recombination.cross_parent`` over a stacked group (:class:`StackedGroup`) and its draws
    ``u`` (``rng.random(1 + max(sizes))``): the child's states, first, targets, starts and nodes
    (:class:`Genome`'s layout) and the topology parent's position."""
    p = len(offsets) - 1
    weights = np.maximum(fitness, 0.0)
    if not np.any(weights):
        weights = np.ones(p)
    cum = np.cumsum(weights)
    shares = cum / cum[-1]
    shares[-1] = np.inf
    t = _pick(shares, u[0]) if p > 1 else 0
    top = offsets[t]
    n = offsets[t + 1] - top
    # Each parent's state row of every id up to the group's largest, -1 where it has none.
    largest = 0
    for r in range(offsets[p]):
        largest = max(largest, states[r, 0])
    rows = np.full((p, largest + 1), -1, dtype=np.int64)
    for d in range(p):
        for r in range(offsets[d], offsets[d + 1]):
            rows[d, states[r, 0]] = r
    child_states = states[top : top + n].copy()
    child_first = np.empty(n + 1, dtype=np.int32)
    child_first[0] = 0
    for i in range(n):
        child_first[i + 1] = child_first[i] + transitions[top + i, 1]
    n_transitions = child_first[n]
    # The transition whose target and condition each of the child's takes: the topology's own
    # unless a donor's replaces it.
    source = np.empty(n_transitions, dtype=np.int64)
    for i in range(n):
        for j in range(transitions[top + i, 1]):
            source[child_first[i] + j] = transitions[top + i, 0] + j
    for i in range(n if p > 1 else 0):
        r = top + i
        sid = states[r, 0]
        common = True
        for d in range(p):
            if rows[d, sid] < 0:
                common = False
                break
        if not common:
            continue
        own = transitions[r]
        here = 1 + n + child_first[i]
        donor = rows[_pick(shares, u[1 + i]), sid]
        child_states[i, 1] = states[donor, 1]
        child_states[i, 2] = states[donor, 2]
        count = own[1]
        if count == 0:
            continue
        positional = True
        for d in range(p):
            if not _same_targets(targets, transitions[rows[d, sid]], own):
                positional = False
                break
        for j in range(count):
            key = 0
            if not positional:
                # Matched by key (target + 256 * k), and only where every version whose
                # targets differ from the topology's has that key; elsewhere the topology's own.
                key = targets[own[0] + j]
                for jj in range(own[0], own[0] + j):
                    if targets[jj] == targets[own[0] + j]:
                        key += 256
                shared = True
                for d in range(p):
                    v = transitions[rows[d, sid]]
                    if not _same_targets(targets, v, own) and _keyed(targets, v, key) < 0:
                        shared = False
                        break
                if not shared:
                    continue
            # (In a version with the topology's targets the key finds the j-th transition.)
            version = transitions[rows[_pick(shares, u[here + j]), sid]]
            if positional:
                source[child_first[i] + j] = version[0] + j
            else:
                source[child_first[i] + j] = _keyed(targets, version, key)
    child_targets = np.empty(n_transitions, dtype=np.int32)
    child_starts = np.empty(n_transitions + 1, dtype=np.int32)
    child_starts[0] = 0
    for j in range(n_transitions):
        child_targets[j] = targets[source[j]]
        child_starts[j + 1] = child_starts[j] + conditions[source[j], 1]
    child_nodes = np.empty((child_starts[n_transitions], 3), dtype=np.int32)
    for j in range(n_transitions):
        at = conditions[source[j], 0]
        child_nodes[child_starts[j] : child_starts[j + 1]] = nodes[
            at : at + conditions[source[j], 1]
        ]
    return child_states, child_first, child_targets, child_starts, child_nodes, t


def crossed_genome(
    genomes: list[Genome], fitness: list[float] | list[int], rng: np.random.Generator
) -> tuple[Genome, int]:
    """``recombination.cross_parent`` over arrays: the child and its topology parent's position,
    drawing from ``rng`` as ``cross_parent`` does."""
    if len(genomes) == 1:
        return genomes[0], 0  # cross_parent draws nothing for a group of one
    group = stack(genomes)
    u = rng.random(1 + int(group.sizes.max()))
    s, f, t, st, n, top = cross_arrays(*group[:-1], np.asarray(fitness, dtype=np.float64), u)
    return Genome(s, f, t, st, n, genomes[top].initial), int(top)

"""Automata compiled to flat integer arrays for the kernel: a pool of compiled states per swarm.

Automata are immutable and a genome change rebuilds only what it touches, so consecutive genomes
of a robot (and the genomes of its neighbours after reproduction) share almost all their
:class:`State` objects. The pool therefore compiles *states*, each once, into shared arrays; an
automaton is then just the map from its state ids to pool entries, which the swarm writes into
its robot's row of a (robots, 256) table. Unchanged genomes are the same object and cost nothing.

Layout (opcodes and commands are those of :mod:`marbctl.engine.kernel`):

- ``states`` (capacity, 4) int32: command, par, first transition, transition count.
- ``transitions`` (capacity, 3) int32: target state *id*, first code word, code length.
- ``code`` (capacity, 3) int32: conditions in postfix (children before their AND/OR), one word
  (opcode, x, y) per node; a comparison's operands are a number 1..255 or -k for sensor h_k.
"""

from __future__ import annotations

import numpy as np

from marbctl.engine import kernel as k
from marbctl.model.automaton import Automaton, Command, State
from marbctl.model.condition import And, Compare, Condition, Const, Or, Sensor

_COMMANDS = {
    Command.Move: k.MOVE,
    Command.TurnLeft: k.TURN_LEFT,
    Command.TurnRight: k.TURN_RIGHT,
    Command.Stop: k.STOP,
    Command.Idle: k.IDLE,
}
_OPCODES = {
    "<": k.OP_LT,
    ">": k.OP_GT,
    "<=": k.OP_LE,
    ">=": k.OP_GE,
    "=": k.OP_EQ,
    "!=": k.OP_NE,
    "~": k.OP_SIM,
    "!~": k.OP_DISSIM,
}
_BINARY: dict[type[Condition], int] = {And: k.OP_AND, Or: k.OP_OR}


def _operand(z: int | Sensor) -> int:
    return -z.index if type(z) is Sensor else z  # type: ignore[return-value]


def emit(cond: Condition, out: list[tuple[int, int, int]]) -> None:
    """Append the postfix code words of a condition to ``out`` (iteratively: trees may be deep)."""
    todo: list[tuple[Condition, bool]] = [(cond, False)]
    while todo:
        c, expanded = todo.pop()
        tp = type(c)
        if tp is Compare:
            out.append((_OPCODES[c.op], _operand(c.left), _operand(c.right)))  # type: ignore[attr-defined]
        elif tp is Const:
            out.append((k.OP_TRUE if c.value else k.OP_FALSE, 0, 0))  # type: ignore[attr-defined]
        elif expanded:
            out.append((_BINARY[tp], 0, 0))
        else:
            todo.append((c, True))
            todo.append((c.right, False))  # type: ignore[attr-defined]
            todo.append((c.left, False))  # type: ignore[attr-defined]


def _grow(array: np.ndarray, size: int) -> np.ndarray:
    if size <= array.shape[0]:
        return array
    capacity = array.shape[0]
    while capacity < size:
        capacity *= 2
    grown = np.zeros((capacity, array.shape[1]), dtype=array.dtype)
    grown[: array.shape[0]] = array
    return grown


class Pool:
    """The compiled states of one swarm, shared by all its robots' automata.

    Entries are never removed while the swarm lives (a run creates some ten thousand states);
    the pool keeps the compiled objects alive, so their ``id`` stays theirs.

    Attributes:
        states, transitions, code: the arrays (module docstring); only the first
            ``n_states``, ``n_transitions``, ``n_words`` rows are used.
    """

    def __init__(self, states: int = 256, transitions: int = 512, words: int = 2048) -> None:
        self.states = np.zeros((states, 4), dtype=np.int32)
        self.transitions = np.zeros((transitions, 3), dtype=np.int32)
        self.code = np.zeros((words, 3), dtype=np.int32)
        self.n_states = 0
        self.n_transitions = 0
        self.n_words = 0
        self._by_state: dict[int, tuple[State, int]] = {}
        self._by_automaton: dict[int, tuple[Automaton, np.ndarray, np.ndarray]] = {}

    def state(self, s: State) -> int:
        """The pool index of a state, compiling it on first sight."""
        entry = self._by_state.get(id(s))
        if entry is not None:
            return entry[1]
        code: list[tuple[int, int, int]] = []
        rows = []
        for t in s.transitions:
            start = len(code)
            emit(t.cond, code)
            rows.append((t.to, self.n_words + start, len(code) - start))
        index = self.n_states
        self.states = _grow(self.states, index + 1)
        self.states[index] = (_COMMANDS[s.op], s.par, self.n_transitions, len(rows))
        if rows:
            m = self.n_transitions
            self.transitions = _grow(self.transitions, m + len(rows))
            self.transitions[m : m + len(rows)] = rows
            self.n_transitions = m + len(rows)
            w = self.n_words
            self.code = _grow(self.code, w + len(code))
            self.code[w : w + len(code)] = code
            self.n_words = w + len(code)
        self.n_states = index + 1
        self._by_state[id(s)] = (s, index)
        return index

    def automaton(self, a: Automaton) -> tuple[np.ndarray, np.ndarray]:
        """An automaton as (state ids, their pool indices), both (n_states,) int64."""
        entry = self._by_automaton.get(id(a))
        if entry is None:
            states = a.states
            entry = (
                a,
                np.array([s.id for s in states], dtype=np.int64),
                np.array([self.state(s) for s in states], dtype=np.int64),
            )
            self._by_automaton[id(a)] = entry
        return entry[1], entry[2]


def reachable_count(a: Automaton) -> int:
    """The number of states reachable from q0, cached in the automaton (for the records)."""
    derived = a.derived
    n: int | None = derived.get("engine.reachable")
    if n is None:
        n = len(a.reachable())
        derived["engine.reachable"] = n
    return n


def transition_count(a: Automaton) -> int:
    """The number of transitions of all states, cached in the automaton (for the records)."""
    derived = a.derived
    n: int | None = derived.get("engine.transitions")
    if n is None:
        n = sum(len(s.transitions) for s in a.states)
        derived["engine.transitions"] = n
    return n

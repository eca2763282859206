"""Automata compiled to flat integer arrays for the kernel: a pool of compiled states per swarm.

Automata are immutable and a genome change rebuilds only what it touches, so consecutive genomes
of a robot (and the genomes of its neighbours after reproduction) share almost all their
:class:`State` objects. The pool therefore compiles *states*, each once, into shared arrays; an
automaton is then just the map from its state ids to pool entries, which the swarm writes into
its robot's row of a (robots, 256) table. Unchanged genomes are the same object and cost nothing.

Layout (opcodes and commands are those of :mod:`marbctl.engine.kernel`):

- ``states`` (capacity, 5) int32: command, par, first transition, transition count, and the bit
  set of the sensors its conditions read (bit k - 1 for h_k; written by kernel.sensor_masks).
- ``transitions`` (capacity, 5) int32: target state *id*, first code word, code length, the
  condition's structure (two transitions' conditions are equal as trees, ``==``, what Cross
  compares, iff their structures are; constants are not folded here), and the transition's bytes
  in the wire encoding (marbctl.model.wire); the last two only in a pool for Cross.
- ``code`` (capacity, 3) int32: conditions in postfix (children before their AND/OR), one word
  (opcode, x, y) per node; a comparison's operands are a number 1..255 or -k for sensor h_k.
  Constant operands of AND/OR are folded away (the result is the same for every reading).
"""

from __future__ import annotations

from array import array
from operator import attrgetter
from typing import NamedTuple

import numpy as np

from marbctl.engine import kernel as k
from marbctl.model.automaton import Automaton, Command, State, take_edit
from marbctl.model.condition import And, Compare, Condition, Const, Sensor
from marbctl.model.wire import state_size, transition_size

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


class Entry(NamedTuple):
    """An automaton in the pool, packed as the swarm hands it to kernel.load_maps (its number of
    states n, its n state ids, then the pool index of each state), and its number of states plus
    transitions (what Cross draws for)."""

    packed: array[int]
    size: int

    @property
    def ids(self) -> array[int]:
        """The state ids, in the automaton's order."""
        return self.packed[1 : 1 + self.packed[0]]

    @property
    def indices(self) -> array[int]:
        """The pool index of each state, in the automaton's order."""
        return self.packed[1 + self.packed[0] :]


_STATE_ID = attrgetter("id")
_TRANSITIONS = attrgetter("transitions")
# A compiled condition node: (node, first word, words, constant value or -1, structure, the wire
# bytes of a transition with this condition).
_Compiled = tuple[Condition, int, int, int, int, int]
_AUTOMATON_CACHE = 2048


def _operand(z: int | Sensor) -> int:
    return -z.index if type(z) is Sensor else z  # type: ignore[return-value]


class Pool:
    """The compiled states of one swarm, shared by all its robots' automata.

    Entries are never removed while the swarm lives (a run creates some ten thousand states);
    the pool keeps the compiled objects alive, so their ``id`` stays theirs. Conditions are
    compiled once too: transitions that share a condition object (Cross and mutation share all
    they do not change) point at the same code words. New rows collect in flat buffers and reach
    the arrays in :meth:`flush`, once before each kernel call.

    Args:
        cross: fill the transitions' structures and wire bytes, which only Cross reads
            (marbctl.engine.crossing); without, both are 0.

    Attributes:
        states, transitions, code: the arrays (module docstring), valid after :meth:`flush`.
    """

    def __init__(self, cross: bool = True) -> None:
        self.cross = cross
        self.states = np.zeros((0, 5), dtype=np.int32)
        self.transitions = np.zeros((0, 5), dtype=np.int32)
        self.code = np.zeros((0, 3), dtype=np.int32)
        # The rows, flat (5, 5 and 3 numbers per row), as the arrays will hold them.
        self._states = array("i")
        # Each state's size in the wire encoding (marbctl.model.wire), -1 until asked for.
        self._wire = array("i")
        # The compiled states by index; holding them keeps their ids theirs while the pool lives
        # (conditions are held by _by_condition).
        self._compiled: list[State] = []
        self._transitions = array("i")
        self._words = array("i")
        self._flushed = (0, 0, 0)
        self._by_state: dict[int, int] = {}
        # Every condition node seen (_Compiled).
        self._by_condition: dict[int, _Compiled] = {}
        # A number per distinct condition tree: a leaf by its word, a node by its kind and its
        # operands' structures.
        self._structures: dict[tuple[int, int, int, int], int] = {}
        self._by_automaton: dict[int, tuple[Automaton, Entry]] = {}

    def condition(self, c: Condition) -> tuple[int, int, int]:
        """(first code word, number of words, structure) of a condition, compiling it on first
        sight.

        Every node is compiled once: a new tree copies the words of its known subtrees. The
        constant operands that M8 wraps around a condition fold away exactly
        ((c AND true) = c, (c AND false) = false, (c OR false) = c, (c OR true) = true), so such a
        node costs neither words nor evaluation time; and it shares the words of what it folds to.
        """
        cache = self._by_condition
        entry = cache.get(id(c))
        if entry is None:
            todo = [c]
            while todo:
                node = todo[-1]
                if id(node) in cache:
                    todo.pop()
                    continue
                tp = type(node)
                if tp is Compare or tp is Const:
                    todo.pop()
                    cache[id(node)] = self._leaf(node)
                    continue
                left = cache.get(id(node.left))  # type: ignore[attr-defined]
                right = cache.get(id(node.right))  # type: ignore[attr-defined]
                if left is None:
                    todo.append(node.left)  # type: ignore[attr-defined]
                if right is None:
                    todo.append(node.right)  # type: ignore[attr-defined]
                if left is None or right is None:
                    continue
                todo.pop()
                cache[id(node)] = self._binary(node, tp is And, left, right)
            entry = cache[id(c)]
        return entry[1], entry[2], entry[4]

    def _structure(self, key: tuple[int, int, int, int]) -> int:
        structures = self._structures
        return structures.setdefault(key, len(structures))

    def _leaf(self, node: Condition) -> _Compiled:
        words = self._words
        start = len(words) // 3
        if type(node) is Const:
            value = 1 if node.value else 0
            word = (k.OP_TRUE if value else k.OP_FALSE, 0, 0)
        else:
            value = -1
            word = (_OPCODES[node.op], _operand(node.left), _operand(node.right))  # type: ignore[attr-defined]
        words.extend(word)
        if not self.cross:
            return (node, start, 1, value, 0, 0)
        return (node, start, 1, value, self._structure((0, *word)), transition_size(node))

    def _binary(
        self,
        node: Condition,
        conjunction: bool,
        left: _Compiled,
        right: _Compiled,
    ) -> _Compiled:
        structure = size = 0
        if self.cross:
            structure = self._structure((1, 1 if conjunction else 0, left[4], right[4]))
            size = transition_size(node)
        # The absorbing constant (false for AND, true for OR) wins; the neutral one vanishes.
        absorbing = 0 if conjunction else 1
        for side, other in ((left, right), (right, left)):
            if side[3] == absorbing:
                return (node, side[1], side[2], absorbing, structure, size)
            if side[3] == 1 - absorbing:
                return (node, other[1], other[2], other[3], structure, size)
        words = self._words
        start = len(words) // 3
        words.extend(words[3 * left[1] : 3 * (left[1] + left[2])])
        words.extend(words[3 * right[1] : 3 * (right[1] + right[2])])
        words.extend((k.OP_AND if conjunction else k.OP_OR, 0, 0))
        return (node, start, left[2] + right[2] + 1, -1, structure, size)

    def state(self, s: State) -> int:
        """The pool index of a state, compiling it on first sight."""
        index = self._by_state.get(id(s))
        if index is not None:
            return index
        rows = self._transitions
        first = len(rows) // 5
        conditions = self._by_condition
        for t in s.transitions:
            known = conditions.get(id(t.cond))
            if known is None:
                self.condition(t.cond)
                known = conditions[id(t.cond)]
            rows.extend((t.to, known[1], known[2], known[4], known[5]))
        index = len(self._states) // 5
        self._states.extend((_COMMANDS[s.op], s.par, first, len(s.transitions), 0))
        self._wire.append(-1)
        self._compiled.append(s)
        self._by_state[id(s)] = index
        return index

    def automaton(self, a: Automaton) -> Entry:
        """An automaton's state ids and their pool indices, compiling new states."""
        known = self._by_automaton.get(id(a))
        if known is not None:
            return known[1]
        states = a.states
        edit = take_edit(a)
        source = None if edit is None else self._by_automaton.get(id(edit[0]))
        if source is not None:
            # A mutation's result (its source loaded before): the source's entry with the state
            # at one position new.
            i = edit[1]  # type: ignore[index]
            s = states[i]
            old = source[1].packed
            n = old[0]
            size = source[1].size + len(s.transitions)
            if i < n:
                packed = array("q", old)
                packed[1 + i] = s.id
                packed[1 + n + i] = self.state(s)
                size -= len(edit[0].states[i].transitions)  # type: ignore[index]
            else:
                packed = array("q", (n + 1,))
                packed += old[1 : 1 + n]
                packed.append(s.id)
                packed += old[1 + n :]
                packed.append(self.state(s))
                size += 1
        else:
            # Mostly known states: look them all up at C speed, compile only if one is new.
            indices = list(map(self._by_state.get, map(id, states)))
            if None in indices:
                for i, index in enumerate(indices):
                    if index is None:
                        indices[i] = self.state(states[i])
            packed = array("q", (len(states),))
            packed.extend(map(_STATE_ID, states))
            packed.extend(indices)  # type: ignore[arg-type]
            size = len(states) + sum(map(len, map(_TRANSITIONS, states)))
        entry = Entry(packed, size)
        # Automata come back (a neighbour's genome cloned, a Memory Genome restored) but most are
        # seen once: a bounded cache, emptied when full, keeps the memory of a run flat.
        if len(self._by_automaton) >= _AUTOMATON_CACHE:
            self._by_automaton.clear()
        self._by_automaton[id(a)] = (a, entry)
        return entry

    def wire_size(self, a: Automaton) -> int:
        """marbctl.model.wire.wire_size of an automaton, from its compiled states' sizes (kept on
        the automaton like wire_size's own)."""
        derived = a.derived
        size: int | None = derived.get("wire_size")
        if size is None:
            wire = self._wire
            size = 2
            for index in self.automaton(a).indices:
                w = wire[index]
                if w < 0:
                    w = wire[index] = state_size(self._compiled[index])
                size += w
            derived["wire_size"] = size
        return size

    def flush(self) -> None:
        """Bring the arrays up to date with everything compiled so far."""
        done = self._flushed
        end = (len(self._states) // 5, len(self._transitions) // 5, len(self._words) // 3)
        if end == done:
            return
        self.states = _room(self.states, end[0], done[0])
        self.transitions = _room(self.transitions, end[1], done[1])
        self.code = _room(self.code, end[2], done[2])
        k.flush_pool(
            self.states,
            self._states,
            self.transitions,
            self._transitions,
            self.code,
            self._words,
            *done,
        )
        self._flushed = end


def _room(target: np.ndarray, end: int, done: int) -> np.ndarray:
    """``target`` if it has ``end`` rows, else a copy of its first ``done`` rows in an array of
    twice its rows (at least ``end``), so that a run copies each row only a few times; rows
    beyond the used ones are zeros."""
    if end <= target.shape[0]:
        return target
    grown = np.zeros((max(2 * target.shape[0], end, 256), target.shape[1]), np.int32)
    grown[:done] = target[:done]
    return grown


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

"""A compact binary encoding of automata: what a robot would send another over the air.

The paper discusses the memory and communication limits of multi-parent recombination on real
robots; the engine counts the bytes of genome each robot receives in this encoding
(docs/model.md, "Mating by encounter"). The encoding is lossless (:func:`decode` inverts
:func:`encode`) and byte-aligned, as a robot's firmware would read it:

- 2 bytes: the number of states (0..255) and q0's id (0 for the empty automaton);
- per state, in creation order: its id, its command (the index in ``COMMANDS``), its par, the
  number of its transitions (unsigned LEB128: one byte below 128), then each transition: its
  target id and its condition;
- a condition in prefix order: ``0`` false, ``1`` true, ``2`` AND and ``3`` OR (each followed by
  its two operands), or a comparison in 3 bytes: ``16 + 4 * op + 2 * (left is a sensor) +
  (right is a sensor)`` (op: the index in ``OPERATORS``), then its two operands (a number
  1..255, or the sensor's index 1..7).

So a comparison costs 3 bytes, a constant or an AND/OR 1, a transition 1 plus its condition and
a state 4 plus its transitions: :func:`wire_size` counts that without building the bytes (from
the counts every condition carries) and keeps it on the automaton. (The engine counts the same
from its pool of compiled states, each state once: marbctl.engine.compile.Pool.wire_size.)
"""

from __future__ import annotations

from marbctl.errors import MarbctlError
from marbctl.model.automaton import COMMANDS, Automaton, State, Transition
from marbctl.model.condition import (
    FALSE,
    OPERATORS,
    SENSORS,
    TRUE,
    Compare,
    Condition,
    Const,
    Operand,
    Or,
    Sensor,
    new_and,
    new_compare,
    new_or,
)

_AND = 2
_OR = 3
_COMPARE = 16
_COMMAND_INDEX = {c: i for i, c in enumerate(COMMANDS)}
_OPERATOR_INDEX = {op: i for i, op in enumerate(OPERATORS)}


class WireError(MarbctlError, ValueError):
    """Bytes that are not an automaton in the wire encoding."""


def _varint_size(value: int) -> int:
    size = 1
    while value >= 0x80:
        value >>= 7
        size += 1
    return size


def condition_size(c: Condition) -> int:
    """The bytes of one condition in :func:`encode`'s output."""
    # One byte per node plus one per operand of each comparison (the counts every condition node
    # carries: nodes, numbers, sensors, ...).
    nodes, numbers, sensors, _ = c._counts
    return nodes + numbers + sensors


def transition_size(cond: Condition) -> int:
    """The bytes in :func:`encode`'s output of a transition with condition ``cond``: its target,
    then the condition."""
    return 1 + condition_size(cond)


def _transition_size(t: Transition) -> int:
    return transition_size(t.cond)


def state_size(s: State) -> int:
    """The bytes of one state and its transitions in :func:`encode`'s output."""
    transitions = s.transitions
    return 3 + _varint_size(len(transitions)) + sum(map(_transition_size, transitions))


def wire_size(a: Automaton) -> int:
    """The length of ``encode(a)`` in bytes, computed once per automaton."""
    derived = a.derived
    size = derived.get("wire_size")
    if size is None:
        size = 2 + sum(state_size(s) for s in a.states)
        derived["wire_size"] = size
    return size


def _operand_byte(z: Operand) -> int:
    return z.index if isinstance(z, Sensor) else z


def _encode_condition(c: Condition, out: bytearray) -> None:
    todo = [c]
    while todo:
        node = todo.pop()
        tp = type(node)
        if tp is Const:
            out.append(1 if node is TRUE else 0)
        elif tp is Compare:
            left = node.left  # type: ignore[attr-defined]
            right = node.right  # type: ignore[attr-defined]
            out.append(
                _COMPARE
                + 4 * _OPERATOR_INDEX[node.op]  # type: ignore[attr-defined]
                + 2 * (type(left) is Sensor)
                + (type(right) is Sensor)
            )
            out.append(_operand_byte(left))
            out.append(_operand_byte(right))
        else:
            out.append(_OR if tp is Or else _AND)
            todo.append(node.right)  # type: ignore[attr-defined]
            todo.append(node.left)  # type: ignore[attr-defined]


def encode(a: Automaton) -> bytes:
    """The automaton in the wire encoding (module docstring)."""
    out = bytearray((len(a.states), a.initial or 0))
    for s in a.states:
        out += bytes((s.id, _COMMAND_INDEX[s.op], s.par))
        count = len(s.transitions)
        while count >= 0x80:
            out.append((count & 0x7F) | 0x80)
            count >>= 7
        out.append(count)
        for t in s.transitions:
            out.append(t.to)
            _encode_condition(t.cond, out)
    return bytes(out)


class _Reader:
    def __init__(self, data: bytes) -> None:
        self.data = data
        self.at = 0

    def byte(self) -> int:
        if self.at >= len(self.data):
            raise WireError(f"truncated at byte {self.at}: expected more of the automaton")
        value = self.data[self.at]
        self.at += 1
        return value

    def varint(self) -> int:
        value = 0
        shift = 0
        while True:
            b = self.byte()
            if b == 0 and shift > 0:
                raise WireError(f"byte {self.at - 1}: a count with a needless zero byte")
            value |= (b & 0x7F) << shift
            if b < 0x80:
                return value
            shift += 7

    def operand(self, sensor: bool) -> Operand:
        value = self.byte()
        if sensor:
            if not 1 <= value <= len(SENSORS):
                raise WireError(f"byte {self.at - 1}: sensor index {value}, expected 1..7")
            return SENSORS[value - 1]
        if value == 0:
            raise WireError(f"byte {self.at - 1}: number 0, expected 1..255")
        return value

    def condition(self) -> Condition:
        tag = self.byte()
        if tag <= 1:
            return TRUE if tag == 1 else FALSE
        if tag in (_AND, _OR):
            left = self.condition()
            right = self.condition()
            return new_and(left, right) if tag == _AND else new_or(left, right)
        code = tag - _COMPARE
        if not 0 <= code < 4 * len(OPERATORS):
            raise WireError(f"byte {self.at - 1}: condition tag {tag} is not defined")
        return new_compare(
            OPERATORS[code // 4], self.operand(bool(code & 2)), self.operand(bool(code & 1))
        )


def decode(data: bytes) -> Automaton:
    """The automaton that ``data`` encodes (the inverse of :func:`encode`).

    Raises:
        WireError: the bytes are truncated, too long or hold a value out of range.
        AutomatonError: they decode to states that do not form a valid automaton.
    """
    reader = _Reader(data)
    count = reader.byte()
    initial = reader.byte()
    states = []
    for _ in range(count):
        sid = reader.byte()
        command = reader.byte()
        if command >= len(COMMANDS):
            raise WireError(f"byte {reader.at - 1}: command {command}, expected 0..4")
        par = reader.byte()
        transitions = []
        for _ in range(reader.varint()):
            to = reader.byte()
            transitions.append(Transition(reader.condition(), to))
        states.append(State(sid, COMMANDS[command], par, transitions))
    if reader.at != len(data):
        raise WireError(f"{len(data) - reader.at} bytes after the automaton's end")
    return Automaton(states, initial or None)

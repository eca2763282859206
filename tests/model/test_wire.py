"""The wire encoding: a lossless round trip whose length wire_size predicts."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from marbctl.model import EMPTY, Automaton, Command, State, Transition, parse_condition
from marbctl.model.wire import WireError, decode, encode, wire_size
from tests.model.strategies import automata, few_examples


@few_examples
@given(automata(max_states=8))
def test_decode_inverts_encode(a: Automaton) -> None:
    assert decode(encode(a)) == a


@few_examples
@given(automata(max_states=8))
def test_wire_size_is_the_encoded_length(a: Automaton) -> None:
    assert wire_size(a) == len(encode(a))


def test_a_small_automaton_byte_by_byte() -> None:
    # q0 = 3: Move 12, one transition to 7 under h2 < 40; state 7: TurnLeft 90, none.
    a = Automaton(
        [
            State(3, Command.Move, 12, [Transition(parse_condition("h2 < 40"), 7)]),
            State(7, Command.TurnLeft, 90),
        ],
        3,
    )
    assert encode(a) == bytes([2, 3, 3, 0, 12, 1, 7, 16 + 0 + 2, 2, 40, 7, 1, 90, 0])
    assert wire_size(a) == 14


def test_the_empty_automaton_is_two_bytes() -> None:
    assert encode(EMPTY) == b"\x00\x00"
    assert decode(b"\x00\x00") == EMPTY


def test_many_transitions_take_a_longer_count() -> None:
    loops = [Transition(parse_condition("true"), 1)] * 130
    a = Automaton([State(1, Command.Idle, 1, loops)], 1)
    assert wire_size(a) == len(encode(a)) == 2 + 3 + 2 + 130 * 2
    assert decode(encode(a)) == a


@given(st.binary(max_size=40))
def test_arbitrary_bytes_decode_or_are_refused(data: bytes) -> None:
    try:
        a = decode(data)
    except (WireError, ValueError):
        return
    assert encode(a) == data


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (b"\x01", "truncated"),
        (b"\x00\x00\x00", "after the automaton's end"),
        (bytes([1, 1, 1, 9, 1, 0]), "command 9"),
        (bytes([1, 1, 1, 0, 1, 1, 1, 99]), "condition tag 99"),
        (bytes([1, 1, 1, 0, 1, 1, 1, 18, 8, 1]), "sensor index 8"),
        (bytes([1, 1, 1, 0, 1, 0x80, 0]), "needless zero byte"),
    ],
)
def test_bad_bytes_name_what_is_wrong(data: bytes, message: str) -> None:
    with pytest.raises(WireError, match=message):
        decode(data)

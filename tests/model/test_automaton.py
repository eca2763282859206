"""Automata (docs/spec.md §2): the file format, δ, reachability, errors, value semantics, schema."""

from __future__ import annotations

import copy
import json
import pickle
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

import marbctl
from marbctl.model import (
    EMPTY,
    Automaton,
    AutomatonError,
    Command,
    State,
    Transition,
    automaton_json_schema,
    parse_condition,
)
from marbctl.model.schema import SCHEMA_PATH, main, schema_text
from tests.model.strategies import automata, few_examples, sensor_values

FIG2 = (
    '{"initial": 1, "states": ['
    '{"id": 1, "op": "Move", "par": 1, "transitions": [{"to": 2, "cond": "h2 >= 30"}]}, '
    '{"id": 2, "op": "TurnRight", "par": 1, "transitions": [{"to": 1, "cond": "h2 < 30"}]}]}'
)


def _v(h2: int) -> list[int]:
    return [0, h2, 0, 0, 0, 0, 0]


def test_fig2_reads_writes_and_steps_as_in_the_paper() -> None:
    a = Automaton.from_json(FIG2)
    assert a.to_json() == json.loads(FIG2)
    assert a.initial == 1
    assert [s.id for s in a.states] == [1, 2]
    assert a.states[0].op == "Move" and a.states[0].op is Command.Move
    assert a.states[1].transitions[0].cond == parse_condition("h2 < 30")
    assert a.step(1, _v(0)) == 1  # nothing ahead: no transition holds, back to q0
    assert a.step(1, _v(30)) == 2
    assert a.step(2, _v(200)) == 1  # implicit transition to q0
    assert a.step(2, _v(10)) == 1
    assert a.reachable() == {1, 2}
    assert a.state(2).op == "TurnRight"
    assert 2 in a and 3 not in a


def test_the_empty_automaton() -> None:
    a = Automaton.from_json('{"initial": null, "states": []}')
    assert a == EMPTY == Automaton()
    assert a.to_json() == {"initial": None, "states": []}
    assert a.step(1, _v(0)) is None
    assert a.reachable() == set()
    assert a.text() == "(empty automaton)"


def test_the_text_rendering_has_a_line_per_state_and_transition() -> None:
    assert Automaton.from_json(FIG2).text() == (
        "*1 Move 1\n    h2 >= 30 -> 2\n 2 TurnRight 1\n    h2 < 30 -> 1"
    )


def test_commands_compare_equal_to_their_names() -> None:
    assert [c.value for c in Command] == ["Move", "TurnLeft", "TurnRight", "Stop", "Idle"]
    assert Command.TurnLeft == "TurnLeft" and str(Command.Idle) == "Idle"
    assert json.dumps(Command.Stop) == '"Stop"'


def test_the_public_api_reexports_the_automaton_names() -> None:
    assert marbctl.Automaton is Automaton and marbctl.State is State
    assert marbctl.Transition is Transition and marbctl.Command is Command
    assert marbctl.AutomatonError is AutomatonError and issubclass(AutomatonError, ValueError)


def _reference_step(doc: dict[str, Any], q: int, v: list[int]) -> int | None:
    """δ read directly off the JSON document (docs/spec.md §2)."""
    if not doc["states"]:
        return None
    (state,) = [s for s in doc["states"] if s["id"] == q]
    for t in state["transitions"]:
        if parse_condition(t["cond"]).evaluate(v):
            return int(t["to"])
    return int(doc["initial"])


@few_examples
@given(automata(min_states=1), st.data())
def test_step_takes_the_first_true_transition_else_q0(a: Automaton, data: st.DataObject) -> None:
    doc = a.to_json()
    for _ in range(5):
        q = data.draw(st.sampled_from([s.id for s in a.states]))
        v = data.draw(sensor_values)
        assert a.step(q, v) == _reference_step(doc, q, v)


@few_examples
@given(automata())
def test_json_round_trips(a: Automaton) -> None:
    doc = a.to_json()
    assert Automaton.from_json(doc) == a
    text = json.dumps(doc)
    b = Automaton.from_json(text)
    assert b == a and hash(b) == hash(a)
    assert b.to_json() == doc
    assert json.loads(json.dumps(b.to_json())) == doc


@few_examples
@given(automata())
def test_reachable_follows_transitions_from_q0(a: Automaton) -> None:
    reached = a.reachable()
    if a.initial is None:
        assert reached == set()
        return
    assert a.initial in reached
    edges = {(s.id, t.to) for s in a.states for t in s.transitions}
    # Closed under transitions, and every reached state but q0 has an edge from a reached one.
    assert all(dst in reached for src, dst in edges if src in reached)
    assert all(any((src, q) in edges for src in reached) for q in reached - {a.initial})


def test_unreachable_states_are_not_reachable() -> None:
    a = Automaton(
        [
            State(1, "Move", 5, [Transition(parse_condition("false"), 2)]),
            State(2, "Stop", 1),
            State(3, "Idle", 1, [Transition(parse_condition("true"), 1)]),
        ],
        1,
    )
    assert a.reachable() == {1, 2}


def _doc(*states: dict[str, Any], initial: Any = 1) -> dict[str, Any]:
    return {"initial": initial, "states": list(states)}


def _state(id: Any = 1, op: Any = "Move", par: Any = 1, **t: Any) -> dict[str, Any]:
    return {"id": id, "op": op, "par": par, "transitions": t.get("transitions", [])}


@pytest.mark.parametrize(
    ("doc", "state", "message"),
    [
        (_doc(_state(1), _state(1)), 1, "state 1: duplicate id"),
        (
            _doc(_state(1, transitions=[{"to": 7, "cond": "true"}])),
            1,
            "state 1: transition 0 goes to state 7, which does not exist",
        ),
        (
            _doc(_state(1, op="Jump")),
            1,
            "state 1: unknown command 'Jump' "
            "(expected one of Move, TurnLeft, TurnRight, Stop, Idle)",
        ),
        (_doc(_state(1, par=0)), 1, "state 1: par must be an int in 1..255, not 0"),
        (_doc(_state(1, par=256)), 1, "state 1: par must be an int in 1..255, not 256"),
        (_doc(_state(1, par="5")), 1, "state 1: par must be an int in 1..255, not '5'"),
        (
            _doc(_state(1, transitions=[{"to": 1, "cond": "h1 ? 5"}])),
            1,
            'state 1, transition 0: bad condition: expected a comparison operator at 3: "h1 ? 5"',
        ),
        (
            _doc(_state(1, transitions=[{"to": 1, "cond": "h9 < 5"}])),
            1,
            "state 1, transition 0: bad condition: expected a sensor h1..h7 (not h9) at 0",
        ),
        (_doc(_state(1), initial=2), None, "initial state 2 does not exist"),
        (_doc(_state(1), initial=None), None, "initial is null but there are 1 states"),
        (_doc(initial=1), None, "initial state 1 does not exist"),
        (_doc(_state(0)), None, "states[0]: id must be an int in 1..255, not 0"),
        (_doc(_state(True)), None, "states[0]: id must be an int in 1..255, not True"),
        ({"states": []}, None, '"initial" is missing'),
        ({"initial": None}, None, '"states" must be a list'),
        (
            {"initial": None, "states": [], "name": "x"},
            None,
            "the automaton: unknown key 'name'",
        ),
        (
            _doc({**_state(1), "colour": "red"}),
            1,
            "state 1: unknown key 'colour'",
        ),
        (
            _doc(_state(1, transitions=[{"to": 1}])),
            1,
            "state 1, transition 0: cond must be a condition text, not None",
        ),
    ],
)
def test_invalid_files_are_refused_naming_the_state_and_the_problem(
    doc: dict[str, Any], state: int | None, message: str
) -> None:
    for data in (doc, json.dumps(doc)):
        with pytest.raises(AutomatonError) as info:
            Automaton.from_json(data)
        assert str(info.value).startswith(message)
        assert info.value.state == state


def test_text_that_is_not_json_is_refused() -> None:
    with pytest.raises(AutomatonError, match="not valid JSON"):
        Automaton.from_json("{initial: 1")


def test_the_constructor_checks_the_automaton() -> None:
    s1 = State(1, Command.Move, 1, [Transition(parse_condition("true"), 2)])
    with pytest.raises(AutomatonError, match="goes to state 2"):
        Automaton([s1], 1)
    with pytest.raises(AutomatonError, match="duplicate"):
        Automaton([State(1, "Move", 1), State(1, "Stop", 1)], 1)
    with pytest.raises(AutomatonError, match="initial"):
        Automaton([State(1, "Move", 1)], None)
    with pytest.raises(ValueError, match="par"):
        State(1, "Move", 0)
    with pytest.raises(ValueError, match="unknown command"):
        State(1, "Fly", 1)
    with pytest.raises(ValueError, match="target"):
        Transition(parse_condition("true"), 256)


@few_examples
@given(automata(min_states=1))
def test_automata_are_immutable_values_with_a_private_cache(a: Automaton) -> None:
    b = Automaton.from_json(a.to_json())
    a.derived["compiled"] = "arrays"
    assert a == b and hash(a) == hash(b)
    assert "compiled" not in b.derived
    assert a.derived["compiled"] == "arrays"
    assert pickle.loads(pickle.dumps(a)) == a
    assert copy.deepcopy(a) == a
    with pytest.raises(AttributeError):
        a.initial = 3  # type: ignore[misc]
    with pytest.raises(AttributeError):
        a.states[0].par = 3  # type: ignore[misc]


def test_unknown_state_ids_raise_key_error() -> None:
    a = Automaton.from_json(FIG2)
    with pytest.raises(KeyError, match="no state with id 9"):
        a.state(9)
    with pytest.raises(KeyError):
        a.step(9, _v(0))


def test_the_checked_in_schema_is_up_to_date() -> None:
    assert SCHEMA_PATH.read_text(encoding="utf-8") == schema_text(), (
        "schemas/automaton.schema.json is stale: run python -m marbctl.model.schema"
    )


def test_the_schema_writer_writes_the_schema(tmp_path: Any, capsys: Any) -> None:
    path = tmp_path / "automaton.schema.json"
    main([str(path)])
    assert json.loads(path.read_text(encoding="utf-8")) == automaton_json_schema()
    assert str(path) in capsys.readouterr().out


def test_the_schema_describes_the_format() -> None:
    schema = automaton_json_schema()
    doc = json.loads(FIG2)
    assert set(schema["required"]) == set(doc)
    state_schema = schema["$defs"]["state"]
    assert set(state_schema["properties"]) == set(doc["states"][0])
    assert state_schema["properties"]["op"]["enum"] == [c.value for c in Command]
    assert set(schema["$defs"]["transition"]["properties"]) == set(
        doc["states"][0]["transitions"][0]
    )

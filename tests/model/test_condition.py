"""Conditions (docs/spec.md §1): text syntax, canonical form, evaluation, errors, value semantic."""

from __future__ import annotations

import copy
import pickle
import re

import pytest
from hypothesis import given
from hypothesis import strategies as st

import marbctl
from marbctl.model import (
    FALSE,
    SENSORS,
    TRUE,
    And,
    Compare,
    Condition,
    ConditionSyntaxError,
    Const,
    Or,
    Sensor,
    parse_condition,
)
from tests.model.strategies import conditions, sensor_values

UNICODE = {"~": "≈", "!~": "≉", "<=": "≤", ">=": "≥", "!=": "≠"}


def test_examples_from_the_model_parse_to_the_expected_trees() -> None:
    assert parse_condition("true") is TRUE
    assert parse_condition("false") is FALSE
    assert parse_condition("h1 < h2") == Compare("<", Sensor(1), Sensor(2))
    assert parse_condition("20 > h7") == Compare(">", 20, Sensor(7))
    assert parse_condition("(h1 ~ h2 OR h2 !~ 120)") == Or(
        Compare("~", Sensor(1), Sensor(2)), Compare("!~", Sensor(2), 120)
    )


def test_unicode_operators_whitespace_and_letter_case_are_accepted() -> None:
    c = parse_condition("(\th1≈h2\n or  h2 ≉ 120 )")
    assert str(c) == "(h1 ~ h2 OR h2 !~ 120)"
    assert str(parse_condition("(h1≤5 AND (h2 ≥ 6 and h3≠7))")) == (
        "(h1 <= 5 AND (h2 >= 6 AND h3 != 7))"
    )
    assert parse_condition("TRUE") is TRUE


def test_the_public_api_reexports_the_condition_names() -> None:
    assert marbctl.parse_condition is parse_condition
    assert marbctl.ConditionSyntaxError is ConditionSyntaxError
    assert issubclass(ConditionSyntaxError, ValueError)


@given(conditions)
def test_parsing_the_canonical_text_gives_the_same_tree(c: Condition) -> None:
    text = str(c)
    assert parse_condition(text) == c
    assert str(parse_condition(text)) == text
    assert text.isascii()


def _spell(c: Condition, data: st.DataObject) -> str:
    """Another spelling of c: Unicode operators, random whitespace, random keyword case."""

    def space() -> str:
        return data.draw(st.sampled_from(["", " ", "  ", "\t", "\n", " \u00a0"]))

    if isinstance(c, Const):
        word = str(c)
        return data.draw(st.sampled_from([word, word.upper(), word.capitalize()]))
    if isinstance(c, Compare):
        op = c.op
        if op in UNICODE and data.draw(st.booleans()):
            op = UNICODE[op]
        return f"{c.left}{space()}{op}{space()}{c.right}"
    assert isinstance(c, (And, Or))
    keyword = "AND" if isinstance(c, And) else "OR"
    keyword = data.draw(st.sampled_from([keyword, keyword.lower()]))
    left = _spell(c.left, data)
    right = _spell(c.right, data)
    return f"({space()}{left} {space()}{keyword} {space()}{right}{space()})"


@given(conditions, st.data())
def test_unicode_and_ascii_spellings_parse_to_the_same_tree(
    c: Condition, data: st.DataObject
) -> None:
    assert parse_condition(_spell(c, data)) == c


def _reference(c: Condition, v: list[int]) -> bool:
    """The grammar's meaning, read directly off the tree."""
    if isinstance(c, Const):
        return c.value
    if isinstance(c, And):
        return _reference(c.left, v) and _reference(c.right, v)
    if isinstance(c, Or):
        return _reference(c.left, v) or _reference(c.right, v)
    assert isinstance(c, Compare)
    a = v[c.left.index - 1] if isinstance(c.left, Sensor) else c.left
    b = v[c.right.index - 1] if isinstance(c.right, Sensor) else c.right
    return {
        "<": a < b,
        ">": a > b,
        "<=": a <= b,
        ">=": a >= b,
        "=": a == b,
        "!=": a != b,
        "~": abs(a - b) <= 5,
        "!~": abs(a - b) > 5,
    }[c.op]


_ATOM = re.compile(r"(h[1-7]|\d+) (<=|>=|!=|!~|<|>|=|~) (h[1-7]|\d+)")


def _python_expression(text: str) -> str:
    """The canonical text rewritten as a Python expression over v (sensor list)."""

    def operand(z: str) -> str:
        return f"v[{int(z[1:]) - 1}]" if z.startswith("h") else z

    def atom(m: re.Match[str]) -> str:
        a, op, b = operand(m[1]), m[2], operand(m[3])
        if op == "~":
            return f"(abs({a} - {b}) <= 5)"
        if op == "!~":
            return f"(abs({a} - {b}) > 5)"
        return f"({a} {'==' if op == '=' else op} {b})"

    expression = _ATOM.sub(atom, text)
    return (
        expression.replace(" AND ", " and ")
        .replace(" OR ", " or ")
        .replace("true", "True")
        .replace("false", "False")
    )


@given(conditions, sensor_values)
def test_evaluation_matches_a_direct_reading_of_the_grammar(c: Condition, v: list[int]) -> None:
    expected = _reference(c, v)
    assert c.evaluate(v) is expected
    assert eval(_python_expression(str(c)), {"v": v}) is expected


@pytest.mark.parametrize(
    ("text", "v", "expected"),
    [
        ("h1 ~ 10", [15, 0, 0, 0, 0, 0, 0], True),
        ("h1 ~ 10", [16, 0, 0, 0, 0, 0, 0], False),
        ("h1 !~ 10", [4, 0, 0, 0, 0, 0, 0], True),
        ("h1 !~ 10", [5, 0, 0, 0, 0, 0, 0], False),
        ("h2 >= 30", [0, 30, 0, 0, 0, 0, 0], True),
        ("h2 < 30", [0, 30, 0, 0, 0, 0, 0], False),
        ("h7 = h6", [0, 0, 0, 0, 0, 9, 9], True),
        ("(h1 < 5 AND h2 > 5)", [1, 9, 0, 0, 0, 0, 0], True),
        ("(h1 > 5 OR h2 < 5)", [1, 9, 0, 0, 0, 0, 0], False),
    ],
)
def test_evaluation_of_examples(text: str, v: list[int], expected: bool) -> None:
    assert parse_condition(text).evaluate(v) is expected


@pytest.mark.parametrize(
    ("text", "position", "expected"),
    [
        ("(h1 ? 5 OR true)", 4, "a comparison operator"),
        ("", 0, "a condition"),
        ("   ", 3, "a condition"),
        ("maybe", 0, "a condition"),
        ("h0 < 3", 0, "a sensor h1..h7 (not h0)"),
        ("h8 < 3", 0, "a sensor h1..h7 (not h8)"),
        ("h1 < h12", 5, "a sensor h1..h7 (not h12)"),
        ("0 < h1", 0, "a number 1..255 (not 0)"),
        ("h1 < 256", 5, "a number 1..255 (not 256)"),
        ("h1 <", 4, "a number 1..255 or a sensor h1..h7"),
        ("h1 < h", 5, "a number 1..255 or a sensor h1..h7"),
        ("h1 < 5x", 5, "a number 1..255 or a sensor h1..h7"),
        ("(true XOR false)", 6, "AND or OR"),
        ("(h1 < 2)", 7, "AND or OR"),
        ("(true AND false", 15, '")"'),
        ("true false", 5, "the end of the condition"),
        ("h1 < h2)", 7, "the end of the condition"),
        ("true AND false", 5, "the end of the condition"),
    ],
)
def test_bad_text_names_the_position_and_what_was_expected(
    text: str, position: int, expected: str
) -> None:
    with pytest.raises(ConditionSyntaxError) as info:
        parse_condition(text)
    error = info.value
    assert error.position == position
    assert error.expected.startswith(expected)
    assert str(error).startswith(f"expected {error.expected} at {position}: ")


def test_error_message_quotes_the_text_around_the_position() -> None:
    with pytest.raises(ValueError, match=r'^expected a comparison operator at 4: "\(h1 \? 5 OR'):
        parse_condition("(h1 ? 5 OR true)")
    long = "(h1 < 5 AND (h2 < 6 AND (h3 < 7 AND (h4 ? 8 OR true))))"
    with pytest.raises(ConditionSyntaxError) as info:
        parse_condition(long)
    assert info.value.position == 40
    assert str(info.value) == 'expected a comparison operator at 40: "...7 AND (h4 ? 8 OR tru ..."'


def test_deep_nesting_is_an_error_not_a_crash() -> None:
    text = "(" * 5000 + "true"
    with pytest.raises(ConditionSyntaxError):
        parse_condition(text)


def test_constructors_check_their_arguments() -> None:
    with pytest.raises(ValueError, match="operator"):
        Compare("==", Sensor(1), 2)
    with pytest.raises(ValueError, match="1..255"):
        Compare("<", 0, Sensor(1))
    with pytest.raises(ValueError, match="1..255"):
        Compare("<", Sensor(1), 256)
    with pytest.raises(ValueError, match="1..255"):
        Compare("<", Sensor(1), True)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="1..7"):
        Sensor(8)
    with pytest.raises(TypeError):
        And(TRUE, "false")  # type: ignore[arg-type]
    with pytest.raises(TypeError):
        Const(1)  # type: ignore[arg-type]


def test_constants_and_sensors_are_singletons() -> None:
    assert Const(True) is TRUE and Const(False) is FALSE
    assert Sensor(3) is SENSORS[2]
    assert pickle.loads(pickle.dumps(TRUE)) is TRUE
    assert copy.deepcopy(Sensor(5)) is Sensor(5)


@given(conditions)
def test_conditions_are_immutable_hashable_values(c: Condition) -> None:
    other = parse_condition(str(c))
    assert other == c and hash(other) == hash(c)
    assert pickle.loads(pickle.dumps(c)) == c
    assert copy.deepcopy(c) == c
    with pytest.raises(AttributeError):
        c.left = TRUE  # type: ignore[attr-defined]


def test_and_and_or_with_the_same_operands_differ() -> None:
    assert And(TRUE, FALSE) != Or(TRUE, FALSE)
    assert Compare("<", Sensor(1), 5) != Compare("<", 5, Sensor(1))
    assert Compare("<", Sensor(1), 5) != Compare("<=", Sensor(1), 5)


def _parts(c: Condition) -> list[Condition]:
    if isinstance(c, (And, Or)):
        return [c, *_parts(c.left), *_parts(c.right)]
    return [c]


@given(conditions)
def test_subtree_counts_match_a_traversal(c: Condition) -> None:
    parts = _parts(c)
    compares = [p for p in parts if isinstance(p, Compare)]
    operands = [z for p in compares for z in (p.left, p.right)]
    assert c.size == len(parts)
    assert c.n_numbers == sum(isinstance(z, int) for z in operands)
    assert c.n_sensors == sum(isinstance(z, Sensor) for z in operands)
    assert c.n_simplifiable == sum(
        isinstance(p, (And, Or)) and (isinstance(p.left, Const) or isinstance(p.right, Const))
        for p in parts
    )

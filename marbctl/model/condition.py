"""Transition conditions (docs/spec.md §1): an immutable tree, its text syntax and its evaluation.

A condition is ``true``, ``false``, a comparison ``z1 op z2`` of two operands (a number in 1..255
or a sensor variable h1..h7), or a parenthesised ``(c1 AND c2)`` / ``(c1 OR c2)``. Trees are
values: frozen, hashable and compared by structure, so a mutation can share every subtree it does
not change. ``TRUE``, ``FALSE`` and the seven sensors are singletons.

Every node also carries four counts of its subtree, computed once at construction (nodes,
numbers, sensor variables, AND/OR nodes with a constant operand). The mutation operator uses them
to pick a uniformly random part of a condition and walk straight to it, rebuilding only the path
from the root, instead of listing all parts on every call.
"""

from __future__ import annotations

import operator
from collections.abc import Callable, Sequence
from typing import Any, Final, NoReturn

from marbctl.errors import MarbctlError

__all__ = [
    "FALSE",
    "MAX_NUMBER",
    "MIN_NUMBER",
    "N_SENSORS",
    "OPERATORS",
    "SENSORS",
    "SIMILARITY",
    "TRUE",
    "And",
    "Binary",
    "Compare",
    "Condition",
    "ConditionSyntaxError",
    "Const",
    "Operand",
    "Or",
    "Sensor",
    "parse_condition",
]

MIN_NUMBER: Final = 1
MAX_NUMBER: Final = 255
N_SENSORS: Final = 7
SIMILARITY: Final = 5
"""``a ~ b`` holds iff ``|a - b| <= SIMILARITY``."""

OPERATORS: Final = ("<", ">", "<=", ">=", "=", "!=", "~", "!~")
"""The comparison operators in their canonical ASCII spelling."""

_UNICODE_OPERATORS: Final = {"≈": "~", "≉": "!~", "≤": "<=", "≥": ">=", "≠": "!="}

_new = object.__new__


def slot_setter(cls: type, name: str) -> Callable[[Any, Any], None]:
    """The raw setter of a slot: how the frozen classes' factories fill a fresh instance."""
    setter: Callable[[Any, Any], None] = vars(cls)[name].__set__
    return setter


_setter = slot_setter


class Condition:
    """Base class of the condition tree; instances are immutable and compared by structure."""

    __slots__ = ("_counts",)
    _counts: tuple[int, int, int, int]

    def __setattr__(self, name: str, value: object) -> NoReturn:
        raise AttributeError(f"{type(self).__name__} is immutable")

    def __delattr__(self, name: str) -> NoReturn:
        raise AttributeError(f"{type(self).__name__} is immutable")

    def evaluate(self, sensors: Sequence[int]) -> bool:
        """Evaluate the condition.

        Args:
            sensors: the seven sensor values h1..h7, each in 0..255 (index 0 holds h1).

        Returns:
            Whether the condition holds for these sensor values.
        """
        raise NotImplementedError

    @property
    def size(self) -> int:
        """Number of nodes of the tree (constants, comparisons, AND/OR nodes)."""
        return self._counts[0]

    @property
    def n_numbers(self) -> int:
        """Number of number operands in the tree."""
        return self._counts[1]

    @property
    def n_sensors(self) -> int:
        """Number of sensor-variable operands in the tree."""
        return self._counts[2]

    @property
    def n_simplifiable(self) -> int:
        """Number of AND/OR nodes with a ``true`` or ``false`` operand (what M7 can simplify)."""
        return self._counts[3]


_set_counts = _setter(Condition, "_counts")
_LEAF_COUNTS: Final = (1, 0, 0, 0)


class Const(Condition):
    """The constant condition ``true`` or ``false``; ``Const(b)`` returns ``TRUE`` or ``FALSE``."""

    __slots__ = ("value",)
    value: bool

    def __new__(cls, value: bool) -> Const:
        if value is True:
            return TRUE
        if value is False:
            return FALSE
        raise TypeError(f"Const expects a bool, not {value!r}")

    def evaluate(self, sensors: Sequence[int]) -> bool:
        return self.value

    def __reduce__(self) -> tuple[type[Const], tuple[bool]]:
        return (Const, (self.value,))

    def __str__(self) -> str:
        return "true" if self.value else "false"

    def __repr__(self) -> str:
        return "TRUE" if self.value else "FALSE"


def _make_const(value: bool) -> Const:
    c = _new(Const)
    _setter(Const, "value")(c, value)
    _set_counts(c, _LEAF_COUNTS)
    return c


TRUE: Final = _make_const(True)
FALSE: Final = _make_const(False)


class Sensor:
    """The sensor variable h<index>, index in 1..7; an operand of a comparison, not a condition.

    ``Sensor(i)`` returns one of the seven singletons in ``SENSORS``.
    """

    __slots__ = ("index",)
    index: int

    def __new__(cls, index: int) -> Sensor:
        if type(index) is not int or not 1 <= index <= N_SENSORS:
            raise ValueError(f"a sensor index must be an int in 1..{N_SENSORS}, not {index!r}")
        return SENSORS[index - 1]

    def __setattr__(self, name: str, value: object) -> NoReturn:
        raise AttributeError("Sensor is immutable")

    def __reduce__(self) -> tuple[type[Sensor], tuple[int]]:
        return (Sensor, (self.index,))

    def __str__(self) -> str:
        return f"h{self.index}"

    def __repr__(self) -> str:
        return f"Sensor({self.index})"


def _make_sensor(index: int) -> Sensor:
    s = _new(Sensor)
    _setter(Sensor, "index")(s, index)
    return s


SENSORS: Final = tuple(_make_sensor(i) for i in range(1, N_SENSORS + 1))
"""The sensor variables h1..h7; ``SENSORS[i - 1]`` is h<i>."""

Operand = int | Sensor
"""A comparison operand: a number in 1..255 or a sensor variable."""


def _similar(a: int, b: int) -> bool:
    return abs(a - b) <= SIMILARITY


def _dissimilar(a: int, b: int) -> bool:
    return abs(a - b) > SIMILARITY


_EVALUATORS: Final[dict[str, Callable[[int, int], bool]]] = {
    "<": operator.lt,
    ">": operator.gt,
    "<=": operator.le,
    ">=": operator.ge,
    "=": operator.eq,
    "!=": operator.ne,
    "~": _similar,
    "!~": _dissimilar,
}

# Counts of a comparison by its number of number operands (0, 1 or 2).
_COMPARE_COUNTS: Final = ((1, 0, 2, 0), (1, 1, 1, 0), (1, 2, 0, 0))


def _check_operand(z: object, side: str) -> None:
    if type(z) is Sensor:
        return
    if type(z) is not int or not MIN_NUMBER <= z <= MAX_NUMBER:
        raise ValueError(
            f"the {side} operand must be a number in {MIN_NUMBER}..{MAX_NUMBER} "
            f"or a Sensor, not {z!r}"
        )


class Compare(Condition):
    """The comparison ``left op right``; ``~`` means "differ by at most 5", ``!~`` its negation."""

    __slots__ = ("op", "left", "right")
    op: str
    left: Operand
    right: Operand

    def __init__(self, op: str, left: Operand, right: Operand) -> None:
        if op not in _EVALUATORS:
            raise ValueError(f"a comparison operator must be one of {OPERATORS}, not {op!r}")
        _check_operand(left, "left")
        _check_operand(right, "right")
        _init_compare(self, op, left, right)

    def evaluate(self, sensors: Sequence[int]) -> bool:
        a = self.left
        b = self.right
        va = sensors[a.index - 1] if type(a) is Sensor else a
        vb = sensors[b.index - 1] if type(b) is Sensor else b
        return _EVALUATORS[self.op](va, vb)  # type: ignore[arg-type]

    def __eq__(self, other: object) -> bool:
        return self is other or (
            type(other) is Compare
            and self.op == other.op
            and self.left == other.left
            and self.right == other.right
        )

    def __hash__(self) -> int:
        return hash((self.op, self.left, self.right))

    def __reduce__(self) -> tuple[type[Compare], tuple[str, Operand, Operand]]:
        return (Compare, (self.op, self.left, self.right))

    def __str__(self) -> str:
        return f"{self.left} {self.op} {self.right}"

    def __repr__(self) -> str:
        return f"Compare({self.op!r}, {self.left!r}, {self.right!r})"


_set_op = _setter(Compare, "op")
_set_cleft = _setter(Compare, "left")
_set_cright = _setter(Compare, "right")


def _init_compare(c: Compare, op: str, left: Operand, right: Operand) -> None:
    _set_op(c, op)
    _set_cleft(c, left)
    _set_cright(c, right)
    _set_counts(c, _COMPARE_COUNTS[(type(left) is int) + (type(right) is int)])


def new_compare(op: str, left: Operand, right: Operand) -> Compare:
    """Build a comparison without checking its arguments (for operators that keep them valid)."""
    c = _new(Compare)
    _init_compare(c, op, left, right)
    return c


class Binary(Condition):
    """An AND or OR node (the base class of :class:`And` and :class:`Or`)."""

    __slots__ = ("left", "right")
    left: Condition
    right: Condition
    _keyword: str = ""

    def __init__(self, left: Condition, right: Condition) -> None:
        for side, c in (("left", left), ("right", right)):
            if not isinstance(c, Condition):
                raise TypeError(f"the {side} operand must be a Condition, not {c!r}")
        _init_binary(self, left, right)

    def __eq__(self, other: object) -> bool:
        return self is other or (
            type(other) is type(self) and self.left == other.left and self.right == other.right
        )

    def __hash__(self) -> int:
        return hash((self._keyword, self.left, self.right))

    def __reduce__(self) -> tuple[type[Binary], tuple[Condition, Condition]]:
        return (type(self), (self.left, self.right))

    def __str__(self) -> str:
        return f"({self.left} {self._keyword} {self.right})"

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.left!r}, {self.right!r})"


_set_left = _setter(Binary, "left")
_set_right = _setter(Binary, "right")


def _init_binary(c: Binary, left: Condition, right: Condition) -> None:
    _set_left(c, left)
    _set_right(c, right)
    a = left._counts
    b = right._counts
    _set_counts(
        c,
        (
            a[0] + b[0] + 1,
            a[1] + b[1],
            a[2] + b[2],
            a[3] + b[3] + (type(left) is Const or type(right) is Const),
        ),
    )


class And(Binary):
    """The conjunction ``(left AND right)``."""

    __slots__ = ()
    _keyword = "AND"

    def evaluate(self, sensors: Sequence[int]) -> bool:
        return self.left.evaluate(sensors) and self.right.evaluate(sensors)


class Or(Binary):
    """The disjunction ``(left OR right)``."""

    __slots__ = ()
    _keyword = "OR"

    def evaluate(self, sensors: Sequence[int]) -> bool:
        return self.left.evaluate(sensors) or self.right.evaluate(sensors)


def new_and(left: Condition, right: Condition) -> And:
    """Build ``(left AND right)`` without checking the operands' types."""
    c = _new(And)
    _init_binary(c, left, right)
    return c


def new_or(left: Condition, right: Condition) -> Or:
    """Build ``(left OR right)`` without checking the operands' types."""
    c = _new(Or)
    _init_binary(c, left, right)
    return c


# Parsing ---------------------------------------------------------------------------------------


class ConditionSyntaxError(MarbctlError, ValueError):
    """A condition text that does not follow the grammar of docs/spec.md §1."""

    def __init__(self, text: str, position: int, expected: str) -> None:
        self.text = text
        self.position = position
        self.expected = expected
        super().__init__(f'expected {expected} at {position}: "{_excerpt(text, position)}"')


def _excerpt(text: str, position: int) -> str:
    start = max(0, position - 10)
    end = position + 10
    head = "..." if start > 0 else ""
    tail = " ..." if end < len(text) else ""
    return head + text[start:end] + tail


_DIGITS: Final = frozenset("0123456789")
_WORD: Final = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_")
_ASCII_OPERATORS_LONGEST_FIRST: Final = ("<=", ">=", "!=", "!~", "<", ">", "=", "~")
_OPERAND: Final = f"a number {MIN_NUMBER}..{MAX_NUMBER} or a sensor h1..h{N_SENSORS}"
_CONDITION: Final = "a condition (true, false, a comparison or a parenthesised AND/OR)"


class _Parser:
    """Recursive descent over the text; ``pos`` is the 0-based offset of the next character."""

    def __init__(self, text: str) -> None:
        self.text = text
        self.pos = 0

    def fail(self, expected: str, position: int | None = None) -> NoReturn:
        raise ConditionSyntaxError(self.text, self.pos if position is None else position, expected)

    def skip_space(self) -> None:
        text = self.text
        pos = self.pos
        while pos < len(text) and text[pos].isspace():
            pos += 1
        self.pos = pos

    def word(self, chars: frozenset[str]) -> str:
        start = self.pos
        text = self.text
        pos = start
        while pos < len(text) and text[pos] in chars:
            pos += 1
        self.pos = pos
        return text[start:pos]

    def condition(self) -> Condition:
        self.skip_space()
        text = self.text
        if self.pos >= len(text):
            self.fail(_CONDITION)
        if text[self.pos] == "(":
            self.pos += 1
            left = self.condition()
            self.skip_space()
            start = self.pos
            keyword = self.word(_WORD).upper()
            if keyword not in ("AND", "OR"):
                self.fail("AND or OR", start)
            right = self.condition()
            self.skip_space()
            if self.pos >= len(text) or text[self.pos] != ")":
                self.fail('")"')
            self.pos += 1
            return new_and(left, right) if keyword == "AND" else new_or(left, right)
        start = self.pos
        if text[start] in _WORD:
            word = self.word(_WORD).lower()
            if word == "true":
                return TRUE
            if word == "false":
                return FALSE
            self.pos = start
        a = self.operand(_CONDITION)
        self.skip_space()
        op = self.comparison_operator()
        b = self.operand(_OPERAND)
        return new_compare(op, a, b)

    def comparison_operator(self) -> str:
        text = self.text
        pos = self.pos
        if pos < len(text) and text[pos] in _UNICODE_OPERATORS:
            self.pos += 1
            return _UNICODE_OPERATORS[text[pos]]
        for op in _ASCII_OPERATORS_LONGEST_FIRST:
            if text.startswith(op, pos):
                self.pos += len(op)
                return op
        self.fail("a comparison operator")

    def operand(self, expected: str) -> Operand:
        self.skip_space()
        text = self.text
        start = self.pos
        if start < len(text) and text[start] in "hH":
            self.pos += 1
            digits = self.word(_DIGITS)
            if digits and self.pos < len(text) and text[self.pos] in _WORD:
                self.fail(expected, start)
            if not digits:
                self.fail(expected, start)
            index = int(digits)
            if not 1 <= index <= N_SENSORS:
                self.fail(f"a sensor h1..h{N_SENSORS} (not h{digits})", start)
            return SENSORS[index - 1]
        digits = self.word(_DIGITS)
        if not digits or (self.pos < len(text) and text[self.pos] in _WORD):
            self.fail(expected, start)
        number = int(digits)
        if not MIN_NUMBER <= number <= MAX_NUMBER:
            self.fail(f"a number {MIN_NUMBER}..{MAX_NUMBER} (not {digits})", start)
        return number


def parse_condition(text: str) -> Condition:
    """Parse a condition from its text syntax (docs/spec.md §1).

    Accepts any whitespace, the Unicode operators ≈ ≉ ≤ ≥ ≠ and keywords in any letter case;
    ``str()`` of the result is the canonical ASCII text, so ``str(parse_condition(s))`` is a fixed
    point of parsing.

    Args:
        text: for example ``"(h1 ~ h2 OR h2 !~ 120)"``.

    Returns:
        The condition tree.

    Raises:
        ConditionSyntaxError: the text does not follow the grammar, or a number lies outside
            1..255 or a sensor outside h1..h7; the message gives the 0-based position.
    """
    if not isinstance(text, str):
        raise TypeError(f"a condition text must be a str, not {type(text).__name__}")
    parser = _Parser(text)
    try:
        condition = parser.condition()
    except RecursionError:
        raise ConditionSyntaxError(text, parser.pos, "less deeply nested parentheses") from None
    parser.skip_space()
    if parser.pos != len(text):
        parser.fail("the end of the condition")
    return condition

"""The mutation operator (docs/spec.md §5, Table 1): eleven atomic mutations M1..M11.

``mutate(automaton, rng)`` draws one atomic mutation with Table 1's probabilities and applies it;
an atomic mutation that cannot be applied, or whose random choices leave everything as it was,
returns the input object itself with ``applied = False``.

Speed: this runs tens of millions of times in a study. Each call takes one 64-bit draw from the
generator's bit stream and reads every random choice off it as digits of a mixed-radix number
(``x, i = divmod(x, n)`` gives i uniform in ``range(n)``; the bias is below n / 2**64 per digit,
and no mutation consumes more than about 40 of the 64 bits). A change rebuilds only the path from
the automaton down to the changed node; every other state, transition and subtree is shared.

``mutate(..., fresh_operands=...)`` chooses how M9 draws the operands of a fresh comparison (a
``true``/``false`` that becomes one): ``"balanced"`` (the default, chosen by the reproduction
study, docs/model.md) or ``"uniform"`` (docs/spec.md §5's uniform pair). The choice selects a
table of operators once per call.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Final, Literal

import numpy as np

from marbctl.model.automaton import (
    COMMANDS,
    MAX_STATES,
    Automaton,
    Command,
    Shape,
    State,
    index,
    locate_transition,
    new_automaton,
    new_state,
    new_transition,
    shape,
)
from marbctl.model.condition import (
    FALSE,
    MAX_NUMBER,
    MIN_NUMBER,
    N_SENSORS,
    SENSORS,
    TRUE,
    And,
    Binary,
    Compare,
    Condition,
    Const,
    Operand,
    Sensor,
    new_and,
    new_compare,
    new_or,
)

__all__ = [
    "FRESH_OPERANDS",
    "MUTATIONS",
    "MUTATION_WEIGHTS",
    "FreshOperands",
    "MutationKind",
    "mutate",
    "mutated",
]

MutationKind = str
"""The name of an atomic mutation, "M1".."M11"."""

FreshOperands = Literal["uniform", "balanced"]
"""How M9 draws a fresh comparison's operands: a uniform pair of B+ ∪ H with at least one sensor,
or sensor–sensor, sensor–number and number–sensor with probability 1/3 each."""

FRESH_OPERANDS: Final[tuple[FreshOperands, ...]] = ("uniform", "balanced")
"""The values of ``FreshOperands`` in order, the default first."""

MUTATION_WEIGHTS: Final = {
    "M1": 4,
    "M2": 3,
    "M3": 3,
    "M4": 7,
    "M5": 7,
    "M6": 1,
    "M7": 4,
    "M8": 6,
    "M9": 10,
    "M10": 3,
    "M11": 1,
}
"""Table 1: the probability of each atomic mutation, in 49ths."""

MUTATIONS: Final = tuple(MUTATION_WEIGHTS)
"""The atomic mutations' names in order."""

_TOTAL_WEIGHT: Final = sum(MUTATION_WEIGHTS.values())
_KIND_OF_DIGIT: Final = tuple(k for k, w in MUTATION_WEIGHTS.items() for _ in range(w))

_N_VALUES: Final = MAX_NUMBER - MIN_NUMBER + 1
_N_OPERANDS: Final = _N_VALUES + N_SENSORS
# Operand pairs with at least one sensor (M9's fresh comparisons): all pairs whose left operand is
# a sensor, then a number on the left with a sensor on the right.
_N_SENSOR_LEFT: Final = N_SENSORS * _N_OPERANDS
_N_FRESH_PAIRS: Final = _N_SENSOR_LEFT + _N_VALUES * N_SENSORS
_DELTAS: Final = 11  # rand({-5..5})


def _operand(i: int) -> Operand:
    """Operand number i of B+ ∪ H: the sensors h1..h7 first, then the numbers 1..255."""
    return SENSORS[i] if i < N_SENSORS else i - N_SENSORS + MIN_NUMBER


def _fresh_operands(x: int) -> tuple[int, Operand, Operand]:
    """A uniformly random pair from B+ ∪ H with at least one sensor, and the rest of x."""
    x, r = divmod(x, _N_FRESH_PAIRS)
    if r < _N_SENSOR_LEFT:
        i, j = divmod(r, _N_OPERANDS)
        return x, SENSORS[i], _operand(j)
    i, j = divmod(r - _N_SENSOR_LEFT, N_SENSORS)
    return x, i + MIN_NUMBER, SENSORS[j]


def _fresh_operands_balanced(x: int) -> tuple[int, Operand, Operand]:
    """A pair of kind sensor–sensor, sensor–number or number–sensor (1/3 each), and the rest of x.

    Digits in order: the kind (x mod 3), then the left operand, then the right one; a sensor is
    uniform in h1..h7 (x mod 7), a number uniform in 1..255 (x mod 255). Under ``uniform`` only
    49 of the 3619 pairs compare two sensors (1.35 %), so conditions relating two directions
    hardly ever arise; this reading gives them a third.
    """
    x, kind = divmod(x, 3)
    if kind == 0:
        x, i = divmod(x, N_SENSORS)
        x, j = divmod(x, N_SENSORS)
        return x, SENSORS[i], SENSORS[j]
    if kind == 1:
        x, i = divmod(x, N_SENSORS)
        x, n = divmod(x, _N_VALUES)
        return x, SENSORS[i], n + MIN_NUMBER
    x, n = divmod(x, _N_VALUES)
    x, j = divmod(x, N_SENSORS)
    return x, n + MIN_NUMBER, SENSORS[j]


_FreshDraw = Callable[[int], tuple[int, Operand, Operand]]


# Automaton surgery -------------------------------------------------------------------------------


def _with_state(a: Automaton, i: int, s: State, new_shape: Shape | None) -> Automaton:
    """Replace the state at position i; ``new_shape`` is the result's shape index if known."""
    states = a.states
    return new_automaton(states[:i] + (s,) + states[i + 1 :], a.initial, new_shape, (a, i))


def _with_condition(a: Automaton, i: int, j: int, cond: Condition) -> Automaton:
    s = a.states[i]
    ts = s.transitions
    t = new_transition(cond, ts[j].to)
    return _with_state(a, i, new_state(s.id, s.op, s.par, ts[:j] + (t,) + ts[j + 1 :]), shape(a))


def _shape_with_transition(a: Automaton, i: int, to: int, change: int) -> Shape:
    """The Shape after adding (change = 1) or removing (-1) a transition of state i to ``to``.

    Derived from ``a``'s Shape rather than recomputed; the ids dict is shared (it never changes).
    """
    old = a._shape or shape(a)
    starts = old.starts
    new = Shape(old.ids, starts[: i + 1] + [n + change for n in starts[i + 1 :]])
    if old.incoming is not None:
        incoming = dict(old.incoming)
        incoming[to] += change
        new.incoming = incoming
    return new


def _without_state(a: Automaton, i: int, drop_incoming: bool) -> Automaton:
    """Remove the state at position i with its transitions (and, if asked, those into it)."""
    states = a.states
    if len(states) == 1:
        return new_automaton((), None)
    rest = states[:i] + states[i + 1 :]
    if drop_incoming:
        gone = states[i].id
        rest = tuple(
            new_state(s.id, s.op, s.par, tuple(t for t in s.transitions if t.to != gone))
            if any(t.to == gone for t in s.transitions)
            else s
            for s in rest
        )
    return new_automaton(rest, a.initial)


def _incoming(a: Automaton) -> dict[int, int]:
    """Number of transitions into each state id (self-loops included); cached in the index."""
    sh = a._shape or shape(a)
    counts = sh.incoming
    if counts is None:
        counts = dict.fromkeys(sh.ids, 0)
        for s in a.states:
            for t in s.transitions:
                counts[t.to] += 1
        sh.incoming = counts
    return counts


def _removable(a: Automaton, candidates: list[int]) -> list[int]:
    """Drop q0 from state positions unless it is the only state (M2, M3)."""
    if len(a.states) > 1:
        q0 = a.initial
        return [i for i in candidates if a.states[i].id != q0]
    return candidates


# Condition surgery: walk to the k-th part of a kind using the subtree counts -----------------


def _rebuild(c: Binary, left: Condition, right: Condition) -> Condition:
    if left is c.left and right is c.right:
        return c
    return new_and(left, right) if type(c) is And else new_or(left, right)


def _complexify(c: Condition, k: int, with_and: bool) -> Condition:
    """Replace the k-th node in preorder by (node AND true) or (node OR false)."""
    if k == 0:
        return new_and(c, TRUE) if with_and else new_or(c, FALSE)
    assert isinstance(c, Binary)
    left = c.left
    n = left._counts[0]
    if k <= n:
        return _rebuild(c, _complexify(left, k - 1, with_and), c.right)
    return _rebuild(c, left, _complexify(c.right, k - 1 - n, with_and))


def _simplified(c: Binary) -> Condition:
    """Apply M7's rule to an AND/OR node with a constant operand (right operand checked first)."""
    left = c.left
    right = c.right
    other: Condition
    const: Condition
    if type(right) is Const:
        other, const = left, right
    else:
        other, const = right, left
    if type(c) is And:
        return other if const is TRUE else FALSE
    return TRUE if const is TRUE else other


def _simplify(c: Condition, k: int) -> Condition:
    """Simplify the k-th simplifiable node in preorder."""
    assert isinstance(c, Binary)
    left = c.left
    right = c.right
    if type(left) is Const or type(right) is Const:
        if k == 0:
            return _simplified(c)
        k -= 1
    n = left._counts[3]
    if k < n:
        return _rebuild(c, _simplify(left, k), right)
    return _rebuild(c, left, _simplify(right, k - n))


# M9's ladder: false — = — ~ — {<= — < | >= — >} — !~ — != — true.
_TOWARDS_TRUE: Final[dict[str, tuple[str, ...]]] = {
    "=": ("~",),
    "~": ("<=", ">="),
    "<=": ("<",),
    "<": ("!~",),
    ">=": (">",),
    ">": ("!~",),
    "!~": ("!=",),
    "!=": (),
}
_TOWARDS_FALSE: Final[dict[str, tuple[str, ...]]] = {
    "!=": ("!~",),
    "!~": ("<", ">"),
    "<": ("<=",),
    "<=": ("~",),
    ">": (">=",),
    ">=": ("~",),
    "~": ("=",),
    "=": (),
}


def _ladder_step(leaf: Condition, x: int, fresh: _FreshDraw) -> Condition:
    """Move a constant or comparison one step along M9's ladder, direction and fork from x.

    ``fresh`` draws the operands when a constant becomes a comparison.
    """
    x, up = divmod(x, 2)
    if type(leaf) is Const:
        if (leaf is TRUE) == bool(up):
            return leaf
        x, a, b = fresh(x)
        return new_compare("=" if up else "!=", a, b)
    c: Compare = leaf  # type: ignore[assignment]
    nxt = (_TOWARDS_TRUE if up else _TOWARDS_FALSE)[c.op]
    if not nxt:
        return TRUE if up else FALSE
    op = nxt[x % 2] if len(nxt) == 2 else nxt[0]
    return new_compare(op, c.left, c.right)


def _step_leaf(c: Condition, k: int, x: int, fresh: _FreshDraw) -> Condition:
    """Apply M9 to the k-th leaf (constant or comparison) in preorder."""
    if not isinstance(c, Binary):
        return _ladder_step(c, x, fresh)
    left = c.left
    n = (left._counts[0] + 1) // 2  # a binary tree with s nodes has (s + 1) / 2 leaves
    if k < n:
        return _rebuild(c, _step_leaf(left, k, x, fresh), c.right)
    return _rebuild(c, left, _step_leaf(c.right, k - n, x, fresh))


def _change_number(c: Condition, k: int, delta: int) -> Condition:
    """Add delta to the k-th number in preorder, kept in 1..255 (M10)."""
    if type(c) is Compare:
        a, b = c.left, c.right
        if type(a) is int:
            if k == 0:
                return _with_operand(c, min(max(a + delta, MIN_NUMBER), MAX_NUMBER), b)
            k -= 1
        assert type(b) is int
        return _with_operand(c, a, min(max(b + delta, MIN_NUMBER), MAX_NUMBER))
    assert isinstance(c, Binary)
    left = c.left
    n = left._counts[1]
    if k < n:
        return _rebuild(c, _change_number(left, k, delta), c.right)
    return _rebuild(c, left, _change_number(c.right, k - n, delta))


def _change_sensor(c: Condition, k: int, sensor: Sensor) -> Condition:
    """Replace the k-th sensor variable in preorder (M11)."""
    if type(c) is Compare:
        a, b = c.left, c.right
        if type(a) is Sensor:
            if k == 0:
                return _with_operand(c, sensor, b)
            k -= 1
        return _with_operand(c, a, sensor)
    assert isinstance(c, Binary)
    left = c.left
    n = left._counts[2]
    if k < n:
        return _rebuild(c, _change_sensor(left, k, sensor), c.right)
    return _rebuild(c, left, _change_sensor(c.right, k - n, sensor))


def _with_operand(c: Compare, a: Operand, b: Operand) -> Compare:
    if a == c.left and b == c.right:
        return c
    return new_compare(c.op, a, b)


# The atomic mutations: each takes the automaton and the random digits, returns the result --------


def _m1_insert_state(a: Automaton, x: int) -> Automaton:
    """M1: a new state without transitions, random (cmd, par), the smallest unused id."""
    states = a.states
    if len(states) >= MAX_STATES:
        return a
    old = a._shape or shape(a)
    ids = old.ids
    new_id = 1
    while new_id in ids:
        new_id += 1
    x, c = divmod(x, len(COMMANDS))
    par = x % _N_VALUES + MIN_NUMBER
    s = new_state(new_id, COMMANDS[c], par, ())
    starts = old.starts
    new_shape = Shape({**ids, new_id: len(states)}, [*starts, starts[-1]])
    if old.incoming is not None:
        new_shape.incoming = {**old.incoming, new_id: 0}
    initial = new_id if a.initial is None else a.initial
    return new_automaton(states + (s,), initial, new_shape, (a, len(states)))


def _m2_remove_unreferenced_state(a: Automaton, x: int) -> Automaton:
    """M2: remove a state without incoming transitions (q0 only if it is the only state)."""
    incoming = _incoming(a)
    candidates = _removable(a, [i for i, s in enumerate(a.states) if not incoming[s.id]])
    if not candidates:
        return a
    return _without_state(a, candidates[x % len(candidates)], drop_incoming=False)


def _m3_remove_idle_state(a: Automaton, x: int) -> Automaton:
    """M3: remove an Idle state whose transitions are all false, and the transitions into it."""
    idle = Command.Idle
    candidates = _removable(
        a,
        [
            i
            for i, s in enumerate(a.states)
            if s.op is idle and all(t.cond is FALSE for t in s.transitions)
        ],
    )
    if not candidates:
        return a
    return _without_state(a, candidates[x % len(candidates)], drop_incoming=True)


def _m4_insert_false_transition(a: Automaton, x: int) -> Automaton:
    """M4: append a ``false`` transition from a random state to a random state."""
    states = a.states
    n = len(states)
    if not n:
        return a
    x, i = divmod(x, n)
    s = states[i]
    to = states[x % n].id
    t = new_transition(FALSE, to)
    new_shape = _shape_with_transition(a, i, to, 1)
    return _with_state(a, i, new_state(s.id, s.op, s.par, s.transitions + (t,)), new_shape)


def _m5_remove_false_transition(a: Automaton, x: int) -> Automaton:
    """M5: remove a random transition whose condition is exactly ``false``."""
    ix = index(a)
    found: list[tuple[int, int]] | None = ix.get("false")
    if found is None:
        found = [
            (i, j)
            for i, s in enumerate(a.states)
            for j, t in enumerate(s.transitions)
            if t.cond is FALSE
        ]
        ix["false"] = found
    if not found:
        return a
    i, j = found[x % len(found)]
    s = a.states[i]
    ts = s.transitions
    new_shape = _shape_with_transition(a, i, ts[j].to, -1)
    return _with_state(a, i, new_state(s.id, s.op, s.par, ts[:j] + ts[j + 1 :]), new_shape)


def _m6_change_operation(a: Automaton, x: int) -> Automaton:
    """M6: par := |par + c| + 1 (at most 255), c in -5..5; cmd random if par + c <= 1."""
    states = a.states
    if not states:
        return a
    x, i = divmod(x, len(states))
    x, d = divmod(x, _DELTAS)
    s = states[i]
    shifted = s.par + d - 5
    par = min(abs(shifted) + 1, MAX_NUMBER)
    op = s.op if shifted > 1 else COMMANDS[x % len(COMMANDS)]
    if par == s.par and op is s.op:
        return a
    return _with_state(a, i, new_state(s.id, op, par, s.transitions), shape(a))


def _pick_condition(a: Automaton, x: int) -> tuple[int, int, int, Condition] | None:
    """A uniformly random transition: (rest of x, state position, transition position, cond)."""
    n = (a._shape or shape(a)).starts[-1]
    if not n:
        return None
    x, k = divmod(x, n)
    i, j = locate_transition(a, k)
    return x, i, j, a.states[i].transitions[j].cond


def _m7_simplify(a: Automaton, x: int) -> Automaton:
    """M7: simplify one subterm (c AND true/false, c OR true/false) of a random condition."""
    picked = _pick_condition(a, x)
    if picked is None:
        return a
    x, i, j, cond = picked
    n = cond._counts[3]
    if not n:
        return a
    return _with_condition(a, i, j, _simplify(cond, x % n))


def _m8_complexify(a: Automaton, x: int) -> Automaton:
    """M8: replace a random subterm c by (c AND true) or (c OR false), 1/2 each."""
    picked = _pick_condition(a, x)
    if picked is None:
        return a
    x, i, j, cond = picked
    x, k = divmod(x, cond._counts[0])
    return _with_condition(a, i, j, _complexify(cond, k, bool(x % 2)))


def _m9_ladder(fresh: _FreshDraw) -> Callable[[Automaton, int], Automaton]:
    """M9 with fresh comparisons' operands drawn by ``fresh``."""

    def m9_ladder(a: Automaton, x: int) -> Automaton:
        """M9: move a random atomic part one step towards true or false along the ladder."""
        picked = _pick_condition(a, x)
        if picked is None:
            return a
        x, i, j, cond = picked
        x, k = divmod(x, (cond._counts[0] + 1) // 2)
        new = _step_leaf(cond, k, x, fresh)
        return a if new is cond else _with_condition(a, i, j, new)

    return m9_ladder


def _m10_change_number(a: Automaton, x: int) -> Automaton:
    """M10: add rand(-5..5) to a random number of a random condition, kept in 1..255."""
    picked = _pick_condition(a, x)
    if picked is None:
        return a
    x, i, j, cond = picked
    n = cond._counts[1]
    if not n:
        return a
    x, k = divmod(x, n)
    new = _change_number(cond, k, x % _DELTAS - 5)
    return a if new is cond else _with_condition(a, i, j, new)


def _m11_change_sensor(a: Automaton, x: int) -> Automaton:
    """M11: replace a random sensor variable of a random condition by rand(H)."""
    picked = _pick_condition(a, x)
    if picked is None:
        return a
    x, i, j, cond = picked
    n = cond._counts[2]
    if not n:
        return a
    x, k = divmod(x, n)
    new = _change_sensor(cond, k, SENSORS[x % N_SENSORS])
    return a if new is cond else _with_condition(a, i, j, new)


_ATOMIC: Final[dict[str, Callable[[Automaton, int], Automaton]]] = {
    "M1": _m1_insert_state,
    "M2": _m2_remove_unreferenced_state,
    "M3": _m3_remove_idle_state,
    "M4": _m4_insert_false_transition,
    "M5": _m5_remove_false_transition,
    "M6": _m6_change_operation,
    "M7": _m7_simplify,
    "M8": _m8_complexify,
    "M9": _m9_ladder(_fresh_operands),
    "M10": _m10_change_number,
    "M11": _m11_change_sensor,
}
# One operator table per reading of M9's fresh operands; only M9 differs between them.
_ATOMIC_BY_FRESH: Final[dict[str, dict[str, Callable[[Automaton, int], Automaton]]]] = {
    "uniform": _ATOMIC,
    "balanced": {**_ATOMIC, "M9": _m9_ladder(_fresh_operands_balanced)},
}
_ATOMIC_OF_DIGIT_BY_FRESH: Final = {
    name: tuple(table[k] for k in _KIND_OF_DIGIT) for name, table in _ATOMIC_BY_FRESH.items()
}


def mutate(
    automaton: Automaton,
    rng: np.random.Generator,
    kind: MutationKind | None = None,
    *,
    fresh_operands: FreshOperands = "balanced",
) -> tuple[Automaton, MutationKind, bool]:
    """Apply the mutation operator once (docs/spec.md §5).

    Args:
        automaton: the genome; it is never changed.
        rng: the run's generator; exactly one 64-bit value of its bit stream is consumed.
        kind: force this atomic mutation ("M1".."M11"); None draws one with Table 1's
            probabilities.
        fresh_operands: how M9 draws a fresh comparison's operands (``FreshOperands``); the
            other atomic mutations and the kind's draw do not depend on it.

    Returns:
        (result, kind, applied). When ``applied`` is False the mutation had no effect and
        ``result`` is ``automaton`` itself, so anything derived from it stays valid.

    Raises:
        ValueError: ``kind`` is not one of ``MUTATIONS``, or ``fresh_operands`` is not one of
            ``FRESH_OPERANDS``.
    """
    of_digit = _ATOMIC_OF_DIGIT_BY_FRESH.get(fresh_operands)
    if of_digit is None:
        raise ValueError(
            f"unknown fresh_operands {fresh_operands!r} (expected one of "
            f"{', '.join(FRESH_OPERANDS)})"
        )
    x: int = rng.bit_generator.random_raw()
    if kind is None:
        x, r = divmod(x, _TOTAL_WEIGHT)
        kind = _KIND_OF_DIGIT[r]
        result = of_digit[r](automaton, x)
    else:
        op = _ATOMIC_BY_FRESH[fresh_operands].get(kind)
        if op is None:
            raise ValueError(f"unknown mutation {kind!r} (expected one of {', '.join(MUTATIONS)})")
        result = op(automaton, x)
    return result, kind, result is not automaton


def mutated(automaton: Automaton, x: int, fresh_operands: FreshOperands = "balanced") -> Automaton:
    """The result of ``mutate(automaton, rng, fresh_operands=...)`` for the rng whose next 64-bit
    value is ``x`` (``automaton`` itself where the mutation has no effect): for callers that draw
    the values of many mutations at once (``rng.bit_generator.random_raw(n)``).

    Raises:
        KeyError: ``fresh_operands`` is not one of ``FRESH_OPERANDS``.
    """
    x, r = divmod(x, _TOTAL_WEIGHT)
    return _ATOMIC_OF_DIGIT_BY_FRESH[fresh_operands][r](automaton, x)

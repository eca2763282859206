"""The mutation operator (docs/spec.md §5): every atomic mutation against the same invariants."""

from __future__ import annotations

import hashlib
import pickle
from collections import Counter
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import chisquare

import marbctl
from marbctl.model import (
    EMPTY,
    FALSE,
    MUTATION_WEIGHTS,
    MUTATIONS,
    TRUE,
    And,
    Automaton,
    Command,
    Compare,
    Condition,
    Const,
    Or,
    Sensor,
    State,
    Transition,
    mutate,
)
from marbctl.model.automaton import index, positions, shape, take_edit, transition_starts
from marbctl.model.mutation import (
    FRESH_OPERANDS,
    FreshOperands,
    _fresh_operands_balanced,
    _incoming,
    mutated,
)
from tests.model.strategies import automata, few_examples, sensor_values

# The ladder of M9 as undirected edges: false — = — ~ — {<= — < | >= — >} — !~ — != — true.
LADDER = {
    frozenset(e)
    for e in [
        ("false", "="),
        ("=", "~"),
        ("~", "<="),
        ("<=", "<"),
        ("<", "!~"),
        ("~", ">="),
        (">=", ">"),
        (">", "!~"),
        ("!~", "!="),
        ("!=", "true"),
    ]
}


@pytest.fixture(params=MUTATIONS, scope="module")
def kind(request: pytest.FixtureRequest) -> str:
    """Each atomic mutation in turn."""
    return str(request.param)


# Checks ------------------------------------------------------------------------------------------


def check_valid(a: Automaton) -> None:
    """The invariants every automaton meets, and its cached indexes agree with fresh ones."""
    ids = [s.id for s in a.states]
    assert len(set(ids)) == len(ids), "ids are unique"
    assert all(1 <= i <= 255 for i in ids)
    assert all(t.to in ids for s in a.states for t in s.transitions), "targets exist"
    assert (a.initial is None) == (not a.states), "q0 is set iff there are states"
    assert a.initial is None or a.initial in ids
    assert Automaton(a.states, a.initial) == a  # the checked constructor accepts it
    fresh = Automaton.from_json(a.to_json())
    assert fresh == a
    assert positions(a) == positions(fresh)
    assert transition_starts(a) == transition_starts(fresh)
    if shape(a).incoming is not None:
        assert _incoming(a) == _incoming(fresh)


def leaves(c: Condition) -> list[Condition]:
    if isinstance(c, (And, Or)):
        return leaves(c.left) + leaves(c.right)
    return [c]


def rung(c: Condition) -> str:
    return str(c) if isinstance(c, Const) else c.op  # type: ignore[attr-defined]


def changed_condition(a: Automaton, b: Automaton) -> tuple[Condition, Condition]:
    """The one condition b changed; everything else (ids, labels, targets) must be equal."""
    assert [(s.id, s.op, s.par) for s in a.states] == [(s.id, s.op, s.par) for s in b.states]
    pairs = [
        (t, u)
        for s, r in zip(a.states, b.states, strict=True)
        for t, u in zip(s.transitions, r.transitions, strict=True)
    ]
    assert [t.to for t, _ in pairs] == [u.to for _, u in pairs]
    assert len(a.states) == len(b.states)
    assert all(
        len(s.transitions) == len(r.transitions) for s, r in zip(a.states, b.states, strict=True)
    )
    diff = [(t.cond, u.cond) for t, u in pairs if t.cond != u.cond]
    assert len(diff) == 1
    return diff[0]


def same_behaviour(c: Condition, d: Condition, rng: np.random.Generator) -> None:
    for v in rng.integers(0, 256, (30, 7)).tolist():
        assert c.evaluate(v) == d.evaluate(v)


def one_state_changed(a: Automaton, b: Automaton) -> tuple[State, State]:
    assert [s.id for s in a.states] == [s.id for s in b.states]
    diff = [(s, r) for s, r in zip(a.states, b.states, strict=True) if s != r]
    assert len(diff) == 1
    return diff[0]


def removed_state(a: Automaton, b: Automaton) -> int:
    gone = set(positions(a)) - set(positions(b))
    assert len(gone) == 1 and len(b.states) == len(a.states) - 1
    (r,) = gone
    if r == a.initial:
        assert len(a.states) == 1, "q0 is removed only when it is the only state"
    else:
        assert b.initial == a.initial
    return r


# What each atomic mutation did, when it was applied ------------------------------------------


def expect_m1(a: Automaton, b: Automaton) -> None:
    unused = min(set(range(1, 256)) - set(positions(a)))
    assert b.states[:-1] == a.states
    new = b.states[-1]
    assert new.id == unused and new.transitions == () and 1 <= new.par <= 255
    assert b.initial == (new.id if a.initial is None else a.initial)


def expect_m2(a: Automaton, b: Automaton) -> None:
    r = removed_state(a, b)
    assert all(t.to != r for s in a.states for t in s.transitions), "no incoming transitions"
    assert b.states == tuple(s for s in a.states if s.id != r)


def expect_m3(a: Automaton, b: Automaton) -> None:
    r = removed_state(a, b)
    gone = a.state(r)
    assert gone.op is Command.Idle and all(t.cond is FALSE for t in gone.transitions)
    assert b.states == tuple(
        State(s.id, s.op, s.par, [t for t in s.transitions if t.to != r])
        for s in a.states
        if s.id != r
    )


def expect_m4(a: Automaton, b: Automaton) -> None:
    s, r = one_state_changed(a, b)
    assert r.transitions[:-1] == s.transitions and (s.op, s.par) == (r.op, r.par)
    assert r.transitions[-1].cond is FALSE and r.transitions[-1].to in positions(a)


def expect_m5(a: Automaton, b: Automaton) -> None:
    s, r = one_state_changed(a, b)
    assert (s.op, s.par) == (r.op, r.par)
    options = [
        s.transitions[:j] + s.transitions[j + 1 :]
        for j, t in enumerate(s.transitions)
        if t.cond is FALSE
    ]
    assert r.transitions in options


def expect_m6(a: Automaton, b: Automaton) -> None:
    s, r = one_state_changed(a, b)
    assert s.transitions == r.transitions
    possible = {
        (op, min(abs(s.par + c) + 1, 255))
        for c in range(-5, 6)
        for op in ([s.op] if s.par + c > 1 else list(Command))
    }
    assert (r.op, r.par) in possible


def expect_m7(a: Automaton, b: Automaton) -> None:
    old, new = changed_condition(a, b)
    assert new.size < old.size
    same_behaviour(old, new, np.random.default_rng(0))


def expect_m8(a: Automaton, b: Automaton) -> None:
    old, new = changed_condition(a, b)
    assert new.size == old.size + 2
    assert new.n_simplifiable >= 1
    same_behaviour(old, new, np.random.default_rng(0))


def expect_m9(a: Automaton, b: Automaton) -> None:
    old, new = changed_condition(a, b)
    pairs = [(x, y) for x, y in zip(leaves(old), leaves(new), strict=True) if x != y]
    assert len(pairs) == 1
    x, y = pairs[0]
    assert frozenset((rung(x), rung(y))) in LADDER
    if isinstance(x, Compare) and isinstance(y, Compare):
        assert (x.left, x.right) == (y.left, y.right)
    elif isinstance(y, Compare):
        assert isinstance(y.left, Sensor) or isinstance(y.right, Sensor)


def expect_m10(a: Automaton, b: Automaton) -> None:
    old, new = changed_condition(a, b)
    pairs = [(x, y) for x, y in zip(leaves(old), leaves(new), strict=True) if x != y]
    assert len(pairs) == 1
    x, y = pairs[0]
    assert isinstance(x, Compare) and isinstance(y, Compare) and x.op == y.op
    ops = [(p, q) for p, q in ((x.left, y.left), (x.right, y.right)) if p != q]
    assert len(ops) == 1
    p, q = ops[0]
    assert isinstance(p, int) and isinstance(q, int) and 1 <= abs(p - q) <= 5 and 1 <= q <= 255


def expect_m11(a: Automaton, b: Automaton) -> None:
    old, new = changed_condition(a, b)
    pairs = [(x, y) for x, y in zip(leaves(old), leaves(new), strict=True) if x != y]
    assert len(pairs) == 1
    x, y = pairs[0]
    assert isinstance(x, Compare) and isinstance(y, Compare) and x.op == y.op
    ops = [(p, q) for p, q in ((x.left, y.left), (x.right, y.right)) if p != q]
    assert len(ops) == 1 and all(isinstance(z, Sensor) for z in ops[0])


EXPECT: dict[str, Callable[[Automaton, Automaton], None]] = {
    "M1": expect_m1,
    "M2": expect_m2,
    "M3": expect_m3,
    "M4": expect_m4,
    "M5": expect_m5,
    "M6": expect_m6,
    "M7": expect_m7,
    "M8": expect_m8,
    "M9": expect_m9,
    "M10": expect_m10,
    "M11": expect_m11,
}


# The shared invariants ---------------------------------------------------------------------------


def check_chain(
    kind: str, a: Automaton, seed: int, warm: bool, fresh: FreshOperands = "uniform"
) -> None:
    """Six forced mutations of one kind from a: each result valid and as the kind describes."""
    rng = np.random.default_rng(seed)
    for _ in range(6):
        if warm:  # also exercise the operators' incremental index updates
            _incoming(a)
        before = a.to_json()
        b, reported, applied = mutate(a, rng, kind, fresh_operands=fresh)
        assert reported == kind
        assert a.to_json() == before, "the input is never changed"
        check_valid(b)
        if applied:
            assert b is not a and b != a
            EXPECT[kind](a, b)
        else:
            assert b is a
        a = b


@few_examples
@given(a=automata(), seed=st.integers(0, 2**32 - 1), warm=st.booleans())
def test_every_atomic_mutation_keeps_automata_valid(
    kind: str, a: Automaton, seed: int, warm: bool
) -> None:
    check_chain(kind, a, seed, warm)


@few_examples
@given(a=automata(), seed=st.integers(0, 2**32 - 1), warm=st.booleans())
def test_m9_with_balanced_operands_keeps_automata_valid(
    a: Automaton, seed: int, warm: bool
) -> None:
    # Only M9 depends on fresh_operands (test_fresh_operands_change_only_m9).
    check_chain("M9", a, seed, warm, "balanced")


@pytest.mark.parametrize("fresh", FRESH_OPERANDS)
def test_mixed_mutation_chains_keep_automata_valid(fresh: FreshOperands) -> None:
    rng = np.random.default_rng(7)
    a = EMPTY
    seen = Counter[tuple[str, bool]]()
    for step in range(1500):
        if step % 3 == 0:
            _incoming(a)
            index(a)
        b, kind, applied = mutate(a, rng, fresh_operands=fresh)
        seen[kind, applied] += 1
        check_valid(b)
        if applied:
            EXPECT[kind](a, b)
        # Keep the automaton small, as selection would, so that every kind keeps applying.
        if (
            len(b.states) <= 6
            and b.n_transitions <= 12
            and all(t.cond.size <= 15 for s in b.states for t in s.transitions)
        ):
            a = b
    assert all(seen[k, True] > 0 for k in MUTATIONS), seen


# Behaviour preservation --------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["M1", "M2", "M4", "M5", "M7", "M8"])
@few_examples
@given(
    a=automata(min_states=1),
    seed=st.integers(0, 2**32 - 1),
    sequence=st.lists(sensor_values, min_size=1, max_size=25),
)
def test_syntactic_mutations_leave_the_step_function_unchanged(
    kind: str, a: Automaton, seed: int, sequence: list[list[int]]
) -> None:
    rng = np.random.default_rng(seed)
    b = a
    for _ in range(4):
        b, _, _ = mutate(b, rng, kind)
    if not b.states:  # M2 removed the only state
        return
    common = set(positions(a)) & set(positions(b))
    qa, qb = a.initial, b.initial
    for v in sequence:
        assert qa == qb
        for q in common:
            assert a.step(q, v) == b.step(q, v)
        qa, qb = a.step(qa, v), b.step(qb, v)  # type: ignore[arg-type]
    assert qa == qb


# Specific cases -------------------------------------------------------------------------------


def test_m1_builds_the_first_state_as_q0_and_stops_at_255_states() -> None:
    rng = np.random.default_rng(1)
    a, _, applied = mutate(EMPTY, rng, "M1")
    assert applied and a.initial == 1 and [s.id for s in a.states] == [1]
    full = Automaton([State(i, "Move", 1) for i in range(1, 256)], 1)
    assert mutate(full, rng, "M1") == (full, "M1", False)
    gap = Automaton([State(1, "Move", 1), State(3, "Move", 1)], 1)
    assert mutate(gap, rng, "M1")[0].states[-1].id == 2


def test_mutations_that_cannot_apply_return_the_input() -> None:
    rng = np.random.default_rng(2)
    for kind in MUTATIONS:
        if kind != "M1":
            assert mutate(EMPTY, rng, kind) == (EMPTY, kind, False)
    loop = Automaton([State(1, "Idle", 3, [Transition(TRUE, 1)])], 1)
    for kind in ["M2", "M3", "M5", "M7", "M10", "M11"]:
        assert mutate(loop, rng, kind)[0] is loop


def test_m3_removes_the_transitions_into_the_removed_state() -> None:
    a = Automaton(
        [
            State(1, "Move", 3, [Transition(Compare("<", Sensor(1), 9), 2), Transition(TRUE, 1)]),
            State(2, "Idle", 3, [Transition(FALSE, 1)]),
        ],
        1,
    )
    b, _, applied = mutate(a, np.random.default_rng(0), "M3")
    assert applied
    assert b == Automaton([State(1, "Move", 3, [Transition(TRUE, 1)])], 1)


def test_m6_changes_the_command_only_when_par_plus_c_is_at_most_1() -> None:
    a = Automaton([State(1, "Move", 200)], 1)
    rng = np.random.default_rng(3)
    for _ in range(200):
        b, _, _ = mutate(a, rng, "M6")
        assert b.states[0].op is Command.Move and 196 <= b.states[0].par <= 206
    low = Automaton([State(1, "Move", 1)], 1)
    ops = {mutate(low, rng, "M6")[0].states[0].op for _ in range(200)}
    assert ops == set(Command)


def test_unknown_kinds_are_refused() -> None:
    with pytest.raises(ValueError, match="M12"):
        mutate(EMPTY, np.random.default_rng(0), "M12")


def test_mutation_is_a_function_of_the_generator_state() -> None:
    a = EMPTY
    r1, r2 = np.random.default_rng(11), np.random.default_rng(11)
    for _ in range(300):
        b1 = mutate(a, r1)
        b2 = mutate(Automaton.from_json(a.to_json()), r2)
        assert b1[0] == b2[0] and b1[1:] == b2[1:]
        a = b1[0] if len(b1[0].states) < 8 else a
    # Exactly one 64-bit value of the bit stream per call.
    r3 = np.random.default_rng(12)
    r4 = np.random.default_rng(12)
    mutate(a, r3)
    r4.bit_generator.random_raw()
    assert r3.random() == r4.random()


def test_table_1_frequencies_hold() -> None:
    rng = np.random.default_rng(2009)
    n = 49 * 1000
    counts = Counter(mutate(EMPTY, rng)[1] for _ in range(n))
    observed = [counts[k] for k in MUTATIONS]
    expected = [n * MUTATION_WEIGHTS[k] / 49 for k in MUTATIONS]
    assert chisquare(observed, expected).pvalue > 0.01
    # The test has power: the same counts are far from, e.g., a uniform choice.
    assert chisquare(observed, [n / 11] * 11).pvalue < 1e-9
    assert marbctl.mutate is mutate


def test_m9_fresh_comparisons_draw_operands_with_a_sensor_uniformly() -> None:
    a = Automaton([State(1, "Move", 1, [Transition(FALSE, 1)])], 1)
    rng = np.random.default_rng(5)
    made = []
    for _ in range(4000):
        b, _, applied = mutate(a, rng, "M9", fresh_operands="uniform")
        if applied:
            made.append(b.states[0].transitions[0].cond)
    assert 1800 < len(made) < 2200  # towards false, false stays false
    assert all(isinstance(c, Compare) and c.op == "=" for c in made)
    sensor_left = sum(isinstance(c.left, Sensor) for c in made)  # type: ignore[attr-defined]
    # 7 * 262 of the 3619 pairs with a sensor have it on the left.
    assert abs(sensor_left / len(made) - 7 * 262 / 3619) < 0.05


def fresh_comparisons(fresh: FreshOperands, n: int, seed: int) -> list[Compare]:
    """The comparisons M9 makes from ``false`` in n tries (about half move towards false)."""
    a = Automaton([State(1, "Move", 1, [Transition(FALSE, 1)])], 1)
    rng = np.random.default_rng(seed)
    made = []
    for _ in range(n):
        b, _, applied = mutate(a, rng, "M9", fresh_operands=fresh)
        if applied:
            c = b.states[0].transitions[0].cond
            assert isinstance(c, Compare) and c.op == "="
            made.append(c)
    return made


def operand_kinds(made: list[Compare]) -> Counter[str]:
    return Counter(
        ("s" if isinstance(c.left, Sensor) else "n") + ("s" if isinstance(c.right, Sensor) else "n")
        for c in made
    )


def test_m9_balanced_operands_give_each_kind_a_third() -> None:
    made = fresh_comparisons("balanced", 12_000, seed=31)
    assert 5700 < len(made) < 6300
    kinds = operand_kinds(made)
    assert set(kinds) == {"ss", "sn", "ns"}, "never two numbers"
    observed = [kinds["ss"], kinds["sn"], kinds["ns"]]
    assert chisquare(observed).pvalue > 0.01
    # The test has power: the uniform reading compares two sensors in 49 of 3619 pairs.
    uniform = operand_kinds(fresh_comparisons("uniform", 12_000, seed=31))
    assert uniform["ss"] / uniform.total() < 0.03
    assert chisquare([uniform["ss"], uniform["sn"], uniform["ns"]]).pvalue < 1e-9
    # Within a kind, sensors are uniform in h1..h7 and numbers in 1..255.
    sensors = Counter(op.index for c in made for op in (c.left, c.right) if isinstance(op, Sensor))
    assert sorted(sensors) == list(range(1, 8))
    assert chisquare([sensors[i] for i in range(1, 8)]).pvalue > 0.01
    numbers = [op for c in made for op in (c.left, c.right) if isinstance(op, int)]
    assert min(numbers) >= 1 and max(numbers) <= 255
    assert chisquare(np.bincount(np.array(numbers) - 1, minlength=255)).pvalue > 0.001


def test_m9_balanced_operands_read_these_digits() -> None:
    """docs/model.md: kind x mod 3, then the left operand, then the right one."""
    rest = 12345
    pair = _fresh_operands_balanced
    assert pair(0 + 3 * (2 + 7 * (5 + 7 * rest))) == (rest, Sensor(3), Sensor(6))
    assert pair(1 + 3 * (4 + 7 * (199 + 255 * rest))) == (rest, Sensor(5), 200)
    assert pair(2 + 3 * (0 + 255 * (6 + 7 * rest))) == (rest, 1, Sensor(7))


# The uniform reading's draws, recorded before fresh_operands existed (it was the only reading
# then): fresh_operands = "uniform" must mutate exactly as before, bit for bit.
DEFAULT_CHAIN_SHA256 = "9a431c164175e2d9df39d134f8e1a0c960545e563c306bc69531243cbd83e7dd"
DEFAULT_M9_FROM_FALSE = [
    "false", "164 = h7", "false", "false", "h5 = 255", "24 = h2",
    "false", "false", "false", "false", "245 = h2", "81 = h6",
]  # fmt: skip


def test_the_uniform_fresh_operands_mutate_as_before_the_option() -> None:
    options: dict[str, FreshOperands] = {"fresh_operands": "uniform"}
    rng = np.random.default_rng(2026)
    a = EMPTY
    h = hashlib.sha256()
    for _ in range(3000):
        b, kind, applied = mutate(a, rng, **options)
        h.update(f"{kind}{applied}{b.to_json()}".encode())
        if len(b.states) <= 6 and b.n_transitions <= 12:
            a = b
    assert h.hexdigest() == DEFAULT_CHAIN_SHA256
    start = Automaton([State(1, "Move", 1, [Transition(FALSE, 1)])], 1)
    rng = np.random.default_rng(5)
    made = [mutate(start, rng, "M9", **options)[0].states[0].transitions[0].cond for _ in range(12)]
    assert [str(c) for c in made] == DEFAULT_M9_FROM_FALSE


def test_fresh_operands_change_only_m9() -> None:
    """Same generator, same kinds and, except where M9 makes a comparison, the same results."""
    r1, r2 = np.random.default_rng(8), np.random.default_rng(8)
    a = EMPTY
    fresh_made = 0
    for _ in range(2000):
        b1, k1, applied1 = mutate(a, r1, fresh_operands="uniform")
        b2, k2, applied2 = mutate(a, r2)  # balanced, the default
        assert k1 == k2 and applied1 == applied2
        if b1 != b2:
            assert k1 == "M9"
            old, new1 = changed_condition(a, b1)
            assert changed_condition(a, b2)[0] == old
            assert old.size == new1.size
            fresh_made += 1
        a = b1 if len(b1.states) <= 6 and b1.n_transitions <= 12 else a
    assert fresh_made > 20
    assert r1.random() == r2.random(), "one 64-bit value per call either way"


def test_unknown_fresh_operands_are_refused() -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="'skewed'.*uniform, balanced"):
        mutate(EMPTY, rng, fresh_operands="skewed")  # type: ignore[arg-type]


# Completeness (the proof sketch of §3 as a test) ------------------------------------------------


def search(
    a: Automaton,
    rng: np.random.Generator,
    kinds: list[str],
    want: Callable[[Automaton], bool],
    tries: int = 100_000,
) -> Automaton:
    """Apply mutate with the given kinds in turn until the result is what we want.

    This finds a state of the random number generator for which the operator does the step:
    completeness says such states exist.
    """
    for n in range(tries):
        b, _, _ = mutate(a, rng, kinds[n % len(kinds)])
        if want(b):
            return b
    raise AssertionError(f"no {kinds} step found from {a.text()}")


def distance_to_false(c: Condition) -> int:
    if isinstance(c, (And, Or)):
        return 8 + distance_to_false(c.left) + distance_to_false(c.right)
    steps = {"false": 0, "=": 1, "~": 2, "<=": 3, ">=": 3, "<": 4, ">": 4, "!~": 5, "!=": 6}
    return steps.get(rung(c), 7)


def total_distance(a: Automaton) -> int:
    return sum(distance_to_false(t.cond) for s in a.states for t in s.transitions)


def reduce_to_empty(a: Automaton, rng: np.random.Generator) -> Automaton:
    # (1) all conditions to false with M7 and M9,
    while (d := total_distance(a)) > 0:

        def closer(b: Automaton, d: int = d) -> bool:
            return total_distance(b) < d

        a = search(a, rng, ["M9", "M7"], closer)
    # (2) all transitions away with M5,
    while a.n_transitions:
        a, _, applied = mutate(a, rng, "M5")
        assert applied
    # (3) all states away with M2 (none has incoming transitions now).
    while a.states:
        a, _, applied = mutate(a, rng, "M2")
        assert applied
    return a


def subterm(c: Condition, path: tuple[int, ...]) -> Condition:
    for side in path:
        c = c.left if side == 0 else c.right  # type: ignore[attr-defined]
    return c


def replaced(c: Condition, path: tuple[int, ...], new: Condition) -> Condition:
    if not path:
        return new
    assert isinstance(c, (And, Or))
    if path[0] == 0:
        return type(c)(replaced(c.left, path[1:], new), c.right)
    return type(c)(c.left, replaced(c.right, path[1:], new))


class Builder:
    """Rebuilds a target automaton from the empty one with forced atomic mutations."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self.a = EMPTY

    def cond(self, i: int, j: int) -> Condition:
        return self.a.states[i].transitions[j].cond

    def with_cond(self, i: int, j: int, cond: Condition) -> Automaton:
        states = list(self.a.states)
        s = states[i]
        ts = list(s.transitions)
        ts[j] = Transition(cond, ts[j].to)
        states[i] = State(s.id, s.op, s.par, ts)
        return Automaton(states, self.a.initial)

    def step(self, kinds: list[str], want: Callable[[Automaton], bool]) -> None:
        self.a = search(self.a, self.rng, kinds, want)

    def exactly(self, kinds: list[str], expected: Automaton) -> None:
        self.step(kinds, lambda b: b == expected)

    def states(self, target: Automaton) -> None:
        for s in target.states:
            fillers = []
            while (unused := min(set(range(1, 256)) - set(positions(self.a)))) < s.id:
                self.a, _, _ = mutate(self.a, self.rng, "M1")
                fillers.append(unused)
            self.step(["M1"], lambda b, s=s: (b.states[-1].op, b.states[-1].par) == (s.op, s.par))
            while fillers:
                self.remove_one_of(set(fillers))
                fillers = [f for f in fillers if f in positions(self.a)]

    def remove_one_of(self, allowed: set[int]) -> None:
        """Remove one of the states with these ids with M2."""
        before = set(positions(self.a))

        def removed_allowed(b: Automaton) -> bool:
            return before - set(positions(b)) <= allowed and len(b.states) > 0

        self.step(["M2"], removed_allowed)

    def transitions(self, target: Automaton) -> None:
        for i, s in enumerate(target.states):
            for t in s.transitions:
                current = self.a.states[i]
                expected = list(self.a.states)
                expected[i] = State(
                    current.id,
                    current.op,
                    current.par,
                    (*current.transitions, Transition(FALSE, t.to)),
                )
                self.exactly(["M4"], Automaton(expected, self.a.initial))

    def leaf(self, b: Automaton, i: int, j: int, path: tuple[int, ...]) -> Condition:
        return subterm(b.states[i].transitions[j].cond, path)

    def put(self, i: int, j: int, path: tuple[int, ...], new: Condition) -> Automaton:
        """The current automaton with the leaf at ``path`` of transition (i, j) replaced."""
        return self.with_cond(i, j, replaced(self.cond(i, j), path, new))

    def condition(self, i: int, j: int, path: tuple[int, ...], target: Condition) -> None:
        """Turn the constant at ``path`` of transition (i, j)'s condition into ``target``."""
        here = subterm(self.cond(i, j), path)
        assert isinstance(here, Const)
        if isinstance(target, (And, Or)):
            grown = And(here, TRUE) if isinstance(target, And) else Or(here, FALSE)
            self.exactly(["M8"], self.put(i, j, path, grown))
            self.condition(i, j, (*path, 0), target.left)
            self.condition(i, j, (*path, 1), target.right)
            return
        if isinstance(target, Const):
            while self.leaf(self.a, i, j, path) != target:
                self.ladder_step(i, j, path, str(target))
            return
        assert isinstance(target, Compare)
        kinds = (isinstance(target.left, Sensor), isinstance(target.right, Sensor))

        def fresh_comparison(b: Automaton) -> bool:
            c = self.leaf(b, i, j, path)
            return (
                isinstance(c, Compare)
                and (isinstance(c.left, Sensor), isinstance(c.right, Sensor)) == kinds
                and b == self.put(i, j, path, c)
            )

        self.step(["M9"], fresh_comparison)
        for side in ("left", "right"):
            while True:
                c = self.leaf(self.a, i, j, path)
                assert isinstance(c, Compare)
                now, goal = getattr(c, side), getattr(target, side)
                if now == goal:
                    break
                if isinstance(goal, Sensor):
                    kind, new = "M11", goal
                else:
                    kind, new = "M10", now + max(-5, min(5, goal - now))
                operands = (new, c.right) if side == "left" else (c.left, new)
                self.exactly([kind], self.put(i, j, path, Compare(c.op, *operands)))
        while rung(self.leaf(self.a, i, j, path)) != target.op:
            self.ladder_step(i, j, path, target.op)

    def ladder_step(self, i: int, j: int, path: tuple[int, ...], goal: str) -> None:
        """One M9 step of the leaf at ``path`` along the shortest ladder path to ``goal``."""
        here = self.leaf(self.a, i, j, path)
        start = rung(here)
        route = {start: [start]}
        todo = [start]
        while todo:
            r = todo.pop(0)
            for edge in LADDER:
                if r in edge:
                    (nxt,) = edge - {r}
                    if nxt not in route:
                        route[nxt] = [*route[r], nxt]
                        todo.append(nxt)
        step = route[goal][1]
        if step in ("true", "false"):
            self.exactly(["M9"], self.put(i, j, path, TRUE if step == "true" else FALSE))
        elif isinstance(here, Compare):
            self.exactly(["M9"], self.put(i, j, path, Compare(step, here.left, here.right)))
        else:  # a constant becomes a comparison with random operands: any will do

            def became_comparison(b: Automaton) -> bool:
                c = self.leaf(b, i, j, path)
                return isinstance(c, Compare) and c.op == step and b == self.put(i, j, path, c)

            self.step(["M9"], became_comparison)


def with_a_sensor(c: Condition) -> Condition:
    """The same tree with every comparison of two numbers given a sensor on the left."""
    if isinstance(c, (And, Or)):
        return type(c)(with_a_sensor(c.left), with_a_sensor(c.right))
    if isinstance(c, Compare) and isinstance(c.left, int) and isinstance(c.right, int):
        return Compare(c.op, Sensor(1), c.right)
    return c


@st.composite
def reachable_targets(draw: st.DrawFn) -> Automaton:
    """Automata the operators can build from the empty one.

    q0 is the first state created and M1 gives it id 1; M2 and M3 keep it while other states
    exist, so q0 is state 1, first. M9 creates comparisons with a sensor and M10/M11 keep the
    operand kinds, so no comparison of two numbers.
    """
    a = draw(automata(max_states=4, min_states=1))
    others = [s for s in a.states if s.id != 1][:3]
    ids = [1] + [s.id for s in others]

    def fix(s: State, sid: int) -> State:
        ts = [Transition(with_a_sensor(t.cond), t.to if t.to in ids else 1) for t in s.transitions][
            :2
        ]
        return State(sid, s.op, s.par, ts)

    first = a.states[0]
    return Automaton([fix(first, 1)] + [fix(s, s.id) for s in others], 1)


@settings(max_examples=15, deadline=None)
@given(start=automata(max_states=4), target=reachable_targets(), seed=st.integers(0, 1000))
def test_the_operators_are_complete(start: Automaton, target: Automaton, seed: int) -> None:
    rng = np.random.default_rng(seed)
    assert reduce_to_empty(start, rng) == EMPTY
    builder = Builder(rng)
    builder.states(target)
    builder.transitions(target)
    for i, s in enumerate(target.states):
        for j, t in enumerate(s.transitions):
            builder.condition(i, j, (), t.cond)
    assert builder.a == target


@few_examples
@given(automata(max_states=6), st.integers(0, 2**32 - 1))
def test_a_mutants_edit_names_its_source_and_the_one_new_state(a: Automaton, seed: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(20):
        b, _, applied = mutate(a, rng)
        edit = take_edit(b)
        if edit is not None:
            source, i = edit
            assert applied and source is a
            assert len(b.states) in (len(a.states), len(a.states) + 1)
            kept = [j for j in range(len(a.states)) if j != i]
            assert all(b.states[j] is a.states[j] for j in kept)
            assert take_edit(b) is None  # told once
        assert take_edit(pickle.loads(pickle.dumps(b))) is None
        a = b


@few_examples
@given(automata(max_states=6), st.integers(0, 2**32 - 1), st.sampled_from(FRESH_OPERANDS))
def test_mutated_is_mutate_given_the_drawn_value(
    a: Automaton, seed: int, fresh: FreshOperands
) -> None:
    rng = np.random.default_rng(seed)
    values = np.random.default_rng(seed).bit_generator.random_raw(10).tolist()
    for x in values:
        b, _, applied = mutate(a, rng, fresh_operands=fresh)
        c = mutated(a, x, fresh)
        assert c == b and (c is a) == (not applied)
        a = b

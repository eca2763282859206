from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from marbctl.model.automaton import Automaton
from marbctl.model.condition import FALSE, TRUE, Condition, parse_condition
from marbctl.report.automaton_view import (
    GRAY,
    Reason,
    analyze,
    automaton_figure,
    can_fire,
    fold,
    is_unsatisfiable,
    is_valid,
    layers,
    render_dot,
    render_mermaid,
    render_text,
    sensors_of,
    short_text,
    simplify,
    truth,
    truth_table,
)
from tests.report.strategies import automata, conditions, vectors

FIG2 = {
    "initial": 1,
    "states": [
        {"id": 1, "op": "Move", "par": 1, "transitions": [{"to": 2, "cond": "h2 >= 30"}]},
        {"id": 2, "op": "TurnRight", "par": 1, "transitions": [{"to": 1, "cond": "h2 < 30"}]},
    ],
}

# In the manner of the paper's Fig. 16: live core 1 <-> 2, dead transitions, an unreachable state.
FIG16_LIKE = {
    "initial": 1,
    "states": [
        {
            "id": 1,
            "op": "Move",
            "par": 5,
            "transitions": [
                {"to": 2, "cond": "(h2 > 40 AND true)"},
                {"to": 3, "cond": "(h1 < 5 AND h1 > 10)"},
                {"to": 1, "cond": "(h3 ~ 100 OR true)"},
                {"to": 2, "cond": "h4 > 3"},
            ],
        },
        {
            "id": 2,
            "op": "TurnLeft",
            "par": 30,
            "transitions": [
                {"to": 1, "cond": "(h2 <= 40 OR false)"},
                {"to": 4, "cond": "h2 < 20"},
            ],
        },
        {"id": 3, "op": "Idle", "par": 1, "transitions": [{"to": 1, "cond": "true"}]},
        {"id": 4, "op": "Stop", "par": 1, "transitions": []},
        {"id": 5, "op": "Move", "par": 9, "transitions": [{"to": 1, "cond": "false"}]},
    ],
}


@pytest.mark.parametrize(
    "text",
    [
        "false",
        "(h1 < 5 AND h1 > 10)",
        "h1 < h1",
        "(h1 ~ h2 AND h1 !~ h2)",
        "((h1 < h2 AND h2 < h3) AND h3 < h1)",
        "(h1 > 250 AND h1 !~ 255)",
        "((h1 = h2 AND h2 = h3) AND h1 != h3)",
        "(h7 > 255 OR 5 > 7)",
        "(((h1 < h2 AND h2 < h3) AND h3 < h1) AND (h4 > 3 AND h5 < h6))",
    ],
)
def test_unsatisfiable_conditions_are_recognised(text: str) -> None:
    assert is_unsatisfiable(parse_condition(text))


@pytest.mark.parametrize(
    "text",
    [
        "true",
        "h1 <= 255",
        "(h1 < 10 OR h1 >= 10)",
        "(h1 ~ h2 OR h1 !~ h2)",
        "((h1 < h2 OR h2 < h3) OR h3 <= h1)",
        "(h1 < 255 OR h1 = 255)",
        "(h1 !~ 250 OR h1 > 244)",
    ],
)
def test_always_true_conditions_are_recognised(text: str) -> None:
    condition = parse_condition(text)
    assert not is_unsatisfiable(condition)
    assert is_valid(condition)


def test_truth_is_exact_on_one_sensor_against_brute_force() -> None:
    rng = np.random.default_rng(3)
    ops = ["<", ">", "<=", ">=", "=", "!=", "~", "!~"]
    for _ in range(200):
        a, b = rng.integers(1, 256, size=2)
        text = (
            f"(h3 {ops[rng.integers(8)]} {a} {['AND', 'OR'][rng.integers(2)]} "
            f"{b} {ops[rng.integers(8)]} h3)"
        )
        c = parse_condition(text)
        values = [c.evaluate([0, 0, v, 0, 0, 0, 0]) for v in range(256)]
        t = truth(c)
        assert t.exact and t.satisfiable == any(values) and t.valid == all(values), text


def test_truth_table_axes_follow_the_sensor_order() -> None:
    table = np.broadcast_to(truth_table(parse_condition("h5 < h2"), (2, 5)), (256, 256))
    assert table[4, 3] and not table[3, 4]  # h2 = 4, h5 = 3 satisfies h5 < h2
    with pytest.raises(ValueError, match="h5"):
        truth_table(parse_condition("h5 < 3"), (2,))


@given(conditions(max_sensor=7, max_leaves=10), vectors())
@settings(max_examples=150, deadline=None)
def test_a_satisfied_condition_is_never_called_unsatisfiable(
    condition: Condition, v: tuple[int, ...]
) -> None:
    value = condition.evaluate(v)
    t = truth(condition)
    if value:
        assert t.satisfiable
    else:
        assert not t.valid
    if len(sensors_of(condition)) <= 3:
        assert t.exact


@given(conditions(max_sensor=3, max_leaves=8), st.data())
@settings(max_examples=60, deadline=None)
def test_an_unsatisfiable_verdict_over_three_sensors_is_exact(
    condition: Condition, data: st.DataObject
) -> None:
    # Exactness: when called unsatisfiable, a search over the breakpoints finds no witness.
    t = truth(condition)
    if not t.satisfiable:
        candidates = sorted(
            {0, 255}
            | {
                n + d
                for n in _numbers(condition)
                for d in (-6, -5, -1, 0, 1, 5, 6)
                if 0 <= n + d <= 255
            }
        )
        for v in itertools.islice(itertools.product(candidates, repeat=3), 20_000):
            assert not condition.evaluate((*v, 0, 0, 0, 0))


def _numbers(c: Condition) -> set[int]:
    text = str(c)
    return {int(tok) for tok in text.replace("(", " ").replace(")", " ").split() if tok.isdigit()}


def test_fold_removes_constants_and_decided_parts() -> None:
    assert fold(parse_condition("(h2 > 40 AND true)")) == parse_condition("h2 > 40")
    assert fold(parse_condition("(h1 < 5 AND h1 > 10)")) is FALSE
    assert fold(
        parse_condition("((h1 < 5 OR false) AND (h2 <= 255 AND h3 = 4))")
    ) == parse_condition("(h1 < 5 AND h3 = 4)")
    assert fold(parse_condition("(h1 ~ 3 OR h1 !~ 3)")) is TRUE
    assert fold(parse_condition("(h1 < 5 OR (false AND h2 = 3))")) == parse_condition("h1 < 5")


def test_fold_decides_a_part_that_folding_leaves_on_few_sensors() -> None:
    # Four sensors together, so undecided as written; folded, h1 < h2 AND h2 < h1 is exact.
    assert fold(parse_condition("(h1 < h2 AND (h2 < h1 AND (h4 < h5 OR true)))")) is FALSE
    assert fold(parse_condition("(h1 < h2 OR (h2 <= h1 OR (h4 < h5 AND false)))")) is TRUE


@given(conditions(max_sensor=7, max_leaves=10))
@settings(max_examples=200, deadline=None)
def test_folding_a_folded_condition_changes_nothing(condition: Condition) -> None:
    folded = fold(condition)
    assert fold(folded) == folded


def test_analysis_of_a_fig16_like_automaton() -> None:
    a = Automaton.from_json(FIG16_LIKE)
    analysis = analyze(a)
    assert analysis.dead == {
        (1, 1): Reason.UNSATISFIABLE,
        (1, 3): Reason.SHADOWED,  # after an always-true transition
        (2, 1): Reason.SHADOWED,  # h2 < 20 implies the earlier h2 <= 40
        (5, 0): Reason.UNSATISFIABLE,
    }
    assert analysis.active == {1, 2}
    assert analysis.reachable == {1, 2, 3, 4}
    text = render_text(a, analysis)
    assert "*1 Move 5" in text and "5 Move 9   [unreachable]" in text
    assert "3 Idle 1   [inactive]" in text
    assert "2. (h1 < 5 AND h1 > 10) -> 3   [never fires: unsatisfiable]" in text


def test_can_fire_uses_earlier_conditions_together() -> None:
    earlier = (parse_condition("h1 < 100"), parse_condition("h1 > 150"))
    assert not can_fire(parse_condition("(h1 < 50 OR h1 > 200)"), earlier)
    assert can_fire(parse_condition("h1 = 120"), earlier)


def test_dot_paints_dead_parts_gray_and_marks_the_initial_state() -> None:
    dot = render_dot(Automaton.from_json(FIG16_LIKE))
    assert dot.startswith("digraph marb {") and dot.rstrip().endswith("}")
    assert "start -> q1;" in dot
    # An entry arrow marks q0; a double circle would say "accepting", which MARBs have not.
    assert 'q1 [label="1: Move 5"];' in dot and "doublecircle" not in dot
    assert 'q3 [label="3: Idle 1", color="#9e9e9e"' in dot
    assert 'q2 [label="2: TurnLeft 30"];' in dot
    assert 'q1 -> q2 [label="1: (h2 > 40 AND t)"];' in dot
    assert 'q1 -> q3 [label="2: (h1 < 5 AND h1 > 10)", color="#9e9e9e"' in dot
    assert 'q2 -> q1 [label="1: (h2 <= 40 OR f)"];' in dot


def test_mermaid_uses_entities_and_gray_link_styles() -> None:
    mermaid = render_mermaid(Automaton.from_json(FIG16_LIKE))
    lines = mermaid.splitlines()
    assert lines[0] == "flowchart LR" and lines[1] == '  start((" ")) --> q1'
    assert '  q1(("1: Move 5"))' in lines
    assert '  q1 -->|"1: (h2 #gt; 40 AND t)"| q2' in lines
    assert "  class q3,q4,q5 inactive" in lines
    # Links count from 0 with the start arrow first: 1 -> 2 (1), 1 -> 3 (2), 1 -> 1 (3), ...
    style = next(line for line in lines if line.strip().startswith("linkStyle"))
    assert style.split()[1] == "2,4,6,7,8"
    assert "<" not in mermaid.replace("-->", "")


def test_short_text_writes_t_and_f() -> None:
    assert short_text(parse_condition("((true AND h1 < 3) OR false)")) == "((t AND h1 < 3) OR f)"


def test_simplify_the_fig16_like_automaton() -> None:
    simplified = simplify(Automaton.from_json(FIG16_LIKE))
    assert simplified.to_json() == {
        "initial": 1,
        "states": [
            {
                "id": 1,
                "op": "Move",
                "par": 5,
                "transitions": [
                    {"to": 2, "cond": "h2 > 40"},
                ],
            },
            {"id": 2, "op": "TurnLeft", "par": 30, "transitions": []},
        ],
    }
    # (h3 ~ 100 OR true) -> 1 in state 1 and, once h2 < 20 -> 4 is gone as shadowed,
    # h2 <= 40 -> 1 in state 2 end their lists and go to q0, as the implicit transition does.


def test_simplify_fig2_and_the_empty_automaton() -> None:
    fig2 = Automaton.from_json(FIG2)
    # State 2's only transition goes to q0, where δ goes anyway when no transition holds.
    assert simplify(fig2).to_json()["states"][1]["transitions"] == []
    assert simplify(fig2).to_json()["states"][0] == FIG2["states"][0]
    empty = Automaton.from_json({"initial": None, "states": []})
    assert simplify(empty) == empty
    assert render_text(empty) == "(empty automaton)"


@given(
    st.one_of(
        automata(max_states=5, max_sensor=4),
        automata(max_states=3, max_sensor=2, few_numbers=True),
    ),
    st.lists(vectors(), min_size=1, max_size=30),
)
@settings(max_examples=100, deadline=None)
def test_simplify_leaves_step_unchanged(
    automaton: Automaton, inputs: list[tuple[int, ...]]
) -> None:
    simplified = simplify(automaton)
    assert len(simplified.states) <= len(automaton.states)
    assert simplified.initial == automaton.initial
    # Random vectors rarely meet a condition's edges; add vectors made of the automaton's own
    # numbers and their neighbours, where conditions change their value.
    numbers = sorted(
        {0, 255}
        | {
            n + d
            for s in automaton.states
            for t in s.transitions
            for n in _numbers(t.cond)
            for d in (-6, -5, -1, 0, 1, 5, 6)
            if 0 <= n + d <= 255
        }
    )
    rng = np.random.default_rng(len(numbers))
    inputs = inputs + [tuple(int(x) for x in rng.choice(numbers, 7)) for _ in range(200)]
    # From every state kept, one step agrees; along any input sequence from q0, the runs agree.
    for state in simplified.states:
        for v in inputs:
            assert simplified.step(state.id, v) == automaton.step(state.id, v)
    q = r = automaton.initial
    for v in inputs:
        assert q is not None and r is not None
        q, r = automaton.step(q, v), simplified.step(r, v)
        assert q == r
    assert simplify(simplified) == simplified


def test_simplify_analyses_the_folded_conditions() -> None:
    # As written, state 4's second transition reads four sensors and cannot be shown shadowed;
    # folded, it reads three and fires only where the first one does.
    a = Automaton.from_json(
        {
            "initial": 4,
            "states": [
                {"id": 1, "op": "Move", "par": 1, "transitions": [{"to": 1, "cond": "true"}]},
                {
                    "id": 4,
                    "op": "Move",
                    "par": 1,
                    "transitions": [
                        {"to": 1, "cond": "(h1 < h2 AND (h1 < h2 AND (h1 < h1 OR true)))"},
                        {
                            "to": 1,
                            "cond": "(h1 < h3 AND ((h1 < h2 AND h1 < h2) AND (h1 < h4 OR true)))",
                        },
                    ],
                },
            ],
        }
    )
    simplified = simplify(a)
    assert [str(t.cond) for t in simplified.state(4).transitions] == ["(h1 < h2 AND h1 < h2)"]
    assert simplify(simplified) == simplified


def test_simplify_drops_transitions_the_later_ones_make_redundant() -> None:
    a = Automaton.from_json(
        {
            "initial": 1,
            "states": [
                {
                    "id": 1,
                    "op": "Move",
                    "par": 5,
                    "transitions": [
                        {"to": 2, "cond": "h1 < 10"},  # h1 < 20 below covers it
                        {"to": 2, "cond": "h1 < 20"},
                        {"to": 1, "cond": "h3 > h1"},  # goes to q0 like the implicit one
                        {"to": 3, "cond": "h2 = 7"},
                    ],
                },
                {
                    "id": 2,
                    "op": "TurnLeft",
                    "par": 5,
                    "transitions": [
                        {"to": 3, "cond": "(h1 = 4 AND h2 > h3)"},
                        {"to": 3, "cond": "true"},
                    ],
                },
                {"id": 3, "op": "TurnRight", "par": 5, "transitions": []},
            ],
        }
    )
    simplified = simplify(a)
    assert [t["cond"] for t in simplified.to_json()["states"][0]["transitions"]] == [
        "h1 < 20",
        "h3 > h1",
        "h2 = 7",
    ]
    assert simplified.to_json()["states"][1]["transitions"] == [{"to": 3, "cond": "true"}]


def test_layers_run_from_q0_and_put_unreached_states_after_the_rest() -> None:
    # FIG16_LIKE: q0 = 1 reaches 2 and 3 (layer 1), 2 reaches 4 (layer 2); 5 is unreached.
    assert layers(Automaton.from_json(FIG16_LIKE)) == {
        1: (0, 0),
        2: (1, 0),
        3: (1, 1),
        4: (2, 0),
        5: (3, 0),
    }


def test_the_matplotlib_drawing_paints_the_same_parts_gray_as_dot() -> None:
    automaton = Automaton.from_json(FIG16_LIKE)
    figure = automaton_figure(automaton, title="FIG16_LIKE")
    [axes] = figure.axes
    texts = {t.get_text(): t.get_color() for t in axes.texts}
    assert texts["1\nMove 5"] == "black" and texts["3\nIdle 1"] == GRAY
    assert texts["1: (h2 > 40 AND t)"] == "black"
    assert texts["2: (h1 < 5 AND h1 > 10)"] == GRAY
    # One arrow per transition plus the entry arrow.
    assert len(axes.patches) - len(automaton.states) == automaton.n_transitions + 1
    assert "gray: inactive states" in axes.get_title(loc="left")


def test_unreached_states_fill_columns_no_taller_than_three() -> None:
    lone = Automaton.from_json(
        {
            "initial": 1,
            "states": [{"id": i, "op": "Move", "par": 1, "transitions": []} for i in range(1, 9)],
        }
    )
    placed = layers(lone)
    assert placed[1] == (0, 0)
    assert [placed[i] for i in range(2, 9)] == [
        (1, 0),
        (1, 1),
        (1, 2),
        (2, 0),
        (2, 1),
        (2, 2),
        (3, 0),
    ]

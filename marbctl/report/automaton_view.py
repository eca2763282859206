"""Looking at an automaton: which parts can act, renderings as text, DOT and Mermaid, and simplify.

As in the paper's Fig. 16, parts that cannot influence behaviour are painted gray:

- a transition *never fires* when no sensor vector makes its condition true while all earlier
  conditions of its state are false: its condition is unsatisfiable, or earlier transitions
  (an always-true one, or several together) cover every vector that satisfies it;
- a state is *inactive* when it cannot be reached from q0 along transitions that can fire.

The paper's own reachability (MODEL.md §2, any transition whatever its condition) is
:meth:`Automaton.reachable`; inactive states are a superset of the states it leaves out.

Satisfiability is decided exactly for conditions over at most three distinct sensors by
evaluating the condition on every vector of those sensors (256^3 at most, with numpy
broadcasting, so a comparison against a number costs 256 values and only AND/OR nodes that mix
three sensors cost the full grid). Over more sensors the answer is sound but incomplete: a part is
called unsatisfiable (or always true) only when that follows from parts over at most three
sensors, so a satisfiable condition is never painted gray.
"""

from __future__ import annotations

import shutil
import subprocess
from collections.abc import Iterator
from dataclasses import dataclass
from enum import StrEnum
from functools import lru_cache
from typing import Final

import numpy as np

from marbctl.model.automaton import Automaton, State, Transition
from marbctl.model.condition import (
    FALSE,
    MAX_NUMBER,
    TRUE,
    And,
    Compare,
    Condition,
    Const,
    Or,
    Sensor,
)

#: Conditions over at most this many distinct sensors are decided exactly.
EXACT_SENSORS: Final = 3

_VALUES: Final = np.arange(MAX_NUMBER + 1, dtype=np.int16)

GRAY: Final = "#9e9e9e"

#: What to install for svg/png output.
GRAPHVIZ_HINT: Final = (
    "Graphviz's `dot` is not on PATH: install the graphviz package (apt install graphviz, "
    "brew install graphviz or conda install graphviz), or write --format dot and render it "
    "elsewhere"
)


class GraphvizNotFoundError(RuntimeError):
    """Graphviz's ``dot`` program is needed for svg/png output and is not installed."""


class GraphvizError(RuntimeError):
    """Graphviz's ``dot`` failed on a graph."""


class Reason(StrEnum):
    """Why a transition can never fire."""

    UNSATISFIABLE = "unsatisfiable"
    SHADOWED = "shadowed"  # every vector satisfying it makes an earlier transition fire


# Satisfiability --------------------------------------------------------------------------------


def sensors_of(condition: Condition) -> frozenset[int]:
    """The indices (1..7) of the sensor variables a condition reads."""
    if isinstance(condition, Compare):
        return frozenset(
            z.index for z in (condition.left, condition.right) if isinstance(z, Sensor)
        )
    if isinstance(condition, And | Or):
        return sensors_of(condition.left) | sensors_of(condition.right)
    return frozenset()


def truth_table(condition: Condition, sensors: tuple[int, ...]) -> np.ndarray:
    """The condition on every vector of the given sensors, as a broadcastable bool array.

    Args:
        condition: a condition reading only sensors in ``sensors``.
        sensors: up to three sensor indices; sensor ``sensors[i]`` varies along axis i over
            0..255.

    Returns:
        A bool array that broadcasts to shape (256,) * len(sensors); entry [a, b, c] is the
        condition's value with h_sensors[0] = a, and so on.

    Raises:
        ValueError: the condition reads a sensor not in ``sensors``, or more than three are given.
    """
    if len(sensors) > EXACT_SENSORS:
        raise ValueError(f"expected at most {EXACT_SENSORS} sensors, got {len(sensors)}")
    missing = sensors_of(condition) - set(sensors)
    if missing:
        raise ValueError(f"the condition reads h{min(missing)}, not among {sensors}")
    axes = {s: i for i, s in enumerate(sensors)}
    return np.asarray(_table(condition, axes, max(1, len(sensors))))


def _operand(z: int | Sensor, axes: dict[int, int], dims: int) -> np.ndarray | int:
    if isinstance(z, Sensor):
        shape = [1] * dims
        shape[axes[z.index]] = MAX_NUMBER + 1
        return _VALUES.reshape(shape)
    return z


def _table(c: Condition, axes: dict[int, int], dims: int) -> np.ndarray | bool:
    if isinstance(c, Const):
        return c.value
    if isinstance(c, Compare):
        a = _operand(c.left, axes, dims)
        b = _operand(c.right, axes, dims)
        op = c.op
        if op == "<":
            return a < b
        if op == ">":
            return a > b
        if op == "<=":
            return a <= b
        if op == ">=":
            return a >= b
        if op == "=":
            return a == b
        if op == "!=":
            return a != b
        if op == "~":
            return np.abs(np.subtract(a, b)) <= 5
        return np.abs(np.subtract(a, b)) > 5
    if isinstance(c, And):
        return np.logical_and(_table(c.left, axes, dims), _table(c.right, axes, dims))
    if isinstance(c, Or):
        return np.logical_or(_table(c.left, axes, dims), _table(c.right, axes, dims))
    raise TypeError(f"not a condition: {c!r}")


@dataclass(frozen=True)
class Truth:
    """What is known about a condition over all sensor vectors.

    Attributes:
        satisfiable: False only if no sensor vector makes it true.
        valid: True only if every sensor vector makes it true.
        exact: whether both answers are exact (else they may say "satisfiable" or "not valid"
            for a condition that is not).
    """

    satisfiable: bool
    valid: bool
    exact: bool


@lru_cache(maxsize=4096)
def truth(condition: Condition) -> Truth:
    """Decide satisfiability and validity, exactly over at most three sensors, soundly beyond.

    Conditions are immutable values, so answers are cached (:func:`fold` asks about every
    subterm, and evolved populations share conditions).
    """
    sensors = tuple(sorted(sensors_of(condition)))
    if len(sensors) <= EXACT_SENSORS:
        table = truth_table(condition, sensors)
        return Truth(bool(table.any()), bool(table.all()), True)
    if isinstance(condition, And):
        a, b = truth(condition.left), truth(condition.right)
        return Truth(a.satisfiable and b.satisfiable, a.valid and b.valid, False)
    if isinstance(condition, Or):
        a, b = truth(condition.left), truth(condition.right)
        return Truth(a.satisfiable or b.satisfiable, a.valid or b.valid, False)
    # A comparison reads at most two sensors, so only AND/OR reach this point.
    raise AssertionError(f"unexpected condition {condition!r}")


def is_unsatisfiable(condition: Condition) -> bool:
    """True only if no sensor vector satisfies the condition (exact over <= 3 sensors)."""
    return not truth(condition).satisfiable


def is_valid(condition: Condition) -> bool:
    """True only if every sensor vector satisfies the condition (exact over <= 3 sensors)."""
    return truth(condition).valid


def can_fire(condition: Condition, earlier: tuple[Condition, ...]) -> bool:
    """Whether some vector satisfies ``condition`` while every condition in ``earlier`` is false.

    Exact when the conditions together read at most three sensors. Beyond that, only the earlier
    conditions that keep the union within three sensors are taken into account (and an
    always-true earlier one), which can only answer True more often: sound, never a false "never".
    """
    if not truth(condition).satisfiable:
        return False
    if any(truth(c).valid for c in earlier):
        return False
    sensors = set(sensors_of(condition))
    if len(sensors) > EXACT_SENSORS:
        return True
    used = []
    for c in earlier:
        union = sensors | sensors_of(c)
        if len(union) <= EXACT_SENSORS:
            sensors = union
            used.append(c)
    axes = tuple(sorted(sensors))
    table = truth_table(condition, axes)
    for c in used:
        table = np.logical_and(table, np.logical_not(truth_table(c, axes)))
    return bool(table.any())


# The analysis of an automaton ------------------------------------------------------------------


@dataclass(frozen=True)
class Analysis:
    """Which parts of an automaton can influence its behaviour.

    Attributes:
        dead: (state id, transition position) -> why that transition never fires.
        active: ids of the states reachable from q0 along transitions that can fire.
        reachable: ids of the states reachable along any transition (the paper's §4 notion).
    """

    dead: dict[tuple[int, int], Reason]
    active: frozenset[int]
    reachable: frozenset[int]

    def is_dead(self, state: int, position: int) -> bool:
        """Whether the transition at ``position`` of state ``state`` can never fire."""
        return (state, position) in self.dead


def analyze(automaton: Automaton) -> Analysis:
    """Find the transitions that never fire and the states that can never be active."""
    dead: dict[tuple[int, int], Reason] = {}
    for state in automaton.states:
        earlier: list[Condition] = []
        for k, t in enumerate(state.transitions):
            if not truth(t.cond).satisfiable:
                dead[(state.id, k)] = Reason.UNSATISFIABLE
            elif not can_fire(t.cond, tuple(earlier)):
                dead[(state.id, k)] = Reason.SHADOWED
            earlier.append(t.cond)
    active: set[int] = set()
    if automaton.initial is not None:
        active.add(automaton.initial)
        todo = [automaton.initial]
        while todo:
            state = automaton.state(todo.pop())
            for k, t in enumerate(state.transitions):
                if (state.id, k) not in dead and t.to not in active:
                    active.add(t.to)
                    todo.append(t.to)
    return Analysis(dead, frozenset(active), frozenset(automaton.reachable()))


# Simplification --------------------------------------------------------------------------------


def fold(condition: Condition) -> Condition:
    """An equivalent condition with constant parts folded.

    Every subterm proven always true becomes ``true`` and every subterm proven unsatisfiable
    becomes ``false`` (exact over <= 3 sensors, see :func:`truth`), then ``(c AND true)`` -> c,
    ``(c AND false)`` -> false, ``(c OR true)`` -> true, ``(c OR false)`` -> c.
    """
    if isinstance(condition, Const):
        return condition
    known = truth(condition)
    if known.valid:
        return TRUE
    if not known.satisfiable:
        return FALSE
    if isinstance(condition, Compare):
        return condition
    assert isinstance(condition, And | Or)
    left, right = fold(condition.left), fold(condition.right)
    if isinstance(condition, And):
        if left is TRUE:
            return right
        if right is TRUE:
            return left
        if left is FALSE or right is FALSE:
            return FALSE
        return condition if (left, right) == (condition.left, condition.right) else And(left, right)
    if left is FALSE:
        return right
    if right is FALSE:
        return left
    if left is TRUE or right is TRUE:
        return TRUE
    return condition if (left, right) == (condition.left, condition.right) else Or(left, right)


def simplify(automaton: Automaton) -> Automaton:
    """The equivalent smaller automaton: same ``step`` from every state it keeps.

    Conditions are folded (:func:`fold`); transitions that never fire are dropped, and so are
    redundant ones (see :func:`_drop_redundant`: wherever they fire, the transitions after them,
    or the implicit transition to q0, lead to the same state); states that cannot become active
    are removed. State ids, the order of states and of the kept transitions are unchanged, so the
    result reads like the original with the dead parts gone.
    """
    if automaton.initial is None:
        return automaton
    analysis = analyze(automaton)
    states = []
    for state in automaton.states:
        if state.id not in analysis.active:
            continue
        kept = [
            Transition(fold(t.cond), t.to)
            for k, t in enumerate(state.transitions)
            if not analysis.is_dead(state.id, k)
        ]
        cut = next((i for i, t in enumerate(kept) if t.cond is TRUE), None)
        if cut is not None:
            kept = kept[: cut + 1]
        states.append(
            State(state.id, state.op, state.par, _drop_redundant(kept, automaton.initial))
        )
    # Dropping transitions can leave further states unreachable.
    simplified = Automaton(states, automaton.initial)
    keep = simplified.reachable()
    if len(keep) == len(states):
        return simplified
    return Automaton([s for s in states if s.id in keep], automaton.initial)


def _drop_redundant(transitions: list[Transition], initial: int) -> list[Transition]:
    """Remove transitions whose removal changes no step, from the last one to the first.

    Transition k is redundant if, for every sensor vector on which it fires, the transitions
    after it (or, when none holds, the implicit transition to q0) lead to its own target. Decided
    exactly when the state's conditions read at most three sensors together; otherwise only the
    cases that need no tables: a last transition going to q0, or one followed by an always-true
    transition to the same target.
    """
    kept = list(transitions)
    k = len(kept) - 1
    while k >= 0:
        if _redundant(kept, k, initial):
            del kept[k]
        k -= 1
    return kept


def _redundant(transitions: list[Transition], k: int, initial: int) -> bool:
    target = transitions[k].to
    after = transitions[k + 1 :]
    if not after:
        return target == initial
    if truth(after[0].cond).valid:
        return after[0].to == target
    sensors: frozenset[int] = frozenset()
    for t in transitions:
        sensors |= sensors_of(t.cond)
    if len(sensors) > EXACT_SENSORS:
        return False
    axes = tuple(sorted(sensors))
    shape = (MAX_NUMBER + 1,) * max(1, len(axes))
    fires = np.broadcast_to(truth_table(transitions[k].cond, axes), shape)
    for t in transitions[:k]:
        fires = fires & ~np.broadcast_to(truth_table(t.cond, axes), shape)
    # Where transition k fires, what the list without it would do: the first later transition
    # that holds, else q0. Built from the last transition backwards.
    outcome = np.full(shape, initial, dtype=np.int16)
    for t in reversed(after):
        outcome = np.where(truth_table(t.cond, axes), np.int16(t.to), outcome)
    return bool(np.all(outcome[fires] == target))


# Renderings ------------------------------------------------------------------------------------


def short_text(condition: Condition) -> str:
    """The condition's canonical text with ``true`` and ``false`` written t and f (Fig. 16)."""
    if isinstance(condition, Const):
        return "t" if condition.value else "f"
    if isinstance(condition, And | Or):
        keyword = "AND" if isinstance(condition, And) else "OR"
        return f"({short_text(condition.left)} {keyword} {short_text(condition.right)})"
    return str(condition)


def _edges(automaton: Automaton) -> Iterator[tuple[State, int, Transition]]:
    for state in automaton.states:
        for k, t in enumerate(state.transitions):
            yield state, k, t


def render_text(automaton: Automaton, analysis: Analysis | None = None) -> str:
    """A terminal rendering: one line per state and per transition, inactive parts marked.

    The initial state carries ``*``; transitions are numbered in their (significant) order.
    """
    if not automaton.states:
        return "(empty automaton)"
    analysis = analysis or analyze(automaton)
    lines = []
    for state in automaton.states:
        mark = "*" if state.id == automaton.initial else " "
        note = (
            ""
            if state.id in analysis.active
            else ("   [unreachable]" if state.id not in analysis.reachable else "   [inactive]")
        )
        lines.append(f"{mark}{state.id} {state.op.value} {state.par}{note}")
        for k, t in enumerate(state.transitions):
            reason = analysis.dead.get((state.id, k))
            tail = f"   [never fires: {reason.value}]" if reason else ""
            lines.append(f"    {k + 1}. {short_text(t.cond)} -> {t.to}{tail}")
    return "\n".join(lines)


def _dot_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def render_dot(automaton: Automaton, analysis: Analysis | None = None) -> str:
    """Graphviz DOT: states as circles labelled "id: Cmd par", the initial state marked by an
    entry arrow from a point (a MARB has no accepting states, so no double circle), transitions
    labelled "k: condition"; inactive states and transitions that never fire drawn gray."""
    analysis = analysis or analyze(automaton)
    lines = [
        "digraph marb {",
        "  rankdir=LR;",
        '  node [shape=circle, fontname="Helvetica", fontsize=11];',
        '  edge [fontname="Helvetica", fontsize=10];',
    ]
    if automaton.initial is not None:
        lines.append('  start [shape=point, width=0.08, label=""];')
        lines.append(f"  start -> q{automaton.initial};")
    for state in automaton.states:
        attributes = [f"label={_dot_string(f'{state.id}: {state.op.value} {state.par}')}"]
        if state.id not in analysis.active:
            attributes += [f'color="{GRAY}"', f'fontcolor="{GRAY}"']
        lines.append(f"  q{state.id} [{', '.join(attributes)}];")
    for state, k, t in _edges(automaton):
        attributes = [f"label={_dot_string(f'{k + 1}: {short_text(t.cond)}')}"]
        if analysis.is_dead(state.id, k) or state.id not in analysis.active:
            attributes += [f'color="{GRAY}"', f'fontcolor="{GRAY}"', "style=dashed"]
        lines.append(f"  q{state.id} -> q{t.to} [{', '.join(attributes)}];")
    lines.append("}")
    return "\n".join(lines) + "\n"


def _mermaid_text(text: str) -> str:
    # Mermaid reads < > as HTML inside labels and " ends the label: use its entity codes.
    return (
        text.replace("#", "#35;").replace('"', "#quot;").replace("<", "#lt;").replace(">", "#gt;")
    )


def render_mermaid(automaton: Automaton, analysis: Analysis | None = None) -> str:
    """A Mermaid flowchart with the same content as :func:`render_dot`.

    Mermaid's state diagrams cannot colour single transitions, so this is a flowchart: states are
    round nodes, the initial one has an incoming arrow from a small start node (no double circle:
    a MARB has no accepting states), inactive states get the class ``inactive`` and dead
    transitions a gray dashed ``linkStyle``.
    """
    analysis = analysis or analyze(automaton)
    lines = ["flowchart LR"]
    links = 0
    gray_links = []
    if automaton.initial is not None:
        lines.append(f'  start((" ")) --> q{automaton.initial}')
        links += 1
    for state in automaton.states:
        label = _mermaid_text(f"{state.id}: {state.op.value} {state.par}")
        lines.append(f'  q{state.id}(("{label}"))')
    for state, k, t in _edges(automaton):
        label = _mermaid_text(f"{k + 1}: {short_text(t.cond)}")
        lines.append(f'  q{state.id} -->|"{label}"| q{t.to}')
        if analysis.is_dead(state.id, k) or state.id not in analysis.active:
            gray_links.append(links)
        links += 1
    inactive = [f"q{s.id}" for s in automaton.states if s.id not in analysis.active]
    if inactive:
        lines.append(f"  classDef inactive fill:#f2f2f2,stroke:{GRAY},color:{GRAY}")
        lines.append(f"  class {','.join(inactive)} inactive")
    if gray_links:
        lines.append(
            f"  linkStyle {','.join(map(str, gray_links))} "
            f"stroke:{GRAY},color:{GRAY},stroke-dasharray:4 3"
        )
    return "\n".join(lines) + "\n"


def render_image(dot: str, fmt: str) -> bytes:
    """Lay out DOT text with Graphviz's ``dot`` and return the image.

    Args:
        dot: the graph, e.g. from :func:`render_dot`.
        fmt: "svg" or "png".

    Raises:
        GraphvizNotFoundError: ``dot`` is not on PATH.
        GraphvizError: ``dot`` failed.
        ValueError: another format.
    """
    if fmt not in ("svg", "png"):
        raise ValueError(f"format: expected 'svg' or 'png', got {fmt!r}")
    program = shutil.which("dot")
    if program is None:
        raise GraphvizNotFoundError(GRAPHVIZ_HINT)
    done = subprocess.run(
        [program, f"-T{fmt}"],
        input=dot.encode("utf-8"),
        capture_output=True,
        check=False,
        timeout=60,
    )
    if done.returncode != 0:
        message = done.stderr.decode("utf-8", "replace").strip()
        raise GraphvizError(f"{program} -T{fmt} failed (exit {done.returncode}): {message}")
    return done.stdout

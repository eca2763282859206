"""Looking at an automaton: which parts can act, renderings (text, DOT, Mermaid, images), simplify.

As in the paper's Fig. 16, parts that cannot influence behaviour are painted gray:

- a transition *never fires* when no sensor vector makes its condition true while all earlier
  conditions of its state are false: its condition is unsatisfiable, or earlier transitions
  (an always-true one, or several together) cover every vector that satisfies it;
- a state is *inactive* when it cannot be reached from q0 along transitions that can fire.

The paper's own reachability (docs/spec.md §2, any transition whatever its condition) is
:meth:`Automaton.reachable`; inactive states are a superset of the states it leaves out.

Satisfiability is decided exactly for conditions over at most three distinct sensors by
evaluating the condition on every vector of those sensors (256^3 at most, with numpy
broadcasting, so a comparison against a number costs 256 values and only AND/OR nodes that mix
three sensors cost the full grid). Over more sensors the answer is sound but incomplete: a part is
called unsatisfiable (or always true) only when that follows from parts over at most three
sensors, so a satisfiable condition is never painted gray.
"""

from __future__ import annotations

import io
import shutil
import subprocess
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from enum import StrEnum
from functools import lru_cache
from typing import TYPE_CHECKING, Any, Final

import numpy as np

from marbctl.errors import MarbctlError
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

if TYPE_CHECKING:
    from matplotlib.figure import Figure

#: Conditions over at most this many distinct sensors are decided exactly.
EXACT_SENSORS: Final = 3

_VALUES: Final = np.arange(MAX_NUMBER + 1, dtype=np.int16)

GRAY: Final = "#9e9e9e"


class GraphvizError(MarbctlError, RuntimeError):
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
    ``(c AND false)`` -> false, ``(c OR true)`` -> true, ``(c OR false)`` -> c. A node rebuilt
    from folded parts is asked again, since it may now read few enough sensors to be decided
    exactly, so that folding a folded condition changes nothing.
    """
    if isinstance(condition, Const):
        return condition
    constant = _constant(condition)
    if constant is not None:
        return constant
    if isinstance(condition, Compare):
        return condition
    assert isinstance(condition, And | Or)
    left, right = fold(condition.left), fold(condition.right)
    conjunction = isinstance(condition, And)
    # (c AND true) = c and (c AND false) = false; (c OR false) = c and (c OR true) = true.
    neutral, absorbing = (TRUE, FALSE) if conjunction else (FALSE, TRUE)
    if left is neutral:
        return right
    if right is neutral:
        return left
    if left is absorbing or right is absorbing:
        return absorbing
    if (left, right) == (condition.left, condition.right):
        return condition
    rebuilt = And(left, right) if conjunction else Or(left, right)
    constant = _constant(rebuilt)
    return rebuilt if constant is None else constant


def _constant(condition: Condition) -> Const | None:
    """``true`` or ``false`` if the condition is proven to be always that, else None."""
    known = truth(condition)
    if known.valid:
        return TRUE
    if not known.satisfiable:
        return FALSE
    return None


def simplify(automaton: Automaton) -> Automaton:
    """The equivalent smaller automaton: same ``step`` from every state it keeps.

    Conditions are folded (:func:`fold`); transitions that never fire are dropped, and so are
    redundant ones (see :func:`_drop_redundant`: wherever they fire, the transitions after them,
    or the implicit transition to q0, lead to the same state); states that cannot become active
    are removed. State ids, the order of states and of the kept transitions are unchanged, so the
    result reads like the original with the dead parts gone.
    """
    initial = automaton.initial
    if initial is None:
        return automaton
    # Folded first: a folded condition may read fewer sensors, so that the analysis decides
    # exactly what it could only bound before.
    automaton = Automaton(
        [
            State(s.id, s.op, s.par, [Transition(fold(t.cond), t.to) for t in s.transitions])
            for s in automaton.states
        ],
        initial,
    )
    analysis = analyze(automaton)
    states = []
    for state in automaton.states:
        if state.id not in analysis.active:
            continue
        kept = [t for k, t in enumerate(state.transitions) if not analysis.is_dead(state.id, k)]
        cut = next((i for i, t in enumerate(kept) if t.cond is TRUE), None)
        if cut is not None:
            kept = kept[: cut + 1]
        states.append(State(state.id, state.op, state.par, _drop_redundant(kept, initial)))
    # Dropping transitions can leave further states unreachable.
    simplified = Automaton(states, initial)
    keep = simplified.reachable()
    if len(keep) == len(states):
        return simplified
    return Automaton([s for s in states if s.id in keep], initial)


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


def graphviz_program() -> str | None:
    """The path of Graphviz's ``dot``, or None when it is not on PATH."""
    return shutil.which("dot")


def render_image(automaton: Automaton, fmt: str, title: str = "") -> bytes:
    """The automaton as an SVG or PNG image, gray parts as in :func:`render_dot`.

    Laid out by Graphviz's ``dot`` when it is on PATH (the better layout: it routes edges
    around nodes and places labels without overlap), else drawn with matplotlib
    (:func:`automaton_figure`), so a machine without Graphviz still gets a picture.

    Args:
        automaton: the automaton.
        fmt: "svg" or "png".
        title: a line above the graph (matplotlib only; Graphviz draws no title).

    Raises:
        GraphvizError: ``dot`` failed.
        ValueError: another format.
    """
    if fmt not in ("svg", "png"):
        raise ValueError(f"format: expected 'svg' or 'png', got {fmt!r}")
    program = graphviz_program()
    if program is None:
        return _matplotlib_image(automaton_figure(automaton, title=title), fmt)
    done = subprocess.run(
        [program, f"-T{fmt}"],
        input=render_dot(automaton).encode("utf-8"),
        capture_output=True,
        check=False,
        timeout=60,
    )
    if done.returncode != 0:
        message = done.stderr.decode("utf-8", "replace").strip()
        raise GraphvizError(f"{program} -T{fmt} failed (exit {done.returncode}): {message}")
    return done.stdout


# Drawing without Graphviz ----------------------------------------------------------------------

#: Layout in inches (the drawing's data unit): node radius, gap between rows of a layer, least
#: gap between layers, and the width of one character of an edge label at _EDGE_FONT points.
_RADIUS: Final = 0.5
_ROW_GAP: Final = 1.7
_LAYER_GAP: Final = 2.2
_EDGE_FONT: Final = 7.5
_CHAR_WIDTH: Final = 0.56 * _EDGE_FONT / 72


def layers(automaton: Automaton) -> dict[int, tuple[int, int]]:
    """A layered layout: each state's (layer, row), left to right from q0.

    A state's layer is its distance from q0 along transitions (breadth first, in the order of the
    states' transition lists), as Graphviz's ``rankdir=LR`` roughly does; the states q0 does
    not reach start one layer after the last of those it reaches, in the automaton's order, each
    with the states it reaches behind it, a layer holding no more of them than the tallest layer
    q0 reaches (three at least). Rows number the states of a layer in the order they were
    found.
    """
    layer_of: dict[int, int] = {}

    def place(root: int, layer: int) -> None:
        layer_of[root] = layer
        queue = [root]
        while queue:
            state = automaton.state(queue.pop(0))
            for t in state.transitions:
                if t.to not in layer_of:
                    layer_of[t.to] = layer_of[state.id] + 1
                    queue.append(t.to)

    if automaton.initial is not None:
        place(automaton.initial, 0)
    unreached = max(layer_of.values(), default=-1) + 1
    # Unreached states fill columns no taller than the reached part (three at least), so a dozen
    # of them make a block beside the graph rather than a tower.
    tallest = max([*Counter(layer_of.values()).values(), 3])
    for state in automaton.states:
        if state.id not in layer_of:
            counts = Counter(layer_of.values())
            layer = unreached
            while counts[layer] >= tallest:
                layer += 1
            place(state.id, layer)
    rows: dict[int, int] = {}
    placed: dict[int, tuple[int, int]] = {}
    for state_id, layer in layer_of.items():
        placed[state_id] = (layer, rows.get(layer, 0))
        rows[layer] = rows.get(layer, 0) + 1
    return placed


def automaton_figure(
    automaton: Automaton, analysis: Analysis | None = None, title: str = ""
) -> Figure:
    """The automaton drawn with matplotlib in a layered layout (:func:`layers`).

    States are circles labelled "id" over "Command par", transitions arrows labelled
    "k: condition", the initial state has an entry arrow; inactive states and transitions that
    never fire (or leave an inactive state) are gray, the transitions dashed, as in
    :func:`render_dot` and the paper's Fig. 16. One data unit is one inch.
    """
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle, FancyArrowPatch
    from matplotlib.path import Path as MplPath

    analysis = analysis or analyze(automaton)
    placed = layers(automaton)
    figure = Figure()
    axes = figure.add_axes((0.0, 0.0, 1.0, 1.0))
    axes.set_axis_off()
    axes.set_aspect("equal")
    if not automaton.states:
        axes.text(0.5, 0.5, "(empty automaton)", ha="center", va="center")
        figure.set_size_inches(3, 1)
        return figure
    # A layer is as far from the next as its longest label needs; rows are centred on y = 0.
    label_width: dict[int, float] = {}
    for state, k, t in _edges(automaton):
        layer = placed[state.id][0]
        width = _CHAR_WIDTH * len(f"{k + 1}: {short_text(t.cond)}")
        label_width[layer] = max(label_width.get(layer, 0.0), width)
    n_layers = max(layer for layer, _ in placed.values()) + 1
    xs = [0.0]
    for layer in range(n_layers - 1):
        xs.append(xs[-1] + max(_LAYER_GAP, label_width.get(layer, 0.0) + 2 * _RADIUS + 0.4))
    rows = {
        layer: 1 + max(r for l_, r in placed.values() if l_ == layer) for layer in range(n_layers)
    }
    position = {
        state_id: (xs[layer], ((rows[layer] - 1) / 2 - row) * _ROW_GAP)
        for state_id, (layer, row) in placed.items()
    }
    circles = {}
    for state in automaton.states:
        colour = "black" if state.id in analysis.active else GRAY
        circle = Circle(
            position[state.id],
            _RADIUS,
            facecolor="white",
            edgecolor=colour,
            linewidth=1.2,
            zorder=2,
        )
        axes.add_patch(circle)
        circles[state.id] = circle
        axes.text(
            *position[state.id],
            f"{state.id}\n{state.op.value} {state.par}",
            ha="center",
            va="center",
            fontsize=8.5,
            color=colour,
            zorder=3,
        )
    if automaton.initial is not None:
        x, y = position[automaton.initial]
        axes.add_patch(
            FancyArrowPatch(
                (x - _RADIUS - 0.6, y),
                (x - _RADIUS, y),
                arrowstyle="-|>",
                mutation_scale=12,
                color="black",
                shrinkA=0,
                shrinkB=0,
            )
        )
        axes.plot([x - _RADIUS - 0.6], [y], marker="o", markersize=3, color="black")
    pairs: dict[frozenset[int], int] = {}
    loops: dict[int, int] = {}
    # Boxes (left, bottom, right, top) that labels must not cover: the states, then each label.
    taken = [(x - _RADIUS, y - _RADIUS, x + _RADIUS, y + _RADIUS) for x, y in position.values()]
    bends: list[tuple[float, float]] = []
    for state, k, t in _edges(automaton):
        gray = analysis.is_dead(state.id, k) or state.id not in analysis.active
        colour = GRAY if gray else "black"
        linestyle: Any = (0, (4, 3)) if gray else "-"
        label = f"{k + 1}: {short_text(t.cond)}"
        width, height = _CHAR_WIDTH * len(label) + 0.08, 0.2
        (x0, y0), (x1, y1) = position[state.id], position[t.to]
        if t.to == state.id:
            # Self-loops alternate above and below the state, each further one larger.
            j = loops.get(state.id, 0)
            loops[state.id] = j + 1
            side = 1 if j % 2 == 0 else -1
            reach = _RADIUS * (1.4 + 0.7 * (j // 2))
            rim = y0 + side * 0.93 * _RADIUS
            far = y0 + side * (_RADIUS + reach)
            path = MplPath(
                [
                    (x0 - 0.35 * _RADIUS, rim),
                    (x0 - 1.1 * _RADIUS, far),
                    (x0 + 1.1 * _RADIUS, far),
                    (x0 + 0.35 * _RADIUS, rim),
                ],
                [MplPath.MOVETO, MplPath.CURVE4, MplPath.CURVE4, MplPath.CURVE4],
            )
            arrow = FancyArrowPatch(path=path, shrinkA=0, shrinkB=0)
            top = y0 + side * (_RADIUS + 0.75 * reach)
            centre = (x0, top + side * height / 2)
        else:
            # Parallel and opposite edges bend apart; edges that go back or skip layers bend more
            # so they pass beside the states in between rather than through them.
            pair = frozenset((state.id, t.to))
            j = pairs.get(pair, 0)
            pairs[pair] = j + 1
            forward = placed[t.to][0] == placed[state.id][0] + 1
            rad = (0.12 if forward else 0.3) + 0.18 * j
            arrow = FancyArrowPatch(
                (x0, y0),
                (x1, y1),
                connectionstyle=f"arc3,rad={rad}",
                patchA=circles[state.id],
                patchB=circles[t.to],
            )
            # matplotlib's arc3 is the quadratic Bezier curve whose control point is the chord's
            # middle moved by rad times the chord turned clockwise; the label goes on the curve
            # where it covers no state and no other label, the middle if it can.
            control = ((x0 + x1) / 2 + rad * (y1 - y0), (y0 + y1) / 2 - rad * (x1 - x0))
            bends.append(_bezier((x0, y0), control, (x1, y1), 0.5))
            centre = _free_spot(
                [_bezier((x0, y0), control, (x1, y1), u) for u in _LABEL_SPOTS],
                width,
                height,
                taken,
            )
        arrow.set(
            arrowstyle="-|>",
            mutation_scale=11,
            color=colour,
            linewidth=1.0,
            linestyle=linestyle,
            zorder=1,
        )
        axes.add_patch(arrow)
        taken.append(_box(centre, width, height))
        axes.text(
            *centre,
            label,
            ha="center",
            va="center",
            fontsize=_EDGE_FONT,
            color=colour,
            zorder=4,
            bbox={"boxstyle": "round,pad=0.15", "facecolor": "white", "edgecolor": "none"},
        )
    # The drawing spans every state, label and the farthest point of every bent edge.
    margin = 0.3
    left = min([b[0] for b in taken] + [x for x, _ in bends]) - margin - 0.6
    right = max([b[2] for b in taken] + [x for x, _ in bends]) + margin
    bottom = min([b[1] for b in taken] + [y for _, y in bends]) - margin
    top = max([b[3] for b in taken] + [y for _, y in bends]) + margin
    axes.set_xlim(left, right)
    axes.set_ylim(bottom, top)
    figure.set_size_inches(right - left, top - bottom)
    notes = []
    if title:
        notes.append(title)
    if len(analysis.active) < len(automaton.states) or analysis.dead:
        notes.append("gray: inactive states and transitions that never fire")
    if notes:
        axes.set_title("\n".join(notes), fontsize=9, loc="left")
    return figure


#: Where along an edge (0 at its source, 1 at its target) its label may go, in order of preference.
_LABEL_SPOTS: Final = (0.5, 0.4, 0.6, 0.3, 0.7, 0.22, 0.78)


def _bezier(
    a: tuple[float, float], c: tuple[float, float], b: tuple[float, float], u: float
) -> tuple[float, float]:
    return (
        (1 - u) ** 2 * a[0] + 2 * (1 - u) * u * c[0] + u**2 * b[0],
        (1 - u) ** 2 * a[1] + 2 * (1 - u) * u * c[1] + u**2 * b[1],
    )


def _box(
    centre: tuple[float, float], width: float, height: float
) -> tuple[float, float, float, float]:
    return (
        centre[0] - width / 2,
        centre[1] - height / 2,
        centre[0] + width / 2,
        centre[1] + height / 2,
    )


def _free_spot(
    spots: list[tuple[float, float]],
    width: float,
    height: float,
    taken: list[tuple[float, float, float, float]],
) -> tuple[float, float]:
    """The first spot where a label of that size overlaps nothing taken, else the least covered."""

    def covered(spot: tuple[float, float]) -> float:
        left, bottom, right, top = _box(spot, width, height)
        return sum(
            max(0.0, min(right, r) - max(left, l_)) * max(0.0, min(top, t) - max(bottom, b))
            for l_, b, r, t in taken
        )

    areas = [covered(spot) for spot in spots]
    return spots[min(range(len(spots)), key=lambda i: (areas[i] > 0, areas[i] if areas[i] else i))]


def _matplotlib_image(figure: Figure, fmt: str) -> bytes:
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(figure)
    buffer = io.BytesIO()
    # A fixed date and salt keep the SVG byte-stable, as the report's figures are.
    with matplotlib.rc_context({"svg.hashsalt": "marbctl"}):
        figure.savefig(
            buffer,
            format=fmt,
            dpi=120,
            bbox_inches="tight",
            metadata={"Date": None} if fmt == "svg" else {},
        )
    return buffer.getvalue()

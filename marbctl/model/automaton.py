"""The Moore automaton for robot behaviour (MARB, docs/spec.md §2): states, transitions, files.

Automata are immutable values. A genome change builds a new automaton that shares every state,
transition and condition it did not touch; an unchanged genome stays the very same object, so
whatever was derived from it (the engine's compiled arrays in :attr:`Automaton.derived`, the
operators' own indexes) stays valid and is not recomputed.
"""

from __future__ import annotations

import json
from bisect import bisect_right
from collections.abc import Iterable, Sequence
from enum import StrEnum
from itertools import accumulate
from typing import Any, Final, NoReturn

from marbctl.errors import MarbctlError
from marbctl.model.condition import (
    MAX_NUMBER,
    MIN_NUMBER,
    Condition,
    ConditionSyntaxError,
    parse_condition,
    slot_setter,
)

__all__ = [
    "COMMANDS",
    "EMPTY",
    "Automaton",
    "AutomatonError",
    "Command",
    "State",
    "Transition",
    "automaton_json_schema",
]

MAX_STATES: Final = MAX_NUMBER - MIN_NUMBER + 1
"""State ids lie in 1..255, so an automaton has at most 255 states."""


class Command(StrEnum):
    """A state's command; compares equal to its name (``Command.Move == "Move"``)."""

    Move = "Move"
    TurnLeft = "TurnLeft"
    TurnRight = "TurnRight"
    Stop = "Stop"
    Idle = "Idle"


COMMANDS: Final = tuple(Command)
"""The five commands in declaration order (what a uniformly random command is drawn from)."""

_new = object.__new__
_setter = slot_setter


class AutomatonError(MarbctlError, ValueError):
    """An invalid automaton: the message names the state (when there is one) and the problem."""

    def __init__(self, message: str, state: int | None = None) -> None:
        self.state = state
        super().__init__(message)


class _Frozen:
    __slots__ = ()

    def __setattr__(self, name: str, value: object) -> NoReturn:
        raise AttributeError(f"{type(self).__name__} is immutable")

    def __delattr__(self, name: str) -> NoReturn:
        raise AttributeError(f"{type(self).__name__} is immutable")


def _is_id(value: object) -> bool:
    return type(value) is int and MIN_NUMBER <= value <= MAX_NUMBER


class Transition(_Frozen):
    """An outgoing transition: go to state ``to`` when ``cond`` holds."""

    __slots__ = ("cond", "to")
    cond: Condition
    to: int

    def __init__(self, cond: Condition, to: int) -> None:
        if not isinstance(cond, Condition):
            raise TypeError(f"a transition's cond must be a Condition, not {cond!r}")
        if not _is_id(to):
            raise ValueError(f"a transition's target must be a state id in 1..255, not {to!r}")
        _set_cond(self, cond)
        _set_to(self, to)

    def __eq__(self, other: object) -> bool:
        return self is other or (
            type(other) is Transition and self.to == other.to and self.cond == other.cond
        )

    def __hash__(self) -> int:
        return hash((self.cond, self.to))

    def __reduce__(self) -> tuple[type[Transition], tuple[Condition, int]]:
        return (Transition, (self.cond, self.to))

    def __repr__(self) -> str:
        return f"Transition({self.cond!r}, {self.to})"


_set_cond = _setter(Transition, "cond")
_set_to = _setter(Transition, "to")


def new_transition(cond: Condition, to: int) -> Transition:
    """Build a transition without checking its arguments (for operators that keep them valid)."""
    t = _new(Transition)
    _set_cond(t, cond)
    _set_to(t, to)
    return t


class State(_Frozen):
    """A state: its unique id (1..255), its operation (op, par) and its ordered transitions."""

    __slots__ = ("id", "op", "par", "transitions", "_targets", "_keyed")
    id: int
    op: Command
    par: int
    transitions: tuple[Transition, ...]
    _targets: tuple[int, ...] | None
    _keyed: dict[int, Transition] | None

    def __init__(
        self, id: int, op: Command | str, par: int, transitions: Iterable[Transition] = ()
    ) -> None:
        if not _is_id(id):
            raise ValueError(f"a state id must be an int in 1..255, not {id!r}")
        try:
            command = Command(op)
        except ValueError:
            raise ValueError(f"state {id}: unknown command {op!r}") from None
        if not _is_id(par):
            raise ValueError(f"state {id}: par must be an int in 1..255, not {par!r}")
        transitions = tuple(transitions)
        for t in transitions:
            if type(t) is not Transition:
                raise TypeError(f"state {id}: transitions must be Transition objects, not {t!r}")
        _init_state(self, id, command, par, transitions)

    def __eq__(self, other: object) -> bool:
        return self is other or (
            type(other) is State
            and self.id == other.id
            and self.op is other.op
            and self.par == other.par
            and self.transitions == other.transitions
        )

    def __hash__(self) -> int:
        return hash((self.id, self.op, self.par, self.transitions))

    def __reduce__(self) -> tuple[type[State], tuple[int, Command, int, tuple[Transition, ...]]]:
        return (State, (self.id, self.op, self.par, self.transitions))

    def __repr__(self) -> str:
        return f"State({self.id}, Command.{self.op.name}, {self.par}, {self.transitions!r})"


_set_sid = _setter(State, "id")
_set_sop = _setter(State, "op")
_set_spar = _setter(State, "par")
_set_strans = _setter(State, "transitions")
_set_targets = _setter(State, "_targets")
_set_keyed = _setter(State, "_keyed")


def _init_state(
    s: State, id: int, op: Command, par: int, transitions: tuple[Transition, ...]
) -> None:
    _set_sid(s, id)
    _set_sop(s, op)
    _set_spar(s, par)
    _set_strans(s, transitions)
    _set_targets(s, None)
    _set_keyed(s, None)


def targets(s: State) -> tuple[int, ...]:
    """The targets of a state's transitions in order; cached on the state."""
    t = s._targets
    if t is None:
        t = tuple(tr.to for tr in s.transitions)
        _set_targets(s, t)
    return t


def keyed_transitions(s: State) -> dict[int, Transition]:
    """A state's transitions keyed by target id + 256 * k for the k-th one to that target.

    How Cross matches parallel transitions (docs/spec.md §6); cached on the state.
    """
    keyed = s._keyed
    if keyed is None:
        keyed = {}
        for t in s.transitions:
            key = t.to
            while key in keyed:
                key += 256
            keyed[key] = t
        _set_keyed(s, keyed)
    return keyed


def new_state(id: int, op: Command, par: int, transitions: tuple[Transition, ...]) -> State:
    """Build a state without checking its arguments (for operators that keep them valid)."""
    s = _new(State)
    _init_state(s, id, op, par, transitions)
    return s


class Automaton(_Frozen):
    """A MARB: states in creation order and the initial state's id (None iff there are no states).

    Equality and hashing consider ``states`` and ``initial`` only. Build one with
    ``Automaton(states, initial)`` (checked) or :meth:`from_json`.
    """

    __slots__ = ("states", "initial", "_derived", "_shape", "_index", "_edit")
    states: tuple[State, ...]
    initial: int | None
    _derived: dict[str, Any] | None
    _shape: Shape | None
    _index: dict[str, Any] | None
    _edit: tuple[Automaton, int] | None

    def __init__(self, states: Iterable[State] = (), initial: int | None = None) -> None:
        states = tuple(states)
        for s in states:
            if type(s) is not State:
                raise TypeError(f"states must be State objects, not {s!r}")
        _check(states, initial)
        _init_automaton(self, states, initial)

    # Values ------------------------------------------------------------------------------------

    def __eq__(self, other: object) -> bool:
        return self is other or (
            type(other) is Automaton
            and self.initial == other.initial
            and self.states == other.states
        )

    def __hash__(self) -> int:
        return hash((self.initial, self.states))

    def __reduce__(self) -> tuple[type[Automaton], tuple[tuple[State, ...], int | None]]:
        return (Automaton, (self.states, self.initial))

    def __repr__(self) -> str:
        return f"Automaton.from_json({json.dumps(self.to_json())!r})"

    @property
    def derived(self) -> dict[str, Any]:
        """A dict private to this object for values computed from it (e.g. compiled arrays).

        It is created on first access, is not part of equality, hashing or JSON, and lives as long
        as the automaton: since automata never change, anything stored here stays valid.
        """
        d = self._derived
        if d is None:
            d = {}
            _set_derived(self, d)
        return d

    # Queries -----------------------------------------------------------------------------------

    def state(self, id: int) -> State:
        """The state with this id.

        Raises:
            KeyError: no state has this id.
        """
        try:
            return self.states[positions(self)[id]]
        except KeyError:
            raise KeyError(f"no state with id {id!r}") from None

    def __contains__(self, id: object) -> bool:
        return id in positions(self)

    @property
    def ids(self) -> tuple[int, ...]:
        """The state ids in creation order."""
        return tuple(s.id for s in self.states)

    @property
    def n_transitions(self) -> int:
        """The number of transitions of all states."""
        return transition_starts(self)[-1]

    def step(self, state_id: int, sensors: Sequence[int]) -> int | None:
        """One step of the transition function δ (docs/spec.md §2).

        Args:
            state_id: the current state's id.
            sensors: the seven sensor values h1..h7 (0..255).

        Returns:
            The target of the first transition, in insertion order, whose condition holds; the
            initial state's id if none holds; None for the empty automaton.

        Raises:
            KeyError: the automaton has states but none with this id.
        """
        if not self.states:
            return None
        for t in self.state(state_id).transitions:
            if t.cond.evaluate(sensors):
                return t.to
        return self.initial

    def reachable(self) -> set[int]:
        """The ids of the states reachable from q0 along transitions, whatever their conditions."""
        if self.initial is None:
            return set()
        seen = {self.initial}
        todo = [self.initial]
        while todo:
            for t in self.state(todo.pop()).transitions:
                if t.to not in seen:
                    seen.add(t.to)
                    todo.append(t.to)
        return seen

    # Text and JSON -----------------------------------------------------------------------------

    def text(self) -> str:
        """A compact rendering for terminals: one line per state and per transition.

        The initial state is marked with ``*``; transitions are listed in insertion order::

            *1 Move 1
                h2 >= 30 -> 2
             2 TurnRight 1
                h2 < 30 -> 1
        """
        if not self.states:
            return "(empty automaton)"
        lines = []
        for s in self.states:
            mark = "*" if s.id == self.initial else " "
            lines.append(f"{mark}{s.id} {s.op.value} {s.par}")
            lines.extend(f"    {t.cond} -> {t.to}" for t in s.transitions)
        return "\n".join(lines)

    def to_json(self) -> dict[str, Any]:
        """The file format of docs/spec.md §2 (a dict of JSON types; ``json.dumps`` writes it)."""
        return {
            "initial": self.initial,
            "states": [
                {
                    "id": s.id,
                    "op": s.op.value,
                    "par": s.par,
                    "transitions": [{"to": t.to, "cond": str(t.cond)} for t in s.transitions],
                }
                for s in self.states
            ],
        }

    @classmethod
    def from_json(cls, data: str | dict[str, Any]) -> Automaton:
        """Read an automaton from the file format of docs/spec.md §2.

        Args:
            data: the JSON text, or the dict it decodes to.

        Raises:
            AutomatonError: the data is not a valid automaton; the message names the state and
                the problem (duplicate id, missing target, unknown command, par outside 1..255,
                bad condition text, missing initial state, ...).
        """
        if isinstance(data, str):
            try:
                data = json.loads(data)
            except json.JSONDecodeError as e:
                raise AutomatonError(f"not valid JSON: {e}") from None
        return _from_dict(data)


_set_states = _setter(Automaton, "states")
_set_initial = _setter(Automaton, "initial")
_set_derived = _setter(Automaton, "_derived")
_set_shape = _setter(Automaton, "_shape")
_set_index = _setter(Automaton, "_index")
_set_edit = _setter(Automaton, "_edit")


def _init_automaton(
    a: Automaton,
    states: tuple[State, ...],
    initial: int | None,
    shape: Shape | None = None,
    edit: tuple[Automaton, int] | None = None,
) -> None:
    _set_states(a, states)
    _set_initial(a, initial)
    _set_derived(a, None)
    _set_shape(a, shape)
    _set_index(a, None)
    _set_edit(a, edit)


def new_automaton(
    states: tuple[State, ...],
    initial: int | None,
    shape: Shape | None = None,
    edit: tuple[Automaton, int] | None = None,
) -> Automaton:
    """Build an automaton without checking it (for operators that keep automata valid).

    Args:
        states: the states in creation order.
        initial: q0's id, None iff there are no states.
        shape: the result's :class:`Shape` if the caller knows it (e.g. the shape of an automaton
            with the same state ids and transition targets in the same order), to share it.
        edit: ``(source, i)`` if ``states`` are ``source.states`` with only the state at
            position i new (replaced, or appended if i is ``len(source.states)``): what was
            derived from ``source`` can then be derived for the result by that one change (see
            :func:`take_edit`). The mutation operators give it.
    """
    a = _new(Automaton)
    _init_automaton(a, states, initial, shape, edit)
    return a


def take_edit(a: Automaton) -> tuple[Automaton, int] | None:
    """The ``edit`` that :func:`new_automaton` was given for ``a``, once: it is forgotten here,
    so that an automaton holds its source only until a cache has used it (a chain of sources
    would keep a robot's whole lineage alive)."""
    edit = a._edit
    if edit is not None:
        _set_edit(a, None)
    return edit


EMPTY: Final = new_automaton((), None)
"""The empty automaton (no states, no initial state): the genome every robot starts with."""


# Indexes the operators compute lazily. A Shape holds what depends only on the state ids and the
# transition targets (in order): automata that differ only in labels and conditions, such as the
# result of M6-M11 or a Cross child and its topology, share one Shape. The object index holds what
# depends on conditions too.


class Shape:
    """State id -> position, transition offsets and (lazily) incoming counts of an automaton.

    Attributes:
        ids: state id -> position in ``states``.
        starts: ``starts[i]`` is the number of transitions of the states before position i; the
            last entry is the total. The k-th transition overall belongs to the state at
            ``bisect_right(starts, k) - 1``.
        incoming: state id -> number of transitions into it (self-loops included), or None
            until an operator needs it.
    """

    __slots__ = ("ids", "starts", "incoming")

    def __init__(
        self, ids: dict[int, int], starts: list[int], incoming: dict[int, int] | None = None
    ) -> None:
        self.ids = ids
        self.starts = starts
        self.incoming = incoming


def shape(a: Automaton) -> Shape:
    """The automaton's :class:`Shape`, computed on first use."""
    sh = a._shape
    if sh is None:
        states = a.states
        sh = Shape(
            {s.id: i for i, s in enumerate(states)},
            [0, *accumulate(len(s.transitions) for s in states)],
        )
        _set_shape(a, sh)
    return sh


def index(a: Automaton) -> dict[str, Any]:
    """The automaton's own index of condition-dependent facts (filled lazily)."""
    d = a._index
    if d is None:
        d = {}
        _set_index(a, d)
    return d


def positions(a: Automaton) -> dict[int, int]:
    """State id -> position in ``a.states``."""
    return (a._shape or shape(a)).ids


def transition_starts(a: Automaton) -> list[int]:
    """Offsets of each state's first transition among all transitions, plus the total."""
    return (a._shape or shape(a)).starts


def locate_transition(a: Automaton, k: int) -> tuple[int, int]:
    """The (state position, transition position) of the k-th transition in state order."""
    starts = (a._shape or shape(a)).starts
    i = bisect_right(starts, k) - 1
    return i, k - starts[i]


# Checking ------------------------------------------------------------------------------------


def _check(states: tuple[State, ...], initial: int | None) -> None:
    ids: set[int] = set()
    for s in states:
        if s.id in ids:
            raise AutomatonError(f"state {s.id}: duplicate id", s.id)
        ids.add(s.id)
    for s in states:
        for k, t in enumerate(s.transitions):
            if t.to not in ids:
                raise AutomatonError(
                    f"state {s.id}: transition {k} goes to state {t.to}, which does not exist",
                    s.id,
                )
    if initial is None:
        if states:
            raise AutomatonError(f"initial is null but there are {len(states)} states")
    elif initial not in ids:
        raise AutomatonError(f"initial state {initial!r} does not exist", None)


def _fail(message: str, state: int | None = None) -> NoReturn:
    raise AutomatonError(message, state)


def _from_dict(data: object) -> Automaton:
    if not isinstance(data, dict):
        _fail(f"an automaton must be a JSON object, not {type(data).__name__}")
    _no_extra_keys(data, {"initial", "states"}, "the automaton")
    if "states" not in data or not isinstance(data["states"], list):
        _fail('"states" must be a list of states')
    if "initial" not in data:
        _fail('"initial" is missing (use null for the empty automaton)')
    initial = data["initial"]
    if initial is not None and not _is_id(initial):
        _fail(f'"initial" must be a state id in 1..255 or null, not {initial!r}')
    states = []
    for i, raw in enumerate(data["states"]):
        states.append(_state_from_dict(raw, i))
    states_t = tuple(states)
    _check(states_t, initial)
    return new_automaton(states_t, initial)


def _no_extra_keys(
    data: dict[str, Any], allowed: set[str], where: str, state: int | None = None
) -> None:
    extra = sorted(set(data) - allowed)
    if extra:
        _fail(f"{where}: unknown key {extra[0]!r} (expected {', '.join(sorted(allowed))})", state)


def _state_from_dict(raw: object, position: int) -> State:
    if not isinstance(raw, dict):
        _fail(f"states[{position}] must be a JSON object, not {type(raw).__name__}")
    sid = raw.get("id")
    if not _is_id(sid):
        _fail(f"states[{position}]: id must be an int in 1..255, not {sid!r}")
    where = f"state {sid}"
    _no_extra_keys(raw, {"id", "op", "par", "transitions"}, where, sid)
    op = raw.get("op")
    if op not in COMMANDS:
        _fail(
            f"{where}: unknown command {op!r} (expected one of {', '.join(COMMANDS)})",
            sid,
        )
    par = raw.get("par")
    if not _is_id(par):
        _fail(f"{where}: par must be an int in 1..255, not {par!r}", sid)
    raw_transitions = raw.get("transitions", [])
    if not isinstance(raw_transitions, list):
        _fail(f"{where}: transitions must be a list", sid)
    transitions = []
    for k, rt in enumerate(raw_transitions):
        tw = f"{where}, transition {k}"
        if not isinstance(rt, dict):
            _fail(f"{tw}: must be a JSON object, not {type(rt).__name__}", sid)
        _no_extra_keys(rt, {"to", "cond"}, tw, sid)
        to = rt.get("to")
        if not _is_id(to):
            _fail(f"{tw}: to must be a state id in 1..255, not {to!r}", sid)
        text = rt.get("cond")
        if not isinstance(text, str):
            _fail(f"{tw}: cond must be a condition text, not {text!r}", sid)
        try:
            cond = parse_condition(text)
        except ConditionSyntaxError as e:
            _fail(f"{tw}: bad condition: {e}", sid)
        transitions.append(new_transition(cond, int(to)))  # type: ignore[arg-type]
    return new_state(int(sid), Command(op), int(par), tuple(transitions))  # type: ignore[arg-type]


# JSON Schema ---------------------------------------------------------------------------------


def automaton_json_schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of the automaton file format of docs/spec.md §2.

    Checked in as ``schemas/automaton.schema.json``; regenerate it with
    ``python -m marbctl.model.schema``. The schema cannot express that ids are unique, that
    targets and the initial state exist, or the condition grammar; :meth:`Automaton.from_json`
    checks those.
    """
    state_id = {"type": "integer", "minimum": MIN_NUMBER, "maximum": MAX_NUMBER}
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": "https://marbctl.invalid/schemas/automaton.schema.json",
        "title": "MARB automaton",
        "description": (
            "A Moore automaton for robot behaviour: states in creation order, each with its "
            "operation and its outgoing transitions in insertion order (the first transition "
            "whose condition holds is taken, else the initial state). The empty automaton is "
            '{"initial": null, "states": []}.'
        ),
        "type": "object",
        "required": ["initial", "states"],
        "additionalProperties": False,
        "properties": {
            "initial": {
                "description": "The initial state's id; null exactly when there are no states.",
                "oneOf": [state_id, {"type": "null"}],
            },
            "states": {
                "type": "array",
                "maxItems": MAX_STATES,
                "items": {"$ref": "#/$defs/state"},
            },
        },
        "$defs": {
            "state": {
                "type": "object",
                "required": ["id", "op", "par"],
                "additionalProperties": False,
                "properties": {
                    "id": {**state_id, "description": "Unique within the automaton."},
                    "op": {"enum": [c.value for c in COMMANDS]},
                    "par": {
                        "type": "integer",
                        "minimum": MIN_NUMBER,
                        "maximum": MAX_NUMBER,
                        "description": "The command's parameter: mm for Move, degrees for turns.",
                    },
                    "transitions": {
                        "type": "array",
                        "items": {"$ref": "#/$defs/transition"},
                        "default": [],
                    },
                },
            },
            "transition": {
                "type": "object",
                "required": ["to", "cond"],
                "additionalProperties": False,
                "properties": {
                    "to": {**state_id, "description": "The target state's id."},
                    "cond": {
                        "type": "string",
                        "description": (
                            "A condition: true, false, z1 op z2 with z a number 1..255 or a "
                            "sensor h1..h7 and op one of < > <= >= = != ~ !~, or (c1 AND c2), "
                            "(c1 OR c2)."
                        ),
                        "examples": ["h2 >= 30", "(h1 ~ h2 OR h2 !~ 120)"],
                    },
                },
            },
        },
    }

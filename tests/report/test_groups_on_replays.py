"""The behaviour-group rule checked on replays of hand-made automata with known behaviour."""

from __future__ import annotations

import numpy as np
import pytest

from marbctl.engine.replay import simulate
from marbctl.engine.settings import Settings
from marbctl.model.automaton import Automaton
from marbctl.report.groups import Group, classify_trajectory
from marbctl.world.field import load_field


def _alternating(first: str, second: str, avoid: str | None) -> Automaton:
    """Two states of the same kind alternate every cycle (so an action restarts every cycle);
    with ``avoid``, a condition that sends the robot to a pair of turning states."""
    to_turn = [{"to": 3, "cond": avoid}] if avoid else []
    back = [{"to": 1, "cond": "h2 < 30"}] if avoid else []
    return Automaton.from_json(
        {
            "initial": 1,
            "states": [
                {
                    "id": 1,
                    "op": first,
                    "par": 255,
                    "transitions": [*to_turn, {"to": 2, "cond": "true"}],
                },
                {"id": 2, "op": second, "par": 255, "transitions": [*to_turn]},
                {
                    "id": 3,
                    "op": "TurnRight",
                    "par": 255,
                    "transitions": [*back, {"to": 4, "cond": "true"}],
                },
                {
                    "id": 4,
                    "op": "TurnRight",
                    "par": 255,
                    "transitions": [*back, {"to": 3, "cond": "true"}],
                },
            ],
        }
    )


AVOIDER = _alternating("Move", "Move", "h2 >= 30")
# Move one cycle, turn one cycle: a circle of about 23 mm radius.
CIRCLER = Automaton.from_json(
    {
        "initial": 1,
        "states": [
            {"id": 1, "op": "Move", "par": 255, "transitions": [{"to": 2, "cond": "true"}]},
            {"id": 2, "op": "TurnLeft", "par": 255, "transitions": [{"to": 1, "cond": "true"}]},
        ],
    }
)
# Its turning states are reachable along transitions but the condition can never hold.
PRESSER = _alternating("Move", "Move", "(h2 < 5 AND h2 > 10)")
SPINNER = _alternating("TurnLeft", "TurnLeft", None)

CYCLES = 3000
#: Positions every 500 cycles: six steps over a replay, as a run's records would give.
RECORD_INTERVAL = 500


def _group(automaton: Automaton, field: str, pose: tuple[float, float, float]) -> Group:
    world = load_field(field)
    settings = Settings.model_validate(
        {"task": "gate_passing" if world.gate is not None else "collision_avoidance"}
    )
    t = simulate(world, np.array([pose]), [automaton], settings, CYCLES)
    [group] = classify_trajectory(
        t.poses, t.collisions, t.gate_passes, t.moving_cycles, [automaton], RECORD_INTERVAL
    )
    return group


@pytest.mark.parametrize(
    ("automaton", "field", "pose", "expected"),
    [
        (AVOIDER, "empty", (300.0, 300.0, 30.0), Group.COLLISION_AVOIDANCE),
        # Starts in the opening, crosses once, then follows the walls of the right half.
        (AVOIDER, "gate", (700.0, 490.0, 0.0), Group.ALTRUISTIC),
        # Circles across the gate line: a pass about every 36 cycles.
        (CIRCLER, "gate", (705.0, 490.0, 270.0), Group.EGOISTIC),
        # Drives into the wall ahead and stays pressed against it.
        (PRESSER, "empty", (60.0, 490.0, 180.0), Group.TRIVIAL),
        # Turns in place; no Move state at all.
        (SPINNER, "empty", (300.0, 300.0, 0.0), Group.TRIVIAL),
        # Moves half the time and never collides, but drives a 46 mm circle: it goes nowhere.
        (CIRCLER, "empty", (300.0, 300.0, 0.0), Group.TRIVIAL),
    ],
)
def test_replays_fall_into_the_expected_group(
    automaton: Automaton, field: str, pose: tuple[float, float, float], expected: Group
) -> None:
    assert _group(automaton, field, pose) is expected

"""Snapshot phases: all robots on the same cycles (docs/spec.md's default) or each on its own."""

from __future__ import annotations

import numpy as np
import pytest

from marbctl.engine.replay import simulate
from marbctl.engine.settings import Settings
from marbctl.model.automaton import Automaton
from marbctl.world.field import empty_field

# Alternates a Move and a TurnRight state every cycle: each change of state restarts the action,
# so the robot drives 4 mm on the even cycles and turns 10 degrees on the odd ones, circling.
CIRCLER = Automaton.from_json(
    {
        "initial": 1,
        "states": [
            {"id": 1, "op": "Move", "par": 255, "transitions": [{"to": 2, "cond": "true"}]},
            {"id": 2, "op": "TurnRight", "par": 255, "transitions": [{"to": 1, "cond": "true"}]},
        ],
    }
)
POSES = np.array([[300.0, 300.0, 0.0], [1100.0, 700.0, 90.0]])


def test_offsets() -> None:
    assert Settings().snapshot_offsets(3) == [0, 0, 0]
    per_robot = Settings(snapshot_phase="per_robot")
    assert per_robot.snapshot_offsets(2) == [0, 25]
    assert per_robot.snapshot_offsets(26) == [i * 50 // 26 for i in range(26)]
    assert len(set(per_robot.snapshot_offsets(50))) == 50


@pytest.mark.parametrize("engine", ["kernel", "pymunk"])
def test_a_circler_scores_only_when_its_snapshots_fall_on_its_moving_cycles(engine: str) -> None:
    # 250 cycles: five snapshots per robot and no evaporation yet.
    base = {"sensor_mode": "rays"}
    together = simulate(empty_field(), POSES, [CIRCLER] * 2, Settings(**base), 250, engine=engine)
    apart = simulate(
        empty_field(),
        POSES,
        [CIRCLER] * 2,
        Settings(**base, snapshot_phase="per_robot"),
        250,
        engine=engine,
    )
    assert together.fitness.tolist() == [5.0, 5.0]
    # Robot 1's snapshots fall on the odd cycles 25, 75, ..., 225, when it is turning.
    assert apart.fitness.tolist() == [5.0, 0.0]
    # The phase changes the reward only, never the motion.
    assert np.array_equal(together.poses, apart.poses)

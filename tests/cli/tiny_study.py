"""Tiny experiments run through the runner once per test session, for the report commands."""

from __future__ import annotations

from pathlib import Path

import pytest

from marbctl.experiment import ExperimentFile, parse_experiment
from marbctl.runner import RunnerOptions, run_experiment
from marbctl.store.storage import Storage

# 16 runs of 4 robots x 2,000 cycles over both tasks, the Memory Genome and two parent counts.
TINY = """\
name = "tiny-report"
description = "Four robots, 2,000 cycles."
seeds = 2
base_seed = 5

[settings]
robots = 4
cycles = 2000
record_interval = 500

[grid]
memory_genome = [true, false]
task = ["collision_avoidance", "gate_passing"]
parents = [1, 3]
"""

# 4 runs of 5 robots x 2,000 cycles under Cross with p = 3: genome traffic under both matings.
TRAFFIC = """\
name = "tiny-traffic"
description = "Five robots mating by the clock or by encounter."
seeds = 2
base_seed = 8

[settings]
robots = 5
cycles = 2000
record_interval = 500
recombination = "cross"
parents = 3
mating_range = 400.0

[grid]
mating = ["clock", "encounter"]
"""

# 2 runs of 5 robots x 1,000 cycles under Cross, mating by the clock and by encounter, started
# close together so that they meet.
MATING = """\
name = "tiny-mating"
description = "Five robots, 1,000 cycles, Cross, both mating modes."
seeds = 1
base_seed = 11

[settings]
robots = 5
cycles = 1000
record_interval = 500
recombination = "cross"
parents = 3
start_region = 0.5

[grid]
mating = ["clock", "encounter"]
"""

# 8 runs of 5 robots x 2,000 cycles, the Memory Genome's two values as variants on paired seeds.
PAIRED = """\
name = "tiny-paired"
description = "Five robots, the Memory Genome storing the fitness or the earned value."
seeds = 2
base_seed = 13

[settings]
robots = 5
cycles = 2000
record_interval = 500
memory_genome = true

[grid]
parents = [1, 3]

[[variants]]
memory_value = "fitness"

[[variants]]
memory_value = "earned"
"""

_DATABASES: dict[str, Path] = {}


def _database(factory: pytest.TempPathFactory, name: str, text: str, runs: int) -> Path:
    """The path of a database holding one finished experiment (made once per session)."""
    if name not in _DATABASES:
        db = factory.mktemp(name) / "marb.db"
        with Storage(db) as storage:
            summary = run_experiment(
                ExperimentFile(Path(f"{name}.toml"), text, parse_experiment(text)),
                storage,
                RunnerOptions(workers=1),
            )
        assert summary.counts["finished"] == runs, summary
        _DATABASES[name] = db
    return _DATABASES[name]


def tiny_database(factory: pytest.TempPathFactory) -> Path:
    """The path of a database holding the finished tiny experiment (made once per session)."""
    return _database(factory, "tiny-report", TINY, 16)


def traffic_database(factory: pytest.TempPathFactory) -> Path:
    """The path of a database holding the finished tiny traffic experiment."""
    return _database(factory, "tiny-traffic", TRAFFIC, 4)


def mating_database(factory: pytest.TempPathFactory) -> Path:
    """The path of a database holding the finished tiny mating experiment (run 1 by the clock,
    run 2 by encounter; made once per session)."""
    return _database(factory, "mating", MATING, 2)


def paired_database(factory: pytest.TempPathFactory) -> Path:
    """The path of a database holding the finished tiny paired experiment."""
    return _database(factory, "tiny-paired", PAIRED, 8)

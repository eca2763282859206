"""One tiny experiment run through the runner once per test session, for the report commands."""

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

_DATABASES: dict[str, Path] = {}


def tiny_database(factory: pytest.TempPathFactory) -> Path:
    """The path of a database holding the finished tiny experiment (made once per session)."""
    if "tiny" not in _DATABASES:
        db = factory.mktemp("tiny") / "marb.db"
        with Storage(db) as storage:
            summary = run_experiment(
                ExperimentFile(Path("tiny-report.toml"), TINY, parse_experiment(TINY)),
                storage,
                RunnerOptions(workers=1),
            )
        assert summary.counts["finished"] == 16, summary
        _DATABASES["tiny"] = db
    return _DATABASES["tiny"]

"""Fixtures of the store tests: a tmp_path database, a small experiment and hand-built runs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from marbctl.engine.result import SNAPSHOT_DTYPE
from marbctl.experiment import ExperimentFile, parse_experiment
from marbctl.store.storage import Provenance, RunData, Storage

SMALL_TEXT = """\
name = "small"
seeds = 2
base_seed = 3

[settings]
robots = 3
cycles = 2000
record_interval = 1000

[grid]
memory_genome = [true, false]
parents = [1, 4]
"""

PROVENANCE = Provenance("0.1.0", "0" * 40, "testhost", "3.11.7", "2.2.0", "0.61.0")


def experiment_file(text: str = SMALL_TEXT, name: str = "small.toml") -> ExperimentFile:
    """An experiment file that exists only in memory."""
    return ExperimentFile(Path(name), text, parse_experiment(text, name))


def run_data(robots: int = 3, records: int = 2, seed: int = 0) -> RunData:
    """A finished run with ``records`` snapshots of ``robots`` robots and their automata."""
    rng = np.random.default_rng(seed)
    snapshots = np.zeros(robots * records, SNAPSHOT_DTYPE)
    snapshots["cycle"] = np.repeat(np.arange(1, records + 1) * 1000, robots)
    snapshots["robot"] = np.tile(np.arange(robots), records)
    snapshots["fitness"] = rng.integers(-20, 20, robots * records)
    stored = rng.integers(1, 30, robots * records).astype(float)
    stored[::2] = np.nan
    snapshots["stored_fitness"] = stored
    snapshots["states"] = rng.integers(0, 9, robots * records)
    snapshots["transitions"] = rng.integers(0, 20, robots * records)
    snapshots["reachable"] = snapshots["states"]
    snapshots["x"] = rng.uniform(0, 1440, robots * records)
    snapshots["y"] = rng.uniform(0, 980, robots * records)
    snapshots["heading"] = rng.uniform(0, 360, robots * records)
    snapshots["collisions"] = rng.integers(0, 100, robots * records)
    snapshots["gate_passes"] = rng.integers(0, 3, robots * records)
    snapshots["moving_cycles"] = rng.integers(0, 2000, robots * records)
    snapshots["blocked_cycles"] = rng.integers(0, 500, robots * records)
    snapshots["matings"] = rng.integers(0, 10, robots * records)
    snapshots["genome_bytes"] = rng.integers(0, 5000, robots * records)
    final = snapshots[-robots:]["fitness"]
    genome = json.dumps({"initial": None, "states": []})
    automata: list[tuple[int, str, str, float, str | None]] = [
        (robot, "final", genome, float(final[robot]), "trivial") for robot in range(robots)
    ]
    automata.append((0, "memory", genome, 12.0, None))
    positive = int(np.count_nonzero(final > 0))
    return RunData(
        successful_robots=positive,
        robots=robots,
        mean_fitness=float(np.mean(np.maximum(final, 0))),
        successful=positive > 0,
        snapshots=snapshots,
        automata=tuple(automata),
        duration_s=0.25,
        provenance=PROVENANCE,
    )


@pytest.fixture
def db_path(tmp_path: Path) -> Path:
    """Where the test's database lives."""
    return tmp_path / "marb.db"


@pytest.fixture
def storage(db_path: Path) -> Storage:
    """A new store at head in tmp_path."""
    with Storage(db_path) as store:
        yield store

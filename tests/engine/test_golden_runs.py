"""Runs bit for bit as the committed results made them.

``golden_runs.json`` holds digests of 16 runs, every task x Memory Genome x recombination
combination at p = 5 and p = 2, 20,000 cycles, at the first reading of the fitness at a genome
change (``reproduction_fitness = "keep"``), made by the engine that produced the committed
reports of that reading (commit 21e7d47). ``golden_encounter_runs.json`` holds 16 runs of the
same combinations under ``mating = "encounter"`` at today's defaults (p = 5 at the default
range, p = 2 at 250 mm), their mating counts and genome bytes included, made by the engine of
commit a617450, which ran the committed encounter studies. ``golden_reading_runs.json`` holds
44 shorter runs (8,000 cycles) of the readings the other two leave at one value (the fitness
taken at reproduction, phased or not, the earned Memory Genome value, the tie rule, float
arithmetic, the restore's order and value, the interval store, the final events), under both
matings, both tasks and both operators, made by the engine of commit 7335c27, the last whose
genome operators were the model's. Any change to the engine, a speed-up or a new setting at its
default, must leave them as they are; a change meant to alter these runs' results regenerates
the files (``python -m tests.engine.test_golden_runs clock > tests/engine/golden_runs.json``,
``encounter`` and ``readings`` into the others) and the committed reports with them.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.lib.recfunctions import repack_fields

from marbctl.engine.evolution import run_simulation
from marbctl.engine.result import RunResult
from marbctl.engine.settings import Settings

GOLDEN = Path(__file__).with_name("golden_runs.json")
GOLDEN_ENCOUNTER = Path(__file__).with_name("golden_encounter_runs.json")
GOLDEN_READINGS = Path(__file__).with_name("golden_reading_runs.json")

#: The snapshot columns the golden engine recorded; later columns (the mating counts) are new
#: quantities, checked by their own tests, and leave what the golden runs did unchanged.
GOLDEN_COLUMNS = [
    "cycle",
    "robot",
    "fitness",
    "stored_fitness",
    "states",
    "transitions",
    "reachable",
    "x",
    "y",
    "heading",
    "collisions",
    "gate_passes",
    "moving_cycles",
    "blocked_cycles",
]
#: The encounter runs' digests cover the mating counts too.
ENCOUNTER_COLUMNS = [*GOLDEN_COLUMNS, "matings", "genome_bytes"]


def run_digest(r: RunResult, columns: list[str] = GOLDEN_COLUMNS) -> str:
    """SHA-256 over everything a run returns: counters, records and genomes."""
    h = hashlib.sha256()
    for a in (
        r.fitness,
        r.memory_fitness,
        r.collisions,
        r.gate_passes,
        r.moving_cycles,
        r.blocked_cycles,
    ):
        h.update(np.ascontiguousarray(a).tobytes())
    h.update(repack_fields(r.snapshots[columns]).tobytes())
    h.update(json.dumps([g.to_json() for g in r.genomes], sort_keys=True).encode())
    memory = [None if g is None else g.to_json() for g in r.memory_genomes]
    h.update(json.dumps(memory, sort_keys=True).encode())
    return h.hexdigest()


def _combinations(
    common: dict[str, Any], variants: tuple[tuple[int, int, dict[str, Any]], ...]
) -> list[tuple[dict[str, Any], int]]:
    """Every Memory Genome x task x recombination combination, each at every (parents, seed,
    extra settings) variant, 20,000 cycles."""
    out = []
    for mg in (False, True):
        for task in ("collision_avoidance", "gate_passing"):
            for rec in ("trivial", "cross"):
                for parents, seed, extra in variants:
                    settings = {
                        "memory_genome": mg,
                        "task": task,
                        "recombination": rec,
                        "parents": parents,
                        "cycles": 20_000,
                        **common,
                        **extra,
                    }
                    out.append((settings, seed))
    return out


def cases() -> list[tuple[dict[str, Any], int]]:
    return _combinations({"reproduction_fitness": "keep"}, ((5, 1, {}), (2, 7, {})))


def encounter_cases() -> list[tuple[dict[str, Any], int]]:
    return _combinations({"mating": "encounter"}, ((5, 1, {}), (2, 7, {"mating_range": 250.0})))


#: The readings of reading_cases, each a setting's value other than the default, some together.
READINGS: tuple[dict[str, Any], ...] = (
    {"reproduction_fitness": "inherit_phased"},
    {"reproduction_fitness": "inherit_phased", "mating": "encounter"},
    {"reproduction_fitness": "inherit", "memory_value": "earned"},
    {"reproduction_fitness": "inherit", "memory_value": "earned", "mating": "encounter"},
    {"tie": "lowest_index"},
    {"tie": "lowest_index", "mating": "encounter"},
    {"fitness_arithmetic": "float", "reproduction_fitness": "inherit"},
    {
        "fitness_arithmetic": "float",
        "mating": "encounter",
        "reproduction_fitness": "inherit_phased",
    },
    {"memory_restore": "after_reproduction", "restore_fitness": "stored"},
    {"memory_store": "interval", "mating": "encounter"},
    {"final_events": "skip"},
)


def reading_cases() -> list[tuple[dict[str, Any], int]]:
    """Each reading under both operators and both tasks, 8,000 cycles, seed 11."""
    return [
        ({"cycles": 8_000, "recombination": rec, "task": task, **reading}, 11)
        for reading in READINGS
        for rec in ("trivial", "cross")
        for task in ("collision_avoidance", "gate_passing")
    ]


GOLDEN_RUNS = json.loads(GOLDEN.read_text())
GOLDEN_ENCOUNTER_RUNS = json.loads(GOLDEN_ENCOUNTER.read_text())
GOLDEN_READING_RUNS = json.loads(GOLDEN_READINGS.read_text())


def test_the_golden_file_covers_every_case() -> None:
    assert [(g["settings"], g["seed"]) for g in GOLDEN_RUNS] == cases()
    assert any(g["successful_robots"] > 0 for g in GOLDEN_RUNS)


def test_the_golden_encounter_file_covers_every_case() -> None:
    assert [(g["settings"], g["seed"]) for g in GOLDEN_ENCOUNTER_RUNS] == encounter_cases()
    assert any(g["successful_robots"] > 0 for g in GOLDEN_ENCOUNTER_RUNS)


@pytest.mark.parametrize(
    "golden",
    GOLDEN_RUNS,
    ids=lambda g: "-".join(str(v) for v in (*g["settings"].values(), g["seed"])),
)
def test_a_run_is_bit_for_bit_the_committed_engines(golden: dict[str, Any]) -> None:
    r = run_simulation(Settings(**golden["settings"]), golden["seed"])
    assert r.successful_robots == golden["successful_robots"]
    assert run_digest(r) == golden["sha256"]


@pytest.mark.parametrize(
    "golden",
    GOLDEN_ENCOUNTER_RUNS,
    ids=lambda g: "-".join(str(v) for v in (*g["settings"].values(), g["seed"])),
)
def test_an_encounter_run_is_bit_for_bit_the_committed_engines(golden: dict[str, Any]) -> None:
    r = run_simulation(Settings(**golden["settings"]), golden["seed"])
    assert r.successful_robots == golden["successful_robots"]
    assert run_digest(r, ENCOUNTER_COLUMNS) == golden["sha256"]


def test_the_golden_readings_file_covers_every_case() -> None:
    assert [(g["settings"], g["seed"]) for g in GOLDEN_READING_RUNS] == reading_cases()
    assert any(g["successful_robots"] > 0 for g in GOLDEN_READING_RUNS)


@pytest.mark.parametrize(
    "golden",
    GOLDEN_READING_RUNS,
    ids=lambda g: "-".join(str(v) for v in (*g["settings"].values(), g["seed"])),
)
def test_a_reading_run_is_bit_for_bit_the_committed_engines(golden: dict[str, Any]) -> None:
    r = run_simulation(Settings(**golden["settings"]), golden["seed"])
    assert r.successful_robots == golden["successful_robots"]
    assert run_digest(r, ENCOUNTER_COLUMNS) == golden["sha256"]


if __name__ == "__main__":
    which = sys.argv[1:]
    chosen = {"clock": cases, "encounter": encounter_cases, "readings": reading_cases}
    columns = GOLDEN_COLUMNS if which == ["clock"] else ENCOUNTER_COLUMNS
    rows = []
    for settings, seed in chosen[which[0]]():
        r = run_simulation(Settings(**settings), seed)
        rows.append(
            {
                "settings": settings,
                "seed": seed,
                "sha256": run_digest(r, columns),
                "successful_robots": r.successful_robots,
            }
        )
    json.dump(rows, sys.stdout, indent=1)
    sys.stdout.write("\n")

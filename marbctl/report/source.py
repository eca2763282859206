"""Reading an experiment out of the results store for the report.

Runs, snapshots and automata come through the storage API (:class:`marbctl.store.storage.Storage`),
per-run aggregates through its read-only queries (:mod:`marbctl.store.queries`); this module turns
them into the report's records and classifies the behaviour groups of runs stored before the
``automata.behaviour_group`` column existed. It holds no SQL.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from marbctl.errors import MarbctlError
from marbctl.model.automaton import Automaton
from marbctl.report.groups import DEFAULT_RULE, Group, GroupRule, classify, window_counts
from marbctl.report.tables import CellKey, ReportRun
from marbctl.store.queries import PositiveRecords, positive_records
from marbctl.store.storage import ExperimentRecord, RunRecord, Storage

#: The paper's factors; every other setting a grid varies is part of a cell's variant.
FACTORS = ("memory_genome", "task", "recombination", "parents")


class ReportSourceError(MarbctlError, LookupError):
    """An experiment or cell selection that names nothing in the database."""


@dataclass(frozen=True)
class ExperimentData:
    """Everything the report reads about one experiment.

    Attributes:
        experiment: the registered experiment (name, file, settings, grid).
        stored: its runs as the store returns them, by run id.
        runs: the same runs as the report's plain records, in the same order.
    """

    experiment: ExperimentRecord
    stored: list[RunRecord]
    runs: list[ReportRun]

    def stored_of(self, cell: CellKey) -> list[RunRecord]:
        """The stored runs of one cell."""
        return [s for s, r in zip(self.stored, self.runs, strict=True) if r.cell == cell]

    @property
    def shared_settings(self) -> dict[str, Any]:
        """The settings with one value in every run, by key."""
        if not self.stored:
            return dict(sorted(self.experiment.settings.items()))
        first, *others = (run.settings for run in self.stored)
        return {
            key: value
            for key, value in sorted(first.items())
            if all(key in s and s[key] == value for s in others)
        }


def variant_pairs(cell_values: Mapping[str, Any]) -> tuple[tuple[str, str], ...]:
    """The settings of a cell beyond the paper's factors, as (key, value text) sorted by key."""
    return tuple(
        (key, value if isinstance(value, str) else json.dumps(value))
        for key, value in sorted(cell_values.items())
        if key not in FACTORS
    )


def choose_experiment(storage: Storage, name: str | None) -> ExperimentRecord:
    """The named experiment, or the only one in the database when no name is given.

    Raises:
        ReportSourceError: no experiment, or several and no name.
        ExperimentNotFoundError: the named one does not exist.
    """
    if name is not None:
        return storage.get_experiment(name)
    experiments = storage.experiments()
    if not experiments:
        raise ReportSourceError(f"no experiments in {storage.path}")
    if len(experiments) > 1:
        names = ", ".join(e.name for e in experiments)
        raise ReportSourceError(
            f"{storage.path} holds several experiments ({names}); name the one to report"
        )
    return experiments[0]


def load_experiment_data(storage: Storage, experiment: ExperimentRecord) -> ExperimentData:
    """Read the runs of an experiment, with when their records first and last show a positive
    robot, as the report's records."""
    stored = storage.runs(experiment.experiment_id)
    records = positive_records(storage, experiment.experiment_id)
    runs = [outcome_of(run, records.get(run.run_id)) for run in stored]
    return ExperimentData(experiment, stored, runs)


def outcome_of(run: RunRecord, records: PositiveRecords | None = None) -> ReportRun:
    """A stored run as the report's plain record, with its positive records where known."""
    return ReportRun(
        memory_genome=run.memory_genome,
        task=run.task,
        recombination=run.recombination,
        parents=run.parents,
        seed=run.seed,
        status=run.status,
        robots=run.robots or 0,
        successful_robots=run.successful_robots or 0,
        mean_fitness=run.mean_fitness if run.mean_fitness is not None else math.nan,
        run_id=run.run_id,
        varied=variant_pairs(run.cell_values),
        first_positive=records.first if records else None,
        last_positive=records.last if records else None,
        last_record=records.last_record if records else None,
        cycles=run.settings["cycles"],
        matings=run.matings,
        genome_bytes=run.genome_bytes,
        successful_genome_bytes=run.successful_genome_bytes,
    )


def parse_cell_filter(text: str) -> dict[str, str]:
    """Parse "key=value,key=value" (a cell selection) into a dict of strings.

    Raises:
        ReportSourceError: an item without "=" or with an empty key.
    """
    pairs = {}
    for item in filter(None, (part.strip() for part in text.split(","))):
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ReportSourceError(
                f"cell selection {text!r}: expected key=value items, got {item!r}"
            )
        pairs[key.strip()] = value.strip()
    return pairs


def cell_matches(cell: CellKey, wanted: Mapping[str, str]) -> bool:
    """Whether a cell has every factor value in ``wanted`` (values compared as text)."""
    values = {
        "memory_genome": json.dumps(cell.memory_genome),
        "task": cell.task,
        "recombination": cell.recombination,
        "parents": str(cell.parents),
        "variant": cell.variant,
    }
    for key, value in wanted.items():
        if key not in values:
            raise ReportSourceError(
                f"cell selection: unknown key {key!r}; expected one of {', '.join(values)}"
            )
        if key == "memory_genome":
            value = value.lower()
        if values[key] != value:
            return False
    return True


def fitness_series(
    storage: Storage, runs: Iterable[RunRecord]
) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Per seed, the population's mean fitness (negatives as 0) at each recorded cycle.

    Returns:
        seed -> (cycles, mean fitness), both shape (records,); runs without snapshots are left out.
    """
    series = {}
    for run in runs:
        if run.status != "finished":
            continue
        snapshots = storage.snapshots(run.run_id)
        if len(snapshots) == 0:
            continue
        cycles, inverse = np.unique(snapshots["cycle"], return_inverse=True)
        sums = np.bincount(inverse, weights=np.maximum(snapshots["fitness"], 0.0))
        counts = np.bincount(inverse)
        series[run.seed] = (cycles, sums / counts)
    return series


def run_groups(storage: Storage, run: RunRecord, rule: GroupRule = DEFAULT_RULE) -> list[Group]:
    """The behaviour group of each robot of a finished run's final population.

    Always classified from the snapshots and final automata with ``rule``: the groups a worker
    stored are those of the rule of the marbctl that ran it, which may be older.
    """
    finals = storage.automata(run.run_id, kind="final")
    genomes = [Automaton.from_json(json.loads(a.automaton_json)) for a in finals]
    counts = window_counts(storage.snapshots(run.run_id), len(genomes), rule.window)
    return [classify(c, g, rule) for c, g in zip(counts, genomes, strict=True)]


@dataclass(frozen=True)
class StoredGenome:
    """An automaton read from the store with where it came from."""

    automaton: Automaton
    fitness: float
    run: RunRecord
    robot: int
    kind: str


def stored_genome(storage: Storage, run_id: int, robot: int, memory: bool = False) -> StoredGenome:
    """A robot's final genome (or its Memory Genome) from a finished run.

    Raises:
        RunNotFoundError: no such run.
        ReportSourceError: the run has no such robot or automaton (not finished, no memory).
    """
    run = storage.get_run(run_id)
    kind = "memory" if memory else "final"
    found = [a for a in storage.automata(run_id, kind=kind) if a.robot == robot]
    if not found:
        if run.status != "finished":
            raise ReportSourceError(f"run {run_id} is {run.status}: it has no automata yet")
        robots = run.robots or 0
        if not 0 <= robot < robots:
            raise ReportSourceError(f"run {run_id} has robots 0..{robots - 1}, not robot {robot}")
        raise ReportSourceError(f"robot {robot} of run {run_id} has no stored Memory Genome")
    a = found[0]
    return StoredGenome(
        Automaton.from_json(json.loads(a.automaton_json)), a.fitness, run, robot, kind
    )

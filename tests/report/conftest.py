"""Synthetic experiments for the report's pure functions."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from marbctl.report.tables import RECOMBINATIONS, TASKS, ReportRun

#: Share of runs that succeed, by (memory_genome, task, recombination, parents).
Rate = Callable[[bool, str, str, int], float]


def paper_like(memory_genome: bool, task: str, recombination: str, parents: int) -> float:
    """Shaped like the paper: MG helps, Cross helps with MG only, p = 1 fails, 4-7 best."""
    if parents == 1:
        return 0.0
    rate = 0.45 + (0.4 if memory_genome else 0.0) - (0.05 if task == "gate_passing" else 0.0)
    rate += (0.05 if memory_genome else -0.15) if recombination == "cross" else 0.0
    rate -= 0.2 if parents in (2, 3, 8, 9, 10) else 0.0
    return min(max(rate, 0.0), 1.0)


def make_runs(
    rate: Rate, seeds: int = 26, parents: range = range(1, 11), robots: int = 26, seed: int = 1
) -> list[ReportRun]:
    """All-or-nothing runs as in docs/spec.md §10: a successful run ends with 10-26 good robots."""
    rng = np.random.default_rng(seed)
    runs = []
    for memory_genome in (False, True):
        for task in TASKS:
            for recombination in RECOMBINATIONS:
                for p in parents:
                    for s in range(seeds):
                        good = rng.random() < rate(memory_genome, task, recombination, p)
                        k = int(rng.integers(10, robots + 1)) if good else 0
                        runs.append(
                            ReportRun(
                                memory_genome,
                                task,
                                recombination,
                                p,
                                seed=s,
                                robots=robots,
                                successful_robots=k,
                                mean_fitness=3.0 * k / robots,
                            )
                        )
    return runs


@pytest.fixture(scope="session")
def paper_runs() -> list[ReportRun]:
    """2080 synthetic runs of the paper's design."""
    return make_runs(paper_like)

"""The coordinator's share of a study: storing a run against computing it, and database size.

Computes a few runs of the paper's study (experiments/paper2010.toml, 26 robots x 80,000 cycles,
80 records: 2,080 snapshot rows and up to 52 automata per run) through the worker entry point,
then stores them again and again into a fresh database as the coordinator does (claim, then one
transaction with the run row, its snapshots and automata) and reports:

- the compute time per run and the engine's throughput in robot-steps per second (the constant
  behind ``marbctl validate``'s estimate);
- the coordinator's time per run, claim and store, against the compute time (target < 5 %);
- the database size per 1,000 finished runs.

Usage::

    .venv/bin/python benchmarks/bench_store.py [--samples 3] [--stored 300] [--cycles 80000]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

from marbctl.experiment import load_experiment
from marbctl.store.storage import RunData, Storage
from marbctl.worker import RunTask, execute_run

ROOT = Path(__file__).resolve().parent.parent


def _size(path: Path) -> int:
    """Bytes of the database with its write-ahead log folded in."""
    import sqlite3

    connection = sqlite3.connect(path)
    connection.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    connection.close()
    return sum(p.stat().st_size for p in path.parent.glob(path.name + "*"))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=3, help="runs to compute (real engine)")
    parser.add_argument("--stored", type=int, default=300, help="runs to store")
    parser.add_argument("--cycles", type=int, default=None, help="override the study's cycles")
    args = parser.parse_args()

    file = load_experiment(ROOT / "experiments" / "paper2010.toml")
    specs = file.experiment.runs()
    cells = file.experiment.cells()
    # Spread the samples over the factors: cells are (memory, task, recombination) x p = 1..10,
    # so stepping the first three by 3 and p by 3 visits both tasks, operators and group sizes.
    picks = [specs[((3 * i) % 8) * 10 + (4 + 3 * i) % 10] for i in range(args.samples)]
    assert all(spec.cell.index < len(cells) for spec in picks)

    datas: list[RunData] = []
    steps_per_s = []
    for spec in picks:
        settings = spec.settings.model_dump()
        if args.cycles is not None:
            settings["cycles"] = args.cycles
        outcome = execute_run(RunTask(0, settings, spec.seed))
        if outcome.data is None:
            print(outcome.error, file=sys.stderr)
            return 1
        datas.append(outcome.data)
        steps = settings["robots"] * settings["cycles"]
        steps_per_s.append(steps / outcome.duration_s)
        print(
            f"computed {dict(spec.cell.varied)}: {outcome.duration_s:.2f} s, "
            f"{len(outcome.data.snapshots)} snapshot rows, {len(outcome.data.automata)} automata"
        )
    compute = statistics.mean(d.duration_s for d in datas)

    with tempfile.TemporaryDirectory() as directory:
        db = Path(directory) / "bench.db"
        with Storage(db) as storage:
            record, _ = storage.register_experiment(file)
            registered = _size(db)
            coordinator = storage.add_coordinator("local")
            claim_s, store_s = [], []
            for index in range(min(args.stored, len(specs))):
                start = time.perf_counter()
                (run,) = storage.claim_runs(record.experiment_id, coordinator, 1)
                claimed = time.perf_counter()
                stored = storage.finish_run(run.run_id, coordinator, datas[index % len(datas)])
                store_s.append(time.perf_counter() - claimed)
                claim_s.append(claimed - start)
                assert stored
            n = len(store_s)
        grown = _size(db)

    per_run = statistics.mean(claim_s) + statistics.mean(store_s)
    per_1000 = (grown - registered) / n * 1000 + registered / len(specs) * 1000
    p95 = sorted(store_s)[int(0.95 * (n - 1))]
    print()
    print(f"compute per run          {compute:8.2f} s  (mean of {len(datas)} runs)")
    print(
        f"engine throughput        {statistics.mean(steps_per_s):11,.0f} robot-steps/s per worker"
    )
    print(
        f"store per run            {statistics.mean(store_s) * 1000:8.2f} ms  "
        f"(median {statistics.median(store_s) * 1000:.2f}, p95 {p95 * 1000:.2f}; {n} runs)"
    )
    print(f"claim per run            {statistics.mean(claim_s) * 1000:8.2f} ms")
    print(f"coordinator / compute    {100 * per_run / compute:8.2f} %  (target < 5 %)")
    print(
        f"database per 1000 runs   {per_1000 / 1e6:8.1f} MB  (paper study: "
        f"{per_1000 * len(specs) / 1000 / 1e6:.0f} MB for {len(specs)} runs)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())

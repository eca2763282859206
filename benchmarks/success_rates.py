"""Success rates of evolution from scratch, to compare with docs/spec.md §10's reference figures.

Runs Collision Avoidance with the Memory Genome and trivial reproduction (by default p = 5, the
set docs/spec.md §10 measured) over a range of seeds and prints the share of robots with f >= 1
and of runs with at least one such robot, with the spread over batches of 16 seeds.

    .venv/bin/python benchmarks/success_rates.py --seeds 16 --workers 2
    .venv/bin/python benchmarks/success_rates.py --seeds 32 --parents 1
    .venv/bin/python benchmarks/success_rates.py --seeds 32 --set action_restart=every_step
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from marbctl.engine.evolution import run_simulation
from marbctl.engine.settings import Settings


def _one(job: tuple[dict[str, object], int]) -> tuple[int, int, float, float]:
    overrides, seed = job
    settings = Settings.model_validate(overrides)
    r = run_simulation(settings, seed)
    blocked = float(r.collisions.sum()) / (settings.robots * settings.cycles)
    moving = float(r.moving_cycles.sum()) / (settings.robots * settings.cycles)
    return r.successful_robots, settings.robots, blocked, moving


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=16)
    parser.add_argument("--first-seed", type=int, default=1)
    parser.add_argument("--parents", type=int, default=5)
    parser.add_argument("--cycles", type=int, default=80_000)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="any other setting, e.g. action_restart=every_step (repeatable)",
    )
    args = parser.parse_args()
    overrides: dict[str, object] = {
        "task": "collision_avoidance",
        "memory_genome": True,
        "recombination": "trivial",
        "parents": args.parents,
        "cycles": args.cycles,
    }
    for item in args.set:
        name, _, value = item.partition("=")
        overrides[name] = value
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    start = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        results = list(pool.map(_one, [(overrides, s) for s in seeds]))
    wall = time.perf_counter() - start
    robots = np.array([r[0] for r in results])
    total = results[0][1]
    share = robots / total
    print(f"settings: {overrides}")
    print(f"seeds {seeds.start}..{seeds.stop - 1}, {wall:.0f} s wall")
    print(f"successful robots per run: {robots.tolist()}")
    print(
        f"robots with f >= 1: {100 * share.mean():.1f} % "
        f"(± {100 * share.std(ddof=1) / np.sqrt(len(share)):.1f} s.e.)"
    )
    print(f"runs with at least one: {100 * np.mean(robots > 0):.1f} %")
    batches = [share[i : i + 16].mean() for i in range(0, len(share) - 15, 16)]
    if len(batches) > 1:
        print(f"16-seed batches, robots %: {[round(100 * b, 1) for b in batches]}")
    print(f"blocked (counted) cycles: {100 * np.mean([r[2] for r in results]):.1f} % of cycles")
    print(f"moving cycles: {100 * np.mean([r[3] for r in results]):.1f} % of cycles")


if __name__ == "__main__":
    main()

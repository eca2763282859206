"""Speed and memory of the engine: a paper cell all-in, the pymunk ratio, start time, peak RSS.

Run: ``.venv/bin/python benchmarks/bench_engine.py [--quick]``

Measured, in this order:

1. All-in robot-steps per second of one paper cell (Gate Passing, Memory Genome, Cross, p = 5,
   26 robots, 80,000 cycles): ``run_simulation`` from settings and seed to result, evolution
   included, as CPU seconds of this process (and wall seconds); plus the split between the
   compiled kernel and the Python genome work between kernel calls.
2. The pymunk reference engine on the same automata (the cell's final genomes, rays mode): a
   replay of a few hundred cycles, against the kernel replaying the same swarm in rays mode and
   the all-in figure of 1. Skipped if the reference engine is not installed.
3. The cached start of a worker: a fresh interpreter that imports the engine and runs one short
   simulation (numba loading its cached machine code), timed inside and outside the process.
4. Peak resident memory of a worker process that runs the paper cell.
5. The projected wall time of the 2080-run study (MODEL.md §9) on this machine's cores: one run
   of each of the eight sets at p = 1, 5 and 10, weighted like the study's p = 1..10 mix.

CPU time, not wall time, is the figure to compare with the targets when the machine is shared:
other processes inflate the wall time of everything.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import subprocess
import sys
import time
from typing import Any

import numpy as np

from marbctl.engine import swarm as swarm_module
from marbctl.engine.evolution import run_simulation
from marbctl.engine.replay import simulate
from marbctl.engine.settings import Settings
from marbctl.world.field import load_field
from marbctl.world.placement import initial_poses

PAPER_CELL: dict[str, Any] = {
    "task": "gate_passing",
    "memory_genome": True,
    "recombination": "cross",
    "parents": 5,
    "robots": 26,
    "cycles": 80_000,
}
STUDY_RUNS = 2080


def timed_run(settings: Settings, seed: int) -> tuple[float, float, float]:
    """(CPU s, wall s, CPU s inside the kernel) of one run."""
    kernel = [0.0]
    original = swarm_module.Swarm.run

    def run(self: swarm_module.Swarm, *args: Any, **kwargs: Any) -> None:
        start = time.process_time()
        original(self, *args, **kwargs)
        kernel[0] += time.process_time() - start

    swarm_module.Swarm.run = run  # type: ignore[method-assign]
    try:
        cpu = time.process_time()
        wall = time.perf_counter()
        run_simulation(settings, seed)
        return time.process_time() - cpu, time.perf_counter() - wall, kernel[0]
    finally:
        swarm_module.Swarm.run = original  # type: ignore[method-assign]


def all_in(cycles: int, seeds: int) -> float:
    settings = Settings.model_validate({**PAPER_CELL, "cycles": cycles})
    run_simulation(settings.model_copy(update={"cycles": 500}), 0)  # compile or load the kernel
    steps = settings.robots * settings.cycles
    rates = []
    for seed in range(1, seeds + 1):
        cpu, wall, kernel = timed_run(settings, seed)
        rates.append(steps / cpu)
        print(
            f"  seed {seed}: {cpu:.2f} s CPU ({wall:.2f} s wall), kernel {kernel:.2f} s, "
            f"genome work {cpu - kernel:.2f} s: {steps / cpu / 1e6:.2f} M robot-steps/s all-in, "
            f"{steps / kernel / 1e6:.2f} M/s in the kernel"
        )
    best = max(rates)
    print(f"all-in (best of {seeds}): {best / 1e6:.2f} M robot-steps/s per core")
    return best


def pymunk_ratio(cycles: int, replay_cycles: int, all_in_rate: float) -> None:
    if importlib.util.find_spec("marbctl.engine.reference") is None:
        print("pymunk reference: marbctl.engine.reference is not available, skipped")
        return
    settings = Settings.model_validate({**PAPER_CELL, "cycles": cycles, "sensor_mode": "rays"})
    genomes = run_simulation(settings, 1).genomes
    field = load_field(settings.field_name)
    poses = initial_poses(field, settings.robots, np.random.default_rng(2))
    steps = settings.robots * replay_cycles
    simulate(field, poses, genomes, settings, 10, engine="kernel")
    start = time.process_time()
    simulate(field, poses, genomes, settings, replay_cycles, engine="kernel")
    kernel = time.process_time() - start
    start = time.process_time()
    simulate(field, poses, genomes, settings, replay_cycles, engine="pymunk")
    reference = time.process_time() - start
    print(
        f"pymunk reference: {steps / reference:,.0f} robot-steps/s; kernel replay in rays mode "
        f"{steps / kernel / 1e6:.2f} M/s ({reference / kernel:.0f}x); all-in kernel engine "
        f"{all_in_rate / (steps / reference):.0f}x the reference"
    )


_START = (
    "import time; t = time.perf_counter(); c = time.process_time()\n"
    "from marbctl.engine.evolution import run_simulation\n"
    "from marbctl.engine.settings import Settings\n"
    "run_simulation(Settings(robots=4, cycles=100), 0)\n"
    "print(time.perf_counter() - t, time.process_time() - c)\n"
)


def cached_start() -> None:
    subprocess.run([sys.executable, "-c", _START], check=True, capture_output=True)  # warm
    inside = []
    cpu = []
    outside = []
    for _ in range(3):
        start = time.perf_counter()
        out = subprocess.run(
            [sys.executable, "-c", _START], check=True, capture_output=True, text=True
        ).stdout
        outside.append(time.perf_counter() - start)
        wall, used = (float(v) for v in out.split())
        inside.append(wall)
        cpu.append(used)
    print(
        f"cached worker start: {min(inside):.2f} s from import to the first run's result, "
        f"{min(cpu):.2f} s of it CPU ({min(outside):.2f} s with the interpreter's own start)"
    )


_RSS = (
    "import resource\n"
    "from marbctl.engine.evolution import run_simulation\n"
    "from marbctl.engine.settings import Settings\n"
    "run_simulation(Settings.model_validate({cell}), 1)\n"
    "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)\n"
)


def peak_rss(cycles: int) -> None:
    script = _RSS.format(cell=repr({**PAPER_CELL, "cycles": cycles}))
    out = subprocess.run(
        [sys.executable, "-c", script], check=True, capture_output=True, text=True
    ).stdout
    print(f"peak RSS of a worker running the paper cell: {int(out.strip()) / 1024:.0f} MB")


def study(cycles: int) -> None:
    # Time one run per set at p = 1, 5, 10; p = 2..10 take about the time of p = 5 and p = 10
    # (reproduction costs the same for every p > 1 but the group size), so weight
    # p = 1 once, p = 5 five times (2..6) and p = 10 four times (7..10).
    weights = {1: 1, 5: 5, 10: 4}
    total = 0.0
    for memory in (False, True):
        for task in ("collision_avoidance", "gate_passing"):
            for recombination in ("trivial", "cross"):
                for p, w in weights.items():
                    settings = Settings(
                        memory_genome=memory,
                        task=task,
                        recombination=recombination,
                        parents=p,
                        cycles=cycles,
                    )
                    cpu, _, _ = timed_run(settings, 7)
                    total += w * cpu
    per_run = total / (8 * sum(weights.values())) * (80_000 / cycles)
    cores = os.cpu_count() or 1
    hours = STUDY_RUNS * per_run / cores / 3600
    print(
        f"study projection: {per_run:.2f} CPU s per 80,000-cycle run on average, "
        f"{STUDY_RUNS} runs on {cores} cores: {60 * hours:.0f} min"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="shorter runs (20,000 cycles)")
    args = parser.parse_args()
    cycles = 20_000 if args.quick else 80_000
    print(f"cores: {os.cpu_count()}, load average: {os.getloadavg()[0]:.1f}")
    rate = all_in(cycles, 1 if args.quick else 3)
    pymunk_ratio(cycles, 100 if args.quick else 300, rate)
    cached_start()
    peak_rss(cycles)
    study(cycles // 4)


if __name__ == "__main__":
    main()

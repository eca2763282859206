"""What mating by encounter costs beside the clock: the same cells and seeds, side by side.

Run: ``.venv/bin/python benchmarks/bench_mating.py [--seeds N] [--repeat R] [--quick]
[--parents P] [--parts] [--only CELL]``

One process runs every cell of the paper's eight sets (Memory Genome x task x recombination) at
p = 5 with ``mating = "clock"`` and ``mating = "encounter"`` (the default range), seed after seed,
the two modes alternating which goes first, so that the load of a shared machine hits both
alike. Per mode it prints CPU seconds per 80,000-cycle run, the kernel's share, its calls per
run and its CPU time per robot-step, and the ratio of encounter to clock; then each cell's CPU
seconds per run in both modes and their ratio, with a bootstrap interval over the seeds.
A run is a pure function of its settings and seed, so with ``--repeat R`` each one is run R
times, the modes alternating, and its figures are those of its cheapest repetition: the one
least disturbed by the other processes of a shared machine, whose speed swings by tens of per
cent within minutes.

The two modes evolve different swarms (a robot that drives costs the kernel more than one that
stands still), so the ratio of whole runs mixes what the encounters cost with what evolves: the
kernel's time per robot-step and the time outside it (per kernel call) separate the two, and each
cell's line gives the share of robot-steps in which its robots drove in both modes.

``--parts`` instead splits one cell's runs (Gate Passing, Cross, Memory Genome, p = 5, over the
seeds) into what takes their time in each mode. The kernel makes each cycle's genome events
itself, so each run is made twice: as it is, for its CPU time and its kernel calls, and with the
events left to the caller (``_Run(defer=True)``: the same run), whose kernel time is the cycles'
own work and whose calls of the events from Python time the genome events (an upper bound: each
call from Python adds the passing of the kernel's groups, some 10-20 us). The rest of the run as
it is, beyond those two, is the calls' own cost and the Python between them.
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable
from statistics import mean
from typing import Any

import numpy as np

from marbctl.engine import kernel
from marbctl.engine.evolution import _Run, run_simulation
from marbctl.engine.settings import Settings
from marbctl.engine.swarm import Swarm

CYCLES = 80_000
MODES = ("clock", "encounter")

inside = [0.0, 0]
compiled_run_cycles = kernel.compiled_run_cycles


def timing(*args: Any) -> Callable[..., int]:
    """The kernel's compiled code for these arguments, timed into ``inside``."""
    run_cycles = compiled_run_cycles(*args)

    def timed(*args: Any) -> int:
        start = time.process_time()
        reached: int = run_cycles(*args)
        inside[0] += time.process_time() - start
        inside[1] += 1
        return reached

    return timed


def run(settings: Settings, seed: int, defer: bool = False) -> dict[str, float]:
    """CPU seconds of a run and of its kernel, its kernel calls and its moving robot-steps;
    with ``defer``, the genome events left to the caller (the same run)."""
    inside[0] = 0.0
    inside[1] = 0
    start = time.process_time()
    result = _Run(settings, seed, None, defer=defer).run()
    return {
        "cpu": time.process_time() - start,
        "kernel": inside[0],
        "calls": inside[1],
        "moving": float(result.moving_cycles.sum()),
    }


def timed_events() -> list[float]:
    """Wrap the genome events called from Python so that their CPU time and calls add up in the
    returned ``[seconds, calls]`` (the wrapper stays for the process)."""
    spent = [0.0, 0.0]
    original = Swarm.cycle_events

    def wrapped(self: Swarm, t: int) -> bool:
        start = time.process_time()
        try:
            return original(self, t)
        finally:
            spent[0] += time.process_time() - start
            spent[1] += 1

    Swarm.cycle_events = wrapped  # type: ignore[method-assign]
    return spent


def parts(seeds: int, parents: int, cycles: int) -> None:
    """Print where each mode's time goes in the Gate Passing Cross Memory Genome cell."""
    spent = timed_events()
    names = ("the run", "kernel calls", "cycles' own work", "genome events", "events' calls")
    totals = {m: dict.fromkeys(names, 0.0) for m in MODES}
    for seed in range(1, seeds + 1):
        for mode in MODES if seed % 2 else MODES[::-1]:
            settings = Settings(
                memory_genome=True,
                task="gate_passing",
                recombination="cross",
                parents=parents,
                cycles=cycles,
                mating=mode,
            )
            r = run(settings, seed)
            spent[0] = spent[1] = 0
            deferred = run(settings, seed, defer=True)
            for name, value in zip(
                names,
                (r["cpu"], r["calls"], deferred["kernel"], spent[0], spent[1]),
                strict=True,
            ):
                totals[mode][name] += value / seeds
    print(
        f"\nwhere the time goes: gate passing, Cross, Memory Genome, p = {parents}, "
        f"seeds 1..{seeds}, {cycles:,} cycles (per run; CPU-s but for the calls):"
    )
    print(f"  {'part':<18}" + "".join(f"{m:>14}" for m in MODES))
    for name in names:
        print(f"  {name:<18}" + "".join(f"{totals[m][name]:>14.3f}" for m in MODES))
    rest = [
        totals[m]["the run"] - totals[m]["cycles' own work"] - totals[m]["genome events"]
        for m in MODES
    ]
    print(f"  {'the rest':<18}" + "".join(f"{x:>14.3f}" for x in rest))


def ratio_interval(
    clock: list[float], encounter: list[float], rng: np.random.Generator, resamples: int = 2000
) -> tuple[float, float]:
    """A percentile bootstrap interval of a cell's encounter / clock ratio of mean CPU seconds,
    resampling its seeds (each seed's two runs together): how far the seeds' swarms, which
    evolve differently, move the ratio."""
    c, e = np.array(clock), np.array(encounter)
    picks = rng.integers(len(c), size=(resamples, len(c)))
    low, high = np.percentile(e[picks].mean(axis=1) / c[picks].mean(axis=1), [2.5, 97.5])
    return float(low), float(high)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=2, help="seeds per cell (default: 2)")
    parser.add_argument("--parents", type=int, default=5, help="parent group size (default 5)")
    parser.add_argument(
        "--repeat", type=int, default=1, help="runs of each run, the cheapest kept (default: 1)"
    )
    parser.add_argument("--quick", action="store_true", help="shorter runs (20,000 cycles)")
    parser.add_argument(
        "--parts", action="store_true", help="where one cell's time goes in each mode, instead"
    )
    parser.add_argument(
        "--only", default="", help="only the cells whose name contains this (e.g. 'trivial, MG on')"
    )
    args = parser.parse_args()
    cycles = 20_000 if args.quick else CYCLES
    kernel.compiled_run_cycles = timing
    run_simulation(Settings(cycles=500, mating="encounter"), 0)
    print(f"cores: {os.cpu_count()}, load average: {os.getloadavg()[0]:.1f}")
    if args.parts:
        parts(args.seeds, args.parents, cycles)
        print(f"\nload average at the end: {os.getloadavg()[0]:.1f}")
        return
    cells: dict[str, dict[str, list[dict[str, float]]]] = {}
    round_ = 0
    for memory in (False, True):
        for task in ("collision_avoidance", "gate_passing"):
            for recombination in ("trivial", "cross"):
                cell = f"{task}, {recombination}, MG {'on' if memory else 'off'}"
                if args.only not in cell:
                    continue
                times = cells.setdefault(cell, {m: [] for m in MODES})
                for seed in range(1, args.seeds + 1):
                    repetitions: dict[str, list[dict[str, float]]] = {m: [] for m in MODES}
                    for _ in range(args.repeat):
                        for mode in MODES if round_ % 2 == 0 else MODES[::-1]:
                            settings = Settings(
                                memory_genome=memory,
                                task=task,
                                recombination=recombination,
                                parents=args.parents,
                                cycles=cycles,
                                mating=mode,
                            )
                            repetitions[mode].append(run(settings, seed))
                        round_ += 1
                    for mode in MODES:
                        measured = min(repetitions[mode], key=lambda r: r["cpu"])
                        times[mode].append(measured)
    results = {m: [r for runs in cells.values() for r in runs[m]] for m in MODES}
    steps = 26 * cycles
    print(
        f"\n{len(results['clock'])} runs per mode of {cycles:,} cycles, p = {args.parents} "
        f"({len(cells)} sets x seeds; the cheapest of {args.repeat} repetitions of each):"
    )
    print(
        f"  {'mode':<10}{'CPU-s/run':>10}{'kernel':>8}{'calls/run':>11}"
        f"{'kernel ns/robot-step':>22}{'outside, us/call':>18}"
    )
    cpu = {}
    for mode in MODES:
        runs = results[mode]
        cpu[mode] = mean(r["cpu"] for r in runs)
        kernel_cpu = mean(r["kernel"] for r in runs)
        calls = mean(r["calls"] for r in runs)
        print(
            f"  {mode:<10}{cpu[mode]:>10.2f}{100 * kernel_cpu / cpu[mode]:>7.0f}%{calls:>11.0f}"
            f"{1e9 * kernel_cpu / steps:>22.1f}{1e6 * (cpu[mode] - kernel_cpu) / calls:>18.1f}"
        )
    print(f"  encounter / clock: {cpu['encounter'] / cpu['clock']:.2f}x per run")
    rng = np.random.default_rng(2009)
    print(
        f"\n  {'cell (CPU-s per run)':<38}{'clock':>7}{'encounter':>11}{'ratio':>7}"
        f"  {'95 % over seeds':>16}{'moving % clock / enc':>22}"
    )
    for cell, times in cells.items():
        clock_cpu = [r["cpu"] for r in times["clock"]]
        encounter_cpu = [r["cpu"] for r in times["encounter"]]
        clock, encounter = mean(clock_cpu), mean(encounter_cpu)
        low, high = ratio_interval(clock_cpu, encounter_cpu, rng)
        moving = {m: mean(r["moving"] for r in times[m]) for m in MODES}
        shares = f"{100 * moving['clock'] / steps:.1f} / {100 * moving['encounter'] / steps:.1f}"
        print(
            f"  {cell:<38}{clock:>7.2f}{encounter:>11.2f}{encounter / clock:>7.2f}"
            f"{f'[{low:.2f}, {high:.2f}]':>18}{shares:>22}"
        )
    print(f"\nload average at the end: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()

"""Median time per ``mutate`` and per ``cross`` (4 parents) on automata of evolved sizes, and
per child of the engine's Cross (marbctl.engine.arena.Arena.cross) on the same groups and draws.

Run: ``.venv/bin/python benchmarks/bench_genome.py [--quick]``

Two situations are timed:

- A population as in a run: 26 genomes, each mutated every "100 cycles" and reproduced with
  Cross every "200 cycles" from a group of itself and its 3 ring neighbours, with random
  fitness. One population per size L = 1..10: genomes are grown from the empty one by mutation
  to L states, and a later result is kept only if it has L - 1 to L states, at most 2
  transitions per state and conditions of at most 15 nodes (else discarded after timing).
  Relatives share state objects, as they do in a run. The engine's Cross takes the same groups
  with the same draws (copies of the generator), all 26 in one call as under the clock and one
  group a call as under mating by encounter, its genomes compiled beforehand as a run's are;
  every child is checked equal to ``cross``'s.
- Fresh genomes: every call gets automata that share nothing with any other (a pickle round
  trip), so nothing cached or shared helps: the worst case.

Times are this thread's CPU time (``time.thread_time_ns``) minus the clock's own median cost, so
time spent waiting for a core on a busy machine does not count (sharing caches with other
processes still does).
"""

from __future__ import annotations

import argparse
import copy
import pickle
import statistics
import time

import numpy as np

from marbctl.engine.arena import Arena
from marbctl.engine.genome import from_genome, to_genome
from marbctl.model.automaton import EMPTY, Automaton
from marbctl.model.mutation import mutate
from marbctl.model.recombination import cross

ROBOTS = 26
PARENTS = 4
MAX_STATES = 10
MAX_TRANSITIONS_PER_STATE = 2
MAX_CONDITION_NODES = 15


def within_bounds(a: Automaton, size: int) -> bool:
    """Whether an automaton has the sizes the benchmark is about (size - 1 to size states)."""
    n = len(a.states)
    return (
        max(1, size - 1) <= n <= size
        and a.n_transitions <= MAX_TRANSITIONS_PER_STATE * n
        and all(t.cond.size <= MAX_CONDITION_NODES for s in a.states for t in s.transitions)
    )


def fresh(a: Automaton) -> Automaton:
    """An equal automaton that shares no object (and nothing cached) with ``a``."""
    copy: Automaton = pickle.loads(pickle.dumps(a))
    return copy


def _clock_cost() -> int:
    """Median ns between two consecutive readings of the clock."""
    clock = time.thread_time_ns
    samples = []
    for _ in range(5000):
        t0 = clock()
        samples.append(clock() - t0)
    return int(statistics.median(samples))


CLOCK = time.thread_time_ns
CLOCK_COST = _clock_cost()


def summary(name: str, us: list[float]) -> str:
    """One line: median, mean and deciles of per-call times in µs."""
    q = statistics.quantiles(us, n=10)
    return (
        f"{name:<40} median {statistics.median(us):6.2f} µs   mean {statistics.fmean(us):6.2f}"
        f"   p10 {q[0]:6.2f}   p90 {q[-1]:6.2f}   ({len(us)} calls)"
    )


def grown(rng: np.random.Generator, size: int) -> Automaton:
    """A genome grown by mutation from the empty one to ``size`` states, then mutated on."""
    a = EMPTY
    while len(a.states) < size:
        b, _, _ = mutate(a, rng)
        if len(a.states) <= len(b.states) <= size:
            a = b
    for _ in range(30 * size):
        b, _, _ = mutate(a, rng)
        if within_bounds(b, size):
            a = b
    return a


def calibration() -> float:
    """Median µs of one ``random_raw()`` call: 0.25 on this machine when it is otherwise idle."""
    rng = np.random.default_rng(0)
    raw = rng.bit_generator.random_raw
    clock = time.perf_counter_ns
    samples = []
    for _ in range(2000):
        t0 = clock()
        for _ in range(10):
            raw()
        samples.append((clock() - t0) / 10_000)
    return statistics.median(samples)


def population(
    rng: np.random.Generator, size: int, rounds: int, warmup: int
) -> tuple[list[float], list[float], list[float], list[float], list[Automaton]]:
    """Evolve one population; returns per-call µs after warm-up of mutate, of cross, and of the
    engine's Cross per child (all groups in one call, and one group per call), and genomes."""
    clock = CLOCK
    limits = [size] * ROBOTS
    genomes = [grown(rng, size) for _ in range(ROBOTS)]
    arena = Arena()  # the engine's, as a swarm keeps one
    groups = [[(i + d) % ROBOTS for d in (0, 1, -1, 2)] for i in range(ROBOTS)]
    rows = np.array(groups, dtype=np.int64)
    sizes = np.full(ROBOTS, PARENTS, dtype=np.int64)
    t_mutate: list[float] = []
    t_cross: list[float] = []
    t_batched: list[float] = []
    t_single: list[float] = []
    seen: list[Automaton] = []
    for r in range(rounds):
        for _ in range(2):  # two mutations per reproduction
            for i, a in enumerate(genomes):
                t0 = clock()
                b, _, _ = mutate(a, rng)
                t1 = clock()
                if r >= warmup:
                    t_mutate.append((t1 - t0 - CLOCK_COST) / 1000)
                if within_bounds(b, limits[i]):
                    genomes[i] = b
        fitness = rng.integers(-10, 20, ROBOTS).tolist()
        values = [[fitness[j] for j in group] for group in groups]
        # The engine's Cross from the same draws: the genomes are in the arena already in a run
        # (the operators append them), so here too before the clock starts.
        held = np.array([arena.add(to_genome(a)) for a in genomes], dtype=np.int64)
        weights = np.array(values, dtype=np.float64)
        batched_rng, single_rng = copy.deepcopy(rng), copy.deepcopy(rng)
        t0 = clock()
        batched, _ = arena.cross(held, rows, sizes, weights, batched_rng)
        t1 = clock()
        if r >= warmup:
            t_batched.append((t1 - t0 - CLOCK_COST) / 1000 / ROBOTS)
        children = []
        for i, group in enumerate(groups):
            t0 = clock()
            child = cross([genomes[j] for j in group], values[i], rng)
            t1 = clock()
            (single,), _ = arena.cross(
                held, rows[i : i + 1], sizes[i : i + 1], weights[i : i + 1], single_rng
            )
            t2 = clock()
            if r >= warmup:
                t_cross.append((t1 - t0 - CLOCK_COST) / 1000)
                t_single.append((t2 - t1 - CLOCK_COST) / 1000)
            built = [from_genome(arena.genome(int(g))) for g in (batched[i], single)]
            if not child == built[0] == built[1]:
                raise AssertionError("the engine's Cross differs from cross")
            children.append(child if within_bounds(child, limits[i]) else genomes[i])
        genomes = children
        if r >= warmup and r % 5 == 0:
            seen.extend(genomes)
    return t_mutate, t_cross, t_batched, t_single, seen


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a short smoke run")
    args = parser.parse_args()
    rounds, warmup = (12, 4) if args.quick else (60, 20)

    before = calibration()
    rng = np.random.default_rng(2009)
    t_mutate: list[float] = []
    t_cross: list[float] = []
    t_batched: list[float] = []
    t_single: list[float] = []
    genomes: list[Automaton] = []
    by_size: list[str] = []
    for size in range(1, MAX_STATES + 1):
        m, c, batched, single, g = population(rng, size, rounds, warmup)
        t_mutate += m
        t_cross += c
        t_batched += batched
        t_single += single
        genomes += g
        by_size.append(f"{size}: {statistics.median(m):.1f} / {statistics.median(c):.1f}")
    genomes = [a for a in genomes if a.states]
    states = [len(a.states) for a in genomes]
    transitions = [a.n_transitions for a in genomes]
    nodes = [t.cond.size for a in genomes for s in a.states for t in s.transitions]
    print(
        f"genomes: states mean {statistics.fmean(states):.1f} (1..{max(states)}), "
        f"transitions mean {statistics.fmean(transitions):.1f} (max {max(transitions)}), "
        f"condition nodes mean {statistics.fmean(nodes):.1f} (max {max(nodes)})"
    )
    print(summary("mutate (population)", t_mutate))
    print(summary(f"cross, {PARENTS} parents (population)", t_cross))
    print(summary(f"engine's Cross, {ROBOTS} groups a call, per child", t_batched))
    print(summary("engine's Cross, one group a call", t_single))
    print("median µs mutate / cross by population size (states):", ", ".join(by_size))

    clock = CLOCK
    cold_mutate: list[float] = []
    cold_cross: list[float] = []
    for k in range(len(genomes)):
        a = fresh(genomes[k])
        t0 = clock()
        mutate(a, rng)
        cold_mutate.append((clock() - t0 - CLOCK_COST) / 1000)
        group = [fresh(genomes[(k + d) % len(genomes)]) for d in range(PARENTS)]
        f = rng.integers(-10, 20, PARENTS).tolist()
        t0 = clock()
        cross(group, f, rng)
        cold_cross.append((clock() - t0 - CLOCK_COST) / 1000)
    print(summary("mutate (fresh genomes)", cold_mutate))
    print(summary(f"cross, {PARENTS} parents (fresh genomes)", cold_cross))
    after = calibration()
    print(
        f"calibration: one random_raw() call took {before:.3f} µs before and {after:.3f} µs after"
        " (about 0.25 µs on an idle machine; larger values mean a busy machine)"
    )


if __name__ == "__main__":
    main()

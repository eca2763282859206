"""Median time per ``mutate`` and per ``cross`` (4 parents) on automata of evolved sizes.

Run: ``.venv/bin/python benchmarks/bench_genome.py [--quick]``

Two situations are timed:

- A population as in a run: 26 genomes, starting empty, each mutated every "100 cycles" and
  reproduced with Cross every "200 cycles" from a group of itself and its 3 ring neighbours, with
  random fitness. Genomes are kept to 1-10 states (a per-robot limit drawn uniformly), at most
  2 transitions per state and conditions of at most 15 nodes: a result beyond these bounds is
  discarded after timing. Relatives share state objects, as they do in a run.
- Fresh genomes: every call gets automata that share nothing with any other (a pickle round
  trip), so nothing cached or shared helps: the worst case.
"""

from __future__ import annotations

import argparse
import pickle
import statistics
import time

import numpy as np

from marbctl.model.automaton import EMPTY, Automaton
from marbctl.model.mutation import mutate
from marbctl.model.recombination import cross

ROBOTS = 26
PARENTS = 4
MAX_STATES = 10
MAX_TRANSITIONS_PER_STATE = 2
MAX_CONDITION_NODES = 15


def within_bounds(a: Automaton, max_states: int) -> bool:
    """Whether an automaton has the sizes the benchmark is about."""
    n = len(a.states)
    return (
        n <= max_states
        and a.n_transitions <= MAX_TRANSITIONS_PER_STATE * n
        and all(t.cond.size <= MAX_CONDITION_NODES for s in a.states for t in s.transitions)
    )


def fresh(a: Automaton) -> Automaton:
    """An equal automaton that shares no object (and nothing cached) with ``a``."""
    copy: Automaton = pickle.loads(pickle.dumps(a))
    return copy


def summary(name: str, us: list[float]) -> str:
    """One line: median, mean and deciles of per-call times in µs."""
    q = statistics.quantiles(us, n=10)
    return (
        f"{name:<40} median {statistics.median(us):6.2f} µs   mean {statistics.fmean(us):6.2f}"
        f"   p10 {q[0]:6.2f}   p90 {q[-1]:6.2f}   ({len(us)} calls)"
    )


def population(
    rng: np.random.Generator, rounds: int, warmup: int
) -> tuple[list[float], list[float], list[Automaton]]:
    """Evolve one population; returns per-call µs of mutate and cross after warm-up, and genomes."""
    clock = time.perf_counter_ns
    limits = rng.integers(1, MAX_STATES + 1, ROBOTS).tolist()
    genomes = [EMPTY] * ROBOTS
    t_mutate: list[float] = []
    t_cross: list[float] = []
    seen: list[Automaton] = []
    for r in range(rounds):
        for _ in range(2):  # two mutations per reproduction
            for i, a in enumerate(genomes):
                t0 = clock()
                b, _, _ = mutate(a, rng)
                t1 = clock()
                if r >= warmup:
                    t_mutate.append((t1 - t0) / 1000)
                if (b.states or not a.states) and within_bounds(b, limits[i]):
                    genomes[i] = b
        fitness = rng.integers(-10, 20, ROBOTS).tolist()
        children = []
        for i in range(ROBOTS):
            group = [genomes[(i + d) % ROBOTS] for d in (0, 1, -1, 2)]
            f = [fitness[(i + d) % ROBOTS] for d in (0, 1, -1, 2)]
            t0 = clock()
            child = cross(group, f, rng)
            t1 = clock()
            if r >= warmup:
                t_cross.append((t1 - t0) / 1000)
            children.append(child if within_bounds(child, limits[i]) else genomes[i])
        genomes = children
        if r >= warmup and r % 10 == 0:
            seen.extend(genomes)
    return t_mutate, t_cross, seen


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a short smoke run")
    args = parser.parse_args()
    runs, rounds, warmup = (1, 150, 50) if args.quick else (4, 400, 100)

    rng = np.random.default_rng(2009)
    t_mutate: list[float] = []
    t_cross: list[float] = []
    genomes: list[Automaton] = []
    for _ in range(runs):
        m, c, g = population(rng, rounds, warmup)
        t_mutate += m
        t_cross += c
        genomes += g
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

    clock = time.perf_counter_ns
    cold_mutate: list[float] = []
    cold_cross: list[float] = []
    for k in range(len(genomes)):
        a = fresh(genomes[k])
        t0 = clock()
        mutate(a, rng)
        cold_mutate.append((clock() - t0) / 1000)
        group = [fresh(genomes[(k + d) % len(genomes)]) for d in range(PARENTS)]
        f = rng.integers(-10, 20, PARENTS).tolist()
        t0 = clock()
        cross(group, f, rng)
        cold_cross.append((clock() - t0) / 1000)
    print(summary("mutate (fresh genomes)", cold_mutate))
    print(summary(f"cross, {PARENTS} parents (fresh genomes)", cold_cross))


if __name__ == "__main__":
    main()

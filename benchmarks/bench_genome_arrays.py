"""The operators over array genomes (marbctl.engine.genome) beside the model's, on evolved genomes.

Run: ``.venv/bin/python benchmarks/bench_genome_arrays.py [--seeds N] [--cycles C]``

The genomes are a run's final population (Gate Passing, Cross, Memory Genome, p = 5, 26 robots,
C cycles, seeds 1..N). Per seed it times, in this process's CPU time:

- a mutation: ``model.mutation.mutated`` on the automata; ``engine.genome.mutate_arrays`` called
  from compiled code, as an engine with array genomes would call it; and ``mutated_genome``, the
  same compiled function called from Python (what every call pays for its arguments' boxing);
- a Cross child of a group of 5 ring neighbours: ``recombination.cross_parent``, and
  ``cross_arrays`` from compiled code and through ``crossed_genome`` from Python;
- the clock's mutation event, 200 times over: every robot mutated by the model (``mutated``,
  automata only: nothing compiled for the kernel) and in the engine's genome arena
  (``engine.arena.Arena.mutate``: one compiled call for the 26 robots, the mutants compiled for
  the kernel on the way);
- the clock's reproduction event under Cross, 200 times over: every robot's child of its group
  of 5 ring neighbours by the model (``cross_parent``) and in the arena (``Arena.cross``: one
  compiled call for the 26 groups, the children compiled);
- the operators as the kernel's genome events call them, in compiled loops over the arena: a
  mutation (``arena.mutate_one``, every robot in each of the 200 events' values), beside the
  parts of its general path, reading the genome out (``extract``) and mutating the arrays
  (``mutate_arrays``), which only M2 and M3 take (the others change the state or the condition
  where it lies in the arena);
  and a Cross child (``arena.cross_child``); beside them, what an allocation of a small array
  costs in compiled code.

Every result is checked against the model's before the timing. The ratio that matters is the
compiled loop's against the model's: called from Python, the compiled operators gain nothing.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np
from numba import njit

from marbctl.engine.arena import (
    Arena,
    Arrays,
    cross_child,
    cross_draws_of,
    extract,
    grown,
    mutate_one,
)
from marbctl.engine.evolution import run_simulation
from marbctl.engine.genome import (
    cross_arrays,
    crossed_genome,
    from_genome,
    mutate_arrays,
    mutated_genome,
    stack,
    to_genome,
)
from marbctl.engine.settings import Settings
from marbctl.model.mutation import mutated
from marbctl.model.recombination import cross_parent

PARENTS = 5

# The compiled loops below are not cached: numba's cache checks only this file, and they compile
# in the package's operators, so a cache would time the operators of whatever tree (or revision,
# with PYTHONPATH) compiled it first.


@njit
def _allocations(n: int) -> int:
    total = 0
    for i in range(n):
        a = np.empty(6, dtype=np.int32)
        b = np.empty((6, 3), dtype=np.int32)
        c = np.empty(7, dtype=np.int64)
        a[0] = b[0, 0] = c[0] = i
        total += a[0] + b[0, 0] + c[0]
    return total


@njit
def _extracts(a: Arrays, held: np.ndarray, repeats: int) -> int:
    states = 0
    for _ in range(repeats):
        for g in held:
            states += len(extract(a, g)[0])
    return states


@njit
def _extracted_mutations(a: Arrays, held: np.ndarray, xs: np.ndarray) -> int:
    changed = 0
    for e in range(len(xs)):
        for k in range(len(held)):
            s, f, t, st, n, initial = extract(a, held[k])
            changed += mutate_arrays(s, f, t, st, n, initial, xs[e, k], True)[6]
    return changed


@njit
def _arena_mutations(a: Arrays, held: np.ndarray, xs: np.ndarray) -> int:
    # Each event (row of xs) mutates every robot, its mutants appended from the same rows on.
    start = a.used.copy()
    total = 0
    for e in range(len(xs)):
        a.used[:] = start
        for k in range(len(held)):
            total += mutate_one(a, held[k], xs[e, k], True)
    a.used[:] = start
    return total


@njit
def _arena_children(
    a: Arrays,
    held: np.ndarray,
    rows: np.ndarray,
    sizes: np.ndarray,
    values: np.ndarray,
    raw: np.ndarray,
    repeats: int,
) -> int:
    start = a.used.copy()
    total = 0
    for _ in range(repeats):
        a.used[:] = start
        at = 0
        for g in range(len(sizes)):
            child, top = cross_child(a, held, rows[g], sizes[g], values[g], raw, at)
            total += child + top
            at += cross_draws_of(a.genomes, held, rows[g], sizes[g])
    a.used[:] = start
    return total


@njit
def _mutations(g: tuple, xs: np.ndarray) -> int:  # type: ignore[type-arg]
    changed = 0
    for x in xs:
        changed += mutate_arrays(g[0], g[1], g[2], g[3], g[4], g[5], x, True)[6]
    return changed


@njit
def _children(group: tuple, fitness: np.ndarray, u: np.ndarray, repeats: int) -> int:  # type: ignore[type-arg]
    states = 0
    for _ in range(repeats):
        child = cross_arrays(group[0], group[1], group[2], group[3], group[4], group[5], fitness, u)
        states += len(child[0])
    return states


def per_call(work: Callable[[], object], calls: int) -> float:
    """Microseconds of CPU time per call of ``work()``, which makes ``calls`` calls: the best of
    three, so that the model's caches (each automaton's shape and index) are warm, as a run's
    are."""
    best = float("inf")
    for _ in range(3):
        start = time.process_time()
        work()
        best = min(best, time.process_time() - start)
    return best / calls * 1e6


def measure(seed: int, cycles: int) -> str:
    """The figures of one seed's population, as a line per operator."""
    settings = Settings(
        task="gate_passing",
        recombination="cross",
        memory_genome=True,
        parents=PARENTS,
        cycles=cycles,
    )
    result = run_simulation(settings, seed)
    automata = list(result.genomes)
    genomes = [to_genome(a) for a in automata]
    n = len(automata)
    xs = np.random.default_rng(seed).bit_generator.random_raw(20_000)
    values = xs.tolist()
    for k, x in enumerate(values[:2_000]):
        got, changed = mutated_genome(genomes[k % n], x)
        expected = mutated(automata[k % n], x)
        assert from_genome(got) == expected and changed == (expected is not automata[k % n])

    def model_mutations() -> None:
        for k, x in enumerate(values):
            mutated(automata[k % n], x)

    def compiled_mutations() -> None:
        for g in genomes:
            _mutations(tuple(g), xs[:2_000])

    def boxed_mutations() -> None:
        for k, x in enumerate(values):
            mutated_genome(genomes[k % n], x)

    model = per_call(model_mutations, 20_000)
    loop = per_call(compiled_mutations, 2_000 * n)
    boxed = per_call(boxed_mutations, 20_000)

    fitness = result.fitness.tolist()
    groups = [[(i + d) % n for d in range(PARENTS)] for i in range(n)]
    stacked = [stack([genomes[j] for j in g]) for g in groups]
    weights = [np.array([fitness[j] for j in g]) for g in groups]
    draws = [np.random.default_rng(seed).random(1 + int(s.sizes.max())) for s in stacked]
    for g in groups:
        parents = [automata[j] for j in g]
        f = [fitness[j] for j in g]
        expected, top = cross_parent(parents, f, np.random.default_rng(seed))
        got, got_top = crossed_genome([genomes[j] for j in g], f, np.random.default_rng(seed))
        assert (got_top, from_genome(got)) == (top, expected)

    def model_cross() -> None:
        rng = np.random.default_rng(seed)
        for _ in range(20):
            for g in groups:
                cross_parent([automata[j] for j in g], [fitness[j] for j in g], rng)

    def compiled_cross() -> None:
        for s, w, u in zip(stacked, weights, draws, strict=True):
            _children(tuple(s[:-1]), w, u, 200)

    def boxed_cross() -> None:
        rng = np.random.default_rng(seed)
        for _ in range(20):
            for g in groups:
                crossed_genome([genomes[j] for j in g], [fitness[j] for j in g], rng)

    events = np.random.default_rng(seed).bit_generator.random_raw((200, n))
    robots = np.arange(n)
    arena = Arena()
    start = np.array([arena.add(g) for g in genomes], dtype=np.int64)

    def model_events() -> None:
        population = list(automata)
        for xs_event in events.tolist():
            for r, x in enumerate(xs_event):
                population[r] = mutated(population[r], x)

    def arena_events() -> None:
        held = start.copy()
        for xs_event in events:
            arena.mutate(held, robots, xs_event)

    rows = np.array(groups, dtype=np.int64)
    sizes = np.full(n, PARENTS, dtype=np.int64)
    values = np.array([[fitness[j] for j in g] for g in groups])
    group_values = values.tolist()
    children, _ = arena.cross(start, rows, sizes, values, np.random.default_rng(seed))
    model_rng = np.random.default_rng(seed)
    crossed = [
        cross_parent([automata[j] for j in g], v, model_rng)
        for g, v in zip(groups, group_values, strict=True)
    ]
    assert [from_genome(arena.genome(int(c))) for c in children] == [a for a, _ in crossed]

    def model_reproduction() -> None:
        rng = np.random.default_rng(seed)
        for _ in range(200):
            for g, v in zip(groups, group_values, strict=True):
                cross_parent([automata[j] for j in g], v, rng)

    def arena_reproduction() -> None:
        rng = np.random.default_rng(seed)
        for _ in range(200):
            arena.cross(start, rows, sizes, values, rng)

    # Room for a repetition's mutants and children, each appended from the same rows on.
    for _ in range(3):
        arena.arrays = grown(arena.arrays)
    a = arena.arrays
    raw = np.random.default_rng(seed).bit_generator.random_raw(200_000)
    extracts = per_call(lambda: _extracts(a, start, 200), 200 * n)
    extracted = per_call(lambda: _extracted_mutations(a, start, events), 200 * n)
    arena_mutations = per_call(lambda: _arena_mutations(a, start, events), 200 * n)
    arena_children = per_call(
        lambda: _arena_children(a, start, rows, sizes, values, raw, 200), 200 * n
    )
    allocation = per_call(lambda: _allocations(100_000), 300_000)
    event_model = per_call(model_events, 200)
    reproduction_model = per_call(model_reproduction, 200)
    reproduction_arena = per_call(arena_reproduction, 200)
    event_arena = per_call(arena_events, 200)
    cross_model = per_call(model_cross, 20 * n)
    cross_loop = per_call(compiled_cross, 200 * n)
    cross_boxed = per_call(boxed_cross, 20 * n)
    states = np.mean([len(a.states) for a in automata])
    transitions = np.mean([a.n_transitions for a in automata])
    return (
        f"seed {seed}: {states:.1f} states, {transitions:.1f} transitions a genome\n"
        f"  mutation, us a call: model {model:.2f}, compiled loop {loop:.2f} "
        f"({model / loop:.1f}x), compiled from Python {boxed:.2f}\n"
        f"  Cross child (p = {PARENTS}), us: model {cross_model:.1f}, compiled loop "
        f"{cross_loop:.2f} ({cross_model / cross_loop:.1f}x), compiled from Python "
        f"{cross_boxed:.1f}\n"
        f"  the clock's mutation event ({n} robots), us: model {event_model:.0f}, "
        f"the arena {event_arena:.0f} ({event_model / event_arena:.1f}x)\n"
        f"  the clock's Cross event ({n} groups), us: model {reproduction_model:.0f}, the arena "
        f"{reproduction_arena:.0f} ({reproduction_model / reproduction_arena:.1f}x)\n"
        f"  in the kernel's events, us a call: a mutation {arena_mutations:.2f} (the general "
        f"path's reading the genome out {extracts:.2f} and mutating the arrays "
        f"{extracted - extracts:.2f}), "
        f"a Cross child {arena_children:.2f}; an allocation {1000 * allocation:.0f} ns"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--cycles", type=int, default=20_000)
    args = parser.parse_args()
    for seed in range(1, args.seeds + 1):
        print(measure(seed, args.cycles))


if __name__ == "__main__":
    main()

"""A cycle's genome events in compiled code: store, restore, reproduction and mutation.

The kernel (:mod:`marbctl.engine.kernel`) calls :func:`cycle_events` after every cycle of a run
in which some robot has a genome event, in docs/spec.md §8's order: the Memory Genome's store
under ``memory_store = "interval"``, then (unless ``final_events = "skip"`` keeps the last
cycle's population) the restore if it comes first, every reproduction of the cycle, the restore
if it comes after, and the mutations. Under the paper's clock every robot's event falls on the
same cycles and the parent groups are each robot and its p − 1 nearest; under mating by
encounter each robot's timers have phases of their own and its parent group is the partners the
kernel found within range (docs/model.md, "Mating by encounter").

Draws. Every operator reads raw 64-bit values of a PCG64 stream (marbctl.engine.arena's module
docstring): under the clock one stream, the run's generator, read in robot and group order;
under encounter one stream per robot, read in its own order. The values wait in
:attr:`Events.raw`, one row per stream filled by the caller, and :attr:`Events.cursor` is where
each row's unread values begin; so a run draws what the operators would draw from the
generators themselves, whenever the buffers are refilled.

Nothing here grows an array. An event that lacks room in the arena or values in its stream's
buffer stops before it writes anything, and :attr:`Events.progress` records the cycle, the stage
and the position to go on from (:data:`PENDING`, ...); the caller makes room or refills, and
:func:`cycle_events` goes on from there (the kernel calls it again before its next block's first
cycle), so a cycle's events are the same however often they stop.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from numba import njit

from marbctl.engine.arena import (
    _AT,
    _BYTES,
    _ID,
    _INITIAL,
    _N_STATES,
    Arrays,
    cross_child,
    cross_draws_of,
    mutate_one,
)
from marbctl.engine.codes import ACT_NONE

#: The files this module's compiled code compiles in (marbctl.engine.compiled).
COMPILED_IN = {
    "engine/arena.py": "8f3b0b1cae4b952dfea334aec63a0d285e796c38ad0e4633348c8302ee7b42eb",
    "engine/codes.py": "5c94b703a5e33722ab138d016b60d0b6b8ab9554bd4912a78c1e60e185c6563b",
}

# The stages of a cycle's events, in order (Events.progress[STAGE]).
STORE = 0
RESTORE_FIRST = 1
MATING = 2
RESTORE_AFTER = 3
MUTATION = 4

# Events.progress's fields: the cycle whose events wait (0 for none), the stage and the group or
# robot to go on from, and what is lacking: the stream whose buffer has too few values (-1 where
# the arena lacks room, -2 where nothing lacks: Config.defer) and how many values it needs.
PENDING, STAGE, DONE, STREAM, NEEDED = range(5)

#: reproduction_fitness as :func:`settle` reads it: keep the receiver's value, take the source's,
#: or take it evaporated to the receiver's phase.
TAKE = {"keep": 0, "inherit": 1, "inherit_phased": 2}

#: Columns of :attr:`Events.log`, then the parent group's robots (the receiver first).
LOG_CYCLE, LOG_ROBOT, LOG_SOURCE, LOG_RECEIVED, LOG_SIZE, LOG_PARENTS = range(6)


class Events(NamedTuple):
    """What a run's genome events read and write besides the kernel's other groups.

    Attributes:
        held: (robots,) int64 the id of each robot's genome in the arena.
        memory: (robots,) int64 the id of each robot's Memory Genome, -1 for none.
        dirty: (robots,) bool, the robot's map rows (kernel.Program.rmap) are stale.
        raw: (streams, K) uint64 each stream's buffered raw values (module docstring).
        cursor: (streams,) int64 the first unread value of each row of ``raw``.
        mutation_offset: (robots,) int64 each robot's mutation phase (cycles).
        genome_bytes: (robots,) int64 the wire bytes of genome each robot received.
        rows, sizes: (robots, p) and (robots,) int64 scratch: a cycle's parent groups.
        values: (robots, p) float64 scratch: their fitness values.
        children, chosen, received: (robots,) int64 scratch: each group's child, the position of
            the parent it came from, the bytes its receiver received.
        log: (L, LOG_PARENTS + p) int64 with Config.log, every mating (LOG_* columns), the first
            ``n_log[0]`` rows; the caller empties it.
        n_log: (1,) int64.
        progress: (5,) int64 where the events of a cycle stopped (PENDING, ...).
    """

    held: np.ndarray
    memory: np.ndarray
    dirty: np.ndarray
    raw: np.ndarray
    cursor: np.ndarray
    mutation_offset: np.ndarray
    genome_bytes: np.ndarray
    rows: np.ndarray
    sizes: np.ndarray
    values: np.ndarray
    children: np.ndarray
    chosen: np.ndarray
    received: np.ndarray
    log: np.ndarray
    n_log: np.ndarray
    progress: np.ndarray


def new_events(n: int, parents: int) -> Events:
    """The :class:`Events` of ``n`` robots in groups of up to ``parents``: no draws buffered, no
    log, no Memory Genome."""
    p = max(1, min(parents, n))
    return Events(
        held=np.zeros(n, dtype=np.int64),
        memory=np.full(n, -1, dtype=np.int64),
        dirty=np.zeros(n, dtype=np.bool_),
        raw=np.zeros((1, 0), dtype=np.uint64),
        cursor=np.zeros(1, dtype=np.int64),
        mutation_offset=np.zeros(n, dtype=np.int64),
        genome_bytes=np.zeros(n, dtype=np.int64),
        rows=np.zeros((n, p), dtype=np.int64),
        sizes=np.zeros(n, dtype=np.int64),
        values=np.zeros((n, p)),
        children=np.zeros(n, dtype=np.int64),
        chosen=np.zeros(n, dtype=np.int64),
        received=np.zeros(n, dtype=np.int64),
        log=np.zeros((0, LOG_PARENTS + p), dtype=np.int64),
        n_log=np.zeros(1, dtype=np.int64),
        progress=np.zeros(5, dtype=np.int64),
    )


@njit(cache=True)
def state_row(genomes: np.ndarray, members: np.ndarray, states: np.ndarray, g: int, q: int) -> int:
    """The arena row of genome g's state of id q, -1 if it has none."""
    lo = genomes[g, _AT]
    found = -1
    for m in range(genomes[g, _N_STATES]):
        if states[members[lo + m], _ID] == q:
            found = members[lo + m]
            break
    return found


@njit(cache=True)
def assign(
    genomes: np.ndarray,
    members: np.ndarray,
    states: np.ndarray,
    held: np.ndarray,
    initial: np.ndarray,
    state: np.ndarray,
    fresh: np.ndarray,
    act_kind: np.ndarray,
    act_left: np.ndarray,
    settled: np.ndarray,
    dirty: np.ndarray,
    robots: np.ndarray,
    ids: np.ndarray,
) -> None:
    """Give robot ``robots[j]`` the genome ``ids[j]``, in order, by the rule of a genome change
    (docs/model.md): its own genome is no change at all; otherwise the robot keeps its state if
    that id exists in the new genome (its running action goes on), else its state becomes the
    genome's q0 and the next step counts as a change of state; an empty genome leaves it with no
    state and no running action. Its map rows are marked stale (:func:`load_maps`)."""
    for j in range(len(robots)):
        i = robots[j]
        g = ids[j]
        if g == held[i]:
            continue
        held[i] = g
        settled[i] = False
        dirty[i] = True
        q0 = genomes[g, _INITIAL]
        initial[i] = q0
        if genomes[g, _N_STATES] == 0:
            state[i] = 0
            fresh[i] = True
            act_kind[i] = ACT_NONE
            act_left[i] = 0
        elif state_row(genomes, members, states, g, state[i]) < 0:
            state[i] = q0
            fresh[i] = True


@njit(cache=True)
def give(
    arena: Arrays,
    program: Any,
    robots: Any,
    sensing: Any,
    ev: Events,
    which: np.ndarray,
    ids: np.ndarray,
) -> None:
    """:func:`assign` over the kernel's groups: robot ``which[j]`` gets the genome ``ids[j]``."""
    assign(
        arena.genomes,
        arena.members,
        arena.states,
        ev.held,
        program.initial,
        robots.state,
        robots.fresh,
        robots.act_kind,
        robots.act_left,
        sensing.settled,
        ev.dirty,
        which,
        ids,
    )


@njit(cache=True)
def load_maps(
    genomes: np.ndarray,
    members: np.ndarray,
    states: np.ndarray,
    held: np.ndarray,
    dirty: np.ndarray,
    maps: np.ndarray,
) -> None:
    """Map row r of each dirty r: the arena row of each state id of genome held[r]."""
    for r in range(len(dirty)):
        if not dirty[r]:
            continue
        dirty[r] = False
        for q in range(256):
            maps[r, q] = -1
        g = held[r]
        lo = genomes[g, _AT]
        for m in range(genomes[g, _N_STATES]):
            row = members[lo + m]
            maps[r, states[row, _ID]] = row


@njit(cache=True)
def nearest_groups(poses: np.ndarray, p: int, rows: np.ndarray, sizes: np.ndarray) -> int:
    """Each robot's parent group under the clock (docs/spec.md §6): itself, then its p − 1
    nearest robots by squared centre distance, ties by lower index, into ``rows`` and
    ``sizes``; the number of groups (robots)."""
    n = poses.shape[0]
    k = min(p, n) - 1
    d2s = np.empty(max(k, 1))
    for i in range(n):
        rows[i, 0] = i
        found = 0
        for j in range(n):
            if j == i:
                continue
            dx = poses[i, 0] - poses[j, 0]
            dy = poses[i, 1] - poses[j, 1]
            d2 = dx * dx + dy * dy
            at = found
            while at > 0 and d2s[at - 1] > d2:
                at -= 1
            if at < k:
                for m in range(min(found, k - 1), at, -1):
                    d2s[m] = d2s[m - 1]
                    rows[i, 1 + m] = rows[i, m]
                d2s[at] = d2
                rows[i, 1 + at] = j
                found = min(found + 1, k)
        sizes[i] = 1 + k
    return n


@njit(cache=True)
def group_values(fitness: np.ndarray, rows: np.ndarray, count: int, integer: bool, out: np.ndarray):
    """Each of the first ``count`` groups' fitness values in its order, into ``out`` (truncated
    under int arithmetic, as int() does)."""
    for g in range(count):
        for d in range(rows.shape[1]):
            f = fitness[rows[g, d]]
            out[g, d] = np.trunc(f) if integer else f


@njit(cache=True)
def ties(values: np.ndarray, sizes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per group, the best value, and the number of parents tied for it where the receiver is
    not among them and more than one is: a tie to break at random (0 elsewhere)."""
    best = np.empty(len(sizes), dtype=np.float64)
    tied = np.zeros(len(sizes), dtype=np.int64)
    for g in range(len(sizes)):
        best[g] = values[g, 0]
        for d in range(1, sizes[g]):
            best[g] = max(best[g], values[g, d])
        if values[g, 0] == best[g]:
            continue
        count = 0
        for d in range(sizes[g]):
            if values[g, d] == best[g]:
                count += 1
        if count > 1:
            tied[g] = count
    return best, tied


@njit(cache=True)
def best_of_groups(
    values: np.ndarray,
    rows: np.ndarray,
    sizes: np.ndarray,
    lowest_index: bool,
    bests: np.ndarray,
    tied: np.ndarray,
    raw: np.ndarray,
) -> np.ndarray:
    """``model.recombination.best_parent``'s choice in each group: the receiver if it is among
    the fittest; else under tie = "lowest_index" the fittest of lowest robot index, otherwise
    the fittest one alone, or among ``tied[g]`` tied parents the one ``raw[g]`` picks."""
    chosen = np.zeros(len(sizes), dtype=np.int64)
    for g in range(len(sizes)):
        best = bests[g]
        if lowest_index:
            for d in range(sizes[g]):
                if values[g, d] == best and (
                    values[g, chosen[g]] != best or rows[g, d] < rows[g, chosen[g]]
                ):
                    chosen[g] = d
            continue
        if values[g, 0] == best:
            continue
        k = raw[g] % np.uint64(tied[g]) if tied[g] > 0 else np.uint64(0)
        seen = np.uint64(0)
        for d in range(sizes[g]):
            if values[g, d] == best:
                if seen == k:
                    chosen[g] = d
                    break
                seen += np.uint64(1)
    return chosen


@njit(cache=True)
def since_evaporation(t: int, phase: int, t_evap: int) -> int:
    """Cycles from a robot's last evaporation at or before cycle t to t: it evaporates on the
    cycles c with c mod t_evap = phase (the kernel's rule), continued before cycle 1, so that
    its next evaporation is t_evap cycles after the last."""
    return (t - phase) % t_evap


@njit(cache=True)
def evaporated_to_phase(
    value: float,
    t: int,
    receiver_phase: int,
    source_phase: int,
    t_evap: int,
    evaporation: float,
    integer: bool,
) -> float:
    """The fitness value that a receiver inherits from a source after cycle t under
    ``reproduction_fitness = "inherit_phased"``: evaporated once more, as the kernel evaporates
    (truncated under int arithmetic), where the receiver evaporated since its source last did
    (so the receiver's next evaporation comes later than the source's would have), so that the
    value is never worth more than it would have been with its source; the phases are the two
    robots' evaporation phases (docs/model.md, "Evolution without the clock")."""
    if since_evaporation(t, receiver_phase, t_evap) < since_evaporation(t, source_phase, t_evap):
        value = value / evaporation
        if integer:
            value = np.trunc(value)  # as the kernel: -0.0 stays
    return value


@njit(cache=True)
def settle(
    fitness: np.ndarray,
    inherited: np.ndarray,
    matings: np.ndarray,
    genome_bytes: np.ndarray,
    genomes: np.ndarray,
    held: np.ndarray,
    rows: np.ndarray,
    sizes: np.ndarray,
    chosen: np.ndarray,
    count: int,
    cross: bool,
    take: int,
    earned: bool,
    integer: bool,
    t: int,
    phases: np.ndarray,
    t_evap: int,
    evaporation: float,
    received: np.ndarray,
) -> None:
    """What the first ``count`` groups' matings count and take, before the children are given
    (the genomes ``held`` are the parents'): each receiver's mating and the wire bytes it
    received (``received``, per group: the chosen parent's genome if another's under trivial
    reproduction, every other parent's under Cross), and, unless ``take`` is 0, the fitness
    value of the parent its child's genome (or topology) came from, every value read before any
    is written; with ``take`` 2 evaporated once more where the receiver evaporated since the
    source last did (:func:`evaporated_to_phase`); under ``earned`` a value taken from another
    robot counts as inherited, its positive part."""
    taken = np.empty(count, dtype=np.float64)
    for g in range(count):
        receiver = rows[g, 0]
        source = rows[g, chosen[g]]
        size = 0
        if cross:
            for d in range(1, sizes[g]):
                size += genomes[held[rows[g, d]], _BYTES]
        elif chosen[g] > 0:
            size = genomes[held[source], _BYTES]
        received[g] = size
        matings[receiver] += 1
        genome_bytes[receiver] += size
        taken[g] = fitness[source]
    if take == 0:
        return
    for g in range(count):
        receiver = rows[g, 0]
        source = rows[g, chosen[g]]
        f = taken[g]
        if take == 2:
            f = evaporated_to_phase(
                f, t, phases[receiver], phases[source], t_evap, evaporation, integer
            )
        fitness[receiver] = f
        if earned and source != receiver:
            # What a robot inherits from another is not its own: the store discounts it (only a
            # positive value is a gift), evaporating in the kernel.
            inherited[receiver] = 0.0 if f < 0.0 else f


@njit(cache=True)
def _stop(progress: np.ndarray, t: int, stage: int, done: int, stream: int, needed: int) -> bool:
    progress[PENDING] = t
    progress[STAGE] = stage
    progress[DONE] = done
    progress[STREAM] = stream
    progress[NEEDED] = needed
    return False


@njit(cache=True)
def mate(
    t: int,
    count: int,
    done: int,
    cfg: Any,
    arena: Arrays,
    program: Any,
    robots: Any,
    sensing: Any,
    counters: Any,
    ev: Events,
) -> bool:
    """Each of the first ``count`` parent groups' receiver (``ev.rows[g, 0]``) takes its child
    (docs/spec.md §6), every child made from the genomes and fitness values as they were before
    any of them; the matings counted and their bytes (:func:`settle`), logged under Config.log.
    Cross children from group ``done`` on (those before are made); False, with
    ``ev.progress`` set and nothing given, where the arena lacks room or a stream values."""
    rows = ev.rows
    sizes = ev.sizes
    values = ev.values
    held = ev.held
    raw = ev.raw
    cursor = ev.cursor
    own = cfg.own_phases
    group_values(robots.fitness, rows, count, cfg.int_fitness, values)
    if cfg.cross:
        for g in range(done, count):
            s = rows[g, 0] if own else 0
            needed = cross_draws_of(arena.genomes, held, rows[g], sizes[g])
            if cursor[s] + needed > raw.shape[1]:
                return _stop(ev.progress, t, MATING, g, s, needed)
            child, top = cross_child(arena, held, rows[g], sizes[g], values[g], raw[s], cursor[s])
            if child < 0:
                return _stop(ev.progress, t, MATING, g, -1, 0)
            cursor[s] += needed
            ev.children[g] = child
            ev.chosen[g] = top
        chosen = ev.chosen[:count]
    else:
        bests, tied = ties(values[:count], sizes[:count])
        if cfg.lowest_index:
            tied[:] = 0  # the lowest index breaks every tie; nothing is drawn
        # One value for each group that breaks a tie at random, from its receiver's stream.
        if own:
            for g in range(count):
                if tied[g] > 0 and cursor[rows[g, 0]] >= raw.shape[1]:
                    return _stop(ev.progress, t, MATING, 0, rows[g, 0], 1)
        else:
            wanted = int(np.count_nonzero(tied))
            if cursor[0] + wanted > raw.shape[1]:
                return _stop(ev.progress, t, MATING, 0, 0, wanted)
        picks = np.zeros(count, dtype=np.uint64)
        for g in range(count):
            if tied[g] > 0:
                s = rows[g, 0] if own else 0
                picks[g] = raw[s, cursor[s]]
                cursor[s] += 1
        chosen = best_of_groups(
            values[:count], rows[:count], sizes[:count], cfg.lowest_index, bests, tied, picks
        )
        for g in range(count):
            ev.children[g] = held[rows[g, chosen[g]]]
    settle(
        robots.fitness,
        robots.inherited,
        counters.matings,
        ev.genome_bytes,
        arena.genomes,
        held,
        rows,
        sizes,
        chosen,
        count,
        cfg.cross,
        cfg.take,
        cfg.earned,
        cfg.int_fitness,
        t,
        robots.evap_offset,
        cfg.t_evap,
        cfg.evaporation,
        ev.received,
    )
    if cfg.log:
        log = ev.log
        for g in range(count):
            r = ev.n_log[0]
            ev.n_log[0] += 1
            log[r, LOG_CYCLE] = t
            log[r, LOG_ROBOT] = rows[g, 0]
            log[r, LOG_SOURCE] = rows[g, chosen[g]]
            log[r, LOG_RECEIVED] = ev.received[g]
            log[r, LOG_SIZE] = sizes[g]
            for d in range(sizes[g]):
                log[r, LOG_PARENTS + d] = rows[g, d]
    give(arena, program, robots, sensing, ev, rows[:count, 0].copy(), ev.children[:count])
    return True


@njit(cache=True)
def store(t: int, cfg: Any, robots: Any, ev: Events) -> None:
    """The Memory Genome's store under ``memory_store = "interval"``, of the robots whose restore
    falls on cycle t (the kernel stores after every snapshot otherwise): the same rule, the
    value (fitness, or its earned part) positive and better than what is stored."""
    phase = t % cfg.memory_interval
    for i in range(len(ev.held)):
        if robots.memory_offset[i] != phase:
            continue
        f = robots.fitness[i] - robots.inherited[i] if cfg.earned else robots.fitness[i]
        if f > 0.0 and (not robots.has_stored[i] or f > robots.stored[i]):
            robots.stored[i] = f
            robots.has_stored[i] = True
            ev.memory[i] = ev.held[i]


@njit(cache=True)
def restore(
    t: int, cfg: Any, arena: Arrays, program: Any, robots: Any, sensing: Any, ev: Events
) -> None:
    """The Memory Genome's restore of the robots whose restore falls on cycle t: a robot with a
    stored genome and fitness <= 0 takes it back (with the stored value under
    ``restore_fitness = "stored"``)."""
    phase = t % cfg.memory_interval
    one = np.empty(1, dtype=np.int64)
    for i in range(len(ev.held)):
        if robots.memory_offset[i] != phase or ev.memory[i] < 0 or robots.fitness[i] > 0.0:
            continue
        one[0] = i
        give(arena, program, robots, sensing, ev, one, ev.memory[i : i + 1])
        if cfg.restore_stored:
            robots.fitness[i] = robots.stored[i]
            robots.inherited[i] = 0.0


@njit(cache=True)
def mutate(
    t: int, done: int, cfg: Any, arena: Arrays, program: Any, robots: Any, sensing: Any, ev: Events
) -> bool:
    """The mutation of every robot, from ``done`` on, whose mutation falls on cycle t, each with
    the next value of its stream; False, with ``ev.progress`` set, where the arena lacks room or
    a stream values (the robots before it are mutated)."""
    phase = t % cfg.mutation_interval
    raw = ev.raw
    cursor = ev.cursor
    robot = np.empty(1, dtype=np.int64)
    mutant = np.empty(1, dtype=np.int64)
    for i in range(done, len(ev.held)):
        if ev.mutation_offset[i] != phase:
            continue
        s = i if cfg.own_phases else 0
        if cursor[s] >= raw.shape[1]:
            return _stop(ev.progress, t, MUTATION, i, s, 1)
        mutant[0] = mutate_one(arena, ev.held[i], raw[s, cursor[s]], cfg.balanced)
        if mutant[0] < 0:
            return _stop(ev.progress, t, MUTATION, i, -1, 0)
        cursor[s] += 1
        robot[0] = i
        give(arena, program, robots, sensing, ev, robot, mutant)
    return True


@njit(cache=True)
def mating_groups(t: int, cfg: Any, robots: Any, ev: Events) -> int:
    """The parent groups of cycle t's reproductions into ``ev.rows`` and ``ev.sizes``: under
    the clock every robot's on its cycles, under encounter those of the robots the kernel found
    mating (``robots.mates``); their number."""
    if cfg.parents < 2:
        return 0
    if not cfg.own_phases:
        if t % cfg.reproduction_interval != 0:
            return 0
        return nearest_groups(robots.poses, cfg.parents, ev.rows, ev.sizes)
    count = robots.n_mates[0]
    for g in range(count):
        ev.rows[g, 0] = robots.mates[g]
        size = robots.n_partners[g]
        for d in range(size):
            ev.rows[g, 1 + d] = robots.partners[g, d]
        for d in range(size + 1, ev.rows.shape[1]):
            ev.rows[g, d] = 0
        ev.sizes[g] = 1 + size
    return count


@njit(cache=True)
def cycle_events(
    t: int,
    stage: int,
    done: int,
    cfg: Any,
    arena: Arrays,
    program: Any,
    robots: Any,
    sensing: Any,
    counters: Any,
    ev: Events,
) -> bool:
    """Cycle t's genome events from ``stage`` and ``done`` on (module docstring), the robots'
    map rows (``program.rmap``) rewritten where their genome changed; False where they stopped
    (``ev.progress``), for the caller to make room or refill and call again from there."""
    if stage <= STORE and cfg.interval_store:
        store(t, cfg, robots, ev)
    if t < cfg.cycles or cfg.final_apply:
        if stage <= RESTORE_FIRST and cfg.restore_first:
            restore(t, cfg, arena, program, robots, sensing, ev)
        if stage <= MATING:
            count = mating_groups(t, cfg, robots, ev)
            at = done if stage == MATING else 0
            if count > 0 and not mate(
                t, count, at, cfg, arena, program, robots, sensing, counters, ev
            ):
                return False
        robots.n_mates[0] = 0
        if stage <= RESTORE_AFTER and not cfg.restore_first:
            restore(t, cfg, arena, program, robots, sensing, ev)
        at = done if stage == MUTATION else 0
        if not mutate(t, at, cfg, arena, program, robots, sensing, ev):
            return False
    robots.n_mates[0] = 0
    ev.progress[PENDING] = 0
    load_maps(arena.genomes, arena.members, arena.states, ev.held, ev.dirty, program.rmap)
    return True

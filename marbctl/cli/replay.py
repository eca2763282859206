"""``marbctl replay``: run an automaton without evolution and draw or count what it does, or
watch a window of a stored run's own evolution."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import numpy as np
import typer
from pydantic import ValidationError

from marbctl.cli.show import SourceError, load_automaton
from marbctl.engine.settings import Settings
from marbctl.errors import MarbctlError
from marbctl.report.groups import GROUP_LABELS, Group
from marbctl.report.source import ReportSourceError, stored_genome
from marbctl.store.migration import StoreError
from marbctl.store.storage import Provenance, RunRecord, Storage
from marbctl.world.field import FieldError, load_field

if TYPE_CHECKING:
    from marbctl.engine.evolution import Watch
    from marbctl.report.trajectory import Replay

#: The options that choose what a replay without evolution runs; a watched run runs as it ran.
REPLAY_ONLY = ("memory", "field", "robots", "seed", "engine")


class WatchError(MarbctlError, ValueError):
    """An --evolution replay that cannot be made: options that do not go with it, a window or
    robot outside the run, or stored settings this marbctl does not take."""


class EngineChoice(StrEnum):
    """Which engine replays."""

    kernel = "kernel"
    pymunk = "pymunk"


def _settings(
    target: str, robot: int | None, memory: bool, db: Path, field: str | None
) -> tuple[Settings, str, list[str]]:
    """The run's settings for RUN ROBOT, the defaults (task from the field) for a FILE.

    Returns:
        The settings, the field's name, and the title's first lines: for RUN ROBOT the run, the
        robot, its fitness and its behaviour group as the run stored them, and the run's cell.
    """
    if robot is not None:
        # Imported here: the report's tables may load scipy, which --help should not wait for.
        from marbctl.report.tables import TASK_LABELS

        with Storage(db, create=False) as storage:
            genome = stored_genome(storage, int(target), robot, memory)
            [stored] = [
                a for a in storage.automata(genome.run.run_id, genome.kind) if a.robot == robot
            ]
        run = genome.run
        settings = Settings.model_validate(run.settings)
        group = (
            f", {GROUP_LABELS[Group(stored.behaviour_group)]}"
            if stored.behaviour_group is not None
            else ""
        )
        kind = "Memory Genome" if memory else "final genome"
        heading = [
            f"run {run.run_id}, robot {robot}, its {kind}: fitness {genome.fitness:g}{group} "
            "at the end of the run",
            f"{'MG' if run.memory_genome else 'no MG'}, {TASK_LABELS.get(run.task, run.task)}, "
            f"{run.recombination}, p = {run.parents}, seed {run.seed}",
        ]
        return settings, field or settings.field_name, heading
    name = field or "empty"
    task = "gate_passing" if load_field(name).gate is not None else "collision_avoidance"
    return Settings.model_validate({"task": task}), name, [target]


def _replay_line(result: Replay, robots: int, cycles: int) -> str:
    """What was replayed and what the first robot, the one carrying the picture's colour, did."""
    t = result.trajectory
    swarm = "alone" if robots == 1 else f"with {robots - 1} copies"
    return (
        f"replayed {swarm} in the {result.field.name} field for {cycles:,} cycles: "
        f"fitness {t.fitness[0]:g}, {t.collisions[0]} collisions, {t.gate_passes[0]} gate "
        f"passes, {GROUP_LABELS[result.groups[0]]}"
    )


def check_options(ctx: typer.Context, evolution: bool, target: str, first: int | None) -> None:
    """Refuse the options that do not go with --evolution, or --from without it.

    Raises:
        WatchError: --from without --evolution; with it, a FILE or an option of REPLAY_ONLY.
    """
    if not evolution:
        if first is not None:
            raise WatchError("--from is the first cycle of an --evolution window: add --evolution")
        return
    given = [f"--{name}" for name in REPLAY_ONLY if _given(ctx, name)]
    if given:
        raise WatchError(
            "--evolution re-runs the stored run as it ran (its field, swarm, seed and engine): "
            f"leave out {', '.join(given)}"
        )
    try:
        int(target)
    except ValueError:
        raise WatchError(
            f"--evolution needs RUN, the id of a stored run, not a file: got {target!r}"
        ) from None


def _given(ctx: typer.Context, name: str) -> bool:
    """Whether an option was given on the command line (or by the environment)."""
    # By name: typer's Context carries its own click's ParameterSource.
    source = ctx.get_parameter_source(name)
    return source is not None and source.name != "DEFAULT"


def made_by(provenance: Provenance | None) -> str:
    """The commit (or version) a run was computed with, as a warning names it."""
    if provenance is None:
        return "an unknown marbctl (nothing recorded)"
    if provenance.git_commit is None:
        return f"marbctl {provenance.marbctl_version} (no commit recorded)"
    return f"commit {provenance.git_commit} (marbctl {provenance.marbctl_version})"


@dataclass(frozen=True)
class StoredCheck:
    """A re-run's final fitness against the one the store holds for the run.

    Attributes:
        matches: equal robot for robot; None when the store holds none (the run not finished).
        warning: what to tell, None when they match.
    """

    matches: bool | None
    warning: str | None


def stored_fitness_check(
    run: RunRecord, stored: list[float], made: Provenance | None, fitness: np.ndarray
) -> StoredCheck:
    """Whether a re-run ends with the final fitness the store holds for the run.

    Args:
        run: the stored run.
        stored: its robots' stored final fitness, by robot (empty before it finished).
        made: where it was computed.
        fitness: the re-run's final fitness, by robot.
    """
    from marbctl.worker import provenance

    if not stored:
        return StoredCheck(
            None,
            f"run {run.run_id} is {run.status}: the store holds no final fitness to check the "
            "re-run against",
        )
    if len(stored) == len(fitness):
        differ = int(np.count_nonzero(np.array(stored) != fitness))
        if differ == 0:
            return StoredCheck(True, None)
    else:
        differ = len(fitness)
    return StoredCheck(
        False,
        f"the re-run of run {run.run_id} does not end with the fitness the store holds "
        f"({differ} of {len(fitness)} robots differ): the run was made by {made_by(made)}, "
        f"this is {made_by(provenance())}; what is shown is this marbctl's run, not the stored "
        "one",
    )


def _watch(
    run_id: int, robot: int | None, first: int, cycles: int, db: Path
) -> tuple[RunRecord, Settings, Watch, StoredCheck]:
    """Re-run a stored run and watch a window of it, checked against what the store holds.

    Returns:
        The run, its settings, the window, and the re-run's final fitness checked against the
        stored one.

    Raises:
        StoreError: the database cannot be read, or has no such run.
        WatchError: settings this marbctl does not take, a window or robot outside the run.
    """
    from marbctl.engine.evolution import watch_run

    with Storage(db, create=False) as storage:
        run = storage.get_run(run_id)
        stored = [a.fitness for a in storage.automata(run_id, kind="final")]
        made = storage.provenance(run_id)
    try:
        settings = Settings.model_validate(run.settings)
    except ValidationError as error:
        raise WatchError(
            f"run {run_id} holds settings this marbctl does not take (it was made by "
            f"{made_by(made)}): {error.errors()[0]['msg']}"
        ) from None
    if not 1 <= first <= settings.cycles:
        raise WatchError(f"--from {first}: run {run_id} has cycles 1..{settings.cycles:,}")
    if robot is not None and not 0 <= robot < settings.robots:
        raise WatchError(f"ROBOT {robot}: run {run_id} has robots 0..{settings.robots - 1}")
    watch = watch_run(settings, run.seed, first, cycles)
    return run, settings, watch, stored_fitness_check(run, stored, made, watch.result.fitness)


def mating_text(settings: Settings) -> str:
    """How the run's robots mate, for the title."""
    if settings.parents == 1:
        return "no reproduction"
    if settings.mating == "clock":
        return f"mating by the clock every {settings.reproduction_interval:,} cycles"
    return (
        f"mating by encounter within {settings.mating_range:g} mm, at most every "
        f"{settings.mating_interval:,} cycles"
    )


def watch_title(
    run: RunRecord, settings: Settings, watch: Watch, counts: dict[str, Any], robot: int | None
) -> str:
    """The title of a watched window: the run, its cell, the window, its matings and bytes."""
    from marbctl.report.tables import TASK_LABELS

    cycles = watch.trajectory.poses.shape[0] - 1
    last = watch.first + cycles - 1
    received = sum(m.received for m in watch.matings)
    lines = [
        f"run {run.run_id}, its own evolution over cycles {watch.first:,}-{last:,} of "
        f"{settings.cycles:,}: {settings.robots} robots, seed {run.seed}",
        f"{'MG' if run.memory_genome else 'no MG'}, {TASK_LABELS.get(run.task, run.task)}, "
        f"{run.recombination}, p = {run.parents}, {mating_text(settings)}",
        f"{len(watch.matings):,} matings in the window, {received:,} bytes of genome received",
    ]
    if robot is not None:
        lines.append(
            f"robot {robot} (dark): fitness {counts['fitness'][robot]:g} at the window's end, "
            f"{counts['matings'][robot]} matings, {counts['genome_bytes'][robot]:,} bytes of "
            "genome received"
        )
    return "\n".join(lines)


def _replay_evolution(
    run_id: int,
    robot: int | None,
    first: int,
    cycles: int,
    out: Path | None,
    as_json: bool,
    db: Path,
) -> None:
    """``marbctl replay RUN [ROBOT] --evolution``: watch, draw and print a window of the run."""
    from marbctl.report.trajectory import (
        check_replay_path,
        mating_marks,
        save_animation,
        save_trajectory,
        trajectory_figure,
        watch_counts,
    )

    check_replay_path(out)
    run, settings, watch, check = _watch(run_id, robot, first, cycles, db)
    if check.warning is not None:
        typer.echo(f"warning: {check.warning}", err=True)
    counts = watch_counts(watch)
    poses = watch.trajectory.poses
    if out is not None:
        world = load_field(settings.field_name)
        title = watch_title(run, settings, watch, counts, robot)
        marks = mating_marks(watch, settings.recombination)
        if out.suffix.lower() == ".gif":
            frames = save_animation(
                world,
                poses,
                out,
                radius=settings.body_radius,
                title=title,
                highlight=robot,
                matings=marks,
                first=watch.first,
            )
            message = f"wrote {out} ({frames} frames)"
        else:
            figure = trajectory_figure(
                world, poses, title, settings.body_radius, highlight=robot, matings=marks
            )
            save_trajectory(figure, out)
            message = f"wrote {out}"
    if as_json:
        typer.echo(json.dumps(watch_json(run, watch, counts, check)))
    else:
        for line in watch_lines(run, settings, watch, counts):
            typer.echo(line)
    if out is not None:
        typer.echo(message, err=as_json)


def watch_json(
    run: RunRecord, watch: Watch, counts: dict[str, Any], check: StoredCheck
) -> dict[str, Any]:
    """What ``--evolution --json`` prints: the window, the stored-fitness check, the per-robot
    counts and every mating."""
    cycles = watch.trajectory.poses.shape[0] - 1
    return {
        "run": run.run_id,
        "first": watch.first,
        "last": watch.first + cycles - 1,
        "cycles": cycles,
        "stored_fitness_matches": check.matches,
        "robots": counts,
        "matings": [{**asdict(m), "parents": list(m.parents)} for m in watch.matings],
    }


def watch_lines(
    run: RunRecord, settings: Settings, watch: Watch, counts: dict[str, Any]
) -> list[str]:
    """What ``--evolution`` prints: the window, then what each robot did in it."""
    cycles = watch.trajectory.poses.shape[0] - 1
    received = sum(m.received for m in watch.matings)
    lines = [
        f"run {run.run_id}: its own evolution over cycles {watch.first:,}-"
        f"{watch.first + cycles - 1:,} of {settings.cycles:,}, {settings.robots} robots: "
        f"{len(watch.matings):,} matings, {received:,} bytes of genome received"
    ]
    for i in range(settings.robots):
        lines.append(
            f"robot {i}: fitness {counts['fitness'][i]:g} at the window's end, "
            f"{counts['matings'][i]} matings, {counts['genome_bytes'][i]:,} bytes received, "
            f"{counts['collisions'][i]} collisions, {counts['gate_passes'][i]} gate passes, "
            f"moving {100 * counts['moving_cycles'][i] / cycles:.1f} % and blocked "
            f"{100 * counts['blocked_cycles'][i] / cycles:.1f} % of cycles"
        )
    return lines


def replay_command(
    ctx: typer.Context,
    target: Annotated[str, typer.Argument(help="An automaton JSON file, or a run id (RUN).")],
    robot: Annotated[
        int | None,
        typer.Argument(
            help=(
                "With RUN: the robot (0-based) whose genome to replay; with --evolution, the "
                "robot to highlight."
            )
        ),
    ] = None,
    evolution: Annotated[
        bool,
        typer.Option(
            "--evolution",
            help=(
                "Watch RUN's own evolution: re-run it from its settings and seed and draw "
                "--cycles cycles from --from, matings marked."
            ),
        ),
    ] = False,
    first: Annotated[
        int | None,
        typer.Option(
            "--from", help="With --evolution: the window's first cycle (default: the first)."
        ),
    ] = None,
    memory: Annotated[
        bool, typer.Option("--memory", help="Replay the robot's stored Memory Genome.")
    ] = False,
    field: Annotated[
        str | None,
        typer.Option(
            "--field",
            help=(
                "empty, gate, complex or a field file (TOML); default: the run's field, or "
                "empty for a FILE."
            ),
        ),
    ] = None,
    robots: Annotated[int, typer.Option("--robots", min=1, help="Robots, all carrying it.")] = 1,
    cycles: Annotated[
        int,
        typer.Option(
            "--cycles",
            min=1,
            help="Cycles to run; with --evolution, the window's (it ends with the run at most).",
        ),
    ] = 5000,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the start poses.")] = 1,
    engine: Annotated[
        EngineChoice,
        typer.Option(
            "--engine",
            help="kernel (compiled) or pymunk (reference world; senses along rays).",
        ),
    ] = EngineChoice.kernel,
    out: Annotated[
        Path | None,
        typer.Option("--out", help="Draw the trajectory: .png or .svg picture, .gif animation."),
    ] = None,
    as_json: Annotated[
        bool,
        typer.Option(
            "--json",
            help=(
                "Print per-robot fitness, collisions, gate_passes, moving_cycles, blocked_cycles "
                "(and groups; with --evolution, matings and genome_bytes, and every mating)."
            ),
        ),
    ] = False,
    db: Annotated[Path, typer.Option("--db", help="Results database (SQLite).")] = Path("marb.db"),
) -> None:
    """Replay an automaton, or watch a stored run evolve, and draw it like the paper's Fig. 12-15.

    N robots all carry the automaton, from random non-overlapping start poses (--seed); fitness
    is computed as in a run of the field's task. The picture shows the field, walls and gate,
    each start (x), path and end position, with a legend, under a title that names the run, the
    robot, its fitness and behaviour group and what the replay did.

    With --evolution, RUN's own evolution is watched instead: the run is re-run from its stored
    settings and seed (a warning tells when it does not end with the stored fitness), and the
    window's paths are drawn with every mating marked where the receiving robot was, with lines
    to the partners whose genomes it received; each robot's fitness at the window's end,
    matings, bytes of genome received and moving and blocked share are printed (--json: and
    every mating).
    """
    check_options(ctx, evolution, target, first)
    if evolution:
        _replay_evolution(
            int(target), robot, 1 if first is None else first, cycles, out, as_json, db
        )
        return
    # Imported here: the engine and matplotlib take seconds to load, which other commands (and
    # --help) should not wait for.
    from marbctl.engine.reference import ReferenceSettingError
    from marbctl.report.trajectory import (
        TrajectoryFormatError,
        check_replay_path,
        replay,
        save_animation,
        save_trajectory,
        trajectory_figure,
    )
    from marbctl.world.placement import PlacementError

    try:
        automaton, where, _ = load_automaton(target, robot, memory, db)
        settings, field_name, heading = _settings(target, robot, memory, db, field)
        world = load_field(field_name)
        check_replay_path(out)
        if engine is EngineChoice.pymunk:
            # The reference world senses along rays; the kernel's rays mode is its twin.
            settings = settings.model_copy(update={"sensor_mode": "rays"})
        result = replay(automaton, world, settings, robots, cycles, seed, engine.value)
        title = "\n".join([*heading, _replay_line(result, robots, cycles)])
        if out is not None and out.suffix.lower() == ".gif":
            frames = save_animation(
                world, result.trajectory.poses, out, radius=settings.body_radius, title=title
            )
            message = f"wrote {out} ({frames} frames)"
        elif out is not None:
            figure = trajectory_figure(
                world, result.trajectory.poses, title, radius=settings.body_radius
            )
            save_trajectory(figure, out)
            message = f"wrote {out}"
    except (
        ReferenceSettingError,
        SourceError,
        StoreError,
        ReportSourceError,
        FieldError,
        PlacementError,
        TrajectoryFormatError,
    ) as error:
        typer.echo(f"error: {error}", err=True)
        raise typer.Exit(1) from None
    if as_json:
        typer.echo(json.dumps(result.counts()))
    else:
        typer.echo(f"{where}: {world.name} field, {robots} robot(s), {cycles} cycles")
        t = result.trajectory
        for i in range(robots):
            typer.echo(
                f"robot {i}: fitness {t.fitness[i]:g}, collisions {t.collisions[i]}, gate passes "
                f"{t.gate_passes[i]}, moving {100 * t.moving_cycles[i] / cycles:.1f} % and "
                f"blocked {100 * t.blocked_cycles[i] / cycles:.1f} % of cycles, "
                f"{GROUP_LABELS[result.groups[i]]}"
            )
    if out is not None:
        typer.echo(message, err=as_json)

"""``marbctl replay``: run an automaton without evolution and draw or count what it does."""

from __future__ import annotations

import json
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from marbctl.cli.show import SourceError, load_automaton
from marbctl.engine.settings import Settings
from marbctl.report.groups import GROUP_LABELS, Group
from marbctl.report.source import ReportSourceError, stored_genome
from marbctl.store.migration import StoreError
from marbctl.store.storage import Storage
from marbctl.world.field import FieldError, load_field

if TYPE_CHECKING:
    from marbctl.report.trajectory import Replay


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


def replay_command(
    target: Annotated[str, typer.Argument(help="An automaton JSON file, or a run id (RUN).")],
    robot: Annotated[
        int | None, typer.Argument(help="With RUN: the robot (0-based) whose genome to replay.")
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
    cycles: Annotated[int, typer.Option("--cycles", min=1, help="Cycles to run.")] = 5000,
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
                "(and groups)."
            ),
        ),
    ] = False,
    db: Annotated[Path, typer.Option("--db", help="Results database (SQLite).")] = Path("marb.db"),
) -> None:
    """Replay an automaton without evolution and draw its trajectory like the paper's Fig. 12-15.

    N robots all carry the automaton, from random non-overlapping start poses (--seed); fitness
    is computed as in a run of the field's task. The picture shows the field, walls and gate,
    each start (x), path and end position, with a legend, under a title that names the run, the
    robot, its fitness and behaviour group and what the replay did.
    """
    # Imported here: the engine and matplotlib take seconds to load, which other commands (and
    # --help) should not wait for.
    from marbctl.engine.reference import ReferenceSettingError
    from marbctl.report.trajectory import (
        TrajectoryFormatError,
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
        if out is not None and out.suffix.lower() not in (".png", ".svg", ".gif"):
            raise TrajectoryFormatError(f"{out}: expected a .png, .svg or .gif file")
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

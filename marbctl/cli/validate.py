"""``marbctl validate``: check an experiment file and show the size of the study."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from marbctl.experiment import ROBOT_STEPS_PER_SECOND, estimate_seconds, load_experiment
from marbctl.runner import available_cores


def _duration(seconds: float) -> str:
    minutes = round(seconds / 60)
    if seconds < 90:
        return f"{seconds:.0f} s"
    if minutes < 90:
        return f"{minutes} min"
    return f"{minutes // 60} h {minutes % 60:02d} min"


def validate(
    file: Annotated[Path, typer.Argument(help="Experiment file (TOML).")],
    workers: Annotated[
        int | None,
        typer.Option("--workers", min=1, help="Workers for the estimate; default one per core."),
    ] = None,
) -> None:
    """Check an experiment file; print its grid, variants, runs, robot-steps and a duration.

    Checks the settings of every cell, loads every field the study names and places each swarm
    once, as ``marbctl run`` does before it stores anything.
    """
    experiment = load_experiment(file).experiment
    workers = workers or available_cores()
    steps = experiment.robot_steps()
    typer.echo(f"{file}: valid")
    typer.echo(f"name         {experiment.name}")
    if experiment.description:
        typer.echo(f"description  {experiment.description}")
    for key, value in sorted(experiment.fixed.items()):
        typer.echo(f"fixed        {key} = {json.dumps(value)}")
    if not experiment.grid_values:
        typer.echo(f"grid         (none: one {'combination' if experiment.variants else 'cell'})")
    for index, (key, values) in enumerate(experiment.grid_values.items()):
        label = "grid" if index == 0 else ""
        shown = ", ".join(json.dumps(value) for value in values)
        typer.echo(f"{label:<12} {key}: {shown} ({len(values)})")
    for index, variant in enumerate(experiment.variant_values):
        label = "variants" if index == 0 else ""
        shown = ", ".join(f"{key} = {json.dumps(value)}" for key, value in variant.items())
        typer.echo(f"{label:<12} [{index}] {shown}")
    cells, variants = experiment.cell_count(), len(experiment.variants)
    if variants:
        typer.echo(
            f"cells        {cells} ({cells // variants} grid combinations x {variants} variants)"
        )
        shared = "; the variants of a grid combination share its seeds"
    else:
        typer.echo(f"cells        {cells}")
        shared = ""
    typer.echo(
        f"seeds        {experiment.seeds} per cell (base_seed {experiment.base_seed}{shared})"
    )
    typer.echo(f"runs         {experiment.run_count()}")
    typer.echo(f"robot-steps  {steps:,} (robots x cycles, summed over runs)")
    typer.echo(
        f"estimate     {_duration(estimate_seconds(steps, workers))} on {workers} workers, "
        f"at {ROBOT_STEPS_PER_SECOND:,.0f} robot-steps/s per worker (measured with "
        "benchmarks/bench_store.py on a 2-core machine; a guide, not a promise)"
    )

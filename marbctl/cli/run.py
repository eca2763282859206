"""``marbctl run``: execute an experiment file into a results database."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    ProgressColumn,
    Task,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.text import Text

from marbctl.experiment import load_experiment
from marbctl.runner import (
    RunnerOptions,
    RunSummary,
    available_cores,
    run_experiment,
)
from marbctl.store.storage import RunRecord, Storage

#: Exit status after an interruption (128 + SIGINT, the shell's convention).
EXIT_INTERRUPTED = 130


class ExecutorChoice(StrEnum):
    """Where the runs are computed."""

    local = "local"
    dask = "dask"


class _Throughput(ProgressColumn):
    """Runs per minute over the recent past."""

    def render(self, task: Task) -> Text:
        speed = task.finished_speed or task.speed
        if not speed:
            return Text("-- runs/min", style="progress.data.speed")
        return Text(f"{speed * 60:.1f} runs/min", style="progress.data.speed")


def progress_columns() -> list[ProgressColumn]:
    """The progress bar's columns: runs done of to do, failed, runs per minute, elapsed, ETA."""
    return [
        TextColumn("[progress.description]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("[red]{task.fields[failed]} failed"),
        _Throughput(),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
    ]


class _ProgressBar:
    """Draws the coordinator's progress: what it is doing, done / failed, throughput, ETA."""

    def __init__(self, progress: Progress) -> None:
        self.progress = progress
        self.task: TaskID | None = None
        self.failed = 0

    def stage(self, text: str) -> None:
        self.progress.console.print(text, style="dim")

    def begin(self, to_run: int, total: int, finished: int) -> None:
        # Until the first run comes back the workers are starting: say so on the bar itself.
        self.task = self.progress.add_task("starting", total=to_run, failed=0)

    def run_done(self, run: RunRecord, status: str, duration_s: float) -> None:
        if self.task is None:
            return
        if status == "failed":
            self.failed += 1
        self.progress.update(self.task, advance=1, failed=self.failed, description="runs")


def _report(summary: RunSummary, db: Path) -> int:
    counts = summary.counts
    done, total, failed = counts["finished"], summary.total, counts["failed"]
    if summary.interrupted:
        typer.echo(
            f"interrupted: {summary.killed} runs in flight marked killed, {done} of {total} "
            "finished; run the same command again to go on",
            err=True,
        )
        return EXIT_INTERRUPTED
    if summary.added:
        typer.echo(f"{summary.added} runs of the new seeds were added to the experiment")
    if summary.released:
        typer.echo(f"{summary.released} stale runs of a stopped coordinator were run again")
    if summary.executed == 0 and done == total:
        typer.echo(
            f"experiment {summary.experiment!r} is finished: all {total} runs are in {db}; "
            "nothing to do"
        )
        return 0
    typer.echo(
        f"experiment {summary.experiment!r}: {summary.finished} runs finished and "
        f"{summary.failed} failed now; {done} of {total} finished in {db}"
    )
    if counts["running"]:
        typer.echo(f"{counts['running']} runs are running under another coordinator")
    if failed:
        typer.echo(
            f"{failed} runs failed (their tracebacks are in runs.error); --retry-failed runs "
            "them again",
            err=True,
        )
        return 1
    return 0


def run(
    file: Annotated[Path, typer.Argument(help="Experiment file (TOML).")],
    db: Annotated[
        Path, typer.Option("--db", help="Results database (SQLite), created if missing.")
    ] = Path("marb.db"),
    workers: Annotated[
        int | None,
        typer.Option("--workers", min=1, help="Worker processes; default one per core."),
    ] = None,
    executor: Annotated[
        ExecutorChoice, typer.Option("--executor", help="local processes or a dask cluster.")
    ] = ExecutorChoice.local,
    scheduler: Annotated[
        str | None,
        typer.Option(
            "--scheduler",
            help="Address of a dask scheduler (tcp://host:8786); default a local cluster.",
        ),
    ] = None,
    retry_failed: Annotated[
        bool, typer.Option("--retry-failed", help="Run the failed runs again.")
    ] = False,
) -> None:
    """Run every run of an experiment that is not finished yet, storing each as it ends.

    Running the same file again goes on where it stopped; Ctrl-C marks the runs in flight
    killed and they run again next time.
    """
    if scheduler is not None and executor is not ExecutorChoice.dask:
        typer.echo("--scheduler needs --executor dask", err=True)
        raise typer.Exit(2)
    options = RunnerOptions(
        workers=workers,
        executor=executor.value,
        scheduler=scheduler,
        retry_failed=retry_failed,
    )
    progress = Progress(*progress_columns(), console=Console(stderr=True))
    file_ = load_experiment(file)
    where = f"dask at {scheduler}" if scheduler else f"{workers or available_cores()} workers"
    typer.echo(f"running {file} into {db} ({executor.value}, {where})")
    try:
        with Storage(db) as storage, progress:
            summary = run_experiment(file_, storage, options, _ProgressBar(progress))
    except KeyboardInterrupt:
        # Before the runs started (the runner handles interrupts once they run).
        typer.echo("interrupted before any run started", err=True)
        raise typer.Exit(EXIT_INTERRUPTED) from None
    code = _report(summary, db)
    if code:
        raise typer.Exit(code)

"""A worker of ``marbctl run``: compute one run and return its rows, ready to store.

:func:`execute_run` is a module-level function of picklable arguments, so any
``concurrent.futures`` executor (local processes, a ``distributed`` cluster) can call it. It turns
the engine's result into the store's :class:`~marbctl.store.storage.RunData` here, in the worker,
so the coordinator's share per run is one insert; the store itself knows nothing of the engine
or of the report's behaviour groups.
"""

from __future__ import annotations

import ctypes
import functools
import importlib.metadata
import json
import os
import platform
import signal
import socket
import subprocess
import sys
import time
import traceback
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

import marbctl
from marbctl.engine.settings import Settings
from marbctl.store.storage import Provenance, RunData

if TYPE_CHECKING:
    from marbctl.engine.result import RunResult

#: Linux's prctl option that sends a signal to this process when its parent ends.
PR_SET_PDEATHSIG = 1


@dataclass(frozen=True)
class RunTask:
    """What a worker needs to compute one run (picklable)."""

    run_id: int
    settings: dict[str, Any]
    seed: int


@dataclass(frozen=True)
class RunOutcome:
    """What a worker sends back: the run's rows, or the traceback of its failure."""

    run_id: int
    data: RunData | None
    error: str | None
    duration_s: float
    provenance: Provenance


def _version(package: str) -> str | None:
    try:
        return importlib.metadata.version(package)
    except importlib.metadata.PackageNotFoundError:
        return None


@functools.cache
def provenance() -> Provenance:
    """Versions and host of this process; the git commit where marbctl runs from a checkout."""
    root = Path(marbctl.__file__).resolve().parent.parent
    commit = None
    if (root / ".git").exists():
        try:
            commit = subprocess.run(
                ["git", "-C", str(root), "rev-parse", "HEAD"],
                capture_output=True,
                text=True,
                timeout=10,
                check=True,
            ).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            commit = None
    return Provenance(
        marbctl_version=marbctl.__version__,
        git_commit=commit or None,
        host=socket.gethostname(),
        python_version=platform.python_version(),
        numpy_version=np.__version__,
        numba_version=_version("numba"),
    )


def run_data_from_result(
    result: RunResult,
    duration_s: float,
    provenance: Provenance,
    groups: Sequence[str] | None = None,
) -> RunData:
    """Serialise a :class:`~marbctl.engine.result.RunResult` for the store.

    Args:
        result: the engine's result.
        duration_s: its compute time in seconds.
        provenance: where it was computed.
        groups: the behaviour group of each robot's final genome (marbctl.report.groups), or
            None to leave them NULL.
    """
    automata: list[tuple[int, str, str, float, str | None]] = []
    for robot, genome in enumerate(result.genomes):
        text = json.dumps(genome.to_json(), separators=(",", ":"))
        group = None if groups is None else str(groups[robot])
        automata.append((robot, "final", text, float(result.fitness[robot]), group))
    for robot, memory in enumerate(result.memory_genomes):
        if memory is not None:
            text = json.dumps(memory.to_json(), separators=(",", ":"))
            automata.append((robot, "memory", text, float(result.memory_fitness[robot]), None))
    return RunData(
        successful_robots=result.successful_robots,
        robots=len(result.genomes),
        mean_fitness=result.mean_fitness,
        successful=result.successful,
        matings=int(result.matings.sum()),
        genome_bytes=int(result.genome_bytes.sum()),
        successful_genome_bytes=int(result.genome_bytes[result.fitness > 0].sum()),
        snapshots=result.snapshots,
        automata=tuple(automata),
        duration_s=duration_s,
        provenance=provenance,
    )


def execute_run(task: RunTask) -> RunOutcome:
    """Compute one run in a worker; an exception becomes a failed outcome with its traceback."""
    from marbctl.engine.evolution import run_simulation
    from marbctl.report.groups import classify_run

    info = provenance()
    start = time.perf_counter()
    try:
        result = run_simulation(Settings(**task.settings), task.seed)
        duration = time.perf_counter() - start
        groups = classify_run(result.snapshots, result.genomes)
        data = run_data_from_result(result, duration, info, groups)
    except Exception:
        return RunOutcome(
            task.run_id, None, traceback.format_exc(), time.perf_counter() - start, info
        )
    return RunOutcome(task.run_id, data, None, duration, info)


def die_with_parent() -> None:
    """Have the kernel kill this process when its parent ends (Linux; elsewhere nothing).

    The local executor's fork server is a child of the coordinator and its workers are children
    of the fork server, so with this in both, ``kill -9`` of the coordinator ends all of them
    instead of leaving them computing for nobody. A parent that is already gone is caught by
    comparing the parent's pid before and after.
    """
    if not sys.platform.startswith("linux"):
        return
    parent = os.getppid()
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):
        return
    if os.getppid() != parent:
        os._exit(1)


def start_worker() -> None:
    """Initializer of a local worker process: leave signals to the coordinator, die with it."""
    # Ctrl-C (and a batch system's SIGTERM) reaches every process of the group; the coordinator
    # alone handles it (marks the runs killed, then kills the workers), so that a dead worker is
    # never mistaken for a failed run.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(signal, "SIGTERM"):
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
    die_with_parent()

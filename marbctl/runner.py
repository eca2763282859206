"""The coordinator of ``marbctl run``: pending runs -> an executor -> the store.

The coordinator registers the experiment, claims runs from the store a few at a time, submits
them to a ``concurrent.futures`` executor (local worker processes, or a ``distributed`` cluster
through its executor) and stores each result in one transaction as it comes back; it is the only
process that writes. Workers only compute: :func:`execute_run` is a module-level function of
picklable arguments that returns the run's rows already serialised, so the coordinator's share
per run is one insert.

While it works the coordinator beats its heartbeat row; a later coordinator treats the running
runs of a coordinator whose heartbeat has stopped (or whose process is gone) as stale and runs
them again. Interrupting (Ctrl-C, SIGTERM) marks the runs in flight ``killed``; they run again
on the next start.
"""

from __future__ import annotations

import functools
import importlib.metadata
import logging
import multiprocessing
import os
import platform
import signal
import socket
import subprocess
import threading
import time
import traceback
from collections.abc import Iterator
from concurrent.futures import (
    FIRST_COMPLETED,
    BrokenExecutor,
    Executor,
    Future,
    ProcessPoolExecutor,
    wait,
)
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Protocol

import numpy as np

import marbctl
from marbctl.engine.settings import Settings
from marbctl.experiment import ExperimentFile
from marbctl.store.storage import (
    STALE_AFTER_S,
    Provenance,
    RunData,
    RunRecord,
    Storage,
    run_data_from_result,
)

ExecutorKind = Literal["local", "dask"]

#: Seconds between the coordinator's checks for Ctrl-C / SIGTERM while it waits for runs.
INTERRUPT_POLL_S = 0.2


class ExecutorError(RuntimeError):
    """An executor that cannot be started (missing extra, unreachable scheduler)."""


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


def available_cores() -> int:
    """Cores this process may use (its CPU affinity where the OS tells it)."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)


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


def _ignore_interrupts() -> None:
    # Ctrl-C (and a batch system's SIGTERM) reaches every process of the group; the coordinator
    # alone handles it (marks the runs killed, then kills the workers), so that a dead worker is
    # never mistaken for a failed run.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(signal, "SIGTERM"):
        signal.signal(signal.SIGTERM, signal.SIG_IGN)


@dataclass(frozen=True)
class RunnerOptions:
    """How to execute an experiment.

    Attributes:
        workers: worker processes (local) or workers of a new local cluster (dask); default one
            per available core.
        executor: ``local`` (a process pool) or ``dask`` (a ``distributed`` cluster).
        scheduler: address of a running dask scheduler; without it a local cluster is started.
        retry_failed: run the failed runs again.
        heartbeat_s: seconds between heartbeats of the coordinator.
        stale_after_s: a coordinator whose heartbeat is older than this is dead.
    """

    workers: int | None = None
    executor: ExecutorKind = "local"
    scheduler: str | None = None
    retry_failed: bool = False
    heartbeat_s: float = 5.0
    stale_after_s: float = STALE_AFTER_S


class RunListener(Protocol):
    """Receives the coordinator's progress (the CLI draws a progress bar from it)."""

    def begin(self, to_run: int, total: int, finished: int) -> None:
        """Execution starts: ``to_run`` runs to execute of ``total``, ``finished`` already done."""

    def run_done(self, run: RunRecord, status: str, duration_s: float) -> None:
        """A run ended with ``status`` 'finished' or 'failed' after ``duration_s`` seconds."""


@dataclass(frozen=True)
class RunSummary:
    """What one ``marbctl run`` did.

    Attributes:
        experiment: the experiment's name.
        new: the experiment was registered by this call.
        finished: runs finished by this call.
        failed: runs failed in this call.
        released: stale runs of dead coordinators put back to pending.
        reset: failed runs put back to pending by ``retry_failed``.
        counts: runs by status afterwards.
        interrupted: the call was interrupted; ``killed`` runs were in flight.
        killed: runs marked killed by the interruption.
    """

    experiment: str
    new: bool
    finished: int
    failed: int
    released: int
    reset: int
    counts: dict[str, int]
    interrupted: bool = False
    killed: int = 0

    @property
    def total(self) -> int:
        """All runs of the experiment."""
        return sum(self.counts.values())

    @property
    def executed(self) -> int:
        """Runs this call computed to an end."""
        return self.finished + self.failed


@dataclass
class _Pool:
    """An executor with its capacity and how to end it: ``stop`` at once, ``release`` after."""

    executor: Executor
    capacity: int
    stop: Any
    release: list[Any] = field(default_factory=list)


def _local_pool(workers: int) -> _Pool:
    # forkserver: workers fork from a clean single-threaded server that has imported the engine
    # and compiled its kernel (marbctl.worker_preload), so they start at once and never inherit
    # the coordinator's threads or open database handles.
    method = "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"
    context = multiprocessing.get_context(method)
    if method == "forkserver":
        context.set_forkserver_preload(["marbctl.runner", "marbctl.worker_preload"])
    executor = ProcessPoolExecutor(
        max_workers=workers, mp_context=context, initializer=_ignore_interrupts
    )

    def stop() -> None:
        # ProcessPoolExecutor has no public way to end running calls before Python 3.14's
        # terminate_workers(); its process table (emptied by shutdown) is the only handle.
        terminate = getattr(executor, "terminate_workers", None)
        if terminate is not None:
            terminate()
            return
        processes = list((getattr(executor, "_processes", None) or {}).values())
        executor.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            process.kill()
        for process in processes:
            process.join(timeout=5)

    # One more run than workers keeps a worker busy while the coordinator stores a result.
    return _Pool(executor, workers + 1, stop)


def _dask_pool(workers: int, scheduler: str | None) -> _Pool:
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise ExecutorError(
            "--executor dask needs the 'distributed' package: pip install 'marbctl[dask]'"
        ) from None
    release: list[Any] = []
    try:
        if scheduler is None:
            cluster = LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                silence_logs=logging.ERROR,
            )
            release.append(cluster.close)
            client = Client(cluster)
        else:
            client = Client(scheduler, timeout="20s")
    except (OSError, TimeoutError) as error:
        for close in release:
            close()
        raise ExecutorError(f"cannot reach the dask scheduler {scheduler}: {error}") from None
    release.insert(0, client.close)
    threads = sum(client.nthreads().values()) or workers
    executor = client.get_executor(pure=False)

    def stop() -> None:
        # Cancels every future; tasks already running on the cluster finish there unheard.
        executor.shutdown(wait=False)

    return _Pool(executor, threads + 1, stop, release)


@contextmanager
def _open_pool(options: RunnerOptions) -> Iterator[_Pool]:
    workers = options.workers or available_cores()
    if options.executor == "dask":
        pool = _dask_pool(workers, options.scheduler)
    elif options.executor == "local":
        pool = _local_pool(workers)
    else:
        raise ExecutorError(f"unknown executor {options.executor!r}: expected 'local' or 'dask'")
    try:
        yield pool
    except BaseException:
        pool.stop()
        raise
    else:
        pool.executor.shutdown(wait=True)
    finally:
        for close in pool.release:
            close()


class _Interrupts:
    """Ctrl-C and SIGTERM during a run: noted by the handler, acted on between transactions.

    Raising KeyboardInterrupt wherever the signal lands could leave a store transaction open
    with the write lock held, and the clean-up that marks the runs killed would then wait for
    it; the coordinator instead checks :meth:`check` between its steps. A second signal does not
    wait. Handlers are only installed in the main thread (Python allows no others).
    """

    def __init__(self) -> None:
        self.requested = False
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> _Interrupts:
        if threading.current_thread() is threading.main_thread():
            for signum in (signal.SIGINT, signal.SIGTERM):
                self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, *_exc: object) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)

    def _handle(self, _signum: int, _frame: Any) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def check(self) -> None:
        """Raise KeyboardInterrupt if an interrupt was requested."""
        if self.requested:
            raise KeyboardInterrupt


def run_experiment(
    file: ExperimentFile,
    storage: Storage,
    options: RunnerOptions | None = None,
    listener: RunListener | None = None,
) -> RunSummary:
    """Execute every run of ``file`` that is not finished, storing each as it ends.

    Args:
        file: the experiment to run.
        storage: the results store (this process becomes its writer).
        options: executor, workers, retries and heartbeat settings.
        listener: receives progress.

    Returns:
        What was done. On Ctrl-C or SIGTERM (handled here when called from the main thread) or a
        KeyboardInterrupt, the runs in flight are marked killed and a summary with
        ``interrupted=True`` is returned.

    Raises:
        ExperimentChangedError: the name is registered with a different definition.
        ExecutorError: the executor cannot be started, or a worker process died.
    """
    options = options or RunnerOptions()
    record, new = storage.register_experiment(file)
    experiment_id = record.experiment_id
    reset = storage.reset_failed(experiment_id) if options.retry_failed else 0
    coordinator = storage.add_coordinator(options.executor)
    finished = failed = released = killed = 0
    interrupted = False
    try:
        with _Interrupts() as interrupts:
            released, finished, failed, killed = _execute(
                storage, experiment_id, coordinator, options, listener, interrupts
            )
    except _Interrupted as interruption:
        interrupted, released, killed = True, interruption.released, interruption.killed
    except KeyboardInterrupt:
        interrupted = True
    finally:
        storage.stop_coordinator(coordinator)
    return RunSummary(
        experiment=record.name,
        new=new,
        finished=finished,
        failed=failed,
        released=released,
        reset=reset,
        counts=storage.status_counts(experiment_id),
        interrupted=interrupted,
        killed=killed,
    )


def _execute(
    storage: Storage,
    experiment_id: int,
    coordinator: str,
    options: RunnerOptions,
    listener: RunListener | None,
    interrupts: _Interrupts,
) -> tuple[int, int, int, int]:
    """Release stale runs, then drive a pool; returns (released, finished, failed, killed)."""
    released = storage.release_stale_runs(experiment_id, options.stale_after_s)
    counts = storage.status_counts(experiment_id)
    to_run = counts["pending"] + counts["killed"]
    if not to_run:
        return released, 0, 0, 0
    if listener is not None:
        listener.begin(to_run, sum(counts.values()), counts["finished"])
    interrupts.check()
    with _open_pool(options) as pool:
        try:
            finished, failed = _drive(
                storage, experiment_id, coordinator, pool, options, listener, interrupts
            )
        except BaseException as error:
            # Interrupted, or the executor broke: every run this coordinator holds (in flight,
            # or claimed a moment before) runs again later.
            killed = storage.kill_runs(coordinator)
            if isinstance(error, KeyboardInterrupt):
                raise _Interrupted(released, killed) from None
            raise
    return released, finished, failed, 0


class _Interrupted(KeyboardInterrupt):
    """KeyboardInterrupt carrying what the coordinator did before it."""

    def __init__(self, released: int, killed: int) -> None:
        super().__init__()
        self.released = released
        self.killed = killed


def _drive(
    storage: Storage,
    experiment_id: int,
    coordinator: str,
    pool: _Pool,
    options: RunnerOptions,
    listener: RunListener | None,
    interrupts: _Interrupts,
) -> tuple[int, int]:
    """Keep the pool full from the store until nothing is left to claim; returns (ok, failed)."""
    inflight: dict[Future[RunOutcome], RunRecord] = {}
    finished = failed = 0
    exhausted = False
    last_beat = time.monotonic()
    while True:
        interrupts.check()
        if not exhausted and len(inflight) < pool.capacity:
            claimed = storage.claim_runs(experiment_id, coordinator, pool.capacity - len(inflight))
            exhausted = not claimed
            for run in claimed:
                task = RunTask(run.run_id, run.settings, run.seed)
                try:
                    inflight[pool.executor.submit(execute_run, task)] = run
                except BrokenExecutor as error:
                    raise ExecutorError(
                        f"the executor cannot take runs ({error}); the runs in flight are "
                        "marked killed; run again to go on"
                    ) from None
        if not inflight:
            return finished, failed
        # A short wait: an interrupt is acted on within INTERRUPT_POLL_S.
        timeout = min(options.heartbeat_s, INTERRUPT_POLL_S)
        done, _ = wait(list(inflight), timeout=timeout, return_when=FIRST_COMPLETED)
        for future in done:
            run = inflight.pop(future)
            status, duration = _store(storage, coordinator, run, future)
            if status == "finished":
                finished += 1
            elif status == "failed":
                failed += 1
            if listener is not None and status in ("finished", "failed"):
                listener.run_done(run, status, duration)
        if time.monotonic() - last_beat >= options.heartbeat_s:
            storage.beat(coordinator)
            last_beat = time.monotonic()


def _store(
    storage: Storage, coordinator: str, run: RunRecord, future: Future[RunOutcome]
) -> tuple[str, float]:
    """Write one returned run; returns its status ('discarded' if no longer held)."""
    try:
        outcome = future.result()
    except BrokenExecutor as error:
        # A worker process died (a crash, the OOM killer): the pool is unusable. This run is
        # failed with the executor's message; the caller kills the others it holds.
        text = "".join(traceback.format_exception(error))
        storage.fail_run(run.run_id, coordinator, text, None, None)
        raise ExecutorError(
            f"a worker process died while computing run {run.run_id} ({error}); it is marked "
            "failed, the runs in flight killed; run again to go on"
        ) from None
    except Exception as error:
        # The executor could not ship the call or its result (e.g. a dask worker lost): the run
        # is failed with what the executor says, and --retry-failed repeats it.
        text = "".join(traceback.format_exception(error))
        stored = storage.fail_run(run.run_id, coordinator, text, None, None)
        return ("failed" if stored else "discarded"), 0.0
    if outcome.data is not None:
        stored = storage.finish_run(run.run_id, coordinator, outcome.data)
        return ("finished" if stored else "discarded"), outcome.duration_s
    stored = storage.fail_run(
        run.run_id, coordinator, outcome.error or "", outcome.duration_s, outcome.provenance
    )
    return ("failed" if stored else "discarded"), outcome.duration_s

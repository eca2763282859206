"""The coordinator of ``marbctl run``: pending runs -> an executor -> the store.

The coordinator registers the experiment, claims runs from the store a few at a time, submits
them to a ``concurrent.futures`` executor (local worker processes, or a ``distributed`` cluster
through its executor) and stores each result in one transaction as it comes back; it is the only
process that writes. Workers only compute (:mod:`marbctl.worker`) and return the run's rows
already serialised, so the coordinator's share per run is one insert.

While it works the coordinator beats its heartbeat row; a later coordinator treats the running
runs of a coordinator whose heartbeat has stopped (or whose process is gone) as stale and runs
them again. Interrupting (Ctrl-C, SIGTERM) marks the runs in flight ``killed``; they run again
on the next start. A local worker process that dies (killed from outside, the OOM killer) takes
the pool with it: the runs in flight go back to the queue and a new pool takes over, up to
:data:`MAX_WORKER_DEATHS` times per run; local workers and their fork server die with the
coordinator, even under ``kill -9``.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import signal
import threading
import time
import traceback
from collections.abc import Callable, Iterator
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
from typing import Any, Literal, Protocol, get_args

from marbctl.errors import MarbctlError
from marbctl.experiment import ExperimentFile
from marbctl.store.storage import STALE_AFTER_S, ExperimentNotFoundError, RunRecord, Storage
from marbctl.worker import RunOutcome, RunTask, execute_run, start_worker

ExecutorKind = Literal["local", "dask"]

#: Seconds between the coordinator's checks for Ctrl-C / SIGTERM while it waits for runs.
INTERRUPT_POLL_S = 0.2


#: How often one run may lose its worker process before it is marked failed; a run that kills
#: its worker every time (memory) must not loop forever.
MAX_WORKER_DEATHS = 3

#: Seconds a pool's manager thread gets to notice its killed workers before it is unblocked.
MANAGER_JOIN_S = 2.0


class ExecutorError(MarbctlError, RuntimeError):
    """An executor that cannot be started (missing extra, unreachable scheduler)."""


def available_cores() -> int:
    """Cores this process may use (its CPU affinity where the OS tells it)."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)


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

    def stage(self, text: str) -> None:
        """What the coordinator is doing before the first run comes back (one line)."""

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
        added: runs a grown study (more seeds) added to a registered experiment.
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
    added: int = 0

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
    """An executor with its capacity and how to end it: ``stop`` at once, ``release`` after.

    ``lost`` says whether one of its worker processes has died (local pools only).
    """

    executor: Executor
    capacity: int
    stop: Any
    release: list[Any] = field(default_factory=list)
    lost: Callable[[], bool] = lambda: False


def _local_pool(workers: int) -> _Pool:
    # forkserver: workers fork from a clean single-threaded server that has imported the engine
    # and compiled its kernel (marbctl.worker_preload), so they start at once and never inherit
    # the coordinator's threads or open database handles.
    method = "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"
    context = multiprocessing.get_context(method)
    if method == "forkserver":
        context.set_forkserver_preload(["marbctl.worker", "marbctl.worker_preload"])
    executor = ProcessPoolExecutor(
        max_workers=workers, mp_context=context, initializer=start_worker
    )

    def stop() -> None:
        # ProcessPoolExecutor has no public way to end running calls before Python 3.14's
        # terminate_workers(); its process table (emptied by shutdown) is the only handle.
        terminate = getattr(executor, "terminate_workers", None)
        if terminate is not None:
            terminate()
            return
        processes = list((getattr(executor, "_processes", None) or {}).values())
        # shutdown() forgets the manager thread and the result queue: take them first.
        manager = getattr(executor, "_executor_manager_thread", None)
        results = getattr(executor, "_result_queue", None)
        executor.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            process.kill()
        for process in processes:
            process.join(timeout=5)
        _unblock_manager(manager, results)

    def lost() -> bool:
        # Workers end only when the pool shuts down; the pool's own thread usually notices a
        # death first and breaks every future, but not a worker killed while it sent its result.
        processes = (getattr(executor, "_processes", None) or {}).values()
        return any(process.exitcode is not None for process in list(processes))

    # One more run than workers keeps a worker busy while the coordinator stores a result.
    return _Pool(executor, workers + 1, stop, lost=lost)


def _unblock_manager(manager: threading.Thread | None, results: Any) -> None:
    """End a pool's manager thread that waits for the rest of a result no worker will send.

    A worker killed while it writes its result leaves half a message in the result pipe; the
    manager thread then waits in ``recv`` forever, and Python's exit, which joins it, hangs. The
    coordinator holds the pipe's other end, so it completes the message with zero bytes: the
    manager fails to unpickle them, marks the pool broken and ends.
    """
    if manager is None:
        return
    manager.join(MANAGER_JOIN_S)
    writer = getattr(results, "_writer", None)
    if not manager.is_alive() or writer is None:
        return
    descriptor = writer.fileno()
    os.set_blocking(descriptor, False)
    chunk = bytes(65536)
    deadline = time.monotonic() + 30.0
    while manager.is_alive() and time.monotonic() < deadline:
        try:
            os.write(descriptor, chunk)
        except BlockingIOError:
            manager.join(0.01)
        except OSError:
            return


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
        known = " or ".join(repr(kind) for kind in get_args(ExecutorKind))
        raise ExecutorError(f"unknown executor {options.executor!r}: expected {known}")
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


class _WorkerDied(Exception):
    """A local worker process died: the pool is broken, its runs in flight must run again."""

    def __init__(self, run_ids: list[int], reason: str) -> None:
        super().__init__(reason)
        self.run_ids = run_ids
        self.reason = reason


@dataclass
class _Tally:
    """Runs finished and failed by this coordinator, and worker deaths by run id."""

    finished: int = 0
    failed: int = 0
    deaths: dict[int, int] = field(default_factory=dict)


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
        ExecutorError: the executor cannot be started.
    """
    options = options or RunnerOptions()
    experiment = file.experiment
    try:
        existing = storage.get_experiment(experiment.name)
    except ExperimentNotFoundError:
        adding = experiment.run_count()
    else:
        grows = experiment.grows(existing.fingerprint, existing.seeds)
        adding = (experiment.seeds - existing.seeds) * experiment.cell_count() if grows else 0
    if listener is not None and adding:
        listener.stage(f"registering {adding:,} runs in {storage.path}")
    record, new = storage.register_experiment(file)
    experiment_id = record.experiment_id
    reset = storage.reset_failed(experiment_id) if options.retry_failed else 0
    coordinator = storage.add_coordinator(options.executor)
    tally = _Tally()
    released = killed = 0
    interrupted = False
    try:
        with _Interrupts() as interrupts:
            released = _execute(
                storage, experiment_id, coordinator, options, listener, interrupts, tally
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
        finished=tally.finished,
        failed=tally.failed,
        released=released,
        reset=reset,
        counts=storage.status_counts(experiment_id),
        interrupted=interrupted,
        killed=killed,
        added=0 if new else adding,
    )


def _execute(
    storage: Storage,
    experiment_id: int,
    coordinator: str,
    options: RunnerOptions,
    listener: RunListener | None,
    interrupts: _Interrupts,
    tally: _Tally,
) -> int:
    """Release stale runs, then drive pools until nothing is left; returns the runs released."""
    released = storage.release_stale_runs(experiment_id, options.stale_after_s)
    counts = storage.status_counts(experiment_id)
    to_run = counts["pending"] + counts["killed"]
    if not to_run:
        return released
    if listener is not None:
        workers = options.workers or available_cores()
        where = "dask workers" if options.executor == "dask" else f"{workers} workers"
        listener.stage(f"starting {where}: loading the engine and its kernel takes some seconds")
        listener.begin(to_run, sum(counts.values()), counts["finished"])
    while True:
        interrupts.check()
        try:
            with _open_pool(options) as pool:
                try:
                    _drive(
                        storage,
                        experiment_id,
                        coordinator,
                        pool,
                        options,
                        listener,
                        interrupts,
                        tally,
                    )
                except _WorkerDied:
                    raise
                except BaseException as error:
                    # Interrupted, or the executor broke: every run this coordinator holds (in
                    # flight, or claimed a moment before) runs again later.
                    killed = storage.kill_runs(coordinator)
                    if isinstance(error, KeyboardInterrupt):
                        raise _Interrupted(released, killed) from None
                    raise
            return released
        except _WorkerDied as death:
            _requeue(storage, coordinator, death, tally, listener)


def _requeue(
    storage: Storage,
    coordinator: str,
    death: _WorkerDied,
    tally: _Tally,
    listener: RunListener | None,
) -> None:
    """After a worker died: its pool's runs in flight run again, or fail after too many deaths.

    Which run's worker died the pool does not say, so each run in flight counts one death.
    """
    for run_id in death.run_ids:
        tally.deaths[run_id] = tally.deaths.get(run_id, 0) + 1
        if tally.deaths[run_id] >= MAX_WORKER_DEATHS:
            error = (
                f"its worker process died {MAX_WORKER_DEATHS} times while it was in flight "
                f"(last: {death.reason}); it may need more memory than a worker has"
            )
            if storage.fail_run(run_id, coordinator, error, None, None):
                tally.failed += 1
    storage.kill_runs(coordinator, reason=f"worker died: {death.reason}")
    if listener is not None:
        listener.stage(
            f"a worker process died ({death.reason}); its runs in flight go back to the queue "
            "and new workers start"
        )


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
    tally: _Tally,
) -> None:
    """Keep the pool full from the store until nothing is left to claim.

    Raises:
        _WorkerDied: a local worker process died; the pool is unusable.
    """
    inflight: dict[Future[RunOutcome], RunRecord] = {}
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
                    held = {record.run_id for record in (*inflight.values(), *claimed)}
                    raise _WorkerDied(sorted(held), str(error)) from None
        if not inflight:
            return
        # A short wait: an interrupt is acted on within INTERRUPT_POLL_S.
        timeout = min(options.heartbeat_s, INTERRUPT_POLL_S)
        done, _ = wait(list(inflight), timeout=timeout, return_when=FIRST_COMPLETED)
        for future in done:
            run = inflight[future]
            try:
                status, duration = _store(storage, coordinator, run, future)
            except BrokenExecutor as error:
                raise _WorkerDied(
                    [record.run_id for record in inflight.values()], str(error)
                ) from None
            del inflight[future]
            if status == "finished":
                tally.finished += 1
            elif status == "failed":
                tally.failed += 1
            if listener is not None and status in ("finished", "failed"):
                listener.run_done(run, status, duration)
        if inflight and pool.lost():
            running = [record.run_id for record in inflight.values()]
            raise _WorkerDied(running, "a worker process ended while its pool was in use")
        if time.monotonic() - last_beat >= options.heartbeat_s:
            storage.beat(coordinator)
            last_beat = time.monotonic()


def _store(
    storage: Storage, coordinator: str, run: RunRecord, future: Future[RunOutcome]
) -> tuple[str, float]:
    """Write one returned run; returns its status ('discarded' if no longer held).

    Raises:
        BrokenExecutor: a worker process died (a crash, the OOM killer, a kill from outside).
    """
    try:
        outcome = future.result()
    except BrokenExecutor:
        raise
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

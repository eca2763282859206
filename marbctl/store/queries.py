"""Read-only queries over an experiment's stored runs: aggregates the report needs per run.

Each function takes the store and an experiment id and returns plain frozen dataclasses keyed by
run id, computed in one SQL statement over the documented tables (docs/database.md) through a
read-only connection, so reading can never write to a database that a study is filling. The
statements look rows up by the primary keys (``snapshots``' ``(run_id, cycle, robot)``,
``automata``' ``(run_id, robot, kind)``) and the runs' ``(experiment_id, status)`` index: for the
paper's 2080 runs (390 MB) they read the few records each run needs, not the whole table.
"""

from __future__ import annotations

import math
import sqlite3
from dataclasses import dataclass
from typing import Any

from marbctl.store.storage import Storage


@dataclass(frozen=True)
class Activity:
    """What some robots did over the last cycles of their runs, summed over robots.

    The guard against exploits of the fitness function (docs/spec.md §10): a "successful" population
    that hardly moves (standing in a used-up Move state) or is blocked most of the time (pressing
    against walls) does not avoid collisions.

    Attributes:
        robot_cycles: robots x cycles of the windows.
        moving_cycles: cycles in which a robot actually moved.
        collisions: collisions counted (under the run's ``collision_count`` rule).
        blocked_cycles: cycles in which a robot's step was blocked, whatever the rule; None if
            some of the runs were stored before schema revision 0004, which did not record it.
    """

    robot_cycles: int = 0
    moving_cycles: int = 0
    collisions: int = 0
    blocked_cycles: int | None = 0

    def __add__(self, other: Activity) -> Activity:
        blocked = (
            None
            if self.blocked_cycles is None or other.blocked_cycles is None
            else self.blocked_cycles + other.blocked_cycles
        )
        return Activity(
            self.robot_cycles + other.robot_cycles,
            self.moving_cycles + other.moving_cycles,
            self.collisions + other.collisions,
            blocked,
        )

    @property
    def moving_share(self) -> float:
        """Share of robot-cycles spent moving, 0..1 (NaN without data)."""
        return self.moving_cycles / self.robot_cycles if self.robot_cycles else math.nan

    @property
    def blocked_share(self) -> float:
        """Share of robot-cycles with a blocked step, 0..1 (NaN without data or not recorded)."""
        if not self.robot_cycles or self.blocked_cycles is None:
            return math.nan
        return self.blocked_cycles / self.robot_cycles

    @property
    def collisions_per_1000(self) -> float:
        """Collisions per robot and 1000 cycles (NaN without data)."""
        return 1000.0 * self.collisions / self.robot_cycles if self.robot_cycles else math.nan


@dataclass(frozen=True)
class PositiveRecords:
    """When a run's records show a robot with positive fitness.

    Attributes:
        first: the first recorded cycle with a robot of fitness > 0; None if no record has one.
        last: the last such cycle; None likewise.
        last_record: the run's last recorded cycle.
    """

    first: int | None
    last: int | None
    last_record: int


def positive_records(storage: Storage, experiment_id: int) -> dict[int, PositiveRecords]:
    """Per finished run with records, the first and last recorded cycle with a positive robot.

    Each bound is one walk along the run's records in cycle order that stops at the first
    positive row (SQLite's min/max optimisation on the primary key); the last is looked for only
    where a first exists, so a run that never had one is read once.
    """
    rows = _query(
        storage,
        "WITH firsts AS MATERIALIZED (SELECT r.run_id, "
        "  (SELECT MIN(x.cycle) FROM snapshots AS x "
        "   WHERE x.run_id = r.run_id AND x.fitness > 0) AS first, "
        "  (SELECT MAX(x.cycle) FROM snapshots AS x WHERE x.run_id = r.run_id) AS stop "
        "  FROM runs AS r WHERE r.experiment_id = ? AND r.status = 'finished') "
        "SELECT run_id, first, CASE WHEN first IS NOT NULL THEN "
        "  (SELECT MAX(x.cycle) FROM snapshots AS x "
        "   WHERE x.run_id = firsts.run_id AND x.fitness > 0) END, stop "
        "FROM firsts WHERE stop IS NOT NULL",
        (experiment_id,),
    )
    return {run_id: PositiveRecords(first, last, stop) for run_id, first, last, stop in rows}


def window_activity(
    storage: Storage, experiment_id: int, window: int, *, successful_only: bool = False
) -> dict[int, Activity]:
    """Per finished run, its robots' activity over the run's last ``window`` cycles.

    The snapshots' counters are cumulative, so the window is the last record minus the latest
    record at least ``window`` cycles before it (the start of the run, all zeros, where there is
    none), as :func:`marbctl.report.groups.window_counts` takes it.

    Args:
        storage: the store.
        experiment_id: the experiment.
        window: the window's length in cycles.
        successful_only: count only the successful robots, those whose final genome has
            fitness > 0 (``automata.fitness``, as the run's ``successful_robots`` counts them);
            runs without one are left out.
    """
    successful = (
        "JOIN automata AS a ON a.run_id = e.run_id AND a.robot = e.robot "
        "  AND a.kind = 'final' AND a.fitness > 0 "
        if successful_only
        else ""
    )
    rows = _query(
        storage,
        "WITH stops AS MATERIALIZED (SELECT r.run_id, "
        "  (SELECT MAX(x.cycle) FROM snapshots AS x WHERE x.run_id = r.run_id) AS stop "
        "  FROM runs AS r WHERE r.experiment_id = ? AND r.status = 'finished'), "
        "bounds AS MATERIALIZED (SELECT run_id, stop, "
        "  (SELECT MAX(x.cycle) FROM snapshots AS x WHERE x.run_id = stops.run_id "
        "   AND x.cycle <= stops.stop - ?) AS start FROM stops WHERE stop IS NOT NULL) "
        "SELECT e.run_id, "
        "  SUM(e.cycle - COALESCE(bounds.start, 0)), "
        "  SUM(e.moving_cycles - COALESCE(b.moving_cycles, 0)), "
        "  SUM(e.collisions - COALESCE(b.collisions, 0)), "
        # NULL (not recorded before revision 0004) makes the difference and the sum NULL; COUNT
        # tells a run recorded throughout from one that is not.
        "  SUM(e.blocked_cycles - COALESCE(b.blocked_cycles, 0)), "
        "  COUNT(e.blocked_cycles) = COUNT(*) AND COUNT(b.blocked_cycles) = COUNT(b.robot) "
        "FROM bounds JOIN snapshots AS e ON e.run_id = bounds.run_id AND e.cycle = bounds.stop "
        "LEFT JOIN snapshots AS b ON b.run_id = e.run_id AND b.robot = e.robot "
        "  AND b.cycle = bounds.start "
        f"{successful}"
        "GROUP BY e.run_id",
        (experiment_id, window),
    )
    return {
        run_id: Activity(int(rc), int(mv), int(col), int(bl) if recorded else None)
        for run_id, rc, mv, col, bl, recorded in rows
    }


def _query(storage: Storage, sql: str, parameters: tuple[Any, ...]) -> list[Any]:
    """Rows of one statement over a read-only connection to the store's file."""
    uri = storage.path.resolve().as_uri() + "?mode=ro"
    connection = sqlite3.connect(uri, uri=True)
    try:
        return connection.execute(sql, parameters).fetchall()
    finally:
        connection.close()

"""Genome traffic in the views: `run_results` and `cell_summary` show what revision 0005 stores.

``run_results`` gains the runs' ``matings``, ``genome_bytes`` and ``successful_genome_bytes``;
``cell_summary`` gains ``matings_per_robot`` and ``genome_bytes_per_robot`` over the cell's
finished runs (NULL where a run stored before revision 0005 did not record them). Both views are
dropped and re-created.

Revision ID: 0006
Revises: 0005
Created: 2026-12-18
"""

from __future__ import annotations

from collections.abc import Sequence

from alembic import op

revision: str = "0006"
down_revision: str | None = "0005"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

_RUN_RESULTS = """
CREATE VIEW run_results AS
SELECT e.name AS experiment, r.run_id, r.cell, r.replicate, r.seed,
       r.memory_genome, r.task, r.recombination, r.parents, r.cell_json, r.status,
       r.successful_robots, r.robots, r.mean_fitness, r.successful, r.duration_s{traffic}
FROM runs AS r JOIN experiments AS e ON e.experiment_id = r.experiment_id
"""

_CELL_SUMMARY = """
CREATE VIEW cell_summary AS
SELECT e.name AS experiment, r.cell, r.cell_json,
       r.memory_genome, r.task, r.recombination, r.parents,
       COUNT(*) AS runs,
       COUNT(CASE WHEN r.status = 'finished' THEN 1 END) AS finished,
       SUM(r.successful) AS successful_runs,
       100.0 * SUM(r.successful) / NULLIF(COUNT(CASE WHEN r.status = 'finished' THEN 1 END), 0)
           AS run_success_pct,
       100.0 * SUM(r.successful_robots) / NULLIF(SUM(r.robots), 0) AS robot_success_pct,
       AVG(r.mean_fitness) AS mean_fitness{traffic}
FROM runs AS r JOIN experiments AS e ON e.experiment_id = r.experiment_id
GROUP BY r.experiment_id, r.cell
"""

# A cell's traffic is NULL as soon as one of its finished runs did not record it.
_CELL_TRAFFIC = """,
       CASE WHEN COUNT(CASE WHEN r.status = 'finished' AND r.matings IS NULL THEN 1 END) = 0
            THEN 1.0 * SUM(r.matings) / NULLIF(SUM(r.robots), 0) END AS matings_per_robot,
       CASE WHEN COUNT(CASE WHEN r.status = 'finished' AND r.matings IS NULL THEN 1 END) = 0
            THEN 1.0 * SUM(r.genome_bytes) / NULLIF(SUM(r.robots), 0) END
           AS genome_bytes_per_robot"""


def _views(with_traffic: bool) -> None:
    op.execute("DROP VIEW run_results")
    op.execute("DROP VIEW cell_summary")
    run_traffic = ", r.matings, r.genome_bytes, r.successful_genome_bytes" if with_traffic else ""
    op.execute(_RUN_RESULTS.format(traffic=run_traffic))
    op.execute(_CELL_SUMMARY.format(traffic=_CELL_TRAFFIC if with_traffic else ""))


def upgrade() -> None:
    """Apply this revision."""
    _views(True)


def downgrade() -> None:
    """Revert this revision: the views as revision 0001 defines them."""
    _views(False)

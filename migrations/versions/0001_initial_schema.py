"""The initial schema: experiments, coordinators, runs, snapshots, automata and the views.

Revision ID: 0001
Revises:
Created: 2026-12-14
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0001"
down_revision: str | None = None
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

# The views as this revision defines them (docs/database.md); a later revision that changes one
# drops and re-creates it with its own copy of the text.
VIEWS = {
    "run_results": """
CREATE VIEW run_results AS
SELECT e.name AS experiment, r.run_id, r.cell, r.replicate, r.seed,
       r.memory_genome, r.task, r.recombination, r.parents, r.cell_json, r.status,
       r.successful_robots, r.robots, r.mean_fitness, r.successful, r.duration_s
FROM runs AS r JOIN experiments AS e ON e.experiment_id = r.experiment_id
""",
    "cell_summary": """
CREATE VIEW cell_summary AS
SELECT e.name AS experiment, r.cell, r.cell_json,
       r.memory_genome, r.task, r.recombination, r.parents,
       COUNT(*) AS runs,
       COUNT(CASE WHEN r.status = 'finished' THEN 1 END) AS finished,
       SUM(r.successful) AS successful_runs,
       100.0 * SUM(r.successful) / NULLIF(COUNT(CASE WHEN r.status = 'finished' THEN 1 END), 0)
           AS run_success_pct,
       100.0 * SUM(r.successful_robots) / NULLIF(SUM(r.robots), 0) AS robot_success_pct,
       AVG(r.mean_fitness) AS mean_fitness
FROM runs AS r JOIN experiments AS e ON e.experiment_id = r.experiment_id
GROUP BY r.experiment_id, r.cell
""",
    "set_summary": """
CREATE VIEW set_summary AS
SELECT e.name AS experiment, r.memory_genome, r.task, r.recombination,
       COUNT(CASE WHEN r.status = 'finished' THEN 1 END) AS finished,
       100.0 * SUM(r.successful_robots) / NULLIF(SUM(r.robots), 0) AS robot_success_pct,
       100.0 * SUM(r.successful) / NULLIF(COUNT(CASE WHEN r.status = 'finished' THEN 1 END), 0)
           AS run_success_pct,
       AVG(r.mean_fitness) AS mean_fitness
FROM runs AS r JOIN experiments AS e ON e.experiment_id = r.experiment_id
WHERE r.parents > 1
GROUP BY r.experiment_id, r.memory_genome, r.task, r.recombination
""",
    "experiment_progress": """
CREATE VIEW experiment_progress AS
SELECT e.name AS experiment, COUNT(r.run_id) AS runs,
       COUNT(CASE WHEN r.status = 'pending' THEN 1 END) AS pending,
       COUNT(CASE WHEN r.status = 'running' THEN 1 END) AS running,
       COUNT(CASE WHEN r.status = 'finished' THEN 1 END) AS finished,
       COUNT(CASE WHEN r.status = 'failed' THEN 1 END) AS failed,
       COUNT(CASE WHEN r.status = 'killed' THEN 1 END) AS killed,
       100.0 * COUNT(CASE WHEN r.status = 'finished' THEN 1 END) / NULLIF(COUNT(r.run_id), 0)
           AS finished_pct
FROM experiments AS e LEFT JOIN runs AS r ON r.experiment_id = e.experiment_id
GROUP BY e.experiment_id
""",
    "final_automata": """
CREATE VIEW final_automata AS
SELECT e.name AS experiment, r.run_id, r.cell, r.replicate,
       r.memory_genome, r.task, r.recombination, r.parents,
       a.robot, a.kind, a.fitness, a.automaton_json
FROM automata AS a
JOIN runs AS r ON r.run_id = a.run_id
JOIN experiments AS e ON e.experiment_id = r.experiment_id
""",
}


def upgrade() -> None:
    """Apply this revision."""
    op.create_table(
        "coordinators",
        sa.Column("coordinator_id", sa.String(length=36), nullable=False),
        sa.Column("host", sa.String(length=255), nullable=False),
        sa.Column("pid", sa.Integer(), nullable=False),
        sa.Column("executor", sa.String(length=20), nullable=False),
        sa.Column("started_at", sa.DateTime(), nullable=False),
        sa.Column("heartbeat_at", sa.DateTime(), nullable=False),
        sa.Column("stopped_at", sa.DateTime(), nullable=True),
        sa.PrimaryKeyConstraint("coordinator_id"),
    )
    op.create_table(
        "experiments",
        sa.Column("experiment_id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=100), nullable=False),
        sa.Column("description", sa.Text(), nullable=False),
        sa.Column("file_path", sa.Text(), nullable=False),
        sa.Column("file_text", sa.Text(), nullable=False),
        sa.Column("fingerprint", sa.String(length=64), nullable=False),
        sa.Column("seeds", sa.Integer(), nullable=False),
        sa.Column("base_seed", sa.Integer(), nullable=False),
        sa.Column("settings_json", sa.Text(), nullable=False),
        sa.Column("grid_json", sa.Text(), nullable=False),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.PrimaryKeyConstraint("experiment_id"),
        sa.UniqueConstraint("name"),
    )
    op.create_table(
        "runs",
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("experiment_id", sa.Integer(), nullable=False),
        sa.Column("cell", sa.Integer(), nullable=False),
        sa.Column("replicate", sa.Integer(), nullable=False),
        sa.Column("seed", sa.Integer(), nullable=False),
        sa.Column("memory_genome", sa.Boolean(), nullable=False),
        sa.Column("task", sa.String(length=32), nullable=False),
        sa.Column("recombination", sa.String(length=32), nullable=False),
        sa.Column("parents", sa.Integer(), nullable=False),
        sa.Column("cell_json", sa.Text(), nullable=False),
        sa.Column("settings_json", sa.Text(), nullable=False),
        sa.Column("status", sa.String(length=16), nullable=False),
        sa.Column("attempts", sa.Integer(), nullable=False),
        sa.Column("coordinator_id", sa.String(length=36), nullable=True),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.Column("started_at", sa.DateTime(), nullable=True),
        sa.Column("finished_at", sa.DateTime(), nullable=True),
        sa.Column("duration_s", sa.Float(), nullable=True),
        sa.Column("error", sa.Text(), nullable=True),
        sa.Column("marbctl_version", sa.String(length=40), nullable=True),
        sa.Column("git_commit", sa.String(length=40), nullable=True),
        sa.Column("host", sa.String(length=255), nullable=True),
        sa.Column("python_version", sa.String(length=40), nullable=True),
        sa.Column("numpy_version", sa.String(length=40), nullable=True),
        sa.Column("numba_version", sa.String(length=40), nullable=True),
        sa.Column("successful_robots", sa.Integer(), nullable=True),
        sa.Column("robots", sa.Integer(), nullable=True),
        sa.Column("mean_fitness", sa.Float(), nullable=True),
        sa.Column("successful", sa.Boolean(), nullable=True),
        sa.CheckConstraint(
            "status IN ('pending', 'running', 'finished', 'failed', 'killed')",
            name="ck_runs_status",
        ),
        sa.ForeignKeyConstraint(
            ["coordinator_id"], ["coordinators.coordinator_id"], ondelete="SET NULL"
        ),
        sa.ForeignKeyConstraint(
            ["experiment_id"], ["experiments.experiment_id"], ondelete="CASCADE"
        ),
        sa.PrimaryKeyConstraint("run_id"),
        sa.UniqueConstraint("experiment_id", "cell", "replicate", name="uq_runs_cell_replicate"),
    )
    op.create_index("ix_runs_experiment_status", "runs", ["experiment_id", "status"])
    op.create_table(
        "automata",
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("robot", sa.Integer(), nullable=False),
        sa.Column("kind", sa.String(length=8), nullable=False),
        sa.Column("automaton_json", sa.Text(), nullable=False),
        sa.Column("fitness", sa.Float(), nullable=False),
        sa.CheckConstraint("kind IN ('final', 'memory')", name="ck_automata_kind"),
        sa.ForeignKeyConstraint(["run_id"], ["runs.run_id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("run_id", "robot", "kind"),
        sqlite_with_rowid=False,
    )
    op.create_table(
        "snapshots",
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("cycle", sa.Integer(), nullable=False),
        sa.Column("robot", sa.Integer(), nullable=False),
        sa.Column("fitness", sa.Float(), nullable=False),
        sa.Column("stored_fitness", sa.Float(), nullable=True),
        sa.Column("states", sa.Integer(), nullable=False),
        sa.Column("transitions", sa.Integer(), nullable=False),
        sa.Column("reachable", sa.Integer(), nullable=False),
        sa.Column("x", sa.Float(), nullable=False),
        sa.Column("y", sa.Float(), nullable=False),
        sa.Column("heading", sa.Float(), nullable=False),
        sa.Column("collisions", sa.Integer(), nullable=False),
        sa.Column("gate_passes", sa.Integer(), nullable=False),
        sa.Column("moving_cycles", sa.Integer(), nullable=False),
        sa.ForeignKeyConstraint(["run_id"], ["runs.run_id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("run_id", "cycle", "robot"),
        sqlite_with_rowid=False,
    )
    for view in VIEWS.values():
        op.execute(view)


def downgrade() -> None:
    """Revert this revision."""
    for name in reversed(VIEWS):
        op.execute(f"DROP VIEW {name}")
    op.drop_table("snapshots")
    op.drop_table("automata")
    op.drop_index("ix_runs_experiment_status", table_name="runs")
    op.drop_table("runs")
    op.drop_table("experiments")
    op.drop_table("coordinators")

"""Behaviour groups: each final automaton's group (docs/report.md), and the view showing it.

Revision ID: 0002
Revises: 0001
Created: 2026-12-14
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0002"
down_revision: str | None = "0001"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

# The view as 0001 defined it, to restore on downgrade.
FINAL_AUTOMATA_0001 = """
CREATE VIEW final_automata AS
SELECT e.name AS experiment, r.run_id, r.cell, r.replicate,
       r.memory_genome, r.task, r.recombination, r.parents,
       a.robot, a.kind, a.fitness, a.automaton_json
FROM automata AS a
JOIN runs AS r ON r.run_id = a.run_id
JOIN experiments AS e ON e.experiment_id = r.experiment_id
"""

FINAL_AUTOMATA = """
CREATE VIEW final_automata AS
SELECT e.name AS experiment, r.run_id, r.cell, r.replicate,
       r.memory_genome, r.task, r.recombination, r.parents,
       a.robot, a.kind, a.fitness, a.behaviour_group, a.automaton_json
FROM automata AS a
JOIN runs AS r ON r.run_id = a.run_id
JOIN experiments AS e ON e.experiment_id = r.experiment_id
"""


def upgrade() -> None:
    """Apply this revision."""
    # SQLite adds a nullable column in place; runs stored before this revision keep NULL and the
    # report classifies them from their snapshots when it needs their groups.
    op.add_column("automata", sa.Column("behaviour_group", sa.String(length=32), nullable=True))
    op.execute("DROP VIEW final_automata")
    op.execute(FINAL_AUTOMATA)


def downgrade() -> None:
    """Revert this revision."""
    op.execute("DROP VIEW final_automata")
    # SQLite >= 3.35 drops a column in place; a batch re-creation would lose WITHOUT ROWID.
    op.execute("ALTER TABLE automata DROP COLUMN behaviour_group")
    op.execute(FINAL_AUTOMATA_0001)

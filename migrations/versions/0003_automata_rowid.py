"""Automata as an ordinary rowid table: rows of 1-2 kB pack badly without a rowid.

SQLite advises WITHOUT ROWID only for rows smaller than about a twentieth of a page; an automaton's
JSON is often larger, and in the paper's study the table took 2.5 times its text. The table is
re-created with the same columns, keys and constraints, and the view that reads it with it.

Revision ID: 0003
Revises: 0002
Created: 2026-12-14
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0003"
down_revision: str | None = "0002"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

# final_automata as revision 0002 defines it; it is dropped while its table is re-created.
FINAL_AUTOMATA = """
CREATE VIEW final_automata AS
SELECT e.name AS experiment, r.run_id, r.cell, r.replicate,
       r.memory_genome, r.task, r.recombination, r.parents,
       a.robot, a.kind, a.fitness, a.behaviour_group, a.automaton_json
FROM automata AS a
JOIN runs AS r ON r.run_id = a.run_id
JOIN experiments AS e ON e.experiment_id = r.experiment_id
"""

COLUMNS = "run_id, robot, kind, automaton_json, fitness, behaviour_group"


def _recreate(with_rowid: bool) -> None:
    op.execute("DROP VIEW final_automata")
    op.create_table(
        "automata_new",
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("robot", sa.Integer(), nullable=False),
        sa.Column("kind", sa.String(length=8), nullable=False),
        sa.Column("automaton_json", sa.Text(), nullable=False),
        sa.Column("fitness", sa.Float(), nullable=False),
        sa.Column("behaviour_group", sa.String(length=32), nullable=True),
        sa.CheckConstraint("kind IN ('final', 'memory')", name="ck_automata_kind"),
        sa.ForeignKeyConstraint(["run_id"], ["runs.run_id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("run_id", "robot", "kind"),
        sqlite_with_rowid=with_rowid,
    )
    op.execute(f"INSERT INTO automata_new ({COLUMNS}) SELECT {COLUMNS} FROM automata")
    op.drop_table("automata")
    op.rename_table("automata_new", "automata")
    op.execute(FINAL_AUTOMATA)


def upgrade() -> None:
    """Apply this revision."""
    _recreate(with_rowid=True)


def downgrade() -> None:
    """Revert this revision."""
    _recreate(with_rowid=False)

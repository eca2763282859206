"""Genome traffic: the matings and the bytes of genome each robot received.

The paper discusses the communication cost of multi-parent recombination on real robots; the
engine now counts, per robot, the reproductions in which it received a child (``matings``) and
the bytes of genome it received for them in the wire encoding of ``marbctl.model.wire``
(``genome_bytes``). The snapshots get both as cumulative counters, like the other counters; the
runs get the whole run's totals over the swarm, and the genome bytes of its successful robots
(final fitness > 0), the per-run figures beside ``successful_robots``. Runs stored before this
revision have NULL there.

Revision ID: 0005
Revises: 0004
Created: 2026-12-18
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0005"
down_revision: str | None = "0004"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

#: (table, column) of every column this revision adds, in order.
COLUMNS = (
    ("snapshots", "matings"),
    ("snapshots", "genome_bytes"),
    ("runs", "matings"),
    ("runs", "genome_bytes"),
    ("runs", "successful_genome_bytes"),
)


def upgrade() -> None:
    """Apply this revision."""
    for table, column in COLUMNS:
        op.add_column(table, sa.Column(column, sa.Integer(), nullable=True))


def downgrade() -> None:
    """Revert this revision (SQLite 3.35 or later drops a column in place)."""
    for table, column in reversed(COLUMNS):
        op.drop_column(table, column)

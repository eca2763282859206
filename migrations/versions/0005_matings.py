"""Matings in the snapshots: how often each robot received a child, and the genome bytes it got.

The engine counts, per robot, the reproductions in which it received a child and the bytes of
genome it received for them (marbctl.model.wire), under either mating mode. Runs stored before
this revision have NULL there.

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


def upgrade() -> None:
    """Apply this revision."""
    op.add_column("snapshots", sa.Column("matings", sa.Integer(), nullable=True))
    op.add_column("snapshots", sa.Column("genome_bytes", sa.Integer(), nullable=True))


def downgrade() -> None:
    """Revert this revision (SQLite 3.35 or later drops a column in place)."""
    op.drop_column("snapshots", "genome_bytes")
    op.drop_column("snapshots", "matings")

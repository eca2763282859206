"""Blocked cycles in the snapshots: how long each robot pressed against an obstacle.

``collisions`` counts what the run's ``collision_count`` rule counts (every blocked cycle, the
start of a contact, or at most one per fitness snapshot), so under contact counting a robot
pressed against a wall for thousands of cycles shows one collision. ``blocked_cycles`` counts the
cycles with a blocked step whatever the rule, the measure of the report's exploit guard. Runs
stored before this revision have NULL there.

Revision ID: 0004
Revises: 0003
Created: 2026-12-14
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0004"
down_revision: str | None = "0003"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    """Apply this revision."""
    op.add_column("snapshots", sa.Column("blocked_cycles", sa.Integer(), nullable=True))


def downgrade() -> None:
    """Revert this revision (SQLite 3.35 or later drops a column in place)."""
    op.drop_column("snapshots", "blocked_cycles")

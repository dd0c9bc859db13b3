"""guard solves: the mean number of solves the guard forced per scored episode

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-15 13:30:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None


def upgrade() -> None:
    # Adding a nullable column needs no table rebuild on SQLite (ALTER TABLE ADD COLUMN).
    with op.batch_alter_table("runs") as batch:
        batch.add_column(sa.Column("guard_solves", sa.Float(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("runs") as batch:
        batch.drop_column("guard_solves")

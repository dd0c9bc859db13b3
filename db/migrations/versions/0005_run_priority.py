"""run priority: workers claim the queued run of highest priority first, the oldest among equals

Adds ``runs.priority`` (an integer, NOT NULL, server default 0: every existing row gets 0, and a
worker of revision 0004 that inserts runs without it keeps working) and the index of the new
claim query (status, priority descending, id).

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-16 10:00:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0005"
down_revision = "0004"
branch_labels = None
depends_on = None

CLAIM_INDEX = "ix_runs_status_priority_id"


def upgrade() -> None:
    # Plain ALTER TABLE ... ADD COLUMN on both databases, not batch mode: SQLite adds a NOT NULL
    # column with a constant default in place (a table copy would drop ``runs``, and with it, by
    # ON DELETE CASCADE, every child row). PostgreSQL fills the default without a rewrite (11+).
    op.add_column(
        "runs", sa.Column("priority", sa.Integer(), server_default=sa.text("0"), nullable=False)
    )
    op.create_index(CLAIM_INDEX, "runs", ["status", sa.text("priority DESC"), "id"], unique=False)


def downgrade() -> None:
    # SQLite (>= 3.35) drops a column in place once no index uses it.
    op.drop_index(CLAIM_INDEX, table_name="runs")
    op.drop_column("runs", "priority")

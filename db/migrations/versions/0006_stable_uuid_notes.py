"""stable uuids and notes: runs and sweeps carry a uuid that survives export and import; runs
carry notes

Adds ``runs.uuid`` and ``sweeps.uuid`` (36-character text, unique) and ``runs.notes`` (text,
server default ''). Existing rows get a fresh random uuid each. The uuid is what a bundle import
matches on: importing the same bundle twice adds nothing. The columns stay nullable in the
schema (SQLite cannot add a NOT NULL column without a constant default in place); the model
always fills them, and the backfill below leaves no NULL behind.

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-18 12:30:00
"""

from __future__ import annotations

import uuid

import sqlalchemy as sa
from alembic import op

revision = "0006"
down_revision = "0005"
branch_labels = None
depends_on = None

UUID_CHARS = 36
TABLES = ("runs", "sweeps")


def _index(table: str) -> str:
    return f"ix_{table}_uuid"


def _backfill(table: str) -> None:
    connection = op.get_bind()
    ids = connection.execute(sa.text(f"SELECT id FROM {table} WHERE uuid IS NULL")).scalars()
    for row_id in list(ids):
        connection.execute(
            sa.text(f"UPDATE {table} SET uuid = :uuid WHERE id = :id"),
            {"uuid": str(uuid.uuid4()), "id": row_id},
        )


def upgrade() -> None:
    # Plain ADD COLUMN (no batch table copy: that would drop ``runs`` and, by ON DELETE CASCADE,
    # every child row on SQLite), then the backfill, then a unique index.
    for table in TABLES:
        op.add_column(table, sa.Column("uuid", sa.String(UUID_CHARS), nullable=True))
        _backfill(table)
        op.create_index(_index(table), table, ["uuid"], unique=True)
    op.add_column(
        "runs", sa.Column("notes", sa.Text(), server_default=sa.text("''"), nullable=False)
    )


def downgrade() -> None:
    op.drop_column("runs", "notes")
    for table in TABLES:
        op.drop_index(_index(table), table_name=table)
        op.drop_column(table, "uuid")

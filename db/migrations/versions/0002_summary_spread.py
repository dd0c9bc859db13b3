"""summary spread: std of cost, A_f and E_mpc over the final evaluation's episodes

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-12 08:10:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None

COLUMNS = ("cost_std", "a_f_std", "e_mpc_std")


def upgrade() -> None:
    # batch mode: SQLite cannot ALTER most things in place; adding nullable columns is cheap there.
    with op.batch_alter_table("runs") as batch:
        for name in COLUMNS:
            batch.add_column(sa.Column(name, sa.Float(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("runs") as batch:
        for name in reversed(COLUMNS):
            batch.drop_column(name)

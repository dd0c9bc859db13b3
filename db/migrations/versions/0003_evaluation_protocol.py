"""evaluation protocol: outcome counts, validation/best summary, evaluation JSON, re-evaluations

Adds to ``runs`` the new summary columns (outcome counts over the scored episodes, the final
model's validation cost, the best checkpoint's cost / A_f / E_mpc), the ``evaluation`` JSON of
the final evaluation and ``source_run_id`` (the run a re-evaluation scores the checkpoints of);
``eval_validation_cost`` to ``episode_metrics``; and the ``evaluation_episodes`` table (every
episode of a run's final evaluation).

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-14 09:00:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None

RUN_FLOAT_COLUMNS = (
    "outcome_ok",
    "outcome_off_path",
    "outcome_left_band",
    "validation_cost",
    "best_cost",
    "best_a_f",
    "best_e_mpc",
)
SOURCE_FK = "fk_runs_source_run_id_runs"
SOURCE_INDEX = "ix_runs_source_run_id"


def upgrade() -> None:
    sqlite = op.get_bind().dialect.name == "sqlite"
    # batch mode: on SQLite nullable columns are added in place (ALTER TABLE ADD COLUMN), no copy.
    with op.batch_alter_table("runs") as batch:
        for name in RUN_FLOAT_COLUMNS:
            batch.add_column(sa.Column(name, sa.Float(), nullable=True))
        batch.add_column(sa.Column("evaluation", sa.JSON(), nullable=True))
    if sqlite:
        # A foreign key added the batch way would make SQLite copy and drop ``runs``; with foreign
        # keys on (every connection, and PRAGMA foreign_keys cannot change inside the migration's
        # transaction), that drop deletes every episode, trace and artifact row (ON DELETE
        # CASCADE). SQLite accepts a REFERENCES clause on ADD COLUMN when the default is NULL.
        # The column survives a downgrade on SQLite (see there), hence the check.
        columns = {c["name"] for c in sa.inspect(op.get_bind()).get_columns("runs")}
        if "source_run_id" not in columns:
            op.execute(
                "ALTER TABLE runs ADD COLUMN source_run_id INTEGER "
                f"CONSTRAINT {SOURCE_FK} REFERENCES runs (id) ON DELETE SET NULL"
            )
    else:
        op.add_column("runs", sa.Column("source_run_id", sa.Integer(), nullable=True))
        op.create_foreign_key(
            SOURCE_FK, "runs", "runs", ["source_run_id"], ["id"], ondelete="SET NULL"
        )
    op.create_index(SOURCE_INDEX, "runs", ["source_run_id"], unique=False)

    with op.batch_alter_table("episode_metrics") as batch:
        batch.add_column(sa.Column("eval_validation_cost", sa.Float(), nullable=True))

    op.create_table(
        "evaluation_episodes",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("attempt", sa.Integer(), nullable=False),
        sa.Column("model", sa.String(length=16), nullable=False),
        sa.Column("set_name", sa.String(length=16), nullable=False),
        sa.Column("start_index", sa.Integer(), nullable=False),
        sa.Column("return_value", sa.Float(), nullable=False),
        sa.Column("cost", sa.Float(), nullable=False),
        sa.Column("a_f", sa.Float(), nullable=False),
        sa.Column("e_mpc", sa.Float(), nullable=False),
        sa.Column("mpc_solves", sa.Integer(), nullable=False),
        sa.Column("mpc_time_s", sa.Float(), nullable=False),
        sa.Column("length", sa.Integer(), nullable=False),
        sa.Column("outcome", sa.String(length=16), nullable=False),
        sa.CheckConstraint(
            "outcome IN ('ok', 'off_path', 'left_band')",
            name=op.f("ck_evaluation_episodes_outcome"),
        ),
        sa.ForeignKeyConstraint(
            ["run_id"],
            ["runs.id"],
            name=op.f("fk_evaluation_episodes_run_id_runs"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_evaluation_episodes")),
        sa.UniqueConstraint(
            "run_id",
            "attempt",
            "model",
            "set_name",
            "start_index",
            name="uq_evaluation_episodes_run_attempt_model_set_index",
        ),
    )


def downgrade() -> None:
    # Plain ALTER TABLE ... DROP COLUMN (SQLite >= 3.35), not batch mode: on SQLite a batch drop
    # copies the table, and dropping the old ``runs`` would cascade to every child row.
    op.drop_table("evaluation_episodes")
    op.drop_column("episode_metrics", "eval_validation_cost")
    op.drop_index(SOURCE_INDEX, table_name="runs")
    # SQLite cannot drop a column that a foreign key uses without that copy, so there the
    # nullable column stays: revision 0002's code never reads it and upgrading again reuses it.
    if op.get_bind().dialect.name != "sqlite":
        op.drop_constraint(SOURCE_FK, "runs", type_="foreignkey")
        op.drop_column("runs", "source_run_id")
    op.drop_column("runs", "evaluation")
    for name in reversed(RUN_FLOAT_COLUMNS):
        op.drop_column("runs", name)

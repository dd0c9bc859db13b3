"""hyperparameter studies: studies, their trials and the runs of each trial

Adds three tables and changes no existing one: ``studies`` (an Optuna search over one
learner's hyperparameters: its fixed config, search space, objective, sampler, pruner, ask
counter and status), ``study_trials`` (one row per Optuna trial: number, parameters, state,
value and intermediate values, mirrored from Optuna) and ``study_trial_runs`` (the runs of a
trial, one per seed; ``run_id`` SET NULL when the run is deleted). Optuna's own tables live
beside the database, not in it (``db/studies.py``: a separate SQLite file, or the ``optuna``
schema on PostgreSQL), so their Alembic version table never meets ours.

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-20 09:00:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0007"
down_revision = "0006"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "studies",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("uuid", sa.String(length=36), nullable=False),
        sa.Column("name", sa.String(length=200), nullable=False),
        sa.Column("algorithm", sa.String(length=64), nullable=False),
        sa.Column("rho_c", sa.Float(), nullable=False),
        sa.Column("overrides", sa.JSON(), nullable=False),
        sa.Column("base_config", sa.JSON(), nullable=False),
        sa.Column("search_space", sa.JSON(), nullable=False),
        sa.Column("objective", sa.String(length=32), nullable=False),
        sa.Column("n_trials", sa.Integer(), nullable=False),
        sa.Column("parallel_trials", sa.Integer(), nullable=False),
        sa.Column("seeds_per_trial", sa.Integer(), nullable=False),
        sa.Column("sampler", sa.String(length=16), nullable=False),
        sa.Column("sampler_seed", sa.Integer(), nullable=True),
        sa.Column("pruner", sa.String(length=16), nullable=False),
        sa.Column("pruner_startup_trials", sa.Integer(), nullable=False),
        sa.Column("pruner_warmup_steps", sa.Integer(), nullable=False),
        sa.Column("tags", sa.JSON(), nullable=False),
        sa.Column("status", sa.String(length=16), nullable=False),
        sa.Column("optuna_study_name", sa.String(length=200), nullable=False),
        sa.Column("trials_asked", sa.Integer(), nullable=False),
        sa.Column("importances", sa.JSON(), nullable=True),
        sa.Column("error", sa.Text(), nullable=True),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.Column("finished_at", sa.DateTime(), nullable=True),
        sa.CheckConstraint(
            "status IN ('running', 'stopped', 'completed')", name=op.f("ck_studies_status")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_studies")),
        sa.UniqueConstraint("optuna_study_name", name=op.f("uq_studies_optuna_study_name")),
        sa.UniqueConstraint("uuid", name=op.f("uq_studies_uuid")),
    )
    op.create_table(
        "study_trials",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("study_id", sa.Integer(), nullable=False),
        sa.Column("number", sa.Integer(), nullable=False),
        sa.Column("optuna_trial_id", sa.Integer(), nullable=False),
        sa.Column("params", sa.JSON(), nullable=False),
        sa.Column("state", sa.String(length=16), nullable=False),
        sa.Column("value", sa.Float(), nullable=True),
        sa.Column("intermediate", sa.JSON(), nullable=False),
        sa.Column("pruned_step", sa.Integer(), nullable=True),
        sa.Column("error", sa.Text(), nullable=True),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.Column("finished_at", sa.DateTime(), nullable=True),
        sa.CheckConstraint(
            "state IN ('running', 'complete', 'pruned', 'failed')",
            name=op.f("ck_study_trials_state"),
        ),
        sa.ForeignKeyConstraint(
            ["study_id"],
            ["studies.id"],
            name=op.f("fk_study_trials_study_id_studies"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_study_trials")),
        sa.UniqueConstraint("study_id", "number", name="uq_study_trials_study_number"),
    )
    op.create_table(
        "study_trial_runs",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("trial_id", sa.Integer(), nullable=False),
        sa.Column("run_id", sa.Integer(), nullable=True),
        sa.Column("seed_index", sa.Integer(), nullable=False),
        sa.Column("intermediate", sa.JSON(), nullable=False),
        sa.ForeignKeyConstraint(
            ["run_id"],
            ["runs.id"],
            name=op.f("fk_study_trial_runs_run_id_runs"),
            ondelete="SET NULL",
        ),
        sa.ForeignKeyConstraint(
            ["trial_id"],
            ["study_trials.id"],
            name=op.f("fk_study_trial_runs_trial_id_study_trials"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_study_trial_runs")),
        sa.UniqueConstraint("run_id", name=op.f("uq_study_trial_runs_run_id")),
    )
    op.create_index(
        op.f("ix_study_trial_runs_trial_id"), "study_trial_runs", ["trial_id"], unique=False
    )


def downgrade() -> None:
    op.drop_index(op.f("ix_study_trial_runs_trial_id"), table_name="study_trial_runs")
    op.drop_table("study_trial_runs")
    op.drop_table("study_trials")
    op.drop_table("studies")

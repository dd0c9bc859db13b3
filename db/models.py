"""The stored tables: runs (also the queue), sweeps, episode metrics, evaluation episodes, traces,
artifacts.

Times are naive UTC ``datetime`` values (the same on SQLite and PostgreSQL). A run's config is the
JSON of ``RunConfig.model_dump(mode="json")``; the caller validates it (``db`` never imports the
worker). The summary keys of ``worker/config/sink.py`` are columns, so the API can sort and filter on them;
``SUMMARY_COLUMNS`` maps each summary key to its column and ``Run.summary`` rebuilds the dict.
"""

from __future__ import annotations

import enum
import uuid as uuid_module
from datetime import UTC, datetime
from typing import Any

from sqlalchemy import (
    JSON,
    Boolean,
    CheckConstraint,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    MetaData,
    String,
    Text,
    UniqueConstraint,
    text,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship
from sqlalchemy.orm.attributes import InstrumentedAttribute

# Constraint names are fixed so that Alembic migrations can refer to them on both databases.
NAMING_CONVENTION = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}

NAME_MAX_CHARS = 200
ALGORITHM_MAX_CHARS = 64
WORKER_ID_MAX_CHARS = 200
DEFAULT_MAX_ATTEMPTS = 3
DEFAULT_PRIORITY = 0
PRIORITY_LIMIT = 1_000_000  # priorities are integers in [-PRIORITY_LIMIT, PRIORITY_LIMIT]


UUID_CHARS = 36
NOTES_MAX_CHARS = 20_000  # a run's notes (Markdown text)


def new_uuid() -> str:
    """A fresh random uuid, as text: the stable identity of a run or sweep across databases."""
    return str(uuid_module.uuid4())


def utc_now() -> datetime:
    """Naive UTC now: what every timestamp column stores."""
    return datetime.now(UTC).replace(tzinfo=None)


class RunStatus(enum.StrEnum):
    QUEUED = "queued"
    RUNNING = "running"
    SUCCEEDED = "succeeded"
    FAILED = "failed"
    CANCELLED = "cancelled"


FINISHED_STATUSES: frozenset[RunStatus] = frozenset(
    {RunStatus.SUCCEEDED, RunStatus.FAILED, RunStatus.CANCELLED}
)


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING_CONVENTION)


class Sweep(Base):
    """A group of runs expanded from one parameter grid."""

    __tablename__ = "sweeps"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(NAME_MAX_CHARS))
    grid: Mapped[dict[str, Any]] = mapped_column(JSON)
    # Stable identity across databases (bundle export/import matches on it; migration 0006).
    uuid: Mapped[str] = mapped_column(
        String(UUID_CHARS), default=new_uuid, index=True, unique=True, nullable=True
    )
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utc_now)

    runs: Mapped[list[Run]] = relationship(back_populates="sweep", passive_deletes=True)


class Run(Base):
    """One training/evaluation run; the ``queued`` rows are the job queue."""

    __tablename__ = "runs"
    __table_args__ = (
        CheckConstraint(
            "status IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')", name="status"
        ),
        CheckConstraint("progress >= 0 AND progress <= 1", name="progress"),
        CheckConstraint("attempt >= 0 AND max_attempts >= 1", name="attempts"),
        # Queued runs by id (oldest first): what claiming took before priorities (migration 0005).
        Index("ix_runs_status_id", "status", "id"),
        # The stalled-run sweep: running rows by lease expiry.
        Index("ix_runs_status_lease", "status", "lease_expires_at"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(NAME_MAX_CHARS), default="")
    algorithm: Mapped[str] = mapped_column(String(ALGORITHM_MAX_CHARS), index=True)
    config: Mapped[dict[str, Any]] = mapped_column(JSON)
    rho_c: Mapped[float] = mapped_column(Float, index=True)
    seed: Mapped[int] = mapped_column(Integer)
    tags: Mapped[list[str]] = mapped_column(JSON, default=list)
    # Stable identity across databases (bundle export/import matches on it; migration 0006).
    uuid: Mapped[str] = mapped_column(
        String(UUID_CHARS), default=new_uuid, index=True, unique=True, nullable=True
    )
    # What the run showed, in the user's words (Markdown text, at most NOTES_MAX_CHARS).
    notes: Mapped[str] = mapped_column(Text, default="", server_default=text("''"))
    sweep_id: Mapped[int | None] = mapped_column(
        ForeignKey("sweeps.id", ondelete="SET NULL"), index=True, default=None
    )

    status: Mapped[str] = mapped_column(String(16), default=RunStatus.QUEUED.value)
    # Workers claim the queued run of highest priority first, the oldest among equals. Grid
    # planners set it to the run's expected seconds (longest first); 0 when not given. The
    # server default lets code from before migration 0005 insert rows without it.
    priority: Mapped[int] = mapped_column(
        Integer, default=DEFAULT_PRIORITY, server_default=text(str(DEFAULT_PRIORITY))
    )
    cancel_requested: Mapped[bool] = mapped_column(Boolean, default=False)
    progress: Mapped[float] = mapped_column(Float, default=0.0)
    # Number of times the run was claimed; the fencing token of every worker write.
    attempt: Mapped[int] = mapped_column(Integer, default=0)
    max_attempts: Mapped[int] = mapped_column(Integer, default=DEFAULT_MAX_ATTEMPTS)
    worker_id: Mapped[str | None] = mapped_column(String(WORKER_ID_MAX_CHARS), default=None)
    lease_expires_at: Mapped[datetime | None] = mapped_column(DateTime, default=None)
    heartbeat_at: Mapped[datetime | None] = mapped_column(DateTime, default=None)

    created_at: Mapped[datetime] = mapped_column(DateTime, default=utc_now, index=True)
    started_at: Mapped[datetime | None] = mapped_column(DateTime, default=None)
    finished_at: Mapped[datetime | None] = mapped_column(DateTime, default=None)
    error: Mapped[str | None] = mapped_column(Text, default=None)
    log: Mapped[str] = mapped_column(Text, default="")  # last LOG_TAIL_CHARS of sink.log lines
    stopped_early: Mapped[bool] = mapped_column(Boolean, default=False)

    # Summary of the final evaluation (keys of worker.config.sink.SUMMARY_KEYS); NULL until succeeded.
    return_: Mapped[float | None] = mapped_column("return_value", Float, default=None)
    cost: Mapped[float | None] = mapped_column(Float, default=None)
    A_f: Mapped[float | None] = mapped_column("a_f", Float, default=None)
    E_mpc: Mapped[float | None] = mapped_column("e_mpc", Float, default=None)
    mpc_solves: Mapped[float | None] = mapped_column(Float, default=None)
    mpc_time_s: Mapped[float | None] = mapped_column(Float, default=None)
    wall_time_s: Mapped[float | None] = mapped_column(Float, default=None)
    # Spread over the final evaluation's episodes (NULL on runs stored before migration 0002).
    cost_std: Mapped[float | None] = mapped_column(Float, default=None)
    A_f_std: Mapped[float | None] = mapped_column("a_f_std", Float, default=None)
    E_mpc_std: Mapped[float | None] = mapped_column("e_mpc_std", Float, default=None)
    # Outcome counts over the scored episodes (NULL on runs stored before migration 0003).
    outcome_ok: Mapped[float | None] = mapped_column(Float, default=None)
    outcome_off_path: Mapped[float | None] = mapped_column(Float, default=None)
    outcome_left_band: Mapped[float | None] = mapped_column(Float, default=None)
    # Optional summary keys: NULL where they do not apply (no validation starts, no best model).
    validation_cost: Mapped[float | None] = mapped_column(Float, default=None)
    best_cost: Mapped[float | None] = mapped_column(Float, default=None)
    best_A_f: Mapped[float | None] = mapped_column("best_a_f", Float, default=None)
    best_E_mpc: Mapped[float | None] = mapped_column("best_e_mpc", Float, default=None)
    # Mean solves the guard forced per scored episode (0 without a guard; NULL before 0004).
    guard_solves: Mapped[float | None] = mapped_column(Float, default=None)
    # What the final evaluation did (worker.config.sink.RunResult.evaluation): action_selection,
    # stale_prediction, summary_set, models -> set -> aggregates. NULL until succeeded.
    evaluation: Mapped[dict[str, Any] | None] = mapped_column(JSON, default=None)
    # A re-evaluation scores the checkpoints of this run (config.reevaluation); NULL otherwise,
    # and once the source run is deleted.
    source_run_id: Mapped[int | None] = mapped_column(
        ForeignKey("runs.id", ondelete="SET NULL"), index=True, default=None
    )

    # {"python": ..., "packages": {name: version}, "git_commit": ..., "hostname": ...}
    environment: Mapped[dict[str, Any] | None] = mapped_column(JSON, default=None)

    sweep: Mapped[Sweep | None] = relationship(back_populates="runs")
    artifacts: Mapped[list[Artifact]] = relationship(
        back_populates="run", passive_deletes=True, order_by="Artifact.id"
    )

    @property
    def summary(self) -> dict[str, float] | None:
        """The summary dict with the sink's keys ("return", ...), or None before success."""
        values = {key: getattr(self, column.key) for key, column in SUMMARY_COLUMNS.items()}
        if all(value is None for value in values.values()):
            return None
        return values

    @property
    def is_finished(self) -> bool:
        return self.status in FINISHED_STATUSES


# The claim query: the queued run of highest priority, the oldest among equals (migration 0005).
Index("ix_runs_status_priority_id", Run.status, Run.priority.desc(), Run.id)


class EpisodeMetric(Base):
    """One training episode of one attempt, with the evaluation that followed it (if any)."""

    __tablename__ = "episode_metrics"
    __table_args__ = (
        UniqueConstraint(
            "run_id", "attempt", "episode", name="uq_episode_metrics_run_attempt_episode"
        ),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"))
    attempt: Mapped[int] = mapped_column(Integer)
    episode: Mapped[int] = mapped_column(Integer)
    env_step: Mapped[int] = mapped_column(Integer)
    # Training fields; NULL only for an evaluation reported without its episode.
    train_return: Mapped[float | None] = mapped_column(Float, default=None)
    A_f: Mapped[float | None] = mapped_column("a_f", Float, default=None)
    E_mpc: Mapped[float | None] = mapped_column("e_mpc", Float, default=None)
    length: Mapped[int | None] = mapped_column(Integer, default=None)
    # Evaluation fields; NULL where no evaluation followed this episode.
    eval_return: Mapped[float | None] = mapped_column(Float, default=None)
    eval_cost: Mapped[float | None] = mapped_column(Float, default=None)
    eval_A_f: Mapped[float | None] = mapped_column("eval_a_f", Float, default=None)
    eval_E_mpc: Mapped[float | None] = mapped_column("eval_e_mpc", Float, default=None)
    eval_mpc_solves: Mapped[int | None] = mapped_column(Integer, default=None)
    eval_mpc_time_s: Mapped[float | None] = mapped_column(Float, default=None)
    # Mean cost over the validation starts at this evaluation (checkpoint selection); NULL when
    # the run has no validation starts.
    eval_validation_cost: Mapped[float | None] = mapped_column(Float, default=None)


OUTCOMES: tuple[str, ...] = ("ok", "off_path", "left_band")  # worker.config.sink.OUTCOMES
EVALUATION_LABEL_MAX_CHARS = 16  # model ("final", "best") and set ("x0", "test", ...) names


class EvaluationEpisode(Base):
    """One episode of a run's final evaluation (or re-evaluation), per attempt, without trace.

    ``(model, set_name, start_index)`` names it within an attempt: test episode 7 of two runs with
    the same ``evaluation.starts_seed`` started from the same state (paired comparisons).
    """

    __tablename__ = "evaluation_episodes"
    __table_args__ = (
        UniqueConstraint(
            "run_id",
            "attempt",
            "model",
            "set_name",
            "start_index",
            name="uq_evaluation_episodes_run_attempt_model_set_index",
        ),
        CheckConstraint("outcome IN ('ok', 'off_path', 'left_band')", name="outcome"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"))
    attempt: Mapped[int] = mapped_column(Integer)
    model: Mapped[str] = mapped_column(String(EVALUATION_LABEL_MAX_CHARS))  # "final", "best"
    set_name: Mapped[str] = mapped_column(String(EVALUATION_LABEL_MAX_CHARS))  # "x0", "test", ...
    start_index: Mapped[int] = mapped_column(Integer)  # position of the start in its set
    return_: Mapped[float] = mapped_column("return_value", Float)
    cost: Mapped[float] = mapped_column(Float)
    A_f: Mapped[float] = mapped_column("a_f", Float)
    E_mpc: Mapped[float] = mapped_column("e_mpc", Float)
    mpc_solves: Mapped[int] = mapped_column(Integer)
    mpc_time_s: Mapped[float] = mapped_column(Float)
    length: Mapped[int] = mapped_column(Integer)
    outcome: Mapped[str] = mapped_column(String(16))  # one of OUTCOMES


class Trace(Base):
    """The per-step arrays of one evaluated episode, stored as one compressed ``.npz`` blob."""

    __tablename__ = "traces"
    __table_args__ = (
        UniqueConstraint("run_id", "attempt", "episode", name="uq_traces_run_attempt_episode"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"))
    attempt: Mapped[int] = mapped_column(Integer)
    episode: Mapped[int] = mapped_column(Integer)
    steps: Mapped[int] = mapped_column(Integer)
    fields: Mapped[list[str]] = mapped_column(JSON)  # array names, in the order given
    data: Mapped[bytes] = mapped_column(LargeBinary)


class Artifact(Base):
    """A file a run produced (model checkpoint), stored under the data directory."""

    __tablename__ = "artifacts"
    __table_args__ = (Index("ix_artifacts_run_id", "run_id"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"))
    attempt: Mapped[int] = mapped_column(Integer)
    kind: Mapped[str] = mapped_column(String(64))  # "final", "best", ...
    path: Mapped[str] = mapped_column(Text)  # relative to the data directory
    size_bytes: Mapped[int] = mapped_column(Integer)
    sha256: Mapped[str] = mapped_column(String(64))
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utc_now)

    run: Mapped[Run] = relationship(back_populates="artifacts")


# summary key (worker.config.sink.SUMMARY_KEYS) -> Run column
SUMMARY_COLUMNS: dict[str, InstrumentedAttribute[float | None]] = {
    "return": Run.return_,
    "cost": Run.cost,
    "A_f": Run.A_f,
    "E_mpc": Run.E_mpc,
    "mpc_solves": Run.mpc_solves,
    "mpc_time_s": Run.mpc_time_s,
    "wall_time_s": Run.wall_time_s,
    "cost_std": Run.cost_std,
    "A_f_std": Run.A_f_std,
    "E_mpc_std": Run.E_mpc_std,
    "outcome_ok": Run.outcome_ok,
    "outcome_off_path": Run.outcome_off_path,
    "outcome_left_band": Run.outcome_left_band,
    "validation_cost": Run.validation_cost,
    "best_cost": Run.best_cost,
    "best_A_f": Run.best_A_f,
    "best_E_mpc": Run.best_E_mpc,
    "guard_solves": Run.guard_solves,
}


# --- hyperparameter studies (db/studies.py, docs/studies.md; migration 0007) -----------------


class StudyStatus(enum.StrEnum):
    RUNNING = "running"  # asking and running trials
    STOPPED = "stopped"  # stopped by the user: no new trials
    COMPLETED = "completed"  # every trial asked and finished


class TrialState(enum.StrEnum):
    RUNNING = "running"  # its runs are queued or running
    COMPLETE = "complete"  # every run succeeded: value is the mean objective
    PRUNED = "pruned"  # stopped early by the pruner (its runs kept what they reported)
    FAILED = "failed"  # a run failed or was cancelled, or the sampled config was refused


class Study(Base):
    """An Optuna search over one learner's hyperparameters; its trials are ordinary runs."""

    __tablename__ = "studies"
    __table_args__ = (
        CheckConstraint("status IN ('running', 'stopped', 'completed')", name="status"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    uuid: Mapped[str] = mapped_column(String(UUID_CHARS), default=new_uuid, unique=True)
    name: Mapped[str] = mapped_column(String(NAME_MAX_CHARS))
    algorithm: Mapped[str] = mapped_column(String(ALGORITHM_MAX_CHARS))
    rho_c: Mapped[float] = mapped_column(Float)
    # The request's fixed parts, as given ({"config": ..., "hyperparameters": ...}).
    overrides: Mapped[dict[str, Any]] = mapped_column(JSON)
    # Full RunConfig JSON every trial starts from (first seed; searched values replaced).
    base_config: Mapped[dict[str, Any]] = mapped_column(JSON)
    # [{"name", "type": "float"|"int"|"categorical", "low", "high", "log" | "choices"}]
    search_space: Mapped[list[dict[str, Any]]] = mapped_column(JSON)
    objective: Mapped[str] = mapped_column(String(32))  # "validation_cost" or "cost"
    n_trials: Mapped[int] = mapped_column(Integer)
    parallel_trials: Mapped[int] = mapped_column(Integer)
    seeds_per_trial: Mapped[int] = mapped_column(Integer)
    sampler: Mapped[str] = mapped_column(String(16))
    sampler_seed: Mapped[int | None] = mapped_column(Integer, default=None)
    pruner: Mapped[str] = mapped_column(String(16))
    pruner_startup_trials: Mapped[int] = mapped_column(Integer)
    pruner_warmup_steps: Mapped[int] = mapped_column(Integer)
    tags: Mapped[list[str]] = mapped_column(JSON, default=list)
    status: Mapped[str] = mapped_column(String(16), default=StudyStatus.RUNNING.value)
    optuna_study_name: Mapped[str] = mapped_column(String(NAME_MAX_CHARS), unique=True)
    trials_asked: Mapped[int] = mapped_column(Integer, default=0)  # the ask counter
    # {param: importance} once enough trials completed (optuna.importance); NULL before.
    importances: Mapped[dict[str, float] | None] = mapped_column(JSON, default=None)
    error: Mapped[str | None] = mapped_column(Text, default=None)
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utc_now)
    finished_at: Mapped[datetime | None] = mapped_column(DateTime, default=None)

    trials: Mapped[list[StudyTrial]] = relationship(
        back_populates="study", passive_deletes=True, order_by="StudyTrial.number"
    )


class StudyTrial(Base):
    """One Optuna trial of a study: its parameters, state and value, mirrored from Optuna."""

    __tablename__ = "study_trials"
    __table_args__ = (
        UniqueConstraint("study_id", "number", name="uq_study_trials_study_number"),
        CheckConstraint("state IN ('running', 'complete', 'pruned', 'failed')", name="state"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    study_id: Mapped[int] = mapped_column(ForeignKey("studies.id", ondelete="CASCADE"))
    number: Mapped[int] = mapped_column(Integer)  # Optuna's trial number
    optuna_trial_id: Mapped[int] = mapped_column(Integer)
    params: Mapped[dict[str, Any]] = mapped_column(JSON)
    state: Mapped[str] = mapped_column(String(16), default=TrialState.RUNNING.value)
    value: Mapped[float | None] = mapped_column(Float, default=None)
    # {"<step>": mean over the trial's runs} of the periodic evaluations (step = episode).
    intermediate: Mapped[dict[str, float]] = mapped_column(JSON, default=dict)
    pruned_step: Mapped[int | None] = mapped_column(Integer, default=None)
    error: Mapped[str | None] = mapped_column(Text, default=None)
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utc_now)
    finished_at: Mapped[datetime | None] = mapped_column(DateTime, default=None)

    study: Mapped[Study] = relationship(back_populates="trials")
    runs: Mapped[list[StudyTrialRun]] = relationship(
        back_populates="trial", passive_deletes=True, order_by="StudyTrialRun.seed_index"
    )


class StudyTrialRun(Base):
    """A run of a trial (one per seed). ``run_id`` is NULL once the run was deleted."""

    __tablename__ = "study_trial_runs"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    trial_id: Mapped[int] = mapped_column(
        ForeignKey("study_trials.id", ondelete="CASCADE"), index=True
    )
    run_id: Mapped[int | None] = mapped_column(
        ForeignKey("runs.id", ondelete="SET NULL"), unique=True, default=None
    )
    seed_index: Mapped[int] = mapped_column(Integer)
    # {"<step>": value} this run reported at its periodic evaluations.
    intermediate: Mapped[dict[str, float]] = mapped_column(JSON, default=dict)

    trial: Mapped[StudyTrial] = relationship(back_populates="runs")

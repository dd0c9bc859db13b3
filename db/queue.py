"""The job queue: the ``runs`` table, changed only through these functions.

Every function runs its own transaction (``write_session``: BEGIN IMMEDIATE on SQLite), so each
call is atomic. The lifecycle (see docs/architecture.md)::

    queued --claim--> running --finish--> succeeded | failed | cancelled
    queued --cancel--> cancelled               running --lease expired--> queued (or failed)
    running --release (worker shutdown)--> queued
    running --hand_back (its executor lost the task: node gone, killed)--> queued (or failed)

Fencing: ``claim`` increments ``attempt``; every later write of that worker carries a ``Lease``
(run id, attempt) and changes the database only if the run is still ``running`` with that same
attempt. Otherwise it raises ``LeaseLost`` and writes nothing: a worker that was paused past its
lease, whose run was requeued (and maybe claimed again) or cancelled or deleted, cannot overwrite
the newer state. Clocks: lease times come from the writing process's clock; hosts sharing a
PostgreSQL database need synchronised clocks (NTP), and leases should be much longer than any
expected clock skew.

This module is the write API and holds enqueueing, user actions and the worker's fenced writes;
it re-exports the rest of the write API from the modules that hold it: ``db.lease`` (``Lease``,
``LeaseLost``, ``HeartbeatResult``), ``db.lease_expiry`` (the expired-lease rules:
``requeue_stalled``, ``hand_back``) and ``db.run_deletion`` (``delete_run``, ``delete_sweep``).
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping, Sequence
from datetime import timedelta
from typing import Any, TypedDict, Unpack

import numpy as np
from sqlalchemy import Engine, delete, insert, select, update
from sqlalchemy.orm import Session

from db.engine import read_session, write_session
from db.errors import InvalidTransition, QueueError, RunNotFound
from db.lease import HeartbeatResult, Lease, LeaseLost, append_log
from db.lease_expiry import StalledRun, hand_back, requeue_stalled
from db.metric_batch import (
    MetricBatch,
    NonFiniteMetric,
    evaluated_episode_row,
    finite_json,
    prepare_batch,
    require_finite,
)
from db.models import (
    DEFAULT_MAX_ATTEMPTS,
    DEFAULT_PRIORITY,
    FINISHED_STATUSES,
    NAME_MAX_CHARS,
    PRIORITY_LIMIT,
    SUMMARY_COLUMNS,
    Artifact,
    EpisodeMetric,
    EvaluationEpisode,
    Run,
    RunStatus,
    Sweep,
    Trace,
    utc_now,
)
from db.run_deletion import SweepDeletion, delete_run, delete_sweep

MAX_TAGS = 32
TAG_MAX_CHARS = 64
MAX_ERROR_CHARS = 20_000
CANCEL_RETRIES = 5

__all__ = [
    "DEFAULT_MAX_ATTEMPTS",
    "DEFAULT_PRIORITY",
    "PRIORITY_LIMIT",
    "HeartbeatResult",
    "InvalidTransition",
    "Lease",
    "LeaseLost",
    "MetricBatch",
    "NonFiniteMetric",
    "QueueError",
    "RunNotFound",
    "StalledRun",
    "SweepDeletion",
    "cancel",
    "check_priority",
    "check_tags",
    "claim",
    "complete",
    "delete_run",
    "delete_sweep",
    "enqueue",
    "enqueue_sweep",
    "fail",
    "finish",
    "hand_back",
    "heartbeat",
    "new_run",
    "record_placement",
    "release",
    "requeue_stalled",
    "retry",
    "write_batch",
]


# --- enqueueing ------------------------------------------------------------------------------


def _check_config(config: Mapping[str, Any]) -> dict[str, Any]:
    """Minimal structural checks; the caller has validated ``config`` with RunConfig."""
    for key, kind in (("algorithm", str), ("rho_c", (int, float)), ("seed", int)):
        if key not in config:
            raise ValueError(f"config.{key}: missing")
        value = config[key]
        if isinstance(value, bool) or not isinstance(value, kind):
            raise ValueError(f"config.{key}: wrong type {type(value).__name__}")
    try:
        # Round-trip through strict JSON: rejects NaN/inf and anything not JSON-serialisable.
        return dict(json.loads(json.dumps(dict(config), allow_nan=False)))
    except (TypeError, ValueError) as error:
        raise ValueError(f"config: not storable as strict JSON ({error})") from None


def check_tags(tags: Iterable[str]) -> list[str]:
    result = list(dict.fromkeys(tags))  # unique, order kept
    if len(result) > MAX_TAGS:
        raise ValueError(f"tags: at most {MAX_TAGS} tags")
    for tag in result:
        if not isinstance(tag, str) or not tag.strip() or len(tag) > TAG_MAX_CHARS:
            raise ValueError(
                f"tags: {tag!r} must be a non-empty string of <= {TAG_MAX_CHARS} chars"
            )
    return result


def check_priority(priority: Any) -> int:
    """``priority`` as stored: an integer in [-PRIORITY_LIMIT, PRIORITY_LIMIT] (``ValueError``
    naming the field otherwise)."""
    if isinstance(priority, bool) or not isinstance(priority, int | np.integer):
        raise ValueError(f"priority: expected an integer, got {priority!r}")
    if not -PRIORITY_LIMIT <= int(priority) <= PRIORITY_LIMIT:
        raise ValueError(f"priority: must be between {-PRIORITY_LIMIT} and {PRIORITY_LIMIT}")
    return int(priority)


def new_run(
    config: Mapping[str, Any],
    *,
    name: str = "",
    tags: Iterable[str] = (),
    sweep_id: int | None = None,
    max_attempts: int = DEFAULT_MAX_ATTEMPTS,
    source_run_id: int | None = None,
    priority: int = DEFAULT_PRIORITY,
) -> Run:
    """A checked, unsaved ``queued`` run row, for callers that add runs inside their own write
    transaction (``db.sweeps``); ``enqueue`` is this plus the insert. Raises ``ValueError``
    naming the bad field (see ``enqueue``)."""
    stored = _check_config(config)
    checked_priority = check_priority(priority)
    if len(name) > NAME_MAX_CHARS:
        raise ValueError(f"name: longer than {NAME_MAX_CHARS} characters")
    if max_attempts < 1:
        raise ValueError("max_attempts: must be >= 1")
    if source_run_id is not None and (
        isinstance(source_run_id, bool) or not isinstance(source_run_id, int) or source_run_id < 1
    ):
        raise ValueError(f"source_run_id: expected a run id, got {source_run_id!r}")
    return Run(
        name=name,
        algorithm=stored["algorithm"],
        config=stored,
        rho_c=float(stored["rho_c"]),
        seed=int(stored["seed"]),
        tags=check_tags(tags),
        sweep_id=sweep_id,
        source_run_id=source_run_id,
        status=RunStatus.QUEUED.value,
        priority=checked_priority,
        cancel_requested=False,
        progress=0.0,
        attempt=0,
        max_attempts=max_attempts,
        log="",
        stopped_early=False,
    )


class RunFields(TypedDict, total=False):
    """``enqueue``'s keyword arguments: those of ``new_run`` (its defaults apply)."""

    name: str
    tags: Iterable[str]
    sweep_id: int | None
    max_attempts: int
    source_run_id: int | None
    priority: int


def enqueue(engine: Engine, config: Mapping[str, Any], **fields: Unpack[RunFields]) -> int:
    """Queue one run (``new_run(config, **fields)``) and return its id.

    ``config`` is ``RunConfig.model_dump(mode="json")`` (validated by the caller); ``algorithm``,
    ``rho_c`` and ``seed`` are copied into columns for filtering. ``source_run_id``: the run whose
    checkpoints a re-evaluation scores (``RunNotFound`` when it does not exist). ``priority``:
    workers claim higher first (``claim``). Raises ``ValueError`` naming the bad field.
    """
    run = new_run(config, **fields)
    with write_session(engine) as session:
        if run.source_run_id is not None and session.get(Run, run.source_run_id) is None:
            raise RunNotFound(run.source_run_id)
        session.add(run)
        session.flush()
        return run.id


def enqueue_sweep(
    engine: Engine,
    name: str,
    grid: Mapping[str, Any],
    configs: Sequence[Mapping[str, Any]],
    *,
    run_names: Sequence[str] | None = None,
    tags: Iterable[str] = (),
    max_attempts: int = DEFAULT_MAX_ATTEMPTS,
    priorities: Sequence[int] | None = None,
) -> tuple[int, list[int]]:
    """Store a sweep (its ``grid`` as JSON) and queue all its ``configs`` in one transaction.

    The caller expands the grid into validated configs. ``priorities``: one per config (e.g.
    ``worker.config.grids.planned_priority`` of each); default ``DEFAULT_PRIORITY``. Returns
    (sweep id, run ids in order).
    """
    if not configs:
        raise ValueError("configs: a sweep needs at least one run")
    if run_names is not None and len(run_names) != len(configs):
        raise ValueError("run_names: must have one name per config")
    if priorities is not None and len(priorities) != len(configs):
        raise ValueError("priorities: must have one priority per config")
    if len(name) > NAME_MAX_CHARS:
        raise ValueError(f"name: longer than {NAME_MAX_CHARS} characters")
    try:
        stored_grid = json.loads(json.dumps(dict(grid), allow_nan=False))
    except (TypeError, ValueError) as error:
        raise ValueError(f"grid: not storable as strict JSON ({error})") from None
    tag_list = check_tags(tags)
    names = (
        list(run_names) if run_names is not None else [f"{name} #{i}" for i in range(len(configs))]
    )
    run_priorities = (
        list(priorities) if priorities is not None else [DEFAULT_PRIORITY] * len(configs)
    )
    runs = [
        new_run(config, name=run_name, tags=tag_list, max_attempts=max_attempts, priority=priority)
        for config, run_name, priority in zip(configs, names, run_priorities, strict=True)
    ]
    with write_session(engine) as session:
        sweep = Sweep(name=name, grid=stored_grid)
        session.add(sweep)
        session.flush()
        for run in runs:
            run.sweep_id = sweep.id
        session.add_all(runs)
        session.flush()
        return sweep.id, [run.id for run in runs]


# --- user actions ----------------------------------------------------------------------------


def cancel(engine: Engine, run_id: int) -> RunStatus:
    """Cancel a run and return its status afterwards.

    Queued: cancelled at once. Running: ``cancel_requested`` is set and the status stays
    ``running`` until its worker sees the flag at its next heartbeat (or the lease sweep does).
    Finished runs are left as they are (their status is returned).
    """
    # Two conditional updates, retried: on PostgreSQL a concurrent claim or lease sweep can move
    # the run between them (queued -> running, running -> queued); a retry sees the new status.
    for _ in range(CANCEL_RETRIES):
        now = utc_now()
        with write_session(engine) as session:
            cancelled_now = session.execute(
                update(Run)
                .where(Run.id == run_id, Run.status == RunStatus.QUEUED.value)
                .values(status=RunStatus.CANCELLED.value, cancel_requested=True, finished_at=now)
                .returning(Run.id)
                .execution_options(synchronize_session=False)
            ).first()
            if cancelled_now is not None:
                return RunStatus.CANCELLED
            flagged = session.execute(
                update(Run)
                .where(Run.id == run_id, Run.status == RunStatus.RUNNING.value)
                .values(cancel_requested=True)
                .returning(Run.id)
                .execution_options(synchronize_session=False)
            ).first()
            if flagged is not None:
                return RunStatus.RUNNING
            status = session.execute(
                select(Run.status).where(Run.id == run_id)
            ).scalar_one_or_none()
        if status is None:
            raise RunNotFound(run_id)
        if RunStatus(status) in FINISHED_STATUSES:
            return RunStatus(status)
    raise QueueError(f"run {run_id}: status kept changing; cancel not applied, try again")


def retry(engine: Engine, run_id: int) -> None:
    """Queue a failed or cancelled run again (a new attempt; old metrics stay with old ones)."""
    with write_session(engine) as session:
        run = session.get(Run, run_id, with_for_update=True)
        if run is None:
            raise RunNotFound(run_id)
        if run.status not in (RunStatus.FAILED.value, RunStatus.CANCELLED.value):
            raise InvalidTransition(run_id, run.status, "retry (only failed or cancelled runs)")
        run.status = RunStatus.QUEUED.value
        run.cancel_requested = False
        run.error = None
        run.progress = 0.0
        run.finished_at = None
        run.stopped_early = False
        run.worker_id = None
        run.lease_expires_at = None
        run.max_attempts = run.attempt + DEFAULT_MAX_ATTEMPTS
        run.evaluation = None
        for column in SUMMARY_COLUMNS.values():
            setattr(run, column.key, None)


# --- worker side -----------------------------------------------------------------------------


def claim(
    engine: Engine,
    worker_id: str,
    *,
    lease_s: float,
    environment: Mapping[str, Any] | None = None,
    run_id: int | None = None,
) -> Lease | None:
    """Atomically take the queued run of highest ``priority`` (the oldest, lowest id, among
    equal priorities), or return None when there is none.

    One ``UPDATE ... WHERE id = (first queued) RETURNING``: under BEGIN IMMEDIATE on SQLite, and
    with ``FOR UPDATE SKIP LOCKED`` in the subquery on PostgreSQL so concurrent workers take
    different rows without waiting (index ``ix_runs_status_priority_id`` serves the order). The
    attempt number goes up by one: the new fencing token.
    With ``run_id``, only that run is taken (None when it is not queued, e.g. another worker
    took it first).
    """
    now = utc_now()
    expires = now + timedelta(seconds=lease_s)
    queued = [Run.status == RunStatus.QUEUED.value]
    if run_id is not None:
        queued.append(Run.id == run_id)
    first_queued = (
        select(Run.id)
        .where(*queued)
        .order_by(Run.priority.desc(), Run.id)
        .limit(1)
        .with_for_update(skip_locked=True)
        .scalar_subquery()
    )
    values: dict[str, Any] = {
        "status": RunStatus.RUNNING.value,
        "attempt": Run.attempt + 1,
        "worker_id": worker_id[:200],
        "lease_expires_at": expires,
        "heartbeat_at": now,
        "started_at": now,
        "progress": 0.0,
        "error": None,
    }
    if environment is not None:
        values["environment"] = dict(environment)
    # Idle workers poll often: look without the write lock first, so that polling an empty queue
    # never makes SQLite writers wait. (A run queued right after this look waits one poll.)
    with read_session(engine) as session:
        if session.execute(select(Run.id).where(*queued).limit(1)).first() is None:
            return None
    with write_session(engine) as session:
        row = session.execute(
            update(Run)
            .where(Run.id == first_queued)
            .values(**values)
            .returning(Run.id, Run.attempt, Run.config)
            .execution_options(synchronize_session=False)
        ).first()
    if row is None:
        return None
    return Lease(
        run_id=row.id,
        attempt=row.attempt,
        worker_id=worker_id,
        config=row.config,
        expires_at=expires,
    )


def _fenced_update(session: Session, lease: Lease, values: Mapping[str, Any]) -> tuple[bool, str]:
    """Apply ``values`` to the run if ``lease`` is current; return (cancel_requested, log).

    The UPDATE also takes the row lock on PostgreSQL, so a concurrent sweep or claim waits for
    this transaction and then sees the extended lease.
    """
    row = session.execute(
        update(Run)
        .where(
            Run.id == lease.run_id,
            Run.attempt == lease.attempt,
            Run.status == RunStatus.RUNNING.value,
        )
        .values(**values)
        .returning(Run.cancel_requested, Run.log)
        .execution_options(synchronize_session=False)
    ).first()
    if row is None:
        raise LeaseLost(lease)
    return bool(row.cancel_requested), row.log or ""


def heartbeat(
    engine: Engine, lease: Lease, *, lease_s: float, progress: float | None = None
) -> HeartbeatResult:
    """Extend the lease (fenced); tells the worker whether a cancel was requested."""
    return write_batch(engine, lease, MetricBatch(progress=progress), lease_s=lease_s)


def write_batch(
    engine: Engine, lease: Lease, batch: MetricBatch, *, lease_s: float
) -> HeartbeatResult:
    """Store ``batch`` and extend the lease, all or nothing, only if ``lease`` is current.

    Raises ``LeaseLost`` (nothing written) or ``NonFiniteMetric`` (nothing written).
    """
    rows = prepare_batch(lease.run_id, lease.attempt, batch)
    now = utc_now()
    expires = now + timedelta(seconds=lease_s)
    lease_values = {"lease_expires_at": expires, "heartbeat_at": now}
    with write_session(engine) as session:
        cancel_requested = _store_batch(session, lease, batch, rows, lease_values)
    return HeartbeatResult(cancel_requested=cancel_requested, expires_at=expires)


def finish(
    engine: Engine,
    lease: Lease,
    status: RunStatus,
    *,
    summary: Mapping[str, float] | None = None,
    error: str | None = None,
    artifacts: Sequence[Mapping[str, Any]] = (),
    batch: MetricBatch | None = None,
    stopped_early: bool = False,
    evaluation: Mapping[str, Any] | None = None,
    evaluation_episodes: Sequence[Mapping[str, Any]] = (),
) -> None:
    """The fenced terminal write: store the last ``batch`` and end the run in ``status``.

    ``summary`` has the keys of ``worker.config.sink.SUMMARY_KEYS`` (finite numbers; the optional ones
    may be absent, their columns stay NULL). ``artifacts``: dicts with kind, path (relative to
    the data directory), size_bytes, sha256. ``evaluation``: the final evaluation's JSON
    (``RunResult.evaluation``; strict JSON, every number finite). ``evaluation_episodes``: dicts
    with the fields of ``worker.config.sink.EvaluatedEpisodeRecord`` (model, set, index, return_ or
    return, cost, A_f, E_mpc, mpc_solves, mpc_time_s, length, outcome), stored for this attempt.
    All in one transaction; a non-finite or malformed value raises ``NonFiniteMetric`` and
    nothing is written.
    """
    if status not in FINISHED_STATUSES:
        raise ValueError(f"status: {status} is not a finished status")
    batch = batch or MetricBatch()
    rows = prepare_batch(lease.run_id, lease.attempt, batch)
    evaluated_rows = [
        evaluated_episode_row(lease.run_id, lease.attempt, position, record)
        for position, record in enumerate(evaluation_episodes)
    ]
    values: dict[str, Any] = {
        "status": status.value,
        "finished_at": utc_now(),
        "lease_expires_at": None,
        "stopped_early": stopped_early,
    }
    if summary is not None:
        for key, value in summary.items():
            if key not in SUMMARY_COLUMNS:
                continue  # unknown keys are not stored (the schema is the contract)
            require_finite(f"summary.{key}", value)
            if value is not None:
                values[SUMMARY_COLUMNS[key].key] = float(value)
    if evaluation is not None:
        values["evaluation"] = finite_json("evaluation", evaluation)
    if status == RunStatus.SUCCEEDED:
        values["progress"] = 1.0
    if error is not None:
        values["error"] = error[-MAX_ERROR_CHARS:]
    artifact_rows = [
        {
            "run_id": lease.run_id,
            "attempt": lease.attempt,
            "kind": str(a["kind"]),
            "path": str(a["path"]),
            "size_bytes": int(a["size_bytes"]),
            "sha256": str(a["sha256"]),
            "created_at": utc_now(),
        }
        for a in artifacts
    ]
    with write_session(engine) as session:
        _store_batch(session, lease, batch, rows, values)
        if artifact_rows:
            session.execute(insert(Artifact), artifact_rows)
        if evaluated_rows:
            session.execute(insert(EvaluationEpisode), evaluated_rows)


class CompletionFields(TypedDict, total=False):
    """``complete``'s keyword arguments: those of ``finish`` but ``error`` (its defaults apply)."""

    artifacts: Sequence[Mapping[str, Any]]
    batch: MetricBatch | None
    stopped_early: bool
    evaluation: Mapping[str, Any] | None
    evaluation_episodes: Sequence[Mapping[str, Any]]


def complete(
    engine: Engine,
    lease: Lease,
    summary: Mapping[str, float],
    **fields: Unpack[CompletionFields],
) -> None:
    """Mark the run succeeded with its summary and final evaluation (fenced; see ``finish``)."""
    finish(engine, lease, RunStatus.SUCCEEDED, summary=summary, **fields)


def fail(engine: Engine, lease: Lease, error: str, *, batch: MetricBatch | None = None) -> None:
    """Mark the run failed with a readable ``error`` (fenced); never retried (deterministic)."""
    finish(engine, lease, RunStatus.FAILED, error=error, batch=batch)


def release(
    engine: Engine, lease: Lease, reason: str, *, batch: MetricBatch | None = None
) -> RunStatus:
    """Give a running run back to the queue (worker shutdown), fenced; returns the new status.

    ``batch``: the interrupted attempt's last records, stored in the same transaction. The
    attempt does not count against ``max_attempts``. A run whose cancel was requested ends
    ``cancelled`` instead.
    """
    batch = batch or MetricBatch()
    rows = prepare_batch(lease.run_id, lease.attempt, batch)
    with write_session(engine) as session:
        cancel_requested = _store_batch(session, lease, batch, rows, {"heartbeat_at": utc_now()})
        log = session.execute(select(Run.log).where(Run.id == lease.run_id)).scalar_one()
        status = RunStatus.CANCELLED if cancel_requested else RunStatus.QUEUED
        session.execute(
            update(Run)
            .where(Run.id == lease.run_id)
            .values(
                status=status.value,
                worker_id=None,
                lease_expires_at=None,
                max_attempts=Run.max_attempts + (0 if cancel_requested else 1),
                finished_at=utc_now() if cancel_requested else None,
                log=append_log(log, [f"attempt {lease.attempt}: {reason}"]),
            )
            .execution_options(synchronize_session=False)
        )
    return status


def record_placement(
    engine: Engine,
    lease: Lease,
    environment: Mapping[str, Any],
    placement: Mapping[str, Any],
) -> None:
    """Where an attempt executes, fenced: the run's ``environment`` becomes ``environment`` (the
    software of the machine that runs it) with ``placement`` under ``"placement"`` and appended
    to ``"placements"``, the list of every attempt's placement (kept across attempts: the
    executor's claim leaves the environment alone). Raises ``LeaseLost``."""
    entry = {"attempt": lease.attempt, **placement}
    with write_session(engine) as session:
        current = session.execute(
            select(Run.environment).where(
                Run.id == lease.run_id,
                Run.attempt == lease.attempt,
                Run.status == RunStatus.RUNNING.value,
            )
        ).first()
        if current is None:
            raise LeaseLost(lease)
        earlier = (current.environment or {}).get("placements") or []
        kept = [item for item in earlier if isinstance(item, dict)]
        values = {
            "environment": {**environment, "placement": entry, "placements": [*kept, entry]},
            "heartbeat_at": utc_now(),
        }
        _fenced_update(session, lease, values)


# --- helpers ---------------------------------------------------------------------------------


def _store_batch(
    session: Session,
    lease: Lease,
    batch: MetricBatch,
    rows: tuple[list[dict[str, Any]], list[dict[str, Any]], list[dict[str, Any]]],
    run_values: Mapping[str, Any],
) -> bool:
    """Write ``batch`` (its ``rows`` from ``prepare_batch``) and ``run_values``, fenced on
    ``lease``; returns whether a cancel was requested."""
    episode_rows, evaluation_rows, trace_rows = rows
    values = dict(run_values)
    if batch.progress is not None and "progress" not in values:
        values["progress"] = min(1.0, max(0.0, float(batch.progress)))
    cancel_requested, log = _fenced_update(session, lease, values)
    if batch.log_lines:
        session.execute(
            update(Run)
            .where(Run.id == lease.run_id)
            .values(log=append_log(log, batch.log_lines))
            .execution_options(synchronize_session=False)
        )
    if episode_rows:
        session.execute(insert(EpisodeMetric), episode_rows)
    for row in evaluation_rows:
        eval_values = {k: v for k, v in row.items() if k.startswith("eval_")}
        updated = session.execute(
            update(EpisodeMetric)
            .where(
                EpisodeMetric.run_id == lease.run_id,
                EpisodeMetric.attempt == lease.attempt,
                EpisodeMetric.episode == row["episode"],
            )
            .values(**eval_values)
            .returning(EpisodeMetric.id)
            .execution_options(synchronize_session=False)
        ).first()
        if updated is None:  # an evaluation without its training episode row
            session.execute(
                insert(EpisodeMetric).values(
                    run_id=lease.run_id,
                    attempt=lease.attempt,
                    episode=row["episode"],
                    env_step=row["env_step"],
                    **eval_values,
                )
            )
    if trace_rows:
        # A later evaluation of the same episode replaces the earlier one (last wins, as for the
        # evaluation columns above): e.g. a periodic evaluation followed by the final one when the
        # budget ends in the middle of an episode.
        latest = {row["episode"]: row for row in trace_rows}
        session.execute(
            delete(Trace)
            .where(
                Trace.run_id == lease.run_id,
                Trace.attempt == lease.attempt,
                Trace.episode.in_(list(latest)),
            )
            .execution_options(synchronize_session=False)
        )
        session.execute(insert(Trace), list(latest.values()))
    return cancel_requested

"""Read-only queries the API and CLI need; each takes a ``Session`` (``db.engine.read_session``).

Metrics and traces are per attempt: a run that was requeued after a crash starts again from
episode 0 under a new attempt number. These functions return the rows of the run's current
attempt only, so a reader never sees two copies of an episode.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

import numpy as np
from sqlalchemy import ColumnElement, Select, String, cast, func, select
from sqlalchemy.orm import Session

from db.models import SUMMARY_COLUMNS, EpisodeMetric, EvaluationEpisode, Run, RunStatus, Trace
from db.traces import decode_trace

MAX_PAGE_ROWS = 10_000

# API sort keys -> columns: the summary keys ("return", ...) plus plain run columns.
RUN_SORT_COLUMNS: dict[str, Any] = {
    **SUMMARY_COLUMNS,
    "id": Run.id,
    "created_at": Run.created_at,
    "started_at": Run.started_at,
    "finished_at": Run.finished_at,
    "name": Run.name,
    "algorithm": Run.algorithm,
    "rho_c": Run.rho_c,
    "seed": Run.seed,
    "status": Run.status,
    "progress": Run.progress,
}


def has_tag(tag: str) -> ColumnElement[bool]:
    """SQL condition: ``tag`` is one of the run's tags (both SQLite and PostgreSQL).

    Tags are stored as a JSON list and cannot contain quotes, so the tag's JSON string (quotes
    included) occurs in the stored text exactly when it is one of the tags.
    """
    return cast(Run.tags, String).contains(json.dumps(tag), autoescape=True)


def get_run(session: Session, run_id: int) -> Run | None:
    return session.get(Run, run_id)


def run_filter(
    *,
    status: Sequence[str] | None = None,
    algorithm: Sequence[str] | None = None,
    sweep_id: int | None = None,
    rho_c: float | None = None,
    seed: int | None = None,
) -> Select[Any]:
    """A ``select(Run)`` with the given filters (None = no filter), for callers to extend."""
    query = select(Run)
    if status:
        query = query.where(Run.status.in_(list(status)))
    if algorithm:
        query = query.where(Run.algorithm.in_(list(algorithm)))
    if sweep_id is not None:
        query = query.where(Run.sweep_id == sweep_id)
    if rho_c is not None:
        query = query.where(Run.rho_c == rho_c)
    if seed is not None:
        query = query.where(Run.seed == seed)
    return query


def list_runs(
    session: Session,
    *,
    status: Sequence[str] | None = None,
    algorithm: Sequence[str] | None = None,
    sweep_id: int | None = None,
    tag: str | None = None,
    sort: str = "id",
    descending: bool = True,
    limit: int = 100,
    offset: int = 0,
) -> list[Run]:
    """Runs filtered and sorted by ``sort`` (a key of RUN_SORT_COLUMNS; NULLs last)."""
    if sort not in RUN_SORT_COLUMNS:
        raise ValueError(f"sort: unknown key {sort!r}; known: {', '.join(RUN_SORT_COLUMNS)}")
    column = RUN_SORT_COLUMNS[sort]
    order = column.desc() if descending else column.asc()
    query = run_filter(status=status, algorithm=algorithm, sweep_id=sweep_id)
    if tag is not None:
        query = query.where(has_tag(tag))  # before LIMIT: a page holds `limit` tagged runs
    query = (
        query.order_by(column.is_(None), order, Run.id.desc() if descending else Run.id.asc())
        .limit(min(limit, MAX_PAGE_ROWS))
        .offset(offset)
    )
    return list(session.execute(query).scalars())


def status_counts(session: Session) -> dict[str, int]:
    """How many runs are in each status (every status present, zeros included)."""
    counts = {status.value: 0 for status in RunStatus}
    for status, count in session.execute(select(Run.status, func.count()).group_by(Run.status)):
        counts[status] = count
    return counts


def list_episodes(
    session: Session, run_id: int, *, after_episode: int = -1, limit: int = MAX_PAGE_ROWS
) -> list[EpisodeMetric]:
    """Episode rows of the run's current attempt with ``episode > after_episode``, in order.

    Poll with the last episode seen to stream new rows. Empty when the run does not exist.
    """
    current_attempt = select(Run.attempt).where(Run.id == run_id).scalar_subquery()
    query = (
        select(EpisodeMetric)
        .where(
            EpisodeMetric.run_id == run_id,
            EpisodeMetric.attempt == current_attempt,
            EpisodeMetric.episode > after_episode,
        )
        .order_by(EpisodeMetric.episode)
        .limit(min(limit, MAX_PAGE_ROWS))
    )
    return list(session.execute(query).scalars())


def list_evaluation_episodes(
    session: Session, run_ids: Sequence[int] | int
) -> list[EvaluationEpisode]:
    """The final-evaluation episodes of each run's current attempt.

    Ordered by run id, model, set name, start index. Empty for unknown runs.
    """
    ids = [run_ids] if isinstance(run_ids, int) else list(run_ids)
    query = (
        select(EvaluationEpisode)
        .join(
            Run,
            (Run.id == EvaluationEpisode.run_id) & (Run.attempt == EvaluationEpisode.attempt),
        )
        .where(EvaluationEpisode.run_id.in_(ids))
        .order_by(
            EvaluationEpisode.run_id,
            EvaluationEpisode.model,
            EvaluationEpisode.set_name,
            EvaluationEpisode.start_index,
        )
    )
    return list(session.execute(query).scalars())


def list_trace_episodes(session: Session, run_id: int) -> list[int]:
    """Episode indices that have a stored trace (current attempt)."""
    current_attempt = select(Run.attempt).where(Run.id == run_id).scalar_subquery()
    query = (
        select(Trace.episode)
        .where(Trace.run_id == run_id, Trace.attempt == current_attempt)
        .order_by(Trace.episode)
    )
    return list(session.execute(query).scalars())


def get_trace(
    session: Session, run_id: int, episode: int | None = None
) -> dict[str, np.ndarray] | None:
    """The trace of ``episode`` (default: the last traced episode) as {name: array}, or None."""
    current_attempt = select(Run.attempt).where(Run.id == run_id).scalar_subquery()
    query = select(Trace).where(Trace.run_id == run_id, Trace.attempt == current_attempt)
    if episode is None:
        query = query.order_by(Trace.episode.desc()).limit(1)
    else:
        query = query.where(Trace.episode == episode)
    trace = session.execute(query).scalars().first()
    if trace is None:
        return None
    return decode_trace(trace.data, trace.fields)

"""The read layer: every query the API, the CLI and the tests read through.

Each function takes a ``Session`` (``db.engine.read_session``) and returns ORM rows or plain
values; a missing row is a ``db.errors`` exception (``RunNotFound``, ``SweepNotFound``, ...),
never an HTTP answer (``backend.errors`` maps them). Writes go through ``db.queue``, except the
edits of what users label runs and sweeps with (``update_run``, ``rename_sweep``: no queue
state), which take an engine and write in their own transaction.

Metrics and traces are per attempt: a run that was requeued after a crash starts again from
episode 0 under a new attempt number. These functions return the rows of the run's current
attempt only, so a reader never sees two copies of an episode.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from sqlalchemy import ColumnElement, Engine, Select, String, cast, func, select, update
from sqlalchemy.orm import InstrumentedAttribute, Session, defer

from db.engine import write_session
from db.errors import (
    ArtifactNotFound,
    RunNotFound,
    RunsNotFound,
    SweepNameTaken,
    SweepNotFound,
    TraceFieldsNotFound,
    TraceNotFound,
)
from db.models import (
    FINISHED_STATUSES,
    NAME_MAX_CHARS,
    NOTES_MAX_CHARS,
    SUMMARY_COLUMNS,
    Artifact,
    EpisodeMetric,
    EvaluationEpisode,
    Run,
    RunStatus,
    Sweep,
    Trace,
)
from db.queue import check_tags
from db.traces import decode_trace

RUN_STATUSES: tuple[str, ...] = tuple(status.value for status in RunStatus)
# Sort keys of run lists -> column: plain run columns and the summary keys ("return", ...).
SORT_COLUMNS: dict[str, Any] = {
    "id": Run.id,
    "created_at": Run.created_at,
    "started_at": Run.started_at,
    "finished_at": Run.finished_at,
    "name": func.lower(Run.name),  # people expect "alpha" before "Beta"
    "algorithm": Run.algorithm,
    "status": Run.status,
    "progress": Run.progress,
    "rho_c": Run.rho_c,
    "seed": Run.seed,
    "priority": Run.priority,
    **SUMMARY_COLUMNS,
}
# Every sort a list takes: a key ascending, or "-" and the key descending.
SORT_KEYS: tuple[str, ...] = tuple(f"{sign}{key}" for key in SORT_COLUMNS for sign in ("", "-"))


# --- runs --------------------------------------------------------------------------------


def has_tag(tag: str) -> ColumnElement[bool]:
    """SQL condition: ``tag`` is one of the run's tags (both SQLite and PostgreSQL).

    Tags are stored as a JSON list and cannot contain quotes, so the tag's JSON string (quotes
    included) occurs in the stored text exactly when it is one of the tags.
    """
    return cast(Run.tags, String).contains(json.dumps(tag), autoescape=True)


def _text_contains(
    column: InstrumentedAttribute[str], text: str, dialect: str
) -> ColumnElement[bool]:
    """Case-insensitive substring match of a text column, with LIKE wildcards in ``text`` taken
    literally.

    SQLite's LIKE already ignores ASCII case (``icontains`` would add lower() on both sides);
    PostgreSQL gets ILIKE.
    """
    escaped = text.replace("\\", "\\\\").replace("%", "\\%").replace("_", "\\_")
    pattern = f"%{escaped}%"
    if dialect == "sqlite":
        return column.like(pattern, escape="\\")
    return column.ilike(pattern, escape="\\")


@dataclass
class RunFilters:
    """What a run list keeps (every given filter must hold; empty/None = no filter)."""

    statuses: Sequence[str] = field(default_factory=list)
    algorithms: Sequence[str] = field(default_factory=list)
    sweep_id: int | None = None
    tag: str | None = None  # one whole tag
    rho_c: float | None = None
    text: str | None = None  # case-insensitive substring of the name
    notes: str | None = None  # case-insensitive substring of the notes

    def is_empty(self) -> bool:
        return not (
            self.statuses or self.algorithms or self.tag or self.text or self.notes
            or self.sweep_id is not None or self.rho_c is not None
        )  # fmt: skip

    def apply(self, query: Select[Any], dialect: str = "sqlite") -> Select[Any]:
        if self.statuses:
            query = query.where(Run.status.in_(list(self.statuses)))
        if self.algorithms:
            query = query.where(Run.algorithm.in_(list(self.algorithms)))
        if self.sweep_id is not None:
            query = query.where(Run.sweep_id == self.sweep_id)
        if self.tag:
            query = query.where(has_tag(self.tag))
        if self.rho_c is not None:
            query = query.where(Run.rho_c == self.rho_c)
        if self.text:
            query = query.where(_text_contains(Run.name, self.text, dialect))
        if self.notes:
            query = query.where(_text_contains(Run.notes, self.notes, dialect))
        return query


def order_clause(sort: str) -> list[Any]:
    """ORDER BY of a sort key (``SORT_KEYS``): NULLs last, ties broken by id the same way."""
    if sort not in SORT_KEYS:
        raise ValueError(f"sort: unknown key {sort!r}; known: {', '.join(SORT_KEYS)}")
    descending = sort.startswith("-")
    column = SORT_COLUMNS[sort.lstrip("-")]
    primary = column.desc() if descending else column.asc()
    tie_break = Run.id.desc() if descending else Run.id.asc()
    return [primary.nulls_last(), tie_break]


def list_runs(
    session: Session,
    filters: RunFilters | None = None,
    *,
    sort: str = "-id",
    limit: int = 50,
    offset: int = 0,
) -> tuple[list[Run], int]:
    """One page of runs (``log`` deferred) and the number of all matches.

    The page's ids are found first and the rows loaded after: sorting (id, sort key) pairs is
    far cheaper than sorting whole rows with their JSON configs (3-4x on 10,000 runs). With
    filters, the count rides along as a window function, so the matches are scanned once.
    """
    filters = filters or RunFilters()
    dialect = session.get_bind().dialect.name
    ordered = filters.apply(select(Run.id), dialect).order_by(*order_clause(sort))
    if filters.is_empty():
        total = session.execute(select(func.count()).select_from(Run)).scalar_one()
        page_ids = list(session.scalars(ordered.limit(limit).offset(offset)))
    else:
        page = session.execute(
            ordered.add_columns(func.count().over()).limit(limit).offset(offset)
        ).all()
        page_ids = [row[0] for row in page]
        if page:
            total = page[0][1]
        else:  # past the end: the window saw no row to report the count on
            total = session.execute(
                filters.apply(select(func.count()).select_from(Run), dialect)
            ).scalar_one()
    rows = {run.id: run for run in _runs_by_id(session, page_ids)}
    return [rows[run_id] for run_id in page_ids if run_id in rows], int(total)


def _runs_by_id(session: Session, run_ids: Sequence[int]) -> list[Run]:
    return list(session.scalars(select(Run).options(defer(Run.log)).where(Run.id.in_(run_ids))))


def get_run(session: Session, run_id: int) -> Run:
    """The run (its ``log`` loaded only when read); ``RunNotFound`` when there is none."""
    run = session.get(Run, run_id, options=[defer(Run.log)])
    if run is None:
        raise RunNotFound(run_id)
    return run


def get_runs(session: Session, run_ids: Sequence[int]) -> list[Run]:
    """The runs in the order given; ``RunsNotFound`` naming the missing ones."""
    found = {run.id: run for run in _runs_by_id(session, list(run_ids))}
    missing = [run_id for run_id in run_ids if run_id not in found]
    if missing:
        raise RunsNotFound(missing)
    return [found[run_id] for run_id in run_ids]


def existing_run_ids(session: Session, run_ids: Sequence[int]) -> list[int]:
    """``run_ids`` in the order given; ``RunsNotFound`` naming the missing ones."""
    found = set(session.scalars(select(Run.id).where(Run.id.in_(list(run_ids)))))
    missing = [run_id for run_id in run_ids if run_id not in found]
    if missing:
        raise RunsNotFound(missing)
    return list(run_ids)


def run_log(session: Session, run_id: int) -> str:
    """The tail of the run's log (``RunNotFound`` when there is no such run)."""
    log = session.execute(select(Run.log).where(Run.id == run_id)).one_or_none()
    if log is None:
        raise RunNotFound(run_id)
    return log[0] or ""


@dataclass(frozen=True)
class RunVersion:
    """What says whether a run's stored data changed: its identity (id, created_at: SQLite can
    hand a deleted run's id out again), its attempt, its status and its last write.

    A finished run's data (episodes, traces, evaluations, artifacts, summary) is written for the
    last time by the same transaction that sets ``finished_at``; after that only a retry (status
    and, once claimed, attempt change), a new queue priority (failed or cancelled runs of a
    planned sweep), the removal of a run it points at (``source_run_id``, ``sweep_id``) or an
    edit of what users label it with (``name``, ``tags``, ``notes``: ``update_run``) change what
    the API shows of it, so these columns are part of the version too.
    """

    id: int
    created_at: datetime
    attempt: int
    status: str
    finished_at: datetime | None
    priority: int
    source_run_id: int | None
    sweep_id: int | None
    name: str
    tags: Any  # the stored JSON list
    notes: str

    @property
    def is_finished(self) -> bool:
        return self.status in FINISHED_STATUSES


def run_version(session: Session, run_id: int) -> RunVersion:
    """The ``RunVersion`` of a run (one row by primary key; of its JSON only the short tag
    list, of its text the name and notes, at most ``NOTES_MAX_CHARS``); ``RunNotFound``."""
    row = session.execute(
        select(
            Run.id, Run.created_at, Run.attempt, Run.status, Run.finished_at, Run.priority,
            Run.source_run_id, Run.sweep_id, Run.name, Run.tags, Run.notes,
        ).where(Run.id == run_id)
    ).one_or_none()  # fmt: skip
    if row is None:
        raise RunNotFound(run_id)
    return RunVersion(*row)


# --- edits: what users label runs and sweeps with ----------------------------------------
# Not queue state: a run's name, tags and notes (and a sweep's name) change in any status, and
# no worker ever writes them, so these updates never meet the fencing rule.


def update_run(
    engine: Engine,
    run_id: int,
    *,
    name: str | None = None,
    tags: Sequence[str] | None = None,
    notes: str | None = None,
) -> None:
    """Set the run's name, tags and/or notes (None: keep), in any status.

    Tags are stored as ``db.queue`` stores them (unique, in order). ``ValueError`` naming the
    field for a name over ``NAME_MAX_CHARS``, notes over ``NOTES_MAX_CHARS`` or a bad tag;
    ``RunNotFound``. The run's version (``run_version``) changes with every edit, so cached
    responses of a finished run are refreshed.
    """
    values: dict[str, Any] = {}
    if name is not None:
        if len(name) > NAME_MAX_CHARS:
            raise ValueError(f"name: longer than {NAME_MAX_CHARS} characters")
        values["name"] = name
    if tags is not None:
        values["tags"] = check_tags(tags)
    if notes is not None:
        if len(notes) > NOTES_MAX_CHARS:
            raise ValueError(f"notes: longer than {NOTES_MAX_CHARS} characters")
        values["notes"] = notes
    with write_session(engine) as session:
        if not values:
            if session.get(Run, run_id) is None:
                raise RunNotFound(run_id)
            return
        updated = session.execute(
            update(Run)
            .where(Run.id == run_id)
            .values(**values)
            .returning(Run.id)
            .execution_options(synchronize_session=False)
        ).first()
        if updated is None:
            raise RunNotFound(run_id)


def rename_sweep(engine: Engine, sweep_id: int, name: str) -> None:
    """Give the sweep another name (1 to ``NAME_MAX_CHARS`` characters; ``ValueError``).

    ``SweepNotFound``; ``SweepNameTaken`` when another sweep has the name already: planned
    grids (``db.sweeps.ensure_sweep``) find their sweep by name, so two of one name would make
    a grid resume whichever is older.
    """
    if not name or len(name) > NAME_MAX_CHARS:
        raise ValueError(f"name: must be 1 to {NAME_MAX_CHARS} characters")
    with write_session(engine) as session:
        sweep = session.get(Sweep, sweep_id, with_for_update=True)
        if sweep is None:
            raise SweepNotFound(sweep_id)
        other = session.scalars(
            select(Sweep.id).where(Sweep.name == name, Sweep.id != sweep_id).order_by(Sweep.id)
        ).first()
        if other is not None:
            raise SweepNameTaken(name, other)
        sweep.name = name


def list_reevaluations(session: Session, run_id: int) -> list[Run]:
    """The re-evaluation runs of ``run_id`` (``source_run_id``), oldest first."""
    return list(
        session.scalars(
            select(Run).options(defer(Run.log)).where(Run.source_run_id == run_id).order_by(Run.id)
        )
    )


def status_counts(session: Session, *, sweep_id: int | None = None) -> dict[str, int]:
    """How many runs (of sweep ``sweep_id``, else all) are in each status, zeros included."""
    counts = dict.fromkeys(RUN_STATUSES, 0)
    query = select(Run.status, func.count()).group_by(Run.status)
    if sweep_id is not None:
        query = query.where(Run.sweep_id == sweep_id)
    for status, count in session.execute(query):
        counts[status] = count
    return counts


# --- artifacts ---------------------------------------------------------------------------


def list_artifacts(session: Session, run: Run) -> list[Artifact]:
    """Files of the run's current attempt, oldest first."""
    return list(
        session.scalars(
            select(Artifact)
            .where(Artifact.run_id == run.id, Artifact.attempt == run.attempt)
            .order_by(Artifact.id)
        )
    )


def artifact_file(session: Session, run_id: int, artifact_id: int, data_dir: Path) -> Artifact:
    """Artifact ``artifact_id`` of run ``run_id`` whose file exists inside ``data_dir``.

    ``ArtifactNotFound`` for another run's artifact, an unknown one, or a missing file (a path
    outside the data directory counts as missing: it is never served).
    """
    artifact = session.get(Artifact, artifact_id)
    if artifact is None or artifact.run_id != run_id:
        raise ArtifactNotFound(run_id, artifact_id)
    root = data_dir.resolve()
    path = (root / artifact.path).resolve()
    if root not in path.parents or not path.is_file():
        raise ArtifactNotFound(
            run_id, artifact_id, f"the file of artifact {artifact_id} is missing"
        )
    return artifact


# --- episodes and traces -----------------------------------------------------------------


def _current_attempt(run_id: int) -> Any:
    return select(Run.attempt).where(Run.id == run_id).scalar_subquery()


def list_episodes(
    session: Session, run_id: int, *, after_episode: int = -1, limit: int | None = None
) -> list[EpisodeMetric]:
    """Episode rows of the run's current attempt with ``episode > after_episode``, in order
    (at most ``limit``). Poll with the last episode seen to stream new rows. Empty when the run
    does not exist."""
    query = (
        select(EpisodeMetric)
        .where(
            EpisodeMetric.run_id == run_id,
            EpisodeMetric.attempt == _current_attempt(run_id),
            EpisodeMetric.episode > after_episode,
        )
        .order_by(EpisodeMetric.episode)
    )
    if limit is not None:
        query = query.limit(limit)
    return list(session.scalars(query))


def list_trace_episodes(session: Session, run_id: int) -> list[int]:
    """Episode indices that have a stored trace (current attempt), in order."""
    query = (
        select(Trace.episode)
        .where(Trace.run_id == run_id, Trace.attempt == _current_attempt(run_id))
        .order_by(Trace.episode)
    )
    return list(session.scalars(query))


Arrays = dict[str, np.ndarray]


class TraceCache(Protocol):
    """Somewhere decoded traces are kept between requests (``backend.trace_cache``)."""

    def get_or_load(self, key: Hashable, load: Callable[[], Arrays]) -> Arrays: ...


def load_trace(
    session: Session,
    run: Run,
    episode: int | None = None,
    *,
    fields: Sequence[str] | None = None,
    cache: TraceCache | None = None,
) -> tuple[int, Arrays]:
    """(episode, {field: array}) of the trace of ``episode`` (None: the newest traced episode) of
    the run's current attempt, the arrays in the stored order.

    ``fields``: only these (in the stored order); ``TraceFieldsNotFound`` names the ones the
    trace lacks. ``TraceNotFound`` when there is no such trace. ``cache`` keys on the run's
    identity and attempt, so a reused run id never gets an old run's trace.
    """
    query = select(Trace.id, Trace.episode, Trace.fields).where(
        Trace.run_id == run.id, Trace.attempt == run.attempt
    )
    if episode is None:
        query = query.order_by(Trace.episode.desc()).limit(1)
    else:
        query = query.where(Trace.episode == episode)
    found = session.execute(query).first()
    if found is None:
        raise TraceNotFound(run.id, episode)
    stored = list(found.fields)
    if fields is not None:
        missing = [name for name in fields if name not in stored]
        if missing:
            raise TraceFieldsNotFound(run.id, found.episode, missing, stored)

    def decode() -> Arrays:
        data = session.execute(select(Trace.data).where(Trace.id == found.id)).scalar_one()
        return decode_trace(data, stored)

    if cache is None:
        arrays = decode()
    else:
        arrays = cache.get_or_load((run.id, run.created_at, run.attempt, found.episode), decode)
    if fields is not None:
        arrays = {name: arrays[name] for name in stored if name in fields}
    return found.episode, arrays


def get_trace(session: Session, run_id: int, episode: int | None = None) -> Arrays | None:
    """The arrays of ``load_trace`` for a run id, or None when there is no such run or trace."""
    try:
        return load_trace(session, get_run(session, run_id), episode)[1]
    except (RunNotFound, TraceNotFound):
        return None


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
    return list(session.scalars(query))


# --- sweeps ------------------------------------------------------------------------------


def get_sweep(session: Session, sweep_id: int) -> Sweep:
    sweep = session.get(Sweep, sweep_id)
    if sweep is None:
        raise SweepNotFound(sweep_id)
    return sweep


def find_sweep(session: Session, name: str) -> Sweep | None:
    """The oldest sweep named ``name`` (the planned grids are found by name), or None."""
    return session.scalars(select(Sweep).where(Sweep.name == name).order_by(Sweep.id)).first()


def sweep_run_ids(session: Session, sweep_id: int) -> list[int]:
    """The ids of the sweep's runs in order; ``SweepNotFound`` for an unknown sweep."""
    get_sweep(session, sweep_id)
    return list(session.scalars(select(Run.id).where(Run.sweep_id == sweep_id).order_by(Run.id)))


def list_sweeps(session: Session, *, limit: int = 50, offset: int = 0) -> tuple[list[Sweep], int]:
    """One page of sweeps, newest first, and the number of all sweeps."""
    total = session.execute(select(func.count()).select_from(Sweep)).scalar_one()
    sweeps = session.scalars(select(Sweep).order_by(Sweep.id.desc()).limit(limit).offset(offset))
    return list(sweeps), int(total)

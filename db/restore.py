"""Restore finished runs of a sweep whose database is gone, from what was exported of them.

A grid's results outlive the database it ran in when its report's CSV export (``runs.csv``,
``evaluation_episodes.csv``) is kept, e.g. committed beside ``docs/results.md``. The caller
(``db.restore_export``) matches every exported row to a run its grid planner plans, so the
config is the planner's, and hands the rows here as ``RestoredRun`` values; this module writes
them, in one transaction, as runs of the named sweep in the status they ended in: ``succeeded``
with their summary columns and their evaluation episodes, ``failed`` or ``cancelled`` with their
error (so that the sweep's completeness reads as it did, and re-planning requeues them as it
requeues any failed run). What the export does not hold stays absent: training curves, traces
and checkpoints. A restored run says so in ``environment["restored"]``.

Restoring is idempotent: a planned name the sweep already holds (restored before, or run again
in this database) is left as it is, so restoring and then re-planning the grid
(``db.sweeps.ensure_sweep``) queues only the runs the export does not have.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any

from sqlalchemy import Engine, insert, select

from db import queue
from db.engine import write_session
from db.models import OUTCOMES, SUMMARY_COLUMNS, EvaluationEpisode, Run, RunStatus, Sweep
from db.queries import find_sweep
from db.sweeps import PlannedCell

RESTORED_KEY = "restored"  # the key of ``Run.environment`` a restored run carries


@dataclass(frozen=True)
class RestoredEpisode:
    """One exported evaluation episode (a row of ``evaluation_episodes.csv``)."""

    model: str
    set_name: str
    start_index: int
    return_: float
    cost: float
    A_f: float
    E_mpc: float
    mpc_solves: int
    mpc_time_s: float
    length: int
    outcome: str


@dataclass(frozen=True)
class RestoredRun:
    """One exported finished run, matched to its planned cell.

    ``status``: ``succeeded``, ``failed`` or ``cancelled`` (``RESTORABLE_STATUSES``); ``error``:
    a failed or cancelled run's error text.

    ``summary``: the summary keys of ``db.models.SUMMARY_COLUMNS`` (None where the export had
    none); ``evaluation``: what is known of the final evaluation's JSON; ``source``: where the
    row came from (a file and its old run id), kept in ``environment["restored"]``.
    """

    cell: PlannedCell
    summary: Mapping[str, float | None]
    episodes: Sequence[RestoredEpisode]
    created_at: datetime | None = None
    started_at: datetime | None = None
    finished_at: datetime | None = None
    evaluation: Mapping[str, Any] | None = None
    source: Mapping[str, Any] = field(default_factory=dict)
    status: str = RunStatus.SUCCEEDED.value
    error: str | None = None


@dataclass
class RestorePlan:
    """What restoring did: the sweep (0 when nothing was restored into a sweep that does not
    exist), the new runs' ids, and the names it already held."""

    sweep_id: int
    restored: list[int] = field(default_factory=list)
    already_present: list[str] = field(default_factory=list)


RESTORABLE_STATUSES: tuple[str, ...] = (
    RunStatus.SUCCEEDED.value,
    RunStatus.FAILED.value,
    RunStatus.CANCELLED.value,
)


def _check_summary(
    name: str, summary: Mapping[str, float | None], status: str
) -> dict[str, float | None]:
    unknown = set(summary) - set(SUMMARY_COLUMNS)
    if unknown:
        raise ValueError(f"summary of {name!r}: unknown keys {sorted(unknown)}")
    checked: dict[str, float | None] = {}
    for key, value in summary.items():
        if value is not None and not math.isfinite(value):
            raise ValueError(f"summary of {name!r}: {key} is not finite")
        checked[key] = value
    if status == RunStatus.SUCCEEDED.value and checked.get("cost") is None:
        raise ValueError(f"summary of {name!r}: a succeeded run has a cost")
    return checked


def _check_episode(name: str, episode: RestoredEpisode) -> None:
    if episode.outcome not in OUTCOMES:
        raise ValueError(f"episodes of {name!r}: outcome {episode.outcome!r} not in {OUTCOMES}")
    numbers = (episode.return_, episode.cost, episode.A_f, episode.E_mpc, episode.mpc_time_s)
    if not all(math.isfinite(value) for value in numbers):
        raise ValueError(f"episodes of {name!r}: a value of episode {episode.start_index} is NaN")


def _run_row(sweep_id: int, restored: RestoredRun) -> Run:
    cell = restored.cell
    if restored.status not in RESTORABLE_STATUSES:
        raise ValueError(
            f"status of {cell.name!r}: {restored.status!r} is not one of {RESTORABLE_STATUSES}"
        )
    summary = _check_summary(cell.name, restored.summary, restored.status)
    for episode in restored.episodes:
        _check_episode(cell.name, episode)
    run = queue.new_run(
        cell.config, name=cell.name, tags=cell.tags, sweep_id=sweep_id, priority=cell.priority
    )
    run.status = restored.status
    run.error = restored.error if restored.status != RunStatus.SUCCEEDED.value else None
    run.progress = 1.0 if restored.status == RunStatus.SUCCEEDED.value else 0.0
    run.attempt = 1
    run.created_at = restored.created_at or run.created_at
    run.started_at = restored.started_at
    run.finished_at = restored.finished_at
    run.evaluation = dict(restored.evaluation) if restored.evaluation is not None else None
    run.environment = {RESTORED_KEY: dict(restored.source)}
    for key, value in summary.items():
        setattr(run, SUMMARY_COLUMNS[key].key, value)
    return run


def _episode_rows(run_id: int, episodes: Sequence[RestoredEpisode]) -> list[dict[str, Any]]:
    """The rows of ``EvaluationEpisode`` (by attribute), for one bulk insert per run."""
    return [
        dict(
            run_id=run_id,
            attempt=1,
            model=e.model,
            set_name=e.set_name,
            start_index=e.start_index,
            return_=e.return_,
            cost=e.cost,
            A_f=e.A_f,
            E_mpc=e.E_mpc,
            mpc_solves=e.mpc_solves,
            mpc_time_s=e.mpc_time_s,
            length=e.length,
            outcome=e.outcome,
        )
        for e in episodes
    ]


def restore_runs(
    engine: Engine, sweep_name: str, grid: Mapping[str, Any], runs: Sequence[RestoredRun]
) -> RestorePlan:
    """Write ``runs`` as finished runs of sweep ``sweep_name`` (created with ``grid`` if it does
    not exist), all or nothing; names the sweep already holds are left alone."""
    names = [restored.cell.name for restored in runs]
    if len(set(names)) != len(names):
        raise ValueError("runs: run names must be unique within a sweep")
    with write_session(engine) as session:
        sweep = find_sweep(session, sweep_name)
        if sweep is None and not runs:
            return RestorePlan(0)  # nothing to restore: no empty sweep either
        if sweep is None:
            sweep = Sweep(name=sweep_name, grid=dict(grid))
            session.add(sweep)
            session.flush()
        plan = RestorePlan(sweep.id)
        present = set(session.scalars(select(Run.name).where(Run.sweep_id == sweep.id)))
        for restored in runs:
            if restored.cell.name in present:
                plan.already_present.append(restored.cell.name)
                continue
            run = _run_row(sweep.id, restored)
            session.add(run)
            session.flush()
            if restored.episodes:  # a bulk insert: ORM objects of 47k episodes take seconds
                session.execute(insert(EvaluationEpisode), _episode_rows(run.id, restored.episodes))
            plan.restored.append(run.id)
    return plan

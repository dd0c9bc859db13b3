"""Deleting runs and sweeps with their metrics, traces, evaluation episodes and artifacts.

Each function runs its own write transaction; re-exported by ``db.queue``, the write API.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sqlalchemy import Engine, delete, select
from sqlalchemy.orm import Session

from db.engine import write_session
from db.errors import InvalidTransition, RunNotFound, SweepBusy, SweepNotFound
from db.models import Artifact, EpisodeMetric, EvaluationEpisode, Run, RunStatus, Sweep, Trace


def _delete_runs(session: Session, run_ids: Any) -> list[Path]:
    """Delete the runs ``run_ids`` (a list or a SELECT of ids) with their metrics, traces,
    evaluation episodes and artifact rows; returns the artifact paths as stored."""
    paths = [
        Path(p)
        for p in session.execute(
            select(Artifact.path).where(Artifact.run_id.in_(run_ids))
        ).scalars()
    ]
    for table in (EpisodeMetric, EvaluationEpisode, Trace, Artifact):
        session.execute(delete(table).where(table.run_id.in_(run_ids)))
    session.execute(delete(Run).where(Run.id.in_(run_ids)))
    return paths


def _remove_files(paths: Sequence[Path], data_dir: Path | None) -> list[Path]:
    """Remove artifact files (paths relative to ``data_dir``), never outside ``data_dir``.

    Without ``data_dir`` nothing is removed and the paths come back as they are."""
    if data_dir is None:
        return list(paths)
    root = data_dir.resolve()
    removed = []
    for path in paths:
        full = (data_dir / path).resolve()
        if root in full.parents:  # never delete outside the data directory
            full.unlink(missing_ok=True)
        removed.append(full)
    return removed


def delete_run(engine: Engine, run_id: int, *, data_dir: Path | None = None) -> list[Path]:
    """Delete a run that is not running, with its metrics, traces and artifact rows.

    Its re-evaluations stay (their ``source_run_id`` becomes NULL).

    With ``data_dir`` its artifact files are removed too. Returns the artifact paths (resolved
    against ``data_dir`` when given). A running run must be cancelled first (InvalidTransition).
    """
    with write_session(engine) as session:
        run = session.get(Run, run_id, with_for_update=True)
        if run is None:
            raise RunNotFound(run_id)
        if run.status == RunStatus.RUNNING.value:
            raise InvalidTransition(run_id, run.status, "delete (cancel it first)")
        paths = _delete_runs(session, [run_id])
    return _remove_files(paths, data_dir)


@dataclass(frozen=True)
class SweepDeletion:
    """What ``delete_sweep`` removed: the sweep's run ids, those of them that were queued or
    running (only with ``force``) and the artifact files."""

    sweep_id: int
    run_ids: list[int]
    stopped: list[int]
    files: list[Path]


ACTIVE_STATUSES: tuple[str, ...] = (RunStatus.QUEUED.value, RunStatus.RUNNING.value)


def delete_sweep(
    engine: Engine, sweep_id: int, *, force: bool = False, data_dir: Path | None = None
) -> SweepDeletion:
    """Delete a sweep with all its runs, their metrics, traces and artifact rows (and, with
    ``data_dir``, their artifact files), in one transaction.

    While runs of it are queued or running, ``SweepBusy`` (a Conflict) refuses, unless
    ``force``: then the queued runs are deleted as ``delete_run`` deletes them (a claim either
    took a run first, and it is running, or finds it gone), and the running ones are deleted
    too. Their workers' next write (a heartbeat, a batch, the result) no longer finds the run's
    (id, attempt) and fails with ``LeaseLost`` (the fencing rule); the worker then kills the
    run's process. Re-evaluations of the runs outside the sweep stay (``source_run_id`` NULL).
    """
    with write_session(engine) as session:
        sweep = session.get(Sweep, sweep_id, with_for_update=True)
        if sweep is None:
            raise SweepNotFound(sweep_id)
        rows = session.execute(
            select(Run.id, Run.status)
            .where(Run.sweep_id == sweep_id)
            .order_by(Run.id)
            .with_for_update()
        ).all()
        active = [run_id for run_id, status in rows if status in ACTIVE_STATUSES]
        if active and not force:
            counts = {status: 0 for status in ACTIVE_STATUSES}
            for _, status in rows:
                if status in counts:
                    counts[status] += 1
            raise SweepBusy(sweep_id, counts)
        run_ids = [run_id for run_id, _ in rows]
        paths = _delete_runs(session, select(Run.id).where(Run.sweep_id == sweep_id))
        session.execute(delete(Sweep).where(Sweep.id == sweep_id))
    return SweepDeletion(sweep_id, run_ids, active, _remove_files(paths, data_dir))

"""The expired-lease rules: a running attempt that lost its worker or executor goes back to
``queued``, fails once out of attempts, or ends ``cancelled`` when a cancel was requested.

``requeue_stalled`` applies them to runs whose lease expired; ``hand_back`` applies them at once
to an attempt whose executor lost it. Each function runs its own write transaction; both are
re-exported by ``db.queue``, the write API (the state machine is described there).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from datetime import datetime
from typing import Any

from sqlalchemy import Engine, select, update

from db.engine import write_session
from db.lease import Lease, LeaseLost, append_log
from db.models import Run, RunStatus, utc_now


@dataclass(frozen=True)
class StalledRun:
    run_id: int
    attempt: int
    worker_id: str | None
    new_status: RunStatus


def _next_status(
    attempt: int,
    max_attempts: int,
    cancel_requested: bool,
    *,
    cancelled_note: str,
    given_up_error: str,
    requeued_note: str,
) -> tuple[RunStatus, str | None, str]:
    """(new status, error, log note) of an attempt lost without a result."""
    if cancel_requested:
        return RunStatus.CANCELLED, None, cancelled_note
    if attempt >= max_attempts:
        return RunStatus.FAILED, given_up_error, given_up_error
    return RunStatus.QUEUED, None, requeued_note


def _lost_attempt_values(
    status: RunStatus, error: str | None, note: str, log: str | None, now: datetime
) -> dict[str, Any]:
    """The run's columns once its attempt is lost: no worker, no lease, the note logged."""
    return {
        "status": status.value,
        "worker_id": None,
        "lease_expires_at": None,
        "finished_at": None if status == RunStatus.QUEUED else now,
        "error": error,
        "log": append_log(log or "", [note]),
    }


def hand_back(engine: Engine, lease: Lease, reason: str) -> RunStatus:
    """The attempt's executor lost it (a Ray node removed, its task killed): fenced, the run goes
    back to ``queued`` at once under the rules of an expired lease, without waiting for it to
    expire. The attempt counts against ``max_attempts`` (a run that kills its node every time
    must not loop forever); out of attempts it fails, and a run whose cancel was requested ends
    ``cancelled``. Raises ``LeaseLost`` when the attempt is no longer current (its task wrote
    the outcome itself before it went away, or a sweep already requeued it)."""
    now = utc_now()
    with write_session(engine) as session:
        row = session.execute(
            select(Run.max_attempts, Run.cancel_requested, Run.log)
            .where(
                Run.id == lease.run_id,
                Run.attempt == lease.attempt,
                Run.status == RunStatus.RUNNING.value,
            )
            .with_for_update()
        ).first()
        if row is None:
            raise LeaseLost(lease)
        status, error, note = _next_status(
            lease.attempt,
            row.max_attempts,
            row.cancel_requested,
            cancelled_note=f"attempt {lease.attempt}: {reason}; cancelled (a cancel was requested)",
            given_up_error=(
                f"attempt {lease.attempt} of {row.max_attempts} lost: {reason}; giving up"
            ),
            requeued_note=f"attempt {lease.attempt}: {reason}; requeued",
        )
        session.execute(
            update(Run)
            .where(Run.id == lease.run_id, Run.attempt == lease.attempt)
            .values(**_lost_attempt_values(status, error, note, row.log, now))
            .execution_options(synchronize_session=False)
        )
    return status


def requeue_stalled(
    engine: Engine, *, now: datetime | None = None, exclude: Iterable[tuple[int, int]] = ()
) -> list[StalledRun]:
    """Runs whose lease expired go back to ``queued``; after ``max_attempts`` claims they fail.

    A stalled run whose cancel was requested becomes ``cancelled``. Every worker calls this
    periodically; concurrent calls are safe (each row changes once, re-checked under its lock).
    ``exclude``: (run id, attempt) pairs the caller itself holds and knows to be alive (a worker
    that was slow to heartbeat must not requeue its own live runs).
    """
    now = now or utc_now()
    held = set(exclude)
    changed: list[StalledRun] = []
    with write_session(engine) as session:
        stalled = session.execute(
            select(
                Run.id, Run.attempt, Run.max_attempts, Run.cancel_requested, Run.worker_id, Run.log
            )
            .where(Run.status == RunStatus.RUNNING.value, Run.lease_expires_at < now)
            .order_by(Run.id)
            .with_for_update(skip_locked=True)
        ).all()
        for row in stalled:
            if (row.id, row.attempt) in held:
                continue
            new_status, error, note = _next_status(
                row.attempt,
                row.max_attempts,
                row.cancel_requested,
                cancelled_note=(
                    f"attempt {row.attempt}: lease expired after a cancel request; cancelled"
                ),
                given_up_error=(
                    f"lease expired on attempt {row.attempt} of {row.max_attempts} (worker "
                    f"{row.worker_id} stopped heartbeating: killed, paused or out of memory); "
                    "giving up"
                ),
                requeued_note=(
                    f"attempt {row.attempt}: lease of worker {row.worker_id} expired; requeued"
                ),
            )
            result = session.execute(
                update(Run)
                .where(
                    Run.id == row.id,
                    Run.attempt == row.attempt,
                    Run.status == RunStatus.RUNNING.value,
                    Run.lease_expires_at < now,
                )
                .values(**_lost_attempt_values(new_status, error, note, row.log, now))
                .returning(Run.id)
                .execution_options(synchronize_session=False)
            ).first()
            if result is not None:
                changed.append(StalledRun(row.id, row.attempt, row.worker_id, new_status))
    return changed

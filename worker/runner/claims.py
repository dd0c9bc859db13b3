"""Claiming queued runs and sweeping expired leases: what the worker loop and the Ray
dispatcher both do before a run reaches its executor."""

from __future__ import annotations

import logging
from typing import Any

from sqlalchemy import Engine
from sqlalchemy.exc import SQLAlchemyError

from db.queue import Lease, claim, requeue_stalled

log = logging.getLogger("empc.worker")


def sweep_stalled_runs(engine: Engine, held: list[tuple[int, int]]) -> None:
    """Requeue (or end) the runs whose lease expired, but the ``held`` (run id, attempt) pairs
    the caller knows to be alive; a database error is logged (the next sweep tries again)."""
    try:
        for stalled in requeue_stalled(engine, exclude=held):
            log.warning(
                "run %d attempt %d (worker %s): lease expired -> %s",
                stalled.run_id,
                stalled.attempt,
                stalled.worker_id,
                stalled.new_status.value,
            )
    except SQLAlchemyError as error:
        log.error("stalled-run sweep failed: %s", error)


def claim_next(
    engine: Engine,
    worker_id: str,
    lease_s: float,
    *,
    environment: dict[str, Any] | None,
    unclaimed: set[int] | None,
) -> Lease | None:
    """Claim the next queued run, or with ``unclaimed`` (a worker's ``run_ids`` not tried yet;
    each tried id is removed) the oldest of those that is still queued."""
    if unclaimed is None:
        return claim(engine, worker_id, lease_s=lease_s, environment=environment)
    for run_id in sorted(unclaimed):
        unclaimed.discard(run_id)
        lease = claim(engine, worker_id, lease_s=lease_s, environment=environment, run_id=run_id)
        if lease is not None:
            return lease
        log.warning("run %d: not queued (taken, finished or deleted); skipped", run_id)
    return None

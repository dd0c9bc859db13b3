"""Claiming queued runs and sweeping expired leases: what the worker loop and the Ray
dispatcher both do before a run reaches its executor (``Claimer``)."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterable
from typing import Any

from sqlalchemy import Engine
from sqlalchemy.exc import SQLAlchemyError

from db.queue import Lease, claim, requeue_stalled
from db.settings import Settings

log = logging.getLogger("empc.worker")

CLAIM_RETRY_DELAY_S = 1.0  # after a failed claim (a database error), wait this long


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


class Claimer:
    """Claims runs for one worker (or dispatcher) and sweeps expired leases, paced by the
    settings: a claim every ``worker_poll_interval_s`` while the queue is empty, a sweep every
    ``worker_sweep_interval_s`` (every worker sweeps, so a dead worker's runs come back).

    ``run_ids``: claim only these runs (each once, oldest first); an id that is not queued when
    tried is dropped, and once none is left ``queue_empty`` stays true. ``environment``: what
    each claim records (None: nothing; the Ray task records its node's).
    """

    def __init__(
        self,
        engine: Engine,
        settings: Settings,
        worker_id: str,
        *,
        environment: dict[str, Any] | None,
        run_ids: Iterable[int] | None = None,
    ) -> None:
        self.engine = engine
        self.settings = settings
        self.worker_id = worker_id
        self.environment = environment
        self.run_ids: frozenset[int] | None = None if run_ids is None else frozenset(run_ids)
        self._unclaimed: set[int] = set(self.run_ids or ())
        self.queue_empty = False
        self.next_claim_at = 0.0
        self.next_sweep_at = 0.0

    def claim_now(self) -> None:
        """A slot came free: the next ``claim_while`` claims at once."""
        self.next_claim_at = 0.0

    def deadlines(self, now: float) -> list[float]:
        """When the next claim and the next sweep are due (for a loop's wait)."""
        return [max(self.next_claim_at, now), self.next_sweep_at]

    def sweep_if_due(self, held: list[tuple[int, int]]) -> bool:
        """Sweep expired leases but ``held`` (run id, attempt) when due; True if it swept."""
        now = time.monotonic()
        if now < self.next_sweep_at:
            return False
        self.next_sweep_at = now + self.settings.worker_sweep_interval_s
        sweep_stalled_runs(self.engine, held)
        return True

    def claim_while(self, has_room: Callable[[], bool], start: Callable[[Lease], None]) -> None:
        """Claim runs and ``start`` each while ``has_room()`` and a claim is due."""
        while has_room() and time.monotonic() >= self.next_claim_at:
            try:
                lease = self.claim_one()
            except SQLAlchemyError as error:
                log.error("claim failed: %s", error)
                self.next_claim_at = time.monotonic() + CLAIM_RETRY_DELAY_S
                return
            if lease is None:
                self.queue_empty = True
                self.next_claim_at = time.monotonic() + self.settings.worker_poll_interval_s
                return
            self.queue_empty = False
            start(lease)

    def claim_one(self) -> Lease | None:
        """The next run: the oldest queued one, or with ``run_ids`` the oldest of those left."""
        return claim_next(
            self.engine,
            self.worker_id,
            self.settings.worker_lease_s,
            environment=self.environment,
            unclaimed=None if self.run_ids is None else self._unclaimed,
        )

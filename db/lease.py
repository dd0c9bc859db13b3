"""What a worker holds while it runs a claimed run, and the run log's tail.

Shared by the queue's writes (``db.queue``) and the lease-expiry rules (``db.lease_expiry``);
see the fencing rule in ``db.queue``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime
from typing import Any

from db.errors import QueueError

LOG_TAIL_CHARS = 20_000  # how much of a run's log the row keeps


class LeaseLost(QueueError):
    """The worker's (run id, attempt) is no longer the run's current one: nothing was written."""

    def __init__(self, lease: Lease) -> None:
        super().__init__(
            f"run {lease.run_id} attempt {lease.attempt}: lease lost (the run was requeued, "
            "cancelled, deleted or claimed again); write rejected"
        )
        self.lease = lease


@dataclass(frozen=True)
class Lease:
    """What a worker holds while it runs a claimed run; the fence of all its writes."""

    run_id: int
    attempt: int
    worker_id: str
    config: dict[str, Any]
    expires_at: datetime


@dataclass(frozen=True)
class HeartbeatResult:
    cancel_requested: bool
    expires_at: datetime


def append_log(log: str, lines: Sequence[str]) -> str:
    """``log`` with ``lines`` appended, cut to its last ``LOG_TAIL_CHARS``."""
    if not lines:
        return log
    text = log + "".join(line.rstrip("\n") + "\n" for line in lines)
    return text[-LOG_TAIL_CHARS:]

"""The data layer's errors: what went wrong in domain terms, never how to answer it.

``backend.errors`` maps each family to one HTTP status (``NotFound`` 404, ``Conflict`` 409); the
CLI prints the message. ``db.queue`` re-exports the queue's own ones (``RunNotFound``,
``InvalidTransition``, ...) under their old names.
"""

from __future__ import annotations

from collections.abc import Iterable


class StoreError(Exception):
    """Base of every error the data layer raises on purpose."""


class QueueError(StoreError):
    """Base of the queue's errors (``db.queue``)."""


class NotFound(StoreError, LookupError):
    """A named row (run, sweep, trace, artifact) does not exist."""


class Conflict(StoreError):
    """The request is well formed but the stored state does not allow it."""


class RunNotFound(QueueError, NotFound):
    def __init__(self, run_id: int) -> None:
        super().__init__(f"run {run_id} not found")
        self.run_id = run_id


class RunsNotFound(NotFound):
    """Some of several requested runs do not exist (``run_ids``: those, in the order given)."""

    def __init__(self, run_ids: Iterable[int]) -> None:
        self.run_ids = list(run_ids)
        super().__init__(f"runs not found: {', '.join(map(str, self.run_ids))}")


class SweepNotFound(NotFound):
    def __init__(self, sweep_id: int) -> None:
        super().__init__(f"sweep {sweep_id} not found")
        self.sweep_id = sweep_id


class TraceNotFound(NotFound):
    def __init__(self, run_id: int, episode: int | None) -> None:
        which = "any episode" if episode is None else f"episode {episode}"
        super().__init__(f"run {run_id} has no trace for {which}")
        self.run_id = run_id
        self.episode = episode


class TraceFieldsNotFound(NotFound):
    """A trace lacks some of the fields asked for."""

    def __init__(self, run_id: int, episode: int, missing: Iterable[str], available: Iterable[str]):
        self.missing = list(missing)
        self.available = list(available)
        super().__init__(
            f"the trace of run {run_id} episode {episode} has no field "
            f"{', '.join(self.missing)}; it has {', '.join(self.available)}"
        )


class ArtifactNotFound(NotFound):
    def __init__(self, run_id: int, artifact_id: int, reason: str = "") -> None:
        super().__init__(reason or f"run {run_id} has no artifact {artifact_id}")
        self.run_id = run_id
        self.artifact_id = artifact_id


class InvalidTransition(QueueError, Conflict):
    """The run's current status does not allow the requested change (e.g. delete while running)."""

    def __init__(self, run_id: int, status: str, action: str) -> None:
        super().__init__(f"run {run_id} is {status}: cannot {action}")
        self.run_id = run_id
        self.status = status


class ReevaluationRefused(QueueError, Conflict):
    """The run cannot be re-evaluated; the message says why."""


class SweepBusy(QueueError, Conflict):
    """A sweep with queued or running runs cannot be deleted without ``force``."""

    def __init__(self, sweep_id: int, counts: dict[str, int]) -> None:
        active = " and ".join(f"{count} {status}" for status, count in counts.items() if count)
        super().__init__(
            f"sweep {sweep_id} has {active} run(s): cancel them first, or delete with force=true "
            "(stops and deletes them too)"
        )
        self.sweep_id = sweep_id
        self.counts = dict(counts)


class SweepNameTaken(Conflict):
    """Another sweep has that name (planned grids find their sweep by name)."""

    def __init__(self, name: str, sweep_id: int) -> None:
        super().__init__(f"sweep {sweep_id} is already named {name!r}")
        self.name = name
        self.sweep_id = sweep_id

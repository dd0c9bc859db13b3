"""How one attempt of a run ends: a pure decision from what its process reported and how the
worker stopped it (``decide_outcome``); the worker loop (``worker.runner.worker_loop``) carries it out."""

from __future__ import annotations

import signal
from dataclasses import dataclass
from enum import StrEnum

from worker.runner.db_sink import ChildReport, RunResultMessage


def describe_exit(exitcode: int | None) -> str:
    if exitcode is None:
        return "no exit status"
    if exitcode < 0:
        try:
            return f"signal {signal.Signals(-exitcode).name}"
        except ValueError:
            return f"signal {-exitcode}"
    return f"exit code {exitcode}"


class StopReason(StrEnum):
    """Why the worker asked (or forced) a run's process to stop; the values are stable strings."""

    CANCEL = "cancel"  # a cancel request was seen at a write
    SHUTDOWN = "shutdown"  # the worker is shutting down
    FAILURE = "failure"  # the run already failed (NaN guard, time limit): killed
    PRUNE = "prune"  # its study's pruner stopped it: it completes with what it reported


SHUTDOWN_RELEASE_REASON = "worker shut down before the run finished"


@dataclass(frozen=True)
class Abandoned:
    """The lease was lost: write nothing (the run belongs to someone else now)."""


@dataclass(frozen=True)
class Failed:
    error: str
    keep_records: bool = True  # False when the database refused them: fail without them


@dataclass(frozen=True)
class Cancelled:
    result: RunResultMessage | None  # what the run reported before it stopped, if anything


@dataclass(frozen=True)
class Released:
    """Back to the queue (or failed once out of attempts: ``db.queue.release`` decides)."""

    reason: str


@dataclass(frozen=True)
class Completed:
    result: RunResultMessage


Outcome = Abandoned | Failed | Cancelled | Released | Completed


def decide_outcome(
    report: ChildReport,
    *,
    stop_reason: StopReason | None,
    exitcode: int | None,
    lease_lost: bool,
) -> Outcome:
    """How an attempt ends, from what its process reported and how the worker stopped it.

    In this order: a lost lease writes nothing; a failure (NaN guard, refused records, time limit)
    fails the run; a cancel ends it cancelled with whatever result it reported; a shutdown
    releases it unless it had finished; a result completes it; else it failed, with the error it
    reported or, without one, how its process died.
    """
    if lease_lost:
        return Abandoned()
    if report.failure is not None:
        return Failed(report.failure, keep_records=not report.records_refused)
    result = report.result
    if stop_reason == StopReason.CANCEL:
        return Cancelled(result)
    if stop_reason == StopReason.SHUTDOWN and (result is None or result.stopped_early):
        return Released(SHUTDOWN_RELEASE_REASON)
    if result is not None:
        return Completed(result)
    if report.child_error is not None:
        return Failed(report.child_error)
    return Failed(
        f"the run's process died with {describe_exit(exitcode)} before reporting a result "
        "(a crash in native code, or killed, e.g. out of memory)"
    )

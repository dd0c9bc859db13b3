"""``worker.runner.outcome.decide_outcome``: how an attempt ends, one test per branch (no processes)."""

from __future__ import annotations

import pytest

from worker.runner.db_sink import ChildReport, RunResultMessage
from worker.runner.outcome import (
    SHUTDOWN_RELEASE_REASON,
    Abandoned,
    Cancelled,
    Completed,
    Failed,
    Outcome,
    Released,
    StopReason,
    decide_outcome,
)

FINISHED = RunResultMessage({"cost": 1.0}, {"final": "/data/final.zip"}, stopped_early=False)
STOPPED = RunResultMessage({"cost": 2.0}, {}, stopped_early=True)
DIED = "before reporting a result (a crash in native code, or killed, e.g. out of memory)"


def decide(
    report: ChildReport,
    stop_reason: StopReason | None = None,
    *,
    exitcode: int | None = 0,
    lease_lost: bool = False,
) -> Outcome:
    return decide_outcome(report, stop_reason=stop_reason, exitcode=exitcode, lease_lost=lease_lost)


def test_a_lost_lease_writes_nothing_whatever_was_reported() -> None:
    report = ChildReport(failure="NaN guard: x", result=FINISHED, child_error="boom")
    for reason in (None, *StopReason):
        assert decide(report, reason, lease_lost=True) == Abandoned()
    assert decide(ChildReport(), lease_lost=True, exitcode=-9) == Abandoned()


def test_a_failure_fails_the_run_with_its_records() -> None:
    report = ChildReport(failure="NaN guard: summary E_mpc is inf")
    assert decide(report) == Failed("NaN guard: summary E_mpc is inf", keep_records=True)


def test_refused_records_fail_the_run_without_them() -> None:
    report = ChildReport(failure="could not store the run's records: dup", records_refused=True)
    assert decide(report) == Failed("could not store the run's records: dup", keep_records=False)


@pytest.mark.parametrize("reason", [StopReason.CANCEL, StopReason.SHUTDOWN, StopReason.FAILURE])
def test_a_failure_beats_a_stop_request_and_a_result(reason: StopReason) -> None:
    report = ChildReport(failure="time limit: the run was still going", result=FINISHED)
    assert decide(report, reason, exitcode=-9) == Failed("time limit: the run was still going")


@pytest.mark.parametrize("result", [FINISHED, STOPPED, None])
def test_a_cancel_ends_cancelled_with_what_it_reported(result: RunResultMessage | None) -> None:
    report = ChildReport(result=result, child_error="RuntimeError: interrupted")
    assert decide(report, StopReason.CANCEL, exitcode=-9) == Cancelled(result)


@pytest.mark.parametrize("result", [STOPPED, None])
def test_a_shutdown_releases_an_unfinished_run(result: RunResultMessage | None) -> None:
    outcome = decide(ChildReport(result=result), StopReason.SHUTDOWN, exitcode=-9)
    assert outcome == Released(SHUTDOWN_RELEASE_REASON)
    assert "worker shut down" in SHUTDOWN_RELEASE_REASON  # what the run's log shows


def test_a_run_that_finished_during_shutdown_completes() -> None:
    assert decide(ChildReport(result=FINISHED), StopReason.SHUTDOWN) == Completed(FINISHED)


@pytest.mark.parametrize("result", [FINISHED, STOPPED])
def test_a_result_completes_the_run(result: RunResultMessage) -> None:
    # A result wins over an error reported with it (the child sends one or the other).
    assert decide(ChildReport(result=result, child_error="late")) == Completed(result)


def test_a_reported_error_fails_the_run() -> None:
    report = ChildReport(child_error="RuntimeError: scripted failure")
    assert decide(report, exitcode=0) == Failed("RuntimeError: scripted failure")


@pytest.mark.parametrize(
    ("exitcode", "how"),
    [(-9, "signal SIGKILL"), (1, "exit code 1"), (None, "no exit status"), (-200, "signal 200")],
)
def test_a_silent_death_fails_the_run_saying_how_it_died(exitcode: int | None, how: str) -> None:
    outcome = decide(ChildReport(), exitcode=exitcode)
    assert outcome == Failed(f"the run's process died with {how} {DIED}")


def test_stop_reasons_keep_their_strings() -> None:
    assert [reason.value for reason in StopReason] == ["cancel", "shutdown", "failure", "prune"]
    assert StopReason.CANCEL == "cancel" and StopReason("shutdown") is StopReason.SHUTDOWN

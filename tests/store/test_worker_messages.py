"""Typed child -> worker messages: what ``PipeSink`` sends and how ``RunRecorder`` dispatches them.

No database is touched: ``RunRecorder.add`` only buffers (writes happen in ``flush``).
"""

from __future__ import annotations

import dataclasses
import math
import multiprocessing
import pickle
import threading
from datetime import UTC, datetime
from typing import Any

import numpy as np
import pytest
from sqlalchemy import create_engine

from db.queue import Lease
from worker.config.sink import EpisodeRecord, EvaluatedEpisodeRecord, EvaluationRecord
from worker.runner.db_sink import (
    MAX_LOG_LINE_CHARS,
    ChildReport,
    EpisodeMessage,
    ErrorMessage,
    EvaluationMessage,
    LogMessage,
    PipeSink,
    ProgressMessage,
    RunRecorder,
    RunResultMessage,
)

pytestmark = pytest.mark.timeout(60)

EPISODE = EpisodeRecord(episode=0, env_step=5, train_return=-1.0, A_f=0.5, E_mpc=0.05, length=5)
TRACE = {"t": np.array([0.2, 0.4]), "a": np.array([1, 0], dtype=np.int8)}
EVALUATION = EvaluationRecord(
    episode=0,
    env_step=5,
    eval_return=-1.0,
    cost=1.0,
    A_f=0.5,
    E_mpc=0.05,
    mpc_solves=3,
    mpc_time_s=0.01,
    trace=TRACE,
    validation_cost=0.7,
)
EVALUATED = EvaluatedEpisodeRecord(
    model="final",
    set="test",
    index=2,
    return_=-0.2,
    cost=0.2,
    A_f=0.5,
    E_mpc=0.06,
    mpc_solves=50,
    mpc_time_s=0.3,
    length=100,
    outcome="ok",
)


def recorder() -> RunRecorder:
    lease = Lease(run_id=1, attempt=1, worker_id="w", config={}, expires_at=datetime.now(UTC))
    return RunRecorder(create_engine("sqlite://"), lease, lease_s=30.0)


def sent_by(calls: Any) -> list[object]:
    """Everything a PipeSink sent over a real pipe while ``calls(sink)`` ran."""
    worker_end, child_end = multiprocessing.Pipe(duplex=True)
    calls(PipeSink(child_end, threading.Event()))
    child_end.close()
    received = []
    while worker_end.poll(1):
        try:
            received.append(worker_end.recv())
        except EOFError:
            break
    return received


def test_the_pipe_sink_sends_one_typed_message_per_call() -> None:
    def report(sink: PipeSink) -> None:
        sink.episode_finished(EPISODE)
        sink.evaluation_finished(EVALUATION)
        sink.progress(np.float64(0.25))
        sink.log("y" * (MAX_LOG_LINE_CHARS + 10))
        sink.send_result({"cost": np.float64(0.5)}, {"final": "/x.zip"}, True, {}, [EVALUATED])
        sink.send_error("RuntimeError: boom")

    episode, evaluation, progress, log, result, error = sent_by(report)
    assert episode == EpisodeMessage(dataclasses.asdict(EPISODE))
    assert isinstance(evaluation, EvaluationMessage)
    assert "trace" not in evaluation.record and evaluation.record["validation_cost"] == 0.7
    assert evaluation.trace is not None and evaluation.trace["a"].tolist() == [1, 0]
    assert progress == ProgressMessage(0.25) and type(progress.fraction) is float
    assert log == LogMessage("y" * MAX_LOG_LINE_CHARS)
    assert result == RunResultMessage(
        {"cost": 0.5}, {"final": "/x.zip"}, True, None, [dataclasses.asdict(EVALUATED)]
    )
    assert isinstance(result, RunResultMessage) and type(result.summary["cost"]) is float
    assert error == ErrorMessage("RuntimeError: boom")


@pytest.mark.parametrize(
    "message",
    [
        EpisodeMessage({"episode": 0}),
        EvaluationMessage({"episode": 0}, None),
        ProgressMessage(0.5),
        LogMessage("x"),
        RunResultMessage({}, {}, False),
        ErrorMessage("x"),
    ],
)
def test_messages_are_frozen_and_survive_pickling(message: object) -> None:
    assert pickle.loads(pickle.dumps(message)) == message
    field = dataclasses.fields(message)[0].name  # type: ignore[arg-type]
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(message, field, None)


def test_the_recorder_dispatches_each_kind_to_its_place() -> None:
    buffer = recorder()
    buffer.add(EpisodeMessage(dataclasses.asdict(EPISODE)))
    buffer.add(EvaluationMessage({"episode": 3, "cost": 1.0}, TRACE))
    buffer.add(EvaluationMessage({"episode": 4, "cost": 2.0}, None))
    buffer.add(ProgressMessage(1.7))  # clamped
    buffer.add(LogMessage("hello"))
    buffer.add(ErrorMessage("RuntimeError: boom"))
    buffer.add(RunResultMessage({"cost": 0.2}, {"final": "f"}, True, {}, [{"index": 0}]))
    assert buffer.failure is None
    pending = buffer.pending
    assert pending.episodes == [dataclasses.asdict(EPISODE)] and buffer.episodes_reported == 1
    assert [e["episode"] for e in pending.evaluations] == [3, 4]
    assert [episode for episode, _ in pending.traces] == [3]  # only the one with a trace
    assert pending.progress == 1.0
    assert pending.log_lines == ["hello"]
    assert buffer.child_error == "RuntimeError: boom"
    # An empty evaluation is stored as None; the episodes stay a list of dicts.
    assert buffer.result == RunResultMessage(
        {"cost": 0.2}, {"final": "f"}, True, None, [{"index": 0}]
    )


def test_a_non_finite_progress_is_ignored() -> None:
    buffer = recorder()
    buffer.add(ProgressMessage(0.4))
    buffer.add(ProgressMessage(math.nan))
    assert buffer.pending.progress == 0.4 and buffer.failure is None


@pytest.mark.parametrize(
    ("message", "kind"),
    [(("episode", {"episode": 0}), "tuple"), ("stop", "str"), (None, "NoneType")],
)
def test_an_unknown_message_fails_the_run_and_drops_what_follows(
    message: object, kind: str
) -> None:
    buffer = recorder()
    buffer.add(message)  # a bare tuple (the old wire format) is not a message any more
    assert buffer.failure == f"unexpected message from the run process: {kind}"
    buffer.add(EpisodeMessage(dataclasses.asdict(EPISODE)))
    buffer.add(RunResultMessage({"cost": 0.2}, {}, False))
    assert buffer.pending.episodes == [] and buffer.result is None


def test_fail_is_the_only_way_in_and_report_is_what_the_outcome_sees() -> None:
    buffer = recorder()
    buffer.add(RunResultMessage({"cost": 0.2}, {}, False))
    assert buffer.report() == ChildReport(result=RunResultMessage({"cost": 0.2}, {}, False))
    buffer.fail("could not store the run's records: duplicate", refuse_records=True)
    buffer.fail("NaN guard: cost")  # replaces the reason; the records stay refused
    report = buffer.report()
    assert (report.failure, report.records_refused) == ("NaN guard: cost", True)
    with pytest.raises(AttributeError):
        buffer.failure = "written from outside"  # type: ignore[misc]
    with pytest.raises(AttributeError):
        buffer.pending = buffer.take_batch()  # type: ignore[misc]


def test_restore_puts_a_batch_back_before_newer_records() -> None:
    buffer = recorder()
    buffer.add(LogMessage("first"))
    buffer.add(ProgressMessage(0.2))
    batch = buffer.take_batch()
    assert not buffer.has_pending()
    buffer.add(LogMessage("second"))
    buffer.add(ProgressMessage(0.6))
    buffer.restore(batch)
    assert buffer.pending.log_lines == ["first", "second"]
    assert buffer.pending.progress == 0.6

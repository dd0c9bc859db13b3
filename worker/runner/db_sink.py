"""How a run's records travel from its child process to the database.

``PipeSink`` is the ``TrainingSink`` that ``train`` gets inside the child: every record is sent
over a pipe to the worker process as one of the frozen message dataclasses (``ChildMessage``: an
episode, an evaluation, progress, a log line, the result or the error), and ``should_stop`` turns
true when the worker says so (cancel, shutdown, lost lease). The child never opens a database
connection.

``RunRecorder`` lives in the worker process: it collects one run's messages, applies the NaN guard
(a record with a NaN or inf is never stored, nor a result whose summary, evaluation JSON or
evaluated episodes hold one; it makes the run fail with a readable error) and
writes them in batches with ``db.queue.write_batch``, fenced on the run's (run id, attempt): once
the lease is lost, nothing more of that attempt reaches the database.
"""

from __future__ import annotations

import dataclasses
import math
import threading
from collections.abc import Mapping, Sequence
from multiprocessing.connection import Connection
from typing import Any

import numpy as np
from sqlalchemy import Engine

from db.queue import HeartbeatResult, Lease, MetricBatch, write_batch
from worker.config.sink import EpisodeRecord, EvaluatedEpisodeRecord, EvaluationRecord

# Worker -> child.
STOP = "stop"

MAX_LOG_LINE_CHARS = 2000
MAX_PENDING_RECORDS = 500  # flush at once beyond this many buffered records


# --- messages, child -> worker (pickled over the pipe; one frozen dataclass per kind) --------


@dataclasses.dataclass(frozen=True)
class EpisodeMessage:
    """A finished training episode: the fields of its ``EpisodeRecord``."""

    record: dict[str, Any]


@dataclasses.dataclass(frozen=True)
class EvaluationMessage:
    """A periodic evaluation: its ``EvaluationRecord`` fields but the trace, and the trace."""

    record: dict[str, Any]
    trace: dict[str, np.ndarray] | None = None


@dataclasses.dataclass(frozen=True)
class ProgressMessage:
    fraction: float


@dataclasses.dataclass(frozen=True)
class LogMessage:
    line: str


@dataclasses.dataclass(frozen=True)
class RunResultMessage:
    """The run's result (``RunResult`` as plain data); the recorder keeps the one it accepted."""

    summary: dict[str, float]
    artifacts: dict[str, str]
    stopped_early: bool
    evaluation: dict[str, Any] | None = None  # RunResult.evaluation; None when it had none
    evaluation_episodes: list[dict[str, Any]] = dataclasses.field(default_factory=list)


@dataclasses.dataclass(frozen=True)
class ErrorMessage:
    """The run raised: the exception and its traceback, as text."""

    text: str


ChildMessage = (
    EpisodeMessage
    | EvaluationMessage
    | ProgressMessage
    | LogMessage
    | RunResultMessage
    | ErrorMessage
)


class PipeSink:
    """TrainingSink of a child process: forwards records to the worker over ``connection``."""

    def __init__(self, connection: Connection, stop_requested: threading.Event) -> None:
        self._connection = connection
        self._stop_requested = stop_requested
        self._send_lock = threading.Lock()

    def _send(self, message: ChildMessage) -> None:
        with self._send_lock:
            self._connection.send(message)

    def episode_finished(self, record: EpisodeRecord) -> None:
        self._send(EpisodeMessage(dataclasses.asdict(record)))

    def evaluation_finished(self, record: EvaluationRecord) -> None:
        fields = {
            f.name: getattr(record, f.name) for f in dataclasses.fields(record) if f.name != "trace"
        }
        trace = (
            None if record.trace is None else {k: np.asarray(v) for k, v in record.trace.items()}
        )
        self._send(EvaluationMessage(fields, trace))

    def progress(self, fraction: float) -> None:
        self._send(ProgressMessage(float(fraction)))

    def log(self, message: str) -> None:
        self._send(LogMessage(str(message)[:MAX_LOG_LINE_CHARS]))

    def should_stop(self) -> bool:
        return self._stop_requested.is_set()

    def send_result(
        self,
        summary: Mapping[str, float],
        artifacts: Mapping[str, str],
        stopped_early: bool,
        evaluation: Mapping[str, Any] | None = None,
        evaluation_episodes: Sequence[EvaluatedEpisodeRecord | Mapping[str, Any]] = (),
    ) -> None:
        """The run's result: summary, checkpoint files, the final evaluation and its episodes.

        ``evaluation`` (``RunResult.evaluation``) travels as plain JSON data, each episode as the
        dict of its ``EvaluatedEpisodeRecord`` fields.
        """
        self._send(
            RunResultMessage(
                {k: float(v) for k, v in summary.items()},
                dict(artifacts),
                bool(stopped_early),
                plain_json(evaluation) if evaluation else None,
                [plain_json(_episode_fields(episode)) for episode in evaluation_episodes],
            )
        )

    def send_error(self, message: str) -> None:
        self._send(ErrorMessage(message))


def _episode_fields(episode: EvaluatedEpisodeRecord | Mapping[str, Any]) -> dict[str, Any]:
    if isinstance(episode, EvaluatedEpisodeRecord):
        return dataclasses.asdict(episode)
    return dict(episode)


def plain_json(value: Any) -> Any:
    """``value`` with numpy scalars and arrays made Python numbers and lists, tuples lists."""
    if isinstance(value, Mapping):
        return {str(key): plain_json(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [plain_json(item) for item in value]
    if isinstance(value, np.ndarray):
        return plain_json(value.tolist())
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    return value


def first_non_finite(values: Mapping[str, Any]) -> str | None:
    """The name of the first float in ``values`` that is NaN or inf, else None."""
    for name, value in values.items():
        if isinstance(value, float | np.floating) and not math.isfinite(float(value)):
            return name
    return None


def first_non_finite_path(value: Any, path: str = "") -> str | None:
    """The dotted path of the first NaN or inf anywhere in nested JSON data, else None."""
    if isinstance(value, float | np.floating):
        return None if math.isfinite(float(value)) else path
    if isinstance(value, Mapping):
        items: Any = value.items()
    elif isinstance(value, list | tuple):
        items = enumerate(value)
    else:
        return None
    for key, item in items:
        found = first_non_finite_path(item, f"{path}.{key}" if path else str(key))
        if found is not None:
            return found
    return None


@dataclasses.dataclass(frozen=True)
class ChildReport:
    """What a recorder holds about its run once the process has exited (the outcome's input)."""

    failure: str | None = None  # NaN guard, malformed message, refused records, time limit
    records_refused: bool = False  # the database refused the pending records: drop them
    result: RunResultMessage | None = None  # the accepted result, if the child sent one
    child_error: str | None = None  # what the child reported it raised


class RunRecorder:
    """Buffers one attempt's records in the worker and writes them fenced, in batches.

    Its state changes only through its methods: ``add`` (a message from the child), ``fail``
    (the worker ends the run: time limit, a refused write), ``flush`` / ``take_batch`` /
    ``restore`` (the pending records); ``report`` is a snapshot for the outcome decision.
    """

    def __init__(self, engine: Engine, lease: Lease, lease_s: float) -> None:
        self.engine = engine
        self.lease = lease
        self.lease_s = lease_s
        self._pending = MetricBatch()
        self._failure: str | None = None
        self._records_refused = False
        self._result: RunResultMessage | None = None
        self._child_error: str | None = None
        self.episodes_reported = 0

    @property
    def pending(self) -> MetricBatch:
        """The records not written yet."""
        return self._pending

    @property
    def failure(self) -> str | None:
        """Why the run failed (set by the NaN guard, a malformed message or ``fail``)."""
        return self._failure

    @property
    def records_refused(self) -> bool:
        """True when the database refused the pending records (they are not written again)."""
        return self._records_refused

    @property
    def result(self) -> RunResultMessage | None:
        return self._result

    @property
    def child_error(self) -> str | None:
        return self._child_error

    def report(self) -> ChildReport:
        return ChildReport(self._failure, self._records_refused, self._result, self._child_error)

    def fail(self, reason: str, *, refuse_records: bool = False) -> None:
        """End the run as failed with ``reason`` (replacing an earlier one); with
        ``refuse_records`` the pending records are not written with the failure."""
        self._failure = reason
        if refuse_records:
            self._records_refused = True

    def add(self, message: object) -> None:
        """Take one message from the child; records after a failure are dropped."""
        if self._failure is not None:
            return
        match message:
            case EpisodeMessage():
                self._take_episode(message)
            case EvaluationMessage():
                self._take_evaluation(message)
            case ProgressMessage():
                fraction = float(message.fraction)
                if math.isfinite(fraction):
                    self._pending.progress = min(1.0, max(0.0, fraction))
            case LogMessage():
                self._pending.log_lines.append(str(message.line))
            case RunResultMessage():
                self._take_result(message)
            case ErrorMessage():
                self._child_error = str(message.text)
            case _:
                kind = type(message).__name__
                self._failure = f"unexpected message from the run process: {kind}"

    def _take_episode(self, message: EpisodeMessage) -> None:
        record = message.record
        self._guard(f"episode {record.get('episode')}", record)
        if self._failure is None:
            self._pending.episodes.append(record)
            self.episodes_reported += 1

    def _take_evaluation(self, message: EvaluationMessage) -> None:
        record, trace = message.record, message.trace
        self._guard(f"evaluation after episode {record.get('episode')}", record)
        if trace is not None and self._failure is None:
            for name, array in trace.items():
                values = np.asarray(array)
                if values.dtype.kind == "f" and not np.all(np.isfinite(values)):
                    episode = record.get("episode")
                    self._failure = (
                        f"NaN guard: trace of episode {episode}: {name} contains NaN or inf"
                    )
                    break
        if self._failure is None:
            self._pending.evaluations.append(record)
            if trace is not None:
                self._pending.traces.append((int(record["episode"]), trace))

    def _take_result(self, message: RunResultMessage) -> None:
        summary = dict(message.summary)
        evaluation = message.evaluation or None
        episodes = [dict(e) for e in message.evaluation_episodes]
        bad = first_non_finite(summary)
        if bad is not None:
            self._failure = f"NaN guard: summary {bad} is {summary[bad]}"
            return
        if evaluation is not None:
            where = first_non_finite_path(evaluation)
            if where is not None:
                self._failure = f"NaN guard: evaluation {where} is not finite"
                return
        for episode in episodes:
            bad = first_non_finite(episode)
            if bad is not None:
                name = f"{episode.get('model')}/{episode.get('set')}/{episode.get('index')}"
                self._failure = f"NaN guard: evaluated episode {name}: {bad} is {episode[bad]}"
                return
        self._result = RunResultMessage(
            summary,
            dict(message.artifacts),
            bool(message.stopped_early),
            dict(evaluation) if evaluation is not None else None,
            episodes,
        )

    def _guard(self, where: str, record: Mapping[str, Any]) -> None:
        bad = first_non_finite(record)
        if bad is not None:
            self._failure = f"NaN guard: {where}: {bad} is {record[bad]}"

    def has_pending(self) -> bool:
        return not self._pending.is_empty()

    def should_flush_now(self) -> bool:
        return len(self._pending) >= MAX_PENDING_RECORDS

    def take_batch(self) -> MetricBatch:
        """The pending records, to be written in one transaction (then nothing is pending)."""
        batch, self._pending = self._pending, MetricBatch()
        return batch

    def flush(self) -> HeartbeatResult:
        """Write what is pending and extend the lease; raises ``LeaseLost`` (nothing written).

        On a database error the batch is kept for the next try.
        """
        batch = self.take_batch()
        try:
            return write_batch(self.engine, self.lease, batch, lease_s=self.lease_s)
        except Exception:
            self.restore(batch)
            raise

    def restore(self, batch: MetricBatch) -> None:
        """Put a batch from ``take_batch`` that could not be written back, before newer records."""
        newer = self._pending
        batch.episodes.extend(newer.episodes)
        batch.evaluations.extend(newer.evaluations)
        batch.traces.extend(newer.traces)
        batch.log_lines.extend(newer.log_lines)
        if newer.progress is not None:
            batch.progress = newer.progress
        self._pending = batch

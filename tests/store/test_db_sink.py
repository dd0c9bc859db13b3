"""PipeSink (child side) and RunRecorder (worker side) in-process, over a real pipe, on SQLite."""

from __future__ import annotations

import math
import multiprocessing
import threading
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import Engine

from db import queries, queue
from db.engine import make_engine, read_session, upgrade_to_head
from worker.config import RunConfig
from worker.config.sink import EpisodeRecord, EvaluatedEpisodeRecord, EvaluationRecord
from worker.runner.db_sink import STOP, PipeSink, RunRecorder

pytestmark = pytest.mark.timeout(60)
LEASE_S = 30.0


@pytest.fixture
def sqlite_engine(tmp_path: Path) -> Iterator[Engine]:
    engine = make_engine(f"sqlite:///{tmp_path / 'sink.sqlite3'}")
    upgrade_to_head(engine)
    yield engine
    engine.dispose()


def claimed(engine: Engine) -> queue.Lease:
    queue.enqueue(engine, RunConfig(algorithm="always").model_dump(mode="json"))
    lease = queue.claim(engine, "w", lease_s=LEASE_S)
    assert lease is not None
    return lease


def evaluation(
    episode: int, trace: dict[str, np.ndarray] | None = None, **changes: float
) -> EvaluationRecord:
    values = {"eval_return": -1.0, "cost": 1.0, "A_f": 0.5, "E_mpc": 0.05, "mpc_time_s": 0.01}
    values.update(changes)
    return EvaluationRecord(episode=episode, env_step=5, mpc_solves=3, trace=trace, **values)


def relay(sink_calls: Callable[[PipeSink], None], recorder: RunRecorder) -> None:
    """Run ``sink_calls(sink)`` on a PipeSink and feed everything it sent into ``recorder``."""
    worker_end, child_end = multiprocessing.Pipe(duplex=True)
    stop = threading.Event()
    sink_calls(PipeSink(child_end, stop))
    child_end.close()
    while worker_end.poll(1):
        try:
            recorder.add(worker_end.recv())
        except EOFError:
            break


def test_records_travel_and_are_written_in_one_batch(sqlite_engine: Engine) -> None:
    lease = claimed(sqlite_engine)
    recorder = RunRecorder(sqlite_engine, lease, LEASE_S)
    trace = {"t": np.array([0.2, 0.4]), "a": np.array([1, 0], dtype=np.int8)}

    def report(sink: PipeSink) -> None:
        sink.episode_finished(EpisodeRecord(0, 2, -1.0, 0.5, 0.05, 2))
        sink.evaluation_finished(evaluation(0, trace))
        sink.progress(1.7)  # clamped to 1
        sink.log("x" * 5000)  # cut to a bounded line
        sink.send_result({"return": -1.0}, {}, False)

    relay(report, recorder)
    assert recorder.failure is None and recorder.result is not None
    assert recorder.pending.progress == 1.0
    recorder.flush()
    assert not recorder.has_pending()
    with read_session(sqlite_engine) as session:
        (row,) = queries.list_episodes(session, lease.run_id)
        assert (row.train_return, row.eval_cost, row.eval_mpc_solves) == (-1.0, 1.0, 3)
        stored = queries.get_trace(session, lease.run_id, 0)
        assert stored is not None and stored["a"].tolist() == [1, 0]
        run = queries.get_run(session, lease.run_id)
        assert run is not None and 0 < len(run.log) < 5000


@pytest.mark.parametrize(
    ("report", "message"),
    [
        (
            lambda s: s.episode_finished(EpisodeRecord(0, 2, -1.0, math.nan, 0.05, 2)),
            "episode 0: A_f is nan",
        ),
        (
            lambda s: s.evaluation_finished(evaluation(3, E_mpc=math.inf)),
            "evaluation after episode 3: E_mpc is inf",
        ),
        (
            lambda s: s.evaluation_finished(evaluation(1, {"l_y": np.array([0.0, math.nan])})),
            "trace of episode 1: l_y",
        ),
        (lambda s: s.send_result({"cost": -math.inf}, {}, False), "summary cost is -inf"),
    ],
)
def test_nan_guard_names_the_record_and_field(
    sqlite_engine: Engine, report: Callable[[PipeSink], None], message: str
) -> None:
    recorder = RunRecorder(sqlite_engine, claimed(sqlite_engine), LEASE_S)

    def then_more(sink: PipeSink) -> None:
        report(sink)
        sink.episode_finished(EpisodeRecord(7, 9, -1.0, 0.5, 0.05, 2))  # after the failure: dropped

    relay(then_more, recorder)
    assert recorder.failure is not None and message in recorder.failure
    assert recorder.pending.episodes == [] and recorder.result is None


def evaluated(index: int, **changes: float) -> EvaluatedEpisodeRecord:
    values = {"return_": -0.2, "cost": 0.2, "A_f": 0.5, "E_mpc": 0.06, "mpc_time_s": 0.3}
    values.update(changes)
    return EvaluatedEpisodeRecord(
        model="final", set="test", index=index, mpc_solves=50, length=100, outcome="ok", **values
    )


def test_the_result_carries_the_evaluation_and_its_episodes(sqlite_engine: Engine) -> None:
    lease = claimed(sqlite_engine)
    recorder = RunRecorder(sqlite_engine, lease, LEASE_S)
    evaluation = {
        "action_selection": "sample",
        "models": {"final": {"test": {"n": np.float64(2.0), "cost": np.float32(0.25)}}},
        "summary_sets": ("test",),
    }

    def report(sink: PipeSink) -> None:
        sink.send_result({"cost": 0.2}, {}, False, evaluation, [evaluated(0), evaluated(1)])

    relay(report, recorder)
    assert recorder.failure is None and recorder.result is not None
    assert recorder.result.evaluation == {
        "action_selection": "sample",
        "models": {"final": {"test": {"n": 2.0, "cost": 0.25}}},
        "summary_sets": ["test"],
    }
    assert type(recorder.result.evaluation["models"]["final"]["test"]["n"]) is float
    assert [e["index"] for e in recorder.result.evaluation_episodes] == [0, 1]
    assert recorder.result.evaluation_episodes[0]["return_"] == -0.2
    queue.complete(
        sqlite_engine,
        lease,
        recorder.result.summary,
        evaluation=recorder.result.evaluation,
        evaluation_episodes=recorder.result.evaluation_episodes,
    )
    with read_session(sqlite_engine) as session:
        assert len(queries.list_evaluation_episodes(session, lease.run_id)) == 2


def test_a_result_without_evaluation_has_none(sqlite_engine: Engine) -> None:
    recorder = RunRecorder(sqlite_engine, claimed(sqlite_engine), LEASE_S)
    relay(lambda s: s.send_result({"cost": 0.2}, {}, False, {}, []), recorder)
    assert recorder.result is not None and recorder.result.evaluation is None
    assert recorder.result.evaluation_episodes == []


@pytest.mark.parametrize(
    ("evaluation", "episodes", "message"),
    [
        (
            {"models": {"final": {"test": {"cost_median": math.nan}}}},
            [],
            "evaluation models.final.test.cost_median is not finite",
        ),
        ({"quartiles": [0.1, math.inf]}, [], "evaluation quartiles.1 is not finite"),
        (None, [evaluated(0), evaluated(3, E_mpc=math.nan)], "final/test/3: E_mpc is nan"),
    ],
)
def test_nan_guard_covers_the_evaluation(
    sqlite_engine: Engine, evaluation: dict | None, episodes: list, message: str
) -> None:
    recorder = RunRecorder(sqlite_engine, claimed(sqlite_engine), LEASE_S)
    relay(lambda s: s.send_result({"cost": 0.2}, {}, False, evaluation, episodes), recorder)
    assert recorder.failure is not None and message in recorder.failure
    assert recorder.result is None


def test_a_rejected_write_keeps_the_records(sqlite_engine: Engine) -> None:
    lease = claimed(sqlite_engine)
    recorder = RunRecorder(sqlite_engine, lease, LEASE_S)
    relay(lambda s: s.episode_finished(EpisodeRecord(0, 2, -1.0, 0.5, 0.05, 2)), recorder)
    queue.fail(sqlite_engine, lease, "taken away")  # the lease is gone now
    with pytest.raises(queue.LeaseLost):
        recorder.flush()
    assert len(recorder.pending.episodes) == 1  # nothing written, nothing lost from the buffer


def test_stop_command_reaches_should_stop() -> None:
    worker_end, child_end = multiprocessing.Pipe(duplex=True)
    stop = threading.Event()
    sink = PipeSink(child_end, stop)

    def watch() -> None:
        if child_end.recv() == STOP:
            stop.set()

    watcher = threading.Thread(target=watch)
    watcher.start()
    assert not sink.should_stop()
    worker_end.send(STOP)
    watcher.join(5)
    assert sink.should_stop()

"""Reliability of ``empc worker`` with real processes on SQLite and PostgreSQL (loopback only).

The runs execute the test double ``tests.store.doubles:scripted`` (sleeps, crashes, hangs, NaNs on
demand); ``test_end_to_end.py`` runs the real baseline.
"""

from __future__ import annotations

import collections
import math
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
from pydantic import ValidationError
from sqlalchemy import Engine, select

from db import queue
from db.engine import read_session
from db.models import Artifact, EpisodeMetric, Run, RunStatus
from tests.store import doubles
from tests.store.conftest import (
    FINISHED,
    WorkerPool,
    all_finished,
    current_episodes,
    enqueue_scripted,
    episode_rows,
    executions,
    run_row,
    statuses,
    wait_until,
)
from worker.config import RunConfig


def process_gone(pid: int) -> bool:
    """True once ``pid`` no longer runs (a zombie waiting to be reaped counts as gone)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return True
    return state in {"Z", "X"}


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_four_workers_drain_200_jobs_each_exactly_once(engine: Engine, workers: WorkerPool) -> None:
    # A long lease here: this test is about claiming, and a starved worker on a busy machine must
    # not look dead (the lease-expiry path has its own tests).
    workers.extra_env["EMPC_WORKER_LEASE_S"] = "30"
    run_ids = [enqueue_scripted(engine, identity=i) for i in range(200)]
    started = time.monotonic()
    processes = [workers.start(concurrency=1, exit_when_idle=True) for _ in range(4)]
    wait_until(lambda: all_finished(engine, run_ids), 150, "200 runs to finish")
    drained_s = time.monotonic() - started
    for process in processes:
        assert process.wait(30) == 0, workers.log_text(process)
    assert set(statuses(engine, run_ids).values()) == {"succeeded"}
    counts = collections.Counter(run_id for run_id, _, _ in executions(workers))
    assert sorted(counts) == sorted(run_ids)
    assert set(counts.values()) == {1}, [r for r, n in counts.items() if n != 1]
    with read_session(engine) as session:
        runs = session.execute(select(Run).where(Run.id.in_(run_ids))).scalars().all()
        per_worker = collections.Counter(run.worker_id for run in runs)
        assert {run.attempt for run in runs} == {1}
        assert all(run.environment and run.environment["git_commit"] for run in runs)
    assert len(per_worker) >= 2, per_worker
    print(f"drained 200 runs in {drained_s:.1f} s; per worker {dict(per_worker)}")


@pytest.mark.slow
@pytest.mark.timeout(200)
def test_kill_9_worker_mid_run_requeues_and_finishes_without_duplicates(
    engine: Engine, workers: WorkerPool
) -> None:
    alive = [workers.start(), workers.start()]
    for trial in range(10):
        kill_owner_mid_run_and_check_recovery(engine, workers, alive, trial)


def kill_owner_mid_run_and_check_recovery(
    engine: Engine, workers: WorkerPool, alive: list[subprocess.Popen[bytes]], trial: int
) -> None:
    episodes = 6
    run_id = enqueue_scripted(engine, identity=trial, episodes=episodes, episode_s=0.08)
    wait_until(lambda: len(current_episodes(engine, run_id)) >= 2, 30, f"trial {trial}: 2 episodes")
    first = run_row(engine, run_id)
    assert first.status == "running" and first.worker_id
    victim = workers.process_of(first.worker_id)
    child_pid = next(
        pid
        for rid, attempt, pid in executions(workers)
        if rid == run_id and attempt == first.attempt
    )
    victim.send_signal(signal.SIGKILL)
    victim.wait(10)
    alive.remove(victim)
    # The orphaned run process notices that its worker is gone and exits by itself.
    wait_until(
        lambda: process_gone(child_pid),
        10,
        f"trial {trial}: orphaned run process {child_pid} to exit",
    )
    alive.append(workers.start())
    wait_until(
        lambda: run_row(engine, run_id).status in FINISHED, 30, f"trial {trial}: run to finish"
    )
    final = run_row(engine, run_id)
    assert final.status == "succeeded", final.error
    assert final.attempt > first.attempt
    assert current_episodes(engine, run_id) == list(range(episodes))
    rows = episode_rows(engine, run_id)
    assert len(rows) == len(set(rows))  # unique (attempt, episode)
    assert sorted(e for a, e in rows if a == final.attempt) == list(range(episodes))
    assert all(a < final.attempt for a, e in rows if a != final.attempt)


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_sigstopped_worker_past_its_lease_is_fenced_out(
    engine: Engine, workers: WorkerPool
) -> None:
    stale = workers.start()
    run_id = enqueue_scripted(engine, episodes=20, episode_s=0.1)
    wait_until(
        lambda: len(current_episodes(engine, run_id)) >= 2, 30, "the first worker's episodes"
    )
    assert run_row(engine, run_id).worker_id == workers.worker_id(stale)
    # The worker only: its run process keeps reporting into the pipe.
    stale.send_signal(signal.SIGSTOP)
    try:
        rows_at_stop = len(episode_rows(engine, run_id))
        fresh = workers.start()
        wait_until(
            lambda: run_row(engine, run_id).attempt >= 2, 30, "another worker to take the run"
        )
        wait_until(
            lambda: run_row(engine, run_id).status in FINISHED, 30, "the second attempt to finish"
        )
        assert len([r for r in episode_rows(engine, run_id) if r[0] == 1]) == rows_at_stop
    finally:
        stale.send_signal(signal.SIGCONT)
    wait_until(
        lambda: "lease lost" in workers.log_text(stale),
        15,
        "the stale worker to notice its lost lease",
    )
    final = run_row(engine, run_id)
    assert (final.status, final.worker_id) == ("succeeded", workers.worker_id(fresh))
    assert final.attempt >= 2
    assert final.return_ == -1.0
    attempt_one = [r for r in episode_rows(engine, run_id) if r[0] == 1]
    assert len(attempt_one) == rows_at_stop  # nothing the stale worker had buffered got in
    assert current_episodes(engine, run_id) == list(range(20))
    # The stale worker is still useful afterwards.
    next_id = enqueue_scripted(engine, identity=1)
    wait_until(lambda: run_row(engine, next_id).status == "succeeded", 30, "a later run")
    assert stale.poll() is None


@pytest.mark.timeout(120)
def test_cancel_queued_running_and_hanging_runs(engine: Engine, workers: WorkerPool) -> None:
    queued = enqueue_scripted(engine, identity=1)
    assert queue.cancel(engine, queued) == RunStatus.CANCELLED
    running = enqueue_scripted(engine, identity=2, episodes=1000, episode_s=0.02)
    hanging = enqueue_scripted(engine, doubles.HANG, identity=3, episodes=5)
    workers.start(concurrency=2)
    wait_until(lambda: len(current_episodes(engine, running)) >= 2, 30, "the long run to report")
    wait_until(lambda: len(current_episodes(engine, hanging)) >= 1, 30, "the hanging run to report")
    assert queue.cancel(engine, running) == RunStatus.RUNNING
    assert queue.cancel(engine, hanging) == RunStatus.RUNNING
    wait_until(
        lambda: run_row(engine, running).status == "cancelled",
        10,
        "the running run to be cancelled",
    )
    wait_until(
        lambda: run_row(engine, hanging).status == "cancelled", 15, "the hanging run to be killed"
    )
    assert run_row(engine, running).stopped_early  # it stopped itself at should_stop()
    assert "did not stop within its grace period" in workers.log_text(workers.processes[0])
    assert queued not in {run_id for run_id, _, _ in executions(workers)}
    after = enqueue_scripted(engine, identity=4)
    wait_until(
        lambda: run_row(engine, after).status == "succeeded", 30, "the next run after cancels"
    )


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_cancel_races_at_claim_time_leave_nothing_stuck(
    engine: Engine, workers: WorkerPool
) -> None:
    for _ in range(2):
        workers.start(concurrency=2)
    wait_until(
        lambda: "concurrency 2" in workers.log_text(workers.processes[-1]), 30, "workers to start"
    )
    cancelled_while_queued: set[int] = set()
    run_ids = []
    for identity in range(40):
        run_id = enqueue_scripted(engine, identity=identity, episodes=3, episode_s=0.01)
        run_ids.append(run_id)
        time.sleep(
            0.002 * (identity % 10)
        )  # vary the gap so cancels land before, at and after claims
        if queue.cancel(engine, run_id) == RunStatus.CANCELLED:
            cancelled_while_queued.add(run_id)
    wait_until(lambda: all_finished(engine, run_ids), 60, "every raced run to finish")
    final = statuses(engine, run_ids)
    assert set(final.values()) <= {"succeeded", "cancelled"}, final
    executed = {run_id for run_id, _, _ in executions(workers)}
    assert not cancelled_while_queued & executed  # cancelled while queued: never started
    print(
        f"{len(cancelled_while_queued)} cancelled while queued, "
        f"{len(executed & set(run_ids))} started"
    )


@pytest.mark.timeout(120)
def test_failing_runs_end_failed_with_readable_errors_and_the_worker_goes_on(
    engine: Engine, workers: WorkerPool
) -> None:
    expected = {
        doubles.RAISE: "RuntimeError: scripted failure: the MPC solver diverged",
        doubles.NAN_EPISODE: "NaN guard: episode 1: train_return is nan",
        doubles.NAN_SUMMARY: "NaN guard: summary E_mpc is inf",
        doubles.KILL_SELF: "died with signal SIGKILL before reporting a result",
        doubles.NAN_TRACE: "NaN guard: trace of episode 1: l_y contains NaN or inf",
        doubles.DUPLICATE_EPISODE: "could not store the run's records",
    }
    failing = {
        behaviour: enqueue_scripted(engine, behaviour, identity=i, episodes=3)
        for i, behaviour in enumerate(expected)
    }
    good = enqueue_scripted(engine, doubles.WRITE_ARTIFACT, identity=9, episodes=2)
    worker = workers.start(concurrency=1)
    run_ids = [*failing.values(), good]
    wait_until(lambda: all_finished(engine, run_ids), 60, "all runs to finish")
    for behaviour, run_id in failing.items():
        run = run_row(engine, run_id)
        assert run.status == "failed", (doubles.BEHAVIOURS[behaviour], run.status)
        assert expected[behaviour] in (run.error or ""), run.error
        assert run.summary is None
        assert run.attempt == 1  # deterministic failures are not retried
    with read_session(engine) as session:
        values = session.execute(select(EpisodeMetric)).scalars().all()
        for row in values:
            for name in (
                "train_return",
                "A_f",
                "E_mpc",
                "eval_return",
                "eval_cost",
                "eval_A_f",
                "eval_E_mpc",
            ):
                value = getattr(row, name)
                assert value is None or math.isfinite(value), (row.run_id, name, value)
        assert current_episodes(engine, failing[doubles.NAN_EPISODE]) == [
            0
        ]  # the good episode before
        (artifact,) = (
            session.execute(select(Artifact).where(Artifact.run_id == good)).scalars().all()
        )
    run = run_row(engine, good)
    assert run.status == "succeeded" and run.summary is not None
    assert artifact.kind == "final" and artifact.size_bytes == len(b"checkpoint-bytes")
    import hashlib

    assert artifact.sha256 == hashlib.sha256(b"checkpoint-bytes").hexdigest()
    assert (workers.data_dir / artifact.path).read_bytes() == b"checkpoint-bytes"
    assert worker.poll() is None  # the worker survived all of it


@pytest.mark.timeout(90)
def test_a_run_past_its_time_limit_fails_and_the_worker_goes_on(
    engine: Engine, workers: WorkerPool
) -> None:
    # The hanging run heartbeats through its worker forever; only the time limit ends it.
    own_limit = enqueue_scripted(engine, doubles.HANG, identity=1, episodes=3, max_wall_time_s=2.0)
    worker_limit = enqueue_scripted(engine, doubles.HANG, identity=2, episodes=3)
    quick = enqueue_scripted(engine, identity=3, max_wall_time_s=60.0)
    worker = workers.start(concurrency=1, env={"EMPC_WORKER_RUN_TIME_LIMIT_S": "3"})
    run_ids = [own_limit, worker_limit, quick]
    wait_until(lambda: all_finished(engine, run_ids), 60, "the time limits to end the runs")
    for run_id, limit in ((own_limit, "2"), (worker_limit, "3")):
        run = run_row(engine, run_id)
        assert run.status == "failed" and run.attempt == 1, (run_id, run.status, run.attempt)
        assert f"time limit: the run was still going after {limit} s" in (run.error or "")
        assert current_episodes(engine, run_id) == [0], "what it reported before is kept"
    assert run_row(engine, quick).status == "succeeded"
    assert worker.poll() is None
    with pytest.raises(ValidationError, match="max_wall_time_s"):
        RunConfig(algorithm="always", max_wall_time_s=0)


@pytest.mark.timeout(60)
def test_sigterm_requeues_unfinished_runs_after_the_grace_period(
    engine: Engine, workers: WorkerPool
) -> None:
    polite = enqueue_scripted(engine, identity=1, episodes=1000, episode_s=0.02)
    stubborn = enqueue_scripted(engine, doubles.HANG, identity=2, episodes=5)
    worker = workers.start(concurrency=2)
    wait_until(
        lambda: statuses(engine, [polite, stubborn]) == {polite: "running", stubborn: "running"},
        30,
        "both runs to start",
    )
    wait_until(lambda: current_episodes(engine, stubborn), 30, "the hanging run to report")
    pids = [pid for _, _, pid in executions(workers)]
    worker.send_signal(signal.SIGTERM)
    assert worker.wait(15) == 0, workers.log_text(worker)
    assert "did not stop within its grace period" in workers.log_text(worker)  # the hanging one
    for run_id in (polite, stubborn):
        run = run_row(engine, run_id)
        assert (run.status, run.worker_id, run.max_attempts) == ("queued", None, 4), run_id
        assert "worker shut down" in run.log
    wait_until(lambda: all(process_gone(pid) for pid in pids), 10, f"run processes {pids} to exit")
    # A new worker picks them up again as attempt 2.
    workers.start(concurrency=2)
    wait_until(
        lambda: run_row(engine, polite).attempt == 2, 30, "the requeued run to be claimed again"
    )
    assert queue.cancel(engine, polite) in (RunStatus.RUNNING, RunStatus.CANCELLED)
    assert queue.cancel(engine, stubborn) in (RunStatus.RUNNING, RunStatus.CANCELLED)


def test_worker_rejects_bad_concurrency(tmp_path: Path) -> None:
    import subprocess
    import sys

    result = subprocess.run(
        [sys.executable, "-m", "worker.cli", "worker", "--concurrency", "0"],
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, "EMPC_DATA_DIR": str(tmp_path)},
    )
    assert result.returncode == 2 and "--concurrency" in result.stderr

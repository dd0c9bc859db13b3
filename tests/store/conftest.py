"""Fixtures of the store and worker tests: a database of each kind, and real worker processes.

``db_url`` is parametrised over SQLite (a file in the test's tmp dir) and PostgreSQL (a fresh
database in a throwaway cluster started once per session by ``tests.pg_cluster``). PostgreSQL
tests skip only when the server binaries are missing and ``CI`` is unset; under CI they fail.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from sqlalchemy import Engine, select

from db import queries, queue
from db.engine import make_engine, read_session, upgrade_to_head
from db.models import EpisodeMetric, Run
from tests.pg_cluster import PostgresUnavailable, create_database, start_postgres
from tests.store import doubles
from worker.config import RunConfig

ROOT = Path(__file__).resolve().parents[2]
TEST_RUN_FUNCTION = "tests.store.doubles:scripted"
_database_numbers = itertools.count()

# Short timings so that lease expiry, sweeps and grace periods happen within a second or two.
FAST_WORKER_ENV = {
    "EMPC_WORKER_LEASE_S": "1.5",
    "EMPC_WORKER_HEARTBEAT_INTERVAL_S": "0.2",
    "EMPC_WORKER_FLUSH_INTERVAL_S": "0.1",
    "EMPC_WORKER_POLL_INTERVAL_S": "0.05",
    "EMPC_WORKER_SWEEP_INTERVAL_S": "0.25",
    "EMPC_WORKER_SHUTDOWN_GRACE_S": "1.0",
    "EMPC_WORKER_CANCEL_GRACE_S": "1.0",
    "EMPC_WORKER_PRELOAD_MODULES": '["worker.runner.training"]',
}


@pytest.fixture(scope="session")
def postgres_cluster() -> Iterator[str]:
    try:
        url, stop = start_postgres()
    except PostgresUnavailable as missing:
        if os.environ.get("CI"):
            pytest.fail(f"CI is set but PostgreSQL is not installed: {missing}")
        pytest.skip(
            f"PostgreSQL server binaries not installed ({missing}); install postgresql to run"
        )
    try:
        yield url
    finally:
        stop()


@pytest.fixture(params=["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)])
def db_url(request: pytest.FixtureRequest, tmp_path: Path) -> str:
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'empc.sqlite3'}"
    cluster_url = request.getfixturevalue("postgres_cluster")
    return create_database(cluster_url, f"test_{os.getpid()}_{next(_database_numbers)}")


@pytest.fixture
def engine(db_url: str) -> Iterator[Engine]:
    engine = make_engine(db_url)
    upgrade_to_head(engine)
    try:
        yield engine
    finally:
        engine.dispose()


@dataclass
class WorkerPool:
    """Real ``empc worker`` processes (each its own session, killed as a group at teardown)."""

    db_url: str
    data_dir: Path
    log_dir: Path
    execution_log: Path
    extra_env: dict[str, str] = field(default_factory=dict)
    processes: list[subprocess.Popen[bytes]] = field(default_factory=list)

    def start(
        self,
        concurrency: int = 1,
        *,
        env: dict[str, str] | None = None,
        exit_when_idle: bool = False,
        args: Sequence[str] = (),
    ) -> subprocess.Popen[bytes]:
        number = len(self.processes)
        environment = {
            **os.environ,
            "EMPC_DATABASE_URL": self.db_url,
            "EMPC_DATA_DIR": str(self.data_dir),
            "EMPC_TEST_RUN_FUNCTION": TEST_RUN_FUNCTION,
            "EMPC_TEST_EXECUTION_LOG": str(self.execution_log),
            "PYTHONPATH": str(ROOT),
            **FAST_WORKER_ENV,
            **self.extra_env,
            **(env or {}),
        }
        command = [
            sys.executable,
            "-m",
            "worker.cli",
            "worker",
            "--concurrency",
            str(concurrency),
            "--worker-id",
            f"test-worker-{number}",
        ]
        if exit_when_idle:
            command.append("--exit-when-idle")
        command.extend(args)
        log = open(self.log_dir / f"worker-{number}.log", "wb")  # noqa: SIM115 (lives with the process)
        process = subprocess.Popen(
            command,
            cwd=ROOT,
            env=environment,
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        self.processes.append(process)
        return process

    def log_text(self, process: subprocess.Popen[bytes]) -> str:
        return (self.log_dir / f"worker-{self.processes.index(process)}.log").read_text(
            errors="replace"
        )

    def worker_id(self, process: subprocess.Popen[bytes]) -> str:
        return f"test-worker-{self.processes.index(process)}"

    def process_of(self, worker_id: str) -> subprocess.Popen[bytes]:
        return self.processes[int(worker_id.rsplit("-", 1)[1])]

    def stop_all(self) -> None:
        for process in self.processes:
            if process.poll() is None:
                _signal_group(process, signal.SIGCONT)
                process.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + 10
        for process in self.processes:
            with contextlib.suppress(subprocess.TimeoutExpired):
                process.wait(max(0.1, deadline - time.monotonic()))
            _signal_group(process, signal.SIGKILL)  # forkserver and run children too
            if process.poll() is None:
                process.wait(5)


def _signal_group(process: subprocess.Popen[bytes], signum: int) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):  # already gone
        os.killpg(process.pid, signum)


@pytest.fixture
def workers(db_url: str, engine: Engine, tmp_path: Path) -> Iterator[WorkerPool]:
    (tmp_path / "logs").mkdir()
    pool = WorkerPool(db_url, tmp_path / "data", tmp_path / "logs", tmp_path / "executions.txt")
    try:
        yield pool
    finally:
        pool.stop_all()


def wait_until(
    condition: Callable[[], object], timeout_s: float, what: str, interval_s: float = 0.05
) -> object:
    """Poll ``condition`` until truthy; fail the test naming ``what`` after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {timeout_s:.0f} s waiting for {what}")
        time.sleep(interval_s)


def run_row(engine: Engine, run_id: int) -> Run:
    with read_session(engine) as session:
        run = session.get(Run, run_id)
        assert run is not None
        return run


def executions(pool: WorkerPool) -> list[tuple[int, int, int]]:
    """(run id, attempt, pid) of every execution the test double recorded."""
    if not pool.execution_log.exists():
        return []
    rows = []
    for line in pool.execution_log.read_text().splitlines():
        run_id, attempt, pid = line.split()
        rows.append((int(run_id), int(attempt), int(pid)))
    return rows


# --- runs of the scripted test double (tests.store.doubles) and what became of them ---------

FINISHED = {"succeeded", "failed", "cancelled"}


def enqueue_scripted(
    engine: Engine,
    behaviour: int = doubles.OK,
    *,
    identity: int = 0,
    episodes: int = 1,
    episode_s: float = 0.001,
    max_attempts: int = 3,
    **config_fields: object,
) -> int:
    config = RunConfig(
        algorithm="always",
        seed=doubles.seed_for(behaviour, identity),
        eval_episodes=episodes,
        scenario={"episode_duration_s": episode_s * 100},
        **config_fields,
    )
    return queue.enqueue(
        engine,
        config.model_dump(mode="json"),
        name=doubles.BEHAVIOURS[behaviour],
        max_attempts=max_attempts,
    )


def statuses(engine: Engine, run_ids: list[int]) -> dict[int, str]:
    with read_session(engine) as session:
        rows = session.execute(select(Run.id, Run.status).where(Run.id.in_(run_ids))).all()
    return {row.id: row.status for row in rows}


def all_finished(engine: Engine, run_ids: list[int]) -> bool:
    return set(statuses(engine, run_ids).values()) <= FINISHED


def episode_rows(engine: Engine, run_id: int) -> list[tuple[int, int]]:
    with read_session(engine) as session:
        rows = session.execute(
            select(EpisodeMetric.attempt, EpisodeMetric.episode).where(
                EpisodeMetric.run_id == run_id
            )
        ).all()
    return [(row.attempt, row.episode) for row in rows]


def current_episodes(engine: Engine, run_id: int) -> list[int]:
    with read_session(engine) as session:
        return [m.episode for m in queries.list_episodes(session, run_id)]

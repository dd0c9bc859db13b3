"""``empc worker --executor ray`` on a local two-node Ray cluster (loopback only).

The cluster (``ray.cluster_utils.Cluster``): a head node without CPUs and two worker nodes of one
CPU each, so every run is a task on one of the two nodes and a node can be removed under a run.
``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0`` makes Ray advertise 127.0.0.1, never the machine's
external interface. The runs execute the test double ``tests.store.doubles:scripted``; the
dispatcher is a real ``empc worker`` process (``WorkerPool``), its tasks write to the database
themselves.
"""

from __future__ import annotations

import collections
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from ray.cluster_utils import Cluster
from sqlalchemy import Engine, select

from db import queue
from db.engine import read_session
from db.models import Run
from tests.store.conftest import (
    FAST_WORKER_ENV,
    FINISHED,
    ROOT,
    TEST_RUN_FUNCTION,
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

LOOPBACK = "127.0.0.1"
RAY_LOOPBACK_ENV = {"RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0"}
pytestmark = [pytest.mark.slow]
# The drain runs on both databases; the other cases are about Ray, not the database.
SQLITE_ONLY = pytest.mark.parametrize("db_url", ["sqlite"], indirect=True)


@pytest.fixture(scope="module")
def ray_cluster() -> Iterator[Cluster]:
    saved = {name: os.environ.get(name) for name in RAY_LOOPBACK_ENV}
    os.environ.update(RAY_LOOPBACK_ENV)
    cluster = Cluster(
        initialize_head=True,
        head_node_args={"num_cpus": 0, "include_dashboard": False, "node_ip_address": LOOPBACK},
    )
    for _ in range(2):
        cluster.add_node(num_cpus=1, node_ip_address=LOOPBACK)
    cluster.wait_for_nodes()
    try:
        yield cluster
    finally:
        cluster.shutdown()
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


@pytest.fixture
def cluster(ray_cluster: Cluster) -> Iterator[Cluster]:
    """The module's cluster, with two CPU nodes again after each test (a test may remove one)."""
    yield ray_cluster
    while len(ray_cluster.worker_nodes) < 2:
        ray_cluster.add_node(num_cpus=1, node_ip_address=LOOPBACK)
    ray_cluster.wait_for_nodes()


def start_dispatcher(
    workers: WorkerPool,
    cluster: Cluster,
    *,
    exit_when_idle: bool = False,
    env: dict[str, str] | None = None,
) -> Any:
    return workers.start(
        env={**RAY_LOOPBACK_ENV, "EMPC_WORKER_LEASE_S": "4", **(env or {})},
        exit_when_idle=exit_when_idle,
        args=["--executor", "ray", "--ray-address", cluster.address, "--max-concurrent", "2"],
    )


def placements(engine: Engine, run_id: int) -> list[dict[str, Any]]:
    environment = run_row(engine, run_id).environment or {}
    return list(environment.get("placements") or [])


def placement_of_attempt(engine: Engine, run_id: int, attempt: int) -> dict[str, Any] | None:
    return next((p for p in placements(engine, run_id) if p["attempt"] == attempt), None)


def worker_node_with_id(cluster: Cluster, node_id: str) -> Any:
    return next(node for node in cluster.worker_nodes if node.node_id == node_id)


def assert_finished_on_attempt_2_without_duplicates(
    engine: Engine, run_id: int, episodes: int
) -> None:
    """The run succeeded on its second attempt with every episode once, all of that attempt."""
    final = run_row(engine, run_id)
    assert final.status == "succeeded", final.error
    assert final.attempt == 2
    assert "its Ray task was lost" in (final.log or "")
    assert current_episodes(engine, run_id) == list(range(episodes))
    rows = episode_rows(engine, run_id)
    assert len(rows) == len(set(rows))  # unique (attempt, episode)
    assert sorted(e for a, e in rows if a == 2) == list(range(episodes))


@pytest.mark.timeout(240)
def test_eight_runs_drained_exactly_once_on_both_nodes(
    engine: Engine, workers: WorkerPool, cluster: Cluster
) -> None:
    run_ids = [enqueue_scripted(engine, identity=i, episodes=3, episode_s=0.25) for i in range(8)]
    dispatcher = start_dispatcher(workers, cluster, exit_when_idle=True)
    wait_until(lambda: all_finished(engine, run_ids), 180, "8 runs to finish on Ray")
    assert dispatcher.wait(60) == 0, workers.log_text(dispatcher)
    assert set(statuses(engine, run_ids).values()) == {"succeeded"}
    counts = collections.Counter(run_id for run_id, _, _ in executions(workers))
    assert sorted(counts) == sorted(run_ids)
    assert set(counts.values()) == {1}, counts
    node_ids = {node.node_id for node in cluster.worker_nodes}
    used: collections.Counter[str] = collections.Counter()
    for run_id in run_ids:
        run = run_row(engine, run_id)
        assert run.attempt == 1 and run.environment is not None
        assert current_episodes(engine, run_id) == [0, 1, 2]
        placement = run.environment["placement"]
        assert placement["executor"] == "ray"
        assert placement["attempt"] == 1
        assert placement["node_address"] == LOOPBACK
        assert placement["node_id"] in node_ids
        assert run.environment["placements"] == [placement]
        assert run.environment["git_commit"]  # the node's software, as a local worker records
        used[placement["node_id"]] += 1
    assert set(used) == node_ids, used  # both nodes took runs


def lose_attempt_1_then_finish(
    engine: Engine,
    workers: WorkerPool,
    cluster: Cluster,
    lose: Callable[[dict[str, Any]], object],
    *,
    episodes: int,
    episode_s: float,
) -> tuple[int, dict[str, Any]]:
    """Run a scripted run on the cluster, ``lose`` its first attempt's task (given where it
    runs) after 2 episodes, and check it finishes on attempt 2 without duplicated episodes;
    the run's id and its first placement."""
    run_id = enqueue_scripted(engine, episodes=episodes, episode_s=episode_s)
    start_dispatcher(workers, cluster)
    wait_until(lambda: len(current_episodes(engine, run_id)) >= 2, 90, "2 episodes on Ray")
    first = placement_of_attempt(engine, run_id, 1)
    assert first is not None
    lose(first)
    wait_until(lambda: run_row(engine, run_id).status in FINISHED, 150, "the run to finish")
    assert_finished_on_attempt_2_without_duplicates(engine, run_id, episodes)
    return run_id, first


@SQLITE_ONLY
@pytest.mark.timeout(240)
def test_a_node_removed_mid_run_hands_the_run_back_and_it_finishes_on_the_other(
    engine: Engine, workers: WorkerPool, cluster: Cluster
) -> None:
    run_id, first = lose_attempt_1_then_finish(
        engine,
        workers,
        cluster,
        lambda first: cluster.remove_node(worker_node_with_id(cluster, first["node_id"])),
        episodes=12,
        episode_s=0.5,
    )
    second = placement_of_attempt(engine, run_id, 2)
    assert second is not None and second["node_id"] != first["node_id"]
    assert [p["attempt"] for p in placements(engine, run_id)] == [1, 2]
    assert "its Ray task was lost (NodeDiedError" in (run_row(engine, run_id).log or "")


@SQLITE_ONLY
@pytest.mark.timeout(240)
def test_cancel_of_a_running_run_stops_its_task_and_the_dispatcher_goes_on(
    engine: Engine, workers: WorkerPool, cluster: Cluster
) -> None:
    long_run = enqueue_scripted(engine, episodes=200, episode_s=0.5)
    dispatcher = start_dispatcher(workers, cluster)
    wait_until(lambda: len(current_episodes(engine, long_run)) >= 2, 90, "2 episodes on Ray")
    cancelled_at = time.monotonic()
    queue.cancel(engine, long_run)
    wait_until(lambda: run_row(engine, long_run).status in FINISHED, 60, "the cancel")
    stopped_s = time.monotonic() - cancelled_at
    run = run_row(engine, long_run)
    assert run.status == "cancelled"
    assert run.attempt == 1
    assert len(current_episodes(engine, long_run)) < 200
    assert "ray.cancel" in workers.log_text(dispatcher)
    # The task stopped: no more episodes arrive.
    written = len(episode_rows(engine, long_run))
    time.sleep(2)
    assert len(episode_rows(engine, long_run)) == written
    next_run = enqueue_scripted(engine, identity=1, episodes=2, episode_s=0.1)
    wait_until(lambda: run_row(engine, next_run).status in FINISHED, 90, "the next run")
    assert run_row(engine, next_run).status == "succeeded"
    print(f"cancelled run stopped {stopped_s:.1f} s after the request")


@SQLITE_ONLY
@pytest.mark.timeout(300)
def test_a_dispatcher_killed_with_9_has_its_runs_requeued_after_the_lease_and_finished(
    engine: Engine, workers: WorkerPool, cluster: Cluster
) -> None:
    episodes = 8
    run_ids = [
        enqueue_scripted(engine, identity=i, episodes=episodes, episode_s=0.5) for i in range(2)
    ]
    first = start_dispatcher(workers, cluster)
    wait_until(
        lambda: all(len(current_episodes(engine, r)) >= 1 for r in run_ids),
        90,
        "both runs running on Ray",
    )
    first.send_signal(signal.SIGKILL)
    first.wait(10)
    killed_at = time.monotonic()
    # Ray ends the tasks of a driver that went away, so nothing heartbeats the runs any more:
    # the second dispatcher's sweep requeues them once their lease expired, and runs them.
    start_dispatcher(workers, cluster)
    wait_until(lambda: all_finished(engine, run_ids), 150, "the runs to finish")
    finished_s = time.monotonic() - killed_at
    for run_id in run_ids:
        run = run_row(engine, run_id)
        assert run.status == "succeeded", run.error
        assert run.attempt == 2
        assert "expired; requeued" in (run.log or "")
        assert current_episodes(engine, run_id) == list(range(episodes))
        rows = episode_rows(engine, run_id)
        assert len(rows) == len(set(rows))
    print(f"both runs finished {finished_s:.1f} s after the kill")


@SQLITE_ONLY
@pytest.mark.timeout(180)
def test_a_task_that_raises_fails_its_run_with_the_task_error(
    engine: Engine, workers: WorkerPool, cluster: Cluster
) -> None:
    run_id = enqueue_scripted(engine)
    start_dispatcher(
        workers,
        cluster,
        exit_when_idle=True,
        env={"EMPC_TEST_RUN_FUNCTION": "tests.store.no_such_double:train"},
    )
    wait_until(lambda: run_row(engine, run_id).status in FINISHED, 120, "the run to fail")
    run = run_row(engine, run_id)
    assert run.status == "failed"
    assert "the run's Ray task raised" in (run.error or "")
    assert "no module 'tests.store.no_such_double'" in (run.error or "")
    assert not executions(workers)


def test_every_ray_server_listens_on_loopback_only(cluster: Cluster) -> None:
    listening = listening_addresses(descendants(os.getpid()))
    assert listening, "no listening socket of the cluster found"
    outside = sorted(a for a in listening if a not in LOOPBACK_ADDRESSES)
    assert not outside, outside


LOOPBACK_ADDRESSES = {
    LOOPBACK,
    "0000000000000000FFFF00000100007F",
    "00000000000000000000000001000000",
}
LISTEN = "0A"


def descendants(root: int) -> set[int]:
    """``root`` and every process below it (the cluster's GCS, raylets and Ray workers)."""
    parents: dict[int, int] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = open(f"/proc/{entry}/stat").read()  # noqa: SIM115 (one read)
            except OSError:
                continue
            parents[int(entry)] = int(stat.rsplit(")", 1)[1].split()[1])
    found, frontier = {root}, [root]
    while frontier:
        parent = frontier.pop()
        for pid, ppid in parents.items():
            if ppid == parent and pid not in found:
                found.add(pid)
                frontier.append(pid)
    return found


def listening_addresses(pids: set[int]) -> set[str]:
    """Local addresses of the TCP sockets that ``pids`` listen on (IPv4 dotted, IPv6 as hex)."""
    inodes: set[str] = set()
    for pid in pids:
        try:
            for fd in os.listdir(f"/proc/{pid}/fd"):
                target = os.readlink(f"/proc/{pid}/fd/{fd}")
                if target.startswith("socket:["):
                    inodes.add(target[8:-1])
        except OSError:
            continue
    addresses: set[str] = set()
    for table, is_v6 in (("/proc/net/tcp", False), ("/proc/net/tcp6", True)):
        with open(table) as rows:
            next(rows)
            for line in rows:
                fields = line.split()
                if fields[3] != LISTEN or fields[9] not in inodes:
                    continue
                hex_ip = fields[1].split(":")[0]
                if is_v6:
                    addresses.add(hex_ip)
                else:
                    addresses.add(".".join(str(int(hex_ip[i : i + 2], 16)) for i in (6, 4, 2, 0)))
    return addresses


@SQLITE_ONLY
def test_the_executor_options_are_checked(workers: WorkerPool) -> None:
    for option in (["--ray-address", "127.0.0.1:1"], ["--cpus-per-run", "2"]):
        bad = workers.start(args=option)
        assert bad.wait(60) == 2
        assert "need --executor ray" in workers.log_text(bad)
    bad = workers.start(args=["--executor", "ray", "--max-concurrent", "0"])
    assert bad.wait(60) == 2
    assert "--max-concurrent must be >= 1" in workers.log_text(bad)


@SQLITE_ONLY
@pytest.mark.timeout(400)
def test_reproduce_runs_a_grid_on_the_cluster(
    engine: Engine, workers: WorkerPool, cluster: Cluster, db_url: str
) -> None:
    environment = {
        **os.environ,
        **RAY_LOOPBACK_ENV,
        **FAST_WORKER_ENV,
        "EMPC_WORKER_LEASE_S": "10",
        "EMPC_DATABASE_URL": db_url,
        "EMPC_DATA_DIR": str(workers.data_dir),
        "EMPC_TEST_RUN_FUNCTION": TEST_RUN_FUNCTION,
        "EMPC_TEST_EXECUTION_LOG": str(workers.execution_log),
        "EMPC_TEST_PAUSE_SCALE": "0",  # the grid's real episode lengths would only sleep
        "PYTHONPATH": str(ROOT),
    }
    command = [
        sys.executable,
        "-m",
        "worker.cli",
        "reproduce",
        "--grid",
        "robust",
        "--budget",
        "short",
        "--seeds",
        "1",
        "--executor",
        "ray",
        "--ray-address",
        cluster.address,
    ]
    started = time.monotonic()
    done = subprocess.run(
        command, cwd=ROOT, env=environment, capture_output=True, text=True, timeout=360
    )
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads(done.stdout.strip().splitlines()[-1])
    with read_session(engine) as session:
        runs = session.execute(select(Run).where(Run.sweep_id == summary["sweep_id"])).scalars()
        placed = [(run.environment or {})["placement"] for run in runs if run.status == "succeeded"]
    assert summary["failed"] == 0 and summary["runs"] == len(placed) > 0
    assert {p["executor"] for p in placed} == {"ray"}
    assert {p["node_id"] for p in placed} == {node.node_id for node in cluster.worker_nodes}
    print(
        f"{len(placed)} runs of the short robust grid on Ray in {time.monotonic() - started:.0f} s"
    )


@SQLITE_ONLY
def test_reproduce_checks_the_executor_options(db_url: str, tmp_path: Path) -> None:
    environment = {**os.environ, "EMPC_DATABASE_URL": db_url, "EMPC_DATA_DIR": str(tmp_path)}
    done = subprocess.run(
        [sys.executable, "-m", "worker.cli", "reproduce", "--ray-address", "127.0.0.1:1"],
        cwd=ROOT,
        env=environment,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2
    assert "--ray-address and --max-concurrent need --executor ray" in done.stderr


@SQLITE_ONLY
@pytest.mark.timeout(240)
def test_a_tasks_process_killed_like_an_oom_kill_hands_the_run_back(
    engine: Engine, workers: WorkerPool, cluster: Cluster
) -> None:
    lose_attempt_1_then_finish(
        engine,
        workers,
        cluster,
        # the Ray worker process running the task
        lambda first: os.kill(first["pid"], signal.SIGKILL),
        episodes=10,
        episode_s=0.4,
    )


@SQLITE_ONLY
@pytest.mark.timeout(180)
def test_sigterm_gives_the_runs_back_after_the_grace_period(
    engine: Engine, workers: WorkerPool, cluster: Cluster
) -> None:
    run_id = enqueue_scripted(engine, episodes=200, episode_s=0.5, max_attempts=1)
    dispatcher = start_dispatcher(workers, cluster)
    wait_until(lambda: len(current_episodes(engine, run_id)) >= 1, 90, "the run on Ray")
    dispatcher.send_signal(signal.SIGTERM)
    assert dispatcher.wait(60) == 0, workers.log_text(dispatcher)
    run = run_row(engine, run_id)
    # Released, not failed: a shutdown does not use up the run's only attempt.
    assert run.status == "queued", (run.status, run.error)
    assert run.max_attempts == 2
    assert "the Ray dispatcher shut down before the run finished" in (run.log or "")
    written = len(episode_rows(engine, run_id))
    time.sleep(2)
    assert len(episode_rows(engine, run_id)) == written  # its task is gone

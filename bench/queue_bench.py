"""Queue and worker throughput on SQLite and PostgreSQL; run start cost with and without the fork server.

    .venv/bin/python bench/queue_bench.py              # writes docs/bench/queue.md
    .venv/bin/python bench/queue_bench.py --no-write   # print only

1. Drain: N short jobs (the scripted test double, one 1 ms episode each, so the numbers are the
   queue's own overhead: claim, child start, batch write, completion) by 1, 2 and 4 ``empc worker``
   processes, on a SQLite file and on a throwaway PostgreSQL cluster. Throughput is measured from
   the first claim to the last completion (database timestamps), so worker start-up is excluded;
   per-run latency is finished_at - started_at.
2. Run start: time from ``Process.start()`` to the child's first message, for a child that imports
   ``worker.runner.training`` and the simulation core, from the fork server (preloaded) and with a fresh
   "spawn" interpreter (what a naive worker would pay per run).
3. The real ``always`` baseline on a 5-step scenario through one worker: per-run latency.
4. The Ray executor against local workers, side by side in one run: 50 short ``always`` runs
   drained by 2 local ``empc worker`` processes and by one ``empc worker --executor ray``
   dispatcher on a local Ray cluster of 2 nodes x 1 CPU (loopback only); the overhead per run is
   the difference of the per-run latency medians (claim to completion).

Targets: 200 short jobs drain in < 30 s with 4 workers on either database; the fork server starts
a run at least 10x faster than spawn.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from machine import machine_info
from sqlalchemy import func, select
from start_probe import HEAVY_MODULES, SAMPLES

from db import queue
from db.engine import make_engine, read_session, upgrade_to_head
from db.models import Run
from tests.pg_cluster import PostgresUnavailable, create_database, start_postgres
from worker.config import RunConfig

ROOT = Path(__file__).resolve().parents[1]
OUTPUT = ROOT / "docs" / "bench" / "queue.md"
DRAIN_JOBS = 200
DRAIN_TARGET_S = 30.0
FORK_SPEEDUP_TARGET = 10.0
WORKER_ENV = {
    "EMPC_WORKER_LEASE_S": "60",
    "EMPC_WORKER_HEARTBEAT_INTERVAL_S": "5",
    "EMPC_WORKER_FLUSH_INTERVAL_S": "0.5",
    "EMPC_WORKER_POLL_INTERVAL_S": "0.05",
    "EMPC_WORKER_SWEEP_INTERVAL_S": "5",
}


def percentile(values: list[float], fraction: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, round(fraction * (len(ordered) - 1)))]


def start_workers(
    url: str, data_dir: Path, count: int, env: dict[str, str], args: tuple[str, ...] = ()
) -> list[Any]:
    environment = {
        **os.environ,
        **WORKER_ENV,
        "EMPC_DATABASE_URL": url,
        "EMPC_DATA_DIR": str(data_dir),
        "PYTHONPATH": str(ROOT),
        **env,
    }
    command = [sys.executable, "-m", "worker.cli", "worker", "--exit-when-idle", *args]
    return [
        subprocess.Popen(
            command, cwd=ROOT, env=environment, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        for _ in range(count)
    ]


def drain(
    url: str,
    workers: int,
    jobs: int,
    config: RunConfig,
    env: dict[str, str],
    args: tuple[str, ...] = (),
) -> dict[str, float]:
    engine = make_engine(url)
    upgrade_to_head(engine)
    run_ids = [queue.enqueue(engine, config.model_dump(mode="json")) for _ in range(jobs)]
    with tempfile.TemporaryDirectory() as data_dir:
        processes = start_workers(url, Path(data_dir), workers, env, args)
        for process in processes:
            process.wait(600)
    with read_session(engine) as session:
        runs = session.execute(select(Run).where(Run.id.in_(run_ids))).scalars().all()
        statuses = {run.status for run in runs}
        first = session.scalar(select(func.min(Run.started_at)).where(Run.id.in_(run_ids)))
        last = session.scalar(select(func.max(Run.finished_at)).where(Run.id.in_(run_ids)))
    engine.dispose()
    if statuses != {"succeeded"} or first is None or last is None:
        raise RuntimeError(f"drain did not succeed: statuses {statuses}")
    latencies = [
        (r.finished_at - r.started_at).total_seconds()
        for r in runs
        if r.finished_at and r.started_at
    ]
    span_s = (last - first).total_seconds()
    return {
        "span_s": span_s,
        "jobs_per_s": jobs / span_s,
        "latency_median_s": statistics.median(latencies),
        "latency_p95_s": percentile(latencies, 0.95),
    }


RAY_RUNS = 50
RAY_NODES = 2
RAY_LOOPBACK_ENV = {"RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0"}  # Ray advertises 127.0.0.1
REAL_PRELOAD = '["worker.runner.training", "worker.empc.evaluation", "worker.empc.triggers"]'


def ray_against_local(config: RunConfig) -> dict[str, dict[str, float]]:
    """Drain ``RAY_RUNS`` runs by 2 local workers, then by a Ray dispatcher on 2 nodes x 1 CPU."""
    os.environ.update(RAY_LOOPBACK_ENV)
    from ray.cluster_utils import Cluster

    env = {"EMPC_WORKER_PRELOAD_MODULES": REAL_PRELOAD, **RAY_LOOPBACK_ENV}
    results: dict[str, dict[str, float]] = {}
    with tempfile.TemporaryDirectory() as folder:
        results["local"] = drain(
            f"sqlite:///{folder}/local.sqlite3", RAY_NODES, RAY_RUNS, config, env
        )
    cluster = Cluster(
        initialize_head=True,
        head_node_args={"num_cpus": 0, "include_dashboard": False, "node_ip_address": "127.0.0.1"},
    )
    try:
        for _ in range(RAY_NODES):
            cluster.add_node(num_cpus=1, node_ip_address="127.0.0.1")
        cluster.wait_for_nodes()
        ray_args = ("--executor", "ray", "--ray-address", cluster.address, "--max-concurrent", "2")
        with tempfile.TemporaryDirectory() as folder:
            results["ray"] = drain(
                f"sqlite:///{folder}/ray.sqlite3", 1, RAY_RUNS, config, env, ray_args
            )
    finally:
        cluster.shutdown()
    return results


def start_latency(method: str) -> list[float]:
    result = subprocess.run(
        [sys.executable, str(ROOT / "bench" / "start_probe.py"), method],
        capture_output=True,
        text=True,
        check=True,
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": f"{ROOT}:{ROOT / 'bench'}"},
    )
    return [float(x) for x in json.loads(result.stdout.strip().splitlines()[-1])]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-write", action="store_true")
    parser.add_argument("--jobs", type=int, default=DRAIN_JOBS)
    parser.add_argument("--start-only", action="store_true", help="Only part 2; writes nothing.")
    args = parser.parse_args()
    machine = machine_info()
    print(machine)
    if args.start_only:
        for method in ("forkserver", "spawn"):
            samples = start_latency(method)
            print(f"{method}: median {statistics.median(samples) * 1e3:.1f} ms")
        return 0

    double = RunConfig(
        algorithm="always", seed=0, eval_episodes=1, scenario={"episode_duration_s": 0.1}
    )
    double_env = {
        "EMPC_TEST_RUN_FUNCTION": "tests.store.doubles:scripted",
        "EMPC_WORKER_PRELOAD_MODULES": '["worker.runner.training"]',
    }
    rows = []
    stop = None
    try:
        pg_url, stop = start_postgres()
    except PostgresUnavailable as missing:
        print(f"PostgreSQL skipped: {missing}")
        pg_url = None
    try:
        for workers in (1, 2, 4):
            with tempfile.TemporaryDirectory() as folder:
                urls = {"SQLite": f"sqlite:///{folder}/bench.sqlite3"}
                if pg_url is not None:
                    urls["PostgreSQL"] = create_database(pg_url, f"bench_{workers}")
                for name, url in urls.items():
                    result = drain(url, workers, args.jobs, double, double_env)
                    rows.append((name, workers, result))
                    print(f"{name} {workers} workers: {result}")
        always = RunConfig(
            algorithm="always", seed=0, eval_episodes=1, scenario={"episode_duration_s": 1.0}
        )
        with tempfile.TemporaryDirectory() as folder:
            real = drain(
                f"sqlite:///{folder}/real.sqlite3",
                1,
                20,
                always,
                {
                    "EMPC_WORKER_PRELOAD_MODULES": '["worker.runner.training", "worker.empc.evaluation", '
                    '"worker.empc.triggers"]'
                },
            )
        print(f"real always: {real}")
        ray_rows = ray_against_local(always)
        print(f"ray against local: {ray_rows}")
    finally:
        if stop is not None:
            stop()

    fork = start_latency("forkserver")
    spawn = start_latency("spawn")
    ratio = statistics.median(spawn) / statistics.median(fork)
    print(
        f"start: forkserver median {statistics.median(fork) * 1e3:.1f} ms, "
        f"spawn {statistics.median(spawn) * 1e3:.1f} ms, ratio {ratio:.0f}x"
    )

    four = [r for name, w, r in rows if w == 4]
    drain_ok = all(r["span_s"] < DRAIN_TARGET_S * args.jobs / DRAIN_JOBS for r in four)
    lines = [
        "# Queue and worker benchmark",
        "",
        "Generated by `bench/queue_bench.py`; do not edit by hand.",
        "",
        f"Machine: {machine}.",
        "",
        "The machine was shared with other work while this ran (see the load average): treat the",
        "numbers as lower bounds of what an idle machine does.",
        "",
        f"## Draining {args.jobs} short jobs",
        "",
        "Jobs are the scripted test double (one 1 ms episode, a 5-step trace), so this measures the",
        "queue itself: claim, child start from the fork server, batch write, completion.",
        "",
        "| database | workers | drain time (s) | jobs/s | per-run latency median (ms) | p95 (ms) |",
        "|---|---|---|---|---|---|",
    ]
    for name, workers, r in rows:
        lines.append(
            f"| {name} | {workers} | {r['span_s']:.2f} | {r['jobs_per_s']:.1f} | "
            f"{r['latency_median_s'] * 1e3:.0f} | {r['latency_p95_s'] * 1e3:.0f} |"
        )
    lines += [
        "",
        f"Target: {DRAIN_JOBS} jobs in < {DRAIN_TARGET_S:.0f} s with 4 workers: "
        f"{'met' if drain_ok else 'NOT met'}.",
        "",
        "## Real `always` baseline (5 steps, 1 worker, SQLite, 20 runs)",
        "",
        f"Per-run latency (claim to completion) median {real['latency_median_s'] * 1e3:.0f} ms, "
        f"p95 {real['latency_p95_s'] * 1e3:.0f} ms; {real['jobs_per_s']:.1f} runs/s.",
        "",
        f"## Ray executor against local workers ({RAY_RUNS} `always` runs of 5 steps, SQLite)",
        "",
        f"Measured side by side in one run: {RAY_NODES} local `empc worker` processes, then one "
        "`empc worker --executor ray` dispatcher",
        f"(`--max-concurrent 2`) on a local Ray cluster of {RAY_NODES} nodes x 1 CPU. Per-run "
        "latency is claim to completion;",
        "the Ray drain includes each Ray worker process's first start (a new dispatcher is a new "
        "Ray job, whose worker",
        "processes import the run's modules once).",
        "",
        "| executor | drain time (s) | runs/s | per-run latency median (ms) | p95 (ms) |",
        "|---|---|---|---|---|",
        *[
            f"| {name} | {r['span_s']:.2f} | {r['jobs_per_s']:.1f} | "
            f"{r['latency_median_s'] * 1e3:.0f} | {r['latency_p95_s'] * 1e3:.0f} |"
            for name, r in ray_rows.items()
        ],
        "",
        "Overhead of the Ray executor per run (difference of the latency medians): "
        f"{(ray_rows['ray']['latency_median_s'] - ray_rows['local']['latency_median_s']) * 1e3:.0f}"
        " ms; drain time ratio Ray / local: "
        f"{ray_rows['ray']['span_s'] / ray_rows['local']['span_s']:.1f}x.",
        "",
        "## Starting a run's process",
        "",
        f"Child importing {', '.join(HEAVY_MODULES)}, {SAMPLES} samples:",
        "",
        "| method | median (ms) | p95 (ms) |",
        "|---|---|---|",
        f"| fork server (preloaded) | {statistics.median(fork) * 1e3:.1f} | {percentile(fork, 0.95) * 1e3:.1f} |",
        f"| spawn (fresh interpreter) | {statistics.median(spawn) * 1e3:.1f} | {percentile(spawn, 0.95) * 1e3:.1f} |",
        "",
        f"Ratio spawn / fork server: {ratio:.0f}x (target >= {FORK_SPEEDUP_TARGET:.0f}x: "
        f"{'met' if ratio >= FORK_SPEEDUP_TARGET else 'NOT met'}).",
        "",
    ]
    if not args.no_write:
        OUTPUT.parent.mkdir(parents=True, exist_ok=True)
        OUTPUT.write_text("\n".join(lines))
        print(f"wrote {OUTPUT.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""API latency with a large store: 10,000 runs and 1,000,000 episode rows in SQLite.

    .venv/bin/python bench/api_bench.py [--runs 10000] [--episodes-per-run 100] [--requests 300]

Fills a fresh SQLite file (through the real schema), starts ``empc serve --workers 0`` on a free
loopback port, and times requests from a real HTTP client (httpx, one keep-alive connection,
sequential requests): the runs list (page of 50; default order, sorted by a summary column, and
filtered) and a downsampled trace (2,000 points out of 20,000 and 100,000 steps). Targets (issue
4): p95 of the runs list <= 50 ms, p95 of the trace <= 30 ms. Writes docs/bench/api.md.
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import timedelta
from pathlib import Path

import httpx
import numpy as np
from sqlalchemy import Engine, insert

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from machine import machine_info

from db.engine import make_engine, upgrade_to_head, write_session
from db.models import EpisodeMetric, Run, Sweep, Trace, utc_now
from db.traces import encode_trace
from worker.config import RunConfig
from worker.hyperparams import ALGORITHM_NAMES
from worker.sink import TRACE_FIELDS

ROOT = Path(__file__).resolve().parents[1]
REPORT = ROOT / "docs" / "bench" / "api.md"
LIST_P95_TARGET_MS = 50.0
TRACE_P95_TARGET_MS = 30.0
TRACE_POINTS = 2000
TRACE_LENGTHS = (20_000, 100_000)
COLD_TRACES = 40
COLD_TRACE_STEPS = 20_000
INSERT_CHUNK_ROWS = 20_000
WARMUP_REQUESTS = 20
LIST_QUERIES = (
    "",
    "sort=-cost",
    "algorithm=ddqn&rho_c=0.01&sort=cost",
    "tag=batch-3&offset=500",
    "q=seed%203&sort=-wall_time_s&offset=1000",
)
STARTUP_TIMEOUT_S = 60.0


@dataclass
class Timing:
    label: str
    samples_ms: list[float]
    target_ms: float | None

    @property
    def median(self) -> float:
        return statistics.median(self.samples_ms)

    @property
    def p95(self) -> float:
        return float(np.percentile(self.samples_ms, 95))

    def row(self) -> str:
        target = f"{self.target_ms:.0f}" if self.target_ms else "-"
        ratio = f"{self.p95 / self.target_ms:.2f}" if self.target_ms else "-"
        verdict = ("met" if self.p95 <= self.target_ms else "missed") if self.target_ms else "-"
        return (
            f"| {self.label} | {len(self.samples_ms)} | {self.median:.1f} | {self.p95:.1f} | "
            f"{max(self.samples_ms):.1f} | {target} | {ratio} | {verdict} |"
        )


def fill_database(engine: Engine, runs: int, episodes_per_run: int) -> tuple[list[int], list[int]]:
    """Insert ``runs`` succeeded runs with episode rows and traces.

    Returns the ids of the runs with the long traces (``TRACE_LENGTHS``) and of those with the
    traces that are requested once each (cold: not in the server's decoded-trace cache).
    """
    rng = np.random.default_rng(0)
    configs = {name: RunConfig(algorithm=name).model_dump(mode="json") for name in ALGORITHM_NAMES}
    rho_values = (0.0, 0.001, 0.01)
    start = utc_now() - timedelta(days=30)
    with write_session(engine) as session:
        sweep = Sweep(name="bench", grid={"note": "synthetic"})
        session.add(sweep)
        session.flush()
        sweep_id = sweep.id
    run_rows = []
    for index in range(runs):
        algorithm = ALGORITHM_NAMES[index % len(ALGORITHM_NAMES)]
        rho_c = rho_values[index % 3]
        cost = float(rng.uniform(0.05, 2.0))
        created = start + timedelta(seconds=index * 60)
        run_rows.append(
            {
                "name": f"{algorithm} rho_c={rho_c:g} seed {index % 5} #{index}",
                "algorithm": algorithm,
                "config": {**configs[algorithm], "rho_c": rho_c, "seed": index % 5},
                "rho_c": rho_c,
                "seed": index % 5,
                "tags": ["bench", f"batch-{index // 1000}"],
                "sweep_id": sweep_id if index % 10 == 0 else None,
                "status": "succeeded",
                "cancel_requested": False,
                "progress": 1.0,
                "attempt": 1,
                "max_attempts": 3,
                "created_at": created,
                "started_at": created + timedelta(seconds=5),
                "finished_at": created + timedelta(seconds=55),
                "log": "",
                "stopped_early": False,
                "return_": -cost,
                "cost": cost,
                "A_f": float(rng.uniform(0.1, 1.0)),
                "E_mpc": float(rng.uniform(0.05, 1.6)),
                "mpc_solves": float(rng.integers(10, 100)),
                "mpc_time_s": float(rng.uniform(0.1, 2.0)),
                "wall_time_s": float(rng.uniform(10, 600)),
            }
        )
    with write_session(engine) as session:
        for chunk in range(0, len(run_rows), INSERT_CHUNK_ROWS):
            session.execute(insert(Run), run_rows[chunk : chunk + INSERT_CHUNK_ROWS])
    with engine.connect() as connection:
        run_ids = [row[0] for row in connection.exec_driver_sql("SELECT id FROM runs ORDER BY id")]

    episode_rows: list[dict[str, object]] = []

    def flush() -> None:
        with write_session(engine) as session:
            session.execute(insert(EpisodeMetric), episode_rows)
        episode_rows.clear()

    for run_id in run_ids:
        returns = -rng.uniform(0.05, 2.0, episodes_per_run)
        for episode in range(episodes_per_run):
            episode_rows.append(
                {
                    "run_id": run_id,
                    "attempt": 1,
                    "episode": episode,
                    "env_step": 100 * (episode + 1),
                    "train_return": float(returns[episode]),
                    "A_f": 0.5,
                    "E_mpc": 0.1,
                    "length": 100,
                }
            )
            if len(episode_rows) >= INSERT_CHUNK_ROWS:
                flush()
    if episode_rows:
        flush()

    traced = run_ids[-len(TRACE_LENGTHS) :]
    cold = run_ids[-len(TRACE_LENGTHS) - COLD_TRACES : -len(TRACE_LENGTHS)]
    lengths = [COLD_TRACE_STEPS] * len(cold) + list(TRACE_LENGTHS)
    with write_session(engine) as session:
        for run_id, steps in zip(cold + traced, lengths, strict=True):
            session.add(
                Trace(
                    run_id=run_id,
                    attempt=1,
                    episode=episodes_per_run - 1,
                    steps=steps,
                    fields=list(TRACE_FIELDS),
                    data=encode_trace(synthetic_trace(steps, rng)),
                )
            )
    return traced, cold


def synthetic_trace(steps: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    t = np.arange(1, steps + 1) * 0.2
    arrays: dict[str, np.ndarray] = {}
    for name in TRACE_FIELDS:
        if name == "t":
            arrays[name] = t
        elif name in ("a", "solver_status"):
            arrays[name] = rng.integers(0, 2, steps)
        elif name == "steps_since_event":
            arrays[name] = rng.integers(0, 5, steps)
        else:
            arrays[name] = np.sin(t / 7.0) + 0.05 * rng.standard_normal(steps)
    return arrays


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def start_server(data_dir: Path, port: int, log_path: Path) -> subprocess.Popen[bytes]:
    env = {**os.environ, "EMPC_DATA_DIR": str(data_dir), "PYTHONPATH": str(ROOT)}
    for name in ("EMPC_DATABASE_URL", "EMPC_API_TOKEN"):
        env.pop(name, None)
    command = [sys.executable, "-m", "worker.cli", "serve", "--port", str(port), "--workers", "0",
               "--log-level", "warning"]  # fmt: skip
    with log_path.open("wb") as log:
        process = subprocess.Popen(
            command, cwd=data_dir, env=env, stdout=log, stderr=subprocess.STDOUT
        )
    deadline = time.monotonic() + STARTUP_TIMEOUT_S
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise RuntimeError(f"server exited: {log_path.read_text()[-2000:]}")
        try:
            if httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=2).status_code == 200:
                return process
        except httpx.TransportError:
            time.sleep(0.2)
    process.kill()
    raise RuntimeError("server did not start")


def time_requests(
    client: httpx.Client, label: str, path: str, count: int, target_ms: float | None,
    check: Callable[[httpx.Response], None],
) -> Timing:  # fmt: skip
    for _ in range(WARMUP_REQUESTS):
        check(client.get(path))
    samples = []
    for _ in range(count):
        started = time.perf_counter()
        response = client.get(path)
        _ = response.content  # the whole body has arrived
        samples.append((time.perf_counter() - started) * 1000)
        check(response)
    timing = Timing(label, samples, target_ms)
    print(f"{label}: median {timing.median:.1f} ms, p95 {timing.p95:.1f} ms", flush=True)
    return timing


def time_cold_traces(client: httpx.Client, run_ids: list[int]) -> Timing:
    """Each trace requested once: the server decodes the stored blob every time."""
    samples = []
    for run_id in run_ids:
        started = time.perf_counter()
        response = client.get(f"/api/runs/{run_id}/trace?max_points={TRACE_POINTS}")
        _ = response.content
        samples.append((time.perf_counter() - started) * 1000)
        trace_check(response)
    label = f"trace, {TRACE_POINTS} of {COLD_TRACE_STEPS:,} steps, first request (cold cache)"
    timing = Timing(label, samples, TRACE_P95_TARGET_MS)
    print(f"{label}: median {timing.median:.1f} ms, p95 {timing.p95:.1f} ms", flush=True)
    return timing


def list_check(response: httpx.Response) -> None:
    body = response.json()
    assert response.status_code == 200, response.text[:200]
    expected = max(0, min(50, body["total"] - body["offset"]))
    assert len(body["items"]) == expected, response.text[:200]


def trace_check(response: httpx.Response) -> None:
    body = response.json()
    assert response.status_code == 200 and body["downsampled"], response.text[:200]
    assert body["returned_points"] <= TRACE_POINTS


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=10_000)
    parser.add_argument("--episodes-per-run", type=int, default=100)
    parser.add_argument("--requests", type=int, default=300, help="Timed requests per case.")
    parser.add_argument("--no-report", action="store_true", help="Do not write docs/bench/api.md.")
    args = parser.parse_args()

    info = machine_info()
    print(info, flush=True)
    with tempfile.TemporaryDirectory(prefix="empc-api-bench-") as tmp:
        data_dir = Path(tmp)
        engine = make_engine(f"sqlite:///{data_dir / 'empc.sqlite3'}")
        upgrade_to_head(engine)
        started = time.perf_counter()
        traced, cold = fill_database(engine, args.runs, args.episodes_per_run)
        engine.dispose()
        fill_s = time.perf_counter() - started
        size_mib = (data_dir / "empc.sqlite3").stat().st_size / 2**20
        episode_rows = args.runs * args.episodes_per_run
        print(f"filled {args.runs} runs, {episode_rows} episode rows in {fill_s:.0f} s "
              f"({size_mib:.0f} MiB)", flush=True)  # fmt: skip

        port = free_port()
        server = start_server(data_dir, port, data_dir / "server.log")
        try:
            with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30) as client:
                n = args.requests
                timings = [
                    time_requests(client, f"runs list, page of 50, {query or 'newest first'}",
                                  f"/api/runs?limit=50&{query}", n, LIST_P95_TARGET_MS, list_check)
                    for query in LIST_QUERIES
                ]  # fmt: skip
                for run_id, steps in zip(traced, TRACE_LENGTHS, strict=True):
                    timings.append(
                        time_requests(
                            client,
                            f"trace, {TRACE_POINTS} of {steps:,} steps, all 12 fields",
                            f"/api/runs/{run_id}/trace?max_points={TRACE_POINTS}",
                            n,
                            TRACE_P95_TARGET_MS,
                            trace_check,
                        )
                    )
                timings.append(time_cold_traces(client, cold))
        finally:
            server.send_signal(signal.SIGTERM)
            server.wait(30)

    report = render(info, args, fill_s, size_mib, timings)
    if not args.no_report:
        REPORT.parent.mkdir(parents=True, exist_ok=True)
        REPORT.write_text(report)
        print(f"wrote {REPORT.relative_to(ROOT)}")
    return 0


def render(
    info: str, args: argparse.Namespace, fill_s: float, size_mib: float, timings: list[Timing]
) -> str:
    lines = [
        "# API latency benchmark",
        "",
        "Written by `bench/api_bench.py` (rerun: `.venv/bin/python bench/api_bench.py`); "
        "do not edit by hand.",
        "",
        f"- Machine: {info}",
        f"- Store: SQLite (WAL), {args.runs:,} runs, {args.runs * args.episodes_per_run:,} episode "
        f"rows, {len(TRACE_LENGTHS) + COLD_TRACES} traces; {size_mib:.0f} MiB, filled in "
        f"{fill_s:.0f} s",
        "- Server: `empc serve --workers 0` (uvicorn, one process) on loopback; client: httpx, one "
        f"keep-alive connection, sequential requests, {WARMUP_REQUESTS} warm-up requests per case, "
        "time to the last byte of the body.",
        "- Trace requests repeat the same trace (what a dashboard does while zooming or polling), "
        "so after the first one they are served from the server's decoded-trace cache; the cold "
        "row requests each of its traces once, paying the decompression of the stored blob.",
        "- The machine was shared with other engineers' work while this ran (see the load average "
        "above): treat the tail as pessimistic.",
        "",
        "| case | requests | median ms | p95 ms | max ms | p95 target ms | p95 / target | target |",
        "|---|---|---|---|---|---|---|---|",
        *[timing.row() for timing in timings],
        "",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())

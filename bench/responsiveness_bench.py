"""The dashboard while workers train: run-page request latency with 2 busy workers, with the run
processes at niceness 0 (the worker's own) and at the default 10 (``EMPC_WORKER_RUN_NICE``).

    .venv/bin/python bench/responsiveness_bench.py [--rounds 2] [--requests 150]

Each round starts ``empc serve --workers 2`` on a fresh SQLite file and a free loopback port,
queues two DDQN trainings long enough to keep both workers busy (the MPC and torch on every
core), waits until both run, and times the requests the run page makes (the run, its last
trace downsampled, its episodes, its artifacts, the runs list) from one keep-alive client, one
after another. Settings alternate between rounds (0, 10, 0, 10, ...) so that a drift in the
machine's load hits both alike. Prints, and writes to docs/bench/responsiveness.md, the median and
p95 per setting over every request, and the ratio. Anything else running on the machine at a
niceness below the runs' competes with the server as well: the machine line says what ran.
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
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from machine import machine_info

ROOT = Path(__file__).resolve().parents[1]
REPORT = ROOT / "docs" / "bench" / "responsiveness.md"
NICE_SETTINGS = (0, 10)
BUSY_RUN_STEPS = 200_000  # far longer than a round: the runs are cancelled when it ends
STARTUP_TIMEOUT_S = 90.0
RUNNING_TIMEOUT_S = 180.0
BUSY_WARMUP_S = 10.0  # after both runs report running: their training loops are under way
TRACE_POINTS = 2000


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def _start_server(data_dir: Path, port: int, nice: int) -> subprocess.Popen[bytes]:
    env = {**os.environ, "EMPC_DATA_DIR": str(data_dir), "EMPC_WORKER_RUN_NICE": str(nice)}
    command = [sys.executable, "-m", "worker.cli", "serve", "--workers", "2", "--port", str(port)]
    command += ["--host", "127.0.0.1", "--log-level", "warning"]
    return subprocess.Popen(
        command,
        cwd=ROOT,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )


def _wait_for(condition: object, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            if condition():  # type: ignore[operator]
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.5)
    raise TimeoutError(f"timed out waiting for {what}")


def _page_paths(run_id: int) -> list[str]:
    return [
        f"/api/runs/{run_id}",
        f"/api/runs/{run_id}/trace?episode=last&max_points={TRACE_POINTS}",
        f"/api/runs/{run_id}/episodes?after=-1",
        f"/api/runs/{run_id}/artifacts",
        "/api/runs?limit=50",
    ]


def _round(nice: int, requests: int) -> list[float]:
    """Latencies (ms) of ``requests`` run-page requests with 2 busy workers at ``nice``."""
    with tempfile.TemporaryDirectory(prefix="empc-responsiveness-") as tmp:
        port = _free_port()
        server = _start_server(Path(tmp), port, nice)
        try:
            with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30.0) as client:
                _wait_for(lambda: client.get("/healthz").status_code == 200,
                          STARTUP_TIMEOUT_S, "the server")  # fmt: skip
                body = {"algorithm": "ddqn", "total_steps": BUSY_RUN_STEPS, "rho_c": 0.01}
                ids = [client.post("/api/runs", json={**body, "seed": s}).json()["id"]
                       for s in range(2)]  # fmt: skip

                def both_running() -> bool:
                    states = [client.get(f"/api/runs/{i}").json()["status"] for i in ids]
                    return all(state == "running" for state in states)

                _wait_for(both_running, RUNNING_TIMEOUT_S, "both runs to start")
                time.sleep(BUSY_WARMUP_S)
                paths = _page_paths(ids[0])
                latencies = []
                for index in range(requests):
                    started = time.perf_counter()
                    client.get(paths[index % len(paths)])
                    latencies.append((time.perf_counter() - started) * 1000.0)
                for run_id in ids:
                    client.post(f"/api/runs/{run_id}/cancel")
                return latencies
        finally:
            os.killpg(server.pid, signal.SIGTERM)
            try:
                server.wait(timeout=60)
            except subprocess.TimeoutExpired:
                os.killpg(server.pid, signal.SIGKILL)


def _p95(values: list[float]) -> float:
    return statistics.quantiles(values, n=20)[-1]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=2, help="Rounds per setting (alternating).")
    parser.add_argument("--requests", type=int, default=150, help="Requests per round.")
    args = parser.parse_args()
    machine = machine_info()
    load = os.getloadavg()[0]
    results: dict[int, list[float]] = {nice: [] for nice in NICE_SETTINGS}
    for round_index in range(args.rounds):
        for nice in NICE_SETTINGS:
            latencies = _round(nice, args.requests)
            results[nice].extend(latencies)
            print(f"round {round_index + 1}, run nice {nice}: median "
                  f"{statistics.median(latencies):.1f} ms, p95 {_p95(latencies):.1f} ms")  # fmt: skip
    lines = [
        "# Dashboard responsiveness with 2 busy workers",
        "",
        "Generated by `bench/responsiveness_bench.py`; do not edit by hand.",
        "",
        f"Machine: {machine}. Load average (1 min) when the benchmark started: {load:.2f}.",
        "",
        f"Requests of the run page (the run, its last trace at {TRACE_POINTS} points, its "
        "episodes, its artifacts, the runs list), one after another from one keep-alive client, "
        "while two DDQN trainings keep both embedded workers busy; "
        f"{args.rounds} alternating rounds of {args.requests} requests per setting.",
        "",
        "| run processes' niceness | requests | median (ms) | p95 (ms) |",
        "|---|---|---|---|",
    ]
    for nice, values in results.items():
        lines.append(f"| {nice} | {len(values)} | {statistics.median(values):.1f} | "
                     f"{_p95(values):.1f} |")  # fmt: skip
    low, high = (results[nice] for nice in NICE_SETTINGS)
    lines += [
        "",
        f"p95 at niceness {NICE_SETTINGS[0]} / p95 at niceness {NICE_SETTINGS[1]}: "
        f"{_p95(low) / _p95(high):.2f}x; medians: "
        f"{statistics.median(low) / statistics.median(high):.2f}x.",
        "",
    ]
    REPORT.parent.mkdir(parents=True, exist_ok=True)
    REPORT.write_text("\n".join(lines), encoding="utf-8")
    print("\n".join(lines))
    print(f"wrote {REPORT.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

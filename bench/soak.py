"""Soak test: the API plus 2 embedded workers under polling load for N minutes (loopback only).

    .venv/bin/python bench/soak.py --minutes 10

Starts ``empc serve --workers 2`` on a free loopback port with a fresh SQLite data directory,
keeps short baseline runs queued (batches of 50), and runs 20 polling clients at 10 requests/s
each (runs list, run detail, episodes, trace) for the duration. Then stops submitting, waits for
the queue to drain and reports p95 latency, runs per hour, memory growth of the server and its
workers, the SQLite WAL size, and stuck runs (must be 0). Writes docs/bench/soak.md unless
``--no-write``. Every loop is bounded by the duration; the script stops by itself.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import os
import random
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine import machine_info

ROOT = Path(__file__).resolve().parents[1]
CLIENTS = 20
REQUESTS_PER_S_PER_CLIENT = 10.0
BATCH_RUNS = 50
DRAIN_TIMEOUT_S = 120.0
SAMPLE_INTERVAL_S = 5.0
WARMUP_S = 60.0


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def process_tree(root_pid: int) -> list[int]:
    """``root_pid`` and all its descendants (from /proc)."""
    parents: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        parents.setdefault(ppid, []).append(int(entry))
    found, stack = [], [root_pid]
    while stack:
        pid = stack.pop()
        found.append(pid)
        stack.extend(parents.get(pid, []))
    return found


def rss_mib(pid: int) -> float:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


def run_payload(index: int) -> dict[str, Any]:
    algorithm = ("always", "periodic", "threshold", "random")[index % 4]
    return {
        "algorithm": algorithm,
        "rho_c": (0.0, 0.001, 0.01)[index % 3],
        "seed": index,
        "name": f"soak {index}",
        "tags": ["soak"],
        "scenario": {"episode_duration_s": 4.0},
    }


class Recorder:
    def __init__(self) -> None:
        self.latencies_ms: dict[str, list[float]] = {}
        self.errors: dict[str, int] = {}

    def add(self, kind: str, started: float, status: int | None) -> None:
        self.latencies_ms.setdefault(kind, []).append((time.perf_counter() - started) * 1000)
        if status is None or status >= 500:
            self.errors[kind] = self.errors.get(kind, 0) + 1


def p95(values: list[float]) -> float:
    if not values:
        return float("nan")
    return statistics.quantiles(values, n=20)[-1] if len(values) >= 20 else max(values)


async def polling_client(
    client: httpx.AsyncClient, stop_at: float, recorder: Recorder, seed: int
) -> None:
    rng = random.Random(seed)
    period = 1.0 / REQUESTS_PER_S_PER_CLIENT
    known_ids: list[int] = []
    next_at = time.perf_counter()
    while time.perf_counter() < stop_at:
        choice = rng.random()
        if choice < 0.4 or not known_ids:
            kind, url = "runs list", "/api/runs?limit=50"
        elif choice < 0.7:
            kind, url = "run detail", f"/api/runs/{rng.choice(known_ids)}"
        elif choice < 0.9:
            kind, url = "episodes", f"/api/runs/{rng.choice(known_ids)}/episodes?after=-1"
        else:
            kind, url = (
                "trace",
                f"/api/runs/{rng.choice(known_ids)}/trace?episode=last&max_points=2000",
            )
        started = time.perf_counter()
        status: int | None
        try:
            response = await client.get(url)
            status = response.status_code
            if kind == "runs list" and status == 200:
                known_ids = [item["id"] for item in response.json()["items"]] or known_ids
        except httpx.HTTPError:
            status = None
        recorder.add(kind, started, status if status != 404 else 200)
        next_at += period
        await asyncio.sleep(max(0.0, next_at - time.perf_counter()))


async def submitter(client: httpx.AsyncClient, stop_at: float, submitted: list[int]) -> None:
    index = 0
    while time.perf_counter() < stop_at:
        response = await client.get("/api/runs", params={"status": "queued", "limit": 1})
        if response.status_code == 200 and response.json()["total"] < BATCH_RUNS // 5:
            for _ in range(BATCH_RUNS):
                created = await client.post("/api/runs", json=run_payload(index))
                index += 1
                if created.status_code == 201:
                    submitted.append(created.json()["id"])
        await asyncio.sleep(1.0)


async def sampler(
    server_pid: int, wal: Path, stop_at: float, samples: list[tuple[float, float, int]]
) -> None:
    while time.perf_counter() < stop_at:
        total = sum(rss_mib(pid) for pid in process_tree(server_pid))
        wal_bytes = wal.stat().st_size if wal.exists() else 0
        samples.append((time.perf_counter(), total, wal_bytes))
        await asyncio.sleep(SAMPLE_INTERVAL_S)


async def soak(base_url: str, server_pid: int, wal: Path, duration_s: float) -> dict[str, Any]:
    recorder = Recorder()
    submitted: list[int] = []
    samples: list[tuple[float, float, int]] = []
    started = time.perf_counter()
    stop_at = started + duration_s
    limits = httpx.Limits(max_connections=CLIENTS + 4)
    async with httpx.AsyncClient(base_url=base_url, timeout=10.0, limits=limits) as client:
        await asyncio.gather(
            submitter(client, stop_at, submitted),
            sampler(server_pid, wal, stop_at, samples),
            *(polling_client(client, stop_at, recorder, seed) for seed in range(CLIENTS)),
        )
        load_end = time.perf_counter()
        succeeded_during_load = (
            await client.get("/api/runs", params={"status": "succeeded", "limit": 1})
        ).json()["total"]
        drain_deadline = time.perf_counter() + DRAIN_TIMEOUT_S
        while time.perf_counter() < drain_deadline:
            open_runs = 0
            for status in ("queued", "running"):
                open_runs += (
                    await client.get("/api/runs", params={"status": status, "limit": 1})
                ).json()["total"]
            if open_runs == 0:
                break
            await asyncio.sleep(1.0)
        counts = {}
        for status in ("queued", "running", "succeeded", "failed", "cancelled"):
            counts[status] = (
                await client.get("/api/runs", params={"status": status, "limit": 1})
            ).json()["total"]
    all_latencies = [v for values in recorder.latencies_ms.values() for v in values]
    return {
        "duration_s": load_end - started,
        "requests": len(all_latencies),
        "requests_per_s": len(all_latencies) / (load_end - started),
        "p95_ms": p95(all_latencies),
        "median_ms": statistics.median(all_latencies) if all_latencies else float("nan"),
        "p95_by_kind": {kind: p95(values) for kind, values in recorder.latencies_ms.items()},
        "errors_5xx_or_transport": sum(recorder.errors.values()),
        "submitted": len(submitted),
        "succeeded_during_load": succeeded_during_load,
        "runs_per_hour": succeeded_during_load / (load_end - started) * 3600,
        "final_counts": counts,
        "stuck_runs": counts["queued"] + counts["running"],
        "rss_first_mib": samples[0][1] if samples else float("nan"),
        # Memory once every process has started and served a while: growth is measured from here.
        "rss_warm_mib": next((s[1] for s in samples if s[0] - started >= WARMUP_S), float("nan")),
        "rss_last_mib": samples[-1][1] if samples else float("nan"),
        "rss_max_mib": max(s[1] for s in samples) if samples else float("nan"),
        "wal_max_mib": max(s[2] for s in samples) / 2**20 if samples else float("nan"),
    }


def wait_healthy(base_url: str, process: subprocess.Popen[bytes], timeout_s: float = 120.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise RuntimeError(f"server exited with {process.returncode}")
        with contextlib.suppress(httpx.HTTPError):
            if httpx.get(f"{base_url}/healthz", timeout=2.0).status_code == 200:
                return
        time.sleep(0.5)
    raise RuntimeError("server did not become healthy")


def render(result: dict[str, Any], minutes: float) -> str:
    info = machine_info()
    lines = [
        "# Soak test",
        "",
        f"Generated by `bench/soak.py --minutes {minutes:g}`. API plus 2 embedded workers on SQLite,",
        f"{CLIENTS} polling clients at {REQUESTS_PER_S_PER_CLIENT:g} requests/s each, short baseline runs kept queued.",
        "",
        f"Machine: {info}",
        "",
        "| figure | value |",
        "|---|---|",
        f"| load duration | {result['duration_s']:.0f} s |",
        f"| requests (rate) | {result['requests']} ({result['requests_per_s']:.1f}/s) |",
        f"| latency median / p95 | {result['median_ms']:.1f} ms / {result['p95_ms']:.1f} ms |",
    ]
    for kind, value in sorted(result["p95_by_kind"].items()):
        lines.append(f"| p95 {kind} | {value:.1f} ms |")
    lines += [
        f"| 5xx or transport errors | {result['errors_5xx_or_transport']} |",
        f"| runs submitted / succeeded during load | {result['submitted']} / {result['succeeded_during_load']} |",
        f"| runs per hour | {result['runs_per_hour']:.0f} |",
        f"| requests/s achieved vs offered | {result['requests_per_s']:.1f} / {CLIENTS * REQUESTS_PER_S_PER_CLIENT:.0f} |",
        f"| memory (server + workers + run processes, RSS) at start / after {WARMUP_S:.0f} s / max / end | {result['rss_first_mib']:.0f} / {result['rss_warm_mib']:.0f} / {result['rss_max_mib']:.0f} / {result['rss_last_mib']:.0f} MiB |",
        f"| memory growth after warm-up | {result['rss_last_mib'] - result['rss_warm_mib']:+.0f} MiB |",
        f"| SQLite WAL size, max | {result['wal_max_mib']:.1f} MiB |",
        f"| final status counts | {result['final_counts']} |",
        f"| stuck runs after drain (must be 0) | {result['stuck_runs']} |",
        "",
    ]
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--no-write", action="store_true", help="Print only; leave docs/ alone.")
    args = parser.parse_args()
    port = free_port()
    base_url = f"http://127.0.0.1:{port}"
    with tempfile.TemporaryDirectory(prefix="empc-soak-") as data_dir:
        env = {**os.environ, "EMPC_DATA_DIR": data_dir}
        env.pop("EMPC_DATABASE_URL", None)
        server = subprocess.Popen(
            [sys.executable, "-m", "worker.cli", "serve", "--port", str(port), "--workers", "2"],
            cwd=ROOT,
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )
        try:
            wait_healthy(base_url, server)
            wal = Path(data_dir) / "empc.sqlite3-wal"
            result = asyncio.run(soak(base_url, server.pid, wal, args.minutes * 60))
        finally:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(server.pid, signal.SIGTERM)
            try:
                server.wait(timeout=60)
            except subprocess.TimeoutExpired:
                os.killpg(server.pid, signal.SIGKILL)
    text = render(result, args.minutes)
    print(text)
    if not args.no_write:
        out = ROOT / "docs" / "bench" / "soak.md"
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text)
    return 0 if result["stuck_runs"] == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())

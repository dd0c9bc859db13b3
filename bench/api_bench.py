"""API latency with a large store: 10,000 runs and 1,000,000 episode rows in SQLite.

    .venv/bin/python bench/api_bench.py [--runs 10000] [--episodes-per-run 100] [--requests 300]

Fills a fresh SQLite file (through the real schema), starts ``empc serve --workers 0`` on a free
loopback port, and times requests from a real HTTP client (httpx, one keep-alive connection,
sequential requests): the runs list (page of 50; default order, sorted by a summary column, and
filtered) and a downsampled trace (2,000 points out of 20,000 and 100,000 steps). Targets (issue
4): p95 of the runs list <= 50 ms, p95 of the trace <= 30 ms.

Then, on the same server, the dashboard over a network (``network_figures``): Debian's chromium
(Playwright) loads the runs page cold (empty cache) and warm (a second visit: conditional
requests), and fetches a 2,000-point trace cold and warm, each with compression (the browser's
own Accept-Encoding) and without (Accept-Encoding: identity), on loopback and on a link
throttled by chromium's network emulation (``VPN_LINK``). Bytes are what crossed the network
(headers included); times are medians. Writes docs/bench/api.md.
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
from typing import Any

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
from worker.config.algorithms import ALGORITHM_NAMES
from worker.config.sink import TRACE_FIELDS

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
CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-quic", "--no-first-run", "--disable-component-update"]  # fmt: skip


@dataclass(frozen=True)
class Link:
    label: str
    latency_ms: float  # added to every round trip by chromium's network emulation
    down_mbit_s: float
    up_mbit_s: float

    def conditions(self) -> dict[str, object]:
        return {
            "offline": False,
            "latency": self.latency_ms,
            "downloadThroughput": self.down_mbit_s * 1e6 / 8,
            "uploadThroughput": self.up_mbit_s * 1e6 / 8,
        }


VPN_LINK = Link("VPN (10 Mbit/s down, 5 up, 50 ms RTT)", 50.0, 10.0, 5.0)
ENCODINGS = ("gzip", "identity")  # the browser's own Accept-Encoding, or compression refused
LOAD_REPEATS = 5
TRACE_REPEATS = 20
# The runs page is loaded: its table has rows and plotly.js (deferred) has run.
LOADED_JS = "() => window.Plotly !== undefined && document.querySelector('#runs-table tbody tr')"
FETCH_JS = """async ([url, cache]) => {
  const started = performance.now();
  const response = await fetch(url, { cache });
  await response.arrayBuffer();
  return [performance.now() - started, response.status];
}"""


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
    check: Callable[[httpx.Response], None], headers: dict[str, str] | None = None,
) -> Timing:  # fmt: skip
    for _ in range(WARMUP_REQUESTS):
        check(client.get(path, headers=headers))
    samples = []
    for _ in range(count):
        started = time.perf_counter()
        response = client.get(path, headers=headers)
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


@dataclass
class Transfer:
    """Samples of one network case: bytes that crossed the network and milliseconds."""

    case: str
    encoding: str
    link: str
    bytes_: list[int]
    ms: list[float]

    @property
    def median_bytes(self) -> float:
        return statistics.median(self.bytes_)

    @property
    def median_ms(self) -> float:
        return statistics.median(self.ms)


class NetworkCounter:
    """Bytes received by one page (chromium's encodedDataLength: headers and encoded body)."""

    def __init__(self, cdp: Any) -> None:
        self.bytes = 0
        cdp.on("Network.loadingFinished", self._finished)

    def _finished(self, event: dict[str, Any]) -> None:
        self.bytes += int(event.get("encodedDataLength", 0))

    def take(self) -> int:
        taken, self.bytes = self.bytes, 0
        return taken


NETWORK_CASES = ("dashboard, cold", "dashboard, warm", "trace, cold", "trace, warm")
Samples = dict[str, tuple[list[int], list[float]]]


def network_figures(base_url: str, trace_run_id: int, repeats: int) -> list[Transfer] | str:
    """The dashboard and a 2,000-point trace over loopback and ``VPN_LINK``, with and without
    compression (a list of ``Transfer``), or why it could not run."""
    if not CHROMIUM.exists():
        return f"skipped: {CHROMIUM} not found"
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        return "skipped: playwright is not installed"
    # plotly.min.js is gzipped once per process, at its first request: not part of a load.
    httpx.get(f"{base_url}/vendor/plotly.min.js", headers={"Accept-Encoding": "gzip"}, timeout=60)
    figures: list[Transfer] = []
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(
            executable_path=str(CHROMIUM), headless=True, args=CHROMIUM_ARGS
        )
        try:
            for link in (None, VPN_LINK):
                for encoding in ENCODINGS:
                    samples: Samples = {case: ([], []) for case in NETWORK_CASES}
                    for _ in range(repeats):
                        browser_session(browser, base_url, trace_run_id, link, encoding, samples)
                    label = link.label if link else "loopback"
                    for case, (sizes, times) in samples.items():
                        figure = Transfer(case, encoding, label, sizes, times)
                        figures.append(figure)
                        print(f"{case}, {encoding}, {label}: {figure.median_bytes:,.0f} B, "
                              f"{figure.median_ms:.0f} ms", flush=True)  # fmt: skip
        finally:
            browser.close()
    return figures


def browser_session(
    browser: Any, base_url: str, run_id: int, link: Link | None, encoding: str, samples: Samples
) -> None:
    """One fresh browser context: the runs page cold and warm, then the trace full and
    revalidated; appends (bytes, ms) to ``samples``."""
    context = browser.new_context()
    page = context.new_page()
    cdp = context.new_cdp_session(page)
    cdp.send("Network.enable")
    if link is not None:
        cdp.send("Network.emulateNetworkConditions", link.conditions())
    if encoding == "identity":
        cdp.send("Network.setExtraHTTPHeaders", {"headers": {"Accept-Encoding": "identity"}})
    counter = NetworkCounter(cdp)
    try:
        for case in ("dashboard, cold", "dashboard, warm"):
            page.goto("about:blank")
            counter.take()
            started = time.perf_counter()
            page.goto(f"{base_url}/#/runs")
            page.wait_for_function(LOADED_JS, timeout=120_000)
            elapsed_ms = (time.perf_counter() - started) * 1000
            page.wait_for_timeout(200)  # the events of the last bytes
            samples[case][0].append(counter.take())
            samples[case][1].append(elapsed_ms)
        trace_url = f"{base_url}/api/runs/{run_id}/trace?max_points={TRACE_POINTS}"
        page.evaluate(FETCH_JS, [trace_url, "default"])  # in the cache, with its ETag
        for case, cache in (("trace, cold", "no-store"), ("trace, warm", "default")):
            for _ in range(max(1, TRACE_REPEATS // LOAD_REPEATS)):
                page.wait_for_timeout(50)
                counter.take()
                elapsed_ms, status = page.evaluate(FETCH_JS, [trace_url, cache])
                assert status == 200, status
                page.wait_for_timeout(50)
                samples[case][0].append(counter.take())
                samples[case][1].append(elapsed_ms)
    finally:
        context.close()


def network_table(figures: list[Transfer]) -> list[str]:
    """One row per case and encoding: bytes, loopback and throttled-link medians."""
    by_key = {(f.case, f.encoding, f.link): f for f in figures}
    cases = list(dict.fromkeys(f.case for f in figures))
    links = list(dict.fromkeys(f.link for f in figures))
    lines = [
        "| case | encoding | bytes transferred | "
        + " | ".join(f"{link} ms" for link in links)
        + " | samples |",
        "|---|---|---|" + "---|" * len(links) + "---|",
    ]
    descriptions = {
        "dashboard, cold": "dashboard `/#/runs`, cold (empty cache)",
        "dashboard, warm": "dashboard `/#/runs`, warm (second visit)",
        "trace, cold": f"trace, {TRACE_POINTS} points, full fetch",
        "trace, warm": f"trace, {TRACE_POINTS} points, revalidated (finished run: 304)",
    }
    for case in cases:
        for encoding in ENCODINGS:
            first = by_key[(case, encoding, links[0])]
            times = " | ".join(f"{by_key[(case, encoding, link)].median_ms:.0f}" for link in links)
            lines.append(
                f"| {descriptions.get(case, case)} | {encoding} | {first.median_bytes:,.0f} | "
                f"{times} | {len(first.ms)} |"
            )
    return lines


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
    parser.add_argument(
        "--load-repeats", type=int, default=LOAD_REPEATS, help="Browser sessions per network case."
    )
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
                    for encoding in ENCODINGS:  # what gzip costs the server, side by side
                        timings.append(
                            time_requests(
                                client,
                                f"trace, {TRACE_POINTS} of {steps:,} steps, all 12 fields"
                                + ("" if encoding == "gzip" else ", not compressed (identity)"),
                                f"/api/runs/{run_id}/trace?max_points={TRACE_POINTS}",
                                n,
                                TRACE_P95_TARGET_MS,
                                trace_check,
                                headers={"Accept-Encoding": encoding},
                            )
                        )
                timings.append(time_cold_traces(client, cold))
            network = network_figures(f"http://127.0.0.1:{port}", traced[0], args.load_repeats)
        finally:
            server.send_signal(signal.SIGTERM)
            server.wait(30)

    report = render(info, args, fill_s, size_mib, timings, network)
    if not args.no_report:
        REPORT.parent.mkdir(parents=True, exist_ok=True)
        REPORT.write_text(report)
        print(f"wrote {REPORT.relative_to(ROOT)}")
    return 0


def render(
    info: str,
    args: argparse.Namespace,
    fill_s: float,
    size_mib: float,
    timings: list[Timing],
    network: list[Transfer] | str,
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
        "- Like a browser, the client asks for gzip: responses above 1 KiB are compressed "
        "(`backend/compression.py`, level 1), which these times include; the rows marked "
        "identity ask for no compression, to show its cost.",
        "",
        "| case | requests | median ms | p95 ms | max ms | p95 target ms | p95 / target | target |",
        "|---|---|---|---|---|---|---|---|",
        *[timing.row() for timing in timings],
        "",
        *render_network(network),
    ]
    return "\n".join(lines)


def render_network(network: list[Transfer] | str) -> list[str]:
    lines = [
        "## The dashboard over a network: compression and conditional requests",
        "",
        "- Same machine, store and server as above. Client: Debian's chromium (headless, "
        "Playwright), a fresh browser context (empty cache) per session; each session loads "
        "the runs page twice (cold, then warm after `about:blank`), then fetches the "
        f"{TRACE_POINTS}-point trace of a finished run (20,000 steps, 12 fields) with "
        '`fetch(url, {cache: "no-store"})` (full) and with the default cache (revalidated).',
        "- A load is done when the runs table has rows and plotly.js (4.8 MB, deferred) has "
        "run; its time includes parsing and running the scripts, not only the transfer.",
        "- `gzip`: chromium's own Accept-Encoding; `identity`: every request sent with "
        "`Accept-Encoding: identity` (what the server did before compression). Bytes: "
        "chromium's encodedDataLength summed over the requests (headers included), loopback "
        "sessions; the throttled link transfers the same bytes.",
        f"- Throttled link: chromium's network emulation, {VPN_LINK.label}: the latency is "
        "added to every request, the throughput shared by them.",
        "- plotly.min.js is gzipped once per server process (0.3 s, at its first request; "
        "done before timing); the dashboard's files revalidate on every load "
        "(`Cache-Control: no-cache`, 304 when unchanged); plotly.js is fresh for a day.",
        "",
    ]
    if isinstance(network, str):
        return [*lines, f"Not measured: {network}.", ""]
    return [*lines, *network_table(network), ""]


if __name__ == "__main__":
    raise SystemExit(main())

"""End to end: ``empc serve`` as a real process with a real worker, driven over HTTP.

Submits a short ``always`` run, waits for it to succeed, then reads episodes, the trace, the
event stream and every CSV (loaded with pandas: numeric columns must have numeric dtypes), and
finally stops the server with SIGTERM and checks that its worker went with it.
"""

from __future__ import annotations

import io
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pandas as pd
import pytest
from pandas.api.types import is_numeric_dtype

ROOT = Path(__file__).resolve().parents[2]
STARTUP_TIMEOUT_S = 60.0
RUN_TIMEOUT_S = 120.0
STOP_TIMEOUT_S = 45.0
SHORT_RUN = {
    "algorithm": "always",
    "rho_c": 0.01,
    "seed": 1,
    "eval_episodes": 2,
    "scenario": {"episode_duration_s": 3.0},  # 15 steps
    "name": "=e2e",
    "tags": ["e2e"],
}


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def children_of(pid: int) -> list[int]:
    found: list[int] = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        found += [int(child) for child in (task / "children").read_text().split()]
    return found


def is_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


@pytest.fixture
def server(tmp_path: Path) -> Iterator[tuple[str, subprocess.Popen[bytes]]]:
    port = free_port()
    env = {**os.environ, "EMPC_DATA_DIR": str(tmp_path / "data"), "PYTHONPATH": str(ROOT)}
    env.pop("EMPC_DATABASE_URL", None)
    env.pop("EMPC_API_TOKEN", None)
    log = (tmp_path / "server.log").open("wb")
    process = subprocess.Popen(
        [sys.executable, "-m", "worker.cli", "serve", "--port", str(port), "--workers", "1"],
        cwd=tmp_path, env=env, stdout=log, stderr=subprocess.STDOUT,
    )  # fmt: skip
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + STARTUP_TIMEOUT_S
        while True:
            assert process.poll() is None, (tmp_path / "server.log").read_text()[-3000:]
            try:
                if httpx.get(f"{base}/healthz", timeout=2).status_code == 200:
                    break
            except httpx.TransportError:
                pass
            assert time.monotonic() < deadline, "server did not come up"
            time.sleep(0.2)
        yield base, process
    finally:
        if process.poll() is None:
            process.send_signal(signal.SIGTERM)
            try:
                process.wait(STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        log.close()


def csv_frame(client: httpx.Client, path: str) -> pd.DataFrame:
    response = client.get(path)
    assert response.status_code == 200, (path, response.text)
    assert response.headers["content-disposition"].startswith("attachment; filename=")
    return pd.read_csv(io.StringIO(response.text))


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_submit_run_and_read_everything_over_http(
    server: tuple[str, subprocess.Popen[bytes]],
) -> None:
    base, process = server
    with httpx.Client(base_url=base, timeout=30) as client:
        created = client.post("/api/runs", json=SHORT_RUN)
        assert created.status_code == 201, created.text
        run_id = created.json()["id"]

        deadline = time.monotonic() + RUN_TIMEOUT_S
        while (run := client.get(f"/api/runs/{run_id}").json())["status"] not in (
            "succeeded", "failed", "cancelled",
        ):  # fmt: skip
            assert time.monotonic() < deadline, f"run still {run['status']}"
            time.sleep(0.3)
        assert run["status"] == "succeeded", run["error"]
        assert run["progress"] == 1.0 and run["attempt"] == 1
        summary = run["summary"]
        assert summary["return"] < 0 and summary["cost"] == pytest.approx(-summary["return"])
        assert 0 < summary["A_f"] <= 1 and summary["mpc_solves"] > 0
        assert run["environment"]["packages"]

        episodes = client.get(f"/api/runs/{run_id}/episodes").json()
        assert [row["episode"] for row in episodes["items"]] == [0, 1]
        assert all(row["length"] == 15 for row in episodes["items"])
        assert len(episodes["evaluations"]) == 2 and episodes["evaluations"][-1]["has_trace"]

        trace = client.get(f"/api/runs/{run_id}/trace?max_points=2000").json()
        assert trace["original_points"] == 15 and not trace["downsampled"]
        assert len(trace["points"]["l_y"]) == 15 and set(trace["points"]["a"]) <= {0, 1}

        with client.stream("GET", f"/api/runs/{run_id}/events") as stream:
            kinds = [line[7:] for line in stream.iter_lines() if line.startswith("event: ")]
        assert kinds[-1] == "end" and kinds.count("episode") == 2

        runs = csv_frame(client, "/api/runs.csv")
        assert runs["name"].tolist() == ["'=e2e"]
        for column in ("return", "cost", "A_f", "E_mpc", "mpc_solves", "wall_time_s"):
            assert is_numeric_dtype(runs[column]), column
        assert runs["return"].item() < 0
        for path in (f"/api/runs/{run_id}/episodes.csv", f"/api/runs/{run_id}/trace.csv"):
            frame = csv_frame(client, path)
            assert len(frame) in (2, 15)
            assert all(is_numeric_dtype(frame[c]) for c in frame.columns), (path, frame.dtypes)
        compare = csv_frame(client, f"/api/compare.csv?ids={run_id}")
        assert compare["n"].tolist() == [1] and is_numeric_dtype(compare["cost_mean"])

        assert client.get("/").status_code == 200
        assert client.get("/vendor/plotly.min.js").status_code == 200

    workers = children_of(process.pid)
    assert len(workers) == 1
    process.send_signal(signal.SIGTERM)
    assert process.wait(STOP_TIMEOUT_S) == 0
    assert not any(is_alive(pid) for pid in workers)

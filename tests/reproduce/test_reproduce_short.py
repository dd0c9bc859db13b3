"""`empc reproduce --budget short` end to end: queue, run with 2 local workers, resume, report.

The smoke version of the Table I grid (one seed) runs for real: every run must succeed, a second
invocation must find every run finished and redo none, the comparison endpoint must hold the
Table I matrix, and `empc report` must export the sweep's CSVs and render the report.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from worker.config.grids.planning import TABLE_ONE_LEARNERS
from worker.config.grids.table_one import TABLE_ONE_RHO_C, table_one_runs

ROOT = Path(__file__).resolve().parents[2]

pytestmark = [pytest.mark.slow, pytest.mark.timeout(1500)]


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, dict[str, str]]]:
    data_dir = tmp_path_factory.mktemp("reproduce-data")
    env = {**os.environ, "EMPC_DATA_DIR": str(data_dir)}
    env.pop("EMPC_DATABASE_URL", None)
    env.pop("EMPC_API_TOKEN", None)
    port = _free_port()
    log = (data_dir / "server.log").open("wb")
    process = subprocess.Popen(
        [sys.executable, "-m", "worker.cli", "serve", "--port", str(port), "--workers", "0"],
        cwd=ROOT,
        env=env,
        stdout=log,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            assert process.poll() is None, (data_dir / "server.log").read_text()
            with contextlib.suppress(httpx.HTTPError):
                if httpx.get(f"{base}/healthz", timeout=2).status_code == 200:
                    break
            time.sleep(0.3)
        yield base, env
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGTERM)
        process.wait(timeout=30)
        log.close()


def _reproduce(env: dict[str, str]) -> tuple[dict[str, Any], str]:
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "worker.cli",
            "reproduce",
            "--budget",
            "short",
            "--seeds",
            "1",
            "--workers",
            "2",
            "--timeout-s",
            "1200",  # far above its few minutes: it shares 2 cores with another test process
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=1300,
    )
    assert done.returncode == 0, done.stderr[-4000:]
    return json.loads(done.stdout.strip().splitlines()[-1]), done.stderr


def test_short_grid_runs_resumes_and_reports(
    server: tuple[str, dict[str, str]], tmp_path: Path
) -> None:
    base, env = server
    expected = len(table_one_runs("short", 1))

    first, _ = _reproduce(env)
    assert first["runs"] == expected and first["failed"] == 0

    # Resume: everything is finished, so nothing is created or requeued.
    second, log = _reproduce(env)
    assert second["sweep_id"] == first["sweep_id"]
    assert f"{expected} runs (0 new, 0 requeued, {expected} kept)" in log

    runs = httpx.get(
        f"{base}/api/runs", params={"sweep_id": first["sweep_id"], "limit": 500}
    ).json()
    assert runs["total"] == expected
    assert {run["status"] for run in runs["items"]} == {"succeeded"}
    assert all(run["attempt"] == 1 for run in runs["items"]), "a finished run was executed again"

    ids = ",".join(str(run["id"]) for run in runs["items"])
    matrix = httpx.get(f"{base}/api/compare", params={"ids": ids}).json()["matrix"]
    cells = {(cell["algorithm"], cell["rho_c"]) for cell in matrix["cells"]}
    for algorithm in (*TABLE_ONE_LEARNERS, "threshold", "always", "periodic"):
        for rho_c in TABLE_ONE_RHO_C:
            assert (algorithm, rho_c) in cells

    output = tmp_path / "results.md"
    rendered = subprocess.run(
        [
            sys.executable,
            "-m",
            "worker.cli",
            "report",
            "--api",
            base,
            "--sweep",
            str(first["sweep_id"]),
            "--output",
            str(output),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert rendered.returncode == 0, rendered.stderr[-4000:]
    text = output.read_text()
    assert "## Table I under the authors' protocol" in text
    assert "## Paired differences on the test starts" in text
    assert "DDQN+LSTM+PER (final)" in text and "threshold [" in text
    assert (tmp_path / "results" / "runs.csv").exists()
    assert (tmp_path / "results" / "evaluation_episodes.csv").exists()
    assert (tmp_path / "results" / "tradeoff.png").stat().st_size > 10_000

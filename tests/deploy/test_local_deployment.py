"""docker-compose.yml's services run as local processes against a local PostgreSQL.

No Docker engine runs here, so this test takes the commands and environment of the ``api`` and
``worker`` services from the compose file itself, points them at a throwaway PostgreSQL cluster
on loopback, starts the api plus 2 workers, and drains a sweep of 8 short runs through the API:
every run succeeds, each was executed exactly once, and every result is visible through the API.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import httpx
import pytest
import yaml

from tests.deploy.compose_file import interpolate
from tests.pg_cluster import PostgresUnavailable, start_postgres

ROOT = Path(__file__).resolve().parents[2]
STARTUP_TIMEOUT_S = 90.0
DRAIN_TIMEOUT_S = 180.0

pytestmark = [pytest.mark.postgres, pytest.mark.timeout(420)]


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


@pytest.fixture(scope="module")
def postgres_url() -> Iterator[str]:
    try:
        url, stop = start_postgres()
    except PostgresUnavailable as error:
        if os.environ.get("CI"):
            raise
        pytest.skip(f"PostgreSQL binaries missing ({error}); CI installs Debian's postgresql")
    try:
        yield url
    finally:
        stop()


def _service_process(
    service: dict[str, Any], url: str, data_dir: Path, port: int, log: Path
) -> subprocess.Popen[bytes]:
    command = list(service["command"])
    assert command[0] == "empc"
    argv = [sys.executable, "-m", "worker.cli", *command[1:]]
    if "--host" in argv:
        argv[argv.index("--host") + 1] = "127.0.0.1"  # loopback only in tests
    if "--port" in argv:
        argv[argv.index("--port") + 1] = str(port)
    shell = {k: v for k, v in os.environ.items() if k != "EMPC_ALLOWED_HOSTS"}
    compose_env = {k: interpolate(str(v), shell) for k, v in service["environment"].items()}
    env = {**shell, **compose_env}
    env.update(EMPC_DATABASE_URL=url, EMPC_DATA_DIR=str(data_dir), EMPC_API_TOKEN="")
    env["EMPC_CACHE_DIR"] = os.environ.get("EMPC_CACHE_DIR", str(Path.home() / ".cache" / "empc"))
    return subprocess.Popen(
        argv,
        cwd=ROOT,
        env=env,
        stdout=log.open("wb"),
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )


def _stop(process: subprocess.Popen[bytes]) -> None:
    if process.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGTERM)
        try:
            process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait(timeout=10)


def _wait_healthy(base: str, process: subprocess.Popen[bytes], log: Path) -> None:
    deadline = time.monotonic() + STARTUP_TIMEOUT_S
    while time.monotonic() < deadline:
        assert process.poll() is None, f"api exited early:\n{log.read_text()[-3000:]}"
        with contextlib.suppress(httpx.HTTPError):
            if httpx.get(f"{base}/healthz", timeout=2).status_code == 200:
                return
        time.sleep(0.3)
    raise AssertionError(f"api not healthy in {STARTUP_TIMEOUT_S} s:\n{log.read_text()[-3000:]}")


def _check_hosts_the_services_use(services: dict[str, Any], base: str, port: int) -> None:
    """The Host names the compose file reaches the API with are served; another is refused.

    Other containers use the service name (http://api:8000), the healthcheck its own URL, the
    published port the host machine's loopback address."""
    api = services["api"]
    health_url = next(w for w in api["healthcheck"]["test"] if "http://" in w).split("'")[1]
    published = api["ports"][0].rsplit(":", 2)[0]
    hosts = ["api", urlsplit(health_url).hostname, published, "localhost"]
    for host in hosts:
        answer = httpx.get(f"{base}/api/runs", headers={"Host": f"{host}:{port}"}, timeout=10)
        assert answer.status_code == 200, (host, answer.text)
    foreign = httpx.get(f"{base}/api/runs", headers={"Host": "rebind.example"}, timeout=10)
    assert foreign.status_code == 400 and "EMPC_ALLOWED_HOSTS" in foreign.json()["detail"]


def test_api_and_two_workers_drain_a_sweep_on_postgres(postgres_url: str, tmp_path: Path) -> None:
    services = yaml.safe_load((ROOT / "docker-compose.yml").read_text())["services"]
    port = _free_port()
    base = f"http://127.0.0.1:{port}"
    processes: list[subprocess.Popen[bytes]] = []
    logs = {name: tmp_path / f"{name}.log" for name in ("api", "worker-1", "worker-2")}
    try:
        api = _service_process(services["api"], postgres_url, tmp_path, port, logs["api"])
        processes.append(api)
        _wait_healthy(base, api, logs["api"])
        _check_hosts_the_services_use(services, base, port)
        for name in ("worker-1", "worker-2"):
            processes.append(
                _service_process(services["worker"], postgres_url, tmp_path, port, logs[name])
            )

        body = {
            "name": "deploy smoke",
            "algorithms": ["always", "periodic"],
            "rho_c": [0.0, 0.01],
            "seeds": [0, 1],
            "base": {"scenario": {"episode_duration_s": 2.0}},
        }
        created = httpx.post(f"{base}/api/sweeps", json=body, timeout=30)
        assert created.status_code == 201, created.text
        run_ids = [run["id"] for run in created.json()["runs"]]
        assert len(run_ids) == 8

        deadline = time.monotonic() + DRAIN_TIMEOUT_S
        while time.monotonic() < deadline:
            runs = httpx.get(
                f"{base}/api/runs",
                params={"sweep_id": created.json()["sweep"]["id"], "limit": 50},
                timeout=10,
            ).json()["items"]
            if all(run["status"] in ("succeeded", "failed", "cancelled") for run in runs):
                break
            for process, name in zip(processes[1:], ("worker-1", "worker-2"), strict=True):
                assert process.poll() is None, f"{name} exited:\n{logs[name].read_text()[-3000:]}"
            time.sleep(0.5)
        else:
            raise AssertionError(f"sweep did not drain: {[r['status'] for r in runs]}")

        assert sorted(run["id"] for run in runs) == sorted(run_ids)
        for run in runs:
            assert run["status"] == "succeeded", (run["id"], run["error"])
            assert run["attempt"] == 1, f"run {run['id']} was executed {run['attempt']} times"
            assert run["summary"]["A_f"] is not None and run["summary"]["E_mpc"] > 0
            episodes = httpx.get(f"{base}/api/runs/{run['id']}/episodes", timeout=10).json()
            assert [row["episode"] for row in episodes["items"]] == [0]
            trace = httpx.get(f"{base}/api/runs/{run['id']}/trace", timeout=10)
            assert trace.status_code == 200 and trace.json()["original_points"] == 10
    finally:
        for process in reversed(processes):
            _stop(process)

"""A real ``empc serve`` process for the browser tests, and the chromium check."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

ROOT = Path(__file__).resolve().parents[2]
CHROMIUM_PATH = Path("/usr/bin/chromium")
SERVER_START_TIMEOUT_S = 60.0
SERVER_STOP_TIMEOUT_S = 15.0


def require_chromium() -> None:
    if CHROMIUM_PATH.exists():
        return
    if os.environ.get("CI"):
        pytest.fail(f"{CHROMIUM_PATH} is missing and CI is set: browser tests must run in CI")
    pytest.skip(
        f"{CHROMIUM_PATH} is missing (apt-get install chromium); set CI=true to make this fail"
    )


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


class ServerProcess:
    """``python -m worker.cli serve`` in its own process group, stopped with SIGTERM."""

    def __init__(
        self,
        data_dir: Path,
        log_path: Path,
        env_extra: dict[str, str] | None = None,
        workers: int = 1,
    ) -> None:
        self.port = _free_port()
        self.data_dir = data_dir
        self.base_url = f"http://127.0.0.1:{self.port}"
        self.log_path = log_path
        env = dict(os.environ)
        for inherited in ("EMPC_DATABASE_URL", "EMPC_API_TOKEN", "EMPC_FRONTEND_DIR"):
            env.pop(inherited, None)  # the test decides these, not the developer's shell
        env.update({"EMPC_DATA_DIR": str(data_dir), **(env_extra or {})})
        self._log = log_path.open("wb")
        self.process = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "worker.cli",
                "serve",
                "--host",
                "127.0.0.1",  # loopback only, whatever the default becomes
                "--port",
                str(self.port),
                "--workers",
                str(workers),
            ],
            cwd=ROOT,
            env=env,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            start_new_session=True,  # its own group: the embedded workers stop with it
        )

    def wait_ready(self) -> None:
        deadline = time.monotonic() + SERVER_START_TIMEOUT_S
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(
                    f"server exited with {self.process.returncode}:\n{self.log_tail()}"
                )
            try:
                if httpx.get(f"{self.base_url}/healthz", timeout=2.0).status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            time.sleep(0.2)
        raise RuntimeError(
            f"server did not answer /healthz within {SERVER_START_TIMEOUT_S} s:\n{self.log_tail()}"
        )

    def log_tail(self, chars: int = 4000) -> str:
        self._log.flush()
        return self.log_path.read_text(errors="replace")[-chars:]

    def stop(self) -> None:
        if self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGTERM)
            try:
                self.process.wait(SERVER_STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                os.killpg(self.process.pid, signal.SIGKILL)
                self.process.wait(SERVER_STOP_TIMEOUT_S)
        self._log.close()


def start_server(
    tmp_path_factory: pytest.TempPathFactory,
    env_extra: dict[str, str] | None = None,
    workers: int = 1,
) -> Iterator[ServerProcess]:
    """A ready server on a new, empty database; ``workers=0``: submitted runs stay queued."""
    require_chromium()
    workdir = tmp_path_factory.mktemp("browser-server")
    process = ServerProcess(workdir / "data", workdir / "server.log", env_extra, workers)
    try:
        process.wait_ready()
        yield process
    finally:
        process.stop()

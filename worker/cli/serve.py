"""``empc serve``: the API and dashboard under uvicorn, plus N embedded worker processes.

The schema is upgraded once before anything starts. Workers are separate processes
(``python -m worker.cli worker``) sharing the database with the server; a worker that exits
unexpectedly is restarted (at most once per ``WORKER_RESTART_DELAY_S``). On shutdown (Ctrl-C,
SIGTERM) uvicorn stops first, then every worker gets SIGTERM and time to hand its run back.
"""

from __future__ import annotations

import argparse
import ctypes
import logging
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from types import FrameType

import uvicorn
from sqlalchemy.exc import SQLAlchemyError

from backend.settings import ServerSettings, get_server_settings
from db.engine import database_url_for_display, upgrade_to_head

logger = logging.getLogger("empc.serve")

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8000
WORKER_RESTART_DELAY_S = 5.0
SUPERVISE_INTERVAL_S = 1.0
WORKER_STOP_EXTRA_S = 10.0  # beyond the workers' own shutdown grace, before SIGKILL
PR_SET_PDEATHSIG = 1  # linux/prctl.h
REPO_ROOT = Path(__file__).resolve().parent.parent


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--host", default=DEFAULT_HOST, help="Interface to bind (default 127.0.0.1)."
    )
    parser.add_argument("--port", type=int, default=DEFAULT_PORT, help="TCP port (default 8000).")
    parser.add_argument(
        "--workers",
        type=int,
        default=1,
        help="Embedded worker processes (default 1; 0 = run `empc worker` separately).",
    )
    parser.add_argument(
        "--log-level", default="info", choices=["debug", "info", "warning", "error"]
    )


def worker_command() -> list[str]:
    return [sys.executable, "-m", "worker.cli", "worker"]


class WorkerPool:
    """Child worker processes, restarted when they die, stopped with SIGTERM then SIGKILL."""

    def __init__(
        self,
        count: int,
        command: Sequence[str],
        stop_timeout_s: float,
        restart_delay_s: float = WORKER_RESTART_DELAY_S,
    ) -> None:
        self.count = count
        self.command = list(command)
        self.stop_timeout_s = stop_timeout_s
        self.restart_delay_s = restart_delay_s
        self.restarts = 0
        self.processes: list[subprocess.Popen[bytes]] = []
        self._stopping = threading.Event()
        self._spawn_lock = threading.Lock()  # no restart can slip in once stopping began
        self._supervisor: threading.Thread | None = None
        self._last_start: list[float] = []

    def start(self) -> None:
        for index in range(self.count):
            self.processes.append(self._spawn(index))
            self._last_start.append(time.monotonic())
        if self.count:
            self._supervisor = threading.Thread(
                target=self._supervise, name="worker-supervisor", daemon=True
            )
            self._supervisor.start()

    def _spawn(self, index: int) -> subprocess.Popen[bytes]:
        env = dict(os.environ)
        # Workers must import this checkout's packages even when started from elsewhere.
        env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO_ROOT), env.get("PYTHONPATH")) if p)
        process = subprocess.Popen(self.command, env=env, preexec_fn=_detach_from_terminal_signals)
        logger.info("worker %d started (pid %d)", index, process.pid)
        return process

    def _supervise(self) -> None:
        while not self._stopping.wait(SUPERVISE_INTERVAL_S):
            for index, process in enumerate(self.processes):
                code = process.poll()
                if code is None:
                    continue
                if time.monotonic() - self._last_start[index] < self.restart_delay_s:
                    continue  # crash loop: wait before trying again
                with self._spawn_lock:
                    if self._stopping.is_set():
                        return
                    logger.warning(
                        "worker %d (pid %d) exited with %s; restarting", index, process.pid, code
                    )
                    self.processes[index] = self._spawn(index)
                    self._last_start[index] = time.monotonic()
                    self.restarts += 1

    def stop(self) -> None:
        with self._spawn_lock:
            self._stopping.set()
        # The supervisor thread is joined only after the workers are gone: workers it restarted
        # get SIGTERM from the kernel when it exits (PR_SET_PDEATHSIG is per thread), and that
        # must not become a second signal.
        for process in self.processes:
            if process.poll() is None:
                process.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + self.stop_timeout_s
        for process in self.processes:
            try:
                process.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                logger.warning("worker pid %d did not stop in time; killing it", process.pid)
                process.kill()
                process.wait()
        if self._supervisor is not None:
            self._supervisor.join()


def _detach_from_terminal_signals() -> None:
    """Runs in the child before exec: own process group, and die with the server.

    Ctrl-C in the terminal then reaches only the server, which stops the workers with one
    SIGTERM (a second signal would make a worker drop its run at once). On Linux the kernel
    sends SIGTERM to the worker when the thread that started it ends, so a server killed
    without a chance to stop its workers (SIGKILL, crash) does not leave them behind.
    """
    os.setpgid(0, 0)
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


def _keep_running_after_signal(signum: int, _frame: FrameType | None) -> None:
    """uvicorn re-raises SIGINT/SIGTERM after its shutdown; this lets ``serve`` stop the workers."""
    logger.info("received %s: stopping", signal.Signals(signum).name)


def serve(
    settings: ServerSettings, host: str, port: int, workers: int, log_level: str = "info"
) -> int:
    from backend.app import create_app

    logging.basicConfig(
        level=log_level.upper(), format="%(asctime)s %(name)s %(levelname)s %(message)s"
    )
    logging.getLogger("alembic").setLevel(logging.WARNING)  # one line per plugin otherwise
    url = settings.resolved_database_url
    logger.info("database %s", database_url_for_display(url))
    try:
        upgrade_to_head(url)
    except (SQLAlchemyError, OSError) as error:
        print(f"empc serve: cannot prepare the database {database_url_for_display(url)}: {error}",
              file=sys.stderr)  # fmt: skip
        return 1
    app = create_app(settings, bind_host=host)
    server = uvicorn.Server(
        uvicorn.Config(app, host=host, port=port, log_level=log_level, timeout_graceful_shutdown=5)
    )
    pool = WorkerPool(
        workers, worker_command(), settings.worker_shutdown_grace_s + WORKER_STOP_EXTRA_S
    )
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, _keep_running_after_signal)
    pool.start()
    try:
        logger.info(
            "starting the dashboard at http://%s:%d/ with %d worker(s)", host, port, workers
        )
        server.run()
    finally:
        pool.stop()
    return 0 if server.started else 1


def main(args: argparse.Namespace) -> int:
    if args.workers < 0:
        print("--workers: must be >= 0", file=sys.stderr)
        return 2
    if not 0 < args.port < 65536:
        print("--port: must be between 1 and 65535", file=sys.stderr)
        return 2
    return serve(get_server_settings(), args.host, args.port, args.workers, args.log_level)

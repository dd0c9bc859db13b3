"""A throwaway PostgreSQL cluster on a free loopback port, for tests.

``start_postgres()`` runs Debian's ``initdb`` and ``postgres`` (as the ``postgres`` OS user when
the tests run as root, since PostgreSQL refuses to run as root), with the data directory and unix
sockets in a fresh temporary folder, listening on 127.0.0.1 only, durability off (it is thrown
away). It returns the SQLAlchemy URL and a ``stop()`` that shuts the server down and deletes the
folder. ``create_database(url, name)`` makes an extra database in the same cluster.
"""

from __future__ import annotations

import glob
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

POSTGRES_BIN_GLOB = "/usr/lib/postgresql/*/bin"
STARTUP_TIMEOUT_S = 30.0
STOP_TIMEOUT_S = 15.0
OS_USER = "postgres"
DB_USER = "empc"


class PostgresUnavailable(RuntimeError):
    """The PostgreSQL server binaries are not installed."""


def find_postgres_bin() -> Path | None:
    candidates = sorted(
        glob.glob(POSTGRES_BIN_GLOB),
        key=lambda p: int(Path(p).parent.name) if Path(p).parent.name.isdigit() else 0,
    )
    for candidate in reversed(candidates):
        if (Path(candidate) / "initdb").exists() and (Path(candidate) / "postgres").exists():
            return Path(candidate)
    return None


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def _as_server_user(command: list[str]) -> list[str]:
    if os.geteuid() != 0:
        return command
    return ["runuser", "-u", OS_USER, "--", *command]


def start_postgres() -> tuple[str, Callable[[], None]]:
    """Start a cluster; returns (``postgresql+psycopg://...`` URL of database ``empc``, stop)."""
    bin_dir = find_postgres_bin()
    if bin_dir is None:
        raise PostgresUnavailable(f"no initdb/postgres under {POSTGRES_BIN_GLOB}")
    root = Path(tempfile.mkdtemp(prefix="empc-pg-"))
    data_dir = root / "data"
    if os.geteuid() == 0:
        shutil.chown(root, user=OS_USER, group=OS_USER)
    os.chmod(root, 0o755)
    subprocess.run(
        _as_server_user(
            [
                str(bin_dir / "initdb"),
                "-D",
                str(data_dir),
                "-U",
                DB_USER,
                "-A",
                "trust",
                "-E",
                "UTF8",
                "--no-sync",
            ]
        ),
        check=True,
        capture_output=True,
        text=True,
    )
    port = _free_port()
    log_path = root / "server.log"
    server = subprocess.Popen(
        _as_server_user(
            [
                str(bin_dir / "postgres"),
                "-D",
                str(data_dir),
                "-h",
                "127.0.0.1",
                "-p",
                str(port),
                "-k",
                str(root),
                "-c",
                "fsync=off",
                "-c",
                "synchronous_commit=off",
                "-c",
                "full_page_writes=off",
                "-c",
                "max_connections=200",
                "-c",
                "shared_buffers=32MB",
            ]
        ),
        stdout=subprocess.DEVNULL,
        stderr=open(log_path, "w"),  # noqa: SIM115 (closed with the process)
        start_new_session=True,
    )
    url = f"postgresql+psycopg://{DB_USER}@127.0.0.1:{port}/postgres"

    def stop() -> None:
        if server.poll() is None:
            # SIGQUIT: PostgreSQL's "immediate" shutdown, no checkpoint (a throwaway cluster).
            os.killpg(server.pid, signal.SIGQUIT)
            try:
                server.wait(STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                os.killpg(server.pid, signal.SIGKILL)
                server.wait(STOP_TIMEOUT_S)
        shutil.rmtree(root, ignore_errors=True)

    deadline = time.monotonic() + STARTUP_TIMEOUT_S
    import psycopg

    while True:
        try:
            with psycopg.connect(
                f"host=127.0.0.1 port={port} user={DB_USER} dbname=postgres", connect_timeout=2
            ):
                break
        except psycopg.OperationalError:
            if server.poll() is not None or time.monotonic() > deadline:
                log_text = log_path.read_text() if log_path.exists() else ""
                stop()
                raise RuntimeError(
                    f"PostgreSQL did not start on port {port}:\n{log_text[-2000:]}"
                ) from None
            time.sleep(0.1)
    create_database(url, "empc")
    return url.rsplit("/", 1)[0] + "/empc", stop


def create_database(url: str, name: str) -> str:
    """Create database ``name`` in the cluster of ``url``; returns its URL."""
    import psycopg
    from sqlalchemy.engine import make_url

    parsed = make_url(url)
    with psycopg.connect(
        host=parsed.host, port=parsed.port, user=parsed.username, dbname="postgres", autocommit=True
    ) as connection:
        connection.execute(f'CREATE DATABASE "{name}"')
    return parsed.set(database=name).render_as_string(hide_password=False)

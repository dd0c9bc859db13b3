"""Token, CORS, body limit, database trouble (503, never 500) and hostile stored values."""

from __future__ import annotations

import argparse
import json
import signal
import sqlite3
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import Engine, text

from backend.app import create_app
from db.engine import write_session
from tests.api.conftest import TOKEN, make_settings, store_finished_run
from worker.cli import serve as server


@pytest.fixture
def token_client(data_dir: Path, engine: Engine) -> Iterator[TestClient]:
    settings = make_settings(data_dir).model_copy(update={"api_token": TOKEN})
    with TestClient(create_app(settings, engine)) as client:
        yield client


def test_mutations_need_the_bearer_token(token_client: TestClient, engine: Engine) -> None:
    body = {"algorithm": "always"}
    missing = token_client.post("/api/runs", json=body)
    assert missing.status_code == 401
    assert missing.headers["www-authenticate"] == "Bearer"
    wrong = token_client.post("/api/runs", json=body, headers={"Authorization": "Bearer nope"})
    assert wrong.status_code == 401
    basic = token_client.post("/api/runs", json=body, headers={"Authorization": f"Basic {TOKEN}"})
    assert basic.status_code == 401
    unicode = token_client.post(
        "/api/runs", json=body, headers={"Authorization": "Bearer \u00e4".encode()}
    )
    assert unicode.status_code == 401
    assert token_client.get("/api/runs").json()["total"] == 0

    good = {"Authorization": f"Bearer {TOKEN}"}
    created = token_client.post("/api/runs", json=body, headers=good)
    assert created.status_code == 201
    run_id = created.json()["id"]
    assert token_client.post(f"/api/runs/{run_id}/cancel").status_code == 401
    assert token_client.post(f"/api/runs/{run_id}/clone").status_code == 401
    assert token_client.post(f"/api/runs/{run_id}/evaluations", json={}).status_code == 401
    assert token_client.delete(f"/api/runs/{run_id}").status_code == 401
    assert token_client.post("/api/sweeps", json={}).status_code == 401  # auth before validation
    assert token_client.post(f"/api/runs/{run_id}/cancel", headers=good).status_code == 200
    assert token_client.delete(f"/api/runs/{run_id}", headers=good).status_code == 204
    # Reads stay open.
    assert token_client.get("/api/runs").status_code == 200
    assert token_client.get("/healthz").json()["auth_required"] is True


def test_cors_is_off_by_default(client: TestClient) -> None:
    response = client.get("/api/runs", headers={"Origin": "http://evil.example"})
    assert response.status_code == 200
    assert "access-control-allow-origin" not in response.headers
    preflight = client.options(
        "/api/runs",
        headers={"Origin": "http://evil.example", "Access-Control-Request-Method": "POST"},
    )
    assert "access-control-allow-origin" not in preflight.headers


def test_cors_allows_only_configured_origins(data_dir: Path, engine: Engine) -> None:
    settings = make_settings(data_dir, cors_origins=["http://lab.example"])
    with TestClient(create_app(settings, engine)) as client:
        allowed = client.get("/api/runs", headers={"Origin": "http://lab.example"})
        assert allowed.headers["access-control-allow-origin"] == "http://lab.example"
        other = client.get("/api/runs", headers={"Origin": "http://evil.example"})
        assert "access-control-allow-origin" not in other.headers


def test_bodies_over_one_mebibyte_get_413(client: TestClient) -> None:
    padding = "x" * (1 << 20)
    declared = client.post(
        "/api/runs", content=json.dumps({"algorithm": "always", "name": padding}),
        headers={"content-type": "application/json"},
    )  # fmt: skip
    assert declared.status_code == 413
    assert "larger than 1048576" in declared.json()["detail"]

    def chunks() -> Iterator[bytes]:  # no Content-Length: counted while it arrives
        yield b'{"algorithm": "always", "name": "'
        for _ in range(20):
            yield b"y" * 65536
        yield b'"}'

    chunked = client.post(
        "/api/runs", content=chunks(), headers={"content-type": "application/json"}
    )
    assert chunked.status_code == 413
    assert client.get("/api/runs").json()["total"] == 0
    just_under = client.post("/api/runs", json={"algorithm": "always", "name": "ok"})
    assert just_under.status_code == 201


def test_locked_database_gives_503_with_retry_after(data_dir: Path) -> None:
    settings = make_settings(data_dir, api_busy_timeout_ms=100, retry_after_s=3)
    app = create_app(settings)
    holder = sqlite3.connect(data_dir / "empc.sqlite3", isolation_level=None)
    try:
        holder.execute("BEGIN IMMEDIATE")  # another process holds the write lock
        with TestClient(app) as client:
            response = client.post("/api/runs", json={"algorithm": "always"})
            assert response.status_code == 503
            assert response.headers["retry-after"] == "3"
            assert "locked" in response.json()["detail"]
            assert client.get("/api/runs").status_code == 200  # WAL: readers go on
    finally:
        holder.execute("ROLLBACK")
        holder.close()


@pytest.mark.parametrize(
    "url",
    [
        "postgresql+psycopg://nobody@127.0.0.1:1/empc?connect_timeout=1",  # nothing listens
        "sqlite:///{data_dir}/not-migrated.sqlite3",  # no schema yet
        "sqlite:///{data_dir}/garbage.sqlite3",  # not a database file
    ],
)
def test_unreachable_database_gives_503_never_500(data_dir: Path, url: str) -> None:
    (data_dir / "garbage.sqlite3").write_bytes(b"this is not a database" * 100)
    settings = make_settings(data_dir).model_copy(
        update={"database_url": url.format(data_dir=data_dir)}
    )
    with TestClient(create_app(settings), raise_server_exceptions=False) as client:
        for method, path in [("GET", "/healthz"), ("GET", "/api/runs"), ("GET", "/api/runs/1"),
                             ("POST", "/api/runs"), ("GET", "/api/runs.csv")]:  # fmt: skip
            body = {"algorithm": "always"} if method == "POST" else None
            response = client.request(method, path, json=body)
            assert response.status_code == 503, (path, response.text)
            assert response.headers["retry-after"] == "2"


def strict_json(text: str) -> object:
    """Parse JSON that must not contain NaN or Infinity (which Python's parser would accept)."""

    def refuse(constant: str) -> None:
        raise AssertionError(f"non-standard JSON constant {constant}")

    return json.loads(text, parse_constant=refuse)


def test_hostile_stored_values_still_serialise(client: TestClient, engine: Engine) -> None:
    run_id = store_finished_run(engine, name="=cmd|' /C calc'!A0")
    with write_session(engine) as session:  # values no API call could store
        session.execute(
            text(
                "UPDATE runs SET cost = :inf, return_value = :ninf, outcome_ok = :inf, "
                "config = :config, tags = :tags, environment = :env, evaluation = :evaluation "
                "WHERE id = :id"
            ),
            {"inf": float("inf"), "ninf": float("-inf"), "id": run_id,
             "config": '{"algorithm": "always", "rho_c": NaN, "total_steps": Infinity}',
             "tags": '"not a list"', "env": "[1, 2]",
             "evaluation": '{"action_selection": 3, "models": {"final": {"x0": {"cost": NaN}}}}'},
        )  # fmt: skip
    for path in [f"/api/runs/{run_id}", "/api/runs", f"/api/compare?ids={run_id}", "/api/runs.csv",
                 f"/api/runs/{run_id}/evaluations"]:  # fmt: skip
        response = client.get(path)
        assert response.status_code == 200, path
        if path.endswith(".csv"):
            assert "inf" not in response.text.lower()
            continue
        assert strict_json(response.text) is not None, path
    run = client.get(f"/api/runs/{run_id}").json()
    assert run["summary"]["cost"] is None and run["summary"]["return"] is None
    assert run["config"]["rho_c"] is None and run["tags"] == [] and run["environment"] is None
    assert run["action_selection"] is None and run["summary"]["outcome_ok"] is None
    assert run["evaluation"]["models"]["final"]["x0"]["cost"] is None


def test_serve_binds_loopback_by_default() -> None:
    parser = argparse.ArgumentParser()
    server.add_arguments(parser)
    args = parser.parse_args([])
    assert (args.host, args.port, args.workers) == ("127.0.0.1", 8000, 1)
    assert server.main(parser.parse_args(["--workers", "-1"])) == 2


@pytest.mark.timeout(30)
def test_worker_pool_restarts_dead_workers_and_kills_stubborn_ones() -> None:
    crashing = server.WorkerPool(
        1, [sys.executable, "-c", "raise SystemExit(3)"], stop_timeout_s=5, restart_delay_s=0.1
    )
    crashing.start()
    deadline = time.monotonic() + 15
    while crashing.restarts < 2 and time.monotonic() < deadline:
        time.sleep(0.1)
    crashing.stop()
    assert crashing.restarts >= 2

    ignores_sigterm = (
        "import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); time.sleep(60)"
    )
    stubborn = server.WorkerPool(1, [sys.executable, "-c", ignores_sigterm], stop_timeout_s=1.0)
    stubborn.start()
    time.sleep(0.5)  # let it install its handler
    started = time.monotonic()
    stubborn.stop()
    assert time.monotonic() - started < 10
    assert stubborn.processes[0].returncode == -signal.SIGKILL


def test_serve_reports_an_unusable_database(
    data_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    settings = make_settings(data_dir).model_copy(
        update={"database_url": "postgresql+psycopg://nobody@127.0.0.1:1/empc?connect_timeout=1"}
    )
    assert server.serve(settings, "127.0.0.1", 1, workers=0) == 1
    assert "cannot prepare the database" in capsys.readouterr().err

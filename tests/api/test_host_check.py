"""The Host check (DNS rebinding) and the Origin check of writes, on the real app.

The clients here use the product's default hosts: ``make_settings`` lets the other API tests'
TestClient send its own ``Host: testserver``; these tests set ``allowed_hosts`` themselves.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from pydantic import ValidationError
from sqlalchemy import Engine

from backend.app import create_app
from backend.settings import ServerSettings
from tests.api.conftest import config_dict, make_settings

FOREIGN_HOST = "rebind.attacker.example:8798"
RUN_BODY = config_dict("always")


@pytest.fixture
def loopback(data_dir: Path, engine: Engine) -> Iterator[TestClient]:
    """The product default (no EMPC_ALLOWED_HOSTS), served on 127.0.0.1."""
    settings = make_settings(data_dir, allowed_hosts=[])
    with TestClient(create_app(settings, engine), base_url="http://127.0.0.1:8000") as client:
        yield client


def test_foreign_host_gets_400_naming_the_setting_on_reads_and_writes(loopback: TestClient) -> None:
    read = loopback.get("/api/runs", headers={"Host": FOREIGN_HOST})
    write = loopback.post(
        "/api/runs",
        json=RUN_BODY,
        headers={"Host": FOREIGN_HOST, "Origin": f"http://{FOREIGN_HOST}"},
    )
    for response in (read, write):
        assert response.status_code == 400, response.text
        assert "EMPC_ALLOWED_HOSTS" in response.json()["detail"]
        assert FOREIGN_HOST in response.json()["detail"]
    # Nothing was queued by the refused write.
    assert loopback.get("/api/runs").json()["items"] == []


@pytest.mark.parametrize(
    "path", ["/", "/index.html", "/healthz", "/openapi.json", "/api/runs/1/events", "/nowhere"]
)
def test_every_path_is_checked(loopback: TestClient, path: str) -> None:
    """Static files, the event stream and unknown paths too: 400 before any route runs."""
    assert loopback.get(path, headers={"Host": FOREIGN_HOST}).status_code == 400


@pytest.mark.parametrize(
    "host", ["localhost:8000", "127.0.0.1:8000", "[::1]:8000", "LOCALHOST", "127.0.0.1"]
)
def test_default_hosts_are_served(loopback: TestClient, host: str) -> None:
    assert loopback.get("/api/runs", headers={"Host": host}).status_code == 200


def test_missing_or_lookalike_host_is_refused(loopback: TestClient) -> None:
    for host in ("", "localhost.attacker.example", "127.0.0.1.nip.io:8000", "[::1"):
        assert loopback.get("/healthz", headers={"Host": host}).status_code == 400, host


def test_configured_and_bound_hosts_are_served(data_dir: Path, engine: Engine) -> None:
    settings = ServerSettings.model_validate(
        {"data_dir": data_dir, "allowed_hosts": "lab.example, api"}
    )
    assert settings.allowed_hosts == ["lab.example", "api"]
    app = create_app(settings, engine, bind_host="10.1.2.3")
    with TestClient(app, base_url="http://127.0.0.1") as client:
        for host in ("lab.example", "lab.example:443", "api:8000", "10.1.2.3:8000", "localhost"):
            assert client.get("/healthz", headers={"Host": host}).status_code == 200, host
        assert client.get("/healthz", headers={"Host": "other.example"}).status_code == 400


def test_ipv6_bind_host_is_served(data_dir: Path, engine: Engine) -> None:
    app = create_app(make_settings(data_dir, allowed_hosts=[]), engine, bind_host="fd00::5")
    with TestClient(app, base_url="http://127.0.0.1") as client:
        assert client.get("/healthz", headers={"Host": "[fd00::5]:8000"}).status_code == 200


def test_allowed_hosts_from_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("EMPC_ALLOWED_HOSTS", "proxy.lab.example,,empc-api ")
    assert ServerSettings().allowed_hosts == ["proxy.lab.example", "empc-api"]
    monkeypatch.setenv("EMPC_ALLOWED_HOSTS", "https://proxy.lab.example/")
    with pytest.raises(ValidationError, match="allowed_hosts"):
        ServerSettings()


def test_star_answers_any_host_but_writes_still_check_origin(
    data_dir: Path, engine: Engine
) -> None:
    app = create_app(make_settings(data_dir, allowed_hosts=["*"]), engine)
    with TestClient(app, base_url="http://127.0.0.1") as client:
        assert client.get("/healthz", headers={"Host": "any.example"}).status_code == 200
        foreign = client.post(
            "/api/runs",
            json=RUN_BODY,
            headers={"Host": "any.example", "Origin": "http://evil.example"},
        )
        assert foreign.status_code == 403


def test_foreign_origin_on_a_write_gets_403(loopback: TestClient) -> None:
    for origin in ("http://evil.example", "null", "http://127.0.0.1.evil.example:8000"):
        refused = loopback.post("/api/runs", json=RUN_BODY, headers={"Origin": origin})
        assert refused.status_code == 403, origin
        assert "Origin" in refused.json()["detail"]
    assert (
        loopback.delete("/api/runs/1", headers={"Origin": "http://evil.example"}).status_code == 403
    )
    assert loopback.get("/api/runs").json()["items"] == []
    # Reads are not writes: a foreign Origin reads (CORS decides what the page may see).
    assert loopback.get("/api/runs", headers={"Origin": "http://evil.example"}).status_code == 200


def test_own_and_allowed_origins_write(data_dir: Path, engine: Engine) -> None:
    settings = make_settings(
        data_dir, allowed_hosts=["lab.example"], cors_origins=["http://notebook.example:8888"]
    )
    with TestClient(create_app(settings, engine), base_url="http://127.0.0.1:8000") as client:
        for origin in (
            "http://127.0.0.1:8000",  # the dashboard's own page
            "http://localhost:8000",
            "https://lab.example",  # behind a TLS proxy on an allowed name
            "http://notebook.example:8888",  # a configured CORS origin
        ):
            created = client.post("/api/runs", json=RUN_BODY, headers={"Origin": origin})
            assert created.status_code == 201, (origin, created.text)
        # No Origin at all (curl, the Python client): unaffected.
        assert client.post("/api/runs", json=RUN_BODY).status_code == 201


def test_openapi_states_400_on_every_operation_and_403_on_writes(loopback: TestClient) -> None:
    paths = loopback.get("/openapi.json").json()["paths"]
    operations = [(m, op) for item in paths.values() for m, op in item.items()]
    assert len(operations) > 20
    for method, operation in operations:
        assert "EMPC_ALLOWED_HOSTS" in operation["responses"]["400"]["description"]
        is_write = method in ("post", "put", "patch", "delete")
        assert ("Origin" in operation["responses"].get("403", {}).get("description", "")) == (
            is_write
        ), (method, operation["operationId"])


def test_empc_serve_answers_the_host_it_binds(
    data_dir: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``empc serve --host NAME`` adds NAME to the served hosts (uvicorn itself not started)."""
    from worker.cli import serve as server

    apps: list[Any] = []

    class NotStarted:
        started = True

        def __init__(self, config: Any) -> None:
            apps.append(config.app)

        def run(self) -> None:
            pass

    monkeypatch.setattr(server.uvicorn, "Server", NotStarted)
    monkeypatch.setattr(server.signal, "signal", lambda *_: None)  # keep pytest's handlers
    settings = make_settings(data_dir, allowed_hosts=[])
    assert server.serve(settings, "lab-box.local", 8000, workers=0) == 0
    with TestClient(apps[0], base_url="http://lab-box.local:8000") as client:
        assert client.get("/healthz").status_code == 200
        assert client.get("/healthz", headers={"Host": "other-box.local"}).status_code == 400

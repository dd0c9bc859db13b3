"""The API on PostgreSQL: the queries that differ by dialect (text search, tags, sorting, ids)."""

from __future__ import annotations

import io
import itertools
import os
from collections.abc import Iterator
from pathlib import Path

import pandas as pd
import pytest
from fastapi.testclient import TestClient
from pandas.api.types import is_numeric_dtype
from sqlalchemy import Engine

from backend.app import create_app
from db.engine import make_engine, upgrade_to_head
from tests.api.conftest import make_settings, store_finished_run
from tests.pg_cluster import PostgresUnavailable, create_database, start_postgres

pytestmark = pytest.mark.postgres
_database_numbers = itertools.count()


@pytest.fixture(scope="module")
def cluster_url() -> Iterator[str]:
    try:
        url, stop = start_postgres()
    except PostgresUnavailable as missing:
        if os.environ.get("CI"):
            pytest.fail(f"CI is set but PostgreSQL is not installed: {missing}")
        pytest.skip(f"PostgreSQL server binaries not installed ({missing})")
    try:
        yield url
    finally:
        stop()


@pytest.fixture
def pg_client(cluster_url: str, data_dir: Path) -> Iterator[tuple[TestClient, Engine]]:
    url = create_database(cluster_url, f"api_{os.getpid()}_{next(_database_numbers)}")
    engine = make_engine(url)
    upgrade_to_head(engine)
    settings = make_settings(data_dir).model_copy(update={"database_url": url})
    try:
        with TestClient(create_app(settings, engine)) as client:
            yield client, engine
    finally:
        engine.dispose()


@pytest.mark.timeout(120)
def test_runs_on_postgres(pg_client: tuple[TestClient, Engine]) -> None:
    client, engine = pg_client
    a = store_finished_run(engine, algorithm="ddqn", name="Alpha 100%", tags=("paper",),
                           trace_steps=5000)  # fmt: skip
    b = store_finished_run(engine, algorithm="ppo", name="beta", tags=("x",), seed=1)
    queued = client.post("/api/runs", json={"algorithm": "always", "name": "gamma_1"}).json()["id"]

    def ids(query: str) -> list[int]:
        response = client.get(f"/api/runs?{query}")
        assert response.status_code == 200, response.text
        return [run["id"] for run in response.json()["items"]]

    assert ids("") == [queued, b, a]
    assert ids("q=ALPHA") == [a] and ids("q=100%25") == [a] and ids("q=gamma_1") == [queued]
    assert ids("q=m_a") == [] and ids("q=a%251") == []  # _ and % are literal, not wildcards
    assert ids("tag=paper") == [a] and ids("tag=pap") == []
    assert ids("sort=name") == [a, b, queued]
    assert ids("sort=-cost")[-1] == queued  # missing values last
    assert ids("status=succeeded&algorithm=ppo") == [b]
    assert client.get("/api/runs/99999999").status_code == 404

    compare = client.get(f"/api/compare?ids={a},{b}").json()
    assert {cell["algorithm"] for cell in compare["matrix"]["cells"]} == {"ddqn", "ppo"}
    trace = client.get(f"/api/runs/{a}/trace?max_points=500&fields=l_y").json()
    assert trace["original_points"] == 5000 and trace["returned_points"] <= 500
    frame = pd.read_csv(io.StringIO(client.get("/api/runs.csv").text))
    assert is_numeric_dtype(frame["cost"]) and len(frame) == 3
    assert client.delete(f"/api/runs/{a}").status_code == 204
    assert ids("") == [queued, b]

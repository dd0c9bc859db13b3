"""The queue priority in the API: submitted, returned, cloned, documented; set by reproduce."""

from __future__ import annotations

from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import Engine

from db import queue
from db.queue import check_priority
from worker.config import RunConfig
from worker.config.grids.planning import planned_priority
from worker.config.grids.table_one import table_one_runs


def fields_of(response: Any) -> list[str]:
    return [error["field"] for error in response.json()["detail"]]


def test_submitted_priority_is_stored_and_returned(client: TestClient, engine: Engine) -> None:
    response = client.post("/api/runs", json={"algorithm": "always", "priority": 42})
    assert response.status_code == 201
    run = response.json()
    assert run["priority"] == 42 and run["status"] == "queued"
    assert "priority" not in run["config"]  # a queue setting, not part of the RunConfig
    assert client.get(f"/api/runs/{run['id']}").json()["priority"] == 42
    listed = client.get("/api/runs").json()["items"]
    assert [item["priority"] for item in listed] == [42]
    default = client.post("/api/runs", json={"algorithm": "always"})
    assert default.status_code == 201 and default.json()["priority"] == 0
    # The worker claims the higher priority first, though it was queued first here.
    lease = queue.claim(engine, "w", lease_s=30.0)
    assert lease is not None and lease.run_id == run["id"]


@pytest.mark.parametrize("bad", [1_000_001, -1_000_001, 1.5, "7", True, None])
def test_bad_priority_is_a_422_naming_the_field(client: TestClient, bad: object) -> None:
    response = client.post("/api/runs", json={"algorithm": "always", "priority": bad})
    assert response.status_code == 422
    assert fields_of(response) == ["priority"]
    assert client.get("/api/runs").json()["total"] == 0


def test_bounds_and_integral_numbers_are_taken(client: TestClient) -> None:
    for sent, stored in ((1_000_000, 1_000_000), (-1_000_000, -1_000_000), (3.0, 3)):
        response = client.post("/api/runs", json={"algorithm": "always", "priority": sent})
        assert response.status_code == 201, response.text
        assert response.json()["priority"] == stored


def test_clone_keeps_the_source_priority_unless_given(client: TestClient) -> None:
    source = client.post("/api/runs", json={"algorithm": "always", "priority": 9}).json()
    kept = client.post(f"/api/runs/{source['id']}/clone", json={})
    assert kept.status_code == 201 and kept.json()["priority"] == 9
    changed = client.post(f"/api/runs/{source['id']}/clone", json={"priority": -2})
    assert changed.status_code == 201 and changed.json()["priority"] == -2
    refused = client.post(f"/api/runs/{source['id']}/clone", json={"priority": 10**7})
    assert refused.status_code == 422 and fields_of(refused) == ["priority"]


def test_the_openapi_document_states_the_field_and_its_bounds(client: TestClient) -> None:
    document = client.get("/openapi.json").json()
    schemas = document["components"]["schemas"]
    submission = schemas["AlwaysRunSubmission"]["properties"]["priority"]
    assert (submission["type"], submission["minimum"], submission["maximum"]) == (
        "integer",
        -1_000_000,
        1_000_000,
    )
    assert submission["default"] == 0 and "claim" in submission["description"]
    assert "priority" in schemas["RunOut"]["required"]
    assert schemas["RunOut"]["properties"]["priority"]["type"] == "integer"
    assert "priority" in schemas["CloneRequest"]["properties"]


def test_reproduce_gives_each_run_its_planned_priority(client: TestClient) -> None:
    created = client.post("/api/reproduce", json={"budget": "paper", "seeds": 1})
    assert created.status_code in (200, 201), created.text
    runs = client.get(
        "/api/runs", params={"sweep_id": created.json()["sweep"]["id"], "limit": 500}
    ).json()["items"]
    planned = {p.name: planned_priority(p.config) for p in table_one_runs("paper", 1)}
    assert {run["name"]: run["priority"] for run in runs} == planned
    by_algorithm = {run["algorithm"]: run["priority"] for run in runs}
    assert by_algorithm["ppo_lstm"] > by_algorithm["lstdq"] > by_algorithm["threshold"]


def test_sweep_runs_are_claimed_in_seed_rounds_longest_first(client: TestClient) -> None:
    body = {
        "name": "priority rounds",
        "algorithms": ["lstdq", "ppo_lstm"],
        "rho_c": [0.01],
        "seeds": [0, 1],
        "base": {"total_steps": 1000},
    }
    created = client.post("/api/sweeps", json=body)
    assert created.status_code == 201, created.text
    runs = created.json()["runs"]
    assert len(runs) == 4
    for run in runs:
        assert run["priority"] == planned_priority(RunConfig.model_validate(run["config"]))
    order = sorted(runs, key=lambda r: (-r["priority"], r["id"]))
    assert [(r["seed"], r["algorithm"]) for r in order] == [
        (0, "ppo_lstm"),
        (0, "lstdq"),
        (1, "ppo_lstm"),
        (1, "lstdq"),
    ]


def test_planned_priorities_stay_in_the_queue_bounds_for_any_seed() -> None:
    for seed in (0, 1, 99, 100, 2**31 - 1):
        for algorithm in ("always", "ppo_lstm"):
            config = RunConfig(algorithm=algorithm, seed=seed, total_steps=10_000_000)
            check_priority(planned_priority(config))  # raises out of bounds
    late = RunConfig(algorithm="ppo_lstm", seed=2**31 - 1)
    assert planned_priority(late) == planned_priority(late.model_copy(update={"seed": 99}))

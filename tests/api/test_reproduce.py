"""``POST /api/reproduce?dry_run=true``: the counts a submit would produce, nothing written; a
grid larger than the server's sweep limit is refused (403) before anything is written."""

from __future__ import annotations

from fastapi.testclient import TestClient
from sqlalchemy import Engine

from backend.app import create_app
from backend.settings import ServerSettings
from worker.config.grids import API_GRID_NAMES, GRIDS, reproduce_sweep_name
from worker.config.grids.extended import extended_runs
from worker.config.grids.planning import DEFAULT_GRID_SEEDS
from worker.config.grids.table_one import table_one_runs

SHORT_ONE_SEED = {"budget": "short", "seeds": 1}


def test_dry_run_counts_a_new_grid_without_writing(client: TestClient) -> None:
    planned = len(table_one_runs("short", 1))
    preview = client.post("/api/reproduce", params={"dry_run": "true"}, json=SHORT_ONE_SEED)
    assert preview.status_code == 200
    assert preview.json() == {
        "dry_run": True,
        "name": "Reproduce Table I (short budget)",
        "sweep_id": None,
        "planned": planned,
        "new": planned,
        "requeued": 0,
        "kept": 0,
    }
    assert client.get("/api/runs").json()["total"] == 0
    assert client.get("/api/sweeps").json()["total"] == 0
    more_seeds = client.post("/api/reproduce?dry_run=true", json={"budget": "paper", "seeds": 2})
    assert more_seeds.json()["planned"] == len(table_one_runs("paper", 2)) > planned


def test_dry_run_after_submit_counts_kept_and_requeued_runs(client: TestClient) -> None:
    created = client.post("/api/reproduce", json=SHORT_ONE_SEED).json()
    cancelled_id = created["created"][0]
    assert client.post(f"/api/runs/{cancelled_id}/cancel").status_code == 200

    preview = client.post("/api/reproduce?dry_run=true", json=SHORT_ONE_SEED).json()
    planned = len(created["created"])
    assert preview["sweep_id"] == created["sweep"]["id"]
    assert (preview["new"], preview["requeued"], preview["kept"]) == (0, 1, planned - 1)
    assert client.get(f"/api/runs/{cancelled_id}").json()["status"] == "cancelled"  # untouched

    resumed = client.post("/api/reproduce", json=SHORT_ONE_SEED).json()
    assert resumed["requeued"] == [cancelled_id] and len(resumed["kept"]) == planned - 1


def test_a_grid_over_the_sweep_limit_is_refused_and_writes_nothing(
    settings: ServerSettings, engine: Engine
) -> None:
    planned = len(table_one_runs("short", 1))
    limited = settings.model_copy(update={"max_sweep_runs": planned - 1})
    with TestClient(create_app(limited, engine)) as client:
        refused = client.post("/api/reproduce", json=SHORT_ONE_SEED)
        assert refused.status_code == 403
        assert f"plans {planned} runs" in refused.json()["detail"]
        assert "EMPC_MAX_SWEEP_RUNS" in refused.json()["detail"]
        assert client.get("/api/sweeps").json()["total"] == 0
        # Counting writes nothing, so a dry run of the same grid is answered.
        preview = client.post("/api/reproduce?dry_run=true", json=SHORT_ONE_SEED)
        assert preview.status_code == 200 and preview.json()["planned"] == planned
    at_limit = settings.model_copy(update={"max_sweep_runs": planned})
    with TestClient(create_app(at_limit, engine)) as client:
        created = client.post("/api/reproduce", json=SHORT_ONE_SEED)
        assert created.status_code == 201 and len(created.json()["created"]) == planned


def test_dry_run_validates_the_body_like_a_submit(client: TestClient) -> None:
    response = client.post("/api/reproduce?dry_run=true", json={"seeds": 0})
    assert response.status_code == 422 and response.json()["detail"][0]["field"] == "seeds"
    response = client.post("/api/reproduce?dry_run=maybe", json=SHORT_ONE_SEED)
    assert response.status_code == 422 and response.json()["detail"][0]["field"] == "dry_run"


def test_extended_grid_is_its_own_named_sweep(client: TestClient) -> None:
    body = {"budget": "short", "seeds": 1, "grid": "extended"}
    preview = client.post("/api/reproduce?dry_run=true", json=body).json()
    assert preview["name"] == "Reproduce extended grid (short budget)"
    assert preview["planned"] == len(extended_runs("short", 1)) == preview["new"]

    table_one = client.post("/api/reproduce", json=SHORT_ONE_SEED).json()
    created = client.post("/api/reproduce", json=body)
    assert created.status_code == 201
    extended = created.json()
    assert extended["sweep"]["id"] != table_one["sweep"]["id"]
    assert len(extended["created"]) == preview["planned"]
    sweep = client.get(f"/api/sweeps/{extended['sweep']['id']}").json()
    assert sweep["name"] == preview["name"]

    again = client.post("/api/reproduce", json=body)
    assert again.status_code == 200 and again.json()["created"] == []
    assert len(again.json()["kept"]) == preview["planned"]


def test_extended_grid_learner_choice_names_the_sweep(client: TestClient) -> None:
    body = {"budget": "paper", "seeds": 2, "grid": "extended", "learners": ["ddqn"]}
    preview = client.post("/api/reproduce?dry_run=true", json=body).json()
    assert preview["name"] == "Reproduce extended grid (paper budget, learners ddqn)"
    assert preview["planned"] == len(extended_runs("paper", 2, ("ddqn",)))
    # Table I ignores the learner choice: same name and grid as without it.
    table_one = client.post(
        "/api/reproduce?dry_run=true", json={**SHORT_ONE_SEED, "learners": ["ddqn"]}
    ).json()
    assert table_one["name"] == "Reproduce Table I (short budget)"
    assert table_one["planned"] == len(table_one_runs("short", 1))


def test_bad_grid_or_learner_is_a_422_naming_the_field(client: TestClient) -> None:
    response = client.post("/api/reproduce?dry_run=true", json={"grid": "table2"})
    assert response.status_code == 422 and response.json()["detail"][0]["field"] == "grid"
    response = client.post(
        "/api/reproduce?dry_run=true", json={"grid": "extended", "learners": ["always"]}
    )
    assert response.status_code == 422
    detail = response.json()["detail"][0]
    assert detail["field"] == "learners" and "always" in detail["msg"]
    assert client.get("/api/sweeps").json()["total"] == 0


def _run_names(client: TestClient, sweep_id: int) -> list[str]:
    listed = client.get("/api/runs", params={"sweep_id": sweep_id, "limit": 500}).json()
    return sorted(run["name"] for run in listed["items"])


def test_a_rerun_is_a_sweep_of_its_own_with_the_same_run_names(client: TestClient) -> None:
    first = client.post("/api/reproduce", json=SHORT_ONE_SEED).json()
    body = {**SHORT_ONE_SEED, "rerun": " after the speed-ups "}
    preview = client.post("/api/reproduce?dry_run=true", json=body).json()
    planned = len(first["created"])
    assert preview["name"] == "Reproduce Table I (short budget), rerun after the speed-ups"
    assert (preview["sweep_id"], preview["new"], preview["kept"]) == (None, planned, 0)

    rerun = client.post("/api/reproduce", json=body)
    assert rerun.status_code == 201
    sweep = rerun.json()["sweep"]
    assert sweep["name"] == preview["name"] and sweep["grid"]["rerun"] == "after the speed-ups"
    assert sweep["id"] != first["sweep"]["id"]
    assert _run_names(client, sweep["id"]) == _run_names(client, first["sweep"]["id"])
    again = client.post("/api/reproduce", json=body)  # the same label resumes it
    assert again.status_code == 200 and again.json()["created"] == []
    assert len(again.json()["kept"]) == planned


def test_a_blank_long_or_unprintable_rerun_label_is_a_422_naming_the_field(
    client: TestClient,
) -> None:
    for label, message in (
        ("   ", "non-empty"),
        ("x" * 61, "at most 60"),
        ("a\nb", "printable"),
    ):
        response = client.post("/api/reproduce", json={**SHORT_ONE_SEED, "rerun": label})
        assert response.status_code == 422, label
        detail = response.json()["detail"][0]
        assert detail["field"] == "rerun" and message in detail["msg"], detail
    assert client.get("/api/sweeps").json()["total"] == 0


def test_grids_lists_the_registry_with_sweep_names(client: TestClient) -> None:
    response = client.get("/api/grids")
    assert response.status_code == 200
    grids = response.json()
    assert [g["name"] for g in grids] == list(API_GRID_NAMES)
    assert "tradeoff" in GRIDS and "tradeoff" not in API_GRID_NAMES  # planned by the CLI
    robust = next(g for g in grids if g["name"] == "robust")
    assert robust["sweep_name"] == reproduce_sweep_name("robust", "paper")
    assert robust["default_seeds"] == DEFAULT_GRID_SEEDS and not robust["uses_learners"]
    assert next(g for g in grids if g["name"] == "extended")["uses_learners"]
    # Every listed grid plans through POST /api/reproduce under that name.
    preview = client.post("/api/reproduce?dry_run=true", json={"grid": "robust", "budget": "short"})
    assert preview.status_code == 200
    assert preview.json()["name"] == reproduce_sweep_name("robust", "short")

"""Curating results: edit a run's name, tags and notes (PATCH), filter by notes, rename and
delete sweeps, and the config differences of compared runs (JSON and CSV)."""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import pandas as pd
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import Engine

from backend.app import create_app
from db import queries, queue
from db.engine import write_session
from db.errors import RunNotFound, SweepBusy, SweepNotFound
from db.models import NOTES_MAX_CHARS, Artifact, utc_now
from tests.api.conftest import (
    TOKEN,
    claim_run,
    config_dict,
    make_settings,
    store_finished_run,
)

IDENTITY = {"Accept-Encoding": "identity"}


def fields_of(response: Any) -> list[str]:
    assert response.status_code == 422, response.text
    return [error["field"] for error in response.json()["detail"]]


def patch_json(client: TestClient, url: str, body: Any) -> Any:
    content = body if isinstance(body, str) else json.dumps(body)
    return client.patch(url, content=content, headers={"content-type": "application/json"})


# --- PATCH /api/runs/{id} -------------------------------------------------------------------


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ({"notes": "x" * (NOTES_MAX_CHARS + 1)}, "notes"),
        ({"notes": 12}, "notes"),
        ({"notes": "a\x00b"}, "notes"),  # PostgreSQL text cannot hold NUL
        ({"tags": "paper"}, "tags"),
        ({"tags": ["ok", "a,b"]}, "tags.1"),
        ({"tags": [f"t{i}" for i in range(21)]}, "tags"),
        ({"name": ""}, "name"),
        ({"name": "x" * 201}, "name"),
        ({"name": True}, "name"),
        ({"notse": "typo"}, "notse"),
        ({"status": "succeeded"}, "status"),  # only labels can be edited
    ],
)
def test_patch_refuses_bad_input_naming_the_field(
    client: TestClient, engine: Engine, body: dict[str, Any], field: str
) -> None:
    run_id = store_finished_run(engine, name="kept", tags=("a",))
    response = patch_json(client, f"/api/runs/{run_id}", body)
    assert fields_of(response) == [field]
    run = client.get(f"/api/runs/{run_id}").json()
    assert run["name"] == "kept" and run["tags"] == ["a"] and run["notes"] == ""


def test_patch_refuses_a_body_that_is_not_an_object(client: TestClient, engine: Engine) -> None:
    run_id = store_finished_run(engine)
    assert patch_json(client, f"/api/runs/{run_id}", "[1]").status_code == 422
    assert patch_json(client, f"/api/runs/{run_id}", "{").status_code == 422


def test_patch_unknown_run_is_404(client: TestClient) -> None:
    assert client.patch("/api/runs/999", json={"notes": "x"}).status_code == 404
    assert client.patch("/api/runs/0", json={"notes": "x"}).status_code == 422


def test_patch_changes_the_fields_it_names_and_keeps_the_rest(
    client: TestClient, engine: Engine
) -> None:
    run_id = store_finished_run(engine, name="before", tags=("a", "b"))
    notes = "## Result\n\n- cost **0.13**, better than `periodic`\n<script>alert(1)</script>"
    response = client.patch(f"/api/runs/{run_id}", json={"notes": notes})
    assert response.status_code == 200
    run = response.json()
    assert run["notes"] == notes and run["name"] == "before" and run["tags"] == ["a", "b"]
    assert run["id"] == run_id and run["status"] == "succeeded"
    assert len(run["uuid"]) == 36

    response = client.patch(f"/api/runs/{run_id}", json={"name": "after", "tags": [" c ", "c"]})
    assert response.status_code == 200
    run = response.json()
    assert run["name"] == "after" and run["tags"] == ["c"] and run["notes"] == notes
    assert client.get(f"/api/runs/{run_id}").json() == run

    cleared = client.patch(f"/api/runs/{run_id}", json={"notes": "", "tags": []})
    assert cleared.status_code == 200
    assert cleared.json()["notes"] == "" and cleared.json()["tags"] == []
    same = client.patch(f"/api/runs/{run_id}", json={})  # nothing to change
    assert same.status_code == 200 and same.json() == cleared.json()
    nulls = client.patch(f"/api/runs/{run_id}", json={"name": None, "notes": None})
    assert nulls.status_code == 200 and nulls.json() == cleared.json()  # null: keep


def test_patch_takes_notes_of_the_maximum_length(client: TestClient, engine: Engine) -> None:
    run_id = store_finished_run(engine)
    notes = "é" * NOTES_MAX_CHARS  # characters, not bytes
    response = client.patch(f"/api/runs/{run_id}", json={"notes": notes})
    assert response.status_code == 200 and response.json()["notes"] == notes


def test_patch_edits_a_queued_or_running_run(client: TestClient, engine: Engine) -> None:
    queued = queue.enqueue(engine, config_dict())
    running = queue.enqueue(engine, config_dict(seed=1))
    lease = claim_run(engine, running)
    for run_id in (queued, running):
        response = client.patch(f"/api/runs/{run_id}", json={"notes": f"run {run_id}"})
        assert response.status_code == 200 and response.json()["notes"] == f"run {run_id}"
    # The worker's own writes are untouched by the edit (no fencing involved).
    assert queue.heartbeat(engine, lease, lease_s=60.0).cancel_requested is False


def test_an_edit_changes_the_etag_of_a_finished_run(client: TestClient, engine: Engine) -> None:
    run_id = store_finished_run(engine)
    paths = [f"/api/runs/{run_id}", f"/api/runs/{run_id}/episodes"]
    before = {path: client.get(path, headers=IDENTITY).headers["etag"] for path in paths}
    for path, tag in before.items():
        assert client.get(path, headers={**IDENTITY, "If-None-Match": tag}).status_code == 304

    edited = client.patch(f"/api/runs/{run_id}", json={"notes": "looked at it"})
    assert edited.status_code == 200
    for path, tag in before.items():
        response = client.get(path, headers={**IDENTITY, "If-None-Match": tag})
        assert response.status_code == 200, path  # refreshed, not 304 with the old body
        assert response.headers["etag"] != tag
    run = client.get(paths[0], headers={**IDENTITY, "If-None-Match": before[paths[0]]})
    assert run.json()["notes"] == "looked at it"
    new_tag = run.headers["etag"]
    again = client.get(paths[0], headers={**IDENTITY, "If-None-Match": new_tag})
    assert again.status_code == 304

    # Each label counts: name and tags change the tag too; an empty edit does not.
    tags = {new_tag}
    for body in ({"name": "renamed"}, {"tags": ["x"]}, {"notes": "looked at it!"}):
        assert client.patch(paths[0], json=body).status_code == 200
        tags.add(client.get(paths[0], headers=IDENTITY).headers["etag"])
    assert len(tags) == 4
    latest = client.get(paths[0], headers=IDENTITY).headers["etag"]
    assert client.patch(paths[0], json={}).status_code == 200
    assert client.get(paths[0], headers=IDENTITY).headers["etag"] == latest


def test_patch_needs_the_token_when_one_is_set(data_dir: Path, engine: Engine) -> None:
    run_id = store_finished_run(engine)
    settings = make_settings(data_dir).model_copy(update={"api_token": TOKEN})
    with TestClient(create_app(settings, engine)) as client:
        assert client.patch(f"/api/runs/{run_id}", json={"notes": "x"}).status_code == 401
        ok = client.patch(
            f"/api/runs/{run_id}",
            json={"notes": "x"},
            headers={"Authorization": f"Bearer {TOKEN}"},
        )
        assert ok.status_code == 200 and ok.json()["notes"] == "x"
        assert client.get(f"/api/runs/{run_id}").status_code == 200  # reads stay open


def test_update_run_names_the_field_it_refuses(engine: Engine) -> None:
    run_id = store_finished_run(engine)
    with pytest.raises(ValueError, match=r"^notes:"):
        queries.update_run(engine, run_id, notes="x" * (NOTES_MAX_CHARS + 1))
    with pytest.raises(ValueError, match=r"^name:"):
        queries.update_run(engine, run_id, name="x" * 201)
    with pytest.raises(ValueError, match=r"^tags:"):
        queries.update_run(engine, run_id, tags=[""])
    with pytest.raises(RunNotFound):
        queries.update_run(engine, 999, notes="x")


# --- the notes filter --------------------------------------------------------------------


def _ids(response: Any) -> list[int]:
    assert response.status_code == 200, response.text
    return [run["id"] for run in response.json()["items"]]


def test_runs_filter_by_note_text(client: TestClient, engine: Engine) -> None:
    plain = store_finished_run(engine, name="converged run")
    noted = store_finished_run(engine, name="other", seed=1)
    wild = store_finished_run(engine, name="third", seed=2)
    client.patch(f"/api/runs/{noted}", json={"notes": "Converged after 40k steps;\nstable"})
    client.patch(f"/api/runs/{wild}", json={"notes": "100% of episodes ok"})
    assert _ids(client.get("/api/runs?notes=converged")) == [noted]  # case-insensitive
    assert _ids(client.get("/api/runs?notes=STABLE")) == [noted]
    assert _ids(client.get("/api/runs?q=converged")) == [plain]  # q is still the name
    assert _ids(client.get("/api/runs?notes=%25")) == [wild]  # LIKE wildcards are literal
    assert _ids(client.get("/api/runs?notes=0_o")) == []
    assert _ids(client.get("/api/runs?notes=ok&q=third")) == [wild]
    page = client.get("/api/runs?notes=converged").json()
    assert page["total"] == 1
    frame = pd.read_csv(io.StringIO(client.get("/api/runs.csv?notes=converged").text))
    assert frame["id"].tolist() == [noted]
    too_long = client.get("/api/runs?notes=" + "x" * 201)
    assert fields_of(too_long) == ["notes"]


# --- sweeps ------------------------------------------------------------------------------


def _sweep(engine: Engine, name: str = "grid", runs: int = 2) -> tuple[int, list[int]]:
    return queue.enqueue_sweep(
        engine, name, {"seeds": list(range(runs))}, [config_dict(seed=s) for s in range(runs)]
    )


def _finish(engine: Engine, run_id: int) -> None:
    lease = claim_run(engine, run_id)
    queue.complete(engine, lease, {"return": -0.1, "cost": 0.1})


def _artifact(engine: Engine, data_dir: Path, run_id: int) -> Path:
    path = data_dir / "artifacts" / f"run-{run_id}" / "attempt-1" / "final.zip"
    path.parent.mkdir(parents=True)
    path.write_bytes(b"model")
    with write_session(engine) as session:
        session.add(
            Artifact(run_id=run_id, attempt=1, kind="final", path=str(path.relative_to(data_dir)),
                     size_bytes=5, sha256="0" * 64, created_at=utc_now())
        )  # fmt: skip
    return path


def test_rename_a_sweep(client: TestClient, engine: Engine) -> None:
    sweep_id, run_ids = _sweep(engine, "old name")
    other_id, _ = _sweep(engine, "taken")
    response = client.patch(f"/api/sweeps/{sweep_id}", json={"name": "new name"})
    assert response.status_code == 200
    sweep = response.json()
    assert sweep["id"] == sweep_id and sweep["name"] == "new name"
    assert sweep["run_ids"] == run_ids and len(sweep["uuid"]) == 36
    assert client.get(f"/api/sweeps/{sweep_id}").json()["name"] == "new name"
    same = client.patch(f"/api/sweeps/{sweep_id}", json={"name": "new name"})
    assert same.status_code == 200  # its own name is not taken

    taken = client.patch(f"/api/sweeps/{sweep_id}", json={"name": "taken"})
    assert taken.status_code == 409 and f"sweep {other_id}" in taken.json()["detail"]
    assert fields_of(client.patch(f"/api/sweeps/{sweep_id}", json={"name": ""})) == ["name"]
    assert fields_of(client.patch(f"/api/sweeps/{sweep_id}", json={})) == ["name"]
    assert fields_of(client.patch(f"/api/sweeps/{sweep_id}", json={"name": "a", "x": 1})) == ["x"]
    assert client.patch("/api/sweeps/999", json={"name": "a"}).status_code == 404
    assert client.get(f"/api/sweeps/{sweep_id}").json()["name"] == "new name"


def test_delete_a_finished_sweep_with_its_runs_and_files(
    client: TestClient, engine: Engine, data_dir: Path
) -> None:
    sweep_id, run_ids = _sweep(engine, runs=3)
    for run_id in run_ids:
        _finish(engine, run_id)
    files = [_artifact(engine, data_dir, run_id) for run_id in run_ids]
    outside = store_finished_run(engine, seed=9)  # not in the sweep
    response = client.delete(f"/api/sweeps/{sweep_id}")
    assert response.status_code == 204 and response.content == b""
    assert client.get(f"/api/sweeps/{sweep_id}").status_code == 404
    for run_id in run_ids:
        assert client.get(f"/api/runs/{run_id}").status_code == 404
        assert client.get(f"/api/runs/{run_id}/episodes").status_code == 404
    assert not any(path.exists() for path in files)
    assert client.get(f"/api/runs/{outside}").status_code == 200
    assert client.delete(f"/api/sweeps/{sweep_id}").status_code == 404


def test_delete_a_sweep_is_refused_while_runs_of_it_are_queued_or_running(
    client: TestClient, engine: Engine, data_dir: Path
) -> None:
    sweep_id, (done, running, queued) = _sweep(engine, runs=3)
    _finish(engine, done)
    lease = claim_run(engine, running)
    file = _artifact(engine, data_dir, done)
    refused = client.delete(f"/api/sweeps/{sweep_id}")
    assert refused.status_code == 409
    assert "1 queued and 1 running" in refused.json()["detail"]
    assert client.get(f"/api/sweeps/{sweep_id}").json()["run_ids"] == [done, running, queued]
    assert file.exists()
    assert client.delete(f"/api/sweeps/{sweep_id}?force=nope").status_code == 422

    forced = client.delete(f"/api/sweeps/{sweep_id}?force=true")
    assert forced.status_code == 204
    assert client.get(f"/api/sweeps/{sweep_id}").status_code == 404
    assert all(client.get(f"/api/runs/{r}").status_code == 404 for r in (done, running, queued))
    assert not file.exists()
    # The running run's worker: its next write is refused (the fencing rule), so it stops.
    with pytest.raises(queue.LeaseLost):
        queue.heartbeat(engine, lease, lease_s=60.0)
    assert queue.claim(engine, "another-worker", lease_s=60.0) is None  # the queued one is gone


def test_delete_a_queued_sweep_needs_force(client: TestClient, engine: Engine) -> None:
    sweep_id, run_ids = _sweep(engine)
    refused = client.delete(f"/api/sweeps/{sweep_id}")
    assert refused.status_code == 409 and "2 queued" in refused.json()["detail"]
    assert client.delete(f"/api/sweeps/{sweep_id}?force=false").status_code == 409
    assert client.delete(f"/api/sweeps/{sweep_id}?force=true").status_code == 204
    assert all(client.get(f"/api/runs/{run_id}").status_code == 404 for run_id in run_ids)


def test_delete_sweep_reports_what_it_removed(engine: Engine, data_dir: Path) -> None:
    sweep_id, (first, second) = _sweep(engine)
    _finish(engine, first)
    file = _artifact(engine, data_dir, first)
    with pytest.raises(SweepBusy):
        queue.delete_sweep(engine, sweep_id)
    deletion = queue.delete_sweep(engine, sweep_id, force=True, data_dir=data_dir)
    assert deletion.run_ids == [first, second] and deletion.stopped == [second]
    assert deletion.files == [file.resolve()] and not file.exists()
    with pytest.raises(SweepNotFound):
        queue.delete_sweep(engine, sweep_id)


# --- config differences ------------------------------------------------------------------


def _two_runs(engine: Engine) -> tuple[int, int]:
    a = store_finished_run(
        engine, algorithm="ddqn", seed=0, hyperparameters={"learning_rate": 1e-3}
    )
    b = store_finished_run(
        engine,
        algorithm="ddqn",
        seed=0,
        hyperparameters={"learning_rate": 5e-4},
        scenario={"dt_s": 0.1},
    )
    return a, b


def test_compare_lists_the_config_keys_that_differ(client: TestClient, engine: Engine) -> None:
    a, b = _two_runs(engine)
    response = client.get(f"/api/compare?ids={b},{a}")
    assert response.status_code == 200
    diff = response.json()["config_diff"]
    assert diff["run_ids"] == [b, a]
    rows = {row["key"]: row for row in diff["differing"]}
    assert list(rows) == ["scenario.dt_s", "hyperparameters.learning_rate"]  # config order
    assert rows["hyperparameters.learning_rate"]["values"] == [5e-4, 1e-3]
    assert rows["scenario.dt_s"]["values"] == [0.1, 0.2]
    assert all(row["absent"] == [] for row in rows.values())
    equal = {item["key"]: item["value"] for item in diff["equal"]}
    assert equal["algorithm"] == "ddqn" and equal["hyperparameters.gamma"] == 0.99
    assert equal["scenario.initial_state"][1] == 10.0  # lists are values, not keys
    assert "hyperparameters" not in equal and "scenario" not in equal  # flattened
    assert not set(equal) & set(rows)


def test_config_diff_of_other_algorithms_marks_absent_keys(
    client: TestClient, engine: Engine
) -> None:
    ddqn = store_finished_run(engine, algorithm="ddqn")
    always = store_finished_run(engine, algorithm="always")
    diff = client.get(f"/api/compare?ids={ddqn},{always}").json()["config_diff"]
    rows = {row["key"]: row for row in diff["differing"]}
    assert rows["algorithm"]["values"] == ["ddqn", "always"]
    learning_rate = rows["hyperparameters.learning_rate"]
    assert learning_rate["absent"] == [always] and learning_rate["values"][1] is None
    single = client.get(f"/api/compare?ids={ddqn}").json()["config_diff"]
    assert single["differing"] == [] and len(single["equal"]) > 20


def test_config_csv(client: TestClient, engine: Engine) -> None:
    a, b = _two_runs(engine)
    always = store_finished_run(engine, algorithm="always", seed=3)
    response = client.get(f"/api/compare/config.csv?ids={a},{b}")
    assert response.status_code == 200
    assert response.headers["content-type"].startswith("text/csv")
    assert response.headers["content-disposition"] == 'attachment; filename="compare-config.csv"'
    frame = pd.read_csv(io.StringIO(response.text))
    assert list(frame.columns) == ["key", f"run_{a}", f"run_{b}"]
    assert frame["key"].tolist() == ["scenario.dt_s", "hyperparameters.learning_rate"]
    assert frame[f"run_{a}"].tolist() == [0.2, 1e-3] and frame[f"run_{b}"].tolist() == [0.1, 5e-4]

    mixed = pd.read_csv(
        io.StringIO(client.get(f"/api/compare/config.csv?ids={a},{always}").text),
        dtype=str,
        keep_default_na=False,
    )
    by_key = mixed.set_index("key")
    assert by_key.loc["algorithm", f"run_{always}"] == "always"
    assert by_key.loc["hyperparameters.hidden_sizes", f"run_{a}"] == "[128,128,128]"  # JSON
    assert by_key.loc["hyperparameters.hidden_sizes", f"run_{always}"] == ""  # absent
    assert by_key.loc["seed", f"run_{always}"] == "3"

    assert client.get(f"/api/compare/config.csv?ids={a},999").status_code == 404
    assert fields_of(client.get("/api/compare/config.csv?ids=1,,2")) == ["ids"]
    assert fields_of(client.get("/api/compare/config.csv")) == ["ids"]

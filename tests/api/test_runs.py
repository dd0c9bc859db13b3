"""Runs: submit, list (filters, sort, pages), read, cancel, retry, clone, delete."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from fastapi.testclient import TestClient
from sqlalchemy import Engine

from db import queue
from db.engine import write_session
from db.models import Artifact, utc_now
from tests.api.conftest import claim_run, config_dict, store_finished_run

SUMMARY_KEYS = {
    "return", "cost", "A_f", "E_mpc", "mpc_solves", "mpc_time_s", "wall_time_s",
    "cost_std", "A_f_std", "E_mpc_std", "outcome_ok", "outcome_off_path", "outcome_left_band",
    "validation_cost", "best_cost", "best_A_f", "best_E_mpc", "guard_solves",
}  # fmt: skip
RUN_KEYS = {
    "id", "name", "algorithm", "status", "progress", "cancel_requested", "rho_c", "seed", "config",
    "summary", "action_selection", "evaluation", "error", "tags", "notes", "uuid", "sweep_id",
    "source_run_id",
    "created_at", "started_at", "finished_at", "attempt", "environment", "priority",
    # worker.config.methods.method_parts
    "method", "baseline_setting", "method_family", "observation", "evaluation_protocol",
}  # fmt: skip


def post_json(client: TestClient, url: str, body: Any) -> Any:
    """POST a raw JSON text (so NaN and Infinity can be sent as Python's json writes them)."""
    content = body if isinstance(body, str) else json.dumps(body)
    return client.post(url, content=content, headers={"content-type": "application/json"})


def field_of(response: Any) -> list[str]:
    return [error["field"] for error in response.json()["detail"]]


# --- submit ------------------------------------------------------------------------------


def test_submit_returns_the_queued_run_with_resolved_config(client: TestClient) -> None:
    response = client.post(
        "/api/runs",
        json={
            "algorithm": "periodic",
            "rho_c": 0.001,
            "seed": 3,
            "name": "mine",
            "tags": ["a", "b"],
        },
    )
    assert response.status_code == 201
    run = response.json()
    assert set(run) == RUN_KEYS
    assert run["status"] == "queued" and run["progress"] == 0.0
    assert run["name"] == "mine" and run["tags"] == ["a", "b"]
    assert run["config"]["hyperparameters"] == {"period_steps": 2}  # defaults filled in
    assert set(run["summary"]) == SUMMARY_KEYS and all(v is None for v in run["summary"].values())
    assert run["action_selection"] is None and run["evaluation"] is None
    assert run["source_run_id"] is None
    assert (run["method"], run["baseline_setting"], run["method_family"]) == (
        "periodic[k2]",
        "k2",
        "periodic",
    )
    assert (run["observation"], run["evaluation_protocol"]) == ("paper", "x0")
    assert run["created_at"].endswith("Z") and run["started_at"] is None
    assert client.get(f"/api/runs/{run['id']}").json() == run


def test_tags_are_trimmed(client: TestClient) -> None:
    run = client.post("/api/runs", json={"algorithm": "always", "tags": [" x ", "y"]}).json()
    assert run["tags"] == ["x", "y"]


def test_submit_without_name_gets_a_descriptive_one(client: TestClient) -> None:
    run = client.post("/api/runs", json={"algorithm": "always", "rho_c": 0.01, "seed": 2}).json()
    assert run["name"] == "always rho_c=0.01 seed 2"


def test_submit_errors_name_the_field(client: TestClient) -> None:
    cases = [
        ('{"algorithm": "always", "rho_c": NaN}', "rho_c"),
        ('{"algorithm": "always", "rho_c": Infinity}', "rho_c"),
        ('{"algorithm": "always", "rho_c": 1e999}', "rho_c"),
        ('{"algorithm": "always", "seed": 1e300}', "seed"),
        ('{"algorithm": "always", "total_steps": 100000000000000000000}', "total_steps"),
        ({"algorithm": "teleport"}, "algorithm"),
        ({"algorithm": "always", "colour": "red"}, "colour"),
        ({"algorithm": "always", "scenario": {"dt_s": -1}}, "scenario.dt_s"),
        ({"algorithm": "always", "mpc": {"horizon": 0}}, "mpc.horizon"),
        ({"algorithm": "ddqn", "hyperparameters": {"batch_size": 0}}, "hyperparameters.batch_size"),
        ({"algorithm": "ddqn", "hyperparameters": {"warp": 1}}, "hyperparameters.warp"),
        ({"algorithm": "always", "hyperparameters": {"x": 1}}, "hyperparameters.x"),
        (
            {"algorithm": "ddqn", "hyperparameters": {"hidden_sizes": [1, 1e308]}},
            "hyperparameters.hidden_sizes.1",
        ),
        (
            {"algorithm": "threshold", "hyperparameters": {"variant": "tracking_error_or_steps"}},
            "hyperparameters.max_steps",
        ),
        (
            {"algorithm": "ppo", "observation": {"kind": "features", "steps_since_event": True}},
            "observation.steps_since_event",
        ),
        ({"algorithm": "always", "tags": ["a,b"]}, "tags.0"),
        ({"algorithm": "always", "tags": ["ok", "   "]}, "tags.1"),
        ({"algorithm": "always", "name": "x" * 201}, "name"),
        ({"algorithm": "always", "name": "bad\u0000name"}, "name"),
        ('{"algorithm": "always", "name": "\\ud800"}', "name"),
        ({"rho_c": 0.1}, "algorithm"),
        (
            {
                "algorithm": "ddqn",
                "reevaluation": {"source_run_id": 1, "checkpoints": {"final": "/etc/passwd"}},
            },
            "reevaluation",
        ),
        (
            {"algorithm": "ddqn", "evaluation": {"action_selection": "sample"}},
            "evaluation.action_selection",
        ),
        ({"algorithm": "always", "evaluation": {"test_starts": -1}}, "evaluation.test_starts"),
        ("not json", "body"),
        ("[]", "body"),
    ]
    for body, field in cases:
        response = post_json(client, "/api/runs", body)
        assert response.status_code == 422, (body, response.text)
        assert field in field_of(response), (body, response.json())
    assert client.get("/api/runs").json()["total"] == 0  # nothing half-written


# --- list --------------------------------------------------------------------------------


def _seed_runs(client: TestClient, engine: Engine) -> dict[str, int]:
    ids = {
        "ddqn_a": store_finished_run(
            engine, algorithm="ddqn", rho_c=0.01, name="alpha ddqn", tags=("paper",),
            summary={"return": -0.6, "cost": 0.6, "A_f": 0.5, "E_mpc": 0.1, "mpc_solves": 50,
                     "mpc_time_s": 1.0, "wall_time_s": 9.0},
        ),
        "ppo_b": store_finished_run(
            engine, algorithm="ppo", rho_c=0.001, name="Beta ppo", tags=("paper", "x"),
            summary={"return": -0.1, "cost": 0.1, "A_f": 0.6, "E_mpc": 0.06, "mpc_solves": 60,
                     "mpc_time_s": 1.0, "wall_time_s": 8.0},
        ),
    }  # fmt: skip
    ids["queued"] = client.post("/api/runs", json={"algorithm": "always", "name": "gamma"}).json()[
        "id"
    ]
    return ids


def _ids(response: Any) -> list[int]:
    assert response.status_code == 200, response.text
    return [run["id"] for run in response.json()["items"]]


def test_list_filters(client: TestClient, engine: Engine) -> None:
    ids = _seed_runs(client, engine)
    assert _ids(client.get("/api/runs")) == sorted(ids.values(), reverse=True)
    assert _ids(client.get("/api/runs?status=succeeded")) == [ids["ppo_b"], ids["ddqn_a"]]
    assert _ids(client.get("/api/runs?status=queued&status=running")) == [ids["queued"]]
    assert _ids(client.get("/api/runs?status=queued,succeeded")) == sorted(
        ids.values(), reverse=True
    )
    assert _ids(client.get("/api/runs?algorithm=ppo")) == [ids["ppo_b"]]
    assert _ids(client.get("/api/runs?tag=x")) == [ids["ppo_b"]]
    assert _ids(client.get("/api/runs?tag=pap")) == []  # whole tags only
    assert _ids(client.get("/api/runs?rho_c=0.01")) == [ids["queued"], ids["ddqn_a"]]
    assert _ids(client.get("/api/runs?q=BETA")) == [ids["ppo_b"]]
    assert _ids(client.get("/api/runs?q=%25")) == []  # LIKE wildcards are literal
    assert _ids(client.get("/api/runs?q=a_d")) == []  # ("_" would match the space in "alpha ddqn")


def test_list_sorts_by_summary_columns_with_missing_values_last(
    client: TestClient, engine: Engine
) -> None:
    ids = _seed_runs(client, engine)
    assert _ids(client.get("/api/runs?sort=cost")) == [ids["ppo_b"], ids["ddqn_a"], ids["queued"]]
    assert _ids(client.get("/api/runs?sort=-cost")) == [ids["ddqn_a"], ids["ppo_b"], ids["queued"]]
    assert _ids(client.get("/api/runs?sort=-return")) == [
        ids["ppo_b"],
        ids["ddqn_a"],
        ids["queued"],
    ]
    assert _ids(client.get("/api/runs?sort=name"))[0] == ids["ddqn_a"]


def test_list_pages_report_the_total(client: TestClient, engine: Engine) -> None:
    ids = _seed_runs(client, engine)
    page = client.get("/api/runs?limit=2&offset=1&sort=id").json()
    assert page["total"] == 3 and page["limit"] == 2 and page["offset"] == 1
    assert [run["id"] for run in page["items"]] == sorted(ids.values())[1:]
    filtered = client.get("/api/runs?status=succeeded&limit=1&sort=id").json()
    assert filtered["total"] == 2 and [r["id"] for r in filtered["items"]] == [ids["ddqn_a"]]
    past_end = client.get("/api/runs?status=succeeded&offset=10").json()
    assert past_end["items"] == [] and past_end["total"] == 2


def test_list_parameter_errors_name_the_parameter(client: TestClient) -> None:
    for query, field in [
        ("status=bogus", "status"),
        ("algorithm=teleport", "algorithm"),
        ("sort=password", "sort"),
        ("limit=0", "limit"),
        ("limit=501", "limit"),
        ("offset=-1", "offset"),
        ("rho_c=nan", "rho_c"),
        ("rho_c=inf", "rho_c"),
        ("sweep_id=abc", "sweep_id"),
        ("sweep_id=99999999999999999999", "sweep_id"),
    ]:
        response = client.get(f"/api/runs?{query}")
        assert response.status_code == 422, query
        assert field_of(response) == [field], (query, response.json())


def test_read_unknown_and_malformed_ids(client: TestClient) -> None:
    assert client.get("/api/runs/12345").status_code == 404
    assert client.get("/api/runs/abc").status_code == 422
    assert client.get("/api/runs/0").status_code == 422
    assert client.get("/api/runs/99999999999999").status_code == 422


# --- cancel, retry ---------------------------------------------------------------------------


def test_cancel_queued_run_is_immediate(client: TestClient) -> None:
    run_id = client.post("/api/runs", json={"algorithm": "always"}).json()["id"]
    response = client.post(f"/api/runs/{run_id}/cancel")
    assert response.status_code == 200
    assert response.json()["status"] == "cancelled" and response.json()["finished_at"] is not None
    again = client.post(f"/api/runs/{run_id}/cancel")
    assert again.status_code == 409


def test_cancel_running_run_flags_it(client: TestClient, engine: Engine) -> None:
    run_id = queue.enqueue(engine, config_dict())
    claim_run(engine, run_id)
    response = client.post(f"/api/runs/{run_id}/cancel")
    assert response.status_code == 200
    assert response.json()["status"] == "running" and response.json()["cancel_requested"] is True


def test_cancel_finished_run_conflicts(client: TestClient, engine: Engine) -> None:
    run_id = store_finished_run(engine)
    response = client.post(f"/api/runs/{run_id}/cancel")
    assert response.status_code == 409
    assert "succeeded" in response.json()["detail"]
    assert client.post("/api/runs/999/cancel").status_code == 404


def test_retry_a_cancelled_run(client: TestClient, engine: Engine) -> None:
    run_id = client.post("/api/runs", json={"algorithm": "always"}).json()["id"]
    assert client.post(f"/api/runs/{run_id}/retry").status_code == 409  # queued: nothing to retry
    client.post(f"/api/runs/{run_id}/cancel")
    response = client.post(f"/api/runs/{run_id}/retry")
    assert response.status_code == 200 and response.json()["status"] == "queued"
    assert client.post("/api/runs/999/retry").status_code == 404


# --- clone ---------------------------------------------------------------------------------


def test_clone_keeps_config_and_applies_overrides(client: TestClient, engine: Engine) -> None:
    source_id = store_finished_run(engine, algorithm="ddqn", tags=("t1",))
    plain = client.post(f"/api/runs/{source_id}/clone")
    assert plain.status_code == 201
    source = client.get(f"/api/runs/{source_id}").json()
    assert plain.json()["config"] == source["config"]
    assert plain.json()["status"] == "queued" and plain.json()["tags"] == ["t1"]

    changed = client.post(
        f"/api/runs/{source_id}/clone",
        json={"name": "bigger", "tags": [], "overrides": {"mpc": {"horizon": 8}, "rho_c": 0.001}},
    ).json()
    assert changed["name"] == "bigger" and changed["tags"] == []
    assert changed["config"]["mpc"]["horizon"] == 8
    assert changed["config"]["mpc"]["q_tracking"] == source["config"]["mpc"]["q_tracking"]
    assert changed["rho_c"] == 0.001

    switched = client.post(
        f"/api/runs/{source_id}/clone", json={"overrides": {"algorithm": "periodic"}}
    ).json()
    assert switched["config"]["hyperparameters"] == {"period_steps": 2}


def test_clone_errors(client: TestClient, engine: Engine) -> None:
    source_id = store_finished_run(engine)
    bad = client.post(f"/api/runs/{source_id}/clone", json={"overrides": {"mpc": {"horizon": 99}}})
    assert bad.status_code == 422
    assert field_of(bad) == ["overrides.mpc.horizon"]
    extra = client.post(f"/api/runs/{source_id}/clone", json={"overide": {}})
    assert extra.status_code == 422 and field_of(extra) == ["overide"]
    assert client.post("/api/runs/999/clone").status_code == 404


# --- delete --------------------------------------------------------------------------------


def test_delete_removes_rows_and_artifact_files(
    client: TestClient, engine: Engine, data_dir: Path
) -> None:
    run_id = store_finished_run(engine)
    artifact = data_dir / "artifacts" / f"run-{run_id}" / "final.zip"
    artifact.parent.mkdir(parents=True)
    artifact.write_bytes(b"model")
    outside = data_dir.parent / "keep.txt"
    outside.write_text("not ours")
    with write_session(engine) as session:
        for kind, path in [("final", str(artifact.relative_to(data_dir))), ("evil", "../keep.txt")]:
            session.add(
                Artifact(run_id=run_id, attempt=1, kind=kind, path=path, size_bytes=5,
                         sha256="0" * 64, created_at=utc_now())
            )  # fmt: skip
    response = client.delete(f"/api/runs/{run_id}")
    assert response.status_code == 204 and response.content == b""
    assert not artifact.exists()
    assert outside.exists()  # never deletes outside the data directory
    assert client.get(f"/api/runs/{run_id}").status_code == 404
    assert client.get(f"/api/runs/{run_id}/episodes").status_code == 404
    assert client.delete(f"/api/runs/{run_id}").status_code == 404


def test_delete_running_run_conflicts(client: TestClient, engine: Engine) -> None:
    run_id = queue.enqueue(engine, config_dict())
    claim_run(engine, run_id)
    response = client.delete(f"/api/runs/{run_id}")
    assert response.status_code == 409
    assert client.get(f"/api/runs/{run_id}").status_code == 200


def test_unknown_list_parameters_are_rejected(client: TestClient) -> None:
    response = client.get("/api/runs?stauts=queued")
    assert response.status_code == 422 and field_of(response) == ["stauts"]


# --- log and artifacts -------------------------------------------------------------------


def test_log_of_a_run(client: TestClient, engine: Engine) -> None:
    run_id = queue.enqueue(engine, config_dict())
    lease = claim_run(engine, run_id)
    queue.write_batch(engine, lease, queue.MetricBatch(log_lines=["hello", "=world"]), lease_s=60)
    response = client.get(f"/api/runs/{run_id}/log")
    assert response.status_code == 200
    assert response.json() == {"run_id": run_id, "log": "hello\n=world\n"}
    assert client.get("/api/runs/999/log").status_code == 404


def test_artifacts_list_and_download(client: TestClient, engine: Engine, data_dir: Path) -> None:
    run_id = store_finished_run(engine)
    other_id = store_finished_run(engine, seed=1)
    model = data_dir / "artifacts" / f"run-{run_id}" / "attempt-1" / "final.zip"
    model.parent.mkdir(parents=True)
    model.write_bytes(b"PK weights")
    (data_dir.parent / "secret.txt").write_text("outside")
    with write_session(engine) as session:
        for kind, path in [("final", str(model.relative_to(data_dir))), ("evil", "../secret.txt"),
                           ("gone", "artifacts/missing.zip")]:  # fmt: skip
            session.add(
                Artifact(run_id=run_id, attempt=1, kind=kind, path=path, size_bytes=10,
                         sha256="a" * 64, created_at=utc_now())
            )  # fmt: skip
    listed = client.get(f"/api/runs/{run_id}/artifacts").json()
    assert [a["kind"] for a in listed] == ["final", "evil", "gone"]
    final, evil, gone = listed
    assert final["url"] == f"/api/runs/{run_id}/artifacts/{final['id']}"
    download = client.get(final["url"])
    assert download.status_code == 200 and download.content == b"PK weights"
    assert download.headers["content-disposition"].startswith("attachment;")
    assert f'filename="run-{run_id}-final.zip"' in download.headers["content-disposition"]
    assert client.get(f"/api/runs/{run_id}/artifacts/{evil['id']}").status_code == 404
    assert client.get(f"/api/runs/{run_id}/artifacts/{gone['id']}").status_code == 404
    assert client.get(f"/api/runs/{other_id}/artifacts/{final['id']}").status_code == 404
    assert client.get(f"/api/runs/{other_id}/artifacts").json() == []
    assert client.get("/api/runs/999/artifacts").status_code == 404


def test_a_checkpoint_downloads_under_its_kind_not_its_stored_name(
    client: TestClient, engine: Engine, data_dir: Path
) -> None:
    """SB3 stores the best model as best/final_model.zip: the download is run-N-best.zip."""
    run_id = store_finished_run(engine)
    model = data_dir / "artifacts" / f"run-{run_id}" / "attempt-1" / "best" / "final_model.zip"
    model.parent.mkdir(parents=True)
    model.write_bytes(b"PK best")
    with write_session(engine) as session:
        session.add(
            Artifact(run_id=run_id, attempt=1, kind="best", path=str(model.relative_to(data_dir)),
                     size_bytes=7, sha256="b" * 64, created_at=utc_now())
        )  # fmt: skip
    (best,) = client.get(f"/api/runs/{run_id}/artifacts").json()
    download = client.get(best["url"])
    assert download.status_code == 200 and download.content == b"PK best"
    assert download.headers["content-disposition"] == (
        f'attachment; filename="run-{run_id}-best.zip"'
    )

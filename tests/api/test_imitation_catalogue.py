"""The ``imitation`` learner in the catalogue (/api/algorithms): listed after the lookahead it
imitates, learned, with every hyperparameter bounded and its teacher's settings as dotted form
fields; a run with bad teacher settings is refused naming the field."""

from __future__ import annotations

from fastapi.testclient import TestClient


def test_imitation_is_listed_with_bounded_fields(client: TestClient) -> None:
    body = client.get("/api/algorithms").json()
    items = {item["name"]: item for item in body["items"]}
    imitation = items["imitation"]
    assert imitation["learned"] is True
    assert (imitation["display_name"], imitation["family"]) == ("imitation", "imitation")
    assert imitation["order"] > items["lookahead"]["order"]
    fields = {f["name"]: f for f in imitation["hyperparameters"]["fields"]}
    for name in ("episodes_per_iteration", "epochs", "batch_size", "beta_decay_iterations"):
        assert fields[name]["type"] == "integer" and fields[name]["minimum"] == 1, name
        assert fields[name]["maximum"] is not None, name
    for name in ("beta_initial", "beta_final"):
        assert (fields[name]["minimum"], fields[name]["maximum"]) == (0.0, 1.0), name
    assert fields["learning_rate"]["exclusive_minimum"] == 0.0
    # The teacher's settings: the lookahead's, and whether the base rule alone teaches.
    assert fields["teacher.model"]["enum"] == ["plant", "nominal"]
    assert fields["teacher.kind"]["enum"] == ["lookahead", "base_rule"]
    assert fields["teacher.passes"]["minimum"] == 1


def test_a_run_with_a_bad_teacher_is_refused_naming_the_field(client: TestClient) -> None:
    body = {
        "algorithm": "imitation",
        "rho_c": 0.01,
        "hyperparameters": {"teacher": {"model": "oracle"}},
    }
    response = client.post("/api/runs", json=body)
    assert response.status_code == 422, response.text
    fields = [error["field"] for error in response.json()["detail"]]
    assert any(field.endswith("teacher.model") for field in fields), fields


def test_a_run_with_its_teacher_settings_is_queued_as_given(client: TestClient) -> None:
    teacher = {"kind": "lookahead", "model": "nominal", "passes": 1, "horizon_steps": 20}
    body = {"algorithm": "imitation", "rho_c": 0.01, "hyperparameters": {"teacher": teacher}}
    response = client.post("/api/runs", json=body)
    assert response.status_code in (200, 201), response.text
    run = client.get(f"/api/runs/{response.json()['id']}").json()
    stored = run["config"]["hyperparameters"]["teacher"]  # with the defaults filled in
    assert {key: stored[key] for key in teacher} == teacher
    assert "teacher-model=nominal" in run["method"] and "teacher-h=20" in run["method"]

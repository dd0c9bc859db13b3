"""``/api/studies`` in process (no worker: the tests finish the trials' runs themselves)."""

from __future__ import annotations

import io
from collections.abc import Iterator
from pathlib import Path

import pandas as pd
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import Engine

from backend.app import create_app
from backend.settings import ServerSettings
from db import queue, studies
from db.engine import make_engine, read_session
from db.models import Run
from tests.api.conftest import data_dir, make_settings, migrated_template
from tests.studies.doubles import summary_of
from worker.config.study import default_search_space, trial_config

__all__ = ["data_dir", "migrated_template"]

ISSUE_BODY = {"algorithm": "ddqn", "rho_c": 0.01, "n_trials": 6, "config": {"total_steps": 600}}


@pytest.fixture
def settings(data_dir: Path) -> ServerSettings:
    return make_settings(data_dir)


@pytest.fixture
def api(settings: ServerSettings) -> Iterator[tuple[TestClient, Engine]]:
    engine = make_engine(settings.resolved_database_url)
    try:
        with TestClient(create_app(settings, engine)) as client:
            yield client, engine
    finally:
        engine.dispose()
        studies.dispose_storages()


def _finish(engine: Engine, run_id: int, cost: float) -> None:
    """Play the worker: claim the run, complete it with ``cost``, advance its study."""
    lease = queue.claim(engine, "test", lease_s=60, run_id=run_id)
    assert lease is not None
    queue.complete(engine, lease, summary_of(cost))
    study_id = studies.study_of_run(engine, run_id)
    assert study_id is not None
    studies.advance_study(engine, study_id, trial_config)


def _runs(engine: Engine, ids: list[int]) -> list[Run]:
    with read_session(engine) as session:
        return [session.get(Run, run_id) for run_id in ids]  # type: ignore[misc]


def test_the_issue_body_starts_a_study_with_default_fields(
    api: tuple[TestClient, Engine],
) -> None:
    client, engine = api
    response = client.post("/api/studies", json=ISSUE_BODY)
    assert response.status_code == 201, response.text
    study = response.json()
    assert study["status"] == "running" and study["n_trials"] == 6
    assert (study["sampler"], study["pruner"], study["seeds_per_trial"]) == ("tpe", "median", 1)
    assert study["objective"] == "cost"
    assert [p["name"] for p in study["search_space"]] == [
        p["name"] for p in default_search_space("ddqn")
    ]
    # parallel_trials (4) trials are queued at once, one run each, tagged with their study.
    assert study["trials_asked"] == 4 and len(study["trials"]) == 4
    run_ids = [trial["runs"][0]["run_id"] for trial in study["trials"]]
    for trial, run in zip(study["trials"], _runs(engine, run_ids), strict=True):
        assert run.status == "queued" and run.algorithm == "ddqn" and run.rho_c == 0.01
        assert run.config["total_steps"] == 600
        assert f"study:{study['id']}" in run.tags
        assert f"study:{study['id']}/trial:{trial['number']}" in run.tags
        for name, value in trial["params"].items():
            assert run.config["hyperparameters"][name] == value
    assert client.get("/api/studies").json()["total"] == 1


@pytest.mark.parametrize(
    ("body", "field", "words"),
    [
        (
            {"search_space": {"learning_rat": {}}},
            "search_space.learning_rat",
            "not a hyperparameter",
        ),
        (
            {"search_space": {"learning_rate": {"low": 1e-4, "high": 2.0}}},
            "search_space.learning_rate.high",
            "own bounds",
        ),
        (
            {"search_space": {"batch_size": {"choices": [0, 64]}}},
            "search_space.batch_size.choices.0",
            "own bounds",
        ),
        ({"n_trials": 1001}, "n_trials", "less than or equal to 1000"),
        (
            {"config": {"evaluation": {"action_selection": "sample"}}},
            "config.evaluation.action_selection",
            "stochastic policy",
        ),
        ({"algorithm": "always"}, "algorithm", "Input should be"),
    ],
)
def test_bad_input_is_a_422_naming_the_field(
    api: tuple[TestClient, Engine], body: dict, field: str, words: str
) -> None:
    client, engine = api
    response = client.post("/api/studies", json={**ISSUE_BODY, **body})
    assert response.status_code == 422, response.text
    detail = {item["field"]: item["msg"] for item in response.json()["detail"]}
    assert field in detail and words in detail[field], detail
    with read_session(engine) as session:
        assert session.query(Run).count() == 0  # nothing queued


def test_finished_trials_are_told_and_the_best_is_reported(
    api: tuple[TestClient, Engine],
) -> None:
    client, engine = api
    body = {
        "algorithm": "ddqn",
        "n_trials": 4,
        "parallel_trials": 2,
        "seeds_per_trial": 2,
        "sampler": "random",
        "sampler_seed": 7,
        "config": {"total_steps": 300},
        "search_space": {"learning_rate": {"low": 1e-4, "high": 1e-1}, "gamma": {}},
    }
    study = client.post("/api/studies", json=body).json()
    study_id = study["id"]
    assert len(study["trials"]) == 2 and all(len(t["runs"]) == 2 for t in study["trials"])
    seeds = [run.seed for run in _runs(engine, [r["run_id"] for r in study["trials"][0]["runs"]])]
    assert seeds == [0, 1]
    while True:  # finish every queued run: cost = learning rate (+ seed), so the best is known
        detail = client.get(f"/api/studies/{study_id}").json()
        queued = [
            (trial, run)
            for trial in detail["trials"]
            for run in trial["runs"]
            if run["status"] == "queued"
        ]
        if not queued:
            break
        trial, run = queued[0]
        seed = _runs(engine, [run["run_id"]])[0].seed
        _finish(engine, run["run_id"], trial["params"]["learning_rate"] + seed)
    assert detail["status"] == "completed" and detail["trials_asked"] == 4
    assert detail["trial_counts"] == {"running": 0, "complete": 4, "pruned": 0, "failed": 0}
    values = {t["number"]: t["value"] for t in detail["trials"]}
    best = min(detail["trials"], key=lambda t: t["value"])
    assert best["value"] == pytest.approx(best["params"]["learning_rate"] + 0.5)  # mean of seeds
    assert detail["best_trial"] == best["number"] and detail["best_value"] == min(values.values())
    assert detail["best_params"] == best["params"]
    assert detail["best_run_id"] == best["runs"][0]["run_id"]  # seed 0: the lower cost
    assert (
        detail["best_config"]["hyperparameters"]["learning_rate"] == best["params"]["learning_rate"]
    )
    assert detail["importances"] is not None and set(detail["importances"]) == {
        "learning_rate",
        "gamma",
    }
    # The best configuration queues as a run and as a sweep (what the dashboard's buttons send).
    run = client.post("/api/runs", json={**detail["best_config"], "name": "best of study"})
    assert run.status_code == 201, run.text
    config = detail["best_config"]
    base = {
        k: v
        for k, v in config.items()
        if k not in ("algorithm", "rho_c", "seed", "hyperparameters", "reevaluation")
    }
    sweep = client.post(
        "/api/sweeps",
        json={
            "name": "best over seeds",
            "algorithms": ["ddqn"],
            "rho_c": [config["rho_c"]],
            "seeds": [0, 1, 2],
            "base": base,
            "hyperparameters": {"ddqn": config["hyperparameters"]},
        },
    )
    assert sweep.status_code == 201, sweep.text
    # The CSV: one row per trial, numbers as numbers, one column per parameter.
    response = client.get(f"/api/studies/{study_id}/trials.csv")
    assert response.status_code == 200 and response.headers["content-type"].startswith("text/csv")
    frame = pd.read_csv(io.StringIO(response.text))
    assert list(frame["number"]) == [0, 1, 2, 3]
    assert frame["value"].tolist() == pytest.approx([values[n] for n in range(4)])
    assert {"param_learning_rate", "param_gamma"} <= set(frame.columns)


def test_stop_cancels_the_unfinished_trials(api: tuple[TestClient, Engine]) -> None:
    client, engine = api
    study = client.post("/api/studies", json={**ISSUE_BODY, "parallel_trials": 2}).json()
    first_run = study["trials"][0]["runs"][0]["run_id"]
    lease = queue.claim(engine, "test", lease_s=60, run_id=first_run)  # one running, one queued
    assert lease is not None
    stopped = client.post(f"/api/studies/{study['id']}/stop")
    assert stopped.status_code == 200, stopped.text
    detail = stopped.json()
    assert detail["status"] == "stopped"
    states = {t["number"]: t["state"] for t in detail["trials"]}
    assert states[detail["trials"][1]["number"]] == "failed"  # its queued run was cancelled
    assert states[detail["trials"][0]["number"]] == "running"  # until its worker stops it
    assert _runs(engine, [first_run])[0].cancel_requested
    queue.finish(engine, lease, queue.RunStatus.CANCELLED)  # the worker saw the cancel
    studies.advance_study(engine, study["id"], trial_config)
    detail = client.get(f"/api/studies/{study['id']}").json()
    assert detail["trial_counts"]["failed"] == 2 and detail["trials_asked"] == 2  # no new ones
    assert detail["finished_at"] is not None
    assert client.post("/api/studies/999/stop").status_code == 404
    assert client.get("/api/studies/999").status_code == 404
    assert client.get("/api/studies/999/trials.csv").status_code == 404

"""The final evaluation through the API: the run's new summary keys and evaluation JSON, the
evaluation-episode CSV exports (per run and bulk), and re-evaluations of stored checkpoints
(POST/GET /api/runs/{id}/evaluations)."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import pandas as pd
import pytest
from fastapi.testclient import TestClient
from pandas.api.types import is_integer_dtype, is_numeric_dtype
from sqlalchemy import Engine

from db import queue
from tests.api.conftest import (
    EVALUATION,
    SUMMARY,
    claim_run,
    config_dict,
    evaluated,
    store_finished_run,
    trained_run,
)

EPISODE_COLUMNS = [
    "run_id", "attempt", "model", "set", "index", "return", "cost", "A_f", "E_mpc",
    "mpc_solves", "mpc_time_s", "length", "outcome",
]  # fmt: skip


def fields_of(response: Any) -> list[str]:
    return [error["field"] for error in response.json()["detail"]]


def read_csv(response: Any) -> pd.DataFrame:
    assert response.status_code == 200, response.text
    assert response.headers["content-type"].startswith("text/csv")
    return pd.read_csv(io.StringIO(response.text))


# --- the run's final evaluation --------------------------------------------------------------


def test_a_run_carries_its_final_evaluation(client: TestClient, engine: Engine, data_dir: Path):
    run_id = trained_run(engine, data_dir)
    response = client.get(f"/api/runs/{run_id}")
    assert response.status_code == 200
    run = response.json()
    assert run["action_selection"] == "greedy" and run["source_run_id"] is None
    assert run["evaluation"] == EVALUATION
    assert run["summary"] == SUMMARY
    baseline = client.get(f"/api/runs/{store_finished_run(engine, seed=5)}").json()
    assert baseline["summary"]["outcome_ok"] is None and baseline["summary"]["best_cost"] is None
    assert baseline["evaluation"] is None and baseline["action_selection"] is None
    assert client.get("/api/runs?sort=-outcome_off_path").json()["items"][0]["id"] == run_id


def test_runs_csv_has_the_new_summary_and_evaluation_columns(
    client: TestClient, engine: Engine, data_dir: Path
) -> None:
    source = trained_run(engine, data_dir)
    reevaluation = client.post(f"/api/runs/{source}/evaluations", json={}).json()["id"]
    frame = read_csv(client.get("/api/runs.csv?sort=id"))
    for column in ["outcome_ok", "outcome_off_path", "outcome_left_band", "validation_cost",
                   "best_cost", "best_A_f", "best_E_mpc"]:  # fmt: skip
        assert column in frame.columns and is_numeric_dtype(frame[column]), column
    assert frame["action_selection"].tolist()[0] == "greedy"
    # as /api/compare labels them: a re-evaluation is never averaged with its source
    assert frame["method"].tolist() == ["ddqn", "ddqn[re-eval]"]
    assert frame["source_run_id"].isna().tolist() == [True, False]
    assert frame.loc[frame["id"] == reevaluation, "source_run_id"].item() == source


def test_compare_sums_the_outcome_counts(client: TestClient, engine: Engine, data_dir: Path):
    a = trained_run(engine, data_dir, seed=0)
    b = trained_run(engine, data_dir, seed=1)
    cell = client.get(f"/api/compare?ids={a},{b}").json()["matrix"]["cells"][0]
    assert cell["n"] == 2
    assert cell["sum"] == {"outcome_ok": 4.0, "outcome_off_path": 2.0, "outcome_left_band": 0.0}
    assert cell["mean"]["best_cost"] == pytest.approx(0.3) and cell["std"]["outcome_ok"] == 0.0
    frame = read_csv(client.get(f"/api/compare.csv?ids={a},{b}"))
    assert frame["outcome_off_path_sum"].tolist() == [2.0]
    assert frame["validation_cost_mean"].tolist() == [pytest.approx(0.25)]


# --- evaluation episodes CSV -------------------------------------------------------------


def test_evaluation_episodes_csv_of_one_run(client: TestClient, engine: Engine, data_dir: Path):
    run_id = trained_run(engine, data_dir)
    response = client.get(f"/api/runs/{run_id}/evaluation_episodes.csv")
    assert (
        f'filename="run-{run_id}-evaluation-episodes.csv"'
        in response.headers["content-disposition"]
    )
    frame = read_csv(response)
    assert list(frame.columns) == EPISODE_COLUMNS
    assert frame["model"].tolist() == ["best"] * 3 + ["final"] * 3
    assert frame["index"].tolist() == [0, 1, 2, 0, 1, 2]
    assert frame.loc[frame["model"] == "final", "cost"].tolist() == pytest.approx([0.2, 0.21, 0.22])
    for column in ["run_id", "attempt", "index", "mpc_solves", "length"]:
        assert is_integer_dtype(frame[column]), column
    assert (frame["return"] < 0).all() and set(frame["outcome"]) == {"ok"}
    assert client.get("/api/runs/999/evaluation_episodes.csv").status_code == 404
    empty = read_csv(client.get(f"/api/runs/{store_finished_run(engine, seed=3)}/"
                                "evaluation_episodes.csv"))  # fmt: skip
    assert list(empty.columns) == EPISODE_COLUMNS and len(empty) == 0


def test_evaluation_episodes_csv_has_the_current_attempt_only(
    client: TestClient, engine: Engine
) -> None:
    run_id = queue.enqueue(engine, config_dict("ddqn"))
    first = claim_run(engine, run_id)
    queue.finish(engine, first, queue.RunStatus.CANCELLED, summary=SUMMARY,
                 evaluation_episodes=[evaluated("final", "x0", 0, cost=5.0)])  # fmt: skip
    queue.retry(engine, run_id)
    second = claim_run(engine, run_id)
    queue.complete(engine, second, SUMMARY, evaluation_episodes=[evaluated("final", "x0", 0)])
    frame = read_csv(client.get(f"/api/runs/{run_id}/evaluation_episodes.csv"))
    assert frame[["attempt", "cost", "outcome"]].values.tolist() == [[2, 0.2, "ok"]]


def test_bulk_evaluation_episodes_csv(client: TestClient, engine: Engine, data_dir: Path):
    configs = [config_dict("ddqn", seed=seed) for seed in (0, 1)]
    sweep_id, run_ids = queue.enqueue_sweep(engine, "grid", {}, configs)
    for index, run_id in enumerate(run_ids):
        lease = claim_run(engine, run_id)
        queue.complete(engine, lease, SUMMARY,
                       evaluation_episodes=[evaluated("final", "test", i, 0.1 * (index + 1))
                                            for i in range(2)])  # fmt: skip
    other = trained_run(engine, data_dir, seed=7)
    swept = client.get(f"/api/evaluation_episodes.csv?sweep_id={sweep_id}")
    assert (
        f'filename="sweep-{sweep_id}-evaluation-episodes.csv"'
        in swept.headers["content-disposition"]
    )
    frame = read_csv(swept)
    assert list(frame.columns) == EPISODE_COLUMNS
    assert frame[["run_id", "index"]].values.tolist() == [
        [run_ids[0], 0], [run_ids[0], 1], [run_ids[1], 0], [run_ids[1], 1]
    ]  # fmt: skip
    # paired: the same test start in both runs, one row each
    paired = frame.pivot(index="index", columns="run_id", values="cost")
    assert paired[run_ids[1]].tolist() == pytest.approx([0.2, 0.2])
    listed = read_csv(client.get(f"/api/evaluation_episodes.csv?ids={other},{run_ids[0]}"))
    assert sorted(set(listed["run_id"])) == sorted([other, run_ids[0]]) and len(listed) == 8


@pytest.mark.parametrize(
    ("query", "status", "field"),
    [
        ("", 422, "sweep_id"),
        ("sweep_id=1&ids=1", 422, "sweep_id"),
        ("ids=1,x", 422, "ids"),
        ("sweep_id=0", 422, "sweep_id"),
        ("sweep_id=99", 404, None),
        ("ids=99", 404, None),
    ],
)
def test_bulk_evaluation_episodes_csv_errors(
    client: TestClient, engine: Engine, query: str, status: int, field: str | None
) -> None:
    queue.enqueue_sweep(engine, "grid", {}, [config_dict()])
    response = client.get(f"/api/evaluation_episodes.csv?{query}")
    assert response.status_code == status, response.text
    if field is not None:
        assert fields_of(response) == [field]


# --- re-evaluation -------------------------------------------------------------------------


def test_reevaluation_is_queued_with_the_checkpoints(
    client: TestClient, engine: Engine, data_dir: Path
) -> None:
    source = trained_run(engine, data_dir, algorithm="ppo")
    overrides = {
        "evaluation.action_selection": "greedy",
        "evaluation.test_starts": 50,
        "evaluation.validation_starts": 10,
    }
    response = client.post(f"/api/runs/{source}/evaluations", json={"overrides": overrides})
    assert response.status_code == 202, response.text
    run = response.json()
    assert run["status"] == "queued" and run["source_run_id"] == source
    assert run["tags"] == ["re-evaluation"]
    assert run["name"] == (  # the settings in the order of EvaluationConfig's fields
        f'evaluation of run {source}: evaluation.action_selection="greedy", '
        "evaluation.validation_starts=10, evaluation.test_starts=50"
    )
    config = run["config"]
    assert config["reevaluation"] == {
        "source_run_id": source,
        "checkpoints": {
            "final": "artifacts/run-s0/attempt-1/final.zip",
            "best": "artifacts/run-s0/attempt-1/best.zip",
        },
    }
    assert config["evaluation"]["action_selection"] == "greedy"
    assert config["evaluation"]["test_starts"] == 50
    trained = client.get(f"/api/runs/{source}").json()["config"]
    assert {k: v for k, v in config.items() if k not in ("evaluation", "reevaluation")} == {
        k: v for k, v in trained.items() if k not in ("evaluation", "reevaluation")
    }  # nothing the policy was trained with changed
    plain = client.post(f"/api/runs/{source}/evaluations")  # no body: the same settings
    assert plain.status_code == 202 and plain.json()["name"] == f"evaluation of run {source}"


@pytest.mark.parametrize(
    ("overrides", "status", "field"),
    [
        ({"scenario.path.period_m": 60}, 422, "overrides.scenario.path.period_m"),
        ({"rho_c": 0.1}, 422, "overrides.rho_c"),
        ({"hyperparameters.gamma": 0.5}, 422, "overrides.hyperparameters.gamma"),
        ({"evaluation.test_starts": -1}, 422, "overrides.evaluation.test_starts"),
        ({"evaluation.test_starts": "many"}, 422, "overrides.evaluation.test_starts"),
        ({"evaluation": {"test_starts": -1}}, 422, "overrides.evaluation.test_starts"),
        ({"evaluation.colour": 1}, 422, "overrides.evaluation.colour"),
        ({"evaluation.test_starts.x": 1}, 422, "overrides.evaluation.test_starts.x"),
        ({"eval_episodes": 0}, 422, "overrides.eval_episodes"),
        # valid settings that this run's policy cannot take: the stored state refuses them
        ({"evaluation.action_selection": "sample"}, 409, "overrides.evaluation.action_selection"),
        (
            {"evaluation": {"action_selection": "sample"}},
            409,
            "overrides.evaluation.action_selection",
        ),
    ],
)
def test_a_refused_override_names_its_field(
    client: TestClient, engine: Engine, data_dir: Path, overrides: dict, status: int, field: str
) -> None:
    source = trained_run(engine, data_dir)  # ddqn: greedy only
    response = client.post(f"/api/runs/{source}/evaluations", json={"overrides": overrides})
    assert response.status_code == status, response.text
    assert fields_of(response) == [field]
    error = response.json()["detail"][0]
    assert error["loc"][:2] == ["body", "overrides"] and error["msg"]
    assert client.get("/api/runs").json()["total"] == 1  # nothing queued


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ({"overrides": {"bad key": 1}}, "overrides.bad key"),
        ({"overrides": {"": 1}}, "overrides."),
        ({"overrides": [1]}, "overrides"),
        ({"override": {}}, "override"),
        ({"overrides": {f"evaluation.k{i}": 1 for i in range(21)}}, "overrides"),
    ],
)
def test_malformed_requests_are_422(
    client: TestClient, engine: Engine, data_dir: Path, body: dict, field: str
) -> None:
    source = trained_run(engine, data_dir)
    response = client.post(f"/api/runs/{source}/evaluations", json=body)
    assert response.status_code == 422, response.text
    assert any(f.startswith(field) for f in fields_of(response)), response.json()


def test_what_cannot_be_reevaluated_is_409(client: TestClient, engine: Engine, data_dir: Path):
    baseline = store_finished_run(engine, algorithm="periodic")
    running = queue.enqueue(engine, config_dict("ddqn", seed=9))
    claim_run(engine, running)
    queued = client.post("/api/runs", json={"algorithm": "ddqn"}).json()["id"]
    failed = queue.enqueue(engine, config_dict("ddqn", seed=8))
    queue.fail(engine, claim_run(engine, failed), "boom")
    no_checkpoints = trained_run(engine, data_dir, kinds=("best",), seed=1)
    missing_file = trained_run(engine, data_dir, write_files=False, seed=2)
    source = trained_run(engine, data_dir, seed=3)
    reevaluation = client.post(f"/api/runs/{source}/evaluations", json={}).json()["id"]
    cases = {
        baseline: "baseline",
        running: "is running: only a succeeded run",
        queued: "is queued: only a succeeded run",
        failed: "is failed: only a succeeded run",
        no_checkpoints: "no final checkpoint",
        missing_file: "is missing",
        reevaluation: f"re-evaluation of run {source}",
    }
    for run_id, message in cases.items():
        response = client.post(f"/api/runs/{run_id}/evaluations", json={})
        assert response.status_code == 409, (run_id, response.text)
        assert message in response.json()["detail"], response.json()
        listed = client.get(f"/api/runs/{run_id}/evaluations").json()
        assert listed["reevaluable"] is False and message in listed["reason"]
    assert client.post("/api/runs/999/evaluations", json={}).status_code == 404
    assert client.get("/api/runs/999/evaluations").status_code == 404


def test_a_runs_evaluations_list_its_own_and_the_reevaluations(
    client: TestClient, engine: Engine, data_dir: Path
) -> None:
    source = trained_run(engine, data_dir)
    first = client.post(
        f"/api/runs/{source}/evaluations", json={"overrides": {"evaluation.test_starts": 20}}
    ).json()
    second = client.post(f"/api/runs/{source}/evaluations", json={}).json()
    # The first re-evaluation runs and succeeds.
    lease = claim_run(engine, first["id"])
    queue.complete(
        engine,
        lease,
        {**SUMMARY, "cost": 0.5},
        evaluation={**EVALUATION, "summary_sets": ["test"]},
        evaluation_episodes=[evaluated("final", "test", i) for i in range(2)],
    )
    response = client.get(f"/api/runs/{source}/evaluations")
    assert response.status_code == 200
    listed = response.json()
    assert listed["run_id"] == source and listed["reevaluable"] is True and listed["reason"] is None
    own = listed["own"]
    assert own["run_id"] == source and own["status"] == "succeeded"
    assert own["action_selection"] == "greedy" and own["evaluation"] == EVALUATION
    assert own["summary"]["outcome_off_path"] == 1.0 and own["changed"] == {}
    assert own["settings"]["evaluation"]["test_starts"] == 0
    assert set(own["settings"]) == {"evaluation", "eval_episodes", "eval_random_episodes"}
    assert [r["run_id"] for r in listed["reevaluations"]] == [first["id"], second["id"]]
    done, waiting = listed["reevaluations"]
    assert done["status"] == "succeeded" and done["summary"]["cost"] == 0.5
    assert done["changed"] == {"evaluation.test_starts": 20}
    assert done["evaluation"]["summary_sets"] == ["test"]
    assert waiting["status"] == "queued" and waiting["changed"] == {}
    assert waiting["summary"]["cost"] is None and waiting["evaluation"] is None
    own_of_reevaluation = client.get(f"/api/runs/{first['id']}/evaluations").json()
    assert own_of_reevaluation["reevaluations"] == []
    # Deleting the trained run keeps its re-evaluations, which then point nowhere.
    assert client.delete(f"/api/runs/{source}").status_code == 204
    assert client.get(f"/api/runs/{first['id']}").json()["source_run_id"] is None


def test_clones_of_reevaluations_keep_to_evaluation_settings(
    client: TestClient, engine: Engine, data_dir: Path
) -> None:
    source = trained_run(engine, data_dir)
    reevaluation = client.post(f"/api/runs/{source}/evaluations", json={}).json()["id"]
    clone = client.post(
        f"/api/runs/{reevaluation}/clone", json={"overrides": {"evaluation": {"test_starts": 5}}}
    )
    assert clone.status_code == 201, clone.text
    assert clone.json()["config"]["reevaluation"]["source_run_id"] == source
    # rho_c is a valid override, but not for a re-evaluation: its stored state refuses it
    refused = client.post(f"/api/runs/{reevaluation}/clone", json={"overrides": {"rho_c": 0.5}})
    assert refused.status_code == 409 and fields_of(refused) == ["overrides.rho_c"]
    forged = client.post(
        f"/api/runs/{source}/clone",
        json={"overrides": {"reevaluation": {"source_run_id": source,
                                             "checkpoints": {"final": "/etc/passwd"}}}},
    )  # fmt: skip
    assert forged.status_code == 422 and fields_of(forged) == ["overrides.reevaluation"]

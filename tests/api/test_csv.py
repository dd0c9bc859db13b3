"""CSV exports: attachments with safe names, neutralised text, numeric columns for pandas."""

from __future__ import annotations

import io

import pandas as pd
import pytest
from fastapi.testclient import TestClient
from pandas.api.types import is_integer_dtype, is_numeric_dtype
from sqlalchemy import Engine

from backend.responses import SUMMARY_KEYS  # the stored summary columns
from tests.api.conftest import store_finished_run
from worker.config.sink import TRACE_FIELDS

INJECTIONS = ["=1+2", "+SUM(A1)", "-2+3", "@cmd", "\tx", "\rx", '=HYPERLINK("http://x")']


def read_csv(response: object) -> pd.DataFrame:
    assert response.status_code == 200  # type: ignore[attr-defined]
    return pd.read_csv(io.StringIO(response.text))  # type: ignore[attr-defined]


def _attachment_name(response: object) -> str:
    disposition = response.headers["content-disposition"]  # type: ignore[attr-defined]
    assert disposition.startswith("attachment; filename=")
    return str(disposition.split("=", 1)[1].strip('"'))


def test_runs_csv_neutralises_names_and_keeps_numbers(client: TestClient, engine: Engine) -> None:
    ids = [
        store_finished_run(engine, name=name, rho_c=0.01 * i) for i, name in enumerate(INJECTIONS)
    ]
    response = client.get("/api/runs.csv?sort=id")
    assert response.headers["content-type"].startswith("text/csv")
    assert _attachment_name(response) == "runs.csv"
    frame = read_csv(response)
    assert frame["id"].tolist() == ids
    for raw, written in zip(INJECTIONS, frame["name"], strict=True):
        assert written == "'" + raw, (raw, written)
    for column in [
        "return",
        "cost",
        "A_f",
        "E_mpc",
        "mpc_solves",
        "wall_time_s",
        "rho_c",
        "progress",
    ]:
        assert is_numeric_dtype(frame[column]), column
    assert (frame["return"] < 0).all()  # negative returns are numbers, not "'-0.1" text
    assert is_integer_dtype(frame["id"]) and is_integer_dtype(frame["seed"])


def test_runs_csv_uses_the_list_filters(client: TestClient, engine: Engine) -> None:
    store_finished_run(engine, algorithm="ddqn")
    store_finished_run(engine, algorithm="ppo", tags=("keep",))
    frame = read_csv(client.get("/api/runs.csv?tag=keep"))
    assert frame["algorithm"].tolist() == ["ppo"]
    assert client.get("/api/runs.csv?sort=nope").status_code == 422


def test_runs_csv_ends_with_notes_and_uuid(client: TestClient, engine: Engine) -> None:
    noted = store_finished_run(engine)
    plain = store_finished_run(engine, seed=1)
    notes = '- first line, "quoted"\n=second line'
    assert client.patch(f"/api/runs/{noted}", json={"notes": notes}).status_code == 200
    frame = read_csv(client.get("/api/runs.csv?sort=id"))
    columns = list(frame.columns)
    assert columns[:5] == ["id", "name", "algorithm", "method", "baseline_setting"]
    assert columns[-3:] == ["error", "notes", "uuid"]  # appended: readers by position keep
    assert frame["notes"].tolist()[0] == "'" + notes  # multi-line, neutralised like all text
    assert frame["notes"].isna().tolist() == [False, True]  # no notes: an empty cell
    runs = {run_id: client.get(f"/api/runs/{run_id}").json() for run_id in (noted, plain)}
    assert frame["uuid"].tolist() == [runs[noted]["uuid"], runs[plain]["uuid"]]


def test_text_cells_of_tags_and_errors_are_neutralised(client: TestClient, engine: Engine) -> None:
    run = client.post("/api/runs", json={"algorithm": "always", "tags": ["-x", "@y"]}).json()
    frame = read_csv(client.get("/api/runs.csv"))
    assert frame.loc[frame["id"] == run["id"], "tags"].item() == "'-x;@y"


def test_episodes_csv_is_numeric(client: TestClient, engine: Engine) -> None:
    run_id = store_finished_run(engine, episodes=4)
    response = client.get(f"/api/runs/{run_id}/episodes.csv")
    assert _attachment_name(response) == f"run-{run_id}-episodes.csv"
    frame = read_csv(response)
    assert frame["episode"].tolist() == [0, 1, 2, 3]
    assert all(is_numeric_dtype(frame[column]) for column in frame.columns)
    assert (frame["train_return"] < 0).all()
    assert frame["eval_return"].isna().sum() == 3 and frame["eval_return"].iloc[-1] == -0.119
    assert client.get("/api/runs/999/episodes.csv").status_code == 404


def test_trace_csv_is_full_resolution_and_numeric(client: TestClient, engine: Engine) -> None:
    run_id = store_finished_run(engine, episodes=2, trace_steps=5000)
    response = client.get(f"/api/runs/{run_id}/trace.csv")
    assert _attachment_name(response) == f"run-{run_id}-trace-episode-1.csv"
    frame = read_csv(response)
    assert list(frame.columns) == list(TRACE_FIELDS) and len(frame) == 5000
    assert all(is_numeric_dtype(frame[column]) for column in frame.columns)
    assert is_integer_dtype(frame["a"])
    assert (frame["l_y"] < 0).any()
    assert client.get(f"/api/runs/{run_id}/trace.csv?episode=0").status_code == 404
    assert client.get(f"/api/runs/{run_id}/trace.csv?episode=x").status_code == 422


def test_compare_csv(client: TestClient, engine: Engine) -> None:
    a = store_finished_run(engine, algorithm="ddqn", seed=0)
    b = store_finished_run(engine, algorithm="ddqn", seed=1)
    response = client.get(f"/api/compare.csv?ids={a},{b}")
    assert _attachment_name(response) == "compare.csv"
    frame = read_csv(response)
    assert frame["algorithm"].tolist() == ["ddqn"] and frame["n"].tolist() == [2]
    assert frame["run_ids"].tolist() == [f"{a};{b}"]
    numeric = [c for c in frame.columns if c.endswith(("_mean", "_std"))]
    assert len(numeric) == 2 * len(SUMMARY_KEYS) and all(
        is_numeric_dtype(frame[c]) for c in numeric
    )
    assert frame["return_mean"].item() < 0


@pytest.mark.parametrize("ids", ["", "1,x"])
def test_compare_csv_rejects_bad_ids(client: TestClient, ids: str) -> None:
    assert client.get(f"/api/compare.csv?ids={ids}").status_code == 422

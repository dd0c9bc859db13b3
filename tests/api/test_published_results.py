"""The published results (``docs/results/``) restored on first start: ``POST
/api/published-results`` and ``empc restore-published`` restore the recipe's four sweeps
(``worker.config.grids.published.PUBLISHED_RESULTS``) by the same function, idempotently."""

from __future__ import annotations

import argparse
import csv
import json
from collections import Counter
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import Engine, func, select

from backend.app import create_app
from db.engine import read_session
from db.models import EvaluationEpisode, Run, Sweep
from db.settings import REPO_PUBLISHED_RESULTS_DIR
from tests.api.conftest import make_settings
from worker.cli import restore_published
from worker.config.grids.published import PUBLISHED_RESULTS

EXPORT = REPO_PUBLISHED_RESULTS_DIR
FINISHED = ("succeeded", "failed", "cancelled")


def _export_runs_per_sweep() -> Counter[int]:
    with (EXPORT / "runs.csv").open(newline="", encoding="utf-8") as handle:
        return Counter(
            int(row["sweep_id"]) for row in csv.DictReader(handle) if row["status"] in FINISHED
        )


def _export_episodes() -> int:
    with (EXPORT / "evaluation_episodes.csv").open(newline="", encoding="utf-8") as handle:
        return sum(1 for _ in csv.DictReader(handle))


def _database_runs_per_sweep(engine: Engine) -> Counter[int]:
    with read_session(engine) as session:
        rows = session.execute(select(Run.sweep_id, func.count()).group_by(Run.sweep_id)).all()
    return Counter({int(sweep_id): count for sweep_id, count in rows if sweep_id is not None})


def test_the_recipe_covers_every_sweep_of_the_export_in_order() -> None:
    assert [step.export_sweep_id for step in PUBLISHED_RESULTS] == sorted(_export_runs_per_sweep())


def test_post_restores_the_four_sweeps_once(client: TestClient, engine: Engine) -> None:
    status = client.get("/api/published-results").json()
    assert status["available"] and not status["restoring"]
    assert status["steps"] == len(PUBLISHED_RESULTS) == 4

    response = client.post("/api/published-results")
    assert response.status_code == 200, response.text
    body = response.json()
    expected = _export_runs_per_sweep()
    # Restored in the export's order, the new database numbers the sweeps as the export does.
    assert {s["sweep_id"]: s["restored"] for s in body["sweeps"]} == dict(expected)
    assert [s["export_sweep_id"] for s in body["sweeps"]] == [1, 2, 3, 4]
    assert body["restored"] == sum(expected.values()) == 513
    assert _database_runs_per_sweep(engine) == expected
    with read_session(engine) as session:
        assert session.scalar(select(func.count()).select_from(Sweep)) == 4
        episodes = session.scalar(select(func.count()).select_from(EvaluationEpisode))
    assert episodes is not None
    assert 0 < episodes <= _export_episodes()  # the latest attempt's of each run
    listed = client.get("/api/runs", params={"limit": 1}).json()
    assert listed["total"] == 513

    again = client.post("/api/published-results").json()
    assert again["restored"] == 0
    assert [s["already_present"] for s in again["sweeps"]] == [
        expected[s["sweep_id"]] for s in again["sweeps"]
    ]
    assert _database_runs_per_sweep(engine) == expected


@pytest.mark.parametrize("where", ["nowhere", "empty"])
def test_a_missing_export_is_a_clear_404(where: str, data_dir: Path, tmp_path: Path) -> None:
    directory = None if where == "nowhere" else tmp_path / "empty"
    if directory is not None:
        directory.mkdir()
    settings = make_settings(data_dir, published_results_dir=directory)
    with TestClient(create_app(settings)) as client:
        status = client.get("/api/published-results").json()
        response = client.post("/api/published-results")
    assert status["available"] is False
    assert "EMPC_PUBLISHED_RESULTS_DIR" in status["reason"]
    assert response.status_code == 404
    assert "EMPC_PUBLISHED_RESULTS_DIR" in response.json()["detail"]
    if directory is not None:
        assert str(directory) in response.json()["detail"]


def test_cli_restores_the_same_and_twice_adds_nothing(
    data_dir: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("EMPC_DATA_DIR", str(data_dir))
    monkeypatch.delenv("EMPC_DATABASE_URL", raising=False)
    from db.settings import get_settings

    get_settings.cache_clear()
    args = argparse.Namespace(directory=EXPORT, dry_run=False)
    assert restore_published.main(args) == 0
    captured = capsys.readouterr()
    lines = [json.loads(line) for line in captured.out.splitlines()]
    expected = _export_runs_per_sweep()
    assert {line["sweep_id"]: line["restored"] for line in lines} == dict(expected)
    assert "restoring sweep 4 of 4" in captured.err
    assert restore_published.main(args) == 0
    again = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [line["restored"] for line in again] == [0, 0, 0, 0]
    assert sum(line["already_present"] for line in again) == 513
    get_settings.cache_clear()


def test_cli_names_the_setting_when_the_export_is_missing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = argparse.Namespace(directory=tmp_path, dry_run=False)
    assert restore_published.main(args) == 2
    assert "EMPC_PUBLISHED_RESULTS_DIR" in capsys.readouterr().err


def test_docs_grids_gives_the_recipe_as_declared() -> None:
    text = (EXPORT.parents[0] / "grids.md").read_text(encoding="utf-8")
    for step in PUBLISHED_RESULTS:
        assert step.command() in text

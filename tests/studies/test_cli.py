"""``empc study`` in a subprocess against a SQLite file: create (its first trials queued), show,
list, stop, and refused input naming the field, with no worker running."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from db.engine import make_engine, read_session
from db.models import Run
from tests.store.conftest import ROOT

pytestmark = pytest.mark.timeout(180)


def _study(data_dir: Path, *args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "EMPC_DATA_DIR": str(data_dir)}
    env.pop("EMPC_DATABASE_URL", None)
    return subprocess.run(
        [sys.executable, "-m", "worker.cli", "study", *args],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


def _json(done: subprocess.CompletedProcess[str]) -> dict[str, Any]:
    assert done.returncode == 0, done.stderr
    data: dict[str, Any] = json.loads(done.stdout)
    return data


def test_create_show_list_and_stop_a_study(tmp_path: Path) -> None:
    created = _json(
        _study(
            tmp_path,
            "create",
            "--algorithm", "ddqn",
            "--name", "cli study",
            "--n-trials", "5",
            "--parallel-trials", "2",
            "--seeds-per-trial", "2",
            "--sampler", "random",
            "--sampler-seed", "4",
            "--set", "total_steps=600",
            "--set", "evaluation.validation_starts=2",
            "--space", '{"learning_rate": {"low": 1e-4, "high": 1e-2}}',
            "--hyperparameters", '{"hidden_sizes": [16]}',
            "--tag", "from-cli",
            "--json",
        )
    )  # fmt: skip
    assert created["status"] == "running" and created["objective"] == "validation_cost"
    assert created["trials_asked"] == 2 and created["trial_counts"]["running"] == 2
    trials = created["trials"]
    assert [trial["number"] for trial in trials] == [0, 1]
    assert all(1e-4 <= trial["params"]["learning_rate"] <= 1e-2 for trial in trials)
    run_ids = [run_id for trial in trials for run_id in trial["run_ids"]]
    assert len(run_ids) == 4  # 2 trials x 2 seeds, queued for the workers
    engine = make_engine(f"sqlite:///{tmp_path / 'empc.sqlite3'}")
    try:
        with read_session(engine) as session:
            runs = [session.get(Run, run_id) for run_id in run_ids]
            assert all(run is not None and run.status == "queued" for run in runs)
            configs = [run.config for run in runs if run is not None]
            assert sorted(config["seed"] for config in configs) == [0, 0, 1, 1]
            assert {config["total_steps"] for config in configs} == {600}
            assert {config["evaluation"]["validation_starts"] for config in configs} == {2}
            assert {tuple(config["hyperparameters"]["hidden_sizes"]) for config in configs} == {
                (16,)
            }
            assert all(
                {"from-cli", f"study:{created['id']}"} <= set(run.tags) for run in runs if run
            )
    finally:
        engine.dispose()

    shown = _json(_study(tmp_path, "show", str(created["id"]), "--json"))
    assert shown == created
    readable = _study(tmp_path, "show", str(created["id"]))
    assert readable.returncode == 0 and "cli study [running]" in readable.stdout
    listed = _study(tmp_path, "list")
    assert listed.returncode == 0 and "cli study" in listed.stdout and "2/5 trials" in listed.stdout

    stopped = _study(tmp_path, "stop", str(created["id"]))
    assert stopped.returncode == 0, stopped.stderr
    after = _json(_study(tmp_path, "show", str(created["id"]), "--json"))
    assert after["status"] == "stopped" and after["trials_asked"] == 2
    assert after["trial_counts"]["failed"] == 2  # their queued runs were cancelled


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--space", '{"learning_rat": {}}'], "search_space.learning_rat"),
        (["--space", '{"learning_rate": {"high": 5.0}}'], "search_space.learning_rate.high"),
        (["--n-trials", "1001"], "n_trials"),
        (["--set", "total_steps=-3"], "config.total_steps"),
        (["--space", "{not json"], "--space"),
    ],
)
def test_refused_input_names_the_field_and_writes_nothing(
    tmp_path: Path, args: list[str], message: str
) -> None:
    refused = _study(tmp_path, "create", "--algorithm", "ddqn", *args)
    assert refused.returncode == 2
    assert message in refused.stderr, refused.stderr
    empty = _study(tmp_path, "list")
    assert empty.returncode == 0 and empty.stdout == ""


def test_an_unknown_study_is_an_error(tmp_path: Path) -> None:
    missing = _study(tmp_path, "show", "99")
    assert missing.returncode == 1 and "study 99 not found" in missing.stderr

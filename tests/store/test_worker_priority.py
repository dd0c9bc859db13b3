"""Run processes run at a lower CPU priority than the worker and the API
(``EMPC_WORKER_RUN_NICE``, default 10), never higher than the worker was started with."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from sqlalchemy import Engine

from db.settings import Settings
from tests.store import doubles
from tests.store.conftest import WorkerPool, enqueue_scripted, run_row, wait_until

FINISHED = {"succeeded", "failed", "cancelled"}
ROOT = Path(__file__).resolve().parents[2]


def _niceness_seen_by_run(engine: Engine, workers: WorkerPool, env: dict[str, str]) -> int:
    run_id = enqueue_scripted(engine, doubles.OK)
    workers.start(env=env, exit_when_idle=True)
    wait_until(lambda: run_row(engine, run_id).status in FINISHED, 60, "the run to finish")
    run = run_row(engine, run_id)
    assert run.status == "succeeded", run.error
    lines = [line for line in run.log.splitlines() if line.startswith("niceness ")]
    assert len(lines) == 1, run.log
    return int(lines[0].split()[1])


@pytest.mark.parametrize(("setting", "wanted"), [("7", 7), (None, 10), ("0", 0)])
def test_run_processes_run_at_the_configured_niceness(
    engine: Engine,
    workers: WorkerPool,
    setting: str | None,
    wanted: int,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # tests/conftest.py sets 0 for the suite; the default case needs it unset.
    monkeypatch.delenv("EMPC_WORKER_RUN_NICE", raising=False)
    env = {"EMPC_WORKER_RUN_NICE": setting} if setting is not None else {}
    # The workers inherit this process's niceness; a run is never given a higher priority.
    expected = max(wanted, os.nice(0))
    assert _niceness_seen_by_run(engine, workers, env) == expected


def test_the_setting_is_bounded() -> None:
    with pytest.raises(ValueError, match="worker_run_nice"):
        Settings(worker_run_nice=20)
    with pytest.raises(ValueError, match="worker_run_nice"):
        Settings(worker_run_nice=-1)


def test_lower_cpu_priority_never_raises_priority() -> None:
    """In a child process (this one keeps its priority): up to 5, then asking for 3 keeps 5."""
    code = "from worker.runner.run_process import lower_cpu_priority as lower; print(lower(5), lower(3))"
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT
    )
    start = max(5, os.nice(0))
    assert result.stdout.split() == [str(start), str(start)]

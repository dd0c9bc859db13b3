"""``EMPC_TEST_RUN_FUNCTION`` is honoured only for a function of the test suite: any other value
stops ``empc worker`` before it touches the database, naming the variable."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from worker.runner.run_process import (
    DEFAULT_RUN_FUNCTION,
    TEST_RUN_FUNCTION_ENV,
    TestRunFunctionRefused,
    run_function_from_environment,
)

ROOT = Path(__file__).resolve().parents[2]


def test_unset_or_empty_runs_the_real_training() -> None:
    assert run_function_from_environment({}) == DEFAULT_RUN_FUNCTION
    assert run_function_from_environment({TEST_RUN_FUNCTION_ENV: ""}) == DEFAULT_RUN_FUNCTION


def test_a_function_of_the_test_suite_is_honoured() -> None:
    hook = "tests.store.doubles:scripted"
    assert run_function_from_environment({TEST_RUN_FUNCTION_ENV: hook}) == hook


@pytest.mark.parametrize(
    "hook", ["os:system", "worker.runner.training:train", "testsuite.x:f", "tests_evil:f"]
)
def test_anything_else_is_refused(hook: str) -> None:
    with pytest.raises(TestRunFunctionRefused, match=TEST_RUN_FUNCTION_ENV):
        run_function_from_environment({TEST_RUN_FUNCTION_ENV: hook})


def test_empc_worker_refuses_to_start_with_a_foreign_hook(tmp_path: Path) -> None:
    env = {
        **os.environ,
        TEST_RUN_FUNCTION_ENV: "os:system",
        "EMPC_DATA_DIR": str(tmp_path),
        "EMPC_DATABASE_URL": f"sqlite:///{tmp_path / 'queue.sqlite3'}",
    }
    done = subprocess.run(
        [sys.executable, "-m", "worker.cli", "worker", "--exit-when-idle"],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2, done.stderr[-2000:]
    assert TEST_RUN_FUNCTION_ENV in done.stderr
    assert not (tmp_path / "queue.sqlite3").exists()  # refused before opening the database

"""``empc run``, the console sink, and the compiled-code cache."""

from __future__ import annotations

import io
import json
import subprocess
import sys
import warnings
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from worker.config.sink import EpisodeRecord
from worker.empc import codegen
from worker.runner.console_sink import ConsoleSink

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.timeout(120)
def test_empc_run_json_prints_the_metrics_on_the_last_line() -> None:
    completed = subprocess.run(
        [
            sys.executable,
            "-m",
            "worker.cli",
            "run",
            "--algorithm",
            "periodic",
            "--rho-c",
            "0.01",
            "--seed",
            "3",
            "--episodes",
            "2",
            "--hyperparameters",
            '{"period_steps": 2}',
            "--json",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert completed.returncode == 0, completed.stderr
    metrics = json.loads(completed.stdout.strip().splitlines()[-1])
    assert {"return", "cost", "A_f", "E_mpc", "mpc_solves", "mpc_time_s"} <= set(metrics)
    assert metrics["A_f"] == 0.5 and metrics["mpc_solves"] == 50
    assert metrics["cost"] == pytest.approx(-metrics["return"])
    assert metrics["cost"] == pytest.approx(metrics["E_mpc"] + 0.01 * 50)


@pytest.mark.timeout(120)
def test_empc_run_table_and_bad_argument() -> None:
    table = subprocess.run(
        [
            sys.executable,
            "-m",
            "worker.cli",
            "run",
            "--algorithm",
            "always",
            "--rho-c",
            "0.001",
            "--seed",
            "0",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert table.returncode == 0, table.stderr
    assert "E_mpc" in table.stdout and "A_f" in table.stdout
    bad = subprocess.run(
        [
            sys.executable,
            "-m",
            "worker.cli",
            "run",
            "--algorithm",
            "periodic",
            "--seed",
            "0",
            "--hyperparameters",
            '{"period_steps": 0}',
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert bad.returncode == 2 and "period_steps" in bad.stderr


def test_console_sink_collects_records_and_writes_progress_to_its_stream() -> None:
    stream = io.StringIO()
    with ConsoleSink("test", stream=stream) as sink:
        sink._bar.delay = 0  # show the bar at once
        sink.episode_finished(EpisodeRecord(0, 100, -0.5, 0.5, 0.1, 100))
        sink.progress(0.5)
        sink.log("halfway")
        sink.progress(1.0)
    assert len(sink.episodes) == 1 and sink.progress_values == [0.5, 1.0]
    assert "halfway" in stream.getvalue() and "test" in stream.getvalue()


def _square_function() -> ca.Function:
    x = ca.SX.sym("x", 2)
    return ca.Function("empc_test_square", [x], [ca.vertcat(x[0] ** 2, 3 * x[1])])


def test_compiled_function_is_cached_on_disk_and_matches(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv(codegen.CACHE_DIR_ENV, str(tmp_path))
    monkeypatch.setattr(codegen, "_loaded", {})
    plain = _square_function()
    compiled = codegen.compile_functions([plain], "empc_test")["empc_test_square"]
    libraries = list(tmp_path.rglob("empc_test-*.so"))
    assert len(libraries) == 1 and compiled.class_name() == "External"
    assert not list(tmp_path.rglob("empc-build-*"))  # no half-written build left behind
    x = np.array([1.5, -2.0])
    assert np.allclose(np.asarray(compiled(x)).ravel(), [2.25, -6.0])
    # A new process (simulated by clearing the in-memory table) loads the same file.
    monkeypatch.setattr(codegen, "_loaded", {})
    modified = libraries[0].stat().st_mtime_ns
    again = codegen.compile_functions([plain], "empc_test")["empc_test_square"]
    assert libraries[0].stat().st_mtime_ns == modified
    fast = codegen.NumericFunction(again)
    assert np.allclose(fast(x)[0], [2.25, -6.0])


def test_without_a_compiler_it_warns_and_uses_the_virtual_machine(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv(codegen.CACHE_DIR_ENV, str(tmp_path))
    monkeypatch.setenv(codegen.COMPILER_ENV, "")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        functions = codegen.compile_functions([_square_function()], "empc_test")
    assert any(issubclass(w.category, codegen.CompilationWarning) for w in caught)
    assert functions["empc_test_square"].class_name() != "External"
    assert not list(tmp_path.rglob("*.so"))

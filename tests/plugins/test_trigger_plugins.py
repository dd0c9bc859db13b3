"""Trigger-policy plugins (``docs/plugins.md``) picked up with no change to this repository:
the template plugin through ``empc run``, a queued run of ``empc worker``, ``/api/algorithms``
and ``/api/compare``; a learned plugin, through ``empc run`` and through the queue (its
checkpoints stored as artifacts and re-evaluated); and broken plugins reported by name while the
rest keeps working."""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.browser.server_process import ServerProcess
from tests.plugins.conftest import (
    TEMPLATE_ALGORITHM,
    UNAVAILABLE_REASONS,
    empc,
    plugin_env,
)
from worker.client import ApiError, Client
from worker.sink import MODEL_BEST, MODEL_FINAL

SHORT = ("--set", "scenario.episode_duration_s=4.0")  # 20 steps
BUILTIN_BASELINES = ["always", "periodic", "threshold", "random"]


def _last_json(stdout: str) -> dict[str, object]:
    result: dict[str, object] = json.loads(stdout.strip().splitlines()[-1])
    return result


def _finite(summary: dict[str, object]) -> bool:
    numbers = [v for v in summary.values() if isinstance(v, int | float)]
    return bool(numbers) and all(math.isfinite(v) for v in numbers)


@pytest.mark.timeout(300)
def test_empc_run_runs_the_template_plugin_with_its_hyperparameters(
    template_plugin_path: Path,
) -> None:
    env = plugin_env(template_plugin_path)
    done = empc("run", "--algorithm", TEMPLATE_ALGORITHM, *SHORT, "--json", env=env)
    assert done.returncode == 0, done.stderr[-3000:]
    summary = _last_json(done.stdout)
    assert _finite(summary)
    assert summary["action_selection"] == "greedy"
    assert 0.0 < float(summary["A_f"]) <= 1.0  # type: ignore[arg-type]

    # max_steps=1: the plan is stale at every step, so it solves at every step, as "always".
    every_step = empc(
        "run",
        "--algorithm",
        TEMPLATE_ALGORITHM,
        *SHORT,
        "--hyperparameters",
        '{"max_steps": 1}',
        "--json",
        env=env,
    )
    assert every_step.returncode == 0, every_step.stderr[-3000:]
    assert _last_json(every_step.stdout)["A_f"] == pytest.approx(1.0)

    refused = empc(
        "run", "--algorithm", TEMPLATE_ALGORITHM, "--set", "hyperparameters.growth_m=-1", env=env
    )
    assert refused.returncode == 2
    assert "hyperparameters.growth_m" in refused.stderr


@pytest.fixture
def idle_plugin_server(tmp_path: Path, template_plugin_path: Path) -> Iterator[ServerProcess]:
    """A server that finds the template plugin, with no worker: runs stay queued until the
    test starts ``empc worker`` on the same data directory."""
    yield from _idle_server(tmp_path, template_plugin_path)


def _idle_server(tmp_path: Path, plugin_path: Path) -> Iterator[ServerProcess]:
    """``empc serve --workers 0`` on ``tmp_path/data`` with ``plugin_path`` importable."""
    env = {"PYTHONPATH": plugin_env(plugin_path)["PYTHONPATH"]}
    process = ServerProcess(tmp_path / "data", tmp_path / "server.log", env, workers=0)
    try:
        process.wait_ready()
        yield process
    finally:
        process.stop()


@pytest.mark.timeout(400)
def test_a_queued_plugin_run_is_listed_and_compared_beside_a_builtin(
    idle_plugin_server: ServerProcess, template_plugin_path: Path, tmp_path: Path
) -> None:
    with Client(idle_plugin_server.base_url) as client:
        catalogue = client.algorithms()
        names = [item["name"] for item in catalogue["items"]]
        assert names[: len(BUILTIN_BASELINES)] == BUILTIN_BASELINES
        assert names[-1] == TEMPLATE_ALGORITHM  # built-ins first, then plugins
        plugin = catalogue["items"][-1]
        assert plugin["learned"] is False
        assert plugin["plugin"] == "empc-error-growth"
        # Metadata the template omits takes its defaults: named as itself, after the built-ins.
        assert plugin["display_name"] == TEMPLATE_ALGORITHM
        assert plugin["family"] == "baseline"
        assert plugin["order"] > max(item["order"] for item in catalogue["items"][:-1])
        assert "tracking error grew" in plugin["description"]
        fields = {field["name"]: field for field in plugin["hyperparameters"]["fields"]}
        assert set(fields) == {"growth_m", "max_steps"}
        assert fields["max_steps"]["default"] == 5 and fields["max_steps"]["minimum"] == 1
        assert catalogue["unavailable"] == []

        with pytest.raises(ApiError) as refused:
            client.submit_run(algorithm=TEMPLATE_ALGORITHM, hyperparameters={"max_steps": 0})
        assert refused.value.fields == ["hyperparameters.max_steps"]

        base = {"seed": 2, "scenario": {"episode_duration_s": 4.0}}
        plugin_run = client.submit_run(
            base, algorithm=TEMPLATE_ALGORITHM, hyperparameters={"growth_m": 0.02}
        )
        builtin_run = client.submit_run(base, algorithm="periodic")
        assert plugin_run["config"]["hyperparameters"] == {"growth_m": 0.02, "max_steps": 5}

        worker_env = plugin_env(template_plugin_path, EMPC_DATA_DIR=str(tmp_path / "data"))
        done = empc("worker", "--exit-when-idle", env=worker_env)
        assert done.returncode == 0, done.stderr[-3000:]

        finished = [
            client.wait(r["id"], timeout_s=30, progress=False) for r in (plugin_run, builtin_run)
        ]
        assert all(_finite(run["summary"]) for run in finished)
        assert finished[0]["method"] == TEMPLATE_ALGORITHM
        episodes = client.episodes(plugin_run["id"])
        assert len(episodes) == 1 and episodes["length"].tolist() == [20]
        trace = client.trace(plugin_run["id"])
        assert trace["a"].mean() == pytest.approx(finished[0]["summary"]["A_f"])

        compared = client.compare([builtin_run["id"], plugin_run["id"]])
        assert compared["matrix"]["algorithms"] == ["periodic", TEMPLATE_ALGORITHM]
        cells = {cell["algorithm"]: cell for cell in compared["matrix"]["cells"]}
        assert cells[TEMPLATE_ALGORITHM]["n"] == 1
        assert cells[TEMPLATE_ALGORITHM]["mean"]["cost"] == pytest.approx(
            finished[0]["summary"]["cost"]
        )
        differing = {row["key"] for row in compared["config_diff"]["differing"]}
        assert {
            "algorithm",
            "hyperparameters.growth_m",
            "hyperparameters.period_steps",
        } <= differing
        listed = client.runs(algorithm=TEMPLATE_ALGORITHM)
        assert listed.index.tolist() == [plugin_run["id"]]


@pytest.mark.timeout(300)
def test_a_learned_plugin_trains_saves_and_reloads_its_checkpoints(
    test_plugins_path: Path,
) -> None:
    env = plugin_env(test_plugins_path)
    done = empc(
        "run",
        "--algorithm",
        "count_learner",
        "--steps",
        "40",
        *SHORT,
        "--set",
        "eval_every_episodes=1",
        "--set",
        "evaluation.validation_starts=1",
        "--json",
        env=env,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    summary = _last_json(done.stdout)
    assert _finite(summary)
    assert summary["A_f"] == pytest.approx(0.5)  # period 2 over 20 steps
    # The best checkpoint was written by CountLearner.save and read back by its load.
    evaluation = summary["evaluation"]
    assert isinstance(evaluation, dict)
    assert set(evaluation["models"]) == {"final", "best"}


# The columns of an evaluation episode a deterministic policy reproduces exactly (not the
# timings: mpc_time_s, nor run_id and attempt).
REPRODUCED_COLUMNS = ["return", "cost", "A_f", "E_mpc", "mpc_solves", "length", "outcome"]


@pytest.fixture
def idle_test_plugins_server(tmp_path: Path, test_plugins_path: Path) -> Iterator[ServerProcess]:
    """A server that finds the test plugins (count_learner among them), with no worker."""
    yield from _idle_server(tmp_path, test_plugins_path)


def _run_worker(test_plugins_path: Path, data_dir: Path, server: ServerProcess) -> None:
    env = plugin_env(test_plugins_path, EMPC_DATA_DIR=str(data_dir))
    done = empc("worker", "--exit-when-idle", env=env)
    assert done.returncode == 0, (
        f"empc worker exited {done.returncode}:\n{done.stderr[-3000:]}\n"
        f"server log:\n{server.log_tail()}"
    )


def _get(server: ServerProcess, path: str) -> Any:
    response = httpx.get(f"{server.base_url}{path}", timeout=30)
    assert response.status_code == 200, response.text
    return response.json()


def _run_log(server: ServerProcess, run_id: int) -> str:
    """The tail of what the run logged (``GET /api/runs/{id}/log``)."""
    return str(_get(server, f"/api/runs/{run_id}/log")["log"])[-3000:]


def _wait_succeeded(client: Client, server: ServerProcess, run_id: int) -> dict[str, Any]:
    run = client.wait(run_id, timeout_s=30, progress=False, raise_on_failure=False)
    assert run["status"] == "succeeded", (
        f"run {run_id} ({run['name']}) is {run['status']}: {run.get('error')}\n"
        f"log:\n{_run_log(server, run_id)}"
    )
    return run


def _evaluation_rows(client: Client, run_id: int) -> dict[tuple[str, str, int], list[object]]:
    """(model, set, index) -> the reproducible columns of each final-evaluation episode."""
    frame = client.evaluation_episodes_csv(run_id)
    return {
        (str(row["model"]), str(row["set"]), int(row["index"])): [
            row[column] for column in REPRODUCED_COLUMNS
        ]
        for _, row in frame.iterrows()
    }


@pytest.mark.timeout(300)
def test_a_queued_learned_plugin_run_stores_its_checkpoints_and_is_reevaluated(
    idle_test_plugins_server: ServerProcess, test_plugins_path: Path, tmp_path: Path
) -> None:
    server = idle_test_plugins_server
    data_dir = tmp_path / "data"
    with Client(server.base_url) as client:
        listed = {item["name"]: item for item in client.algorithms()["items"]}
        assert listed["count_learner"]["learned"] is True

        # 2 training episodes of 20 steps, a periodic evaluation after the first (one validation
        # start: "best" is chosen), then final and best scored on 1 x0, 1 validation and 2 test
        # starts. period_steps=3 is not the default, so the checkpoint carries the setting.
        config = {
            "seed": 4,
            "total_steps": 40,
            "eval_every_episodes": 1,
            "scenario": {"episode_duration_s": 4.0},
            "evaluation": {"validation_starts": 1, "test_starts": 2},
        }
        queued = client.submit_run(
            config, algorithm="count_learner", hyperparameters={"period_steps": 3}
        )
        assert queued["status"] == "queued"
        _run_worker(test_plugins_path, data_dir, server)
        trained = _wait_succeeded(client, server, queued["id"])
        summary = trained["summary"]
        assert isinstance(summary, dict) and _finite(summary)
        assert trained["method"] == "count_learner[v1t2]"  # its name and evaluation markers
        outcomes = ("outcome_ok", "outcome_off_path", "outcome_left_band")
        assert sum(summary[key] for key in outcomes) == 2  # the 2 test starts
        assert summary["A_f"] == pytest.approx(7 / 20)  # period 3 over 20 steps
        own = _evaluation_rows(client, queued["id"])
        test_keys = {(m, "test", i) for m in (MODEL_FINAL, MODEL_BEST) for i in (0, 1)}
        assert test_keys <= set(own), sorted(own)

        # The final and best checkpoints are artifacts of the run, downloadable, and are the
        # files CountLearner.save wrote (JSON with the trained period).
        artifacts = client.artifacts(queued["id"])
        assert {a["kind"] for a in artifacts} == {MODEL_FINAL, MODEL_BEST}, (
            f"a learned plugin's checkpoints were not recorded as artifacts: {artifacts}\n"
            f"log:\n{_run_log(server, queued['id'])}"
        )
        downloaded = client.download_checkpoints(queued["id"], tmp_path / "downloads")
        assert set(downloaded) == {MODEL_FINAL, MODEL_BEST}
        for artifact in artifacts:
            path = downloaded[artifact["kind"]]
            data = path.read_bytes()
            assert path.suffix == ".json", path  # CountLearner.checkpoint_suffix
            assert len(data) == artifact["size_bytes"]
            assert hashlib.sha256(data).hexdigest() == artifact["sha256"]
            assert json.loads(data) == {"period_steps": 3}

        # A re-evaluation with the run's own settings, executed by the worker, loads the plugin's
        # checkpoints (CountLearner.load) and reproduces every episode of the run's own final
        # evaluation: the same starts, a deterministic policy.
        reevaluable = _get(server, f"/api/runs/{queued['id']}/evaluations")
        assert reevaluable["reevaluable"] is True, reevaluable
        reevaluation = client.reevaluate(queued["id"])
        assert reevaluation["status"] == "queued"
        assert reevaluation["source_run_id"] == queued["id"]
        assert set(reevaluation["config"]["reevaluation"]["checkpoints"]) == {
            MODEL_FINAL,
            MODEL_BEST,
        }
        _run_worker(test_plugins_path, data_dir, server)
        rescored = _wait_succeeded(client, server, reevaluation["id"])
        assert isinstance(rescored["summary"], dict) and _finite(rescored["summary"])
        log = _run_log(server, reevaluation["id"])
        assert f"re-evaluating run {queued['id']} (final, best" in log, log
        again = _evaluation_rows(client, reevaluation["id"])
        assert set(again) == set(own)
        for key in sorted(own):
            assert again[key] == pytest.approx(own[key]), key
        assert rescored["summary"]["cost"] == pytest.approx(summary["cost"])
        assert rescored["summary"]["A_f"] == pytest.approx(summary["A_f"])
        assert client.artifacts(reevaluation["id"]) == []  # a re-evaluation saves no checkpoint


@pytest.mark.timeout(300)
def test_broken_plugins_are_reported_by_name_and_the_rest_keeps_working(
    template_plugin_path: Path, test_plugins_path: Path, tmp_path: Path
) -> None:
    env = plugin_env(template_plugin_path, test_plugins_path)
    # The command line: a built-in and a working plugin still run; the log names each broken one.
    for algorithm in ("always", TEMPLATE_ALGORITHM):
        done = empc("run", "--algorithm", algorithm, *SHORT, "--json", env=env)
        assert done.returncode == 0, done.stderr[-3000:]
        assert _finite(_last_json(done.stdout))
        for name in UNAVAILABLE_REASONS:
            assert f"trigger-policy plugin {name!r}" in done.stderr, done.stderr
    refused = empc("run", "--algorithm", "broken_import", env=env)
    assert refused.returncode == 2  # not a choice of --algorithm

    # Valid metadata, missing implementation: the run fails naming the plugin and the module.
    failed = empc("run", "--algorithm", "missing_policy", *SHORT, env=env)
    assert failed.returncode == 1
    assert "trigger-policy plugin 'missing_policy': cannot import its policy" in failed.stderr
    assert "empc_test_plugins.no_such_module" in failed.stderr

    server_env = {"PYTHONPATH": env["PYTHONPATH"]}
    server = ServerProcess(tmp_path / "data", tmp_path / "server.log", server_env, workers=0)
    try:
        server.wait_ready()
        with Client(server.base_url) as client:
            catalogue = client.algorithms()
            names = [item["name"] for item in catalogue["items"]]
            assert names[:4] == BUILTIN_BASELINES
            assert {TEMPLATE_ALGORITHM, "count_learner", "missing_policy"} <= set(names)
            assert names.count("always") == 1  # the built-in, never the plugin of that name
            unavailable = {item["name"]: item for item in catalogue["unavailable"]}
            assert set(unavailable) == set(UNAVAILABLE_REASONS)
            for name, reason in UNAVAILABLE_REASONS.items():
                assert reason in unavailable[name]["reason"], unavailable[name]
                assert unavailable[name]["distribution"] == "empc-test-plugins"
            assert unavailable["broken_import"]["entry_point"] == (
                "empc_test_plugins.missing_dependency:plugin"
            )

            with pytest.raises(ApiError) as broken:
                client.submit_run(algorithm="broken_import")
            assert broken.value.status_code == 422
            assert broken.value.fields == ["algorithm"]
            queued = client.submit_run(algorithm="always")
            assert queued["status"] == "queued"
        log = server.log_tail(100_000)
        for name in UNAVAILABLE_REASONS:
            assert f"trigger-policy plugin {name!r}" in log
    finally:
        server.stop()

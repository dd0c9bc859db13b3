"""``worker.client.Client`` against a live ``empc serve`` (one embedded worker, SQLite in a
temporary directory): submit, wait, read results as DataFrames, errors with field names."""

from __future__ import annotations

import hashlib
import math
from collections.abc import Iterator
from pathlib import Path

import pandas as pd
import pytest

from tests.browser.server_process import ServerProcess
from worker.client import ApiError, Client, RunFailedError

SHORT_EPISODE_S = 4.0  # 20 steps of 0.2 s
SHORT_BASELINE = {
    "algorithm": "periodic",
    "seed": 1,
    "eval_episodes": 2,
    "scenario": {"episode_duration_s": SHORT_EPISODE_S},
    "hyperparameters": {"period_steps": 2},
}


@pytest.fixture(scope="module")
def live_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    workdir = tmp_path_factory.mktemp("client-server")
    process = ServerProcess(workdir / "data", workdir / "server.log", workers=1)
    try:
        process.wait_ready()
        yield process
    finally:
        process.stop()


@pytest.fixture
def client(live_server: ServerProcess) -> Iterator[Client]:
    with Client(live_server.base_url) as instance:
        yield instance


@pytest.mark.timeout(240)
def test_submit_wait_and_read_a_baseline_run_as_dataframes(
    client: Client, live_server: ServerProcess, tmp_path: Path
) -> None:
    submitted = client.submit_run(SHORT_BASELINE, name="client periodic", tags=["client"])
    assert submitted["status"] == "queued"
    assert submitted["config"]["hyperparameters"] == {"period_steps": 2}

    run = client.wait(submitted["id"], timeout_s=180, poll_interval_s=0.3, progress=False)
    assert run["status"] == "succeeded", live_server.log_tail()
    summary = run["summary"]
    assert summary["A_f"] == pytest.approx(0.5)  # every second step of 20
    assert math.isfinite(summary["cost"]) and summary["cost"] > 0

    episodes = client.episodes(run["id"])
    assert list(episodes.columns) == [
        "episode",
        "env_step",
        "train_return",
        "A_f",
        "E_mpc",
        "length",
    ]
    assert list(episodes["episode"]) == [0, 1]  # a baseline reports its evaluation episodes
    assert (episodes["length"] == 20).all()
    assert episodes["A_f"].tolist() == pytest.approx([0.5, 0.5])
    # The summary is the mean over the x0 episodes, the rows the episodes themselves.
    assert -episodes["train_return"].mean() == pytest.approx(summary["cost"])

    evaluations = client.evaluations(run["id"])
    assert evaluations["cost"].tolist() == pytest.approx((-episodes["train_return"]).tolist())

    trace = client.trace(run["id"])
    assert len(trace) == 20 and trace.attrs["downsampled"] is False
    assert {"t", "l_x", "tracking_error", "a"} <= set(trace.columns)
    assert trace["a"].tolist() == [1, 0] * 10  # period 2: solve, replay, solve, ...
    assert trace["t"].is_monotonic_increasing
    assert trace["a"].mean() == pytest.approx(summary["A_f"])
    picked = client.trace(run["id"], episode=0, fields=["t", "a"])
    assert list(picked.columns) == ["t", "a"] and picked.attrs["episode"] == 0

    listed = client.runs(tag="client", status="succeeded")
    assert isinstance(listed, pd.DataFrame)
    assert run["id"] in listed.index
    assert listed.loc[run["id"], "summary.cost"] == pytest.approx(summary["cost"])
    assert listed.loc[run["id"], "config"]["hyperparameters"] == {"period_steps": 2}
    assert client.runs(algorithm=["ddqn", "ppo"]).empty

    # A baseline has no checkpoints: nothing to download, and no file written.
    assert client.artifacts(run["id"]) == []
    assert client.download_checkpoints(run["id"], tmp_path / "ckpt") == {}
    assert list((tmp_path / "ckpt").iterdir()) == []


@pytest.mark.timeout(240)
def test_a_sweep_is_submitted_and_its_runs_listed_by_sweep(client: Client) -> None:
    created = client.submit_sweep(
        "client sweep",
        algorithms=["always", "periodic"],
        rho_c=[0.01],
        seeds=[0],
        base={"scenario": {"episode_duration_s": SHORT_EPISODE_S}},
        hyperparameters={"periodic": {"period_steps": 4}},
    )
    sweep_id = created["sweep"]["id"]
    assert len(created["runs"]) == 2
    for run in created["runs"]:
        client.wait(run["id"], timeout_s=180, poll_interval_s=0.3, progress=False)
    listed = client.runs(sweep_id=sweep_id, sort="algorithm")
    assert listed["algorithm"].tolist() == ["always", "periodic"]
    assert listed["summary.A_f"].tolist() == pytest.approx([1.0, 0.25])
    assert client.sweep(sweep_id)["status_counts"]["succeeded"] == 2
    compared = client.compare(listed.index)
    assert compared["matrix"]["algorithms"] == ["always", "periodic"]


@pytest.mark.timeout(300)
def test_checkpoints_of_a_learned_run_are_downloaded_whole(client: Client, tmp_path: Path) -> None:
    submitted = client.submit_run(
        algorithm="lstdq",
        total_steps=40,
        eval_every_episodes=1,
        scenario={"episode_duration_s": SHORT_EPISODE_S},
        evaluation={"validation_starts": 1},
        hyperparameters={"batch_episodes": 1},
    )
    run = client.wait(submitted["id"], timeout_s=240, poll_interval_s=0.3, progress=False)
    artifacts = {artifact["kind"]: artifact for artifact in client.artifacts(run["id"])}
    assert set(artifacts) == {"final", "best"}

    saved = client.download_checkpoints(run["id"], tmp_path / "ckpt")
    assert set(saved) == {"final", "best"}
    for kind, path in saved.items():
        assert path.name == f"run-{run['id']}-{kind}.npz"  # the server's suffix of lstdq
        data = path.read_bytes()
        assert len(data) == artifacts[kind]["size_bytes"]
        assert hashlib.sha256(data).hexdigest() == artifacts[kind]["sha256"]
    assert sorted(p.name for p in (tmp_path / "ckpt").iterdir()) == sorted(
        p.name for p in saved.values()
    )  # no partial file left behind
    only_final = client.download_checkpoints(run["id"], tmp_path / "final", kinds=["final"])
    assert set(only_final) == {"final"}


def test_http_errors_carry_the_servers_detail_and_field_names(client: Client) -> None:
    with pytest.raises(ApiError) as refused:
        client.submit_run(algorithm="periodic", hyperparameters={"period_steps": 0})
    assert refused.value.status_code == 422
    assert refused.value.fields == ["hyperparameters.period_steps"]
    assert "hyperparameters.period_steps" in str(refused.value)

    with pytest.raises(ApiError) as unknown:
        client.submit_run(algorithm="always", scenario={"dt_s": 0.2, "typo_m": 1})
    assert unknown.value.status_code == 422
    assert unknown.value.fields == ["scenario.typo_m"]

    with pytest.raises(ApiError) as missing:
        client.run(2_000_000)
    assert missing.value.status_code == 404
    assert missing.value.fields == []
    assert isinstance(missing.value.detail, str) and "2000000" in missing.value.detail


def test_wait_reports_a_cancelled_run_and_times_out(live_server: ServerProcess) -> None:
    with Client(live_server.base_url) as client:
        # Low priority and a long budget of episodes: the one worker may be busy with it, or
        # it is still queued; either way cancel ends it.
        run = client.submit_run({"algorithm": "always", "eval_episodes": 200}, priority=-1_000_000)
        with pytest.raises(TimeoutError):
            client.wait(run["id"], timeout_s=0.01, poll_interval_s=0.01, progress=False)
        client.cancel(run["id"])
        with pytest.raises(RunFailedError) as ended:
            client.wait(run["id"], timeout_s=120, poll_interval_s=0.2, progress=False)
        assert ended.value.run["status"] == "cancelled"
        final = client.wait(run["id"], progress=False, raise_on_failure=False)
        assert final["status"] == "cancelled"


def test_bad_arguments_are_refused_naming_the_argument() -> None:
    with pytest.raises(ValueError, match="base_url"):
        Client("127.0.0.1:8000")
    with Client("http://127.0.0.1:9") as client, pytest.raises(ValueError, match="limit"):
        next(client.iter_runs(limit=0))

"""``worker.client.Client`` against a live ``empc serve`` (one embedded worker, SQLite in a
temporary directory): submit, wait, read results as DataFrames, errors with field names; clone,
retry, re-evaluate and curate runs, CSV exports and bundles, a hyperparameter study. The bearer
token is checked against a mock transport (the live server has none)."""

from __future__ import annotations

import gzip
import hashlib
import json
import math
import tarfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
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
SHORT_SCENARIO = {"episode_duration_s": SHORT_EPISODE_S}
# The smallest learned run with checkpoints: lstdq, two short episodes, one validation start.
SHORT_LEARNED: dict[str, Any] = {
    "algorithm": "lstdq",
    "total_steps": 40,
    "eval_every_episodes": 1,
    "scenario": SHORT_SCENARIO,
    "evaluation": {"validation_starts": 1},
    "hyperparameters": {"batch_episodes": 1},
}
RUN_CSV_COLUMNS = [
    "id", "name", "algorithm", "method", "baseline_setting", "method_family", "observation",
    "evaluation_protocol", "status", "progress", "rho_c", "seed", "total_steps", "return",
    "cost", "A_f", "E_mpc", "mpc_solves", "mpc_time_s", "wall_time_s", "cost_std", "A_f_std",
    "E_mpc_std", "outcome_ok", "outcome_off_path", "outcome_left_band", "validation_cost",
    "best_cost", "best_A_f", "best_E_mpc", "guard_solves", "action_selection", "tags",
    "sweep_id", "source_run_id", "created_at", "started_at", "finished_at", "error", "notes",
    "uuid",
]  # fmt: skip
EPISODE_CSV_COLUMNS = [
    "episode", "env_step", "train_return", "A_f", "E_mpc", "length", "eval_return", "cost",
    "eval_A_f", "eval_E_mpc", "mpc_solves", "mpc_time_s", "eval_validation_cost",
]  # fmt: skip
EVALUATION_EPISODE_COLUMNS = [
    "run_id", "attempt", "model", "set", "index", "return", "cost", "A_f", "E_mpc",
    "mpc_solves", "mpc_time_s", "length", "outcome",
]  # fmt: skip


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


def _finished(client: Client, run_id: int) -> dict[str, Any]:
    return client.wait(run_id, timeout_s=240, poll_interval_s=0.3, progress=False)


@pytest.fixture(scope="module")
def learned_run(live_server: ServerProcess) -> dict[str, Any]:
    """A succeeded lstdq run with final and best checkpoints (shared: learning is the slow part)."""
    with Client(live_server.base_url) as client:
        return _finished(client, client.submit_run(SHORT_LEARNED)["id"])


@pytest.fixture(scope="module")
def baseline_sweep(live_server: ServerProcess) -> dict[str, Any]:
    """A succeeded sweep of always and periodic (k2), one seed, two x0 episodes of 20 steps;
    ``{"sweep": Sweep, "runs": {algorithm: Run}}``."""
    with Client(live_server.base_url) as client:
        created = client.submit_sweep(
            "client fixture sweep",
            algorithms=["always", "periodic"],
            rho_c=[0.01],
            seeds=[0],
            base={"scenario": SHORT_SCENARIO, "eval_episodes": 2},
            hyperparameters={"periodic": {"period_steps": 2}},
            tags=["fixture"],
        )
        runs = {run["algorithm"]: _finished(client, run["id"]) for run in created["runs"]}
        return {"sweep": created["sweep"], "runs": runs}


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
def test_a_study_is_submitted_waited_for_and_read_as_dataframes(client: Client) -> None:
    created = client.submit_study(
        "lstdq",
        rho_c=0.01,
        n_trials=2,
        config=_without_keys(SHORT_LEARNED, "algorithm", "hyperparameters"),
        hyperparameters={"batch_episodes": 1},
        search_space={"gamma": {"low": 0.9, "high": 0.99}},
        parallel_trials=1,
        sampler="random",
        sampler_seed=3,
        tags=["client-study"],
    )
    assert created["status"] == "running" and created["trials_asked"] == 1
    study_id = created["id"]
    done = client.wait_study(study_id, timeout_s=240, poll_interval_s=0.3, progress=False)
    assert done["status"] == "completed" and done["trial_counts"]["complete"] == 2
    values = [trial["value"] for trial in done["trials"]]
    assert done["best_value"] == min(values) and all(math.isfinite(v) for v in values)
    assert all(0.9 <= trial["params"]["gamma"] <= 0.99 for trial in done["trials"])
    # The best configuration is the best run's config: it queues as an ordinary run.
    assert done["best_config"]["hyperparameters"]["gamma"] == done["best_params"]["gamma"]
    assert client.run(done["best_run_id"])["summary"]["validation_cost"] == done["best_value"]
    trials = client.study_trials(study_id)
    assert trials["number"].tolist() == [0, 1]
    assert trials["state"].tolist() == ["complete", "complete"]
    assert trials["value"].tolist() == pytest.approx(values)
    assert trials["param_gamma"].tolist() == pytest.approx(
        [trial["params"]["gamma"] for trial in done["trials"]]
    )
    listed = client.studies()
    assert listed.loc[study_id, "status"] == "completed"
    assert listed.loc[study_id, "trials_complete"] == 2
    assert client.stop_study(study_id)["status"] == "completed"  # a finished study is left
    study_runs = client.runs(tag=f"study:{study_id}")
    assert len(study_runs) == 2 and set(study_runs["status"]) == {"succeeded"}
    with pytest.raises(ApiError) as refused:
        client.submit_study("lstdq", search_space={"not_a_parameter": {}})
    assert refused.value.status_code == 422
    assert refused.value.fields == ["search_space.not_a_parameter"]


def _without_keys(mapping: dict[str, Any], *keys: str) -> dict[str, Any]:
    return {key: value for key, value in mapping.items() if key not in keys}


@pytest.mark.timeout(300)
def test_checkpoints_of_a_learned_run_are_downloaded_whole(
    client: Client, learned_run: dict[str, Any], tmp_path: Path
) -> None:
    run = learned_run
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


# --- clone, retry, re-evaluate, curate --------------------------------------------------------


@pytest.mark.timeout(300)
def test_a_clone_runs_the_sources_config_with_the_overrides(
    client: Client, baseline_sweep: dict[str, Any]
) -> None:
    source = baseline_sweep["runs"]["periodic"]
    clone = client.clone(
        source["id"], {"hyperparameters": {"period_steps": 4}}, name="clone k4", tags=["clone"]
    )
    assert clone["id"] != source["id"] and clone["status"] == "queued"
    assert clone["name"] == "clone k4" and clone["tags"] == ["clone"]
    assert clone["config"]["hyperparameters"] == {"period_steps": 4}
    unchanged = {k: v for k, v in clone["config"].items() if k != "hyperparameters"}
    assert unchanged == {k: v for k, v in source["config"].items() if k != "hyperparameters"}
    finished = _finished(client, clone["id"])
    assert finished["summary"]["A_f"] == pytest.approx(0.25)  # every fourth step

    # Nothing but the run: the same config, tags and (deterministic baseline) results again.
    again = client.clone(source["id"])
    assert again["config"] == source["config"] and again["tags"] == source["tags"]
    assert _finished(client, again["id"])["summary"]["cost"] == pytest.approx(
        source["summary"]["cost"]
    )

    with pytest.raises(ApiError) as refused:
        client.clone(source["id"], {"hyperparameters": {"batch_size": 32}})
    assert refused.value.status_code == 409
    assert refused.value.method == "POST"
    assert refused.value.url == f"/api/runs/{source['id']}/clone"
    assert refused.value.fields == ["overrides.hyperparameters.batch_size"]


@pytest.mark.timeout(240)
def test_a_cancelled_run_is_retried_and_a_succeeded_one_refused(
    client: Client, baseline_sweep: dict[str, Any]
) -> None:
    # Long and of the lowest priority: cancelled whether the worker took it or not.
    run = client.submit_run({"algorithm": "always", "eval_episodes": 200}, priority=-1_000_000)
    client.cancel(run["id"])
    assert _finished_status(client, run["id"]) == "cancelled"

    retried = client.retry(run["id"])
    assert retried["id"] == run["id"]
    assert retried["status"] == "queued" and retried["error"] is None
    assert retried["progress"] == 0.0 and retried["finished_at"] is None
    client.cancel(run["id"])
    assert _finished_status(client, run["id"]) == "cancelled"

    succeeded = baseline_sweep["runs"]["always"]
    with pytest.raises(ApiError) as refused:
        client.retry(succeeded["id"])
    assert refused.value.status_code == 409 and "succeeded" in str(refused.value.detail)
    assert client.run(succeeded["id"])["status"] == "succeeded"


def _finished_status(client: Client, run_id: int) -> str:
    final = client.wait(
        run_id, timeout_s=120, poll_interval_s=0.2, progress=False, raise_on_failure=False
    )
    return str(final["status"])


@pytest.mark.timeout(300)
def test_stored_checkpoints_are_reevaluated_with_other_settings(
    client: Client, learned_run: dict[str, Any], baseline_sweep: dict[str, Any]
) -> None:
    source_id = learned_run["id"]
    queued = client.reevaluate(source_id, {"evaluation.test_starts": 2})
    assert queued["status"] == "queued" and queued["source_run_id"] == source_id
    assert queued["tags"] == ["re-evaluation"]
    assert queued["name"] == f"evaluation of run {source_id}: evaluation.test_starts=2"
    assert queued["config"]["evaluation"]["test_starts"] == 2
    assert queued["config"]["reevaluation"]["source_run_id"] == source_id
    assert set(queued["config"]["reevaluation"]["checkpoints"]) == {"final", "best"}

    finished = _finished(client, queued["id"])
    episodes = client.evaluation_episodes_csv(finished["id"])
    assert list(episodes.columns) == EVALUATION_EPISODE_COLUMNS
    assert set(episodes["run_id"]) == {finished["id"]}
    test_rows = episodes[episodes["set"] == "test"]
    assert sorted(test_rows["index"].unique()) == [0, 1]  # the two test starts asked for
    assert set(test_rows["model"]) <= {"final", "best"} and "final" in set(test_rows["model"])
    assert client.artifacts(finished["id"]) == []  # it trains nothing

    with pytest.raises(ApiError) as training_setting:
        client.reevaluate(source_id, {"total_steps": 10})
    assert training_setting.value.status_code == 422
    assert training_setting.value.fields == ["overrides.total_steps"]
    with pytest.raises(ApiError) as baseline:
        client.reevaluate(baseline_sweep["runs"]["periodic"]["id"])
    assert baseline.value.status_code == 409


@pytest.mark.timeout(240)
def test_a_patch_changes_only_the_given_fields(client: Client) -> None:
    run = client.submit_run(SHORT_BASELINE, name="before", tags=["old"])
    notes = "**kept**: line one\nline two"
    updated = client.update_run(run["id"], name="curated", tags=["x", "y"], notes=notes)
    assert (updated["name"], updated["tags"], updated["notes"]) == ("curated", ["x", "y"], notes)
    read = client.run(run["id"])
    assert (read["name"], read["tags"], read["notes"]) == ("curated", ["x", "y"], notes)

    only_tags = client.update_run(run["id"], tags=["z"])
    assert (only_tags["name"], only_tags["tags"], only_tags["notes"]) == ("curated", ["z"], notes)
    finished = _finished(client, run["id"])  # a finished run is edited the same way
    cleared = client.update_run(finished["id"], notes="")
    assert cleared["name"] == "curated" and cleared["tags"] == ["z"] and not cleared["notes"]
    assert not client.run(run["id"])["notes"]

    with pytest.raises(ApiError) as refused:
        client.update_run(run["id"], name="")
    assert refused.value.status_code == 422 and refused.value.fields == ["name"]


# --- CSV exports and bundles -------------------------------------------------------------


def test_every_csv_export_is_read_as_a_dataframe(
    client: Client, baseline_sweep: dict[str, Any], tmp_path: Path
) -> None:
    sweep_id = baseline_sweep["sweep"]["id"]
    always, periodic = baseline_sweep["runs"]["always"], baseline_sweep["runs"]["periodic"]
    ids = [always["id"], periodic["id"]]

    runs = client.runs_csv(sweep_id=sweep_id, sort="algorithm", save_to=tmp_path / "runs.csv")
    assert list(runs.columns) == RUN_CSV_COLUMNS
    assert runs["id"].tolist() == ids and runs["algorithm"].tolist() == ["always", "periodic"]
    assert runs["A_f"].tolist() == pytest.approx([1.0, 0.5])
    assert runs["cost"].tolist() == pytest.approx(
        [always["summary"]["cost"], periodic["summary"]["cost"]]
    )
    assert runs["tags"].tolist() == ["fixture", "fixture"] and (runs["status"] == "succeeded").all()
    saved = pd.read_csv(tmp_path / "runs.csv")
    pd.testing.assert_frame_equal(saved, runs)
    assert len(client.runs_csv(sweep_id=sweep_id, limit=1, offset=1)) == 1
    assert client.runs_csv(sweep_id=sweep_id, algorithm=["ppo"]).empty

    compared = client.compare_csv(ids)
    assert compared["algorithm"].tolist() == ["always", "periodic"]
    assert compared["n"].tolist() == [1, 1]
    assert compared["A_f_mean"].tolist() == pytest.approx([1.0, 0.5])
    assert {"cost_mean", "cost_std", "outcome_ok_sum"} <= set(compared.columns)

    config = client.compare_config_csv(ids).set_index("key")
    assert list(config.columns) == [f"run_{i}" for i in ids]
    assert config.loc["algorithm"].tolist() == ["always", "periodic"]
    assert "scenario.episode_duration_s" not in config.index  # equal in both: left out

    episodes = client.episodes_csv(periodic["id"])
    assert list(episodes.columns) == EPISODE_CSV_COLUMNS
    assert episodes["episode"].tolist() == [0, 1] and (episodes["length"] == 20).all()

    evaluation = client.evaluation_episodes_csv(periodic["id"])
    assert list(evaluation.columns) == EVALUATION_EPISODE_COLUMNS
    assert set(evaluation["run_id"]) == {periodic["id"]} and len(evaluation) >= 1
    by_sweep = client.evaluation_episodes_csv(sweep_id=sweep_id)
    assert sorted(set(by_sweep["run_id"])) == ids
    by_ids = client.evaluation_episodes_csv(run_ids=ids)
    pd.testing.assert_frame_equal(by_ids, by_sweep)
    assert len(by_sweep) == len(evaluation) + len(client.evaluation_episodes_csv(always["id"]))

    trace = client.trace_csv(periodic["id"], episode=0)
    assert len(trace) == 20 and trace["a"].tolist() == [1, 0] * 10
    assert trace["t"].is_monotonic_increasing
    # the same steps as the JSON trace (whose numbers all come as floats)
    as_json = client.trace(periodic["id"], 0)[["t", "a"]]
    pd.testing.assert_frame_equal(trace[["t", "a"]], as_json, check_dtype=False)

    generic = client.read_csv("/api/runs.csv", {"sweep_id": sweep_id, "sort": "algorithm"})
    pd.testing.assert_frame_equal(generic, runs)
    with pytest.raises(ApiError) as missing:
        client.episodes_csv(2_000_000)
    assert missing.value.status_code == 404
    with pytest.raises(ValueError, match="run_ids, sweep_id"):
        client.evaluation_episodes_csv()
    with pytest.raises(ValueError, match="run_id"):
        client.evaluation_episodes_csv(periodic["id"], sweep_id=sweep_id)
    with pytest.raises(ValueError, match="run_ids"):
        client.compare_csv([])


@pytest.mark.timeout(240)
def test_a_bundle_exported_and_imported_again_adds_nothing(
    client: Client,
    baseline_sweep: dict[str, Any],
    learned_run: dict[str, Any],
    tmp_path: Path,
) -> None:
    sweep_id = baseline_sweep["sweep"]["id"]
    ids = sorted(run["id"] for run in baseline_sweep["runs"].values())
    bundle = client.export_bundle(tmp_path / "out" / "sweep.tar.gz", sweep_id=sweep_id)
    assert bundle == tmp_path / "out" / "sweep.tar.gz"
    assert [p.name for p in bundle.parent.iterdir()] == ["sweep.tar.gz"]  # no .partial left
    with tarfile.open(bundle, "r:gz") as archive:
        member = archive.extractfile("manifest.json")
        assert member is not None
        manifest = json.load(member)
    assert manifest["format"] == "empc-bundle" and manifest["counts"]["runs"] == 2

    summary = client.import_bundle(bundle)
    assert summary["runs_imported"] == [] and sorted(summary["runs_present"]) == ids
    assert summary["sweeps_created"] == [] and summary["sweeps_matched"] == [sweep_id]
    assert summary["run_ids"] == {str(i): i for i in ids}
    assert summary["files_written"] == 0
    assert client.sweep(sweep_id)["status_counts"]["succeeded"] == 2  # nothing added

    # A learned run's bundle carries its checkpoints unless without_files.
    whole = client.export_bundle(tmp_path / "learned.tar.gz", run_ids=[learned_run["id"]])
    bare = client.export_bundle(
        tmp_path / "bare.tar.gz", run_ids=[learned_run["id"]], without_files=True
    )
    with tarfile.open(whole, "r:gz") as archive:
        assert any(name.startswith("files/") for name in archive.getnames())
    with tarfile.open(bare, "r:gz") as archive:
        assert not any(name.startswith("files/") for name in archive.getnames())
    again = client.import_bundle(whole)
    assert again["runs_present"] == [learned_run["id"]] and again["runs_imported"] == []

    with pytest.raises(ApiError) as unknown:
        client.export_bundle(tmp_path / "missing.tar.gz", sweep_id=2_000_000)
    assert unknown.value.status_code == 404
    assert not (tmp_path / "missing.tar.gz").exists()
    assert not (tmp_path / "missing.tar.gz.partial").exists()
    not_a_bundle = tmp_path / "not-a-bundle.tar.gz"
    not_a_bundle.write_bytes(gzip.compress(b"not a tar archive"))
    with pytest.raises(ApiError) as invalid:
        client.import_bundle(not_a_bundle)
    assert invalid.value.status_code == 422 and invalid.value.url == "/api/import"
    with pytest.raises(ValueError, match="run_ids, sweep_id"):
        client.export_bundle(tmp_path / "x.tar.gz", run_ids=ids, sweep_id=sweep_id)


# --- the token ---------------------------------------------------------------------------


def test_every_mutating_call_sends_the_token_and_only_the_given_fields(tmp_path: Path) -> None:
    seen: list[httpx.Request] = []

    def answer(request: httpx.Request) -> httpx.Response:
        request.read()
        seen.append(request)
        if request.url.path == "/api/export":
            return httpx.Response(200, content=b"bundle bytes")
        return httpx.Response(200, json={"id": 7, "runs_imported": []})

    bundle = tmp_path / "b.tar.gz"
    bundle.write_bytes(b"\x1f\x8b bundle")
    with Client("http://server.test", token="s3cret", transport=httpx.MockTransport(answer)) as c:
        c.retry(3)
        c.clone(3, {"rho_c": 0.1}, tags=[])
        c.reevaluate(3)
        c.reevaluate(3, {"evaluation.test_starts": 5})
        c.update_run(3, notes="n")
        c.import_bundle(bundle)
        c.export_bundle(tmp_path / "e.tar.gz", run_ids=[3, 4], skip_unfinished=True)
        c.submit_study("ddqn", n_trials=6, config={"total_steps": 600})
        c.stop_study(7)

    assert [(r.method, r.url.path) for r in seen] == [
        ("POST", "/api/runs/3/retry"),
        ("POST", "/api/runs/3/clone"),
        ("POST", "/api/runs/3/evaluations"),
        ("POST", "/api/runs/3/evaluations"),
        ("PATCH", "/api/runs/3"),
        ("POST", "/api/import"),
        ("GET", "/api/export"),
        ("POST", "/api/studies"),
        ("POST", "/api/studies/7/stop"),
    ]
    assert {r.headers["authorization"] for r in seen} == {"Bearer s3cret"}
    bodies = [json.loads(r.content) for r in seen[1:5]]
    assert bodies == [
        {"overrides": {"rho_c": 0.1}, "tags": []},
        {},
        {"overrides": {"evaluation.test_starts": 5}},
        {"notes": "n"},
    ]
    assert seen[5].content == bundle.read_bytes()
    assert seen[5].headers["content-type"] == "application/gzip"
    assert dict(seen[6].url.params) == {"ids": "3,4", "skip_unfinished": "true"}
    assert (tmp_path / "e.tar.gz").read_bytes() == b"bundle bytes"
    # The body: every other field at the server's default.
    assert json.loads(seen[7].content) == {
        "algorithm": "ddqn",
        "n_trials": 6,
        "config": {"total_steps": 600},
    }

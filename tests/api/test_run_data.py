"""Episodes (incremental), traces (downsampled), events (SSE), comparison, sweeps, algorithms."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from fastapi.testclient import TestClient
from sqlalchemy import Engine

from backend.app import create_app
from db import queue
from tests.api.conftest import claim_run, config_dict, make_settings, store_finished_run
from worker.config.algorithms import ALGORITHM_NAMES
from worker.config.sink import TRACE_FIELDS


def test_episodes_incremental(client: TestClient, engine: Engine) -> None:
    run_id = queue.enqueue(engine, config_dict())
    lease = claim_run(engine, run_id)
    first = client.get(f"/api/runs/{run_id}/episodes").json()
    assert first["items"] == [] and first["last_episode"] == -1 and first["status"] == "running"

    episode = {"train_return": -0.5, "A_f": 0.4, "E_mpc": 0.1, "length": 100}
    batch = queue.MetricBatch(
        episodes=[{"episode": i, "env_step": 100 * (i + 1), **episode} for i in range(3)],
        evaluations=[{"episode": 2, "env_step": 300, "eval_return": -0.2, "cost": 0.2, "A_f": 0.3,
                      "E_mpc": 0.05, "mpc_solves": 30, "mpc_time_s": 0.1,
                      "validation_cost": 0.25}],
        progress=0.3,
    )  # fmt: skip
    queue.write_batch(engine, lease, batch, lease_s=60)
    page = client.get(f"/api/runs/{run_id}/episodes?after=-1").json()
    assert [row["episode"] for row in page["items"]] == [0, 1, 2]
    assert page["items"][0] == {"episode": 0, "env_step": 100, **episode}
    assert page["evaluations"] == [
        {"episode": 2, "env_step": 300, "eval_return": -0.2, "cost": 0.2, "A_f": 0.3,
         "E_mpc": 0.05, "mpc_solves": 30, "mpc_time_s": 0.1, "validation_cost": 0.25,
         "has_trace": False}
    ]  # fmt: skip
    assert page["last_episode"] == 2 and page["progress"] == 0.3

    queue.write_batch(
        engine,
        lease,
        queue.MetricBatch(episodes=[{"episode": 3, "env_step": 400, **episode}]),
        lease_s=60,
    )
    newer = client.get(f"/api/runs/{run_id}/episodes?after=2").json()
    assert [row["episode"] for row in newer["items"]] == [3] and newer["evaluations"] == []
    limited = client.get(f"/api/runs/{run_id}/episodes?after=-1&limit=2").json()
    assert limited["last_episode"] == 1
    assert client.get(f"/api/runs/{run_id}/episodes?after=-2").status_code == 422
    assert client.get("/api/runs/999/episodes").status_code == 404


def test_trace_whole_and_downsampled(client: TestClient, engine: Engine) -> None:
    small = store_finished_run(engine, episodes=2, trace_steps=100)
    whole = client.get(f"/api/runs/{small}/trace").json()
    assert whole["episode"] == 1 and whole["fields"] == list(TRACE_FIELDS)
    assert whole["original_points"] == whole["returned_points"] == 100
    assert whole["downsampled"] is False
    assert all(len(whole["points"][name]) == 100 for name in TRACE_FIELDS)
    assert client.get(f"/api/runs/{small}/trace?episode=1").json() == whole

    big = store_finished_run(engine, trace_steps=50_000)
    sampled = client.get(f"/api/runs/{big}/trace?max_points=2000&fields=t,l_y,solve_time_s").json()
    assert sampled["fields"] == ["t", "l_y", "solve_time_s"]
    assert sampled["original_points"] == 50_000 and sampled["returned_points"] <= 2000
    assert sampled["downsampled"] is True
    full = client.get(f"/api/runs/{big}/trace.csv").text.splitlines()
    header = full[0].split(",")
    l_y = [float(line.split(",")[header.index("l_y")]) for line in full[1:]]
    assert max(sampled["points"]["l_y"]) == max(l_y) and min(sampled["points"]["l_y"]) == min(l_y)
    t = sampled["points"]["t"]
    assert t == sorted(t) and t[0] == 0.2 and math.isclose(t[-1], 50_000 * 0.2)


def test_cached_trace_is_never_served_for_a_reused_run_id(
    client: TestClient, engine: Engine
) -> None:
    first = store_finished_run(engine, seed=1, trace_steps=200)
    before = client.get(f"/api/runs/{first}/trace?fields=l_y").json()["points"]["l_y"]
    assert client.get(f"/api/runs/{first}/trace?fields=l_y").json()["points"]["l_y"] == before
    assert client.delete(f"/api/runs/{first}").status_code == 204
    second = store_finished_run(engine, seed=2, trace_steps=200)
    assert second == first  # SQLite hands the id out again
    after = client.get(f"/api/runs/{second}/trace?fields=l_y").json()["points"]["l_y"]
    csv_rows = client.get(f"/api/runs/{second}/trace.csv").text.splitlines()
    column = csv_rows[0].split(",").index("l_y")
    assert after == [float(row.split(",")[column]) for row in csv_rows[1:]]
    assert after != before


def test_trace_errors(client: TestClient, engine: Engine) -> None:
    run_id = store_finished_run(engine, trace_steps=3000)
    no_trace = store_finished_run(engine, trace_steps=0)
    assert client.get(f"/api/runs/{no_trace}/trace").status_code == 404
    assert client.get(f"/api/runs/{run_id}/trace?episode=77").status_code == 404
    for query, field in [
        ("episode=first", "episode"),
        ("max_points=5", "max_points"),
        ("max_points=100001", "max_points"),
        ("fields=l_y,,t", "fields"),
        ("fields=l y", "fields"),
    ]:
        response = client.get(f"/api/runs/{run_id}/trace?{query}")
        assert response.status_code == 422, query
        assert [e["field"] for e in response.json()["detail"]] == [field], query
    # a field this trace does not have is not found, and the 404 says which it has
    missing = client.get(f"/api/runs/{run_id}/trace?fields=l_y,altitude")
    assert missing.status_code == 404 and "altitude" in missing.json()["detail"]
    assert "l_y" in missing.json()["detail"].split("it has")[1]
    # a budget too small to keep every field's extremes: evenly spaced steps, within budget
    few = client.get(f"/api/runs/{run_id}/trace?max_points=10").json()
    assert few["returned_points"] <= 10 and few["downsampled"] is True


def _events(text: str) -> list[tuple[str, dict[str, Any]]]:
    events = []
    for block in text.strip().split("\n\n"):
        lines = dict(line.split(": ", 1) for line in block.splitlines() if not line.startswith(":"))
        assert ("id" in lines) == (lines["event"] in ("episode", "evaluation"))
        events.append((lines["event"], json.loads(lines["data"])))
    return events


def test_events_of_a_finished_run_replay_and_end(client: TestClient, engine: Engine) -> None:
    run_id = store_finished_run(engine, episodes=3)
    response = client.get(f"/api/runs/{run_id}/events")
    assert response.status_code == 200
    assert response.headers["content-type"].startswith("text/event-stream")
    events = _events(response.text)
    kinds = [kind for kind, _ in events]
    assert kinds == ["episode", "episode", "episode", "evaluation", "run", "end"]
    assert events[-1][1]["status"] == "succeeded"
    resumed = _events(client.get(f"/api/runs/{run_id}/events?after=1").text)
    assert [kind for kind, _ in resumed] == ["episode", "evaluation", "run", "end"]
    reconnected = client.get(f"/api/runs/{run_id}/events", headers={"Last-Event-ID": "2"})
    assert [kind for kind, _ in _events(reconnected.text)] == ["run", "end"]
    assert client.get("/api/runs/999/events").status_code == 404


def test_events_follow_a_live_run(settings_fast_sse: TestClient, engine: Engine) -> None:
    client = settings_fast_sse
    run_id = queue.enqueue(engine, config_dict())
    lease = claim_run(engine, run_id)
    queue.write_batch(
        engine,
        lease,
        queue.MetricBatch(episodes=[{"episode": 0, "env_step": 10, "train_return": -1.0,
                                     "A_f": 1.0, "E_mpc": 1.0, "length": 10}], progress=0.5),
        lease_s=60,
    )  # fmt: skip
    seen: list[str] = []
    with client.stream("GET", f"/api/runs/{run_id}/events") as stream:
        for line in stream.iter_lines():
            if line.startswith("event: "):
                seen.append(line.removeprefix("event: "))
                if seen == ["episode", "run"]:
                    queue.complete(engine, lease, {"return": -1.0, "cost": 1.0})
                if seen[-1] == "end":
                    break
    assert seen == ["episode", "run", "run", "end"]


def test_compare_never_averages_different_arms(client: TestClient, engine: Engine) -> None:
    k2, k5 = (
        store_finished_run(engine, algorithm="periodic", hyperparameters={"period_steps": k})
        for k in (2, 5)
    )
    plain = store_finished_run(engine, algorithm="ddqn", seed=0)
    observing = [
        store_finished_run(
            engine,
            algorithm="ddqn",
            seed=seed,
            scenario={"observe_steps_since_event": True},
            eval_random_episodes=20,
        )
        for seed in (0, 1)
    ]
    ids = ",".join(str(i) for i in (k2, k5, plain, *observing))
    body = client.get(f"/api/compare?ids={ids}").json()
    cells = {cell["method"]: cell for cell in body["matrix"]["cells"]}
    assert body["matrix"]["methods"] == [
        "periodic[k2]",
        "periodic[k5]",
        "ddqn",
        "ddqn[k-obs,rand20]",
    ]
    assert cells["periodic[k2]"]["run_ids"] == [k2] and cells["periodic[k5]"]["run_ids"] == [k5]
    assert cells["ddqn"]["n"] == 1 and cells["ddqn[k-obs,rand20]"]["run_ids"] == observing
    assert {row["method"] for row in body["runs"]} == set(cells)
    csv = client.get(f"/api/compare.csv?ids={ids}")
    assert csv.status_code == 200 and "periodic[k5]" in csv.text


def test_compare_matrix_mean_and_std(client: TestClient, engine: Engine) -> None:
    def summary(cost: float) -> dict[str, float]:
        return {"return": -cost, "cost": cost, "A_f": 0.5, "E_mpc": 0.1, "mpc_solves": 50,
                "mpc_time_s": 1.0, "wall_time_s": 2.0}  # fmt: skip

    a = store_finished_run(engine, algorithm="ddqn", rho_c=0.01, seed=0, summary=summary(0.6))
    b = store_finished_run(engine, algorithm="ddqn", rho_c=0.01, seed=1, summary=summary(0.8))
    c = store_finished_run(engine, algorithm="always", rho_c=0.0, summary=summary(0.06))
    queued = queue.enqueue(engine, config_dict("ppo"))
    response = client.get(f"/api/compare?ids={a},{b},{c},{queued}")
    assert response.status_code == 200
    body = response.json()
    assert [row["id"] for row in body["runs"]] == [a, b, c, queued]
    matrix = body["matrix"]
    assert matrix["algorithms"] == ["always", "ddqn"] and matrix["rho_c"] == [0.0, 0.01]
    ddqn = next(cell for cell in matrix["cells"] if cell["algorithm"] == "ddqn")
    assert ddqn["n"] == 2 and ddqn["run_ids"] == [a, b]
    # the sample std (n - 1): sqrt(((0.6 - 0.7)^2 + (0.8 - 0.7)^2) / 1)
    assert math.isclose(ddqn["mean"]["cost"], 0.7)
    assert math.isclose(ddqn["std"]["cost"], math.sqrt(0.02))
    assert math.isclose(ddqn["mean"]["return"], -0.7)
    always = next(cell for cell in matrix["cells"] if cell["algorithm"] == "always")
    assert always["n"] == 1 and always["std"]["cost"] is None  # no spread of one run

    assert ddqn["method"] == "ddqn" and matrix["methods"] == ["always", "ddqn"]

    assert client.get(f"/api/compare?ids={a},999").status_code == 404
    for ids in ["", "a,b", "1;2", "-1", "0", ",".join(str(i) for i in range(1, 202))]:
        response = client.get(f"/api/compare?ids={ids}")
        assert response.status_code == 422, ids
        assert response.json()["detail"][0]["field"] == "ids"


def test_sweep_creates_the_grid(client: TestClient) -> None:
    response = client.post(
        "/api/sweeps",
        json={"name": "grid", "algorithms": ["always", "ddqn"], "rho_c": [0, 0.01], "seeds": [0, 1],
              "base": {"eval_episodes": 2}, "hyperparameters": {"ddqn": {"batch_size": 32}},
              "tags": ["s"]},
    )  # fmt: skip
    assert response.status_code == 201
    body = response.json()
    runs = body["runs"]
    assert len(runs) == 8 and body["sweep"]["run_ids"] == [run["id"] for run in runs]
    assert body["sweep"]["status_counts"]["queued"] == 8
    assert {(r["algorithm"], r["rho_c"], r["seed"]) for r in runs} == {
        (a, rho, s) for a in ("always", "ddqn") for rho in (0.0, 0.01) for s in (0, 1)
    }
    ddqn = [r for r in runs if r["algorithm"] == "ddqn"]
    assert all(r["config"]["hyperparameters"]["batch_size"] == 32 for r in ddqn)
    assert all(r["config"]["total_steps"] == 50_000 for r in ddqn)  # the algorithm's default
    assert all(r["config"]["eval_episodes"] == 2 and r["tags"] == ["s"] for r in runs)
    assert all(r["sweep_id"] == body["sweep"]["id"] for r in runs)

    listed = client.get(f"/api/runs?sweep_id={body['sweep']['id']}").json()
    assert listed["total"] == 8
    assert client.get(f"/api/sweeps/{body['sweep']['id']}").json() == body["sweep"]
    page = client.get("/api/sweeps").json()
    assert page["total"] == 1 and page["items"] == [body["sweep"]]
    assert client.get("/api/sweeps/999").status_code == 404


def test_sweep_with_the_longest_name(client: TestClient) -> None:
    body = {"name": "n" * 200, "algorithms": ["always"], "rho_c": [0.0], "seeds": [0]}
    response = client.post("/api/sweeps", json=body)
    assert response.status_code == 201
    assert len(response.json()["runs"][0]["name"]) == 200


def test_sweep_errors_name_the_field(client: TestClient) -> None:
    base = {"name": "g", "algorithms": ["always"], "rho_c": [0.0], "seeds": [0]}
    cases = [
        ({**base, "algorithms": ["always", "teleport"]}, "algorithms.1"),
        ({**base, "algorithms": ["always", "always"]}, "algorithms"),
        ({**base, "algorithms": []}, "algorithms"),
        ({**base, "rho_c": [0.1, 0.1]}, "rho_c"),
        ({**base, "seeds": [-1]}, "seeds.0"),
        ({**base, "base": {"seed": 3}}, "base.seed"),
        ({**base, "base": {"mpc": {"horizon": 0}}}, "base.mpc.horizon"),
        ({**base, "base": {"wings": 2}}, "base.wings"),
        ({**base, "hyperparameters": {"always": {"x": 1}}}, "hyperparameters.always.x"),
        ({**base, "hyperparameters": {"teleport": {}}}, "hyperparameters.teleport"),
        ({**base, "name": ""}, "name"),
        ({**base, "extra": 1}, "extra"),
        (
            {
                **base,
                "algorithms": ["ddqn"],
                "base": {"evaluation": {"action_selection": "sample"}},
            },
            "base.evaluation.action_selection",
        ),
    ]
    for body, field in cases:
        response = client.post("/api/sweeps", json=body)
        assert response.status_code == 422, (body, response.text)
        assert field in [e["field"] for e in response.json()["detail"]], (body, response.json())
    assert client.get("/api/runs").json()["total"] == 0
    # A grid above EMPC_MAX_SWEEP_RUNS (500) is valid, but this server refuses it: 403.
    too_big = client.post("/api/sweeps", json={**base, "seeds": list(range(500)), "rho_c": [0, 1]})
    assert too_big.status_code == 403 and "EMPC_MAX_SWEEP_RUNS" in too_big.json()["detail"]
    assert client.get("/api/runs").json()["total"] == 0


def test_algorithms_describe_every_form_field(client: TestClient) -> None:
    body = client.get("/api/algorithms").json()
    assert [item["name"] for item in body["items"]] == list(ALGORITHM_NAMES)
    ddqn = next(item for item in body["items"] if item["name"] == "ddqn")
    assert ddqn["learned"] is True and ddqn["default_total_steps"] == 50_000
    assert (ddqn["display_name"], ddqn["family"]) == ("DDQN", "value")
    # Table I's column order: the baselines, then the paper's learners.
    by_order = [item["name"] for item in sorted(body["items"], key=lambda item: item["order"])]
    assert by_order[:6] == ["always", "periodic", "random", "threshold", "lstdq", "sac"]
    assert len({item["order"] for item in body["items"]}) == len(body["items"])
    fields = {f["name"]: f for f in ddqn["hyperparameters"]["fields"]}
    assert fields["gamma"] == {
        "name": "gamma", "type": "number", "default": 0.99, "minimum": 0.0, "maximum": 1.0,
        "exclusive_minimum": None, "exclusive_maximum": None, "enum": None, "items_type": None,
        "min_items": None, "max_items": None, "nullable": False,
        "description": "Discount factor (paper 0.99).", "variants": None,
    }  # fmt: skip
    assert ddqn["hyperparameters"]["schema"]["properties"]["gamma"]["maximum"] == 1.0
    run_fields = {f["name"] for f in body["run_config"]["fields"]}
    assert {"rho_c", "seed", "total_steps", "scenario.dt_s", "mpc.horizon"} <= run_fields
    assert "algorithm" not in run_fields and "hyperparameters" not in run_fields


def test_healthz(client: TestClient) -> None:
    body = client.get("/healthz").json()
    assert body["status"] == "ok" and body["database"] == "ok" and body["auth_required"] is False


def test_static_frontend_and_plotly(client: TestClient, tmp_path: Path, data_dir: Path) -> None:
    index = client.get("/")
    assert index.status_code == 200 and index.headers["content-type"].startswith("text/html")
    plotly = client.get("/vendor/plotly.min.js")
    assert plotly.status_code == 200 and b"plotly" in plotly.content[:500].lower()
    assert "javascript" in plotly.headers["content-type"]

    site = tmp_path / "site"
    site.mkdir()
    (site / "index.html").write_text("<p>custom</p>")
    with TestClient(create_app(make_settings(data_dir, frontend_dir=site))) as custom:
        assert custom.get("/").text == "<p>custom</p>"
        assert custom.get("/../pyproject.toml").status_code == 404
    with TestClient(create_app(make_settings(data_dir, frontend_dir=tmp_path / "none"))) as bare:
        assert bare.get("/").status_code == 404
        assert bare.get("/api/runs").status_code == 200


def test_reproduce_queues_table_one_once(client: TestClient) -> None:
    from worker.cli.reproduce import sweep_name
    from worker.config.grids.table_one import table_one_runs

    first = client.post("/api/reproduce", json={"budget": "short", "seeds": 1})
    assert first.status_code == 201
    body = first.json()
    planned = table_one_runs("short", 1)
    assert len(body["created"]) == len(planned) and body["kept"] == []
    assert body["sweep"]["name"] == sweep_name("short")  # the CLI resumes the same sweep
    assert body["sweep"]["status_counts"]["queued"] == len(planned)

    again = client.post("/api/reproduce", json={"budget": "short", "seeds": 1})
    assert again.status_code == 200
    assert again.json()["created"] == [] and sorted(again.json()["kept"]) == sorted(body["created"])
    for bad, field in [({"budget": "huge"}, "budget"), ({"seeds": 0}, "seeds"), ({"x": 1}, "x")]:
        response = client.post("/api/reproduce", json=bad)
        assert response.status_code == 422 and response.json()["detail"][0]["field"] == field

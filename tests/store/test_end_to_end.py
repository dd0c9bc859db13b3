"""The real baseline through the whole path: queue -> ``empc worker`` -> child -> train -> database.

Runs ``always`` (time-triggered MPC) on a 1 s scenario (5 steps) with the real environment and
solver, on SQLite and PostgreSQL, without any test hook.
"""

from __future__ import annotations

import math
import re
import subprocess

import pytest
from sqlalchemy import Engine

from db import queries, queue
from db.engine import read_session
from tests.store.conftest import ROOT, WorkerPool, run_row, wait_until
from worker.config import RunConfig
from worker.config.sink import OPTIONAL_SUMMARY_KEYS, SUMMARY_KEYS, TRACE_FIELDS

SHORT_SCENARIO = {"episode_duration_s": 1.0}  # 5 steps of 0.2 s


@pytest.mark.timeout(180)
def test_always_baseline_runs_end_to_end(engine: Engine, workers: WorkerPool) -> None:
    configs = [
        RunConfig(algorithm="always", seed=seed, eval_episodes=2, scenario=SHORT_SCENARIO)
        for seed in (0, 1)
    ]
    run_ids = [
        queue.enqueue(engine, c.model_dump(mode="json"), name=f"always-{i}")
        for i, c in enumerate(configs)
    ]
    # The real path: no EMPC_TEST_RUN_FUNCTION, the default preloads.
    env = {
        "EMPC_TEST_RUN_FUNCTION": "",
        "EMPC_WORKER_PRELOAD_MODULES": '["worker.runner.training", '
        '"worker.empc.evaluation", "worker.empc.triggers"]',
        "EMPC_WORKER_LEASE_S": "30",
    }
    worker = workers.start(concurrency=2, env=env)
    wait_until(
        lambda: all(
            run_row(engine, r).status in {"succeeded", "failed", "cancelled"} for r in run_ids
        ),
        150,
        "the baseline runs to finish",
    )
    in_git = (
        subprocess.run(
            ["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True
        ).returncode
        == 0
    )
    for run_id in run_ids:
        run = run_row(engine, run_id)
        assert run.status == "succeeded", run.error
        summary = run.summary
        assert summary is not None and set(summary) == set(SUMMARY_KEYS)
        required = {k: v for k, v in summary.items() if k not in OPTIONAL_SUMMARY_KEYS}
        assert all(math.isfinite(v) for v in required.values()), summary
        # no validation starts and no best checkpoint: the optional keys stay NULL
        assert all(summary[k] is None for k in OPTIONAL_SUMMARY_KEYS), summary
        assert (
            summary["outcome_ok"] + summary["outcome_off_path"] + summary["outcome_left_band"]
            == 2.0
        )
        assert run.evaluation is not None and run.evaluation["action_selection"] == "greedy"
        assert summary["A_f"] == 1.0  # always triggers at every step
        assert summary["mpc_solves"] == 5.0
        assert summary["cost"] == pytest.approx(-summary["return"])
        assert run.environment is not None
        commit = run.environment["git_commit"]
        if in_git:  # a commit of this repository (HEAD may have moved on since the run)
            assert re.fullmatch(r"[0-9a-f]{40}", commit), commit
            kind = subprocess.run(
                ["git", "-C", str(ROOT), "cat-file", "-t", commit], capture_output=True, text=True
            )
            assert kind.stdout.strip() == "commit"
        else:
            assert commit == "unknown"
        assert run.environment["packages"]["casadi"] and run.environment["packages"]["numpy"]
        with read_session(engine) as session:
            episodes = queries.list_episodes(session, run_id)
            assert [e.episode for e in episodes] == [0, 1]
            assert all(
                e.length == 5 and e.eval_cost is not None and e.eval_mpc_solves == 5
                for e in episodes
            )
            trace = queries.get_trace(session, run_id, 1)
            evaluated = queries.list_evaluation_episodes(session, run_id)
        assert [(e.model, e.set_name, e.start_index) for e in evaluated] == [
            ("final", "x0", 0),
            ("final", "x0", 1),
        ]
        assert all(e.length == 5 and e.mpc_solves == 5 for e in evaluated)
        assert trace is not None and tuple(trace) == TRACE_FIELDS
        assert all(len(values) == 5 for values in trace.values())
        assert set(trace["a"].tolist()) == {1}
    assert "TEST ONLY" not in workers.log_text(worker)

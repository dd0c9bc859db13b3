"""Every learned algorithm through the real queue: enqueue -> `empc worker` -> child -> database.

Tiny budgets and each algorithm's test_hyperparameters; checks each run succeeds with a finite summary, reports its
episodes and a traced evaluation, and stores the final and best checkpoints as artifacts whose
size and sha256 match the files on disk and which load back into a policy.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
from sqlalchemy import select

from db import queries, queue
from db.engine import make_engine, read_session, upgrade_to_head
from db.models import Artifact, Run
from worker.agents.learning import load_trained_policy
from worker.config import RunConfig
from worker.empc.evaluation import evaluate
from worker.hyperparams import ALGORITHMS

ROOT = Path(__file__).resolve().parents[2]
LEARNED = [name for name, spec in ALGORITHMS.items() if spec.learned]


@pytest.mark.timeout(420)
def test_every_learned_algorithm_runs_as_a_queued_job(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'queue.sqlite3'}"
    engine = make_engine(url)
    upgrade_to_head(engine)
    run_ids = {}
    for algorithm in LEARNED:
        config = RunConfig(
            algorithm=algorithm,
            seed=3,
            total_steps=100,  # one rollout of the PPO variants' test n_steps
            eval_every_episodes=2,
            scenario={"episode_duration_s": 4.0},
            hyperparameters=ALGORITHMS[algorithm].test_hyperparameters,
        )
        run_ids[algorithm] = queue.enqueue(engine, config.model_dump(mode="json"), name=algorithm)

    env = {**os.environ, "EMPC_DATA_DIR": str(tmp_path), "EMPC_DATABASE_URL": url}
    env.pop("EMPC_TEST_RUN_FUNCTION", None)
    done = subprocess.run(
        [sys.executable, "-m", "worker.cli", "worker", "--concurrency", "2", "--exit-when-idle"],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=400,
    )
    assert done.returncode == 0, done.stderr[-3000:]

    with read_session(engine) as session:
        for algorithm, run_id in run_ids.items():
            run = session.get(Run, run_id)
            assert run is not None
            assert run.status == "succeeded", f"{algorithm}: {run.error}"
            assert run.summary is not None
            assert all(math.isfinite(v) for v in run.summary.values() if v is not None)
            episodes = queries.list_episodes(session, run_id)
            assert len(episodes) >= 2, algorithm
            assert queries.get_trace(session, run_id) is not None, algorithm
            artifacts = list(
                session.execute(select(Artifact).where(Artifact.run_id == run_id)).scalars()
            )
            assert {a.kind for a in artifacts} >= {"final", "best"}, algorithm
            for artifact in artifacts:
                path = Path(artifact.path)
                path = path if path.is_absolute() else tmp_path / path
                data = path.read_bytes()
                assert len(data) == artifact.size_bytes
                assert hashlib.sha256(data).hexdigest() == artifact.sha256
            # The final checkpoint reproduces the stored final evaluation exactly.
            final = next(a for a in artifacts if a.kind == "final")
            final_path = (
                Path(final.path) if Path(final.path).is_absolute() else tmp_path / final.path
            )
            config = RunConfig.model_validate(run.config)
            policy = load_trained_policy(config, final_path)
            replay = evaluate(policy, config, episodes=config.eval_episodes, seed=config.seed)
            assert replay.episodes[0].return_ == pytest.approx(run.summary["return"], abs=1e-9)
    engine.dispose()


def _empc(*argv: str, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "worker.cli", *argv],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.mark.timeout(420)
def test_empc_evaluate_rescores_a_finished_run_and_refuses_training_settings(
    tmp_path: Path,
) -> None:
    url = f"sqlite:///{tmp_path / 'queue.sqlite3'}"
    engine = make_engine(url)
    upgrade_to_head(engine)
    trained = RunConfig(
        algorithm="ppo",
        seed=3,
        total_steps=80,
        eval_every_episodes=2,
        scenario={"episode_duration_s": 4.0},
        evaluation={"validation_starts": 2},
        hyperparameters=ALGORITHMS["ppo"].test_hyperparameters,
    )
    run_id = queue.enqueue(engine, trained.model_dump(mode="json"), name="ppo")
    baseline_id = queue.enqueue(
        engine, RunConfig(algorithm="always").model_dump(mode="json"), name="always"
    )
    env = {**os.environ, "EMPC_DATA_DIR": str(tmp_path), "EMPC_DATABASE_URL": url}
    env.pop("EMPC_TEST_RUN_FUNCTION", None)
    done = _empc("worker", "--exit-when-idle", env=env)
    assert done.returncode == 0, done.stderr[-3000:]

    rescored = _empc(
        "evaluate",
        str(run_id),
        "--set",
        "evaluation.test_starts=3",
        "--set",
        "evaluation.action_selection=greedy",
        "--json",
        env=env,
    )
    assert rescored.returncode == 0, rescored.stderr[-3000:]
    summary = json.loads(rescored.stdout.strip().splitlines()[-1])
    assert summary["action_selection"] == "greedy"
    assert summary["outcome_ok"] + summary["outcome_off_path"] + summary["outcome_left_band"] == 3
    assert set(summary["evaluation"]["models"]) == {"final", "best"}
    with read_session(engine) as session:
        stored = session.get(Run, summary["run_id"])
        assert stored is not None and stored.status == "succeeded"
        assert stored.source_run_id == run_id
        assert "re-evaluation" in stored.tags
        test_rows = [
            e
            for e in queries.list_evaluation_episodes(session, [stored.id])
            if e.set_name == "test"
        ]
        assert len(test_rows) == 2 * 3  # final and best on 3 test starts

    refused = _empc("evaluate", str(run_id), "--set", "scenario.path_period_m=100", env=env)
    assert refused.returncode == 2
    assert "scenario.path_period_m" in refused.stderr
    baseline = _empc("evaluate", str(baseline_id), env=env)
    assert baseline.returncode == 2 and "baseline" in baseline.stderr
    engine.dispose()

"""train_learned on the real eMPC env (tiny scenario): records, checkpoints, seeds, stopping."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch as th

from tests.agents.conftest import EPISODE_STEPS, tiny_config
from worker.agents.learning import load_trained_policy
from worker.config.algorithms import ALGORITHMS
from worker.config.sink import REQUIRED_SUMMARY_KEYS, SET_VALIDATION, TRACE_FIELDS, MemorySink
from worker.empc.env import EventTriggeredMPCEnv
from worker.empc.evaluation import evaluate, evaluate_set
from worker.runner.training import train

LEARNED = sorted(name for name, spec in ALGORITHMS.items() if spec.learned)
DETERMINISTIC_METRICS = ("return", "cost", "A_f", "E_mpc", "mpc_solves")


@pytest.mark.timeout(120)
@pytest.mark.parametrize("algorithm", LEARNED)
def test_trains_reports_and_checkpoints_reproduce_the_evaluation(
    algorithm: str, tmp_path: Path
) -> None:
    config = tiny_config(algorithm)
    sink = MemorySink()
    result = train(config, sink, output_dir=tmp_path)

    assert set(result.summary) == set(REQUIRED_SUMMARY_KEYS)
    assert all(np.isfinite(v) for v in result.summary.values())
    assert not result.stopped_early
    assert len(sink.episodes) == 80 // EPISODE_STEPS
    assert [e.episode for e in sink.episodes] == list(range(8))
    assert all(e.length == EPISODE_STEPS and 0.0 <= e.A_f <= 1.0 for e in sink.episodes)
    # periodic evaluations after episodes 3 and 6 (index 2, 5), then the final one
    assert [e.episode for e in sink.evaluations] == [2, 5, 7]
    final = sink.evaluations[-1]
    assert final.trace is not None and set(final.trace) == set(TRACE_FIELDS)
    assert len(final.trace["t"]) == EPISODE_STEPS
    assert sink.progress_values[-1] == 1.0
    assert result.summary["cost"] == pytest.approx(-result.summary["return"])

    assert set(result.artifacts) == {"final", "best"}
    for path in result.artifacts.values():
        assert Path(path).is_file()
    assert not list(tmp_path.glob("*.partial*"))

    # Loading the final checkpoint reproduces the final evaluation exactly.
    deterministic = evaluate(
        load_trained_policy(config, Path(result.artifacts["final"])),
        config,
        episodes=1,
        seed=config.seed,
    )
    randomised = evaluate(
        load_trained_policy(config, Path(result.artifacts["final"])),
        config,
        episodes=1,
        seed=config.seed + 1_000_003,
        randomize_initial_state=True,
    )
    episodes = [deterministic.episodes[0], randomised.episodes[0]]
    assert float(np.mean([e.return_ for e in episodes])) == pytest.approx(
        result.summary["return"], abs=0, rel=1e-12
    )
    assert float(np.mean([e.A_f for e in episodes])) == result.summary["A_f"]
    np.testing.assert_array_equal(deterministic.episodes[0].trace["a"], final.trace["a"])
    np.testing.assert_array_equal(deterministic.episodes[0].trace["l_y"], final.trace["l_y"])
    # Without validation starts nothing is selected: "best" is the final model.
    assert result.artifacts["best"] == result.artifacts["final"]
    assert "best_cost" not in result.summary


@pytest.mark.timeout(120)
@pytest.mark.parametrize("algorithm", ["ddqn", "sac"])
def test_best_checkpoint_is_the_lowest_validation_cost_seen(algorithm: str, tmp_path: Path) -> None:
    config = tiny_config(algorithm, evaluation={"validation_starts": 2, "test_starts": 2})
    sink = MemorySink()
    result = train(config, sink, output_dir=tmp_path)
    final_validation = evaluate_set(
        load_trained_policy(config, Path(result.artifacts["final"])),
        config,
        SET_VALIDATION,
        EventTriggeredMPCEnv(config),
    )
    seen = [e.validation_cost for e in sink.evaluations[:-1] if e.validation_cost is not None]
    seen.append(float(np.mean([e.cost for e in final_validation])))
    best_validation = evaluate_set(
        load_trained_policy(config, Path(result.artifacts["best"])),
        config,
        SET_VALIDATION,
        EventTriggeredMPCEnv(config),
    )
    assert float(np.mean([e.cost for e in best_validation])) == pytest.approx(min(seen), rel=1e-12)
    assert result.summary["validation_cost"] == pytest.approx(seen[-1], rel=1e-12)
    best_test = [
        e.cost for e in result.evaluation_episodes if e.model == "best" and e.set == "test"
    ]
    assert result.summary["best_cost"] == pytest.approx(float(np.mean(best_test)), rel=1e-12)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("algorithm", ["ddqn_per", "ppo_lstm", "ddqn_lstm_per"])
def test_same_seed_gives_same_evaluation_metrics(algorithm: str) -> None:
    config = tiny_config(algorithm, eval_random_episodes=0)
    first = train(config, MemorySink())
    second = train(config, MemorySink())
    assert {k: first.summary[k] for k in DETERMINISTIC_METRICS} == {
        k: second.summary[k] for k in DETERMINISTIC_METRICS
    }
    other_seed = train(tiny_config(algorithm, eval_random_episodes=0, seed=2), MemorySink())
    assert other_seed.summary["mpc_solves"] >= 1  # sanity: also ran


@pytest.mark.timeout(120)
@pytest.mark.parametrize("algorithm", ["ddqn", "ppo", "sac"])
def test_stop_request_ends_training_within_one_episode(algorithm: str, tmp_path: Path) -> None:
    config = tiny_config(algorithm, total_steps=10_000)
    sink = MemorySink(stop_after_episodes=2)
    result = train(config, sink, output_dir=tmp_path)
    assert result.stopped_early
    assert len(sink.episodes) == 2
    assert set(result.summary) == set(REQUIRED_SUMMARY_KEYS)
    assert all(np.isfinite(v) for v in result.summary.values())
    assert Path(result.artifacts["final"]).is_file()
    assert sink.progress_values[-1] < 0.01


def test_training_uses_one_torch_thread() -> None:
    th.set_num_threads(2)
    train(tiny_config("lstdq", total_steps=20, eval_random_episodes=0), MemorySink())
    assert th.get_num_threads() == 1


@pytest.mark.timeout(120)
def test_empc_run_trains_a_learned_algorithm() -> None:
    hyperparameters = json.dumps(ALGORITHMS["ddqn_per"].test_hyperparameters)
    completed = subprocess.run(
        [
            sys.executable,
            "-m",
            "worker.cli",
            "run",
            "--algorithm",
            "ddqn_per",
            "--rho-c",
            "0.01",
            "--steps",
            "300",
            "--hyperparameters",
            hyperparameters,
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=110,
        cwd=Path(__file__).resolve().parents[2],
    )
    assert completed.returncode == 0, completed.stderr
    summary = json.loads(completed.stdout.strip().splitlines()[-1])
    assert set(summary) == {*REQUIRED_SUMMARY_KEYS, "action_selection", "evaluation"}
    assert 0.0 < summary["A_f"] <= 1.0

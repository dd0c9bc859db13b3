"""The evaluation protocol: stale-plan signal, outcome classes, A_f over T_e, start sets,
action selection, validation-selected checkpoints and re-evaluation of stored checkpoints."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from worker.config import (
    RunConfig,
    apply_overrides,
    parse_override,
    reevaluation_config,
)
from worker.config.sink import (
    MODEL_BEST,
    MODEL_FINAL,
    OUTCOME_LEFT_BAND,
    OUTCOME_OFF_PATH,
    OUTCOME_OK,
    SET_TEST,
    SET_VALIDATION,
    SET_X0,
    MemorySink,
    episode_outcome,
)
from worker.empc.env import EventTriggeredMPCEnv
from worker.empc.evaluation import episode_seed, run_episode, start_states
from worker.empc.triggers import PeriodicTrigger
from worker.runner.training import train

ROOT = Path(__file__).resolve().parents[2]


def _x_bar_past_horizon(stale_prediction: str) -> tuple[list[np.ndarray], np.ndarray]:
    """x_bar observed at the steps after a plan ran out, and that plan's predicted states."""
    config = RunConfig(algorithm="periodic", scenario={"stale_prediction": stale_prediction})
    env = EventTriggeredMPCEnv(config, record_solve_time=False)
    env.reset()
    observation, *_ = env.step(1)
    plan_states = env._plan_X.copy()
    observed = []
    for _ in range(env.horizon + 3):
        observation, *_ = env.step(0)
        observed.append(np.asarray(observation[6:12], dtype=float))
    return observed, plan_states


def test_freeze_keeps_the_plans_last_predicted_state_past_the_horizon() -> None:
    observed, plan_states = _x_bar_past_horizon("freeze")
    horizon = plan_states.shape[0] - 1
    # Steps 1..p after the solve see X[1..p]; every later step still sees X[p].
    for j, x_bar in enumerate(observed, start=2):
        expected = plan_states[min(j, horizon)]
        np.testing.assert_allclose(x_bar, expected.astype(np.float32), rtol=1e-6)


def test_model_rolls_the_prediction_forward_past_the_horizon() -> None:
    observed, plan_states = _x_bar_past_horizon("model")
    past = observed[-1]
    assert not np.allclose(past, plan_states[-1].astype(np.float32), rtol=1e-4)


def test_a_plan_ends_in_a_zero_input_without_terminal_weight(default_config: RunConfig) -> None:
    env = EventTriggeredMPCEnv(default_config, record_solve_time=False)
    env.reset()
    env.step(1)
    np.testing.assert_allclose(env._plan_U[-1], 0.0, atol=1e-6)


def test_outcome_classes() -> None:
    assert episode_outcome(terminated=True, E_mpc=0.1) == OUTCOME_LEFT_BAND
    assert episode_outcome(terminated=False, E_mpc=1.5) == OUTCOME_OFF_PATH
    assert episode_outcome(terminated=False, E_mpc=0.06) == OUTCOME_OK


def test_an_early_ended_episode_counts_a_f_over_the_whole_episode() -> None:
    config = RunConfig(algorithm="periodic", rho_c=0.0, hyperparameters={"period_steps": 60})
    env = EventTriggeredMPCEnv(config, record_solve_time=False)
    episode = run_episode(PeriodicTrigger(60), env, seed=0)
    assert episode.terminated and episode.length < config.scenario.steps_per_episode
    assert episode.outcome == OUTCOME_LEFT_BAND
    assert episode.A_f == pytest.approx(episode.mpc_solves / config.scenario.steps_per_episode)


def test_start_sets_are_disjoint_prefix_stable_and_shared_by_every_run() -> None:
    config = RunConfig(algorithm="always", seed=3)
    other_seed = RunConfig(algorithm="always", seed=11)
    validation = start_states(config, SET_VALIDATION, 20)
    test = start_states(config, SET_TEST, 50)
    assert not {tuple(row) for row in validation} & {tuple(row) for row in test}
    assert len({tuple(row) for row in test}) == 50
    np.testing.assert_array_equal(start_states(config, SET_TEST, 10), test[:10])
    np.testing.assert_array_equal(start_states(other_seed, SET_TEST, 50), test)
    moved = RunConfig(algorithm="always", evaluation={"starts_seed": 1})
    assert not np.allclose(start_states(moved, SET_TEST, 50), test)
    # The paper's x0 is the mean of the perturbation.
    assert np.abs(test.mean(axis=0) - np.asarray(config.scenario.initial_state)).max() < 0.2
    # Sampling seeds differ per run seed, per set and per episode.
    seeds = {
        episode_seed(c, s, i)
        for c in (config, other_seed)
        for s in (SET_VALIDATION, SET_TEST)
        for i in range(5)
    }
    assert len(seeds) == 20


def test_action_selection_resolves_per_algorithm() -> None:
    assert RunConfig(algorithm="ppo").action_selection == "sample"
    assert RunConfig(algorithm="ppo_lstm").action_selection == "sample"
    assert RunConfig(algorithm="sac").action_selection == "sample"
    assert RunConfig(algorithm="ddqn").action_selection == "greedy"
    assert RunConfig(algorithm="lstdq").action_selection == "greedy"
    assert (
        RunConfig(algorithm="ppo", evaluation={"action_selection": "greedy"}).action_selection
        == "greedy"
    )
    with pytest.raises(ValueError, match=r"evaluation\.action_selection"):
        RunConfig(algorithm="ddqn", evaluation={"action_selection": "sample"})


def test_baseline_summary_is_over_the_test_starts_with_validation_cost() -> None:
    config = RunConfig(
        algorithm="periodic",
        rho_c=0.01,
        hyperparameters={"period_steps": 3},
        evaluation={"validation_starts": 3, "test_starts": 4},
    )
    result = train(config, MemorySink())
    models = result.evaluation["models"]
    assert set(models) == {MODEL_FINAL}
    assert set(models[MODEL_FINAL]) == {SET_X0, SET_VALIDATION, SET_TEST}
    test = [e for e in result.evaluation_episodes if e.set == SET_TEST]
    assert [e.index for e in test] == [0, 1, 2, 3]
    assert result.summary["cost"] == pytest.approx(np.mean([e.cost for e in test]))
    validation = [e.cost for e in result.evaluation_episodes if e.set == SET_VALIDATION]
    assert result.summary["validation_cost"] == pytest.approx(np.mean(validation))
    assert sum(result.summary[f"outcome_{o}"] for o in ("ok", "off_path", "left_band")) == 4
    assert "best_cost" not in result.summary
    assert result.evaluation["action_selection"] == "greedy"
    # The MPC solve that produced the numbers is part of the stored evaluation.
    expected = EventTriggeredMPCEnv(config).nmpc.backend
    assert result.evaluation["mpc_backend"] == expected
    assert result.evaluation["mpc_backend"] in ("compiled", "python")
    assert isinstance(result.evaluation["mpc_backend_note"], str)
    assert result.evaluation["ipopt_backend"] in ("casadi", "compiled")  # the other solver


def _tiny_ppo(**evaluation: Any) -> RunConfig:
    return RunConfig(
        algorithm="ppo",
        rho_c=0.01,
        seed=2,
        total_steps=80,
        eval_every_episodes=2,
        scenario={"episode_duration_s": 2.0},
        evaluation=evaluation,
        hyperparameters={"n_steps": 40, "batch_size": 20, "hidden_sizes": [16]},
    )


@pytest.mark.timeout(180)
def test_sampled_evaluation_is_seeded_and_best_is_chosen_on_validation(tmp_path: Path) -> None:
    config = _tiny_ppo(validation_starts=2, test_starts=3)
    first = train(config, MemorySink(), output_dir=tmp_path / "a")
    again = train(config, MemorySink(), output_dir=tmp_path / "b")
    assert first.evaluation["action_selection"] == "sample"
    assert [e.cost for e in first.evaluation_episodes] == [
        e.cost for e in again.evaluation_episodes
    ]
    assert set(first.evaluation["models"]) == {MODEL_FINAL, MODEL_BEST}
    assert {"best_cost", "best_A_f", "best_E_mpc", "validation_cost"} <= set(first.summary)
    assert len(first.evaluation_episodes) == 2 * (1 + 2 + 3)
    # Periodic evaluations report the validation cost that "best" was chosen by.
    sink = MemorySink()
    train(config, sink)
    periodic = [r.validation_cost for r in sink.evaluations[:-1]]
    assert periodic and all(cost is not None for cost in periodic)


@pytest.mark.timeout(180)
def test_reevaluation_reproduces_the_final_evaluation_and_refuses_training_settings(
    tmp_path: Path,
) -> None:
    config = _tiny_ppo(validation_starts=2, test_starts=2)
    trained = train(config, MemorySink(), output_dir=tmp_path)
    same = reevaluation_config(
        config.model_dump(mode="json"), {}, source_run_id=1, checkpoints=trained.artifacts
    )
    again = train(same, MemorySink())
    assert again.summary["cost"] == pytest.approx(trained.summary["cost"], rel=1e-12)
    assert again.summary["best_cost"] == pytest.approx(trained.summary["best_cost"], rel=1e-12)
    assert again.artifacts == {}

    greedy = reevaluation_config(
        config.model_dump(mode="json"),
        {"evaluation.action_selection": "greedy", "evaluation.test_starts": 3},
        source_run_id=1,
        checkpoints=trained.artifacts,
    )
    result = train(greedy, MemorySink())
    assert result.evaluation["action_selection"] == "greedy"
    assert len([e for e in result.evaluation_episodes if e.set == SET_TEST]) == 2 * 3

    with pytest.raises(ValueError, match=r"scenario\.path_period_m"):
        reevaluation_config(
            config.model_dump(mode="json"),
            {"scenario.path_period_m": 100},
            source_run_id=1,
            checkpoints=trained.artifacts,
        )


def test_overrides_parse_json_values_and_dotted_keys() -> None:
    assert parse_override("evaluation.test_starts=50") == ("evaluation.test_starts", 50)
    assert parse_override("scenario.stale_prediction=model") == (
        "scenario.stale_prediction",
        "model",
    )
    assert parse_override("max_wall_time_s=null") == ("max_wall_time_s", None)
    with pytest.raises(ValueError, match=r"dotted\.key=value"):
        parse_override("no-equals-sign")
    merged = apply_overrides({"scenario": {"dt_s": 0.2}}, {"scenario.path_period_m": 100})
    assert merged == {"scenario": {"dt_s": 0.2, "path_period_m": 100}}
    with pytest.raises(ValueError, match=r"scenario\.dt_s"):
        apply_overrides({"scenario": {"dt_s": 0.2}}, {"scenario.dt_s.x": 1})


def _empc_run(*argv: str, stdin: str | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "worker.cli", "run", *argv],
        cwd=ROOT,
        input=stdin,
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.mark.timeout(300)
def test_empc_run_takes_a_config_file_and_set_overrides(tmp_path: Path) -> None:
    body = {"algorithm": "periodic", "rho_c": 0.0, "hyperparameters": {"period_steps": 60}}
    path = tmp_path / "config.json"
    path.write_text(json.dumps(body))
    done = _empc_run("--config", str(path), "--set", "evaluation.test_starts=2", "--json")
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout.strip().splitlines()[-1])
    assert summary["action_selection"] == "greedy"
    assert summary["outcome_left_band"] == 2
    assert summary["A_f"] == pytest.approx(summary["mpc_solves"] / 100)

    from_stdin = _empc_run("--config", "-", "--json", stdin=json.dumps(body))
    assert from_stdin.returncode == 0, from_stdin.stderr
    x0 = json.loads(from_stdin.stdout.strip().splitlines()[-1])
    assert x0["outcome_left_band"] == 1 and x0["A_f"] == pytest.approx(x0["mpc_solves"] / 100)

    refused = _empc_run("--config", str(path), "--set", "evaluation.test_starts=-1")
    assert refused.returncode == 2
    assert "evaluation.test_starts" in refused.stderr

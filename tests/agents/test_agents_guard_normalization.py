"""Learners with the guard in the loop, normalised observations, reward scale, training starts,
separate actor and critic networks (the real eMPC env, tiny scenario)."""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch as th

import worker.agents.sb3_callbacks as sb3_callbacks
from tests.agents.conftest import EPISODE_STEPS, tiny_config
from worker.agents.base import StepReport
from worker.agents.learning import agent_context, load_trained_policy
from worker.agents.normalization import SB3_ZIP_MEMBER
from worker.agents.registry import build_agent, checkpoint_suffix, load_agent
from worker.agents.sb3_base import SB3Agent
from worker.config import RunConfig
from worker.config.sink import MODEL_FINAL, SET_X0, MemorySink
from worker.empc.env import EventTriggeredMPCEnv
from worker.empc.evaluation import evaluate_set
from worker.runner.training import train

GUARD = {"max_steps_since_event": 2}
ALGORITHMS = ("ddqn", "ddqn_per", "ddqn_lstm", "ddqn_lstm_per", "ppo", "ppo_lstm", "sac", "lstdq")


def _train_agent(config: RunConfig, steps: int) -> tuple[Any, list[StepReport]]:
    th.manual_seed(config.seed)
    env = EventTriggeredMPCEnv(config, training=True, record_solve_time=False)
    agent = build_agent(config.algorithm, agent_context(config, env))
    reports: list[StepReport] = []

    def hook(report: StepReport) -> bool:
        reports.append(report)
        return True

    agent.learn(steps, hook)
    return agent, reports


def _stored_actions(agent: Any, algorithm: str, steps: int) -> np.ndarray:
    """The actions in the learner's replay (or rollout) in env-step order."""
    if algorithm in ("ddqn", "ddqn_per"):
        return agent.model.replay_buffer.actions[:steps, 0].reshape(-1)
    if algorithm in ("ddqn_lstm", "ddqn_lstm_per"):
        episodes = steps // EPISODE_STEPS
        return agent.replay.actions[:episodes, :EPISODE_STEPS].reshape(-1)
    if algorithm == "sac":
        return agent.replay.actions[:steps, 0].reshape(-1)
    if algorithm == "lstdq":
        return np.asarray(agent._samples["action"])
    raise ValueError(algorithm)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("algorithm", ["ddqn", "ddqn_per", "ddqn_lstm", "sac", "lstdq"])
def test_replay_stores_the_executed_action_of_guard_forced_steps(algorithm: str) -> None:
    steps = 60
    config = tiny_config(algorithm, guard=GUARD)
    agent, reports = _train_agent(config, steps)
    guard_forced = np.array([r.info["guard_forced"] for r in reports])
    requested = np.array([r.action for r in reports])
    executed = np.array([r.info["a"] for r in reports])
    assert guard_forced.sum() > 5 and np.all(executed[guard_forced] == 1)
    assert np.all(requested[guard_forced] == 0)
    # Executed on guard-forced steps; the agent's choice elsewhere (also at the first step).
    expected = np.where(guard_forced, executed, requested)
    np.testing.assert_array_equal(_stored_actions(agent, algorithm, steps), expected)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("algorithm", ["ppo", "ppo_lstm"])
def test_rollout_stores_executed_actions_with_their_behaviour_log_probability(
    algorithm: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    config = tiny_config(algorithm, guard=GUARD)
    snapshots: list[dict[str, np.ndarray]] = []
    original = sb3_callbacks.correct_guard_forced_steps

    def checked(model: Any, executed: dict[int, int]) -> None:
        buffer = model.rollout_buffer
        before = buffer.log_probs[:, 0].copy()
        original(model, executed)
        # Recompute every position's log-probability of its stored action the same way: the
        # untouched ones must match what SB3 stored while collecting (same policy and states).
        everything = {i: int(buffer.actions[i, 0, 0]) for i in range(buffer.buffer_size)}
        stored_actions = buffer.actions[:, 0, 0].copy()
        stored_log_probs = buffer.log_probs[:, 0].copy()
        original(model, everything)
        snapshots.append(
            {
                "positions": np.array(sorted(executed), dtype=np.int64),
                "actions": stored_actions,
                "log_probs": stored_log_probs,
                "recomputed": buffer.log_probs[:, 0].copy(),
                "before": before,
            }
        )

    monkeypatch.setattr(sb3_callbacks, "correct_guard_forced_steps", checked)
    _, reports = _train_agent(config, config.hyperparameters["n_steps"])
    assert len(snapshots) == 1
    snapshot = snapshots[0]
    guard_forced = np.array([r.info["guard_forced"] for r in reports])
    requested = np.array([r.action for r in reports])
    np.testing.assert_array_equal(snapshot["positions"], np.flatnonzero(guard_forced))
    assert guard_forced.sum() > 5
    np.testing.assert_array_equal(snapshot["actions"], np.where(guard_forced, 1, requested))
    np.testing.assert_allclose(snapshot["recomputed"], snapshot["log_probs"], atol=1e-5)
    untouched = ~guard_forced
    np.testing.assert_array_equal(snapshot["log_probs"][untouched], snapshot["before"][untouched])
    # The forced steps' log-probability is now that of action 1: log(1 - p(0)).
    forced = snapshot["positions"]
    np.testing.assert_allclose(
        np.exp(snapshot["log_probs"][forced]) + np.exp(snapshot["before"][forced]), 1.0, atol=1e-5
    )


@pytest.mark.timeout(180)
@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_learners_train_and_evaluate_with_the_guard_in_the_loop(algorithm: str) -> None:
    config = tiny_config(algorithm, guard=GUARD, total_steps=40)
    sink = MemorySink()
    result = train(config, sink)
    # A solve at least every other step in every training and evaluation episode.
    assert all(episode.A_f >= 0.5 * EPISODE_STEPS / 100 for episode in sink.episodes)
    final = sink.evaluations[-1]
    assert final.trace is not None
    solves = np.flatnonzero(final.trace["a"])
    assert solves[0] == 0 and np.all(np.diff(np.append(solves, EPISODE_STEPS)) <= 2)
    assert result.summary["guard_solves"] == pytest.approx(
        np.mean(
            [
                e["guard_solves"]
                for name, e in result.evaluation["models"]["final"].items()
                if name in ("x0", "random")
            ]
        )
    )


@pytest.mark.timeout(180)
@pytest.mark.parametrize(
    ("algorithm", "kind", "hyperparameters"),
    [
        ("ppo", "paper", {}),
        ("ppo_lstm", "features", {"separate_networks": True}),
        ("ddqn_per", "paper", {}),
        ("ddqn_lstm", "features", {}),
        ("sac", "paper", {}),
        ("lstdq", "features", {}),
    ],
)
def test_normalised_checkpoint_reloads_and_reproduces_its_evaluation(
    algorithm: str, kind: str, hyperparameters: dict[str, Any], tmp_path: Path
) -> None:
    base = tiny_config(algorithm)
    config = tiny_config(
        algorithm,
        observation={"kind": kind, "normalize": True},
        hyperparameters={**base.hyperparameters, **hyperparameters},
    )
    result = train(config, MemorySink(), output_dir=tmp_path)
    final = Path(result.artifacts["final"])
    if final.suffix == ".zip":
        assert SB3_ZIP_MEMBER in zipfile.ZipFile(final).namelist()
    policy = load_trained_policy(config, final)
    normalizer = policy.agent.normalizer
    assert normalizer is not None and normalizer.rms.count > config.total_steps
    assert np.any(np.abs(normalizer.rms.mean) > 0.01)
    env = EventTriggeredMPCEnv(config)
    reloaded = [e.cost for e in evaluate_set(policy, config, SET_X0, env)]
    stored = [
        e.cost for e in result.evaluation_episodes if e.model == MODEL_FINAL and e.set == SET_X0
    ]
    assert reloaded == stored  # exactly


@pytest.mark.timeout(120)
@pytest.mark.parametrize("algorithm", ["ppo", "ppo_lstm", "sac"])
def test_normalised_agent_saves_exactly_the_statistics_it_acts_with(
    algorithm: str, tmp_path: Path
) -> None:
    config = tiny_config(algorithm, observation={"normalize": True})
    live, _ = _train_agent(config, 100)
    path = tmp_path / f"model{checkpoint_suffix(algorithm)}"
    live.save(path)
    loaded = load_agent(algorithm, path, agent_context(config, _env()))
    assert loaded.normalizer is not None and live.normalizer is not None
    assert loaded.normalizer.state() == live.normalizer.state()
    env = EventTriggeredMPCEnv(config, record_solve_time=False)
    observation, _ = env.reset(seed=5)
    state_live, state_loaded = live.initial_state(), loaded.initial_state()
    for _ in range(5):
        p_live, state_live = live.action_probabilities(
            live.prepare_observation(observation), state_live
        )
        p_loaded, state_loaded = loaded.action_probabilities(
            loaded.prepare_observation(observation), state_loaded
        )
        np.testing.assert_array_equal(p_loaded, p_live)
        raw, _ = loaded.action_probabilities(observation, loaded.initial_state())
        assert not np.array_equal(raw, p_loaded)
        observation, *_ = env.step(1)


def test_normalisation_changes_what_the_policy_sees() -> None:
    config = tiny_config("ppo", observation={"normalize": True})
    agent, _ = _train_agent(config, config.hyperparameters["n_steps"])
    observation = np.asarray(EventTriggeredMPCEnv(config).reset(seed=0)[0])
    prepared = agent.prepare_observation(observation)
    assert prepared.dtype == np.float32 and not np.allclose(prepared, observation)
    np.testing.assert_array_equal(prepared, agent.vec_normalize.normalize_obs(observation))
    plain, _ = _train_agent(tiny_config("ppo"), 40)
    assert plain.prepare_observation(observation) is observation


@pytest.mark.timeout(120)
@pytest.mark.parametrize("algorithm", ["ddqn", "sac"])
def test_reward_scale_reaches_the_learner_only(algorithm: str) -> None:
    scale = 7.0
    plain, plain_reports = _train_agent(tiny_config(algorithm), 30)
    scaled, scaled_reports = _train_agent(tiny_config(algorithm, reward_scale=scale), 30)
    # Exploration before learning_starts is the same: the hooks see the same unscaled rewards.
    assert [r.reward for r in plain_reports] == [r.reward for r in scaled_reports]
    if algorithm == "ddqn":
        plain_rewards = plain.model.replay_buffer.rewards[:30, 0]
        scaled_rewards = scaled.model.replay_buffer.rewards[:30, 0]
    else:
        plain_rewards, scaled_rewards = plain.replay.rewards[:30, 0], scaled.replay.rewards[:30, 0]
    np.testing.assert_allclose(scaled_rewards, scale * plain_rewards, rtol=1e-6)
    assert not np.allclose(scaled_rewards, plain_rewards)


def _untrained(algorithm: str, **settings: Any) -> RunConfig:
    """A tiny run that never updates its policy (learning starts after the budget)."""
    base = tiny_config(algorithm)
    return tiny_config(
        algorithm,
        hyperparameters={**base.hyperparameters, "learning_starts": 1000},
        eval_every_episodes=2,
        **settings,
    )


@pytest.mark.timeout(120)
def test_reward_scale_leaves_the_reported_metrics_of_the_same_policy_alone() -> None:
    plain, scaled = (MemorySink(), MemorySink())
    first = train(_untrained("ddqn"), plain)
    second = train(_untrained("ddqn", reward_scale=10.0), scaled)
    assert [e.train_return for e in plain.episodes] == [e.train_return for e in scaled.episodes]
    assert [e.cost for e in plain.evaluations] == [e.cost for e in scaled.evaluations]
    assert first.summary["cost"] == second.summary["cost"]


@pytest.mark.timeout(120)
def test_train_noise_changes_training_starts_and_never_evaluation_starts() -> None:
    noise = {"train_initial_state_noise": (0.0, 0.5, 0.5, 0.05, 0.05, 0.02)}
    plain, noisy = (MemorySink(), MemorySink())
    first = train(_untrained("ddqn"), plain)
    second = train(
        _untrained("ddqn", scenario={**tiny_config("ddqn").scenario.model_dump(), **noise}), noisy
    )
    assert [e.E_mpc for e in plain.episodes] != [e.E_mpc for e in noisy.episodes]
    assert all(a.E_mpc != b.E_mpc for a, b in zip(plain.episodes, noisy.episodes, strict=True))
    # The same (untrained) policy evaluated from the same starts: identical evaluations.
    assert [e.cost for e in plain.evaluations] == [e.cost for e in noisy.evaluations]
    for a, b in zip(plain.evaluations, noisy.evaluations, strict=True):
        assert a.trace is not None and b.trace is not None
        np.testing.assert_array_equal(a.trace["l_y"], b.trace["l_y"])
    assert first.summary["cost"] == second.summary["cost"]


def test_separate_networks_build_separate_actor_and_critic() -> None:
    for algorithm in ("ppo", "ppo_lstm"):
        shared = build_agent(algorithm, agent_context(tiny_config(algorithm), _env()))
        base = tiny_config(algorithm)
        config = tiny_config(
            algorithm, hyperparameters={**base.hyperparameters, "separate_networks": True}
        )
        separate = build_agent(algorithm, agent_context(config, _env()))
        assert isinstance(shared, SB3Agent) and isinstance(separate, SB3Agent)
        assert shared.model.policy.share_features_extractor
        policy: Any = separate.model.policy
        assert not policy.share_features_extractor
        assert policy.pi_features_extractor is not policy.vf_features_extractor
        if algorithm == "ppo_lstm":
            assert policy.lstm_critic is not None and not policy.shared_lstm
            assert policy.lstm_critic is not policy.lstm_actor
            count = sum(p.numel() for p in policy.parameters())
            assert count > sum(p.numel() for p in shared.model.policy.parameters())


def _env() -> EventTriggeredMPCEnv:
    return EventTriggeredMPCEnv(tiny_config("ppo"), record_solve_time=False)

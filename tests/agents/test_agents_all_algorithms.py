"""Every learned algorithm trains for a tiny budget on the stand-in env, acts, and round-trips."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch as th

from tests.agents.standin_env import StandInTriggerEnv
from worker.agents.base import AgentContext, StepReport
from worker.agents.registry import (
    AGENTS,
    LearnedTriggerPolicy,
    build_agent,
    checkpoint_suffix,
    load_agent,
)
from worker.hyperparams import ALGORITHMS, validate_hyperparameters

EPISODE_STEPS = 20
TRAIN_STEPS = 300

# Small networks and short schedules so that every algorithm updates within TRAIN_STEPS.
TINY_HYPERPARAMETERS: dict[str, dict[str, Any]] = {
    "ddqn": {
        "hidden_sizes": [16, 16],
        "learning_starts": 50,
        "buffer_size": 500,
        "target_update_interval": 50,
        "exploration_steps": 200,
    },
    "ddqn_per": {
        "hidden_sizes": [16, 16],
        "learning_starts": 50,
        "buffer_size": 500,
        "target_update_interval": 50,
        "exploration_steps": 200,
        "per_beta_steps": 300,
    },
    "ddqn_lstm": {
        "hidden_sizes": [16],
        "lstm_hidden_size": 8,
        "learning_starts": 50,
        "buffer_size": 500,
        "sequence_length": 5,
        "burn_in": 3,
        "batch_size": 4,
        "target_update_interval": 50,
        "exploration_steps": 200,
    },
    "ddqn_lstm_per": {
        "hidden_sizes": [16],
        "lstm_hidden_size": 8,
        "learning_starts": 50,
        "buffer_size": 500,
        "sequence_length": 5,
        "burn_in": 3,
        "batch_size": 4,
        "target_update_interval": 50,
        "exploration_steps": 200,
    },
    "ppo": {"hidden_sizes": [16, 16], "n_steps": 100, "batch_size": 50, "n_epochs": 2},
    "ppo_lstm": {
        "hidden_sizes": [16],
        "lstm_hidden_size": 8,
        "n_steps": 100,
        "batch_size": 50,
        "n_epochs": 2,
    },
    "sac": {"hidden_sizes": [16, 16], "learning_starts": 50, "buffer_size": 500},
    "lstdq": {"batch_episodes": 2, "exploration_steps": 200},
}


def test_registry_covers_every_learned_algorithm() -> None:
    learned = {name for name, spec in ALGORITHMS.items() if spec.learned}
    assert set(AGENTS) == learned
    assert set(TINY_HYPERPARAMETERS) == learned


def _context(name: str, seed: int) -> AgentContext:
    hp = validate_hyperparameters(name, TINY_HYPERPARAMETERS[name])
    return AgentContext(StandInTriggerEnv(EPISODE_STEPS), hp, seed, EPISODE_STEPS)


def _greedy_actions(policy: LearnedTriggerPolicy, episodes: int = 2) -> list[int]:
    env = StandInTriggerEnv(EPISODE_STEPS)
    actions = []
    for episode in range(episodes):
        observation, _ = env.reset(seed=100 + episode)
        policy.reset()
        done = False
        while not done:
            action = policy.act(observation, {})
            actions.append(action)
            observation, _, terminated, truncated, _ = env.step(action)
            done = terminated or truncated
    return actions


def _train(name: str, seed: int) -> tuple[Any, list[StepReport]]:
    th.manual_seed(seed)
    np.random.seed(seed)
    agent = build_agent(name, _context(name, seed))
    reports: list[StepReport] = []

    def hook(report: StepReport) -> bool:
        reports.append(report)
        return True

    agent.learn(TRAIN_STEPS, hook)
    return agent, reports


@pytest.mark.parametrize("name", sorted(TINY_HYPERPARAMETERS))
def test_trains_acts_and_checkpoint_reproduces_actions(name: str, tmp_path: Path) -> None:
    agent, reports = _train(name, seed=3)
    assert len(reports) == TRAIN_STEPS
    assert sum(r.done for r in reports) == TRAIN_STEPS // EPISODE_STEPS
    assert {r.action for r in reports} <= {0, 1}
    assert all(np.isfinite(r.reward) for r in reports)
    actions = _greedy_actions(LearnedTriggerPolicy(agent))
    assert set(actions) <= {0, 1}

    path = tmp_path / f"model{checkpoint_suffix(name)}"
    agent.save(path)
    loaded = load_agent(name, path, _context(name, seed=99))  # the seed must not matter to acting
    assert _greedy_actions(LearnedTriggerPolicy(loaded)) == actions


@pytest.mark.parametrize("name", ["ddqn_per", "ddqn_lstm_per", "sac", "ppo_lstm", "lstdq"])
def test_same_seed_same_training(name: str) -> None:
    first, first_reports = _train(name, seed=5)
    second, second_reports = _train(name, seed=5)
    assert [r.action for r in first_reports] == [r.action for r in second_reports]
    assert _greedy_actions(LearnedTriggerPolicy(first)) == _greedy_actions(
        LearnedTriggerPolicy(second)
    )


def test_hook_returning_false_stops_training() -> None:
    for name in ("ddqn", "ppo", "ddqn_lstm", "sac", "lstdq"):
        agent = build_agent(name, _context(name, 0))
        seen: list[StepReport] = []

        def hook(report: StepReport, seen: list[StepReport] = seen) -> bool:
            seen.append(report)
            return not report.done  # stop at the first episode end

        agent.learn(TRAIN_STEPS, hook)
        assert len(seen) == EPISODE_STEPS, name

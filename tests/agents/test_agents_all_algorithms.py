"""Every learned algorithm trains for a tiny budget on the stand-in env, acts, and round-trips."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch as th

from tests.agents.standin_env import StandInTriggerEnv
from worker.agents.base import Agent, AgentContext, StepReport
from worker.agents.discrete_sac import DiscreteSAC
from worker.agents.imitation import ImitationAgent
from worker.agents.lstdq import LSTDQ
from worker.agents.recurrent_ddqn import RecurrentDDQN
from worker.agents.registry import (
    AGENTS,
    LearnedTriggerPolicy,
    build_agent,
    checkpoint_suffix,
    load_agent,
)
from worker.agents.sb3_base import SB3Agent
from worker.agents.sb3_ddqn import DDQNAgent
from worker.config.algorithms import ALGORITHMS, validate_hyperparameters

EPISODE_STEPS = 20
TRAIN_STEPS = 300

# Small networks and short schedules so that every algorithm updates within TRAIN_STEPS
# (each algorithm's test_hyperparameters, declared with it in the registry).
TINY_HYPERPARAMETERS: dict[str, dict[str, Any]] = {
    name: spec.test_hyperparameters for name, spec in ALGORITHMS.items() if spec.learned
}


def test_registry_covers_every_learned_algorithm() -> None:
    learned = {name for name, spec in ALGORITHMS.items() if spec.learned}
    assert set(AGENTS) == learned
    assert all(TINY_HYPERPARAMETERS[name] for name in learned)  # every learner declares them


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


def _learned_layers(agent: Agent) -> dict[str, list[np.ndarray]]:
    """Copies of what ``learn()`` must train, layer by layer ("<network>.<layer>": its tensors).

    Only what acts or is trained by a loss: the online Q-network (not the target copy), PPO's
    whole actor-critic, SAC's actor, both critics and its temperature, the imitation student, and LSTD-Q's weights in
    their three blocks (trigger, no trigger, per-action bias; ``lstdq_features``).
    """
    if isinstance(agent, LSTDQ):
        size = (agent.weights.size - 2) // 2
        weights = np.array(agent.weights, copy=True)
        return {
            "weights.trigger": [weights[:size]],
            "weights.no_trigger": [weights[size : 2 * size]],
            "weights.action_bias": [weights[2 * size :]],
        }
    extra: dict[str, th.Tensor] = {}
    if isinstance(agent, DDQNAgent):  # and its prioritised subclass
        networks: dict[str, th.nn.Module] = {"q_net": agent.model.q_net}  # type: ignore[attr-defined]
    elif isinstance(agent, SB3Agent):  # PPO and recurrent PPO
        networks = {"policy": agent.model.policy}
    elif isinstance(agent, RecurrentDDQN):
        networks = {"q_net": agent.q_net}
    elif isinstance(agent, ImitationAgent):
        networks = {"policy": agent.network}
    elif isinstance(agent, DiscreteSAC):
        networks = {"actor": agent.actor, "critics": agent.critics}
        extra = {"log_alpha": agent.log_alpha}
    else:
        raise TypeError(f"{type(agent).__name__}: which parameters does it learn?")
    layers: dict[str, list[np.ndarray]] = {}
    for network_name, network in networks.items():
        for name, tensor in network.named_parameters():
            layer = f"{network_name}.{name.rsplit('.', 1)[0]}" if "." in name else network_name
            layers.setdefault(layer, []).append(tensor.detach().numpy().copy())
    for name, value in extra.items():
        layers[name] = [value.detach().numpy().copy()]
    return layers


@pytest.mark.parametrize("name", sorted(TINY_HYPERPARAMETERS))
def test_learn_changes_every_learned_layer_and_keeps_it_finite(name: str) -> None:
    th.manual_seed(0)
    np.random.seed(0)
    agent = build_agent(name, _context(name, seed=0))
    before = _learned_layers(agent)
    assert before, "nothing to learn"
    agent.learn(TRAIN_STEPS, lambda report: True)
    after = _learned_layers(agent)
    assert after.keys() == before.keys()
    unchanged = [
        layer
        for layer in before
        if all(
            np.array_equal(old, new) for old, new in zip(before[layer], after[layer], strict=True)
        )
    ]
    assert not unchanged, f"{name}: learn() left these untouched: {unchanged}"
    not_finite = [
        layer for layer, tensors in after.items() if not all(np.isfinite(t).all() for t in tensors)
    ]
    assert not not_finite, f"{name}: non-finite parameters after learn(): {not_finite}"

"""LSTD-Q on hand-built batches; discrete SAC's targets and temperature on crafted networks."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch as th

from tests.agents.standin_env import StandInTriggerEnv
from worker.agents.base import AgentContext
from worker.agents.discrete_sac import DiscreteSAC
from worker.agents.lstdq import greedy_actions, lstdq_features, lstdq_solve
from worker.config.algorithms import validate_hyperparameters


def test_features_follow_the_paper_layout() -> None:
    phi = lstdq_features(np.array([[2.0, 3.0], [5.0, 7.0]]), np.array([1, 0]))
    # [s * 1{a=1}, s * 1{a=0}, one_hot(a)]
    np.testing.assert_array_equal(phi, [[2, 3, 0, 0, 0, 1], [0, 0, 5, 7, 1, 0]])


def test_terminal_batch_solves_to_minimum_norm_regression() -> None:
    observations = np.array([[2.0], [1.0]])
    weights = lstdq_solve(
        observations,
        np.array([1, 0]),
        np.array([3.0, -1.0]),
        observations,
        np.array([1.0, 1.0]),
        np.zeros(4),
        gamma=0.9,
        ridge=1e-9,
    )
    # Q(2, 1) = 2 w0 + w3 = 3 and Q(1, 0) = w1 + w2 = -1 with the smallest ||w||
    np.testing.assert_allclose(weights, [6 / 5, -1 / 2, -1 / 2, 3 / 5], atol=1e-6)


def test_self_loop_solves_to_the_discounted_value() -> None:
    observation = np.array([[1.0]])
    previous = np.array([0.0, 0.0, 0.0, 1.0])  # greedy next action: trigger
    assert greedy_actions(previous, observation).tolist() == [1]
    weights = lstdq_solve(
        observation,
        np.array([1]),
        np.array([-1.0]),
        observation,
        np.array([0.0]),
        previous,
        gamma=0.9,
        ridge=1e-9,
    )
    q_trigger = lstdq_features(observation, np.array([1])) @ weights
    assert q_trigger[0] == pytest.approx(-1.0 / (1.0 - 0.9), rel=1e-6)  # Q = r + gamma Q


def _set_constant_output(network: th.nn.Module, values: list[float]) -> None:
    layers = [m for m in network.modules() if isinstance(m, th.nn.Linear)]
    with th.no_grad():
        for layer in layers:
            layer.weight.zero_()
            layer.bias.zero_()
        layers[-1].bias.copy_(th.tensor(values))


def _sac(**overrides: object) -> DiscreteSAC:
    hp = validate_hyperparameters("sac", {"hidden_sizes": [4], "gamma": 0.5, **overrides})
    return DiscreteSAC(AgentContext(StandInTriggerEnv(), hp, 0, 20))


def test_target_entropy_defaults_to_seventy_percent_of_log_two() -> None:
    assert _sac().target_entropy == pytest.approx(0.7 * math.log(2))
    assert _sac(target_entropy_ratio=0.98).target_entropy == pytest.approx(0.98 * math.log(2))


def test_critic_targets_are_expectations_over_the_next_policy() -> None:
    agent = _sac()
    _set_constant_output(agent.actor, [0.0, math.log(3.0)])  # pi = (0.25, 0.75)
    _set_constant_output(agent.critic_targets[0], [1.0, 2.0])
    _set_constant_output(agent.critic_targets[1], [0.5, 3.0])  # min = (0.5, 2.0)
    rewards = th.tensor([[1.0], [1.0]])
    next_obs = th.zeros(2, 12)
    dones = th.tensor([[0.0], [1.0]])
    targets = agent.critic_targets_for(rewards, next_obs, dones)
    soft_value = 0.25 * (0.5 - math.log(0.25)) + 0.75 * (2.0 - math.log(0.75))  # alpha = 1
    assert targets.reshape(-1).tolist() == pytest.approx([1.0 + 0.5 * soft_value, 1.0])


def test_temperature_rises_when_the_policy_is_too_certain() -> None:
    agent = _sac()
    _set_constant_output(agent.actor, [0.0, 5.0])  # entropy ~0.04, far below 0.7 log 2
    batch = (
        th.zeros(8, 12),
        th.zeros(8, 1, dtype=th.long),
        th.zeros(8, 1),
        th.zeros(8, 12),
        th.zeros(8, 1),
    )
    before = agent.alpha
    stats = agent.update(batch)
    assert stats["entropy"] < agent.target_entropy
    assert agent.alpha > before

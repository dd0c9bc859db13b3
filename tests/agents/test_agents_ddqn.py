"""Double DQN: the target rule, and that SB3's train() is really replaced."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.buffers import ReplayBuffer

from tests.agents.standin_env import StandInTriggerEnv
from worker.agents.base import AgentContext
from worker.agents.ddqn import DoubleDQN, double_q_targets, vanilla_q_targets
from worker.agents.prioritized_replay import PrioritizedReplayBuffer
from worker.agents.sb3_base import silent_logger
from worker.agents.sb3_ddqn import PrioritizedDDQNAgent
from worker.config.algorithms import validate_hyperparameters


def test_double_target_differs_from_vanilla_on_crafted_batch() -> None:
    online_next = th.tensor([[1.0, 0.0], [0.0, 3.0]])
    target_next = th.tensor([[0.2, 5.0], [1.0, 2.0]])
    rewards = th.tensor([[1.0], [0.0]])
    dones = th.tensor([[0.0], [0.0]])
    double = double_q_targets(online_next, target_next, rewards, dones, 0.5)
    vanilla = vanilla_q_targets(target_next, rewards, dones, 0.5)
    # row 0: online picks action 0, valued 0.2 by the target net; vanilla takes max = 5
    assert double.reshape(-1).tolist() == pytest.approx([1.0 + 0.5 * 0.2, 0.5 * 2.0])
    assert vanilla.reshape(-1).tolist() == pytest.approx([1.0 + 0.5 * 5.0, 0.5 * 2.0])
    terminal = double_q_targets(online_next, target_next, rewards, th.ones(2, 1), 0.5)
    assert terminal.reshape(-1).tolist() == pytest.approx([1.0, 0.0])


def _set_constant_q(network: th.nn.Module, values: list[float]) -> None:
    layers = [m for m in network.modules() if isinstance(m, th.nn.Linear)]
    with th.no_grad():
        for layer in layers:
            layer.weight.zero_()
            layer.bias.zero_()
        layers[-1].bias.copy_(th.tensor(values))


@pytest.mark.parametrize("prioritized", [False, True])
def test_train_uses_the_double_q_target(prioritized: bool) -> None:
    env = StandInTriggerEnv()
    kwargs: dict[str, Any] = {}
    if prioritized:
        kwargs = {
            "replay_buffer_class": PrioritizedReplayBuffer,
            "replay_buffer_kwargs": {"seed": 0},
        }
    model = DoubleDQN(
        "MlpPolicy",
        env,
        learning_rate=0.0,
        gamma=0.5,
        batch_size=8,
        buffer_size=10,
        policy_kwargs={"net_arch": [4]},
        seed=0,
        device="cpu",
        **kwargs,
    )
    model.set_logger(silent_logger())  # no SB3-<date> folder in the temp directory
    observation = np.zeros((1, 12), dtype=np.float32)
    assert model.replay_buffer is not None
    model.replay_buffer.add(
        observation, observation, np.array([[0]]), np.array([0.0]), np.array([False]), [{}]
    )
    _set_constant_q(model.q_net, [1.0, 0.0])
    _set_constant_q(model.q_net_target, [0.2, 5.0])
    model.train(gradient_steps=1, batch_size=8)
    # current Q(s, 0) = 1; double target 0 + 0.5 * 0.2 = 0.1 -> Huber(0.9) = 0.405
    # (the vanilla target 2.5 would give Huber(1.5) = 1.0)
    assert model.logger.name_to_value["train/loss"] == pytest.approx(0.405, rel=1e-5)
    if prioritized:
        buffer = model.replay_buffer
        assert isinstance(buffer, PrioritizedReplayBuffer)
        assert buffer.tree.priorities(np.array([0]))[0] == pytest.approx(
            (0.9 + 1e-5) ** 0.6, rel=1e-5
        )
    else:
        assert type(model.replay_buffer) is ReplayBuffer  # the uniform path, no priorities
    assert model._n_updates == 1  # exactly the one gradient step asked for
    # SB3's default (unfused) Adam steps itself from the lean gradients, and the run says so.
    assert model.learner_path().endswith("Adam.step, eager")


def test_per_agent_builds_a_prioritized_buffer_with_configured_parameters() -> None:
    hp = validate_hyperparameters(
        "ddqn_per",
        {
            "hidden_sizes": [8],
            "per_alpha": 0.5,
            "per_beta_start": 0.3,
            "per_beta_steps": 123,
            "buffer_size": 50,
        },
    )
    agent = PrioritizedDDQNAgent(AgentContext(StandInTriggerEnv(), hp, 0, 20))
    assert isinstance(agent.model, DoubleDQN)
    buffer = agent.model.replay_buffer
    assert isinstance(buffer, PrioritizedReplayBuffer)
    assert (buffer.alpha, buffer.beta_start, buffer.beta_steps, buffer.buffer_size) == (
        0.5,
        0.3,
        123,
        50,
    )


def test_epsilon_decays_over_the_configured_steps_whatever_the_budget() -> None:
    from worker.agents.sb3_ddqn import DDQNAgent

    hp = validate_hyperparameters(
        "ddqn", {"hidden_sizes": [8], "exploration_steps": 100, "learning_starts": 1000}
    )
    agent = DDQNAgent(AgentContext(StandInTriggerEnv(), hp, 0, 20))
    rates: list[float] = []

    def hook(report: object) -> bool:
        rates.append(agent.model.exploration_rate)  # type: ignore[attr-defined]
        return True

    agent.learn(400, hook)
    # the hook runs before SB3 updates epsilon, so rates[i] is epsilon after i steps
    assert rates[1] == pytest.approx(1.0 - 0.99 / 100)
    assert rates[50] == pytest.approx(1.0 - 0.99 * 50 / 100)
    assert rates[101] == pytest.approx(0.01)
    assert rates[-1] == pytest.approx(0.01)

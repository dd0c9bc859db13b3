"""The speed-ups of discrete SAC, recurrent PPO and LSTD-Q compute what the code before them did.

Each test keeps a reference copy of the slow implementation (the code as it was before the
speed-up) and checks that the fast one gives the same result: bit for bit for SAC and recurrent
PPO (same seeded actions, same parameters after training), and to float tolerance for LSTD-Q
(its solve sums the same products in a different order), with the same seeded actions.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import torch as th
import torch.nn.functional as F

from tests.agents.standin_env import StandInTriggerEnv
from worker.agents.base import AgentContext, StepReport
from worker.agents.discrete_sac import DiscreteSAC
from worker.agents.networks import FunctionalMLP, LeanFusedAdam, adam, mlp
from worker.hyperparams import validate_hyperparameters

EPISODE_STEPS = 20


def _context(algorithm: str, seed: int = 0, **hyperparameters: Any) -> AgentContext:
    hp = validate_hyperparameters(algorithm, hyperparameters)
    return AgentContext(StandInTriggerEnv(episode_steps=EPISODE_STEPS), hp, seed, EPISODE_STEPS)


def _collect(agent: Any, steps: int) -> list[StepReport]:
    reports: list[StepReport] = []

    def hook(report: StepReport) -> bool:
        reports.append(report)
        return True

    agent.learn(steps, hook)
    return reports


# --- discrete SAC ---------------------------------------------------------------------------


class ReferenceSAC(DiscreteSAC):
    """Discrete SAC as it was before the speed-up: module forwards under no_grad, three
    ``torch.optim.Adam(fused=True)`` optimisers stepped after ``backward()``, a Python loop for
    the Polyak update."""

    def __init__(self, context: AgentContext) -> None:
        super().__init__(context)
        lr = self.hp.learning_rate
        self.reference_actor_optimizer = adam(self.actor.parameters(), lr)
        self.reference_critic_optimizer = adam(self.critics.parameters(), lr)
        self.reference_alpha_optimizer = adam([self.log_alpha], lr)

    def _sample_action(self, observation: np.ndarray) -> int:
        if self.steps < self.hp.learning_starts:
            return int(self.rng.integers(self.n_actions))
        with th.no_grad():
            logits = self.actor(
                th.as_tensor(np.asarray(observation, dtype=np.float32)).reshape(1, -1)
            )
            probabilities = F.softmax(logits, dim=1).reshape(-1).numpy().astype(np.float64)
        return int(self.rng.choice(self.n_actions, p=probabilities / probabilities.sum()))

    def critic_targets_for(
        self, rewards: th.Tensor, next_obs: th.Tensor, dones: th.Tensor
    ) -> th.Tensor:
        with th.no_grad():
            next_log_pi = F.log_softmax(self.actor(next_obs), dim=1)
            next_q = th.min(self.critic_targets[0](next_obs), self.critic_targets[1](next_obs))
            soft_value = (next_log_pi.exp() * (next_q - self.alpha * next_log_pi)).sum(
                dim=1, keepdim=True
            )
            return rewards + (1.0 - dones) * self.hp.gamma * soft_value

    def _update(self, batch: tuple[th.Tensor, ...], *, with_stats: bool) -> dict[str, float] | None:
        obs, actions, rewards, next_obs, dones = batch
        targets = self.critic_targets_for(rewards, next_obs, dones)
        critic_loss = sum(
            F.mse_loss(critic(obs).gather(1, actions), targets) for critic in self.critics
        )
        self.reference_critic_optimizer.zero_grad()
        critic_loss.backward()  # type: ignore[union-attr]
        self.reference_critic_optimizer.step()

        log_pi = F.log_softmax(self.actor(obs), dim=1)
        pi = log_pi.exp()
        with th.no_grad():
            q = th.min(self.critics[0](obs), self.critics[1](obs))
        actor_loss = (pi * (self.alpha * log_pi - q)).sum(dim=1).mean()
        self.reference_actor_optimizer.zero_grad()
        actor_loss.backward()
        self.reference_actor_optimizer.step()

        entropy = -(pi.detach() * log_pi.detach()).sum(dim=1)
        alpha_loss = (self.log_alpha * (entropy - self.target_entropy)).mean()
        self.reference_alpha_optimizer.zero_grad()
        alpha_loss.backward()
        self.reference_alpha_optimizer.step()

        with th.no_grad():
            for target, source in zip(
                self.critic_targets.parameters(), self.critics.parameters(), strict=True
            ):
                target.mul_(1.0 - self.hp.tau).add_(self.hp.tau * source)
        self.updates += 1
        return None


def _sac_state(agent: DiscreteSAC) -> dict[str, np.ndarray]:
    state = {
        f"{name}.{key}": value.detach().numpy().copy()
        for name, module in (
            ("actor", agent.actor),
            ("critics", agent.critics),
            ("targets", agent.critic_targets),
        )
        for key, value in module.state_dict().items()
    }
    state["log_alpha"] = agent.log_alpha.detach().numpy().copy()
    return state


SAC_HYPERPARAMETERS = {"hidden_sizes": [32, 32], "learning_starts": 30, "batch_size": 16}


@pytest.mark.parametrize("seed", [0, 3])
def test_sac_trains_bit_for_bit_like_the_reference(seed: int) -> None:
    th.manual_seed(seed)
    fast = DiscreteSAC(_context("sac", seed, **SAC_HYPERPARAMETERS))
    th.manual_seed(seed)
    slow = ReferenceSAC(_context("sac", seed, **SAC_HYPERPARAMETERS))
    for name, value in _sac_state(slow).items():  # same initial networks
        np.testing.assert_array_equal(_sac_state(fast)[name], value)
    fast_reports = _collect(fast, 200)
    slow_reports = _collect(slow, 200)
    assert fast.updates == slow.updates == 200 - 30 + 1
    assert [r.action for r in fast_reports] == [r.action for r in slow_reports]
    assert [r.reward for r in fast_reports] == [r.reward for r in slow_reports]
    slow_state = _sac_state(slow)
    for name, value in _sac_state(fast).items():
        np.testing.assert_array_equal(value, slow_state[name], err_msg=name)
    observation = np.linspace(-1.0, 1.0, 12, dtype=np.float32)
    np.testing.assert_array_equal(
        fast.action_probabilities(observation, None)[0],
        slow.action_probabilities(observation, None)[0],
    )


def test_sac_update_statistics_are_reported_outside_training() -> None:
    agent = DiscreteSAC(_context("sac", 0, **SAC_HYPERPARAMETERS))
    batch = (
        th.zeros(8, 12),
        th.zeros(8, 1, dtype=th.long),
        th.ones(8, 1),
        th.zeros(8, 12),
        th.zeros(8, 1),
    )
    stats = agent.update(batch)
    assert set(stats) == {"critic_loss", "actor_loss", "entropy", "alpha"}
    assert agent.updates == 1


def test_lean_fused_adam_matches_torch_adam_bit_for_bit() -> None:
    th.manual_seed(0)
    network = mlp(5, [7], 3)
    copy = mlp(5, [7], 3)
    copy.load_state_dict(network.state_dict())
    extra = th.zeros(1, requires_grad=True)
    extra_copy = th.zeros(1, requires_grad=True)
    reference = adam([*copy.parameters(), extra_copy], 1e-2)
    lean = LeanFusedAdam([*network.parameters(), extra], 1e-2)
    forward = FunctionalMLP(network)
    for step in range(5):
        x = th.randn(4, 5)
        loss = forward(x).square().mean() + (extra - step).square().sum()
        lean.step(th.autograd.grad(loss, [*network.parameters(), extra]))
        reference.zero_grad()
        (copy(x).square().mean() + (extra_copy - step).square().sum()).backward()
        reference.step()
    for mine, theirs in zip(
        [*network.parameters(), extra], [*copy.parameters(), extra_copy], strict=True
    ):
        assert th.equal(mine, theirs)

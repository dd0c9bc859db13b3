"""Double DQN (van Hasselt et al. 2016) on top of stable-baselines3's DQN.

Only the TD target changes: the next action is the online network's argmax and its value comes
from the target network, y = r + gamma * Q_target(s', argmax_a Q_online(s', a)). With a
``PrioritizedReplayBuffer`` the per-sample Huber losses are weighted by the importance weights and
the buffer receives the new |TD errors|.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
import torch.nn.functional as F
from stable_baselines3 import DQN
from stable_baselines3.common.buffers import ReplayBuffer

from worker.agents.prioritized_replay import PrioritizedReplayBuffer


def double_q_targets(
    online_next_q: th.Tensor,
    target_next_q: th.Tensor,
    rewards: th.Tensor,
    dones: th.Tensor,
    discounts: th.Tensor | float,
) -> th.Tensor:
    """Double-DQN targets, shape (batch, 1), from next-state Q-values of both networks."""
    next_actions = online_next_q.argmax(dim=1, keepdim=True)
    next_values = th.gather(target_next_q, dim=1, index=next_actions)
    return rewards + (1.0 - dones) * discounts * next_values


def vanilla_q_targets(
    target_next_q: th.Tensor, rewards: th.Tensor, dones: th.Tensor, discounts: th.Tensor | float
) -> th.Tensor:
    """DQN targets (max over the target network), for comparison in tests."""
    next_values = target_next_q.max(dim=1, keepdim=True).values
    return rewards + (1.0 - dones) * discounts * next_values


class DoubleDQN(DQN):
    """SB3 DQN whose ``train`` uses the double-Q target (and PER when the buffer is prioritised).

    The replay stores the executed action where the guard forced a solve (``info["a"]`` when
    ``info["guard_forced"]``), not the action the policy chose.
    """

    def _store_transition(
        self,
        replay_buffer: ReplayBuffer,
        buffer_action: np.ndarray,
        new_obs: np.ndarray | dict[str, np.ndarray],
        reward: np.ndarray,
        dones: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        if any(info.get("guard_forced") for info in infos):
            buffer_action = np.array(buffer_action, copy=True)
            for index, info in enumerate(infos):
                if info.get("guard_forced"):
                    buffer_action[index] = info["a"]
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        prioritized = isinstance(self.replay_buffer, PrioritizedReplayBuffer)
        losses = []
        for _ in range(gradient_steps):
            batch = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[union-attr]
            discounts = batch.discounts if batch.discounts is not None else self.gamma
            with th.no_grad():
                targets = double_q_targets(
                    self.q_net(batch.next_observations),
                    self.q_net_target(batch.next_observations),
                    batch.rewards,
                    batch.dones,
                    discounts,
                )
            current = th.gather(self.q_net(batch.observations), dim=1, index=batch.actions.long())
            per_sample = F.smooth_l1_loss(current, targets, reduction="none")
            if prioritized:
                loss = (batch.weights * per_sample).mean()  # type: ignore[union-attr]
                td_errors = (targets - current).detach().cpu().numpy().reshape(-1)
                self.replay_buffer.update_priorities(batch.indices, td_errors)  # type: ignore[union-attr]
            else:
                loss = per_sample.mean()
            losses.append(loss.item())
            self.policy.optimizer.zero_grad()
            loss.backward()
            th.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
            self.policy.optimizer.step()
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/loss", float(np.mean(losses)))

"""Prioritized experience replay (Schaul et al. 2016) as an SB3 ``ReplayBuffer``.

Sampling probability P(i) = p_i^alpha / sum_k p_k^alpha from a vectorised sum tree; importance
weights w_i = (N P(i))^-beta divided by the largest weight of the batch (so w <= 1), with beta
annealed linearly from ``beta_start`` to 1 over ``beta_steps`` added transitions; new transitions
enter at the largest priority seen so far; learners report |TD error| and the stored priority is
|TD error| + eps. Time-limit truncation stays non-terminal exactly as in SB3's buffer (it reuses
SB3's storage and ``_get_samples``).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples

from worker.agents.sum_tree import SumTree


class PrioritizedReplayBufferSamples(NamedTuple):
    observations: th.Tensor
    actions: th.Tensor
    next_observations: th.Tensor
    dones: th.Tensor
    rewards: th.Tensor
    discounts: th.Tensor | None
    weights: th.Tensor  # (batch, 1) importance weights, max 1
    indices: np.ndarray  # buffer positions, for update_priorities


class PrioritizedReplayBuffer(ReplayBuffer):
    """SB3 replay buffer with proportional prioritisation (single environment)."""

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        *,
        alpha: float = 0.6,
        beta_start: float = 0.4,
        beta_steps: int = 30_000,
        priority_eps: float = 1e-5,
        seed: int | None = None,
    ) -> None:
        if n_envs != 1:
            raise ValueError("PrioritizedReplayBuffer supports one environment")
        super().__init__(
            buffer_size,
            observation_space,
            action_space,
            device=device,
            n_envs=n_envs,
            optimize_memory_usage=optimize_memory_usage,
            handle_timeout_termination=handle_timeout_termination,
        )
        self.alpha = alpha
        self.beta_start = beta_start
        self.beta_steps = beta_steps
        self.priority_eps = priority_eps
        self.tree = SumTree(self.buffer_size)
        self.max_priority = 1.0  # raw priority (before ^alpha) given to new transitions
        self.added = 0
        self.rng = np.random.default_rng(seed)

    @property
    def beta(self) -> float:
        fraction = min(1.0, self.added / self.beta_steps)
        return self.beta_start + fraction * (1.0 - self.beta_start)

    def add(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        position = self.pos
        super().add(obs, next_obs, action, reward, done, infos)
        self.tree.update(np.array([position]), np.array([self.max_priority**self.alpha]))
        self.added += 1

    def size(self) -> int:
        return self.buffer_size if self.full else self.pos

    def sample(  # type: ignore[override]
        self, batch_size: int, env: Any = None
    ) -> PrioritizedReplayBufferSamples:
        if self.optimize_memory_usage:
            raise ValueError("optimize_memory_usage is not supported with prioritisation")
        indices = self.tree.sample(batch_size, self.rng)
        probabilities = self.tree.priorities(indices) / self.tree.total
        weights = (self.size() * probabilities) ** (-self.beta)
        weights /= weights.max()
        base: ReplayBufferSamples = self._get_samples(indices, env=env)
        return PrioritizedReplayBufferSamples(
            observations=base.observations,
            actions=base.actions,
            next_observations=base.next_observations,
            dones=base.dones,
            rewards=base.rewards,
            discounts=base.discounts,
            weights=self.to_torch(weights.astype(np.float32).reshape(-1, 1)),
            indices=indices,
        )

    def update_priorities(self, indices: np.ndarray, td_errors: np.ndarray) -> None:
        priorities = np.abs(np.asarray(td_errors, dtype=np.float64).reshape(-1)) + self.priority_eps
        self.max_priority = max(self.max_priority, float(priorities.max()))
        self.tree.update(indices, priorities**self.alpha)

"""Episode storage and R2D2-style sequence sampling for recurrent Q-learning.

Whole episodes are stored in a ring of episode slots, together with the LSTM state the acting
network had before each step (R2D2's "stored state"). A sample is a start step t; its window
begins ``burn_in`` steps earlier (at the episode start if t is closer to it than that), starts
from the stored state of the window's first step (zero at an episode start, exactly as acting),
and contributes loss only on steps t .. t + sequence_length - 1 within the episode. The burn-in
steps only warm the hidden state up for the current network parameters.

Uniform replay and prioritised replay share the sum tree: uniform gives every stored start step
priority 1; prioritised gives each start step priority (R2D2's mix of max and mean |TD error|
over its sequence + eps)^alpha, with importance weights as in ``PrioritizedReplayBuffer``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from worker.agents.sum_tree import SumTree

R2D2_PRIORITY_ETA = (
    0.9  # sequence priority = eta * max|td| + (1 - eta) * mean|td| (Kapturowski 2019)
)


@dataclass(frozen=True)
class SequenceBatch:
    observations: (
        np.ndarray
    )  # (batch, window + 1, obs); index j+1 is the next observation of step j
    actions: np.ndarray  # (batch, window) int64
    rewards: np.ndarray  # (batch, window) float32
    terminated: np.ndarray  # (batch, window) float32, 1 = no bootstrap
    loss_mask: np.ndarray  # (batch, window) float32, 1 on the trained steps
    initial_h: np.ndarray  # (batch, lstm) stored state before the window's first step
    initial_c: np.ndarray
    weights: np.ndarray  # (batch,) importance weights (all 1 for uniform replay)
    slots: np.ndarray  # (batch,) start-step slots, for update_priorities
    window_starts: np.ndarray  # (batch,) step index of the window's first step in its episode
    train_starts: np.ndarray  # (batch,) step index t of the first trained step


class SequenceReplay:
    def __init__(
        self,
        capacity_steps: int,
        max_episode_steps: int,
        observation_size: int,
        lstm_hidden_size: int,
        burn_in: int,
        sequence_length: int,
        rng: np.random.Generator,
        *,
        prioritized: bool = False,
        alpha: float = 0.6,
        beta_start: float = 0.4,
        beta_steps: int = 30_000,
        priority_eps: float = 1e-5,
    ) -> None:
        self.max_episode_steps = max_episode_steps
        self.episode_slots = max(2, capacity_steps // max_episode_steps)
        self.burn_in = burn_in
        self.sequence_length = sequence_length
        self.window = burn_in + sequence_length
        self.rng = rng
        self.prioritized = prioritized
        self.alpha = alpha
        self.beta_start = beta_start
        self.beta_steps = beta_steps
        self.priority_eps = priority_eps
        e, t = self.episode_slots, max_episode_steps
        self.observations = np.zeros((e, t + 1, observation_size), dtype=np.float32)
        self.actions = np.zeros((e, t), dtype=np.int64)
        self.rewards = np.zeros((e, t), dtype=np.float32)
        self.terminated = np.zeros((e, t), dtype=np.float32)
        self.hidden_h = np.zeros((e, t, lstm_hidden_size), dtype=np.float32)
        self.hidden_c = np.zeros((e, t, lstm_hidden_size), dtype=np.float32)
        self.lengths = np.zeros(e, dtype=np.int64)
        self.tree = SumTree(e * t)
        self.current = -1  # episode slot being written
        self.max_priority = 1.0
        self.added = 0

    @property
    def beta(self) -> float:
        fraction = min(1.0, self.added / self.beta_steps)
        return self.beta_start + fraction * (1.0 - self.beta_start)

    def stored_steps(self) -> int:
        return int(self.lengths.sum())

    def start_episode(self, observation: np.ndarray) -> None:
        self.current = (self.current + 1) % self.episode_slots
        row = self.current * self.max_episode_steps
        self.tree.update(
            np.arange(row, row + self.max_episode_steps), np.zeros(self.max_episode_steps)
        )
        self.lengths[self.current] = 0
        self.observations[self.current, 0] = observation

    def add(
        self,
        hidden_h: np.ndarray,
        hidden_c: np.ndarray,
        action: int,
        reward: float,
        next_observation: np.ndarray,
        terminated: bool,
    ) -> None:
        """Append one step to the current episode; ``hidden_*`` is the state before the step."""
        e, t = self.current, int(self.lengths[self.current])
        if e < 0:
            raise RuntimeError("start_episode must be called before add")
        if t >= self.max_episode_steps:
            raise RuntimeError(f"episode longer than max_episode_steps={self.max_episode_steps}")
        self.hidden_h[e, t] = hidden_h
        self.hidden_c[e, t] = hidden_c
        self.actions[e, t] = action
        self.rewards[e, t] = reward
        self.terminated[e, t] = float(terminated)
        self.observations[e, t + 1] = next_observation
        self.lengths[e] = t + 1
        priority = self.max_priority**self.alpha if self.prioritized else 1.0
        self.tree.update(np.array([e * self.max_episode_steps + t]), np.array([priority]))
        self.added += 1

    def sample(self, batch_size: int) -> SequenceBatch:
        slots = self.tree.sample(batch_size, self.rng)
        episodes = slots // self.max_episode_steps
        train_starts = slots % self.max_episode_steps
        window_starts = np.maximum(0, train_starts - self.burn_in)
        offsets = np.arange(self.window)
        steps = window_starts[:, None] + offsets[None, :]  # (batch, window)
        in_episode = steps < self.lengths[episodes][:, None]
        clipped = np.minimum(steps, self.max_episode_steps - 1)
        observation_steps = np.minimum(
            window_starts[:, None] + np.arange(self.window + 1)[None, :], self.max_episode_steps
        )
        trained = (steps >= train_starts[:, None]) & (
            steps < train_starts[:, None] + self.sequence_length
        )
        if self.prioritized:
            probabilities = self.tree.priorities(slots) / self.tree.total
            weights = (self.stored_steps() * probabilities) ** (-self.beta)
            weights = weights / weights.max()
        else:
            weights = np.ones(batch_size)
        rows = episodes[:, None]
        return SequenceBatch(
            observations=self.observations[rows, observation_steps],
            actions=np.where(in_episode, self.actions[rows, clipped], 0),
            rewards=np.where(in_episode, self.rewards[rows, clipped], 0.0).astype(np.float32),
            terminated=np.where(in_episode, self.terminated[rows, clipped], 1.0).astype(np.float32),
            loss_mask=(in_episode & trained).astype(np.float32),
            initial_h=self.hidden_h[episodes, window_starts],
            initial_c=self.hidden_c[episodes, window_starts],
            weights=weights.astype(np.float32),
            slots=slots,
            window_starts=window_starts,
            train_starts=train_starts,
        )

    def update_priorities(
        self, slots: np.ndarray, abs_td: np.ndarray, loss_mask: np.ndarray
    ) -> None:
        """Set each sampled sequence's priority from its trained steps' |TD errors|."""
        if not self.prioritized:
            return
        counts = np.maximum(loss_mask.sum(axis=1), 1.0)
        masked = abs_td * loss_mask
        mixed = (
            R2D2_PRIORITY_ETA * masked.max(axis=1)
            + (1 - R2D2_PRIORITY_ETA) * masked.sum(axis=1) / counts
        )
        priorities = mixed + self.priority_eps
        self.max_priority = max(self.max_priority, float(priorities.max()))
        self.tree.update(slots, priorities**self.alpha)

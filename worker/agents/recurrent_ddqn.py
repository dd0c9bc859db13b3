"""Recurrent Double DQN (``ddqn_lstm``, ``ddqn_lstm_per``) with R2D2-style sequence replay.

Acting carries the LSTM state through an episode and resets it to zero at every episode start;
the replay stores that state with every step and trains on windows that start from the stored
state (zero at episode starts), so training unrolls the network the way acting does. (The
reference code trained on single transitions with zero state while acting with carried state.)
Gradients flow through the whole window by BPTT; the burn-in steps carry no loss.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch as th
import torch.nn.functional as F

from worker.agents.base import (
    Agent,
    AgentContext,
    EpisodeDriver,
    StepHook,
    Transition,
    linear_schedule,
)
from worker.agents.networks import (
    FunctionalRecurrentQ,
    LeanFusedAdam,
    LSTMState,
    RecurrentQNetwork,
    adam,
    clip_grad_norm_,
)
from worker.agents.normalization import load_normalizer
from worker.agents.sequence_replay import SequenceBatch, SequenceReplay

MAX_GRAD_NORM = 10.0  # as SB3's DQN


class RecurrentDDQN(Agent):
    def __init__(self, context: AgentContext, *, prioritized: bool) -> None:
        self.algorithm = "ddqn_lstm_per" if prioritized else "ddqn_lstm"
        self.env = context.env
        self.hp = context.hyperparameters
        self.seed = context.seed
        self.prioritized = prioritized
        th.manual_seed(self.seed)
        self.rng = np.random.default_rng(self.seed)
        observation_size = context.observation_size
        n_actions = context.n_actions
        self.n_actions = n_actions

        def build() -> RecurrentQNetwork:
            return RecurrentQNetwork(
                observation_size, self.hp.hidden_sizes, self.hp.lstm_hidden_size, n_actions
            )

        self.q_net = build()
        self.q_target = build()
        self.q_target.load_state_dict(self.q_net.state_dict())
        self.q_target.requires_grad_(False)
        self.optimizer = adam(self.q_net.parameters(), self.hp.learning_rate)
        # The lean update: functional forwards, gradients from torch.autograd.grad, the fused
        # Adam kernel on the optimiser's own state (bit for bit the module calls, backward and
        # optimiser step; tests/agents/test_agents_speedups.py).
        self._online = FunctionalRecurrentQ(self.q_net)
        self._target = FunctionalRecurrentQ(self.q_target)
        self._parameters: list[th.Tensor] = list(self.q_net.parameters())
        self._lean_optimizer = LeanFusedAdam.sharing_state_of(self.optimizer)
        self.max_episode_steps = context.episode_steps
        per = {}
        if prioritized:
            per = dict(
                alpha=self.hp.per_alpha,
                beta_start=self.hp.per_beta_start,
                beta_steps=self.hp.per_beta_steps,
                priority_eps=self.hp.per_eps,
            )
        self.replay = SequenceReplay(
            self.hp.buffer_size,
            self.max_episode_steps,
            observation_size,
            self.hp.lstm_hidden_size,
            self.hp.burn_in,
            self.hp.sequence_length,
            self.rng,
            prioritized=prioritized,
            **per,
        )
        self.steps = 0
        self.updates = 0
        self.normalizer = context.observation_normalizer()
        self._acting_state: LSTMState | None = None
        self._pending_state: LSTMState | None = None

    # --- acting -------------------------------------------------------------------------

    def learner_path(self) -> str:
        return "lean update (functional forwards, autograd.grad, fused Adam kernel), eager"

    def initial_state(self) -> LSTMState:
        return self.q_net.zero_state(1)

    def _q_values(self, observation: np.ndarray, state: LSTMState) -> tuple[np.ndarray, LSTMState]:
        with th.inference_mode():
            obs = th.as_tensor(np.asarray(observation, dtype=np.float32)).reshape(1, 1, -1)
            q, new_state = self._online(obs, state)
        return q.reshape(-1).numpy(), new_state

    def predict(self, observation: np.ndarray, state: Any) -> tuple[int, Any]:
        if state is None:
            state = self.initial_state()
        q, new_state = self._q_values(observation, state)
        return int(np.argmax(q)), new_state

    def exploration_rate(self) -> float:
        return linear_schedule(
            self.hp.exploration_initial_eps,
            self.hp.exploration_final_eps,
            self.hp.exploration_steps,
            self.steps,
        )

    def _choose_training_action(self, observation: np.ndarray) -> int:
        assert self._acting_state is not None
        self._pending_state = self._acting_state
        q, self._acting_state = self._q_values(observation, self._acting_state)
        if self.rng.random() < self.exploration_rate():
            return int(self.rng.integers(self.n_actions))
        return int(np.argmax(q))

    def _start_episode(self, observation: np.ndarray) -> None:
        self._acting_state = self.initial_state()
        self.replay.start_episode(np.asarray(observation, dtype=np.float32))

    # --- learning -----------------------------------------------------------------------

    def _record(self, transition: Transition) -> None:
        assert self._pending_state is not None
        h, c = self._pending_state
        self.replay.add(
            h.reshape(-1).numpy(),
            c.reshape(-1).numpy(),
            transition.action,
            transition.reward,
            transition.next_observation,
            transition.terminated,
        )
        self.steps += 1
        if self.steps >= self.hp.learning_starts and self.steps % self.hp.train_freq == 0:
            for _ in range(self.hp.gradient_steps):
                self.train_on_batch(self.replay.sample(self.hp.batch_size))
        if self.steps % self.hp.target_update_interval == 0:
            self.q_target.load_state_dict(self.q_net.state_dict())

    def sequence_loss(self, batch: SequenceBatch) -> tuple[th.Tensor, np.ndarray]:
        """Masked, importance-weighted Huber loss of the double-Q targets, and |TD| per step."""
        observations = th.as_tensor(batch.observations)
        state = (
            th.as_tensor(batch.initial_h).unsqueeze(0).contiguous(),
            th.as_tensor(batch.initial_c).unsqueeze(0).contiguous(),
        )
        q_all, _ = self._online(observations, state)  # (batch, window + 1, actions)
        with th.no_grad():
            target_all, _ = self._target(observations, state)
            next_actions = q_all[:, 1:].argmax(dim=2, keepdim=True)
            next_values = target_all[:, 1:].gather(2, next_actions).squeeze(2)
            rewards = th.as_tensor(batch.rewards)
            not_terminal = 1.0 - th.as_tensor(batch.terminated)
            targets = rewards + self.hp.gamma * not_terminal * next_values
        actions = th.as_tensor(batch.actions).unsqueeze(2)
        current = q_all[:, :-1].gather(2, actions).squeeze(2)
        mask = th.as_tensor(batch.loss_mask)
        weights = th.as_tensor(batch.weights).unsqueeze(1)
        per_step = F.smooth_l1_loss(current, targets, reduction="none") * mask * weights
        loss = per_step.sum() / mask.sum().clamp(min=1.0)
        abs_td = (targets - current).detach().abs().numpy()
        return loss, abs_td

    def train_on_batch(self, batch: SequenceBatch) -> float:
        loss, abs_td = self.sequence_loss(batch)
        gradients = th.autograd.grad(loss, self._parameters)
        clip_grad_norm_(gradients, MAX_GRAD_NORM)
        self._lean_optimizer.step(gradients)
        self.replay.update_priorities(batch.slots, abs_td, batch.loss_mask)
        self.updates += 1
        return float(loss.item())

    def learn(self, total_steps: int, on_step: StepHook) -> None:
        driver = EpisodeDriver(self.env, self.seed, self.normalizer)
        driver.run(
            total_steps,
            choose_action=self._choose_training_action,
            record=self._record,
            on_step=on_step,
            on_episode_start=self._start_episode,
        )

    # --- checkpoints --------------------------------------------------------------------

    def save(self, path: Path) -> None:
        saved: dict[str, Any] = {
            "algorithm": self.algorithm,
            "q_net": self.q_net.state_dict(),
            "steps": self.steps,
        }
        if self.normalizer is not None:
            saved["observation_normalizer"] = self.normalizer.state()
        th.save(saved, path)

    @classmethod
    def load(cls, path: Path, context: AgentContext) -> RecurrentDDQN:
        saved = th.load(path, map_location="cpu", weights_only=True)
        agent = cls(context, prioritized=saved["algorithm"] == "ddqn_lstm_per")
        agent.q_net.load_state_dict(saved["q_net"])
        agent.q_target.load_state_dict(saved["q_net"])
        agent.steps = int(saved["steps"])
        agent.normalizer = load_normalizer(saved.get("observation_normalizer"))
        return agent

"""Soft Actor-Critic for discrete actions (Christodoulou 2019), the paper's ``sac``.

With few actions every expectation over actions is computed exactly instead of sampled:
- critics: twin Q networks regress on r + gamma * sum_a' pi(a'|s') (min_i Q'_i(s', a') - alpha log pi(a'|s'));
- actor: minimises sum_a pi(a|s) (alpha log pi(a|s) - min_i Q_i(s, a));
- temperature: alpha is tuned so the policy entropy tracks a target entropy.

Target entropy = ``target_entropy_ratio`` * log|A|. Christodoulou's 0.98 * log|A| (the paper's
value) is nearly the maximum entropy: with two actions it asks for a policy of about 0.42/0.58
at every state, so the temperature grows until the policy stays almost uniform and the agent
keeps triggering at random; 0.7 * log 2 (about a 0.81/0.19 policy) leaves room to commit.

Replay uses SB3's ``ReplayBuffer`` (float observations, raw rewards, time-limit truncation not
terminal), not the reference code's uint8 states and clipped rewards.

Speed (same computation, bit for bit; ``tests/agents/test_agents_speedups.py``): forward passes
run as plain ``F.linear``/``F.relu`` calls on the networks' own tensors (``FunctionalMLP``),
acting runs under ``torch.inference_mode``, gradients come from ``torch.autograd.grad`` and go
straight into the fused Adam kernel (``LeanFusedAdam``: no ``.grad`` buffers, no zeroing, no
optimiser bookkeeping), the actor and temperature gradients come from one backward call (their
graphs are disjoint: the temperature loss only sees the detached entropy) and one Adam step,
alpha is read once per update, the Polyak update is three ``torch._foreach_*`` calls, and the
loss statistics are only computed when ``update`` is called from outside the training loop.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
import torch.nn.functional as F
from stable_baselines3.common.buffers import ReplayBuffer

from worker.agents.base import Agent, AgentContext, EpisodeDriver, StepHook, Transition
from worker.agents.networks import FunctionalMLP, LeanFusedAdam, mlp
from worker.agents.normalization import load_normalizer


class DiscreteSAC(Agent):
    algorithm = "sac"

    def __init__(self, context: AgentContext) -> None:
        self.env = context.env
        self.hp = hp = context.hyperparameters
        self.seed = context.seed
        th.manual_seed(self.seed)
        self.rng = np.random.default_rng(self.seed)
        size, n_actions = context.observation_size, context.n_actions
        self.n_actions = n_actions
        hidden = list(hp.hidden_sizes)
        self.actor = mlp(size, hidden, n_actions)
        self.critics = th.nn.ModuleList([mlp(size, hidden, n_actions) for _ in range(2)])
        self.critic_targets = th.nn.ModuleList([mlp(size, hidden, n_actions) for _ in range(2)])
        self.critic_targets.load_state_dict(self.critics.state_dict())
        self.critic_targets.requires_grad_(False)
        self.log_alpha = th.zeros(1, requires_grad=True)
        self.target_entropy = hp.target_entropy_ratio * math.log(n_actions)
        # Adam (fused kernel, default betas/eps) on the critics, and on the actor together with
        # log_alpha: both step once per update with the same learning rate, from gradients of
        # the same pre-step networks, so one kernel call does what two optimisers did.
        self._actor_parameters: list[th.Tensor] = list(self.actor.parameters())
        self._critic_parameters: list[th.Tensor] = list(self.critics.parameters())
        self._target_parameters: list[th.Tensor] = list(self.critic_targets.parameters())
        self.critic_optimizer = LeanFusedAdam(self._critic_parameters, hp.learning_rate)
        self.actor_alpha_optimizer = LeanFusedAdam(
            [*self._actor_parameters, self.log_alpha], hp.learning_rate
        )
        self._actor = FunctionalMLP(self.actor)
        self._critics = [FunctionalMLP(critic) for critic in self.critics]  # type: ignore[arg-type]
        self._targets = [FunctionalMLP(target) for target in self.critic_targets]  # type: ignore[arg-type]
        self.replay = ReplayBuffer(
            hp.buffer_size,
            self.env.observation_space,
            self.env.action_space,
            device="cpu",
            handle_timeout_termination=False,  # truncation is handled here: it is stored as not done
        )
        self.steps = 0
        self.updates = 0
        self.normalizer = context.observation_normalizer()

    def learner_path(self) -> str:
        return "lean update (functional forwards, autograd.grad, fused Adam kernel), eager"

    @property
    def alpha(self) -> float:
        return float(self.log_alpha.exp().item())

    def _logits(self, observation: np.ndarray) -> th.Tensor:
        """Actor logits (1, actions) for one observation; call under inference mode."""
        return self._actor(th.as_tensor(np.asarray(observation, dtype=np.float32)).reshape(1, -1))

    def predict(self, observation: np.ndarray, state: Any) -> tuple[int, Any]:
        with th.inference_mode():
            logits = self._logits(observation)
            return int(logits.argmax(dim=1).item()), None

    def action_probabilities(self, observation: np.ndarray, state: Any) -> tuple[np.ndarray, Any]:
        with th.inference_mode():
            logits = self._logits(observation)
            return F.softmax(logits, dim=1).reshape(-1).numpy().astype(np.float64), None

    def _sample_action(self, observation: np.ndarray) -> int:
        if self.steps < self.hp.learning_starts:
            return int(self.rng.integers(self.n_actions))
        with th.inference_mode():
            logits = self._logits(observation)
            probabilities = F.softmax(logits, dim=1).reshape(-1).numpy().astype(np.float64)
        return int(self.rng.choice(self.n_actions, p=probabilities / probabilities.sum()))

    def _record(self, transition: Transition) -> None:
        self.replay.add(
            transition.observation[None],
            transition.next_observation[None],
            np.array([[transition.action]]),
            np.array([transition.reward]),
            np.array([transition.terminated]),
            [{}],
        )
        self.steps += 1
        if self.steps >= self.hp.learning_starts:
            self._update(self._sample_batch(), with_stats=False)

    def _sample_batch(self) -> tuple[th.Tensor, ...]:
        upper = self.replay.buffer_size if self.replay.full else self.replay.pos
        indices = self.rng.integers(0, upper, size=self.hp.batch_size)
        r = self.replay
        return (
            th.as_tensor(r.observations[indices, 0]),
            th.as_tensor(r.actions[indices, 0]).long(),
            th.as_tensor(r.rewards[indices, 0]).reshape(-1, 1),
            th.as_tensor(r.next_observations[indices, 0]),
            th.as_tensor(r.dones[indices, 0]).reshape(-1, 1),
        )

    def critic_targets_for(
        self, rewards: th.Tensor, next_obs: th.Tensor, dones: th.Tensor
    ) -> th.Tensor:
        """Soft expected-value targets over the next state's action distribution."""
        return self._critic_targets_for(rewards, next_obs, dones, self.alpha)

    def _critic_targets_for(
        self, rewards: th.Tensor, next_obs: th.Tensor, dones: th.Tensor, alpha: float
    ) -> th.Tensor:
        with th.no_grad():
            next_log_pi = F.log_softmax(self._actor(next_obs), dim=1)
            next_q = th.min(self._targets[0](next_obs), self._targets[1](next_obs))
            soft_value = (next_log_pi.exp() * (next_q - alpha * next_log_pi)).sum(
                dim=1, keepdim=True
            )
            return rewards + (1.0 - dones) * self.hp.gamma * soft_value

    def update(self, batch: tuple[th.Tensor, ...]) -> dict[str, float]:
        """One gradient step of critics, actor and temperature; returns the loss statistics."""
        stats = self._update(batch, with_stats=True)
        assert stats is not None
        return stats

    def _update(self, batch: tuple[th.Tensor, ...], *, with_stats: bool) -> dict[str, float] | None:
        obs, actions, rewards, next_obs, dones = batch
        alpha = self.alpha  # log_alpha changes only in the last step of the update
        targets = self._critic_targets_for(rewards, next_obs, dones, alpha)
        # The two losses added directly: Python's sum() would start from 0 and add one more op
        # (and autograd node) per update; 0 + loss is loss exactly, so the numbers are the same.
        first, second = self._critics
        critic_loss = F.mse_loss(first(obs).gather(1, actions), targets) + F.mse_loss(
            second(obs).gather(1, actions), targets
        )
        self.critic_optimizer.step(th.autograd.grad(critic_loss, self._critic_parameters))

        log_pi = F.log_softmax(self._actor(obs), dim=1)
        pi = log_pi.exp()
        with th.no_grad():
            q = th.min(self._critics[0](obs), self._critics[1](obs))
        actor_loss = (pi * (alpha * log_pi - q)).sum(dim=1).mean()

        entropy = -(pi.detach() * log_pi.detach()).sum(dim=1)
        # d loss / d log_alpha = entropy - target: alpha rises while the entropy is below target.
        alpha_loss = (self.log_alpha * (entropy - self.target_entropy)).mean()
        # Disjoint graphs (the temperature loss sees the detached entropy): one backward call
        # gives each its own gradient, from the networks as they were before either step.
        self.actor_alpha_optimizer.step(
            th.autograd.grad((actor_loss, alpha_loss), [*self._actor_parameters, self.log_alpha])
        )

        with th.no_grad():
            tau = self.hp.tau
            th._foreach_mul_(self._target_parameters, 1.0 - tau)
            scaled = th._foreach_mul(self._critic_parameters, tau)
            th._foreach_add_(self._target_parameters, list(scaled))
        self.updates += 1
        if not with_stats:
            return None
        return {
            "critic_loss": float(critic_loss.item()),
            "actor_loss": float(actor_loss.item()),
            "entropy": float(entropy.mean().item()),
            "alpha": self.alpha,
        }

    def learn(self, total_steps: int, on_step: StepHook) -> None:
        EpisodeDriver(self.env, self.seed, self.normalizer).run(
            total_steps, choose_action=self._sample_action, record=self._record, on_step=on_step
        )

    def save(self, path: Path) -> None:
        saved: dict[str, Any] = {
            "algorithm": self.algorithm,
            "actor": self.actor.state_dict(),
            "steps": self.steps,
        }
        if self.normalizer is not None:
            saved["observation_normalizer"] = self.normalizer.state()
        th.save(saved, path)

    @classmethod
    def load(cls, path: Path, context: AgentContext) -> DiscreteSAC:
        saved = th.load(path, map_location="cpu", weights_only=True)
        agent = cls(context)
        agent.actor.load_state_dict(saved["actor"])
        agent.steps = int(saved["steps"])
        agent.normalizer = load_normalizer(saved.get("observation_normalizer"))
        return agent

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
from stable_baselines3.common.torch_layers import FlattenExtractor
from stable_baselines3.dqn.policies import DQNPolicy

from worker.agents.networks import FunctionalMLP, LeanFusedAdam, clip_grad_norm_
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
    ``info["guard_forced"]``), not the action the policy chose. ``train`` runs the update
    through ``LeanQUpdate`` (the same numbers as SB3's module calls and optimiser, less overhead).
    """

    _lean_update: LeanQUpdate | None = None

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

    def learner_path(self) -> str:
        """How ``train`` stepped the optimiser (``LeanQUpdate.path``); "not trained" before."""
        return "not trained" if self._lean_update is None else self._lean_update.path

    def _excluded_save_params(self) -> list[str]:
        # Views of the policy's tensors, rebuilt from the policy after loading.
        return [*super()._excluded_save_params(), "_lean_update"]

    def _lean(self) -> LeanQUpdate:
        if self._lean_update is None or self._lean_update.optimizer_of is not self.policy.optimizer:
            self._lean_update = LeanQUpdate(self.policy)
        return self._lean_update

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        lean = self._lean()
        prioritized = isinstance(self.replay_buffer, PrioritizedReplayBuffer)
        losses = []
        for _ in range(gradient_steps):
            batch = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[union-attr]
            discounts = batch.discounts if batch.discounts is not None else self.gamma
            with th.no_grad():
                next_observations = th.flatten(batch.next_observations.float(), start_dim=1)
                targets = double_q_targets(
                    lean.online(next_observations),
                    lean.target(next_observations),
                    batch.rewards,
                    batch.dones,
                    discounts,
                )
            observations = th.flatten(batch.observations.float(), start_dim=1)
            current = th.gather(lean.online(observations), dim=1, index=batch.actions.long())
            per_sample = F.smooth_l1_loss(current, targets, reduction="none")
            if prioritized:
                loss = (batch.weights * per_sample).mean()  # type: ignore[union-attr]
                td_errors = (targets - current).detach().cpu().numpy().reshape(-1)
                self.replay_buffer.update_priorities(batch.indices, td_errors)  # type: ignore[union-attr]
            else:
                loss = per_sample.mean()
            losses.append(loss.item())
            gradients = th.autograd.grad(loss, lean.parameters)
            clip_grad_norm_(gradients, self.max_grad_norm)
            lean.step(gradients)
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/loss", float(np.mean(losses)))


class LeanQUpdate:
    """What ``DoubleDQN.train`` needs of SB3's ``DQNPolicy``, without its per-call overhead:
    the online and target Q-networks' forward passes as ``FunctionalMLP`` on their own tensors
    (SB3's ``QNetwork``: flatten the float observation, then the Linear/ReLU stack), the online
    parameters, and for the policy's fused Adam ``LeanFusedAdam`` keeping its moments in the
    optimiser's own state (so checkpoints hold it as before). Gradients come from ``torch.autograd.grad``
    and are clipped by ``networks.clip_grad_norm_``: bit for bit SB3's ``zero_grad``,
    ``backward``, ``clip_grad_norm_``, ``step`` (``tests/agents/test_agents_speedups.py``).
    """

    def __init__(self, policy: DQNPolicy) -> None:
        for network in (policy.q_net, policy.q_net_target):
            if not isinstance(network.features_extractor, FlattenExtractor):
                raise TypeError("LeanQUpdate: needs SB3's FlattenExtractor (a Box observation)")
        self.online = FunctionalMLP(policy.q_net.q_net)
        self.target = FunctionalMLP(policy.q_net_target.q_net)
        self.parameters: list[th.Tensor] = list(policy.q_net.parameters())
        optimizer = policy.optimizer
        self.optimizer_of = optimizer
        # The project's fused Adam is stepped by the kernel directly; any other optimiser (a
        # model built with other optimizer_kwargs) gets the gradients in .grad and steps itself.
        self.lean_adam = (
            LeanFusedAdam.sharing_state_of(optimizer)  # type: ignore[arg-type]
            if LeanFusedAdam.can_step(optimizer)
            else None
        )
        self.path = (
            "lean update (functional forwards, autograd.grad, fused Adam kernel), eager"
            if self.lean_adam is not None
            else f"lean update (functional forwards, autograd.grad), {type(optimizer).__name__}.step, eager"
        )
        held = [id(p) for group in optimizer.param_groups for p in group["params"]]
        if held != [id(p) for p in self.parameters]:
            raise ValueError("LeanQUpdate: the optimiser does not hold the online parameters")

    def step(self, gradients: tuple[th.Tensor, ...]) -> None:
        """One optimiser step with the (clipped) ``gradients`` of ``parameters``."""
        if self.lean_adam is not None:
            self.lean_adam.learning_rate = float(self.optimizer_of.param_groups[0]["lr"])
            self.lean_adam.step(gradients)
            return
        for parameter, gradient in zip(self.parameters, gradients, strict=True):
            parameter.grad = gradient
        self.optimizer_of.step()

"""The SB3 callbacks of the SB3-backed agents: every env step goes to the driver's ``StepHook``
(which can stop ``learn``), and the PPO family stores the executed action of guard-forced steps
in the rollout buffer before PPO's update."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from sb3_contrib import RecurrentPPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm

from worker.agents.base import StepHook, StepReport
from worker.agents.networks import DEVICE


class StepHookCallback(BaseCallback):
    """Calls the hook after each env step with the (single) env's action, reward and info."""

    def __init__(self, hook: StepHook) -> None:
        super().__init__(verbose=0)
        self._hook = hook

    def _on_step(self) -> bool:
        step = self.locals
        action = int(np.asarray(step["actions"]).reshape(-1)[0])
        info = step["infos"][0]
        reward = np.asarray(step["rewards"]).reshape(-1)[0]
        if "unscaled_reward" in info:  # at the vec env's float32, as the reward itself
            reward = np.asarray(info["unscaled_reward"], dtype=reward.dtype)
        return self._hook(
            StepReport(
                action=action,
                reward=float(reward),
                done=bool(np.asarray(step["dones"]).reshape(-1)[0]),
                info=info,
            )
        )


class OnPolicyStepHookCallback(StepHookCallback):
    """The hook callback of the PPO family; also stores executed actions on guard-forced steps.

    ``_on_step`` runs before SB3 adds the step to the rollout buffer, at position
    ``rollout_buffer.pos``; the positions of guard-forced steps are rewritten once the rollout
    is complete (``correct_guard_forced_steps``).
    """

    def __init__(self, hook: StepHook) -> None:
        super().__init__(hook)
        self.forced: dict[int, int] = {}  # rollout position -> executed action

    def _on_rollout_start(self) -> None:
        self.forced = {}

    def _on_step(self) -> bool:
        info = self.locals["infos"][0]
        if info.get("guard_forced"):
            model = self.model
            assert isinstance(model, OnPolicyAlgorithm)
            self.forced[int(model.rollout_buffer.pos)] = int(info["a"])
        return super()._on_step()

    def _on_rollout_end(self) -> None:
        model = self.model
        assert isinstance(model, OnPolicyAlgorithm)
        correct_guard_forced_steps(model, self.forced)


def correct_guard_forced_steps(model: OnPolicyAlgorithm, executed: dict[int, int]) -> None:
    """Store the ``executed`` actions (rollout position -> action) with their log-probability
    under the policy that collected the rollout (for RecurrentPPO with the LSTM state stored
    with each step), so PPO treats them as if its policy had sampled them."""
    if not executed:
        return
    buffer: Any = model.rollout_buffer
    index = np.asarray(list(executed), dtype=np.int64)
    buffer.actions[index, 0, 0] = np.asarray(list(executed.values()), dtype=np.float32)
    policy: Any = model.policy
    observations = th.as_tensor(buffer.observations[index, 0], device=DEVICE)
    actions = th.as_tensor(buffer.actions[index, 0, 0], device=DEVICE)
    with th.no_grad():
        if isinstance(model, RecurrentPPO):
            # Stored per step: (layers, envs, hidden); each step becomes its own sequence.
            states = tuple(
                th.as_tensor(stored[index, :, 0, :]).swapaxes(0, 1).contiguous()
                for stored in (buffer.hidden_states_pi, buffer.cell_states_pi)
            )
            starts = th.as_tensor(buffer.episode_starts[index, 0], dtype=th.float32)
            distribution, _ = policy.get_distribution(observations, states, starts)
        else:
            distribution = policy.get_distribution(observations)
        log_probs = distribution.log_prob(actions)
    buffer.log_probs[index, 0] = log_probs.cpu().numpy()

"""The ``ddqn`` and ``ddqn_per`` adapters: ``ddqn.DoubleDQN`` (SB3's DQN with the double-Q
target), the latter with ``prioritized_replay.PrioritizedReplayBuffer``."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecEnv
from torch import nn

from worker.agents.base import AgentContext, StepHook
from worker.agents.ddqn import DoubleDQN
from worker.agents.networks import ADAM_OPTIONS
from worker.agents.prioritized_replay import PrioritizedReplayBuffer
from worker.agents.sb3_base import DEVICE, SB3Agent


class DDQNAgent(SB3Agent):
    algorithm = "ddqn"
    model_class = DoubleDQN

    def replay_options(self, context: AgentContext) -> dict[str, Any]:
        return {}

    def learner_path(self) -> str:
        model = self.model
        assert isinstance(model, DoubleDQN)
        return model.learner_path()

    def build_model(self, context: AgentContext, env: gym.Env | VecEnv) -> BaseAlgorithm:
        hp = context.hyperparameters
        model_class: Any = self.model_class  # DoubleDQN
        return model_class(
            "MlpPolicy",
            env,
            learning_rate=hp.learning_rate,
            buffer_size=hp.buffer_size,
            learning_starts=hp.learning_starts,
            batch_size=hp.batch_size,
            gamma=hp.gamma,
            train_freq=hp.train_freq,
            gradient_steps=hp.gradient_steps,
            target_update_interval=hp.target_update_interval,
            # SB3 measures the epsilon decay as a fraction of the budget given to learn().
            exploration_fraction=1.0,  # replaced in learn() once the budget is known
            exploration_initial_eps=hp.exploration_initial_eps,
            exploration_final_eps=hp.exploration_final_eps,
            policy_kwargs={
                "net_arch": list(hp.hidden_sizes),
                "activation_fn": nn.ReLU,
                "optimizer_kwargs": dict(ADAM_OPTIONS),
            },
            seed=context.seed,
            device=DEVICE,
            **self.replay_options(context),
        )

    def learn(self, total_steps: int, on_step: StepHook) -> None:
        from stable_baselines3.common.utils import LinearSchedule

        model = self.model
        assert isinstance(model, DoubleDQN)
        fraction = min(1.0, self.context.hyperparameters.exploration_steps / total_steps)
        model.exploration_fraction = fraction
        model.exploration_schedule = LinearSchedule(
            model.exploration_initial_eps, model.exploration_final_eps, fraction
        )
        super().learn(total_steps, on_step)


class PrioritizedDDQNAgent(DDQNAgent):
    algorithm = "ddqn_per"

    def replay_options(self, context: AgentContext) -> dict[str, Any]:
        hp = context.hyperparameters
        return {
            "replay_buffer_class": PrioritizedReplayBuffer,
            "replay_buffer_kwargs": {
                "alpha": hp.per_alpha,
                "beta_start": hp.per_beta_start,
                "beta_steps": hp.per_beta_steps,
                "priority_eps": hp.per_eps,
                "seed": context.seed,
            },
        }
